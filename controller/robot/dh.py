"""Standard Denavit–Hartenberg link descriptions and their Pinocchio build.

Convention (Siciliano et al., *Robotics*, §2.8; Robotics Toolbox ``'standard'``): the
homogeneous transform from DH frame ``i-1`` to DH frame ``i`` is

    A_i(q_i) = Rz(q_i + θ_offset_i) · Tz(d_i) · Tx(a_i) · Rx(α_i)

Joint ``i`` rotates about ``z_{i-1}``.  Each link's inertial data (mass, centre of mass,
inertia tensor about the centre of mass) is expressed in its own DH frame ``i``, as in the
thesis's Appendix B and the Robotics Toolbox ``Link`` object.

Pinocchio build (``docs/planner-anchors.md`` §6): a chain of ``JointModelRZ``.  Joint 1 is
placed at the base frame (DH frame 0) rotated by ``Rz(θ_offset_1)``; joint ``i+1`` is placed in
joint ``i``'s frame at ``X_i · Rz(θ_offset_{i+1})`` with ``X_i = Tz(d_i) Tx(a_i) Rx(α_i)``;
link ``i``'s inertia is attached to joint ``i`` at ``X_i`` and an operational frame
``frame{i}`` (1-based) is the DH frame ``i``.  So the Pinocchio joint angle is ``q_i`` and the DH
angle is ``θ_i = q_i + θ_offset_i``.

Actuators: the rotor inertia reflected to the joint, ``Jm·G²`` [kg·m²], goes into
``model.armature`` (Pinocchio's RNEA, CRBA and ABA all include it).  This is the usual
"armature" approximation: the gyroscopic coupling ``G·Jm`` between a rotor and the links before
it (Siciliano eq. 7.22) is neglected — for the thesis's robots it is either exactly zero
(Tetis, rotors counted in the armature only, as the Robotics Toolbox does) or modelled
explicitly (``rr-planar``, see ``builtin.py``).  Friction is **not** given to Pinocchio (its
RNEA ignores it): the joint-side viscous coefficient ``B`` [N·m·s/rad] and Coulomb torque
``Tc`` [N·m] are kept in our own arrays (:class:`controller.robot.model.RobotModel`).  Unlike the
Robotics Toolbox, whose ``B`` and ``Tc`` are motor-side values scaled by ``G²`` and ``G``, the
values here are already referred to the joint (output) side.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

__all__ = [
    "DHLink",
    "DHRobot",
    "FloatArray",
    "build_model",
    "combine_bodies",
    "dh_transform",
    "link_placement",
]


def _vec3(x: ArrayLike) -> FloatArray:
    v = np.asarray(x, dtype=np.float64).reshape(3).copy()
    v.setflags(write=False)
    return v


def _mat3(x: ArrayLike) -> FloatArray:
    m = np.asarray(x, dtype=np.float64).reshape(3, 3).copy()
    m.setflags(write=False)
    return m


@dataclass(frozen=True, eq=False)
class DHLink:
    """One revolute link in standard DH form, with its inertial and actuator data.

    Attributes:
        a: link length a_i [m].
        alpha: link twist α_i [rad].
        d: link offset d_i [m].
        theta_offset: constant added to the joint angle, θ_i = q_i + theta_offset [rad].
        mass: link mass [kg] (whatever the link carries: stator of the next motor, etc.).
        com: centre of mass in DH frame i [m], shape (3,).
        inertia: inertia tensor about the centre of mass, axes of DH frame i [kg·m²], (3, 3).
        jm: rotor inertia at the motor shaft [kg·m²].
        gear: gear ratio G (motor turns per joint turn) [-].
        viscous: joint-side viscous friction coefficient B [N·m·s/rad].
        coulomb: joint-side Coulomb friction torque Tc [N·m].
        rated_torque: joint-side rated (continuous) torque [N·m]; ``inf`` when unknown.
        name: link name used for frames and URDF links.
    """

    a: float
    alpha: float
    d: float
    theta_offset: float = 0.0
    mass: float = 0.0
    com: FloatArray = field(default_factory=lambda: _vec3((0.0, 0.0, 0.0)))
    inertia: FloatArray = field(default_factory=lambda: _mat3(np.zeros((3, 3))))
    jm: float = 0.0
    gear: float = 1.0
    viscous: float = 0.0
    coulomb: float = 0.0
    rated_torque: float = float("inf")
    name: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "com", _vec3(self.com))
        object.__setattr__(self, "inertia", _mat3(self.inertia))
        if self.mass < 0.0:
            raise ValueError(f"link mass must be >= 0, got {self.mass}")
        if not np.allclose(self.inertia, self.inertia.T, rtol=0.0, atol=1e-15):
            raise ValueError("link inertia must be symmetric")

    @property
    def armature(self) -> float:
        """Rotor inertia reflected to the joint, Jm·G² [kg·m²]."""
        return self.jm * self.gear * self.gear


@dataclass(frozen=True, eq=False)
class DHRobot:
    """A serial revolute robot given by a DH table.

    Attributes:
        name: robot name.
        links: the links from the base outwards; ``len(links)`` is the number of joints.
        gravity: gravity acceleration in the base frame [m/s²], shape (3,).
    """

    name: str
    links: tuple[DHLink, ...]
    gravity: FloatArray = field(default_factory=lambda: _vec3((0.0, 0.0, -9.81)))

    def __post_init__(self) -> None:
        object.__setattr__(self, "links", tuple(self.links))
        object.__setattr__(self, "gravity", _vec3(self.gravity))
        if not self.links:
            raise ValueError("a robot needs at least one link")

    @property
    def nq(self) -> int:
        """Number of joints."""
        return len(self.links)

    def link_name(self, i: int) -> str:
        """Name of link ``i`` (0-based): its own name or ``link{i+1}``."""
        return self.links[i].name or f"link{i + 1}"


def dh_transform(theta: float, d: float, a: float, alpha: float) -> FloatArray:
    """Standard DH transform Rz(θ)·Tz(d)·Tx(a)·Rx(α), a (4, 4) homogeneous matrix [m]."""
    ct, st = np.cos(theta), np.sin(theta)
    ca, sa = np.cos(alpha), np.sin(alpha)
    return np.array(
        [
            [ct, -st * ca, st * sa, a * ct],
            [st, ct * ca, -ct * sa, a * st],
            [0.0, sa, ca, d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def _rx(alpha: float) -> FloatArray:
    c, s = np.cos(alpha), np.sin(alpha)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rz(theta: float) -> FloatArray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def link_placement(link: DHLink) -> pin.SE3:
    """X_i = Tz(d)·Tx(a)·Rx(α): DH frame i seen from joint i's (rotated) frame."""
    return pin.SE3(_rx(link.alpha), np.array([link.a, 0.0, link.d]))


def combine_bodies(
    bodies: Sequence[tuple[float, ArrayLike, ArrayLike]],
) -> tuple[float, FloatArray, FloatArray]:
    """Lump rigid bodies expressed in one frame into one.

    Args:
        bodies: ``(mass [kg], com (3,) [m], inertia about that com (3, 3) [kg·m²])`` tuples,
            all in the same frame.  Massless bodies (pure rotational inertia) are allowed.

    Returns:
        ``(mass, com, inertia about the combined com)`` in the same frame.
    """
    total = pin.Inertia.Zero()
    for m, c, inertia in bodies:
        total += pin.Inertia(
            float(m), np.asarray(c, dtype=np.float64).reshape(3), np.asarray(inertia, dtype=np.float64).reshape(3, 3)
        )
    return float(total.mass), np.array(total.lever), np.array(total.inertia)


def build_model(robot: DHRobot) -> pin.Model:
    """Build the Pinocchio model of a DH robot.

    Joints are ``JointModelRZ`` named ``joint{i}``; bodies carry the link inertias; operational
    frames ``frame{i}`` (i = 1..n) are the DH frames and ``ee`` is DH frame n.
    ``model.armature`` holds Jm·G², ``model.gravity`` the robot's gravity; position limits are
    ±∞ and ``model.effortLimit`` holds the rated torques (``inf`` where unknown).
    Friction is not stored in the Pinocchio model (see the module docstring).
    """
    model = pin.Model()
    model.name = robot.name
    parent = 0
    parent_frame = 0
    prev_x = pin.SE3.Identity()
    armature = np.zeros(robot.nq)
    for i, link in enumerate(robot.links):
        joint_placement = prev_x * pin.SE3(_rz(link.theta_offset), np.zeros(3))
        jid = model.addJoint(parent, pin.JointModelRZ(), joint_placement, f"joint{i + 1}")
        x_i = link_placement(link)
        model.appendBodyToJoint(jid, pin.Inertia(link.mass, link.com, link.inertia), x_i)
        jframe = model.addJointFrame(jid, parent_frame)
        body = model.addBodyFrame(robot.link_name(i), jid, pin.SE3.Identity(), jframe)
        parent_frame = model.addFrame(pin.Frame(f"frame{i + 1}", jid, body, x_i, pin.FrameType.OP_FRAME))
        armature[i] = link.armature
        parent = jid
        prev_x = x_i
    last = model.frames[parent_frame]
    model.addFrame(pin.Frame("ee", last.parentJoint, parent_frame, last.placement, pin.FrameType.OP_FRAME))
    model.armature = armature
    model.gravity = pin.Motion(robot.gravity, np.zeros(3))
    model.lowerPositionLimit = np.full(robot.nq, -np.inf)
    model.upperPositionLimit = np.full(robot.nq, np.inf)
    model.effortLimit = np.array([link.rated_torque for link in robot.links])
    return model
