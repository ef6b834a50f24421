"""The lifted system ``z' = A_z z + B_z v`` that drives the path parameter (thesis eq. 2.27).

``z = [s, ṡ, s̈]``. A constant ``v`` with ``v·K_dc > 1`` brings ``s`` to 1 in finite time. The
system is validated (stable, controllable, third order in companion-like form), discretized
exactly with a zero-order hold at the control period, and its horizon transitions
``z_{k+j} = Φ_j z_k + Γ_j v`` are tabulated once so that a prediction is one pass over tables.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.linalg import expm

from .errors import PlannerParameterError

F64 = npt.NDArray[np.float64]


def thesis_system(a: float) -> tuple[F64, F64]:
    """The thesis's family ``A_z = [[0,1,0],[0,0,1],[-a,-1,-2]]``, ``B_z = [0,0,a]`` (DC gain 1).

    Used with ``a`` = 3e-4 (one-joint, RR), 3e-2 (Tetis joint space), 3e-3 / 3e-5 (kinematic).
    """
    if not np.isfinite(a) or a <= 0.0:
        raise PlannerParameterError("lifted.a", f"must be a positive finite number, got {a!r}")
    a_z = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-a, -1.0, -2.0]])
    b_z = np.array([0.0, 0.0, a])
    return a_z, b_z


def system_from_poles(poles: tuple[float, float, float], dc_gain: float = 1.0) -> tuple[F64, F64]:
    """Companion form with the given real negative poles [1/s] and DC gain (``s/v`` at rest)."""
    p = np.asarray(poles, dtype=float)
    if p.shape != (3,) or not np.all(np.isfinite(p)) or np.any(p >= 0.0):
        raise PlannerParameterError("lifted.poles", f"need three finite negative poles, got {poles}")
    if not np.isfinite(dc_gain) or dc_gain <= 0.0:
        raise PlannerParameterError("lifted.dc_gain", f"must be positive, got {dc_gain}")
    c = np.poly(p).real  # s^3 + c1 s^2 + c2 s + c3
    a_z = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-c[3], -c[2], -c[1]]])
    b_z = np.array([0.0, 0.0, dc_gain * c[3]])
    return a_z, b_z


@dataclass(frozen=True)
class LiftedSystem:
    """A validated lifted system discretized at ``dt_s`` with horizon tables up to ``horizon_max``.

    Attributes:
        a_z, b_z: continuous-time matrices, shapes (3, 3) and (3,).
        dt_s: control period [s].
        horizon_max: number of samples tabulated (``Φ_j, Γ_j`` for ``j = 0..horizon_max``).
        ad, bd: ZOH discretization, shapes (3, 3), (3,).
        phi: shape (horizon_max + 1, 3, 3); gamma: shape (horizon_max + 1, 3).
        dc_gain: steady-state ``s`` per unit ``v``.
        poles: eigenvalues of ``a_z``.
    """

    a_z: F64
    b_z: F64
    dt_s: float
    horizon_max: int
    ad: F64 = field(init=False, repr=False)
    bd: F64 = field(init=False, repr=False)
    phi: F64 = field(init=False, repr=False)
    gamma: F64 = field(init=False, repr=False)
    dc_gain: float = field(init=False)
    poles: npt.NDArray[np.complex128] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        a = np.array(self.a_z, dtype=float)
        b = np.array(self.b_z, dtype=float).reshape(-1)
        if a.shape != (3, 3) or not np.all(np.isfinite(a)):
            raise PlannerParameterError("lifted.a_z", f"need a finite 3x3 matrix, got shape {a.shape}")
        if b.shape != (3,) or not np.all(np.isfinite(b)):
            raise PlannerParameterError("lifted.b_z", f"need a finite 3-vector, got shape {b.shape}")
        if not (np.isfinite(self.dt_s) and self.dt_s > 0.0):
            raise PlannerParameterError("dt_s", f"must be a positive period in seconds, got {self.dt_s}")
        if not (isinstance(self.horizon_max, int) and 1 <= self.horizon_max <= 5_000_000):
            raise PlannerParameterError("horizon_max", f"must be an integer in [1, 5e6], got {self.horizon_max!r}")
        poles = np.linalg.eigvals(a)
        if np.any(poles.real >= 0.0):
            raise PlannerParameterError("lifted.a_z", f"the lifted system must be stable; eigenvalues {poles}")
        ctrb = np.column_stack([b, a @ b, a @ a @ b])
        if np.linalg.matrix_rank(ctrb) < 3:
            raise PlannerParameterError("lifted.b_z", "(A_z, B_z) is not controllable")
        # z = [s, ṡ, s̈] requires the first two rows to be integrator chains.
        if not (np.allclose(a[0], [0, 1, 0]) and np.allclose(a[1], [0, 0, 1]) and b[0] == b[1] == 0):
            raise PlannerParameterError(
                "lifted.a_z",
                "rows 1-2 must read ṡ = ṡ, s̈ = s̈: A_z[0] = [0,1,0], A_z[1] = [0,0,1], "
                "B_z[0] = B_z[1] = 0 (z = [s, ṡ, s̈])",
            )
        dc = float(-(np.linalg.solve(a, b))[0])
        if not dc > 0.0:
            raise PlannerParameterError("lifted.b_z", f"DC gain must be positive, got {dc}")
        # Exact ZOH: expm([[A, B], [0, 0]] dt) = [[Ad, Bd], [0, 1]].
        aug = np.zeros((4, 4))
        aug[:3, :3] = a * self.dt_s
        aug[:3, 3] = b * self.dt_s
        e = expm(aug)
        ad, bd = e[:3, :3].copy(), e[:3, 3].copy()
        phi, gamma = _transitions(ad, bd, self.horizon_max)
        for name, val in (("a_z", a), ("b_z", b), ("ad", ad), ("bd", bd), ("phi", phi), ("gamma", gamma)):
            val.setflags(write=False)
            object.__setattr__(self, name, val)
        object.__setattr__(self, "dc_gain", dc)
        object.__setattr__(self, "poles", poles)

    @property
    def v_reach(self) -> float:
        """Smallest ``v`` for which ``s`` tends above 1 (``1 / K_dc``)."""
        return 1.0 / self.dc_gain

    def simulate(self, z0: Any, v: float, n: int) -> F64:
        """Samples ``z_0 .. z_n`` with ``v`` held (construction-time helper), shape (n + 1, 3)."""
        z = np.empty((n + 1, 3))
        z[0] = np.asarray(z0, dtype=float)
        for k in range(n):
            z[k + 1] = self.ad @ z[k] + self.bd * v
        return z

    def time_to_reach(self, v: float, z0: Any = (0.0, 0.0, 0.0)) -> int | None:
        """First sample index with ``s >= 1`` from ``z0`` with ``v`` held, or None beyond the table."""
        s = self.phi[:, 0, :] @ np.asarray(z0, dtype=float) + self.gamma[:, 0] * v
        idx = np.flatnonzero(s >= 1.0)
        return int(idx[0]) if idx.size else None

    def v_for_horizon(self, horizon: int) -> float:
        """Smallest ``v`` whose prediction from rest reaches ``s = 1`` within ``horizon`` samples
        (bisection in log v; benchmarks pick the horizon they time with it)."""
        lo, hi = 1.0001 / self.dc_gain, 1e7
        for _ in range(80):
            mid = math.sqrt(lo * hi)
            m = self.time_to_reach(mid)
            if m is None or m > horizon:
                lo = mid
            else:
                hi = mid
        return hi


def _transitions(ad: F64, bd: F64, horizon_max: int, block: int = 256) -> tuple[F64, F64]:
    """``Φ_j = A_d^j`` and ``Γ_j = Σ_{i<j} A_d^i B_d`` for ``j = 0..horizon_max``.

    Built block-wise from the exact recursion (``Φ_{kB+i} = Φ_i Φ_{kB}``,
    ``Γ_{kB+i} = Φ_i Γ_{kB} + Γ_i``) rather than the closed form ``(I - A_d)^{-1}(I - Φ_j) B_d``,
    which loses about seven digits when a slow pole puts an eigenvalue of A_d near 1.
    """
    n = horizon_max + 1
    phi = np.empty((n, 3, 3))
    gamma = np.empty((n, 3))
    b = min(block, n)
    phi[0] = np.eye(3)
    gamma[0] = 0.0
    for j in range(1, b):
        phi[j] = ad @ phi[j - 1]
        gamma[j] = ad @ gamma[j - 1] + bd
    head_phi, head_gamma = phi[:b].copy(), gamma[:b].copy()
    step_phi = ad @ head_phi[b - 1]  # Φ_b
    step_gamma = ad @ head_gamma[b - 1] + bd  # Γ_b
    base_phi, base_gamma = step_phi, step_gamma
    for start in range(b, n, b):
        stop = min(start + b, n)
        cnt = stop - start
        phi[start:stop] = head_phi[:cnt] @ base_phi
        gamma[start:stop] = head_phi[:cnt] @ base_gamma + head_gamma[:cnt]
        base_gamma = step_phi @ base_gamma + step_gamma
        base_phi = step_phi @ base_phi
    return phi, gamma
