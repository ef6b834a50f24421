"""The rosbag2 writer: a directory rosbags' ``AnyReader`` opens (metadata.yaml, the MCAP file, the
ros2msg schemas of types rosbags has not registered, CDR messages), with QoS and counts."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import pytest

from controller.ros2 import messages
from controller.ros2.graph import Qos
from controller.ros2.rosbag2 import Rosbag2Writer, to_yaml

pytest.importorskip("rosbags")


def _write(path: Path) -> int:
    t0 = time.time_ns()
    with Rosbag2Writer(path, custom_data={"ebplan.run": "r1"}) as bag:
        bag.topic("/joint_states", messages.JOINT_STATE, Qos(depth=10))
        bag.topic("/robot_description", messages.STRING, Qos(depth=1, transient_local=True))
        bag.topic("/ebplan/controller_state", messages.JTC_STATE, Qos(depth=10))
        bag.write("/robot_description", messages.string("<robot/>"), t0)
        for k in range(25):
            ns = t0 + k * 20_000_000
            bag.write("/joint_states", messages.joint_state(ns, ["j1"], [0.01 * k], [0.5]), ns)
            bag.write(
                "/ebplan/controller_state",
                messages.jtc_state(ns, ["j1"], ([0.0], [0.0]), ([0.0], [0.0]), ([0.0], [0.0]), [0.1], 0.9),
                ns,
            )
    return t0


def test_any_reader_opens_the_bag_with_topics_types_counts_and_qos(tmp_path: Path) -> None:
    from rosbags.highlevel import AnyReader
    from rosbags.interfaces import QosDurability

    bag = tmp_path / "bag"
    t0 = _write(bag)
    assert sorted(p.name for p in bag.iterdir()) == ["bag_0.mcap", "metadata.yaml"]
    with AnyReader([bag]) as reader:
        topics = {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}
        assert topics == {
            "/joint_states": (messages.JOINT_STATE, 25),
            "/robot_description": (messages.STRING, 1),
            "/ebplan/controller_state": (messages.JTC_STATE, 25),  # typed from the bag's own schema
        }
        assert reader.start_time == t0
        positions = []
        for conn, stamp, raw in reader.messages():
            msg: Any = reader.deserialize(raw, conn.msgtype)
            if conn.topic == "/joint_states":
                positions.append(msg.position[0])
                assert stamp == msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
            elif conn.topic == "/ebplan/controller_state":
                assert msg.speed_scaling_factor == 0.9
            else:
                assert msg.data == "<robot/>"
        assert positions == pytest.approx([0.01 * k for k in range(25)])
        latched: Any = next(c for c in reader.connections if c.topic == "/robot_description")
        assert latched.ext.offered_qos_profiles[0].durability == QosDurability.TRANSIENT_LOCAL
        assert [c.digest for c in reader.connections if c.topic == "/joint_states"] == [
            messages.TYPE_HASHES[messages.JOINT_STATE]
        ]


def test_the_bag_directory_is_never_written_over(tmp_path: Path) -> None:
    (tmp_path / "bag").mkdir()
    (tmp_path / "bag" / "x").write_text("")
    with pytest.raises(FileExistsError):
        Rosbag2Writer(tmp_path / "bag")
    empty = Rosbag2Writer(tmp_path / "empty")
    empty.abort()
    assert not (tmp_path / "empty").exists()


def test_the_yaml_emitter_writes_what_a_yaml_reader_reads() -> None:
    from ruamel.yaml import YAML

    value: dict[str, Any] = {"a": [{"b": 1, "c": {"d": "x: y"}}, {"e": []}], "f": None, "g": True, "h": {}, "i": 1.5}
    assert YAML(typ="safe").load(to_yaml(value)) == value
