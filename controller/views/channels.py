"""The channels of recordings and of the live view, and the translation of telemetry into them.

One robot per file or per view: the robot id is metadata, not part of the topic, so one saved
Foxglove layout (``controller/views/layout.json``) fits every robot and every file.

| topic | schema | what |
|---|---|---|
| ``/planner`` | ``ebplan.planner/v1`` | budget, v, s, energy error of each published tick |
| ``/joints`` | ``ebplan.joints/v2`` | q, q̇, currents, commands, setpoints, tracking error |
| ``/status`` | ``ebplan.status/v1`` | the service's state |
| ``/log`` | ``foxglove.Log`` | one line per state change (start, path finished, stopping + reason) |
| ``/joint_states`` | ``foxglove.JointStates`` | the joints as Foxglove's standard message, named as in the URDF |
| ``/task_path`` | ``foxglove.SceneUpdate`` | the end-effector's reference path and the path travelled [m] |
| ``/ee_pose`` | ``foxglove.PoseInFrame`` | the end-effector pose in ``world`` [m] |
| ``/tf`` | ``foxglove.FrameTransforms`` | the URDF's whole link chain, ``world → base_link → … → ee`` |
| ``/robot_description`` | ``std_msgs/msg/String`` (CDR) | the URDF (Foxglove's 3D panel draws the arm) |

The last four need the robot's model (:class:`TaskView`): without one (a robot the tool cannot
build) they are left out, and the joints are named ``q1`` … ``qn``. :class:`Translator` turns the telemetry samples (the
service's streams, or rows of a trace turned into the same payloads) into these messages; the
recorder, the live view and the run's own MCAP file all use it, so they carry the same channels.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from controller.views import schemas

F64 = npt.NDArray[np.float64]

TOPICS: dict[str, str] = {
    "/planner": "ebplan.planner/v1",
    "/joints": "ebplan.joints/v2",
    "/status": "ebplan.status/v1",
    "/log": "foxglove.Log",
    "/joint_states": "foxglove.JointStates",
    "/task_path": "foxglove.SceneUpdate",
    "/ee_pose": "foxglove.PoseInFrame",
    "/tf": "foxglove.FrameTransforms",
    "/robot_description": "std_msgs/msg/String",
}
#: the topics that need the robot's model
TASK_TOPICS = ("/task_path", "/ee_pose", "/tf", "/robot_description")
#: the telemetry stream each of our topics comes from
STREAM_TOPIC = {"planner": "/planner", "joints": "/joints", "status": "/status"}

#: foxglove.LogLevel
INFO, WARNING, ERROR = 2, 3, 4
TASK_PATH_PERIOD_S = 0.5  #: the travelled path is re-sent this often (a late viewer gets it too)
MAX_PATH_POINTS = 2000  #: the travelled path keeps at most this many points (then every other)
REFERENCE_POINTS = 400  #: points of the reference path


def stamp(ns: int) -> dict[str, int]:
    """A Foxglove ``time`` from nanoseconds."""
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _quaternion(rot: F64) -> dict[str, float]:
    """Unit quaternion {x, y, z, w} of a rotation matrix (Shepperd's method)."""
    m = rot
    tr = float(m[0, 0] + m[1, 1] + m[2, 2])
    if tr > 0.0:
        k = 2.0 * math.sqrt(tr + 1.0)
        w, x, y, z = 0.25 * k, (m[2, 1] - m[1, 2]) / k, (m[0, 2] - m[2, 0]) / k, (m[1, 0] - m[0, 1]) / k
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        k = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        w, x, y, z = (m[2, 1] - m[1, 2]) / k, 0.25 * k, (m[0, 1] + m[1, 0]) / k, (m[0, 2] + m[2, 0]) / k
    elif m[1, 1] > m[2, 2]:
        k = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        w, x, y, z = (m[0, 2] - m[2, 0]) / k, (m[0, 1] + m[1, 0]) / k, 0.25 * k, (m[1, 2] + m[2, 1]) / k
    else:
        k = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        w, x, y, z = (m[1, 0] - m[0, 1]) / k, (m[0, 2] + m[2, 0]) / k, (m[1, 2] + m[2, 1]) / k, 0.25 * k
    return {"x": float(x), "y": float(y), "z": float(z), "w": float(w)}


IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}


@dataclass
class TaskView:
    """The end effector in space: forward kinematics and the reference path, in metres.

    Args:
        placement: joint positions [rad] → the end effector's 4×4 homogeneous transform in the
            robot base [m] (:meth:`controller.robot.RobotModel.frame_placement`).
        reference_q: joint positions along the reference path, shape (k, n) [rad].
        description: the robot's URDF, joint names and link chain
            (:class:`controller.ros2.robot.RobotDescription`); None: ``/tf`` is ``world → ee``.
    """

    placement: Callable[[Sequence[float]], F64]
    reference_q: F64
    description: Any = None
    reference: list[dict[str, float]] = field(init=False)

    def __post_init__(self) -> None:
        self.reference = [self.point(q) for q in self.reference_q]

    def point(self, q: Sequence[float]) -> dict[str, float]:
        """The end effector's position {x, y, z} [m]."""
        m = self.placement(q)
        return {"x": float(m[0, 3]), "y": float(m[1, 3]), "z": float(m[2, 3])}

    def pose(self, q: Sequence[float]) -> dict[str, Any]:
        """A ``foxglove.Pose`` of the end effector."""
        m = self.placement(q)
        return {
            "position": {"x": float(m[0, 3]), "y": float(m[1, 3]), "z": float(m[2, 3])},
            "orientation": _quaternion(m[:3, :3]),
        }

    @property
    def joint_names(self) -> list[str] | None:
        return None if self.description is None else list(self.description.joint_names)

    def transforms(self, ns: int, q: Sequence[float], pose: dict[str, Any]) -> list[dict[str, Any]]:
        """``foxglove.FrameTransform``s of the whole link chain (``world → ee`` without a description)."""
        chain = None if self.description is None else self.description.transforms(q)
        if chain is None:
            return [
                {
                    "timestamp": stamp(ns),
                    "parent_frame_id": "world",
                    "child_frame_id": "ee",
                    "translation": pose["position"],
                    "rotation": pose["orientation"],
                }
            ]
        return [
            {
                "timestamp": stamp(ns),
                "parent_frame_id": parent,
                "child_frame_id": child,
                "translation": dict(zip("xyz", t, strict=True)),
                "rotation": dict(zip("xyzw", r, strict=True)),
            }
            for parent, child, t, r in chain
        ]

    @classmethod
    def of(cls, robot: Any, joint_path: Any, description: Any = None) -> TaskView:
        """From a :class:`controller.robot.RobotModel`, a tabulated joint path and optionally the
        robot's :class:`controller.ros2.robot.RobotDescription`."""
        s = np.linspace(0.0, 1.0, REFERENCE_POINTS)
        q = np.asarray(joint_path.values(s, order=0)[0], dtype=np.float64)
        return cls(
            placement=lambda qq: np.asarray(robot.frame_placement(np.asarray(qq, dtype=np.float64))),
            reference_q=q,
            description=description,
        )


def _entity(ns: int, ent_id: str, lines: list[dict[str, Any]]) -> dict[str, Any]:
    # foxglove.SceneEntity's JSON Schema marks every field required: the empty arrays stay
    return {
        "timestamp": stamp(ns),
        "frame_id": "world",
        "id": ent_id,
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": False,
        "metadata": [],
        "arrows": [],
        "cubes": [],
        "spheres": [],
        "cylinders": [],
        "lines": lines,
        "triangles": [],
        "texts": [],
        "models": [],
    }


def _line(points: list[dict[str, float]], rgba: tuple[float, float, float, float], thickness: float) -> dict[str, Any]:
    return {
        "type": 0,
        "pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": IDENTITY},
        "thickness": thickness,
        "scale_invariant": True,
        "points": points,
        "color": dict(zip("rgba", rgba, strict=True)),
        "colors": [],
        "indices": [],
    }


def scene(ns: int, reference: list[dict[str, float]], travelled: list[dict[str, float]]) -> dict[str, Any]:
    """``foxglove.SceneUpdate``: the reference path (grey) and the path travelled (blue), LINE_STRIPs."""
    return {
        "deletions": [],
        "entities": [
            _entity(ns, "reference", [_line(reference, (0.6, 0.6, 0.6, 1.0), 2.0)] if len(reference) > 1 else []),
            _entity(ns, "travelled", [_line(travelled, (0.12, 0.47, 0.71, 1.0), 4.0)] if len(travelled) > 1 else []),
        ],
    }


def log_message(ns: int, level: int, text: str, name: str) -> dict[str, Any]:
    """``foxglove.Log`` (all six fields are required by its schema)."""
    return {"timestamp": stamp(ns), "level": level, "message": text, "name": name, "file": "", "line": 0}


def joint_states(ns: int, joints: dict[str, Any], names: Sequence[str] | None = None) -> dict[str, Any] | None:
    """``foxglove.JointStates`` of a joints payload (``names``: the URDF's, else ``q1`` … ``qn``;
    effort left out: the drives measure current, not torque)."""
    q = joints.get("q")
    if not isinstance(q, list):
        return None
    qd = joints.get("qd") if isinstance(joints.get("qd"), list) else None
    if names is None or len(names) != len(q):
        names = [f"q{i + 1}" for i in range(len(q))]
    out = []
    for i, x in enumerate(q):
        j: dict[str, Any] = {"name": names[i]}
        if isinstance(x, float | int) and math.isfinite(x):
            j["position"] = float(x)
        if qd is not None and i < len(qd) and isinstance(qd[i], float | int) and math.isfinite(qd[i]):
            j["velocity"] = float(qd[i])
        out.append(j)
    return {"timestamp": stamp(ns), "joints": out}


class Translator:
    """Telemetry samples → channel messages (see the module table).

    Args:
        name: the ``name`` of the ``/log`` lines (e.g. ``ebplan/tetis``).
        task: forward kinematics for ``/task_path``, ``/ee_pose``, ``/tf`` (None: left out).
        scene_period_s: the path travelled so far is sent this often (run time) [s].
        derived_period_s: ``/joint_states``, ``/ee_pose`` and ``/tf`` at most this often (run
            time; 0: with every joints sample) [s]. ``/joints`` always has every sample.
    """

    def __init__(
        self,
        name: str,
        task: TaskView | None = None,
        scene_period_s: float = TASK_PATH_PERIOD_S,
        derived_period_s: float = 0.0,
    ) -> None:
        self.name = name
        self.task = task
        self.scene_period_s = scene_period_s
        self.derived_period_s = derived_period_s
        self._last_derived_t = -math.inf
        self.travelled: list[dict[str, float]] = []
        self._stride = 1
        self._joints_seen = 0
        self._last_scene_t = -math.inf
        self._last_status: tuple[Any, Any] | None = None

    @property
    def topics(self) -> dict[str, str]:
        """The topics this translator writes, with their schema names."""
        if self.task is None:
            skip: tuple[str, ...] = TASK_TOPICS
        else:
            skip = () if self.task.description is not None else ("/robot_description",)
        return {k: v for k, v in TOPICS.items() if k not in skip}

    def start(self, ns: int) -> list[tuple[str, dict[str, Any]]]:
        """What goes out before the first sample: the reference path and the URDF."""
        if self.task is None:
            return []
        return [("/task_path", scene(ns, self.task.reference, [])), *self.description(ns)]

    def description(self, ns: int) -> list[tuple[str, dict[str, Any]]]:
        """The URDF on ``/robot_description`` (a live view re-sends it: nothing is latched)."""
        if self.task is None or self.task.description is None:
            return []
        return [("/robot_description", {"data": self.task.description.urdf})]

    def log(self, ns: int, level: int, text: str) -> list[tuple[str, dict[str, Any]]]:
        """A ``/log`` line of the tool's own (e.g. "recording started")."""
        return [("/log", log_message(ns, level, text, self.name))]

    def sample(self, stream: str, payload: dict[str, Any], ns: int) -> list[tuple[str, dict[str, Any]]]:
        """The messages of one telemetry sample received (or recorded) at ``ns``."""
        topic = STREAM_TOPIC.get(stream)
        if topic is None:
            return []
        props = schemas.EBPLAN[TOPICS[topic]]["properties"]
        msg = schemas.finite_fields(payload, props)
        if "t" not in msg:
            return []
        out: list[tuple[str, dict[str, Any]]] = [(topic, msg)]
        if stream == "joints":
            t = float(msg["t"])
            if t < self._last_derived_t:  # a new run (or the daemon's clock after one): start again
                self._last_derived_t = self._last_scene_t = -math.inf
            if t - self._last_derived_t < self.derived_period_s * (1.0 - 1e-9):
                return out
            self._last_derived_t = t
            js = joint_states(ns, msg, None if self.task is None else self.task.joint_names)
            if js is not None:
                out.append(("/joint_states", js))
            if self.task is not None and isinstance(msg.get("q"), list):
                out.extend(self._task_messages(self.task, ns, msg))
        elif stream == "status":
            key = (msg.get("state"), msg.get("message"))
            if key != self._last_status:
                self._last_status = key
                out.append(("/log", self._status_log(ns, msg)))
        return out

    def task_messages(self, payload: dict[str, Any], ns: int) -> list[tuple[str, dict[str, Any]]]:
        """Only the task-space messages of a joints payload (e.g. of samples that came before the
        kinematics were known)."""
        msg = schemas.finite_fields(payload, schemas.JOINTS["properties"])
        if self.task is None or not isinstance(msg.get("q"), list) or "t" not in msg:
            return []
        return self._task_messages(self.task, ns, msg)

    def _status_log(self, ns: int, msg: dict[str, Any]) -> dict[str, Any]:
        state = str(msg.get("state", "?"))
        text = f"{state} at t = {float(msg['t']):.2f} s"
        if msg.get("message"):
            text += f": {msg['message']}"
        if msg.get("faults"):
            text += f" (faults: {', '.join(str(f) for f in msg['faults'])})"
        level = WARNING if state == "stopping" and msg.get("message") else INFO
        return log_message(ns, level, text, self.name)

    def _task_messages(self, task: TaskView, ns: int, msg: dict[str, Any]) -> list[tuple[str, dict[str, Any]]]:
        pose = task.pose(msg["q"])
        out: list[tuple[str, dict[str, Any]]] = [
            ("/ee_pose", {"timestamp": stamp(ns), "frame_id": "world", "pose": pose}),
            ("/tf", {"transforms": task.transforms(ns, msg["q"], pose)}),
        ]
        self._joints_seen += 1
        if self._joints_seen % self._stride == 0:
            self.travelled.append(pose["position"])
            if len(self.travelled) > MAX_PATH_POINTS:  # keep the whole run, coarser
                self.travelled = self.travelled[::2]
                self._stride *= 2
        t = float(msg["t"])
        if t - self._last_scene_t >= self.scene_period_s:
            self._last_scene_t = t
            out.append(("/task_path", scene(ns, task.reference, list(self.travelled))))
        return out

    def finish(self, ns: int) -> list[tuple[str, dict[str, Any]]]:
        """The last word: the whole path travelled."""
        if self.task is None or not self.travelled:
            return []
        return [("/task_path", scene(ns, self.task.reference, list(self.travelled)))]
