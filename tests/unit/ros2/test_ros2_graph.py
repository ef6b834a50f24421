"""ROS names, rmw_zenoh's keys, tokens, QoS strings and attachments; the translator's messages and
the speed scaling; the ``telemetry.ros2`` config refusing bad input with the key named."""

from __future__ import annotations

import math
import time
from typing import Any

import pytest

from controller.config import ConfigError, load_service_config
from controller.ros2 import graph, messages
from controller.ros2.node import ros2_node
from controller.ros2.translate import SpeedScaling


def test_topic_names_resolve_as_ros_does() -> None:
    assert graph.resolve_topic("joint_states", "/", "ebplan") == "/joint_states"
    assert graph.resolve_topic("joint_states", "/arm1", "ebplan") == "/arm1/joint_states"
    assert graph.resolve_topic("/tf", "/arm1", "ebplan") == "/tf"
    assert graph.resolve_topic("~/controller_state", "/arm1", "ebplan") == "/arm1/ebplan/controller_state"
    assert graph.resolve_topic("~/controller_state", "/", "ebplan") == "/ebplan/controller_state"
    for bad in ("", "a//b", "a/", "1a", "a b", "a/~/b", "a-b"):
        with pytest.raises(graph.RosNameError):
            graph.resolve_topic(bad, "/", "ebplan")
    with pytest.raises(graph.RosNameError):
        graph.check_namespace("arm1")
    with pytest.raises(graph.RosNameError):
        graph.check_node_name("2nd")


def test_keys_tokens_and_qos_are_rmw_zenohs() -> None:
    key = graph.data_key(0, "/joint_states", messages.JOINT_STATE)
    assert key == f"0/joint_states/sensor_msgs::msg::dds_::JointState_/{messages.TYPE_HASHES[messages.JOINT_STATE]}"
    # rmw_zenoh leaves a field empty where it equals its default (reliable, volatile, keep last 42)
    assert graph.Qos(depth=10).keyexpr() == "::,10:,:,:,,"
    assert graph.Qos(depth=1, transient_local=True).keyexpr() == ":1:,1:,:,:,,"
    assert graph.Qos(depth=42).keyexpr() == "::,:,:,:,,"
    node = graph.Node(3, "/arm1", "ebplan")
    assert node.token("a1b2") == "@ros2_lv/3/a1b2/0/0/NN/%/%arm1/ebplan"
    token = node.publisher_token("a1b2", 2, "/arm1/joint_states", messages.JOINT_STATE, graph.Qos(depth=10))
    assert token == (
        "@ros2_lv/3/a1b2/0/2/MP/%/%arm1/ebplan/%arm1%joint_states/sensor_msgs::msg::dds_::JointState_/"
        f"{messages.TYPE_HASHES[messages.JOINT_STATE]}/::,10:,:,:,,"
    )
    root = graph.Node(0).token("ff")
    assert root == "@ros2_lv/0/ff/0/0/NN/%/%/ebplan"  # the empty namespace and enclave are "%"


def test_the_attachment_is_what_zenoh_ext_serialises() -> None:
    """rmw_zenoh writes (int64, int64, uint8[16]) with zenoh-ext's serializer: 33 bytes."""
    import zenoh.ext as ext

    gid = graph.gid("@ros2_lv/0/x/0/1/MP")
    data = graph.attachment(7, 1_765_000_000_000_000_001, gid)
    assert len(data) == 33
    assert data[16] == 0x10
    assert bytes(ext.z_serialize((ext.Int64(7), ext.Int64(1_765_000_000_000_000_001), gid)).to_bytes()) == data
    assert graph.parse_attachment(data) == (7, 1_765_000_000_000_000_001, gid)
    with pytest.raises(ValueError, match="not an rmw_zenoh attachment"):
        graph.parse_attachment(data[:-1])


def test_speed_scaling_is_planned_over_replanned_duration() -> None:
    s = SpeedScaling(dt_s=0.02)
    s.planner({"t": 0.0, "horizon": 0})
    assert math.isnan(s.factor)  # no prediction yet
    s.planner({"t": 0.0, "horizon": 500})  # 10 s planned
    assert s.factor == 1.0
    s.planner({"t": 1.0, "horizon": 450})  # on plan: 1 + 9 = 10 s
    assert s.factor == pytest.approx(1.0)
    s.planner({"t": 1.02, "horizon": 450})  # the same prediction held between re-plans
    assert s.factor == pytest.approx(1.0)
    s.planner({"t": 2.0, "horizon": 550})  # a budget cut: 2 + 11 = 13 s
    assert s.factor == pytest.approx(10.0 / 13.0)
    s.planner({"t": 0.0, "horizon": 550})  # a new run: the previous run's last prediction, stale
    assert math.isnan(s.factor)
    s.planner({"t": 0.2, "horizon": 400})  # its own first prediction: 0.2 + 8 s
    assert s.factor == 1.0
    s.planner({"t": 4.2, "horizon": 200})  # on plan
    assert s.factor == pytest.approx(1.0)


def test_the_node_of_the_demo_publishes_its_four_topics() -> None:
    cfg = load_service_config(None, ["telemetry.ros2.enabled=true", "telemetry.ros2.domain_id=7"])
    node = ros2_node(cfg)
    assert node is not None
    tokens = node.bind("abc")
    assert tokens[0] == "@ros2_lv/7/abc/0/0/NN/%/%/ebplan"
    assert {t.name: t.typename for t in node.topics} == {
        "/joint_states": messages.JOINT_STATE,
        "/tf": messages.TF_MESSAGE,
        "/robot_description": messages.STRING,
        "/ebplan/controller_state": messages.JTC_STATE,
    }
    assert len({t.gid for t in node.topics}) == 4
    ns = time.time_ns()
    idle = node.encode("joints", {"t": 1.0, "q": [0.1] * 4, "qd": [0.0] * 4, "current": [0.5] * 4}, ns)
    assert [t.role for t, _, _ in idle] == ["joint_states", "tf"]  # no setpoints: no controller state
    run = node.encode(
        "joints",
        {
            "t": 1.0,
            "q": [0.1] * 4,
            "qd": [0.0] * 4,
            "current": [0.5] * 4,
            "q_ref": [0.2] * 4,
            "qd_ref": [0.0] * 4,
            "command": [0.4] * 4,
        },
        ns,
    )
    assert [t.role for t, _, _ in run] == ["joint_states", "tf", "controller_state"]
    assert [graph.parse_attachment(a)[0] for t, _, a in run if t.role == "joint_states"] == [2]
    assert ros2_node(load_service_config()) is None  # off by default


def test_the_effort_is_joint_torque_where_k_t_is_known() -> None:
    from rosbags.typesys import Stores, get_typestore

    cfg = load_service_config(None, ["telemetry.ros2.enabled=true"])  # the demo: embedded simulation
    node = ros2_node(cfg)
    assert node is not None
    (_, data, _), *_ = node.encode("joints", {"t": 0.0, "q": [0.0] * 4, "qd": [0.0] * 4, "current": [1.0] * 4}, 0)
    msg: Any = get_typestore(Stores.ROS2_JAZZY).deserialize_cdr(data, messages.JOINT_STATE)
    expected = [k * a.gear_ratio for k, a in zip(cfg.sim.kt_nm_per_a, cfg.drives.axes, strict=True)]
    assert msg.effort.tolist() == pytest.approx(expected)


@pytest.mark.parametrize(
    ("override", "named"),
    [
        ("telemetry.ros2.domain_id=233", "telemetry.ros2.domain_id"),
        ("telemetry.ros2.domain_id=-1", "telemetry.ros2.domain_id"),
        ('telemetry.ros2.topics.tf="joint_states"', "topics.tf and topics.joint_states are both /joint_states"),
        (
            'telemetry.ros2.topics.controller_state="/robot_description"',
            "topics.controller_state and topics.robot_description",
        ),
        ('telemetry.ros2.namespace="arm1"', "telemetry.ros2.namespace"),
        ('telemetry.ros2.node="a-b"', "telemetry.ros2.node"),
        ('telemetry.ros2.topics.tf="tf/"', "topics.tf"),
        ("telemetry.enabled=false", "ros2.enabled"),
    ],
)
def test_bad_ros2_settings_are_refused_naming_the_key(override: str, named: str) -> None:
    with pytest.raises(ConfigError, match=named.replace(".", r"\.")):
        load_service_config(None, ["telemetry.ros2.enabled=true", override])
