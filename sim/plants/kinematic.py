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

The drives saturate (``torque_limit_nm``, :mod:`sim.plants.actuators`): when the torque the lag
needs is beyond a joint's limit at the tick's start, a quadrature node or its end, the tick is
integrated instead (``solve_ivp``, RK45) with the velocity loops' motion under the limits
(:func:`~sim.plants.actuators.velocity_loop_motion`: the saturated joints at their limit torque,
the others keeping their lag), the energy integrals on the applied torque. A tick within the
limits keeps the closed form above, bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from controller.robot import RobotModel
from sim.plants.actuators import torque_limit, velocity_loop_motion
from sim.plants.joint import TickResult, integrate_tick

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

    def __init__(
        self,
        true_model: RobotModel,
        q0: F64,
        lag_s: float,
        *,
        current_scale: F64 | None = None,
        torque_limit_nm: Sequence[float] | F64 | None = None,
        rtol: float = 1e-8,
        atol: float = 1e-10,
    ) -> None:
        """``torque_limit_nm``: the drives' torque per joint [N·m] (``inf``: none); default none.
        ``rtol``/``atol``: the solver's tolerances for a saturated tick."""
        n = true_model.nq
        self.model = true_model
        self.n = n
        self.q = np.array(q0, dtype=float).reshape(n)
        self.qd = np.zeros(n)
        self.lag = float(lag_s)
        self.current_scale = np.ones(n) if current_scale is None else np.asarray(current_scale, float)
        self.t = 0.0
        self.last_tau = np.zeros(n)
        self.torque_limit = torque_limit(torque_limit_nm, n)  #: (n,) [N·m] or None (never saturates)
        self.rtol = rtol
        self.atol = atol
        self.saturated_ticks = 0  #: ticks integrated under a saturated drive

    def _state(self, q0: F64, qd0: F64, u: F64, tau: float) -> tuple[F64, F64, F64]:
        e = math.exp(-tau / self.lag)
        dv = qd0 - u
        q = q0 + u * tau + dv * self.lag * (1.0 - e)
        qd = u + dv * e
        qdd = -dv * e / self.lag
        return q, qd, qdd

    def advance(self, u: F64, dt: float) -> TickResult:
        """Advances ``dt`` under the velocity command ``u`` (held); updates ``q, qd, t``."""
        q0, qd0 = self.q, self.qd
        u = np.array(u, dtype=float)
        lim = self.torque_limit
        tau0 = self.model.inverse_dynamics(q0, qd0, (u - qd0) / self.lag)
        within = lim is None or bool(np.all(np.abs(tau0) <= lim))
        work = 0.0
        cur = 0.0
        mean = np.zeros(self.n)
        for x, w in zip(_GL_X, _GL_W, strict=True):
            tau_t = 0.5 * dt * (x + 1.0)
            q, qd, qdd = self._state(q0, qd0, u, tau_t)
            tau = self.model.inverse_dynamics(q, qd, qdd)
            aq = np.abs(qd)
            work += 0.5 * dt * w * float(aq @ np.abs(tau))
            cur += 0.5 * dt * w * float(aq @ np.abs(tau * self.current_scale))
            mean += 0.5 * w * tau
            self.last_tau = tau
            within = within and (lim is None or bool(np.all(np.abs(tau) <= lim)))
        q1, qd1, qdd1 = self._state(q0, qd0, u, dt)
        if within and lim is not None:
            within = bool(np.all(np.abs(self.model.inverse_dynamics(q1, qd1, qdd1)) <= lim))
        if not within:
            return self._advance_saturated(u, dt, tau0)
        self.q, self.qd = q1, qd1
        self.t += dt
        return TickResult(
            work_j=work,
            current_energy=cur,
            qdd_mean=(qd1 - qd0) / dt,
            command=u,
            torque_commanded=tau0,
            torque_applied=tau0.copy(),
            torque_mean=mean,
            saturated=False,
        )

    def _rhs_saturated(self, _t: float, x: F64, u: F64) -> F64:
        n = self.n
        q, qd = x[:n], x[n : 2 * n]
        qdd, tau, _ = velocity_loop_motion(self.model, q, qd, (u - qd) / self.lag, self.torque_limit)
        aq = np.abs(qd)
        return np.concatenate((qd, qdd, [float(aq @ np.abs(tau)), float(aq @ np.abs(tau * self.current_scale))]))

    def _advance_saturated(self, u: F64, dt: float, tau0: F64) -> TickResult:
        """One tick with a drive at its limit: the velocity loops' motion integrated (module doc)."""
        n = self.n
        q0, qd0 = self.q, self.qd
        _, applied0, _ = velocity_loop_motion(self.model, q0, qd0, (u - qd0) / self.lag, self.torque_limit)
        x0 = np.concatenate((q0, qd0, [0.0, 0.0]))

        def applied(_t: float, x: F64) -> F64:
            return velocity_loop_motion(self.model, x[:n], x[n : 2 * n], (u - x[n : 2 * n]) / self.lag, lim)[1]

        lim = self.torque_limit
        x1, _, mean = integrate_tick(self._rhs_saturated, (u,), x0, dt, self.rtol, self.atol, applied)
        self.q, self.qd = np.array(x1[:n]), np.array(x1[n : 2 * n])
        a_end = (u - self.qd) / self.lag
        self.last_tau = velocity_loop_motion(self.model, self.q, self.qd, a_end, self.torque_limit)[1]
        self.t += dt
        self.saturated_ticks += 1
        work, cur = float(x1[2 * n]), float(x1[2 * n + 1])
        mean_tau = applied0 if mean is None else mean  # (never None: a torque was given)
        return TickResult(work, cur, (self.qd - qd0) / dt, u, tau0, applied0, mean_tau, saturated=True)
