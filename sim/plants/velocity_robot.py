"""A robot behind velocity-mode drives: the plant callback of the simulated EPOS2 drives.

Each joint follows its drive's velocity demand with a first-order lag (the drive's velocity
loop), the joints integrate, and the motor currents follow the robot's inverse dynamics,
``i = τ / (k_t G)`` with ``τ = ID(q, q̇, q̈)`` of the *true* robot (payload included), so the
drive-current energy estimate of eq. 5.1 sees gravity, inertia and friction as a real arm would.

The drives saturate (:mod:`sim.plants.actuators`): a joint's torque is at most its drive's output
current limit × k_t × G (the simulated EPOS2 hands its 0x6410:02 to :meth:`limit_current` every
physics step) and the ``torque_limit_nm`` given at construction, whichever is lower. Within the
limits a step is the exact first-order lag above; beyond them the saturated joints get their
limit torque, the others keep their lag's acceleration, and the step is a semi-implicit Euler step
of that motion (``q̇ += q̈ Δt``, ``q += ½(q̇₀ + q̇) Δt``; the physics step is 2 ms against a 10 ms
lag). The currents reported are the applied torque's; ``tau_commanded`` keeps what the velocity
loops asked for.

Signature (``sim.devices.plant``): ``plant(dt_s, motor_rpm) -> (q_rad, qd_rad_s, current_a)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from controller.robot import RobotModel
from sim.plants.actuators import torque_limit, velocity_loop_motion

F64 = npt.NDArray[np.float64]
_RPM_TO_RAD_S = 2.0 * math.pi / 60.0


class VelocityDrivenRobot:
    """Args: robot (true model), gear ratios, torque constants [N·m/A], lag [s], start q [rad];
    ``stuck``: 0-based joints that do not move whatever their drive demands (fault injection: a
    seized gear or a brake left on; the drive reports the demand it was given, the joint stays);
    ``torque_limit_nm``: a torque bound per joint [N·m] beside the drives' current limit (``inf`` or
    None: only the drives'). A stuck joint's brake holds whatever it must (no limit on it)."""

    def __init__(
        self,
        robot: RobotModel,
        gear_ratios: Sequence[float],
        kt_nm_per_a: Sequence[float],
        lag_s: float,
        q0: Sequence[float] | F64,
        stuck: Sequence[int] = (),
        torque_limit_nm: Sequence[float] | F64 | None = None,
    ) -> None:
        self.robot = robot
        self.gear = np.asarray(gear_ratios, dtype=float)
        self.kt = np.asarray(kt_nm_per_a, dtype=float)
        n = robot.nq
        if self.gear.shape != (n,) or self.kt.shape != (n,):
            raise ValueError(f"need {n} gear ratios and torque constants")
        self.lag_s = lag_s
        self.q = np.asarray(q0, dtype=float).copy()
        self.qd = np.zeros(n)
        self.current = np.zeros(n)
        self.tau = np.zeros(n)  #: the applied joint torques [N·m]
        self.tau_commanded = np.zeros(n)  #: the torques the velocity loops asked for [N·m]
        self.work_j = 0.0  #: Σ|q̇|ᵀ|τ|Δt of the true robot [J]
        self.saturated_steps = 0  #: physics steps with a drive at its limit
        self.free = np.ones(n)  #: 0 for a stuck joint
        for j in stuck:
            self.free[j] = 0.0
        given = torque_limit(torque_limit_nm, n)
        self._rating = np.full(n, np.inf) if given is None else given.copy()
        self._rating[self.free == 0.0] = np.inf  # a stuck joint's brake holds whatever it must
        self._limit: F64 | None = self._rating.copy() if bool(np.any(np.isfinite(self._rating))) else None

    @property
    def torque_limit(self) -> F64 | None:
        """The joints' torque limit now [N·m] (``inf``: none), or None when no joint has one."""
        return None if self._limit is None else self._limit.copy()

    def limit_current(self, current_a: F64) -> None:
        """The drives' output current limits [A] (0x6410:02, motor side, magnitudes): the joints'
        torque is at most ``i_max · k_t · G`` (and the construction's ``torque_limit_nm``)."""
        lim = np.minimum(np.abs(np.asarray(current_a, dtype=float)) * self.kt * self.gear, self._rating)
        lim[self.free == 0.0] = np.inf
        self._limit = lim if bool(np.any(np.isfinite(lim))) else None

    def __call__(self, dt_s: float, motor_rpm: F64) -> tuple[F64, F64, F64]:
        if dt_s <= 0.0:
            return self.q, self.qd, self.current
        target = np.asarray(motor_rpm, dtype=float) * _RPM_TO_RAD_S / self.gear * self.free
        # exact first-order step over dt, and the exact integral of q̇ over it
        decay = math.exp(-dt_s / self.lag_s)
        qd_new = target + (self.qd - target) * decay
        q_new = self.q + target * dt_s + (self.qd - target) * self.lag_s * (1.0 - decay)
        qdd = (qd_new - self.qd) / dt_s
        tau = self.robot.inverse_dynamics(q_new, qd_new, qdd)
        self.tau_commanded = tau
        lim = self._limit
        if lim is not None and not bool(np.all(np.abs(tau) <= lim)):
            # a drive at its current limit: the step's mean acceleration is the loops' demand
            qdd, tau, _ = velocity_loop_motion(self.robot, self.q, self.qd, qdd, lim)
            qd_new = self.qd + qdd * dt_s
            q_new = self.q + 0.5 * (self.qd + qd_new) * dt_s
            self.saturated_steps += 1
        self.q, self.qd, self.tau = q_new, qd_new, tau
        self.current = self.tau / (self.kt * self.gear)
        self.work_j += float(np.dot(np.abs(self.qd), np.abs(self.tau))) * dt_s
        return self.q, self.qd, self.current
