"""Plant coupling for the simulated EPOS2 drives, and a default first-order plant.

A plant is any callable ``plant(dt_s, motor_rpm) -> (q_rad, qd_rad_s, current_a)``:

- ``dt_s``: time since the previous call [s];
- ``motor_rpm``: the drives' velocity demand (0x606B, the PVM ramp output) per axis, at the
  motor shaft [rpm]; 0 when a power stage is off;
- returns the joint positions [rad], joint velocities [rad/s] and motor currents [A] per axis,
  which the drives report as 0x6064 (qc), 0x606C/0x2028 (rpm) and 0x6078/0x2027 (mA).

A plant that saturates also has ``limit_current(current_a)``: the set calls it before each step
with the drives' output current limits 0x6410:02 [A] (:mod:`sim.plants.velocity_robot`).

:class:`FirstOrderVelocityPlant` needs nothing from :mod:`sim` beyond numpy, so the drive tests
run standalone; a robot plant from :mod:`sim.plants` attaches through the same callable.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
PlantCallback = Callable[[float, F64], tuple[F64, F64, F64]]
_RPM_TO_RAD_S = 2.0 * math.pi / 60.0


class MountedPlant:
    """A joint-side plant seen from the motors: the mounting between the drives and the joints.

    The simulated drives stay in motor coordinates; a robot plant is in joint coordinates. Per axis,
    with ``sign`` s and ``zero_offset_rad`` q₀ (the joint angle where the motor angle the drive
    reports is zero; ``drivers.epos2.joints`` inverts exactly this): the joint is driven at
    s · (motor demand), and the drive is fed the motor-side values s · (q − q₀), s · q̇ and s · i.
    With s = +1 and q₀ = 0 it is the plant itself. The driver's ``drives.axes[].sign`` and
    ``zero_offset_rad`` must match this mounting for the joints to go where the planner says.
    """

    def __init__(self, plant: PlantCallback, sign: Sequence[float], zero_offset_rad: Sequence[float]) -> None:
        self.plant = plant
        self.sign = np.asarray(sign, dtype=np.float64)
        self.zero_offset_rad = np.asarray(zero_offset_rad, dtype=np.float64)
        n = len(self.sign)
        if self.zero_offset_rad.shape != (n,) or not np.all(np.abs(self.sign) == 1.0):
            raise ValueError("need one sign (+1 or -1) and one zero offset per axis")
        self._rpm = np.zeros(n)
        self._q = np.zeros(n)
        self._qd = np.zeros(n)
        self._i = np.zeros(n)

    @property
    def q(self) -> F64 | None:
        """The joint positions of the plant inside [rad] (where the robot really is), if it tells."""
        q = getattr(self.plant, "q", None)
        return None if q is None else np.asarray(q, dtype=np.float64)

    def limit_current(self, current_a: F64) -> None:
        """The drives' output current limits [A] to the plant inside, if it saturates (magnitudes:
        the mounting's sign does not change them)."""
        limit = getattr(self.plant, "limit_current", None)
        if limit is not None:
            limit(current_a)

    def __call__(self, dt_s: float, motor_rpm: F64) -> tuple[F64, F64, F64]:
        """The joint plant under ``sign · motor_rpm``; its values back in motor coordinates."""
        np.multiply(motor_rpm, self.sign, out=self._rpm)
        q, qd, i = self.plant(dt_s, self._rpm)
        np.subtract(q, self.zero_offset_rad, out=self._q)
        np.multiply(self._q, self.sign, out=self._q)
        np.multiply(qd, self.sign, out=self._qd)
        np.multiply(i, self.sign, out=self._i)
        return self._q, self._qd, self._i


class FirstOrderVelocityPlant:
    """Each motor follows its velocity demand with a first-order lag ``tau_s``.

    Current model (motor side): ``i = k_acc·dω/dt + k_vel·ω`` [A], ω in rad/s, so the currents
    follow the accelerating and the viscous torques. Joint values are motor values divided by
    the gear ratio.
    """

    def __init__(
        self,
        gear_ratios: Sequence[float],
        *,
        tau_s: float = 0.01,
        k_acc_a_per_rad_s2: float = 2e-4,
        k_vel_a_per_rad_s: float = 1e-3,
    ) -> None:
        self._gear = np.asarray(gear_ratios, dtype=np.float64)
        n = len(self._gear)
        self.tau_s = tau_s
        self.k_acc = k_acc_a_per_rad_s2
        self.k_vel = k_vel_a_per_rad_s
        self._w = np.zeros(n)  # motor velocity [rad/s]
        self._theta = np.zeros(n)  # motor angle [rad]
        self._q = np.zeros(n)
        self._qd = np.zeros(n)
        self._i = np.zeros(n)
        self._dw = np.zeros(n)

    def __call__(self, dt_s: float, motor_rpm: F64) -> tuple[F64, F64, F64]:
        """Advance by ``dt_s`` under the demand ``motor_rpm``; return (q, q̇, i)."""
        a = 1.0 - math.exp(-dt_s / self.tau_s) if dt_s > 0 else 0.0
        np.multiply(motor_rpm, _RPM_TO_RAD_S, out=self._dw)
        np.subtract(self._dw, self._w, out=self._dw)
        np.multiply(self._dw, a, out=self._dw)  # velocity change this step
        np.add(self._w, self._dw, out=self._w)
        self._theta += self._w * dt_s
        np.divide(self._theta, self._gear, out=self._q)
        np.divide(self._w, self._gear, out=self._qd)
        if dt_s > 0:
            self._i[:] = self.k_acc * self._dw / dt_s + self.k_vel * self._w
        return self._q, self._qd, self._i
