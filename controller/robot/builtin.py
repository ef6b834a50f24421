"""Built-in robots of the thesis: ``one-joint``, ``rr-planar`` and ``tetis``.

one-joint (§3.3; the thesis gives no physical data, its examples use the linearized model)
    A uniform 1 kg rod of 0.5 m on one revolute joint: DH a = 0.5 m, COM at 0.25 m,
    I_com,zz = m·L²/12 = 0.02083 kg·m², so the joint sees m·L²/3 = 0.08333 kg·m².  The joint
    axis z0 is vertical and gravity is along it (g = [0, 0, −9.81]), so the motion is in a
    horizontal plane and g(q) = 0: the torque is purely inertial, as in the thesis's unit-mass
    double integrator.  Direct drive (G = 1, Jm = 0), no friction, rated torque 10 N·m.
    Task vector [x, y] of the rod tip [m].

rr-planar (§4.3.1 = Siciliano et al. example 7.2)
    a1 = a2 = 1 m, l1 = l2 = 0.5 m, m_l = 50 kg, I_l = 10 kg·m², k_r = 1, m_m = 5 kg,
    I_m = 0.01 kg·m².  Siciliano's model (eq. 7.82, Fig. 7.5): motor i is mounted on link i−1
    at joint i, so the stator mass of motor 2 (5 kg) is a point mass on link 1 at joint 2
    (the origin of DH frame 1) and motor 1 sits on the fixed base (no dynamic effect).  The
    rotor of motor 2 turns at q̇1 + k_r2·q̇2; with k_r2 = 1 that is link 2's absolute rate, so
    it is exactly a massless 0.01 kg·m² disc on link 2 at the joint-2 axis (giving Siciliano's
    I_m2 in b11, k_r2·I_m2 in b12 and k_r2²·I_m2 in b22 — Pinocchio's armature would miss the
    first two).  Rotor 1: armature k_r1²·I_m1 = 0.01 kg·m².  Link inertia tensor about the COM:
    diag(0.1, 10, 10) kg·m² (a bar along x; only I_zz matters in the plane).  Siciliano's arm
    moves in the vertical plane with gravity along −y0, g = [0, −9.81, 0]; we keep that (the
    computed-torque controller compensates it; the thesis's energy is the linearized one, so
    gravity does not change the thesis's v values).  ``with_gravity`` gives the other choice.
    No friction; no rated torque is given (``inf``).  Task vector [x, y] [m].
    The thesis's unmodelled payload (+10 kg, +12.2 kg·m² on link 2) is :func:`rr_planar_payload`
    — put at link 2's centre of mass (l2 = 0.5 m), the only position the thesis's wording allows.

tetis (Appendix B)
    DH table B.1 with a4 = E5 = 0.16725 m and d4 = −M5 = −0.057 m of the mdl_tetis listing (the
    table rounds a4 to 0.167; §4.3.2 says link 4 is 167.25 mm); masses, COMs and inertias
    B.1–B.4 with the listing's masses (0.687, 0.58671, 0.55646, 0.25696 kg); G = 100;
    Jm = 0.067e-4 kg·m² (joints 1, 2) and 0.029e-4 kg·m² (joints 3, 4) → armature Jm·G² =
    0.067 / 0.029 kg·m².  Those armatures equal the catalogue output-side inertia of the
    Harmonic Drive FHA-C mini actuators FHA-11C-100 (0.067 kg·m²) and FHA-8C-100
    (0.029 kg·m²), which identifies the actuators (their masses, 0.62 and 0.40 kg, also fit the
    link masses that include the next motor).  Rated torques (not in the thesis) are therefore
    those actuators' allowable continuous torques: [4.2, 4.2, 2.0, 2.0] N·m (maximum torques
    11 / 4.8 N·m); the §4.3.3 "30 % of rated torque" Coulomb friction is then
    [1.26, 1.26, 0.60, 0.60] N·m (:func:`tetis_friction`).  Base z0 is vertical (joint 1 turns
    about it), g = [0, 0, −9.81].  mdl_tetis has friction = 0 → no friction by default.
    Task vector [x, y, z] of the DH frame 4 origin in the base frame [mm] and φ = q2 + q3 + q4
    [rad] (the end-effector pitch about the parallel axes z1 ∥ z2 ∥ z3 of joints 2–4; the
    thesis's paths hold it at 0).  The 200 g unmodelled payload of §4.3.2 is
    :func:`tetis_payload`: a point mass at the DH frame 4 origin (the task point).

Tetis kinematic convention, checked against the thesis numbers
    Plain standard DH of Table B.1 / mdl_tetis, no joint offsets, no base transform, joint
    angles as printed.  (With θ1 = 0, α1 = π/2 makes z1 = −y0, so d4 = −57 mm along z3 ∥ z1
    puts the wrist at y0 = +57 mm: the printed path's constant y = 57.)
    * Table 4.1 Fourier joint path with θ1 = 0 (phase ωt over one period): the traced curve
      lies in the plane y = 57.000 mm, its centre is (500, −67) in x–z to < 1 mm and
      |q2+q3+q4| < 1e-3 rad all along (the 4th task entry is 0) — exactly the printed centre
      (500, 57, −67).  Its radius is 75 ± 2 mm, not the 50 mm printed in §4.3.2 (50 mm is the
      radius of the §5.2 experiment's circle; the §4.3.2 fit is of a 75 mm one).  At t = 0 it
      is the top point (499.2, 57, 9.2) mm.
    * §4.3.4 q0 = [0.1073, −0.4427, 1.806, −1.361]: task(q0) = [493.76, 110.51, 83.48,
      0.0023] vs f_p(0) = [500, 57, 83, 0].  z and φ agree (0.5 mm, 2.3 mrad); x, y do not,
      because of θ1: with θ1 = 0 and the same q2..q4 the point is [502.75, 57.00, 83.48,
      0.0023], 2.8 mm from f_p(0).  No joint-sign, offset or base convention that keeps the
      Fourier centre at (500, 57, −67) maps θ1 = 0.1073 rad to y = 57 mm (reaching
      (500, 57) at r ≈ 503 mm needs θ1 = 0 with the 57 mm lateral offset, or
      atan(57/500) = 0.1135 rad without it).  We therefore keep plain DH and read the
      thesis's q0 as a start 54 mm off the path that the kinematic controller pulls in.
      IK of f_p(0) from q0 gives q = [0.0000, −0.4448, 1.8193, −1.3745] (unit-tested).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from controller.robot.dh import DHLink, DHRobot, build_model, combine_bodies
from controller.robot.model import RobotModel, TaskSpec

__all__ = [
    "BUILTIN_NAMES",
    "TETIS_RATED_TORQUE",
    "builtin",
    "builtin_spec",
    "from_dh",
    "one_joint_spec",
    "rr_planar_payload",
    "rr_planar_spec",
    "task_spec_for",
    "tetis_friction",
    "tetis_payload",
    "tetis_spec",
]

#: Rated (allowable continuous) joint torques of Tetis [N·m]: FHA-11C-100 ×2, FHA-8C-100 ×2.
TETIS_RATED_TORQUE = (4.2, 4.2, 2.0, 2.0)

_PI = float(np.pi)


def one_joint_spec() -> DHRobot:
    """DH description of the one-joint robot (1 kg, 0.5 m uniform rod, horizontal plane)."""
    m, length = 1.0, 0.5
    izz = m * length * length / 12.0
    link = DHLink(
        a=length,
        alpha=0.0,
        d=0.0,
        mass=m,
        com=np.array([-length / 2.0, 0.0, 0.0]),
        inertia=np.diag([1e-6, izz, izz]),
        jm=0.0,
        gear=1.0,
        rated_torque=10.0,
        name="link1",
    )
    return DHRobot(name="one-joint", links=(link,), gravity=np.array([0.0, 0.0, -9.81]))


def rr_planar_spec() -> DHRobot:
    """DH description of Siciliano's example 7.2 arm (see the module docstring)."""
    a, lc, m_l, i_l, m_m, i_m, k_r = 1.0, 0.5, 50.0, 10.0, 5.0, 0.01, 1.0
    i_bar = np.diag([0.1, i_l, i_l])
    zero3 = np.zeros((3, 3))
    # link 1 + stator of motor 2 (point mass at the DH frame 1 origin = joint 2)
    m1, c1, i1 = combine_bodies([(m_l, (-(a - lc), 0.0, 0.0), i_bar), (m_m, (0.0, 0.0, 0.0), zero3)])
    # link 2 + rotor of motor 2 (massless disc on the joint-2 axis, 1 m behind DH frame 2)
    rotor = np.diag([i_m / 2.0, i_m / 2.0, i_m])
    m2, c2, i2 = combine_bodies([(m_l, (-(a - lc), 0.0, 0.0), i_bar), (0.0, (-a, 0.0, 0.0), rotor)])
    link1 = DHLink(a=a, alpha=0.0, d=0.0, mass=m1, com=c1, inertia=i1, jm=i_m, gear=k_r, name="link1")
    link2 = DHLink(a=a, alpha=0.0, d=0.0, mass=m2, com=c2, inertia=i2, jm=0.0, gear=k_r, name="link2")
    return DHRobot(name="rr-planar", links=(link1, link2), gravity=np.array([0.0, -9.81, 0.0]))


def _inertia_gmm2(values: tuple[float, ...]) -> np.ndarray:
    """3x3 symmetric inertia from the thesis's g·mm² row-major listing → kg·m²."""
    return np.array(values, dtype=np.float64).reshape(3, 3) / 1e9


def tetis_spec() -> DHRobot:
    """DH description of Tetis (Appendix B, mdl_tetis listing; see the module docstring)."""
    e3, e4, e5, m5 = 0.320, 0.225, 0.16725, 0.057
    g_ratio = 100.0
    inertias = (
        _inertia_gmm2((444442.46, -493.15, 38.88, -493.15, 351453.26, 16515.24, 38.88, 16515.24, 480951.05)),
        _inertia_gmm2((193184.65, -201.05, -9038.46, -201.05, 5776891.08, 16.52, -9038.46, 16.52, 5779194.58)),
        _inertia_gmm2((198271.88, -260.27, -187130.34, -260.27, 2491276.83, 10.21, -187130.34, 10.21, 2477820.78)),
        _inertia_gmm2((401293.05, 51869.93, 203652.40, 51869.93, 1010541.25, 16459.43, 203652.40, 16459.43, 745681.16)),
    )
    coms = ((0.0, 0.0, 0.00534), (-0.04776, 0.0, -0.05023), (-0.02833, 0.0, -0.005), (-0.06489, -0.002, 0.03115))
    masses = (0.687, 0.58671, 0.55646, 0.25696)
    jms = (0.067e-4, 0.067e-4, 0.029e-4, 0.029e-4)
    geometry = ((0.0, _PI / 2.0, 0.0), (e3, 0.0, 0.0), (e4, 0.0, 0.0), (e5, -_PI / 2.0, -m5))
    links = tuple(
        DHLink(
            a=a,
            alpha=al,
            d=d,
            mass=masses[i],
            com=np.array(coms[i]),
            inertia=inertias[i],
            jm=jms[i],
            gear=g_ratio,
            rated_torque=TETIS_RATED_TORQUE[i],
            name=f"link{i + 1}",
        )
        for i, (a, al, d) in enumerate(geometry)
    )
    return DHRobot(name="tetis", links=links, gravity=np.array([0.0, 0.0, -9.81]))


_SPECS: dict[str, Callable[[], DHRobot]] = {
    "one-joint": one_joint_spec,
    "rr-planar": rr_planar_spec,
    "tetis": tetis_spec,
}

#: Names accepted by :func:`builtin`.
BUILTIN_NAMES = tuple(_SPECS)

_TASKS: dict[str, TaskSpec] = {
    "one-joint": TaskSpec(frame="ee", axes=(0, 1), scale=1.0),
    "rr-planar": TaskSpec(frame="ee", axes=(0, 1), scale=1.0),
    "tetis": TaskSpec(frame="ee", axes=(0, 1, 2), scale=1000.0, angle_joints=(1, 2, 3)),
}


def builtin_spec(name: str) -> DHRobot:
    """The DH description of a built-in robot (``one-joint``, ``rr-planar``, ``tetis``)."""
    try:
        return _SPECS[name]()
    except KeyError:
        raise ValueError(f"unknown robot {name!r}; built-ins: {', '.join(BUILTIN_NAMES)}") from None


def task_spec_for(name: str) -> TaskSpec:
    """The task-vector definition of a built-in robot."""
    builtin_spec(name)
    return _TASKS[name]


def from_dh(spec: DHRobot, task: TaskSpec | None = None) -> RobotModel:
    """A :class:`RobotModel` built from a DH description (friction, rated torque from it)."""
    return RobotModel(
        build_model(spec),
        name=spec.name,
        viscous=[link.viscous for link in spec.links],
        coulomb=[link.coulomb for link in spec.links],
        rated_torque=[link.rated_torque for link in spec.links],
        task=task,
    )


def builtin(name: str) -> RobotModel:
    """A built-in robot model by name: ``one-joint``, ``rr-planar`` or ``tetis``."""
    return from_dh(builtin_spec(name), task_spec_for(name))


def rr_planar_payload(mass: float = 10.0, inertia_zz: float = 12.2) -> RobotModel:
    """rr-planar with the thesis's unmodelled load on link 2 (+10 kg, +12.2 kg·m² at its COM)."""
    inertia = np.diag([0.0, inertia_zz, inertia_zz])
    return builtin("rr-planar").with_payload(mass, (-0.5, 0.0, 0.0), inertia)


def tetis_payload(mass: float = 0.2, base: RobotModel | None = None) -> RobotModel:
    """Tetis (or ``base``) with a point payload [kg] at the end effector (DH frame 4 origin)."""
    robot = builtin("tetis") if base is None else base
    return robot.with_payload(mass, (0.0, 0.0, 0.0))


def tetis_friction(fraction: float = 0.3, base: RobotModel | None = None, coulomb_velocity: float = 0.0) -> RobotModel:
    """Tetis (or ``base``) with Coulomb friction = ``fraction`` × rated torque (§4.3.3)."""
    robot = builtin("tetis") if base is None else base
    return robot.with_friction(coulomb=fraction * np.asarray(TETIS_RATED_TORQUE), coulomb_velocity=coulomb_velocity)
