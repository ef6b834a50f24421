"""The ROS 2 (Jazzy) message types ebplan publishes: definitions, RIHS01 type hashes, CDR encoders.

- ``sensor_msgs/msg/JointState``: the URDF's joint names, measured position, velocity, effort
  (joint torque from the motor current, when k_t is known);
- ``tf2_msgs/msg/TFMessage``: every link frame of the URDF relative to its parent (forward kinematics);
- ``std_msgs/msg/String``: the URDF text (``/robot_description``);
- ``control_msgs/msg/JointTrajectoryControllerState``: the joint trajectory controller's state:
  reference, feedback, error, output and ``speed_scaling_factor`` (:mod:`controller.ros2.translate`).

Why ``JointTrajectoryControllerState`` for the planner: what the energy planner does to the path
is what a speed-scaled joint trajectory controller does to a trajectory — it changes how fast the
motion advances along a fixed geometric path, nothing else. Since control_msgs 5.3 (Jazzy; the
definition as on docs.ros.org/en/jazzy/p/control_msgs) the JTC's own state message carries that
number (``speed_scaling_factor``) next to reference, feedback, error and output per joint, so a
ROS tool that understands ros2_control's JTC understands our state.

The definitions below are the field lines of the ``.msg`` files (comments and default values left
out: neither enters the type hash nor the CDR bytes); :func:`schema_text` joins a type's
definition with its dependencies the way rosbag2 writes an MCAP ``ros2msg`` schema. The hashes are
REP 2011's RIHS01 of these definitions; the tests compute them again with rosbags (the Jazzy
store, and control_msgs registered from its published ``.msg`` text).
"""

from __future__ import annotations

import re
from collections.abc import Sequence

from controller.ros2.cdr import CdrWriter

JOINT_STATE = "sensor_msgs/msg/JointState"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
STRING = "std_msgs/msg/String"
JTC_STATE = "control_msgs/msg/JointTrajectoryControllerState"

#: the field lines of every type we encode, and of the types they contain
DEFINITIONS: dict[str, str] = {
    "builtin_interfaces/msg/Time": "int32 sec\nuint32 nanosec\n",
    "builtin_interfaces/msg/Duration": "int32 sec\nuint32 nanosec\n",
    "std_msgs/msg/Header": "builtin_interfaces/Time stamp\nstring frame_id\n",
    STRING: "string data\n",
    JOINT_STATE: "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n",
    "geometry_msgs/msg/Vector3": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/msg/Quaternion": "float64 x\nfloat64 y\nfloat64 z\nfloat64 w\n",
    "geometry_msgs/msg/Transform": "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n",
    "geometry_msgs/msg/TransformStamped": (
        "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n"
    ),
    TF_MESSAGE: "geometry_msgs/TransformStamped[] transforms\n",
    "geometry_msgs/msg/Twist": "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n",
    "trajectory_msgs/msg/JointTrajectoryPoint": (
        "float64[] positions\nfloat64[] velocities\nfloat64[] accelerations\nfloat64[] effort\n"
        "builtin_interfaces/Duration time_from_start\n"
    ),
    "trajectory_msgs/msg/MultiDOFJointTrajectoryPoint": (
        "geometry_msgs/Transform[] transforms\ngeometry_msgs/Twist[] velocities\n"
        "geometry_msgs/Twist[] accelerations\nbuiltin_interfaces/Duration time_from_start\n"
    ),
    JTC_STATE: (
        "std_msgs/Header header\n"
        "string[] joint_names\n"
        "trajectory_msgs/JointTrajectoryPoint reference\n"
        "trajectory_msgs/JointTrajectoryPoint feedback\n"
        "trajectory_msgs/JointTrajectoryPoint error\n"
        "trajectory_msgs/JointTrajectoryPoint output\n"
        "string[] multi_dof_joint_names\n"
        "trajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_reference\n"
        "trajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_feedback\n"
        "trajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_error\n"
        "trajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_output\n"
        "float64 speed_scaling_factor\n"
    ),
}

#: REP 2011 type hashes (RIHS01) of the published types, as rmw_zenoh puts them in keys and tokens
TYPE_HASHES: dict[str, str] = {
    JOINT_STATE: "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e",
    TF_MESSAGE: "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087",
    STRING: "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
    JTC_STATE: "RIHS01_51d8dd89cc624cbe9daaeeb4d80d6de9b86168ffdc3be41fefc0953e3c26e480",
}

SEPARATOR = "=" * 80


def dds_name(typename: str) -> str:
    """The DDS type name rmw_zenoh puts in a key: ``sensor_msgs/msg/JointState`` →
    ``sensor_msgs::msg::dds_::JointState_``."""
    pkg, kind, name = typename.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


def _full(short: str) -> str:
    """``std_msgs/Header`` (a field's type) → ``std_msgs/msg/Header``."""
    pkg, name = short.split("/")
    return f"{pkg}/msg/{name}"


def dependencies(typename: str) -> list[str]:
    """The nested types of ``typename``, depth first, each once, in field order."""
    out: list[str] = []

    def walk(name: str) -> None:
        for line in DEFINITIONS[name].splitlines():
            m = re.match(r"([\w/]+/\w+)(\[\])?\s", line)
            if m is None:
                continue
            dep = _full(m.group(1))
            if dep not in out:
                out.append(dep)
                walk(dep)

    walk(typename)
    return out


def schema_text(typename: str) -> str:
    """The ``ros2msg`` schema of an MCAP channel: the type's definition, then each dependency
    after a line of 80 ``=`` and ``MSG: pkg/Type`` (the form rosbag2 writes)."""
    parts = [DEFINITIONS[typename]]
    for dep in dependencies(typename):
        pkg, _, name = dep.split("/")
        parts.append(f"{SEPARATOR}\nMSG: {pkg}/{name}\n{DEFINITIONS[dep]}")
    return "".join(parts)


# ---- encoders ------------------------------------------------------------------------------


def _header(w: CdrWriter, ns: int, frame_id: str) -> None:
    w.time(ns)
    w.string(frame_id)


def string(text: str) -> bytes:
    """``std_msgs/msg/String``."""
    w = CdrWriter()
    w.string(text)
    return w.bytes()


def joint_state(
    ns: int,
    names: Sequence[str],
    position: Sequence[float],
    velocity: Sequence[float] = (),
    effort: Sequence[float] = (),
) -> bytes:
    """``sensor_msgs/msg/JointState`` (an unmeasured quantity is an empty sequence, as ROS has it)."""
    w = CdrWriter()
    _header(w, ns, "")
    w.strings(names)
    w.float64s(position)
    w.float64s(velocity)
    w.float64s(effort)
    return w.bytes()


#: one transform: parent frame, child frame, translation (x, y, z) [m], rotation (x, y, z, w)
Transform = tuple[str, str, Sequence[float], Sequence[float]]


def tf_message(ns: int, transforms: Sequence[Transform]) -> bytes:
    """``tf2_msgs/msg/TFMessage``, every transform stamped ``ns``."""
    w = CdrWriter()
    w.uint32(len(transforms))
    for parent, child, translation, rotation in transforms:
        _header(w, ns, parent)
        w.string(child)
        w.float64_fields((*translation, *rotation))
    return w.bytes()


def _point(
    w: CdrWriter,
    positions: Sequence[float] = (),
    velocities: Sequence[float] = (),
    effort: Sequence[float] = (),
) -> None:
    """``trajectory_msgs/msg/JointTrajectoryPoint`` (no accelerations; time_from_start 0)."""
    w.float64s(positions)
    w.float64s(velocities)
    w.float64s(())
    w.float64s(effort)
    w.time(0)


def _empty_multi_dof_point(w: CdrWriter) -> None:
    w.uint32(0)
    w.uint32(0)
    w.uint32(0)
    w.time(0)


def jtc_state(
    ns: int,
    names: Sequence[str],
    reference: tuple[Sequence[float], Sequence[float]],
    feedback: tuple[Sequence[float], Sequence[float]],
    error: tuple[Sequence[float], Sequence[float]],
    output_velocity: Sequence[float],
    speed_scaling_factor: float,
) -> bytes:
    """``control_msgs/msg/JointTrajectoryControllerState``: reference, feedback and error as
    (positions, velocities), the output as velocities (velocity-mode drives), no multi-DOF joints."""
    w = CdrWriter()
    _header(w, ns, "")
    w.strings(names)
    _point(w, *reference)
    _point(w, *feedback)
    _point(w, *error)
    _point(w, velocities=output_velocity)
    w.strings(())
    for _ in range(4):
        _empty_multi_dof_point(w)
    w.float64(speed_scaling_factor)
    return w.bytes()
