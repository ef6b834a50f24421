"""A robot behind velocity-mode drives: the plant callback of the simulated EPOS2 drives.

Each joint follows its drive's velocity demand with a first-order lag (the drive's velocity
loop), the joints integrate, and the motor currents follow the robot's inverse dynamics,
``i = τ / (k_t G)`` with ``τ = ID(q, q̇, q̈)`` of the *true* robot (payload included), so the
drive-current energy estimate of eq. 5.1 sees gravity, inertia and friction as a real arm would.

Signature (``sim.devices.plant``): ``plant(dt_s, motor_rpm) -> (q_rad, qd_rad_s, current_a)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from controller.robot import RobotModel

F64 = npt.NDArray[np.float64]
_RPM_TO_RAD_S = 2.0 * math.pi / 60.0


class VelocityDrivenRobot:
    """Args: robot (true model), gear ratios, torque constants [N·m/A], lag [s], start q [rad];
    ``stuck``: 0-based joints that do not move whatever their drive demands (fault injection: a
    seized gear or a brake left on; the drive reports the demand it was given, the joint stays)."""

    def __init__(
        self,
        robot: RobotModel,
        gear_ratios: Sequence[float],
        kt_nm_per_a: Sequence[float],
        lag_s: float,
        q0: Sequence[float] | F64,
        stuck: Sequence[int] = (),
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
        self.tau = np.zeros(n)
        self.work_j = 0.0  #: Σ|q̇|ᵀ|τ|Δt of the true robot [J]
        self.free = np.ones(n)  #: 0 for a stuck joint
        for j in stuck:
            self.free[j] = 0.0

    def __call__(self, dt_s: float, motor_rpm: F64) -> tuple[F64, F64, F64]:
        if dt_s <= 0.0:
            return self.q, self.qd, self.current
        target = np.asarray(motor_rpm, dtype=float) * _RPM_TO_RAD_S / self.gear * self.free
        # exact first-order step over dt, and the exact integral of q̇ over it
        decay = math.exp(-dt_s / self.lag_s)
        qd_new = target + (self.qd - target) * decay
        self.q = self.q + target * dt_s + (self.qd - target) * self.lag_s * (1.0 - decay)
        qdd = (qd_new - self.qd) / dt_s
        self.qd = qd_new
        self.tau = self.robot.inverse_dynamics(self.q, self.qd, qdd)
        self.current = self.tau / (self.kt * self.gear)
        self.work_j += float(np.dot(np.abs(self.qd), np.abs(self.tau))) * dt_s
        return self.q, self.qd, self.current
