"""Setpoints of the daemon's own slow moves: hold, jog and goto-start (pure; time in ticks).

Each writes a joint setpoint ``q_d, q̇_d, q̈_d`` (arrays owned by :class:`Setpoint`) that the
daemon's control tick turns into ``u = q̇_d + k (q_d − q)`` and checks with the setpoint guard,
as it does a path's.

- hold (``ready``): ``q_d`` fixed, ``q̇_d = q̈_d = 0``;
- jog: one axis accelerates to the commanded speed (``commissioning.jog_acceleration_rad_s2``)
  and decelerates to stop ``limit_margin_rad`` inside its position limit; the daemon ends it when
  the commands stop coming (dead-man);
- goto-start: a trapezoid in joint space from where the robot is to the path's first point, every
  joint arriving together, its peak speed and acceleration within ``commissioning.goto_*``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]


@dataclass
class Setpoint:
    """The joint setpoint of one tick."""

    q: F64
    qd: F64
    qdd: F64

    @classmethod
    def zeros(cls, n: int) -> Setpoint:
        return cls(np.zeros(n), np.zeros(n), np.zeros(n))

    def hold(self, q: F64) -> None:
        """Hold at ``q``: no speed, no acceleration."""
        np.copyto(self.q, q)
        self.qd.fill(0.0)
        self.qdd.fill(0.0)


@dataclass
class Trapezoid:
    """A synchronized joint-space trapezoid from ``start`` to ``end`` (every joint at the same
    fraction ``σ(t)`` of its distance), its peak joint speed ``v_max`` and acceleration ``a_max``."""

    start: F64
    end: F64
    v_max: float
    a_max: float
    distance: float = field(init=False)  #: the largest joint distance [rad]
    duration_s: float = field(init=False)
    _t_acc: float = field(init=False)
    _v: float = field(init=False)  #: peak σ-speed × distance [rad/s]

    def __post_init__(self) -> None:
        self.distance = float(np.max(np.abs(self.end - self.start))) if self.start.size else 0.0
        d, v, a = self.distance, self.v_max, self.a_max
        if d <= 0.0:
            self._t_acc = self._v = self.duration_s = 0.0
            return
        if d >= v * v / a:  # reaches v_max: accelerate, cruise, decelerate
            self._t_acc, self._v = v / a, v
            self.duration_s = d / v + v / a
        else:  # a triangle
            self._t_acc = math.sqrt(d / a)
            self._v = a * self._t_acc
            self.duration_s = 2.0 * self._t_acc

    def sample(self, t: float, out: Setpoint) -> bool:
        """The setpoint at ``t`` seconds into the move into ``out``; True once it has arrived."""
        d, a, ta, end = self.distance, self.a_max, self._t_acc, self.duration_s
        if d <= 0.0 or t >= end:
            out.hold(self.end)
            return True
        if t < ta:
            x, xd, xdd = 0.5 * a * t * t, a * t, a
        elif t < end - ta:
            x, xd, xdd = 0.5 * a * ta * ta + self._v * (t - ta), self._v, 0.0
        else:
            r = end - t
            x, xd, xdd = d - 0.5 * a * r * r, a * r, -a
        scale = 1.0 / d
        np.subtract(self.end, self.start, out=out.qd)  # the direction, scaled below
        np.multiply(out.qd, x * scale, out=out.q)
        np.add(out.q, self.start, out=out.q)
        np.multiply(out.qd, xdd * scale, out=out.qdd)
        np.multiply(out.qd, xd * scale, out=out.qd)
        return False


class Jog:
    """One axis at a commanded speed, within its position limits (less a margin)."""

    def __init__(self, position_min: F64, position_max: F64, acceleration: float, margin: float, dt_s: float) -> None:
        self._lo_cfg = position_min + margin
        self._hi_cfg = position_max - margin
        self.lo = self._lo_cfg.copy()
        self.hi = self._hi_cfg.copy()
        self.acc = acceleration
        self.dt = dt_s
        self.axis = -1
        self.target = 0.0  #: commanded speed of the axis [rad/s]
        self.at_limit = False  #: the axis stopped at its limit

    def allow_from(self, q: F64) -> None:
        """A joint standing outside its range (less the margin) at ``q`` may jog back toward it,
        never further out: its bound on that side is ``q`` (the guard's :meth:`allow_from`)."""
        np.minimum(self._lo_cfg, q, out=self.lo)
        np.maximum(self._hi_cfg, q, out=self.hi)

    def start(self, sp: Setpoint, q: F64, axis: int, velocity: float) -> None:
        """Begin (or redirect) a jog of ``axis`` from the current setpoint (or ``q`` when holding)."""
        if axis != self.axis:
            if self.axis >= 0:
                sp.qd[self.axis] = 0.0
                sp.qdd[self.axis] = 0.0
            self.axis = axis
        self.target = velocity
        self.at_limit = False

    def step(self, sp: Setpoint) -> None:
        """One tick: the axis's speed toward the target (acceleration-limited), braking to stop
        inside the limit; the other axes hold."""
        k = self.axis
        if k < 0:
            return
        q, v, a, dt = float(sp.q[k]), float(sp.qd[k]), self.acc, self.dt
        target = self.target
        lo, hi = float(self.lo[k]), float(self.hi[k])
        # braking distance at the current speed: stop before the limit
        braking = v * v / (2.0 * a)
        if (
            (v > 0.0 and q + braking >= hi)
            or (v < 0.0 and q - braking <= lo)
            or (target > 0.0 and q >= hi)
            or (target < 0.0 and q <= lo)
        ):
            target = 0.0
            self.at_limit = True
        dv = max(-a * dt, min(a * dt, target - v))
        v_new = v + dv
        q_new = q + 0.5 * (v + v_new) * dt
        q_new = min(max(q_new, lo), hi) if math.isfinite(q_new) else q
        sp.q[k] = q_new
        sp.qd[k] = v_new
        sp.qdd[k] = dv / dt

    def halt(self, sp: Setpoint) -> None:
        """The dead-man stop: the setpoint stops where it is (speed 0 at once)."""
        if self.axis >= 0:
            sp.qd[self.axis] = 0.0
            sp.qdd[self.axis] = 0.0
        self.axis = -1
        self.target = 0.0
