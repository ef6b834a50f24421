"""Joint-space plant: torque-driven rigid-body dynamics under computed torque + PD.

The plant carries the *true* model (payload, friction the controller does not know); the
controller uses the *nominal* model:

    τ = M̂(q) (q̈_d + Kp (q_d − q) + Kd (q̇_d − q̇)) + Ĉ(q, q̇) q̇ + ĝ(q)     (thesis eq. 2.8, 4.11)

computed once per control tick from the measured state and held over the tick (ZOH,
:meth:`JointPlant.advance`) — or, as the thesis's Matlab simulations do (ode45 with the control
law inside the integrated function), evaluated continuously by the solver with the tick's
setpoint extrapolated along the path, ``q_d(τ) = q_d + q̇_d τ + ½ q̈_d τ²``
(:meth:`JointPlant.advance_continuous`), or with the planned jerk ``+ ⅙ q⃛_d τ³``: the quadratic
extension leaves a sawtooth of ``½ q⃛ Δt²`` in q̇_d at every tick, which a stiff Kd answers
with torque spikes of both signs whose work no regeneration returns (on Tetis 2.3 % more work
than the path needs at the path in 2 s, 4.6 % at 1.7 s; 0.4 % / 1.1 % with the cubic one).
ZOH torque with PD gains is stable only while ``Kd·Δt`` stays below about 2 (for a
``Kd``-dominated loop ``q̇_{k+1} ≈ (1 − Kd Δt) q̇_k``): the
§4.3.2 gains Kd = 2000 at Δt = 0.01 give a factor −19, so those scenarios use the continuous
law. Between ticks the plant's forward dynamics ``q̈ = M(q)⁻¹(τ − C q̇ − g − τ_f(q̇))`` is integrated with
``scipy.integrate.solve_ivp`` (RK45, tight tolerances), augmented with two energy integrals that
are exact to the solver tolerance: the mechanical work ``∫|q̇|ᵀ|τ| dt`` [J] and the drive-current
measure of eq. 5.1 ``∫|τ/(k_t G)|ᵀ|q̇| dt`` [A·rad].

The joints saturate (:mod:`sim.plants.actuators`): with ``torque_limit_nm`` the torque the
actuators apply is the law's clipped to ``±τ_max``, wherever the law is evaluated (once per tick
under ZOH, at every solver stage under the continuous law); the motion and both energy integrals
use the applied torque. :class:`TickResult` reports the commanded and the applied torque at the
tick's start. Without a limit (the default) nothing is clipped.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.integrate import solve_ivp

from controller.robot import RobotModel
from sim.plants.actuators import torque_limit

F64 = npt.NDArray[np.float64]


@dataclass(frozen=True)
class TickResult:
    """What one control tick did to the plant.

    ``qdd_mean`` is ``(q̇(t+Δt) − q̇(t)) / Δt``; ``work_j`` and ``current_energy`` are the
    tick's integrals (on the applied torque); ``command`` is the applied torque (joint plant) or
    the velocity command (kinematic plant). ``torque_commanded`` is the joint torque asked for (the
    control law's; for velocity-mode drives the torque their velocity loops need) and
    ``torque_applied`` what the actuators gave (the commanded one within ``±τ_max``), both [N·m]
    at the tick's start; ``torque_mean`` the applied torque averaged over the tick (what an
    integrating current measurement gives: the held torque under ZOH, else 4-point Gauss–Legendre);
    ``saturated`` says whether any joint was at its limit during the tick.
    """

    work_j: float
    current_energy: float
    qdd_mean: F64
    command: F64
    torque_commanded: F64
    torque_applied: F64
    torque_mean: F64
    saturated: bool


class ComputedTorquePD:
    """``τ = rnea_nominal(q, q̇, q̈_d + Kp e + Kd ė)`` (no friction compensation)."""

    def __init__(self, nominal: RobotModel, kp: float, kd: float) -> None:
        self.nominal = nominal
        self.kp = float(kp)
        self.kd = float(kd)
        self._u = np.zeros(nominal.nq)
        self._tau = np.zeros(nominal.nq)

    def torque(self, q: F64, qd: F64, q_d: F64, qd_d: F64, qdd_d: F64) -> F64:
        u = self._u
        np.subtract(q_d, q, out=u)
        u *= self.kp
        u += qdd_d
        u += self.kd * (qd_d - qd)
        return self.nominal.rnea(q, qd, u, out=self._tau)


class JointPlant:
    """State ``(q, q̇)`` of the true robot, advanced one tick at a time under a held torque."""

    def __init__(
        self,
        true_model: RobotModel,
        q0: F64,
        qd0: F64 | None = None,
        *,
        current_scale: F64 | None = None,
        rtol: float = 1e-8,
        atol: float = 1e-10,
        torque_limit_nm: Sequence[float] | F64 | None = None,
    ) -> None:
        """``torque_limit_nm``: the actuators' torque per joint [N·m] (``inf``: none); default none."""
        n = true_model.nq
        self.model = true_model
        self.n = n
        self.q = np.array(q0, dtype=float).reshape(n)
        self.qd = np.zeros(n) if qd0 is None else np.array(qd0, dtype=float).reshape(n)
        # 1 / (k_t G) per joint [A / (N·m)]; ones when no drive data (then "currents" = work).
        self.current_scale = np.ones(n) if current_scale is None else np.asarray(current_scale, float)
        self.rtol = rtol
        self.atol = atol
        self.t = 0.0
        self.nfev = 0
        self.torque_limit = torque_limit(torque_limit_nm, n)  #: (n,) [N·m] or None (never saturates)
        self._tau_applied = np.zeros(n)
        self._saturated = False  # a solver stage of this tick clipped the law's torque

    def _rhs(self, _t: float, x: F64, tau: F64, abs_i: F64) -> F64:
        n = self.n
        q, qd = x[:n], x[n : 2 * n]
        qdd = self.model.forward_dynamics(q, qd, tau)
        aq = np.abs(qd)
        return np.concatenate((qd, qdd, [float(aq @ np.abs(tau)), float(aq @ abs_i)]))

    def _applied(self, tau: F64) -> F64:
        """``tau`` within the actuators' limits (a plant buffer when clipped; ``tau`` itself if not)."""
        lim = self.torque_limit
        if lim is None:
            return tau
        out = self._tau_applied
        np.maximum(tau, -lim, out=out)
        np.minimum(out, lim, out=out)
        if not self._saturated and bool(np.any(out != tau)):
            self._saturated = True
        return out

    def _law(self, t: float, q: F64, qd: F64, ctl: ComputedTorquePD, sp: tuple[F64, F64, F64, F64]) -> F64:
        """The applied torque of the continuous law ``t`` into the tick (a buffer: copy to keep it)."""
        q_d, qd_d, qdd_d, jerk = sp
        tt = 0.5 * t * t
        tau = ctl.torque(
            q, qd, q_d + t * qd_d + tt * qdd_d + (t * tt / 3.0) * jerk, qd_d + t * qdd_d + tt * jerk, qdd_d + t * jerk
        )
        return self._applied(tau)

    def _rhs_ctl(self, t: float, x: F64, ctl: ComputedTorquePD, sp: tuple[F64, F64, F64, F64]) -> F64:
        n = self.n
        q, qd = x[:n], x[n : 2 * n]
        tau = self._law(t, q, qd, ctl, sp)
        qdd = self.model.forward_dynamics(q, qd, tau)
        aq = np.abs(qd)
        at = np.abs(tau)
        return np.concatenate((qd, qdd, [float(aq @ at), float(aq @ (at * self.current_scale))]))

    def advance_continuous(
        self, ctl: ComputedTorquePD, q_d: F64, qd_d: F64, qdd_d: F64, dt: float, qddd_d: F64 | None = None
    ) -> TickResult:
        """Integrates ``dt`` with the control law evaluated inside the solver (see module doc);
        with ``qddd_d`` (the planned jerk) the setpoint is extended to third order."""
        n = self.n
        tau0 = np.array(ctl.torque(self.q, self.qd, q_d, qd_d, qdd_d))
        self._saturated = False
        applied0 = np.array(self._applied(tau0))
        x0 = np.concatenate((self.q, self.qd, [0.0, 0.0]))
        sp = (np.array(q_d), np.array(qd_d), np.array(qdd_d), np.zeros(n) if qddd_d is None else np.array(qddd_d))
        n = self.n

        def applied(t: float, x: F64) -> F64:
            return np.array(self._law(t, x[:n], x[n : 2 * n], ctl, sp))

        return self._integrate(self._rhs_ctl, (ctl, sp), x0, dt, tau0, applied0, applied)

    def advance(self, tau: F64, dt: float) -> TickResult:
        """Integrates ``dt`` seconds with ``tau`` held (within the limits); updates ``q, qd, t``."""
        x0 = np.concatenate((self.q, self.qd, [0.0, 0.0]))
        tau_c = np.array(tau, dtype=float)
        self._saturated = False
        applied = np.array(self._applied(tau_c))
        abs_i = np.abs(applied * self.current_scale)
        return self._integrate(self._rhs, (applied, abs_i), x0, dt, tau_c, applied)

    def _integrate(
        self,
        rhs: Any,
        args: tuple[Any, ...],
        x0: F64,
        dt: float,
        commanded: F64,
        applied: F64,
        torque: Callable[[float, F64], F64] | None = None,
    ) -> TickResult:
        """``x = (q, q̇, work, current energy)`` over ``dt`` from ``x0``; updates ``q, qd, t``.
        ``torque(t, x)``: the applied torque in the tick, for its mean (None: ``applied`` held)."""
        n = self.n
        x1, nfev, mean = integrate_tick(rhs, args, x0, dt, self.rtol, self.atol, torque)
        self.nfev += nfev
        qd_old = self.qd
        self.q = np.array(x1[:n])
        self.qd = np.array(x1[n : 2 * n])
        self.t += dt
        return TickResult(
            float(x1[2 * n]),
            float(x1[2 * n + 1]),
            (self.qd - qd_old) / dt,
            applied,
            commanded,
            applied,
            applied if mean is None else mean,
            self._saturated,
        )


_GL_X, _GL_W = np.polynomial.legendre.leggauss(4)


def integrate_tick(
    rhs: Any,
    args: tuple[Any, ...],
    x0: F64,
    dt: float,
    rtol: float,
    atol: float,
    torque: Callable[[float, F64], F64] | None = None,
) -> tuple[F64, int, F64 | None]:
    """``x = (q, q̇, work, current energy)`` from ``x0`` over ``dt`` (RK45): ``(x(dt), evaluations,
    mean torque)``; with ``torque(t, x)`` its mean over the tick by 4-point Gauss–Legendre on the
    solver's dense output (which leaves the steps as they are), else None."""
    sol = solve_ivp(rhs, (0.0, dt), x0, method="RK45", rtol=rtol, atol=atol, args=args, dense_output=torque is not None)
    if not sol.success:  # pragma: no cover - RK45 on these dynamics does not fail
        raise RuntimeError(f"plant integration failed: {sol.message}")
    if torque is None:
        return sol.y[:, -1], int(sol.nfev), None
    mean = np.zeros_like(x0[: (x0.size - 2) // 2])
    for t, w in zip(0.5 * dt * (_GL_X + 1.0), _GL_W, strict=True):
        mean += 0.5 * w * torque(float(t), sol.sol(t))
    return sol.y[:, -1], int(sol.nfev), mean
