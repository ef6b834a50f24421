"""Energy estimate of thesis eq. 5.1 from drive feedback (pure, allocation-free).

``J_est = Σ_k |i_k|ᵀ |q̇_k| · Δt``, with ``i_k`` the averaged motor currents [A] (0x2027)
and ``q̇_k`` the joint velocities [rad/s] (0x2028 through the gear ratio) at tick ``k``, and
``Δt`` the SYNC period [s]. The unit of ``J_est`` is therefore **A·rad** (ampere × radian):
multiplied by a torque constant [N·m/A] and the gear ratio it becomes the mechanical work in
joules; the thesis uses the raw figure and calibrates the ratio against the linearized energy by
running a reference trajectory once (eq. 3.22).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


class EnergyEstimator:
    """Running sum of eq. 5.1 over ``n_axes`` axes; :meth:`update` allocates nothing."""

    def __init__(self, n_axes: int) -> None:
        self._abs_i = np.zeros(n_axes)
        self._abs_qd = np.zeros(n_axes)
        self._total = 0.0

    @property
    def total(self) -> float:
        """Accumulated estimate [A·rad]."""
        return self._total

    def reset(self) -> None:
        """Start a new sum at zero."""
        self._total = 0.0

    def update(self, current_a: F64, qd_rad_s: F64, dt_s: float) -> float:
        """Add ``|i|ᵀ|q̇|·dt`` to the sum and return the increment [A·rad]."""
        np.abs(current_a, out=self._abs_i)
        np.abs(qd_rad_s, out=self._abs_qd)
        inc = float(np.dot(self._abs_i, self._abs_qd)) * dt_s
        self._total += inc
        return inc
