"""Load a URDF robot into a :class:`~controller.robot.model.RobotModel`.

The kinematics and link inertias come from ``pin.buildModelFromUrdf``.  The actuator and
friction data that Pinocchio does not use are read from the same file (layout of
:mod:`controller.robot.urdf_export`): per joint ``<dynamics damping friction>`` → viscous [N·m·s/rad]
and Coulomb [N·m] friction, ``<limit effort>`` → rated torque [N·m] (0 → unknown, ``inf``), and
``<transmission>`` ``<mechanicalReduction>`` G and ``<rotorInertia>`` Jm [kg·m²] → armature
Jm·G².  Any of them missing means 0 (G: 1; rated torque: ``inf``).  The only I/O of this
package is reading the URDF file here.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from importlib import resources
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from controller.robot.model import RobotModel, TaskSpec

__all__ = ["builtin_urdf", "builtin_urdf_path", "load_urdf"]


def _float(elem: ET.Element | None, attr: str | None, default: float) -> float:
    if elem is None:
        return default
    text = elem.get(attr) if attr is not None else elem.text
    return default if text is None or not text.strip() else float(text)


def load_urdf(
    path: str | Path,
    *,
    name: str | None = None,
    gravity: ArrayLike = (0.0, 0.0, -9.81),
    task: TaskSpec | None = None,
    link_frames: Sequence[str] | None = None,
    coulomb_velocity: float = 0.0,
) -> RobotModel:
    """Build a :class:`RobotModel` from a URDF file of a fixed-base revolute chain.

    Args:
        path: URDF file.
        name: robot name (default: the URDF's ``<robot name>``).
        gravity: gravity acceleration in the base frame [m/s²], shape (3,).
        task: task-vector definition (default: [x, y, z] of frame ``ee`` in metres).
        link_frames: frames in which link inertial data are given (default ``frame1``..).
        coulomb_velocity: tanh smoothing velocity of the Coulomb friction [rad/s] (0: sign).
    """
    path = Path(path)
    model = pin.buildModelFromUrdf(str(path))
    root = ET.parse(path).getroot()
    joints = {j.get("name"): j for j in root.findall("joint")}
    gears: dict[str, tuple[float, float]] = {}
    for tr in root.findall("transmission"):
        jel = tr.find("joint")
        act = tr.find("actuator")
        if jel is None or act is None:
            continue
        gear = _float(act.find("mechanicalReduction"), None, 1.0)
        jm = _float(act.find("rotorInertia"), None, 0.0)
        gears[str(jel.get("name"))] = (gear, jm)
    n = int(model.nq)
    viscous, coulomb, rated, armature = (np.zeros(n) for _ in range(4))
    for jid in range(1, model.njoints):
        jname = str(model.names[jid])
        idx = int(model.joints[jid].idx_v)
        jel = joints.get(jname)
        if jel is not None:
            viscous[idx] = _float(jel.find("dynamics"), "damping", 0.0)
            coulomb[idx] = _float(jel.find("dynamics"), "friction", 0.0)
            effort = _float(jel.find("limit"), "effort", 0.0)
            rated[idx] = effort if effort > 0.0 else math.inf
        gear, jm = gears.get(jname, (1.0, 0.0))
        armature[idx] = jm * gear * gear
    model.armature = armature
    model.gravity = pin.Motion(np.asarray(gravity, dtype=np.float64).reshape(3), np.zeros(3))
    if name is None:
        name = root.get("name") or str(model.name)
    model.name = name
    return RobotModel(
        model,
        name=name,
        viscous=viscous,
        coulomb=coulomb,
        rated_torque=rated,
        task=task,
        link_frames=link_frames,
        coulomb_velocity=coulomb_velocity,
    )


def builtin_urdf_path(name: str) -> Path:
    """Path of the packaged URDF of a built-in robot (``rr-planar`` or ``tetis``)."""
    ref = resources.files("controller.robot").joinpath("urdf", f"{name}.urdf")
    path = Path(str(ref))
    if not path.is_file():
        raise ValueError(f"no packaged URDF for robot {name!r}")
    return path


def builtin_urdf(name: str) -> RobotModel:
    """A built-in robot loaded from its packaged URDF (gravity and task of the DH built-in)."""
    from controller.robot.builtin import builtin_spec, task_spec_for

    spec = builtin_spec(name)
    return load_urdf(builtin_urdf_path(name), name=name, gravity=spec.gravity, task=task_spec_for(name))
