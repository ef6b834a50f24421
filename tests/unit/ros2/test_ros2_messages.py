"""Our CDR encoder and type hashes against rosbags' Jazzy type store (another implementation):
every message decodes, re-serialises to the same bytes, and every RIHS01 hash is rosbags' own."""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import pytest

from controller.ros2 import messages
from controller.ros2.robot import DescriptionError, RobotDescription, joint_names_problem

rosbags_typesys = pytest.importorskip("rosbags.typesys")

#: control_msgs/msg/JointTrajectoryControllerState as published for Jazzy (control_msgs 5.x,
#: docs.ros.org/en/jazzy/p/control_msgs/msg/JointTrajectoryControllerState.html), comments and all
JTC_STATE_MSG = """\
# This message presents current controller state of JTC

# Header timestamp should be update time of controller state
std_msgs/Header header

string[] joint_names
# The set point, that is, desired state.
trajectory_msgs/JointTrajectoryPoint reference
# Current value of the process (ie: latest sensor measurement on the controlled value).
trajectory_msgs/JointTrajectoryPoint feedback
# The error of the controlled value, essentially reference - feedback (for a regular PID implementation).
trajectory_msgs/JointTrajectoryPoint error
# Current output of the controller.
trajectory_msgs/JointTrajectoryPoint output

string[] multi_dof_joint_names
# The set point, that is, desired state.
trajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_reference
# Current value of the process (ie: latest sensor measurement on the controlled value).
trajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_feedback
# The error of the controlled value, essentially reference - feedback (for a regular PID implementation).
trajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_error
# Current output of the controller.
trajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_output
# The speed scaling factor the trajectory is currently being executed with
float64 speed_scaling_factor
"""


def jazzy() -> Any:
    """rosbags' Jazzy store, with control_msgs' JTC state registered from its published text."""
    store = rosbags_typesys.get_typestore(rosbags_typesys.Stores.ROS2_JAZZY)
    store.register(rosbags_typesys.get_types_from_msg(JTC_STATE_MSG, messages.JTC_STATE))
    return store


@pytest.fixture(scope="module")
def store() -> Any:
    return jazzy()


@pytest.fixture(scope="module")
def tetis() -> RobotDescription:
    from controller.config import RobotConfig

    return RobotDescription.of(RobotConfig(model="tetis"))


def test_every_type_hash_is_the_one_rosbags_computes(store: Any) -> None:
    for typename, digest in messages.TYPE_HASHES.items():
        assert store.hash_rihs01(typename) == digest, typename


def test_the_dds_type_name_is_rmw_zenohs() -> None:
    assert messages.dds_name("sensor_msgs/msg/JointState") == "sensor_msgs::msg::dds_::JointState_"


def _roundtrip(store: Any, data: bytes, typename: str) -> Any:
    assert data[:4] == b"\x00\x01\x00\x00"  # CDR little endian
    msg = store.deserialize_cdr(data, typename)
    assert bytes(store.serialize_cdr(msg, typename)) == data  # byte for byte what rosbags writes
    return msg


def test_joint_state_decodes_with_rosbags(store: Any) -> None:
    ns = 1_765_000_000_123_456_789
    data = messages.joint_state(ns, ["a", "bb", "ccc"], [0.1, -0.2, math.nan], [1.0, 2.0, 3.0], [])
    msg = _roundtrip(store, data, messages.JOINT_STATE)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1_765_000_000, 123_456_789)
    assert msg.name == ["a", "bb", "ccc"]
    np.testing.assert_array_equal(msg.position[:2], [0.1, -0.2])
    assert math.isnan(msg.position[2])
    assert msg.effort.size == 0


def test_tf_and_string_and_jtc_state_decode_with_rosbags(store: Any, tetis: RobotDescription) -> None:
    ns = time.time_ns()
    transforms = tetis.transforms([0.1, -0.4, 1.8, -1.3])
    assert transforms is not None
    tf = _roundtrip(store, messages.tf_message(ns, transforms), messages.TF_MESSAGE)
    assert [(t.header.frame_id, t.child_frame_id) for t in tf.transforms] == tetis.frames
    text = _roundtrip(store, messages.string(tetis.urdf), messages.STRING)
    assert text.data == tetis.urdf
    state = _roundtrip(
        store,
        messages.jtc_state(
            ns,
            ["j1", "j2"],
            ([1.0, 2.0], [0.1, 0.2]),
            ([0.9, 2.1], [0.0, 0.3]),
            ([0.1, -0.1], [0.1, -0.1]),
            [0.5, -0.5],
            0.8,
        ),
        messages.JTC_STATE,
    )
    assert state.joint_names == ["j1", "j2"]
    np.testing.assert_array_equal(state.reference.positions, [1.0, 2.0])
    np.testing.assert_array_equal(state.feedback.velocities, [0.0, 0.3])
    np.testing.assert_array_equal(state.output.velocities, [0.5, -0.5])
    assert state.speed_scaling_factor == 0.8
    assert state.multi_dof_joint_names == []


def test_the_schema_text_is_what_rosbags_parses_to_the_same_hash(store: Any) -> None:
    """An MCAP ros2msg schema: read back by rosbags, the types hash to the published hashes."""
    for typename, digest in messages.TYPE_HASHES.items():
        fresh = rosbags_typesys.get_typestore(rosbags_typesys.Stores.EMPTY)
        text = messages.schema_text(typename)
        types: dict[str, Any] = {}
        for k, part in enumerate(text.split(messages.SEPARATOR + "\n")):
            if k == 0:
                types.update(rosbags_typesys.get_types_from_msg(part, typename))
            else:
                header, _, body = part.partition("\n")
                name = header.removeprefix("MSG: ")
                pkg, short = name.split("/")
                types.update(rosbags_typesys.get_types_from_msg(body, f"{pkg}/msg/{short}"))
        fresh.register(types)
        assert fresh.hash_rihs01(typename) == digest, typename


def test_the_tf_chain_is_the_control_models_forward_kinematics(tetis: RobotDescription) -> None:
    """Composing the published transforms from world to ee gives the robot model's own ee placement."""
    import pinocchio as pin

    from controller.robot import builtin

    q = [0.3, -0.5, 1.2, -0.9]
    transforms = tetis.transforms(q)
    assert transforms is not None
    placement = {"world": pin.SE3.Identity()}
    for parent, child, t, r in transforms:
        rel = pin.SE3(pin.Quaternion(r[3], r[0], r[1], r[2]).toRotationMatrix(), np.array(t))
        placement[child] = placement[parent] * rel
    expected = builtin("tetis").frame_placement(np.array(q), "ee")
    np.testing.assert_allclose(placement["ee"].homogeneous, expected, atol=1e-12)
    assert tetis.joint_names == tuple(builtin("tetis").pin_model.names[1:])


def test_the_cheap_chain_equals_the_one_through_world_placements(tetis: RobotDescription) -> None:
    """The fixed offsets computed once and the joints' relative placements give what every frame's
    world placement gives."""
    q = [0.7, -0.2, 1.1, 0.4]
    fast = tetis.transforms(q)
    general = RobotDescription(tetis.urdf)
    general._plan = [
        step if link.parent_frame is None else ("general", None)
        for link, step in zip(general._links, general._plan, strict=True)
    ]
    general._general = True
    slow = general.transforms(q)
    assert fast is not None
    assert slow is not None
    assert [t[:2] for t in fast] == [t[:2] for t in slow]
    for a, b in zip(fast, slow, strict=True):
        assert a[2] == pytest.approx(b[2], abs=1e-12)
        assert a[3] == pytest.approx(b[3], abs=1e-12) or a[3] == pytest.approx([-x for x in b[3]], abs=1e-12)


def test_tf_refuses_nan_and_wrong_lengths(tetis: RobotDescription) -> None:
    assert tetis.transforms([0.0, 0.0, math.nan, 0.0]) is None
    assert tetis.transforms([0.0, 0.0]) is None


def test_a_robot_without_joint_names_is_refused_naming_the_key() -> None:
    from controller.robot.builtin import builtin_spec
    from controller.robot.urdf_export import dh_to_urdf

    urdf = dh_to_urdf(builtin_spec("rr-planar")).replace('name="joint2"', 'name=""')
    with pytest.raises(DescriptionError, match=r"robot\.urdf: joint 2 has no name"):
        RobotDescription(urdf, "robot.urdf")
    assert joint_names_problem(["a", "a"]) == "joint names ['a'] appear more than once"
    assert joint_names_problem(["a", "b"]) is None
