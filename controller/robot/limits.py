"""Joint limits of a robot: position, velocity, acceleration and torque, per joint, symmetric but
for positions. A limit that is not known is ``inf`` (positions: ``±inf``), never a guess.

The built-in robots carry the limits their hardware documents; a site's configuration overlays
its own (``[limits]`` of the service and scenario configs, :mod:`controller.config.limits`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]

#: Tetis (Appendix B): Harmonic Drive FHA-11C-100 (joints 1, 2) and FHA-8C-100 (joints 3, 4), the
#: actuators its armatures identify (controller/robot/builtin.py): maximum output torques
#: 11 / 4.8 N·m. Their maximum output speed (60 r/min at ratio 100: 2π rad/s) bounds the joints.
TETIS_MAX_TORQUE_NM = (11.0, 11.0, 4.8, 4.8)
TETIS_MAX_VELOCITY_RAD_S = (2 * math.pi,) * 4


@dataclass(frozen=True)
class JointLimits:
    """Per-joint limits, each shape (n,): ``position_min/max`` [rad], ``velocity`` [rad/s],
    ``acceleration`` [rad/s²] and ``torque`` [N·m] (symmetric: |x| ≤ limit); ``jerk`` [rad/s³] or
    None (no jerk limit: the robots document none; a site's ``[limits]`` may set one)."""

    position_min: F64
    position_max: F64
    velocity: F64
    acceleration: F64
    torque: F64
    jerk: F64 | None = None

    @property
    def joints(self) -> int:
        return int(self.velocity.shape[0])

    @classmethod
    def none(cls, n: int) -> JointLimits:
        """No limit known for any of ``n`` joints."""
        inf = np.full(n, math.inf)
        return cls(-inf.copy(), inf.copy(), inf.copy(), inf.copy(), inf.copy())

    def replaced(
        self,
        *,
        position: Sequence[tuple[float, float]] | None = None,
        velocity: Sequence[float] | None = None,
        acceleration: Sequence[float] | None = None,
        torque: Sequence[float] | None = None,
        jerk: Sequence[float] | None = None,
    ) -> JointLimits:
        """These limits with the given ones replacing them (None keeps the current ones)."""
        lo, hi = self.position_min, self.position_max
        if position is not None:
            lo = np.array([p[0] for p in position], dtype=float)
            hi = np.array([p[1] for p in position], dtype=float)
        return JointLimits(
            position_min=lo,
            position_max=hi,
            velocity=self.velocity if velocity is None else np.array(velocity, dtype=float),
            acceleration=self.acceleration if acceleration is None else np.array(acceleration, dtype=float),
            torque=self.torque if torque is None else np.array(torque, dtype=float),
            jerk=self.jerk if jerk is None else np.array(jerk, dtype=float),
        )

    def as_dict(self) -> dict[str, list[float] | list[list[float]]]:
        """JSON-able form (inf stays inf: callers write strict JSON through their own encoder)."""
        return {
            "position_rad": [[float(a), float(b)] for a, b in zip(self.position_min, self.position_max, strict=True)],
            "velocity_rad_s": self.velocity.tolist(),
            "acceleration_rad_s2": self.acceleration.tolist(),
            "torque_nm": self.torque.tolist(),
        }


def builtin_limits(name: str, n: int) -> JointLimits:
    """The limits a built-in robot documents (``"tetis"``: actuator torque and speed), else none."""
    limits = JointLimits.none(n)
    if name == "tetis" and n == 4:
        return limits.replaced(velocity=TETIS_MAX_VELOCITY_RAD_S, torque=TETIS_MAX_TORQUE_NM)
    return limits
