"""Motor ↔ joint coordinates of the EPOS2 driver: the one place where sign, zero offset, gear and
encoder resolution are applied (pure: numpy only, no I/O).

The drives count in motor units: position in quadcounts (qc, 4 × encoder pulses per motor
revolution, 0x6064), velocity in rpm at the motor shaft (0x2028 / 0x60FF), current in mA
(0x2027). Everything above the driver — planner, setpoint guard, trace, telemetry — sees joint
coordinates. With, per axis, ``sign`` s ∈ {+1, −1}, ``zero_offset_rad`` q₀, gear ratio G (motor
revolutions per joint revolution) and N encoder pulses per motor revolution:

- encoder angle θ = 2π · position_qc / (4 N)  [rad at the motor shaft];
- **joint position** q = s · θ / G + q₀  — so q₀ is the joint angle at encoder zero (where
  0x6064 reads 0: the power-up position of an incremental encoder, or the position homing set);
- **joint velocity** q̇ = s · ω / G with ω the motor velocity [rad/s] (rpm · 2π / 60);
- **velocity command** motor rpm = s · G · q̇_cmd · 60 / 2π (rounded, then clamped to 0x607F);
- **current** i_joint = s · i_motor: positive current drives the joint in its positive direction
  (energy estimates use |i|, unaffected).

``s = −1`` when the motor turns the joint backwards (its positive direction is the joint's
negative one, e.g. a gear stage or a mirrored mounting). It is applied on the host: the drive's
own sensor polarity 0x2210:04 is left as stored (inverting it flips the drive's velocity feedback
against its motor and would make its velocity loop run away).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from drivers.epos2.config import AxisConfig

F64 = NDArray[np.float64]
_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True, slots=True)
class JointMap:
    """Per-axis factors of the motor → joint mapping (module docstring); arrays of one entry per axis."""

    rad_per_qc: F64  #: s · 2π / (4 N G): joint rad per quadcount (signed)
    offset_rad: F64  #: q₀: joint angle at encoder zero [rad]
    rad_s_per_rpm: F64  #: s · 2π / (60 G): joint rad/s per motor rpm (signed)
    a_per_ma: F64  #: s · 0.001: joint-signed A per motor mA
    rpm_per_rad_s: tuple[float, ...]  #: s · 60 G / 2π: motor rpm per joint rad/s (signed)

    @classmethod
    def of(cls, axes: Sequence[AxisConfig]) -> JointMap:
        """The mapping of the configured axes."""
        sign = np.array([float(a.sign) for a in axes])
        gear = np.array([a.gear_ratio for a in axes])
        qc_per_rev = np.array([4.0 * a.encoder_lines for a in axes])
        return cls(
            rad_per_qc=sign * _TWO_PI / (qc_per_rev * gear),
            offset_rad=np.array([a.zero_offset_rad for a in axes]),
            rad_s_per_rpm=sign * _TWO_PI / (60.0 * gear),
            a_per_ma=sign * 0.001,
            rpm_per_rad_s=tuple(float(x) for x in sign * gear * 60.0 / _TWO_PI),
        )

    # ---- the control tick (allocation-free: ufuncs into ``out``) ----------------------------------
    def positions(self, position_qc: F64, out: F64) -> F64:
        """Joint positions [rad] from 0x6064 values [qc], written into ``out``."""
        np.multiply(position_qc, self.rad_per_qc, out=out)
        np.add(out, self.offset_rad, out=out)
        return out

    def velocities(self, velocity_rpm: F64, out: F64) -> F64:
        """Joint velocities [rad/s] from motor velocities [rpm], written into ``out``."""
        np.multiply(velocity_rpm, self.rad_s_per_rpm, out=out)
        return out

    def currents(self, current_ma: F64, out: F64) -> F64:
        """Joint-signed motor currents [A] from 0x2027 values [mA], written into ``out``."""
        np.multiply(current_ma, self.a_per_ma, out=out)
        return out

    def command_rpm(self, axis: int, qd_rad_s: float) -> int:
        """Motor rpm (rounded, not clamped) that moves joint ``axis`` at ``qd_rad_s``."""
        return round(qd_rad_s * self.rpm_per_rad_s[axis])

    # ---- one value at a time (homing, diagnostics) ----------------------------------------------
    def joint_rad(self, axis: int, position_qc: float) -> float:
        """Joint angle [rad] of ``axis`` at encoder position ``position_qc``."""
        return float(position_qc * self.rad_per_qc[axis] + self.offset_rad[axis])

    def position_qc(self, axis: int, q_rad: float) -> float:
        """Encoder position [qc] of ``axis`` at joint angle ``q_rad`` (the inverse of :meth:`joint_rad`)."""
        return float((q_rad - self.offset_rad[axis]) / self.rad_per_qc[axis])

    def joint_rad_s(self, axis: int, rpm: float) -> float:
        """Joint velocity [rad/s] of ``axis`` at motor velocity ``rpm``."""
        return float(rpm * self.rad_s_per_rpm[axis])
