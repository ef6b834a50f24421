"""The setpoint guard: between the planner and the drives, independent of the planner.

Pure (arrays in, a verdict out; no I/O, no clock), shared by the service's control tick
(:mod:`controller.service.tick`) and the closed-loop scenarios of ``ebplan sim``. Every control
tick, before a command leaves:

- the setpoint's joint positions lie within ``[limits].joint_position_rad``, its velocities and
  accelerations within ``joint_velocity_rad_s`` / ``joint_acceleration_rad_s2`` (``[limits]``, or
  the robot's built-in limits);
- the command (a joint velocity for velocity-mode drives) stays within the velocity limits, and
  its change per tick within the acceleration limits;
- the path speed ``ṡ`` changes by at most ``guard.path_speed_step_max`` per tick;
- the measured joints stay within the position limits and the tracking error
  ``max |q_d − q|`` within ``guard.tracking_error_rad`` (checked on the drives' answer to the
  tick's command, :meth:`controller.service.tick.ControlTick.settle`: it stops the next one).

A NaN anywhere trips it too. The stop at the end of the path (the planner's FINISHED: ``ṡ`` and
the feed-forward drop to 0 at ``s = 1``) is exempt from the two change-per-tick bounds: a stop
is always allowed. The checks allocate nothing (``out=`` ufuncs into owned buffers, a ``dot``
into a 0-d probe); only a trip builds its message.

Before anything moves, :func:`start_check` runs the planner's own offline prediction at the
configured budget (thesis chapter 3: the ``v`` the budget leads to, then the lifted trajectory
with that ``v`` held) and refuses a budget that would make the path jump: a peak joint speed or
acceleration beyond the limits, a path-speed step beyond the bound, or a path leaving the
position limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
import numpy.typing as npt

from controller.planner import TabulatedPath, Timing
from controller.planner.errors import PlannerError
from controller.robot.limits import JointLimits

F64 = npt.NDArray[np.float64]


class GuardCode(IntEnum):
    """Why the guard stopped a run (0: it did not)."""

    OK = 0
    SETPOINT_POSITION = 1
    SETPOINT_VELOCITY = 2
    SETPOINT_ACCELERATION = 3
    COMMAND_VELOCITY = 4
    COMMAND_ACCELERATION = 5
    PATH_SPEED_STEP = 6
    TRACKING_ERROR = 7
    MEASURED_POSITION = 8
    PATH_JUMP = 9


#: what each code bounds, and where the bound is configured
_WHAT = {
    GuardCode.SETPOINT_POSITION: ("setpoint position", "rad", "limits.joint_position_rad"),
    GuardCode.SETPOINT_VELOCITY: ("setpoint velocity", "rad/s", "limits.joint_velocity_rad_s"),
    GuardCode.SETPOINT_ACCELERATION: ("setpoint acceleration", "rad/s²", "limits.joint_acceleration_rad_s2"),
    GuardCode.COMMAND_VELOCITY: ("commanded velocity", "rad/s", "limits.joint_velocity_rad_s"),
    GuardCode.COMMAND_ACCELERATION: (
        "commanded acceleration (change of the command per tick / period)",
        "rad/s²",
        "limits.joint_acceleration_rad_s2",
    ),
    GuardCode.PATH_SPEED_STEP: ("path speed change per tick |Δṡ|", "1/s", "guard.path_speed_step_max"),
    GuardCode.TRACKING_ERROR: ("tracking error |q_d − q|", "rad", "guard.tracking_error_rad"),
    GuardCode.MEASURED_POSITION: ("measured position", "rad", "limits.joint_position_rad"),
    GuardCode.PATH_JUMP: (
        "path parameter step Δs in one tick (more than the path speed allows)",
        "",
        "guard.path_speed_step_max",
    ),
}


@dataclass(frozen=True)
class GuardLimits:
    """The guard's bounds, arrays of shape (n,) per joint; ``inf`` = no bound."""

    position_min: F64
    position_max: F64
    velocity: F64  #: |q̇_d| and |u| [rad/s]
    acceleration: F64  #: |q̈_d| and |Δu|/Δt [rad/s²]
    path_speed_step: float  #: |ṡ_k − ṡ_(k−1)| [1/s]
    tracking_error: float  #: max |q_d − q| [rad] (or [mm] for a task path in sim)
    dt_s: float  #: control period [s]
    tracking_unit: str = "rad"

    @property
    def joints(self) -> int:
        return int(self.velocity.shape[0])

    @classmethod
    def of(
        cls,
        limits: JointLimits,
        *,
        path_speed_step: float,
        tracking_error: float,
        dt_s: float,
        command_velocity: float = math.inf,
        tracking_unit: str = "rad",
    ) -> GuardLimits:
        """From the robot's :class:`JointLimits` (velocities capped at ``command_velocity``)."""
        return cls(
            position_min=limits.position_min.astype(float).copy(),
            position_max=limits.position_max.astype(float).copy(),
            velocity=np.minimum(limits.velocity.astype(float), command_velocity),
            acceleration=limits.acceleration.astype(float).copy(),
            path_speed_step=float(path_speed_step),
            tracking_error=float(tracking_error),
            dt_s=float(dt_s),
            tracking_unit=tracking_unit,
        )


class SetpointGuard:
    """The per-tick checks; every buffer is allocated here, none in a check.

    Each ``check_*`` returns a :class:`GuardCode` value (0 = OK). After a trip, :attr:`code`,
    :attr:`joint` (0-based, or -1), :attr:`value` and :attr:`limit` say what broke, and
    :meth:`message` says it in words. A tripped guard stays tripped until :meth:`reset`.
    """

    def __init__(self, limits: GuardLimits) -> None:
        n = limits.joints
        self.limits = limits
        self._lo = np.array(limits.position_min, dtype=float)
        self._hi = np.array(limits.position_max, dtype=float)
        self._vel = np.array(limits.velocity, dtype=float)
        self._acc = np.array(limits.acceleration, dtype=float)
        self._step = float(limits.path_speed_step)
        self._track = np.full(n, float(limits.tracking_error))
        self._inv_dt = np.array(1.0 / limits.dt_s)
        self._a = np.zeros(n)
        self._f1 = np.zeros(n)
        self._b1 = np.zeros(n, dtype=bool)
        self._b2 = np.zeros(n, dtype=bool)
        self._ones = np.ones(n)
        self._probe = np.zeros(())
        self._u_prev = np.zeros(n)
        self._sd_prev = 0.0
        self._s_prev = 0.0
        self._dt = float(limits.dt_s)
        self.code = GuardCode.OK
        self.joint = -1
        self.value = 0.0
        self.limit = 0.0

    #: how far beyond where a joint stood a hold or a jog may measure it (noise, following error)
    OUTSIDE_SLACK_RAD = 0.02

    def allow_from(self, q: F64) -> None:
        """The daemon's own moves (hold, jog, goto-start) from a pose ``q`` where joints may stand
        outside their position limits (before the zero offsets are set, or after a power loss):
        each such joint may hold there and move back toward its range, never further out; its
        bound on that side is widened to ``q`` (plus :attr:`OUTSIDE_SLACK_RAD`). A joint within its
        range keeps the configured bounds, so ``allow_from`` at a pose within every range restores
        them. A run's own guard (the control tick's) keeps the configured limits."""
        lo, hi, slack = self.limits.position_min, self.limits.position_max, self.OUTSIDE_SLACK_RAD
        np.copyto(self._lo, np.where(q < lo, q - slack, lo))
        np.copyto(self._hi, np.where(q > hi, q + slack, hi))

    def reset(self) -> None:
        """At rest again (a new run): previous command and path speed 0, not tripped."""
        self._u_prev.fill(0.0)
        self._sd_prev = 0.0
        self._s_prev = 0.0
        self.code = GuardCode.OK
        self.joint = -1
        self.value = self.limit = 0.0

    # -- the allocation-free core ------------------------------------------------------------
    # Comparisons go into bool buffers and are counted by a float dot product: a comparison
    # into a float output, or a bool dot, allocates a casting buffer (~1-5 KB) on every call.
    def _any(self) -> bool:
        np.copyto(self._f1, self._b1)
        np.dot(self._f1, self._ones, out=self._probe)
        return bool(self._probe.item() != 0.0)

    def _beyond(self, x: F64, limit: F64) -> bool:
        """Any ``|x| > limit`` or NaN in ``x``."""
        b1, b2 = self._b1, self._b2
        np.abs(x, out=self._a)
        np.greater(self._a, limit, out=b1)
        np.not_equal(x, x, out=b2)  # NaN
        np.logical_or(b1, b2, out=b1)
        return self._any()

    def _outside(self, x: F64) -> bool:
        """Any ``x`` outside ``[position_min, position_max]`` or NaN."""
        b1, b2 = self._b1, self._b2
        np.greater(x, self._hi, out=b1)
        np.less(x, self._lo, out=b2)
        np.logical_or(b1, b2, out=b1)
        np.not_equal(x, x, out=b2)
        np.logical_or(b1, b2, out=b1)
        return self._any()

    # -- the checks --------------------------------------------------------------------------
    def check_setpoint(self, q: F64, qd: F64, qdd: F64, s: float, sd: float, stopping: bool = False) -> int:
        """The planner's setpoint ``q_d, q̇_d, q̈_d`` and its path position and speed ``s, ṡ``.

        ``stopping``: the planner finished the path (``ṡ`` drops to 0 at ``s = 1``): the path-speed
        step is not checked (a stop is always allowed), but the last step to ``s = 1`` is.
        """
        if self.code:
            return int(self.code)
        if self._outside(q):
            return self._trip(GuardCode.SETPOINT_POSITION, q, None)
        if self._beyond(qd, self._vel):
            return self._trip(GuardCode.SETPOINT_VELOCITY, qd, self._vel)
        if self._beyond(qdd, self._acc):
            return self._trip(GuardCode.SETPOINT_ACCELERATION, qdd, self._acc)
        return self.check_path_speed(s, sd, stopping)

    def check_path_speed(self, s: float, sd: float, stopping: bool = False) -> int:
        """The path speed ``ṡ`` changed by at most ``path_speed_step`` since the last tick (not
        checked while ``stopping``), and ``s`` moved by no more than that speed allows: the step
        onto ``s = 1`` that finishes the path must be one the previous speed could make (a planner
        that jumps to the end in a tick has not followed the path)."""
        if self.code:
            return int(self.code)
        step = sd - self._sd_prev
        if not stopping and not -self._step <= step <= self._step:
            self.code, self.joint, self.value, self.limit = GuardCode.PATH_SPEED_STEP, -1, step, self._step
            return int(self.code)
        ds = s - self._s_prev
        reach = 2.0 * (abs(self._sd_prev) + self._step) * self._dt + 1e-9
        if not -1e-9 <= ds <= reach:
            self.code, self.joint, self.value, self.limit = GuardCode.PATH_JUMP, -1, ds, reach
            return int(self.code)
        self._sd_prev = sd
        self._s_prev = s
        return 0

    def check_position(self, q: F64) -> int:
        """The measured joints ``q`` within the position limits."""
        if self.code:
            return int(self.code)
        if self._outside(q):
            return self._trip(GuardCode.MEASURED_POSITION, q, None)
        return 0

    def check_command(self, u: F64, stopping: bool = False) -> int:
        """The joint velocity command ``u`` and its change since the last accepted one.

        ``stopping``: a command toward rest after the path end; its change is not checked.
        """
        if self.code:
            return int(self.code)
        if self._beyond(u, self._vel):
            return self._trip(GuardCode.COMMAND_VELOCITY, u, self._vel)
        if not stopping:
            np.subtract(u, self._u_prev, out=self._a)
            np.multiply(self._a, self._inv_dt, out=self._a)
            if self._beyond(self._a, self._acc):
                rate = self._a.copy()
                return self._trip(GuardCode.COMMAND_ACCELERATION, rate, self._acc)
        np.copyto(self._u_prev, u)
        return 0

    def check_tracking(self, q_d: F64, q: F64) -> int:
        """The measured joints ``q`` within the position limits and ``max |q_d − q|`` within the bound."""
        if self.check_position(q):
            return int(self.code)
        np.subtract(q_d, q, out=self._a)
        err = self._a.copy() if self._beyond(self._a, self._track) else None
        if err is not None:
            return self._trip(GuardCode.TRACKING_ERROR, err, self._track)
        return 0

    def check_error(self, error: F64) -> int:
        """The tracking error given directly (e.g. task-space ``p_d − p`` in ``sim``)."""
        if self.code:
            return int(self.code)
        if error.shape != self._track.shape:
            track = np.full(error.shape, self._track[0])
            if np.any(~(np.abs(error) <= track)):
                return self._trip(GuardCode.TRACKING_ERROR, np.asarray(error, dtype=float), track)
            return 0
        np.copyto(self._a, error)
        if self._beyond(self._a, self._track):
            return self._trip(GuardCode.TRACKING_ERROR, self._a.copy(), self._track)
        return 0

    # -- a trip (allocating: once) -----------------------------------------------------------
    def _trip(self, code: GuardCode, x: F64, limit: F64 | None) -> int:
        xs = np.asarray(x, dtype=float)
        if limit is None:  # position: distance outside [min, max]
            excess = np.maximum(xs - self._hi, self._lo - xs)
            j = int(np.argmax(np.where(np.isnan(xs), np.inf, excess)))
            bound = self._hi[j] if xs[j] > self._hi[j] else self._lo[j]
        else:
            excess = np.abs(xs) - limit
            j = int(np.argmax(np.where(np.isnan(xs), np.inf, excess)))
            bound = float(limit[j])
        self.code, self.joint, self.value, self.limit = code, j, float(xs[j]), float(bound)
        return int(code)

    def message(self) -> str:
        """What tripped, in words (empty when nothing did)."""
        if not self.code:
            return ""
        what, unit, key = _WHAT[self.code]
        if self.code is GuardCode.TRACKING_ERROR:
            unit = self.limits.tracking_unit
            key = "guard.tracking_error_mm" if unit == "mm" else key
        where = f" of joint {self.joint + 1}" if self.joint >= 0 else ""
        value = "NaN" if math.isnan(self.value) else f"{self.value:.4g}"
        u = f" {unit}" if unit else ""
        return f"{what}{where} is {value}{u}, beyond {self.limit:.4g}{u} ({key})"


# ------------------------------------------------------------------------- the start check
@dataclass(frozen=True)
class StartVerdict:
    """The planner's prediction at the budget, as the start check saw it."""

    budget: float  #: planner units
    v: float  #: the decision variable the budget leads to (offline iteration)
    duration_s: float  #: time the prediction takes to reach s = 1 (inf: not within the horizon)
    peak_velocity: F64  #: per joint, max |q̇_d| [rad/s] (empty for a task path)
    peak_acceleration: F64  #: per joint, max |q̈_d| [rad/s²]
    peak_path_speed_step: float  #: max |Δṡ| per tick [1/s]
    problem: str  #: why it is refused ("" = accepted)

    @property
    def ok(self) -> bool:
        return not self.problem


def _refused(budget: float, problem: str) -> StartVerdict:
    """A start check that found no plan to check: ``problem`` says why."""
    empty = np.zeros(0)
    return StartVerdict(
        budget=float(budget),
        v=math.nan,
        duration_s=math.inf,
        peak_velocity=empty,
        peak_acceleration=empty,
        peak_path_speed_step=math.inf,
        problem=problem,
    )


def start_check(planner: Timing, budget: float, limits: GuardLimits, joint_path: TabulatedPath | None) -> StartVerdict:
    """The planner's own prediction at ``budget`` (planner units), checked against ``limits``.

    The prediction is the timing's :meth:`~controller.planner.Timing.predict_run`: the thesis
    timing iterates ``v`` offline from its current ``v`` at rest (thesis chapter 3) until the
    predicted energy matches the budget, then holds it (``z_j = Γ_j v`` up to ``s = 1``); the
    optimal timing samples its cold plan at ``budget`` at the control period (``v`` is then its
    energy price). On ``joint_path`` that gives the joint speeds ``f'(s) ṡ`` and accelerations
    ``f''(s) ṡ² + f'(s) s̈``; ``joint_path`` None (a task-space path in ``sim``): only the
    path-speed step is checked.

    Pure: the plan the planner follows is not touched (a caller that checks another budget than
    the planner's restarts it there itself, :meth:`~controller.planner.Timing.restart`).
    Allocates (start-up only).
    """
    if not (math.isfinite(budget) and budget > 0.0):
        return _refused(budget, f"the budget is {budget:g} planner units, not a finite positive number")
    try:
        prediction = planner.predict_run(budget)
    except PlannerError as exc:
        return _refused(budget, f"the planner cannot plan at this budget ({budget:g} planner units): {exc}")
    v, reach = prediction.v, prediction.reach_ticks
    peak_step = prediction.peak_path_speed_step
    duration = prediction.duration_s
    n = 0 if joint_path is None else joint_path.dim
    peak_v, peak_a = np.zeros(n), np.zeros(n)
    problems: list[str] = []
    if joint_path is not None:
        peak_v, peak_a = prediction.joint_peaks(joint_path)
        grid = joint_path.values(np.linspace(0.0, 1.0, joint_path.grid_n), order=0)[0]
        lo, hi = np.min(grid, axis=0), np.max(grid, axis=0)
        problems.extend(
            f"the path takes joint {j + 1} over [{lo[j]:.4g}, {hi[j]:.4g}] rad, outside "
            f"[{limits.position_min[j]:.4g}, {limits.position_max[j]:.4g}] (limits.joint_position_rad)"
            for j in range(n)
            if lo[j] < limits.position_min[j] or hi[j] > limits.position_max[j]
        )
        jv = int(np.argmax(peak_v / limits.velocity))
        if not peak_v[jv] <= limits.velocity[jv]:
            problems.append(
                f"joint {jv + 1} at {peak_v[jv]:.4g} rad/s, beyond its {limits.velocity[jv]:.4g} rad/s "
                "(limits.joint_velocity_rad_s or control.max_joint_velocity_rad_s)"
            )
        ja = int(np.argmax(peak_a / limits.acceleration))
        if not peak_a[ja] <= limits.acceleration[ja]:
            problems.append(
                f"joint {ja + 1} at {peak_a[ja]:.4g} rad/s², beyond its {limits.acceleration[ja]:.4g} "
                "rad/s² (limits.joint_acceleration_rad_s2)"
            )
    if not peak_step <= limits.path_speed_step:
        problems.append(
            f"the path speed ṡ changing by {peak_step:.4g} 1/s in one tick, beyond "
            f"guard.path_speed_step_max = {limits.path_speed_step:.4g}"
        )
    problem = ""
    if problems:
        took = f"{duration:.3g} s ({reach} ticks)" if reach is not None else "longer than the horizon"
        problem = (
            f"at this budget ({budget:.4g} planner units) the planner's prediction (v = {v:.4g}) runs the "
            f"path in {took} with " + "; ".join(problems)
        )
    return StartVerdict(
        budget=float(budget),
        v=v,
        duration_s=duration,
        peak_velocity=peak_v,
        peak_acceleration=peak_a,
        peak_path_speed_step=peak_step,
        problem=problem,
    )
