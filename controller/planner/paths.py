"""Paths ``f(s)``, ``s ∈ [0, 1]``, with derivatives ``f', f'', f'''`` (thesis eq. 2.18, 2.22).

A path maps the path parameter to joint positions (joint space) or to a task vector (task
space); the planner does not care which, it sees ``dim`` components. Every path can be turned
into a :class:`TabulatedPath` (grid of ``f, f', f'', f'''`` evaluated by cubic Hermite
interpolation), which is the form the planner kernel evaluates in its hot loop.

``evaluate(s, out)`` writes into a caller buffer of shape ``(k, len(s), dim)`` with
``k ∈ {1, 2, 3, 4}`` rows for ``f, f', f'', f'''``.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from .errors import PathError

F64 = npt.NDArray[np.float64]
Space = Literal["joint", "task"]

#: Default number of nodes of a tabulated path.
DEFAULT_GRID = 4097
#: the largest magnitude of a coefficient (offset, amplitude, waypoint): with the frequencies
#: below, the third derivative stays far from overflowing a double (1e100 · 1e90)
MAX_COEFFICIENT = 1e100
#: the largest angular frequency in s [rad per unit s] (a million nodes resolve ~2e4)
MAX_FREQUENCY = 1e30
#: the smallest gap between a spline's knots (a share of s ∈ [0, 1]): the third derivative grows as gap⁻³
MIN_KNOT_GAP = 1e-12


def _bounded(values: npt.ArrayLike, limit: float, name: str, what: str) -> None:
    """PathError naming ``name`` when a value is NaN, inf or beyond ``±limit``."""
    a = np.asarray(values, dtype=float)
    if not np.all(np.abs(a) <= limit):  # NaN too
        bad = a.reshape(-1)[~(np.abs(a.reshape(-1)) <= limit)][0]
        raise PathError(name, f"{what} {bad:g} is not finite or beyond ±{limit:g}")


def _check_out(s: F64, out: F64, dim: int) -> int:
    if out.ndim != 3 or out.shape[1] != s.shape[0] or out.shape[2] != dim or not 1 <= out.shape[0] <= 4:
        raise PathError("out", f"need shape (1..4, {s.shape[0]}, {dim}), got {out.shape}")
    return int(out.shape[0])


class GeometricPath(ABC):
    """A path of ``dim`` components over ``s ∈ [0, 1]``."""

    #: "joint" (q_d = f(s), radians) or "task" (p_d = f(s), task units)
    space: Space = "joint"

    @property
    @abstractmethod
    def dim(self) -> int:
        """Number of components."""

    @abstractmethod
    def evaluate(self, s: F64, out: F64) -> F64:
        """Writes ``f, f', f'', f'''`` (as many rows as ``out`` has) at ``s``, shape (k, len(s), dim)."""

    def values(self, s: npt.ArrayLike, order: int = 2) -> F64:
        """Allocating convenience: shape ``(order + 1, len(s), dim)``."""
        sa = np.atleast_1d(np.asarray(s, dtype=float))
        out = np.empty((order + 1, sa.shape[0], self.dim))
        return self.evaluate(sa, out)

    def max_frequency(self) -> float:
        """Largest angular frequency in s [rad per unit s]; sets the default tabulation grid."""
        return 0.0

    def grid_nodes(self, grid_n: int | None = None) -> float:
        """The nodes :meth:`tabulate` makes for ``grid_n`` (None: adaptive), without making them;
        ``inf`` when the adaptive grid is beyond any number (a frequency of 1e300)."""
        if grid_n is not None:
            return float(grid_n)
        # h·ω ≤ 0.02 keeps the Hermite error near (hω)^4/384 ≈ 4e-10 of the amplitude.
        nodes = self.max_frequency() / 0.02
        if not nodes < 2.0**62:  # also NaN and inf
            return math.inf
        return float(max(DEFAULT_GRID, math.ceil(nodes) + 1))

    def tabulate(self, grid_n: int | None = None) -> TabulatedPath:
        """This path on a uniform grid of ``grid_n`` nodes (cubic Hermite between nodes)."""
        nodes = self.grid_nodes(grid_n)
        if not math.isfinite(nodes):
            raise PathError(
                "grid_n", f"the adaptive grid of a path of frequency {self.max_frequency():g} is not finite"
            )
        if nodes < 2:
            raise PathError("grid_n", f"need at least 2 nodes, got {grid_n}")
        s = np.linspace(0.0, 1.0, int(nodes))
        table = self.values(s, order=3)
        return TabulatedPath(table, space=self.space)


@dataclass(frozen=True)
class SinusoidTerm:
    """One term ``amplitude · sin(omega · s + phase)`` (``kind="cos"`` for cosine) on ``component``."""

    component: int
    amplitude: float
    omega: float
    phase: float = 0.0
    kind: Literal["sin", "cos"] = "sin"


class SinusoidPath(GeometricPath):
    """Sum of sinusoids per component plus an offset: the RR circle, task-space circle and star.

    ``f_i(s) = offset_i + Σ_terms A sin(ω s + φ)`` (cos terms are sin with φ + π/2).
    """

    def __init__(self, offset: Sequence[float], terms: Sequence[SinusoidTerm], space: Space = "joint"):
        off = np.asarray(offset, dtype=float).reshape(-1)
        if off.size < 1:
            raise PathError("path.offset", f"need a vector, got {offset!r}")
        _bounded(off, MAX_COEFFICIENT, "path.offset", "an offset")
        self._offset = off
        self.space = space
        comp, amp, om, ph = [], [], [], []
        for k, t in enumerate(terms):
            if not 0 <= t.component < off.size:
                raise PathError(f"path.terms[{k}].component", f"{t.component} not in [0, {off.size})")
            _bounded([t.amplitude, t.phase], MAX_COEFFICIENT, f"path.terms[{k}]", "an amplitude or phase")
            _bounded(t.omega, MAX_FREQUENCY, f"path.terms[{k}].omega_pi", "the angular frequency")
            comp.append(t.component)
            amp.append(t.amplitude)
            om.append(t.omega)
            ph.append(t.phase + (math.pi / 2 if t.kind == "cos" else 0.0))
        self._comp = np.array(comp, dtype=int)
        self._amp = np.array(amp, dtype=float)
        self._omega = np.array(om, dtype=float)
        self._phase = np.array(ph, dtype=float)

    @property
    def dim(self) -> int:
        return int(self._offset.size)

    def max_frequency(self) -> float:
        return float(np.max(np.abs(self._omega))) if self._omega.size else 0.0

    def evaluate(self, s: F64, out: F64) -> F64:
        k = _check_out(s, out, self.dim)
        out.fill(0.0)
        out[0] += self._offset
        for c, a, w, p in zip(self._comp, self._amp, self._omega, self._phase, strict=True):
            arg = w * s + p
            sn, cs = np.sin(arg), np.cos(arg)
            out[0, :, c] += a * sn
            if k > 1:
                out[1, :, c] += a * w * cs
            if k > 2:
                out[2, :, c] -= a * w * w * sn
            if k > 3:
                out[3, :, c] -= a * w**3 * cs
        return out


class FourierPath(GeometricPath):
    """Per-component Fourier series ``a0 + Σ_i a_i cos(i ω s) + b_i sin(i ω s)`` (thesis Table 4.1).

    The thesis fitted the series in time; along the path its argument is ``i·ω·s`` with ``ω``
    chosen so that the path makes its turns over ``s ∈ [0, 1]`` (Tetis: two turns, ω = 4π).
    Args:
        a0: shape (dim,); a, b: shape (dim, n_harmonics); omega [rad per unit s].
    """

    def __init__(
        self,
        a0: Sequence[float],
        a: Sequence[Sequence[float]],
        b: Sequence[Sequence[float]],
        omega: float,
        space: Space = "joint",
    ):
        self._a0 = np.asarray(a0, dtype=float).reshape(-1)
        self._a = np.asarray(a, dtype=float)
        self._b = np.asarray(b, dtype=float)
        n = self._a0.size
        if self._a.ndim != 2 or self._a.shape[0] != n or self._b.shape != self._a.shape:
            raise PathError("path.a", f"a and b need shape ({n}, n_harmonics), got {self._a.shape}, {self._b.shape}")
        for name, coefficients in (("path.a0", self._a0), ("path.a", self._a), ("path.b", self._b)):
            _bounded(coefficients, MAX_COEFFICIENT, name, "a coefficient")
        if not (math.isfinite(omega) and omega > 0):
            raise PathError("path.omega", f"must be positive, got {omega}")
        _bounded(omega * max(1, self._a.shape[1]), MAX_FREQUENCY, "path.omega_pi", "the top harmonic's frequency")
        self._omega = float(omega)
        self.space = space

    @property
    def dim(self) -> int:
        return int(self._a0.size)

    def max_frequency(self) -> float:
        return float(self._omega * self._a.shape[1])

    def evaluate(self, s: F64, out: F64) -> F64:
        k = _check_out(s, out, self.dim)
        out.fill(0.0)
        out[0] += self._a0
        for i in range(1, self._a.shape[1] + 1):
            w = i * self._omega
            cs, sn = np.cos(w * s), np.sin(w * s)
            ai, bi = self._a[:, i - 1], self._b[:, i - 1]
            out[0] += np.outer(cs, ai) + np.outer(sn, bi)
            if k > 1:
                out[1] += w * (np.outer(-sn, ai) + np.outer(cs, bi))
            if k > 2:
                out[2] += w * w * (np.outer(-cs, ai) + np.outer(-sn, bi))
            if k > 3:
                out[3] += w**3 * (np.outer(sn, ai) + np.outer(-cs, bi))
        return out


class LinePath(GeometricPath):
    """Straight line ``f(s) = start + s (end - start)``; ``LinePath([0], [q_f])`` is the thesis's ``s·q_f``."""

    def __init__(self, start: Sequence[float], end: Sequence[float], space: Space = "joint"):
        self._start = np.asarray(start, dtype=float).reshape(-1)
        self._delta = np.asarray(end, dtype=float).reshape(-1) - self._start
        if self._start.size < 1 or self._delta.size != self._start.size:
            raise PathError("path.end", "start and end need the same non-zero length")
        _bounded(self._start, MAX_COEFFICIENT, "path.start", "a start point entry")
        _bounded(self._start + self._delta, MAX_COEFFICIENT, "path.end", "an end point entry")
        self.space = space

    @property
    def dim(self) -> int:
        return int(self._start.size)

    def evaluate(self, s: F64, out: F64) -> F64:
        k = _check_out(s, out, self.dim)
        out.fill(0.0)
        out[0] = self._start + np.outer(s, self._delta)
        if k > 1:
            out[1] += self._delta
        return out


class SplinePath(GeometricPath):
    """A C² cubic spline through waypoints (``scipy.interpolate.CubicSpline``).

    Args:
        waypoints: shape (K, dim), K ≥ 2.
        knots: increasing s values of the waypoints, from 0 to 1 (default: chord-length spacing).
        bc: ``"clamped"`` (zero slope at the ends), ``"natural"`` or ``"not-a-knot"``.
    """

    def __init__(
        self,
        waypoints: Sequence[Sequence[float]],
        knots: Sequence[float] | None = None,
        bc: Literal["clamped", "natural", "not-a-knot"] = "not-a-knot",
        space: Space = "joint",
    ):
        from scipy.interpolate import CubicSpline  # construction only

        w = np.asarray(waypoints, dtype=float)
        if w.ndim != 2 or w.shape[0] < 2:
            raise PathError("path.waypoints", f"need a (K >= 2, dim) array, got shape {w.shape}")
        _bounded(w, MAX_COEFFICIENT, "path.waypoints", "a waypoint entry")
        if knots is None:
            chord = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(w, axis=0), axis=1))]
            if chord[-1] <= 0.0:
                raise PathError("path.waypoints", "all waypoints coincide")
            kn = chord / chord[-1]
            gaps = np.diff(kn)
            if not np.all(gaps >= MIN_KNOT_GAP):
                k = int(np.argmin(gaps))
                raise PathError(
                    "path.waypoints",
                    f"waypoints {k + 1} and {k + 2} are {gaps[k]:.3g} of the path's chord length apart, below "
                    f"{MIN_KNOT_GAP:g} (the chord-length knots; remove the repeated waypoint or give knots)",
                )
        else:
            kn = np.asarray(knots, dtype=float)
        if kn.shape != (w.shape[0],) or kn[0] != 0.0 or kn[-1] != 1.0 or np.any(np.diff(kn) <= 0):
            raise PathError("path.knots", "need strictly increasing knots from 0 to 1, one per waypoint")
        if not np.all(np.diff(kn) >= MIN_KNOT_GAP):
            raise PathError(
                "path.knots", f"knots closer than {MIN_KNOT_GAP:g} (the third derivative grows as the gap^-3)"
            )
        if w.shape[0] < 4 and bc == "not-a-knot":
            bc = "natural"
        self._spline = CubicSpline(kn, w, bc_type=bc, axis=0)
        self._dim = int(w.shape[1])
        self._min_gap = float(np.min(np.diff(kn)))
        self.space = space

    @property
    def dim(self) -> int:
        return self._dim

    def max_frequency(self) -> float:
        return 2 * math.pi / self._min_gap

    def evaluate(self, s: F64, out: F64) -> F64:
        k = _check_out(s, out, self.dim)
        for d in range(k):
            out[d] = self._spline(s, d)
        return out


class TabulatedPath(GeometricPath):
    """``f, f', f'', f'''`` on a uniform grid over [0, 1], cubic Hermite in between.

    ``f`` is interpolated with its slope ``f'``, ``f'`` with ``f''`` and ``f''`` with ``f'''``;
    the kernel evaluates exactly this interpolant. Args: ``table`` of shape (4, G, dim).
    """

    def __init__(self, table: npt.ArrayLike, space: Space = "joint"):
        t = np.array(table, dtype=float)
        if t.ndim != 3 or t.shape[0] != 4 or t.shape[1] < 2:
            raise PathError("path.table", f"need shape (4, G >= 2, dim), got {t.shape}")
        if not np.all(np.isfinite(t)):
            raise PathError("path.table", "non-finite entry in the path table")
        t.setflags(write=False)
        self.table = t
        self.space = space

    @property
    def dim(self) -> int:
        return int(self.table.shape[2])

    @property
    def grid_n(self) -> int:
        """Number of nodes G."""
        return int(self.table.shape[1])

    def kernel_layout(self) -> F64:
        """The table as the kernel reads it: C-contiguous (G, 4, dim)."""
        return np.ascontiguousarray(self.table.transpose(1, 0, 2))

    def grid_nodes(self, grid_n: int | None = None) -> float:
        return float(self.grid_n if grid_n is None else grid_n)

    def tabulate(self, grid_n: int | None = None) -> TabulatedPath:
        return self if grid_n is None or grid_n == self.grid_n else super().tabulate(grid_n)

    def evaluate(self, s: F64, out: F64) -> F64:
        """Hermite values of rows 0..2 (and the slope of row 2's interpolant for row 3)."""
        k = _check_out(s, out, self.dim)
        last = self.grid_n - 1
        h = 1.0 / last
        u = np.clip(s, 0.0, 1.0) * last
        g = np.minimum(u.astype(int), last - 1)
        t = (u - g)[:, None]
        t2, t3 = t * t, t * t * t
        b00, b10, b01, b11 = 2 * t3 - 3 * t2 + 1, (t3 - 2 * t2 + t) * h, -2 * t3 + 3 * t2, (t3 - t2) * h
        d00, d10, d01, d11 = (6 * t2 - 6 * t) / h, 3 * t2 - 4 * t + 1, (-6 * t2 + 6 * t) / h, 3 * t2 - 2 * t
        tab = self.table
        for d in range(min(k, 3)):
            y0, y1, dy0, dy1 = tab[d, g], tab[d, g + 1], tab[d + 1, g], tab[d + 1, g + 1]
            out[d] = b00 * y0 + b10 * dy0 + b01 * y1 + b11 * dy1
            if d == 2 and k > 3:
                out[3] = d00 * y0 + d10 * dy0 + d01 * y1 + d11 * dy1
        return out
