"""Kinematic plant: velocity-controlled joints (a velocity-mode drive) under kinematic control.

Controller (thesis eq. 4.12 / 5.2), task space:

    u = J(q)⁻¹ (ṗ_d + K (p_d − p(q)))

with ``J`` the analytic task Jacobian. ``jacobian_inverse = "solve"`` solves the square system;
``"lstsq"`` uses the least-squares (minimum-norm, pseudo-inverse) solution, which is what a
non-square ``J`` (task dim ≠ joint count) needs and which stays bounded near a singularity;
``"auto"`` solves when ``J`` is square and well conditioned (cond < 1e8) and falls back to lstsq.

Plant: each joint's velocity follows its command with a first-order lag of time constant
``T`` (the drive's velocity loop), ``q̈ = (u − q̇)/T``, with ``u`` held over the tick. That ODE is
linear, so it is integrated exactly (closed form), not by a solver:
``q̇(τ) = u + (q̇₀ − u)e^{−τ/T}``, ``q(τ) = q₀ + uτ + (q̇₀ − u)T(1 − e^{−τ/T})``.
The joint torques the drive must produce are the true model's inverse dynamics along that motion,
``τ = M q̈ + C q̇ + g + τ_f(q̇)``; the work and current integrals are evaluated on them by 4-point
Gauss–Legendre quadrature per tick.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from controller.robot import RobotModel
from sim.plants.joint import TickResult

F64 = npt.NDArray[np.float64]

_GL_X, _GL_W = np.polynomial.legendre.leggauss(4)


class KinematicController:
    """``u = J(q)⁻¹(ṗ_d + K(p_d − p))`` on the nominal model's kinematics."""

    def __init__(self, nominal: RobotModel, k: float, jacobian_inverse: str = "auto") -> None:
        self.nominal = nominal
        self.k = float(k)
        self.mode = jacobian_inverse
        self.lstsq_used = 0

    def command(self, q: F64, p_d: F64, pd_d: F64) -> tuple[F64, F64]:
        """Returns (joint velocity command u, measured task vector p)."""
        p = self.nominal.task(q)
        jac = self.nominal.task_jacobian(q)
        rhs = pd_d + self.k * (p_d - p)
        square = jac.shape[0] == jac.shape[1]
        if self.mode == "solve" or (self.mode == "auto" and square and np.linalg.cond(jac) < 1e8):
            u = np.linalg.solve(jac, rhs)
        else:
            self.lstsq_used += 1
            u = np.linalg.lstsq(jac, rhs, rcond=None)[0]
        return np.asarray(u, dtype=float), p


class KinematicPlant:
    """Joints with first-order velocity lag; torques from the true model's inverse dynamics."""

    def __init__(self, true_model: RobotModel, q0: F64, lag_s: float, *, current_scale: F64 | None = None) -> None:
        n = true_model.nq
        self.model = true_model
        self.n = n
        self.q = np.array(q0, dtype=float).reshape(n)
        self.qd = np.zeros(n)
        self.lag = float(lag_s)
        self.current_scale = np.ones(n) if current_scale is None else np.asarray(current_scale, float)
        self.t = 0.0
        self.last_tau = np.zeros(n)

    def _state(self, q0: F64, qd0: F64, u: F64, tau: float) -> tuple[F64, F64, F64]:
        e = math.exp(-tau / self.lag)
        dv = qd0 - u
        q = q0 + u * tau + dv * self.lag * (1.0 - e)
        qd = u + dv * e
        qdd = -dv * e / self.lag
        return q, qd, qdd

    def advance(self, u: F64, dt: float) -> TickResult:
        q0, qd0 = self.q, self.qd
        work = 0.0
        cur = 0.0
        for x, w in zip(_GL_X, _GL_W, strict=True):
            tau_t = 0.5 * dt * (x + 1.0)
            q, qd, qdd = self._state(q0, qd0, u, tau_t)
            tau = self.model.inverse_dynamics(q, qd, qdd)
            aq = np.abs(qd)
            work += 0.5 * dt * w * float(aq @ np.abs(tau))
            cur += 0.5 * dt * w * float(aq @ np.abs(tau * self.current_scale))
            self.last_tau = tau
        q1, qd1, _ = self._state(q0, qd0, u, dt)
        self.q, self.qd = q1, qd1
        self.t += dt
        return TickResult(work_j=work, current_energy=cur, qdd_mean=(qd1 - qd0) / dt, command=np.array(u, dtype=float))
