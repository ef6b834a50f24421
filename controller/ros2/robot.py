"""The robot as ROS tools see it: the URDF text, its joint names and the TF chain of its links.

One source for all three: the URDF a configuration's robot is (``robot.urdf``, or the built-in's
URDF generated from its DH description by :func:`controller.robot.urdf_export.dh_to_urdf`). The
frames of ``/tf`` are that URDF's links, computed by Pinocchio's forward kinematics of a model
built from the same text, so Foxglove's or RViz's URDF display finds every link it draws in TF.
The chain is rooted at ``world`` (``world → <root link>``, identity: the robot base is the world
origin, as in the task-space channels) and holds every link relative to its parent link: the
joints' motion and the fixed offsets between them, the whole kinematic chain in one message.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from controller.ros2.messages import Transform

WORLD = "world"


class DescriptionError(ValueError):
    """The robot's URDF cannot be published (the message names the config key)."""


def joint_names_problem(names: Sequence[str]) -> str | None:
    """Why these joint names cannot name the joints in JointState, TF and the trace labels, or None."""
    for k, name in enumerate(names, 1):
        if not name or not name.strip():
            return f"joint {k} has no name (every joint is named in /joint_states, /tf and the trace labels)"
    dup = sorted({n for n in names if list(names).count(n) > 1})
    if dup:
        return f"joint names {dup} appear more than once"
    return None


def urdf_text(robot: Any) -> tuple[str, str]:
    """(URDF text, the config key it comes from) of a :class:`controller.config.RobotConfig`."""
    if robot.urdf:
        try:
            return Path(robot.urdf).read_text(encoding="utf-8"), "robot.urdf"
        except (OSError, UnicodeDecodeError) as exc:
            raise DescriptionError(f"robot.urdf: cannot read {robot.urdf}: {exc}") from None
    from controller.robot.builtin import builtin_spec
    from controller.robot.urdf_export import dh_to_urdf

    return dh_to_urdf(builtin_spec(robot.model)), "robot.model"


@dataclass(frozen=True)
class _Link:
    frame: int
    name: str
    parent_frame: int | None  #: None: the root link (its parent is ``world``)
    parent: str


class RobotDescription:
    """A robot's URDF, joint names and link frames; :meth:`transforms` is the TF chain at ``q``.

    Args:
        urdf: the URDF text (what ``/robot_description`` carries).
        key: the config key it comes from, for error messages (``robot.urdf``, ``robot.model``).
    """

    def __init__(self, urdf: str, key: str = "robot.urdf") -> None:
        self.urdf = urdf
        self.key = key
        try:
            self._model = pin.buildModelFromXML(urdf)
        except (RuntimeError, ValueError) as exc:
            raise DescriptionError(f"{key}: not a URDF Pinocchio can build: {exc}") from None
        if int(self._model.nq) != int(self._model.nv):
            raise DescriptionError(f"{key}: only chains of revolute or prismatic joints (nq = nv) are published")
        self._data = self._model.createData()
        self.joint_names: tuple[str, ...] = tuple(str(n) for n in list(self._model.names)[1:])
        problem = joint_names_problem(self.joint_names)
        if problem is not None:
            raise DescriptionError(f"{key}: {problem}")
        self.name = _robot_name(urdf)
        self._links = self._chain()
        names = [link.name for link in self._links]
        if len(set(names)) != len(names) or any(not n for n in names):
            raise DescriptionError(f"{key}: link names must be non-empty and unique (they are the TF frames)")
        self._plan = [self._step(link) for link in self._links]
        self._general = any(kind == "general" for kind, _ in self._plan)

    @classmethod
    def of(cls, robot: Any) -> RobotDescription:
        """From a :class:`controller.config.RobotConfig`."""
        text, key = urdf_text(robot)
        return cls(text, key)

    @property
    def nq(self) -> int:
        return int(self._model.nq)

    @property
    def frames(self) -> list[tuple[str, str]]:
        """(parent, child) of every transform :meth:`transforms` gives, root first."""
        return [(link.parent, link.name) for link in self._links]

    def _chain(self) -> list[_Link]:
        """The links (BODY frames) with their parent link, found through the frames' parents."""
        frames = self._model.frames
        is_link = [f.type == pin.FrameType.BODY for f in frames]
        links = []
        for k, frame in enumerate(frames):
            if not is_link[k]:
                continue
            parent = int(frame.parentFrame)
            while parent != 0 and not is_link[parent]:
                parent = int(frames[parent].parentFrame)
            if parent == 0 and not is_link[0]:
                if frame.name != WORLD:  # a URDF whose root link is ``world`` needs no world → world
                    links.append(_Link(k, str(frame.name), None, WORLD))
            else:
                links.append(_Link(k, str(frame.name), parent, str(frames[parent].name)))
        if not links:
            raise DescriptionError(f"{self.key}: the URDF has no link")
        return links

    def _step(self, link: _Link) -> tuple[str, Any]:
        """How :meth:`transforms` gets a link relative to its parent, cheapest first: ``const`` (both
        on the same joint: a fixed offset, computed once), ``joint`` (the child's joint moves
        relative to the parent's: parent⁻¹ · liMi · child), ``general`` (through the world placements)."""
        frames = self._model.frames
        child = frames[link.frame]
        if link.parent_frame is None:
            return "const", _xyzquat(child.placement)
        parent = frames[link.parent_frame]
        if parent.parentJoint == child.parentJoint:
            return "const", _xyzquat(parent.placement.inverse() * child.placement)
        if int(self._model.parents[child.parentJoint]) == int(parent.parentJoint):
            return "joint", (parent.placement.inverse(), int(child.parentJoint), child.placement)
        return "general", None

    def transforms(self, q: Sequence[float]) -> list[Transform] | None:
        """Every link relative to its parent at joint positions ``q`` [rad] (translation [m],
        unit quaternion x, y, z, w); None when ``q`` is not ``nq`` finite numbers (TF refuses NaN)."""
        if len(q) != self.nq or not all(isinstance(x, float | int) and math.isfinite(x) for x in q):
            return None
        qq = np.asarray(q, dtype=np.float64)
        if self._general:
            pin.framesForwardKinematics(self._model, self._data, qq)
        else:  # the joints' placements only (~3x cheaper than every frame's)
            pin.forwardKinematics(self._model, self._data, qq)
        out: list[Transform] = []
        for link, (kind, how) in zip(self._links, self._plan, strict=True):
            if kind == "const":
                t, r = how
            elif kind == "joint":
                before, joint, after = how
                t, r = _xyzquat(before * self._data.liMi[joint] * after)
            else:
                placements = self._data.oMf
                t, r = _xyzquat(placements[link.parent_frame].actInv(placements[link.frame]))
            out.append((link.parent, link.name, t, r))
        return out


def _xyzquat(placement: Any) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
    """(translation, unit quaternion x, y, z, w) of a Pinocchio SE3."""
    v = pin.SE3ToXYZQUAT(placement)
    return (float(v[0]), float(v[1]), float(v[2])), (float(v[3]), float(v[4]), float(v[5]), float(v[6]))


def _robot_name(urdf: str) -> str:
    try:
        return ET.fromstring(urdf).get("name") or ""
    except ET.ParseError:
        return ""
