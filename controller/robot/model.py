"""`RobotModel`: rigid-body dynamics (Pinocchio), joint friction and the task map of a robot.

Dynamics (SI units, ``n = nq`` joints; every vector argument has shape (n,)):

    τ = M(q) q̈ + C(q, q̇) q̇ + g(q) + τ_f(q̇)

where ``M`` includes the reflected rotor inertia ``Jm·G²`` on its diagonal (Pinocchio
*armature*) and ``τ_f = B q̇ + Tc·σ(q̇)`` is the joint friction, kept outside Pinocchio (whose
RNEA applies none).  ``σ`` is ``sign`` by default; with ``coulomb_velocity = v_c > 0`` it is
the smooth ``tanh(q̇ / v_c)``, which makes the forward dynamics Lipschitz for ODE solvers
(with ``v_c`` ≈ 1e-3 rad/s the two differ only within a few mrad/s of rest).

Task map (kinematic scenarios): ``task(q) = [s·p_sel(q), φ(q)]`` where ``p`` is the origin of
the end-effector frame (DH frame n) in the base frame [m], ``p_sel`` the selected components,
``s`` a unit scale (1000 for millimetres) and the optional angle ``φ = Σ_{j∈J} q_j`` [rad] (for
Tetis the end-effector pitch ``q2+q3+q4``).  ``task_jacobian`` is its analytic Jacobian.

None of the methods do I/O; Pinocchio results are copied into ``out=`` when given.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from controller.robot.dh import FloatArray

__all__ = ["RobotModel", "TaskSpec"]


@dataclass(frozen=True)
class TaskSpec:
    """Definition of the task vector.

    Attributes:
        frame: name of the Pinocchio frame whose origin is the task point.
        axes: which components of the base-frame position (0 = x, 1 = y, 2 = z) are used.
        scale: factor from metres to task units (1.0: m, 1000.0: mm).
        angle_joints: 0-based joint indices whose angles are summed into a last entry [rad];
            empty for no angle entry.
    """

    frame: str = "ee"
    axes: tuple[int, ...] = (0, 1, 2)
    scale: float = 1.0
    angle_joints: tuple[int, ...] = ()

    @property
    def dim(self) -> int:
        """Task-vector dimension."""
        return len(self.axes) + (1 if self.angle_joints else 0)


def _arr(x: ArrayLike, n: int, what: str) -> FloatArray:
    a = np.asarray(x, dtype=np.float64)
    if a.shape != (n,):
        raise ValueError(f"{what} must have shape ({n},), got {a.shape}")
    return a


def _rigid_inertia(mass: float, com: ArrayLike, inertia: ArrayLike | None) -> pin.Inertia:
    c = np.asarray(com, dtype=np.float64).reshape(3)
    i3 = np.zeros((3, 3)) if inertia is None else np.asarray(inertia, dtype=np.float64)
    if i3.shape != (3, 3):
        raise ValueError(f"inertia must be 3x3, got {i3.shape}")
    if mass < 0.0:
        raise ValueError(f"mass must be >= 0, got {mass}")
    return pin.Inertia(float(mass), c, i3)


class RobotModel:
    """A serial robot: Pinocchio model + data, joint friction, rated torques and task map.

    Args:
        model: the Pinocchio model (its ``armature`` and ``gravity`` are used as they are).
        name: robot name.
        viscous: joint-side viscous friction B [N·m·s/rad], shape (n,); default zeros.
        coulomb: joint-side Coulomb friction Tc [N·m], shape (n,); default zeros.
        rated_torque: rated (continuous) joint torques [N·m], shape (n,); default ``inf``.
        task: the task-vector definition.
        link_frames: names of the frames that are the link frames in which link inertial data
            are given (``frame1``..``frameN`` for DH/URDF builds of this package).
        coulomb_velocity: 0 for ``sign`` Coulomb friction, > 0 [rad/s] for ``tanh`` smoothing.
    """

    def __init__(
        self,
        model: pin.Model,
        *,
        name: str | None = None,
        viscous: ArrayLike | None = None,
        coulomb: ArrayLike | None = None,
        rated_torque: ArrayLike | None = None,
        task: TaskSpec | None = None,
        link_frames: Sequence[str] | None = None,
        coulomb_velocity: float = 0.0,
    ) -> None:
        self._model = model
        self._data = model.createData()
        n = int(model.nq)
        if int(model.nv) != n:
            raise ValueError("only models with nq == nv (revolute/prismatic chains) are supported")
        self._nq = n
        self._name = name if name is not None else str(model.name)
        self._viscous = np.zeros(n) if viscous is None else _arr(viscous, n, "viscous").copy()
        self._coulomb = np.zeros(n) if coulomb is None else _arr(coulomb, n, "coulomb").copy()
        self._rated = np.full(n, np.inf) if rated_torque is None else _arr(rated_torque, n, "rated").copy()
        if coulomb_velocity < 0.0:
            raise ValueError("coulomb_velocity must be >= 0")
        self._coulomb_velocity = float(coulomb_velocity)
        self._task = task if task is not None else TaskSpec()
        if not model.existFrame(self._task.frame):
            raise ValueError(f"task frame {self._task.frame!r} not in the model")
        self._task_frame_id = int(model.getFrameId(self._task.frame))
        names = list(link_frames) if link_frames is not None else [f"frame{i + 1}" for i in range(n)]
        if len(names) != n or not all(model.existFrame(f) for f in names):
            raise ValueError(f"link frames {names} not all in the model")
        self._link_frames = tuple(names)
        self._link_frame_ids = tuple(int(model.getFrameId(f)) for f in names)
        angle_row = np.zeros(n)
        for j in self._task.angle_joints:
            angle_row[j] += 1.0
        self._angle_row = angle_row

    # ------------------------------------------------------------------ properties
    @property
    def nq(self) -> int:
        """Number of joints."""
        return self._nq

    @property
    def name(self) -> str:
        """Robot name."""
        return self._name

    @property
    def gravity_acceleration(self) -> FloatArray:
        """Gravity acceleration in the base frame [m/s²], shape (3,) (a copy)."""
        return np.array(self._model.gravity.linear)

    @property
    def armature(self) -> FloatArray:
        """Reflected rotor inertias Jm·G² [kg·m²], shape (n,) (a copy)."""
        return np.array(self._model.armature)

    @property
    def viscous(self) -> FloatArray:
        """Viscous friction coefficients B [N·m·s/rad], shape (n,) (a copy)."""
        return self._viscous.copy()

    @property
    def coulomb(self) -> FloatArray:
        """Coulomb friction torques Tc [N·m], shape (n,) (a copy)."""
        return self._coulomb.copy()

    @property
    def coulomb_velocity(self) -> float:
        """tanh smoothing velocity of the Coulomb term [rad/s]; 0 means ``sign``."""
        return self._coulomb_velocity

    @property
    def rated_torque(self) -> FloatArray:
        """Rated joint torques [N·m], shape (n,) (a copy)."""
        return self._rated.copy()

    @property
    def task_spec(self) -> TaskSpec:
        """The task-vector definition."""
        return self._task

    @property
    def task_dim(self) -> int:
        """Dimension of the task vector."""
        return self._task.dim

    @property
    def link_frames(self) -> tuple[str, ...]:
        """Names of the link frames (frame of link i's inertial data), base outwards."""
        return self._link_frames

    @property
    def pin_model(self) -> pin.Model:
        """The underlying Pinocchio model (do not modify; use the ``with_*`` methods)."""
        return self._model

    @property
    def pin_data(self) -> pin.Data:
        """The Pinocchio data used by this object's computations."""
        return self._data

    # ------------------------------------------------------------------ dynamics
    def rnea(self, q: ArrayLike, qd: ArrayLike, qdd: ArrayLike, out: FloatArray | None = None) -> FloatArray:
        """Rigid-body + armature inverse dynamics M(q)q̈ + C(q,q̇)q̇ + g(q) [N·m], shape (n,).

        No friction.  ``q`` [rad], ``qd`` [rad/s], ``qdd`` [rad/s²], each shape (n,).
        """
        tau = pin.rnea(self._model, self._data, q, qd, qdd)
        if out is None:
            return np.array(tau)
        out[:] = tau
        return out

    def friction_torque(self, qd: ArrayLike, out: FloatArray | None = None) -> FloatArray:
        """Joint friction B q̇ + Tc σ(q̇) [N·m], shape (n,) (σ = sign or tanh(q̇/v_c))."""
        v = np.asarray(qd, dtype=np.float64)
        if out is None:
            out = np.empty(self._nq)
        if self._coulomb_velocity > 0.0:
            np.divide(v, self._coulomb_velocity, out=out)
            np.tanh(out, out=out)
        else:
            np.sign(v, out=out)
        out *= self._coulomb
        out += self._viscous * v
        return out

    def inverse_dynamics(
        self, q: ArrayLike, qd: ArrayLike, qdd: ArrayLike, out: FloatArray | None = None
    ) -> FloatArray:
        """Joint torque that produces ``qdd``: ``rnea + friction_torque`` [N·m], shape (n,)."""
        out = self.rnea(q, qd, qdd, out)
        out += self.friction_torque(qd)
        return out

    def mass_matrix(self, q: ArrayLike) -> FloatArray:
        """Joint-space inertia matrix M(q) incl. armature [kg·m²], shape (n, n), symmetric."""
        m = np.array(pin.crba(self._model, self._data, q)).reshape(self._nq, self._nq)
        iu = np.triu_indices(self._nq, 1)
        m.T[iu] = m[iu]
        return m

    def nonlinear_effects(self, q: ArrayLike, qd: ArrayLike) -> FloatArray:
        """C(q, q̇) q̇ + g(q) [N·m], shape (n,) (no friction)."""
        return np.array(pin.nonLinearEffects(self._model, self._data, q, qd))

    def gravity(self, q: ArrayLike) -> FloatArray:
        """Generalized gravity torque g(q) [N·m], shape (n,)."""
        return np.array(pin.computeGeneralizedGravity(self._model, self._data, q))

    def coriolis_matrix(self, q: ArrayLike, qd: ArrayLike) -> FloatArray:
        """Coriolis matrix C(q, q̇) with Ṁ − 2C skew-symmetric [N·m·s/rad], shape (n, n)."""
        c = pin.computeCoriolisMatrix(self._model, self._data, q, qd)
        return np.array(c).reshape(self._nq, self._nq)

    def forward_dynamics(self, q: ArrayLike, qd: ArrayLike, tau: ArrayLike) -> FloatArray:
        """Joint acceleration [rad/s²], shape (n,), under torque ``tau`` [N·m], with friction.

        Solves M(q) q̈ = τ − C q̇ − g − τ_f(q̇) (ABA; armature included).  With ``sign``
        Coulomb friction the friction at q̇ = 0 is taken as 0 (no stiction model).
        """
        t = np.asarray(tau, dtype=np.float64) - self.friction_torque(qd)
        return np.array(pin.aba(self._model, self._data, q, qd, t))

    # ------------------------------------------------------------------ kinematics
    def frame_placement(self, q: ArrayLike, frame: str | None = None) -> FloatArray:
        """Homogeneous transform of ``frame`` (default: the task frame) in the base [m], (4, 4)."""
        fid = self._task_frame_id if frame is None else int(self._model.getFrameId(frame))
        pin.framesForwardKinematics(self._model, self._data, q)
        return np.array(self._data.oMf[fid].homogeneous)

    def task(self, q: ArrayLike) -> FloatArray:
        """Task vector p(q), shape (task_dim,) (see the module docstring for its units)."""
        qa = np.asarray(q, dtype=np.float64)
        pin.framesForwardKinematics(self._model, self._data, qa)
        pos = self._data.oMf[self._task_frame_id].translation
        spec = self._task
        p = np.empty(spec.dim)
        p[: len(spec.axes)] = spec.scale * pos[list(spec.axes)]
        if spec.angle_joints:
            p[-1] = float(self._angle_row @ qa)
        return p

    def task_jacobian(self, q: ArrayLike) -> FloatArray:
        """Analytic Jacobian ∂p/∂q of ``task``, shape (task_dim, n)."""
        jac = np.asarray(
            pin.computeFrameJacobian(
                self._model,
                self._data,
                q,
                self._task_frame_id,
                pin.ReferenceFrame.LOCAL_WORLD_ALIGNED,
            )
        ).reshape(6, self._nq)  # eigenpy returns a vector when nq == 1
        spec = self._task
        out = np.empty((spec.dim, self._nq))
        out[: len(spec.axes)] = spec.scale * jac[list(spec.axes), :]
        if spec.angle_joints:
            out[-1] = self._angle_row
        return out

    def inverse_kinematics(
        self,
        p_target: ArrayLike,
        q_init: ArrayLike,
        *,
        damping: float = 1e-3,
        tol: float = 1e-10,
        max_iter: int = 200,
        max_step: float = 0.2,
    ) -> tuple[FloatArray, FloatArray]:
        """Damped least squares IK for the task vector.

        Iterates ``q ← q + Jᵀ(J Jᵀ + λ² I)⁻¹ (p_target − p(q))`` from ``q_init`` with the
        damping ``λ`` (task units), each step clipped to ``max_step`` [rad] (2-norm), until
        the task residual is below ``tol`` (max-abs, task units) or ``max_iter`` iterations.
        Non-redundant tasks (Tetis: 4×4) converge to the exact solution whose basin of
        attraction contains ``q_init``.

        Returns:
            ``(q, residual)``: joint angles [rad], shape (n,), and ``p_target − p(q)``,
            shape (task_dim,).
        """
        pt = _arr(p_target, self._task.dim, "p_target")
        q = _arr(q_init, self._nq, "q_init").copy()
        lam2 = damping * damping
        eye = np.eye(self._task.dim)
        r = pt - self.task(q)
        for _ in range(max_iter):
            if float(np.max(np.abs(r))) < tol:
                break
            jac = self.task_jacobian(q)
            dq = jac.T @ np.linalg.solve(jac @ jac.T + lam2 * eye, r)
            norm = float(np.linalg.norm(dq))
            if norm > max_step:
                dq *= max_step / norm
            q += dq
            r = pt - self.task(q)
        return q, r

    # ------------------------------------------------------------------ variants
    def _derived(self, model: pin.Model, **overrides: object) -> RobotModel:
        kwargs: dict[str, object] = {
            "name": self._name,
            "viscous": self._viscous,
            "coulomb": self._coulomb,
            "rated_torque": self._rated,
            "task": self._task,
            "link_frames": self._link_frames,
            "coulomb_velocity": self._coulomb_velocity,
        }
        kwargs.update(overrides)
        return RobotModel(model, **kwargs)  # type: ignore[arg-type]

    def _link_in_joint(self, link_index: int) -> tuple[int, pin.SE3]:
        if not 0 <= link_index < self._nq:
            raise IndexError(f"link_index {link_index} out of range 0..{self._nq - 1}")
        frame = self._model.frames[self._link_frame_ids[link_index]]
        return int(frame.parentJoint), pin.SE3(frame.placement)

    def with_payload(self, mass: float, com_in_last_link: ArrayLike, inertia: ArrayLike | None = None) -> RobotModel:
        """A new model with a payload rigidly added to the last link.

        Args:
            mass: payload mass [kg].
            com_in_last_link: payload centre of mass in the last link frame [m], shape (3,).
            inertia: payload inertia about its centre of mass, last-link axes [kg·m²], (3, 3);
                ``None`` for a point mass.
        """
        return self.with_added_body(self._nq - 1, mass, com_in_last_link, inertia)

    def with_added_body(
        self, link_index: int, mass: float, com: ArrayLike, inertia: ArrayLike | None = None
    ) -> RobotModel:
        """A new model with a rigid body added to link ``link_index`` (0-based).

        ``com`` [m] and ``inertia`` (about the body's com) [kg·m²] are in that link's frame.
        """
        jid, x_link = self._link_in_joint(link_index)
        model = pin.Model(self._model)
        model.inertias[jid] = model.inertias[jid] + x_link.act(_rigid_inertia(mass, com, inertia))
        return self._derived(model)

    def with_link_mass(self, link_index: int, mass: float, inertia_about_com: ArrayLike, com: ArrayLike) -> RobotModel:
        """A new model where link ``link_index`` (0-based) has these inertial parameters.

        Replaces the link's mass [kg], centre of mass [m] (link frame, shape (3,)) and inertia
        about the centre of mass [kg·m²] (link-frame axes, shape (3, 3)).
        """
        jid, x_link = self._link_in_joint(link_index)
        model = pin.Model(self._model)
        model.inertias[jid] = x_link.act(_rigid_inertia(mass, com, inertia_about_com))
        return self._derived(model)

    def link_inertia(self, link_index: int) -> tuple[float, FloatArray, FloatArray]:
        """``(mass [kg], com (3,) [m], inertia about com (3, 3) [kg·m²])`` in the link frame."""
        jid, x_link = self._link_in_joint(link_index)
        inertia = x_link.actInv(self._model.inertias[jid])
        return float(inertia.mass), np.array(inertia.lever), np.array(inertia.inertia)

    def with_friction(
        self,
        viscous: ArrayLike | None = None,
        coulomb: ArrayLike | None = None,
        coulomb_velocity: float | None = None,
    ) -> RobotModel:
        """A new model with these friction parameters (``None`` keeps the current ones)."""
        overrides: dict[str, object] = {}
        if viscous is not None:
            overrides["viscous"] = _arr(viscous, self._nq, "viscous")
        if coulomb is not None:
            overrides["coulomb"] = _arr(coulomb, self._nq, "coulomb")
        if coulomb_velocity is not None:
            overrides["coulomb_velocity"] = coulomb_velocity
        return self._derived(pin.Model(self._model), **overrides)

    def with_gravity(self, gravity: ArrayLike) -> RobotModel:
        """A new model with gravity acceleration ``gravity`` [m/s²], shape (3,), base frame."""
        model = pin.Model(self._model)
        model.gravity = pin.Motion(_arr(gravity, 3, "gravity"), np.zeros(3))
        return self._derived(model)

    def __repr__(self) -> str:
        return f"RobotModel(name={self._name!r}, nq={self._nq}, task_dim={self.task_dim})"
