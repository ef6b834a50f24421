"""The control tick: budget → correction → planner step → command law → guard → actuate → record.

One tick for every closed loop: the service's runs (``ebplan run`` and the daemon's, driven by
:mod:`controller.service.loop` on the drives) and ``ebplan sim``'s scenarios (driven on a plant).
It is allocation-free; what differs between them is given: the command law
(:mod:`controller.service.laws`), the budget source (:mod:`controller.service.budget`) and the
actuator the loop hands the command to.

Per tick, in two halves around the actuator:

:meth:`ControlTick.plan_and_command` (before the command leaves)
  1. the budget source's remaining budget in planner units (a number, never a wait); with the
     online model correction divided by κ, the measured/model energy of the executed ticks;
  2. ``planner.step(budget)``: the setpoint, and every ``predict_every`` ticks a prediction;
  3. the command law on the setpoint and the latest measurement;
  4. the setpoint guard (:mod:`controller.service.guard`): the setpoint (joint limits, or the path
     speed of a task-space setpoint) and a velocity command within their bounds, or the tick
     returns :data:`GUARD_TRIPPED` and the command stays the last one accepted (the loop then
     ramps it to zero);

:meth:`ControlTick.settle` (the actuator's answer)
  5. the budget source meters the tick (the correction learns from it), the guard checks the
     measured joints and the tracking error of the tick's setpoint, and the row
     (:mod:`controller.trace.schema` columns) goes into the preallocated trace.

Once the path is finished the budget handed to the planner is 0 and only recorded: braking to
rest costs energy the thesis's timing family (which ends at speed) does not predict, and must not
fault the stop.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from controller.config import ServiceConfig
from controller.planner import ModelCorrection, PathPlanner, StepStatus
from controller.service.budget import BudgetSource
from controller.service.guard import GuardLimits, SetpointGuard
from controller.service.laws import CommandLaw, VelocityLaw
from controller.service.protocols import Feedback
from controller.trace import TraceSchema

F64 = npt.NDArray[np.float64]

#: the status :meth:`ControlTick.plan_and_command` and :meth:`ControlTick.settle` return when the
#: setpoint guard tripped
GUARD_TRIPPED = -100


def guard_limits(cfg: ServiceConfig, joints: int) -> GuardLimits:
    """The service's guard bounds: ``[limits]`` over the robot's built-in limits, velocities capped
    at ``control.max_joint_velocity_rad_s``, and ``[guard]``."""
    robot = cfg.robot.model if cfg.robot.urdf is None else "urdf"
    return GuardLimits.of(
        cfg.limits.resolve(robot, joints),
        path_speed_step=cfg.guard.path_speed_step_max,
        tracking_error=cfg.guard.tracking_error_rad,
        dt_s=cfg.lifted.dt_s,
        command_velocity=cfg.control.max_joint_velocity_rad_s,
    )


def velocity_law(cfg: ServiceConfig, joints: int) -> VelocityLaw:
    """The service's command law for velocity-mode drives (``[control]``)."""
    return VelocityLaw(cfg.control.k_per_s, cfg.control.max_joint_velocity_rad_s, joints)


def _no_timer() -> float:
    return 0.0


class ControlTick:
    """The per-tick computation of a closed loop; buffers are allocated here, never in a tick.

    Args:
        planner: the run's planner.
        budget: the budget source.
        law: the command law.
        trace: the preallocated trace array (rows × :attr:`schema` columns), NaN-filled.
        guard: the setpoint guard (None: off).
        correction: the online model correction (None: off).
        schema: the trace's columns (default: the planner's joints, no task columns).
        joint_setpoint: the planner's setpoint is in joint space (a task-space path in ``sim``:
            the guard checks its path speed only, the joint setpoint columns stay NaN).
        timer: times ``planner.step()`` for the run's statistics (``sim`` reads no clock: None).
    """

    def __init__(
        self,
        planner: PathPlanner,
        budget: BudgetSource,
        law: CommandLaw,
        trace: F64,
        *,
        guard: SetpointGuard | None,
        correction: ModelCorrection | None,
        schema: TraceSchema | None = None,
        joint_setpoint: bool = True,
        timer: Callable[[], float] | None = time.perf_counter,
    ) -> None:
        self.planner = planner
        self.budget = budget
        self.law = law
        self.schema = schema or TraceSchema(joints=planner.dim)
        n = self.schema.joints
        self._check_shape(trace)
        self.trace = trace
        self.guard = guard
        self.correction = correction
        self.joint_setpoint = joint_setpoint
        self._timer = timer or _no_timer
        self.q = np.zeros(n)  #: latest measured joint positions [rad]
        self.qd = np.zeros(n)  #: latest measured joint velocities [rad/s]
        self.cmd = np.zeros(n)  #: the command of the tick (a joint velocity [rad/s], or a torque)
        self._cand = np.zeros(n)  #: the command before the guard accepted it
        # the row and prediction counts live in an array: a Python int counter allocates a new int
        # object per increment beyond 256, which the tick's allocation budget would see
        self._counts = np.zeros(2, dtype=np.int64)
        self.last_budget = math.nan  #: the budget the last tick gave the planner [planner units]
        self.last_step_s = 0.0  #: wall time of the last planner.step()
        self.meter_tick = math.nan  #: the budget source's reading of the last tick [planner units]
        self._model_tick = 0.0  #: the model energy of the last planned tick
        c = self.schema.index
        self._col_core = (
            c("t"),
            c("s"),
            c("sd"),
            c("sdd"),
            c("v"),
            c("budget"),
            c("energy_error"),
            c("status"),
            c("flags"),
            c("energy_tick"),
            c("meter_tick"),
            c("meter_used"),
            c("tracking_error"),
        )
        j = self.schema.joint_index
        # the joint columns of a row, written at once (``trace.put``: no numpy scalar per joint):
        # measured position, its setpoint, measured velocity, its setpoint, the command (into u{i}
        # for a velocity, tau{i} for a torque), the motor current
        command = "u{i}" if law.velocity else "tau{i}"
        names = ("q{i}", "q{i}_d", "qd{i}", "qd{i}_d", command, "i{i}")
        self._joint_cols = np.array([[j(name, i) for i in range(n)] for name in names], dtype=np.intp)
        self._joint_flat = np.zeros_like(self._joint_cols)
        self._row_base = np.zeros((), dtype=np.intp)
        self._ncols = len(self.schema.columns)
        self._joint_vals = np.full((len(names), n), np.nan)  # a task-space setpoint: its rows stay NaN
        self._vals = tuple(self._joint_vals[r] for r in range(len(names)))  # views made once
        self._err = np.zeros(n)  #: |q_d − q| of the tick
        # the prediction inside the planner's output, fetched once: each ``raw.pred`` access makes a
        # new ctypes object (~180 B); this one reads the same memory for the planner's lifetime
        self._pred = planner.out.raw.pred
        self._joints = tuple(range(n))

    @property
    def rows(self) -> int:
        """Complete rows in the trace (the count advances after the row is written: see _record())."""
        return int(self._counts.item(0))

    @property
    def predictions(self) -> int:
        """Ticks on which the planner predicted."""
        return int(self._counts.item(1))

    def use_trace(self, trace: F64) -> None:
        """Record into ``trace`` (e.g. the run's file mapping) instead; before the first tick."""
        if self.rows:
            raise ValueError("use_trace: rows were recorded already")
        self._check_shape(trace)
        self.trace = trace

    def grow_trace(self, rows: int) -> None:
        """Room for ``rows`` rows: the recorded ones copied into a larger array (allocates; ``sim``'s,
        between ticks, whose runs are not bounded by a duration the service's mapping is sized for)."""
        if rows <= self.trace.shape[0]:
            return
        bigger = np.full((rows, self.trace.shape[1]), np.nan)
        bigger[: self.rows] = self.trace[: self.rows]
        self.trace = bigger

    def _check_shape(self, trace: F64) -> None:
        if trace.ndim != 2 or trace.shape[1] != len(self.schema.columns):
            raise ValueError(f"trace: shape {trace.shape}, the schema has {len(self.schema.columns)} columns")

    def plan_and_command(self, now: float) -> int:
        """Budget → planner step → command in :attr:`cmd`; returns the step status, or
        :data:`GUARD_TRIPPED` (:attr:`cmd` then keeps the last accepted command)."""
        planner = self.planner
        budget = 0.0 if planner.finished else self.budget.planner_budget(now)
        if self.correction is not None:
            budget = self.correction.planner_budget(budget)
        self.last_budget = budget
        t0 = self._timer()
        status = planner.step(budget)
        self.last_step_s = self._timer() - t0
        if status == StepStatus.PREDICTED:
            self._counts[1] += 1
        out = planner.out
        if status < 0:
            self.cmd.fill(0.0)
            return status
        self._model_tick = out.energy_tick
        self.budget.on_planned(out.energy_tick)
        cand = self._cand
        self.law.command(out, self.q, self.qd, cand)
        guard = self.guard
        if guard is not None:
            stopping = status in (StepStatus.FINISHED, StepStatus.STOPPED)
            raw = out.raw
            if (
                guard.check_setpoint(out.q, out.qd, out.qdd, raw.s, raw.sd, stopping)
                if self.joint_setpoint
                else guard.check_path_speed(raw.s, raw.sd, stopping)
            ) or (self.law.velocity and guard.check_command(cand, stopping)):
                return GUARD_TRIPPED
        np.copyto(self.cmd, cand)
        return status

    def status_message(self) -> str:
        """The planner's state in words for the status telemetry (the optimal timing: the limit that
        binds in the plan being followed, e.g. ``"binding: energy+torque"``); allocates."""
        return self.planner.status_text()

    def settle(self, t: float, status: int, fb: Feedback) -> int:
        """The actuator's answer to the tick's command at run time ``t``: the latest measurement,
        the tick's meter reading (the correction learns from it), the guard's check of the measured
        joints and the tracking error, one trace row. Returns ``status`` or :data:`GUARD_TRIPPED`."""
        np.copyto(self.q, fb.q_rad)
        np.copyto(self.qd, fb.qd_rad_s)
        meter = self.budget.meter(fb)
        self.meter_tick = meter
        if self.correction is not None:
            self.correction.observe(self._model_tick, meter)
        tripped = self.guard is not None and self._check_measured(self.guard, fb)
        self._record(t, status, fb)
        return GUARD_TRIPPED if tripped else status

    def _check_measured(self, guard: SetpointGuard, fb: Feedback) -> int:
        """The measured joints within their limits and the tracking error of the tick within its
        bound (a task-space setpoint: ``sim``'s tick compares in task coordinates)."""
        return guard.check_tracking(self.planner.out.q, self.q)

    def _record(self, t: float, status: int, fb: Feedback) -> None:
        """One trace row; the row count advances last (a reader thread never sees half a row)."""
        k = self._counts.item(0)
        row = self.trace
        if k >= row.shape[0]:
            return
        out = self.planner.out
        raw = out.raw
        ct, cs, csd, csdd, cv, cb, ce, cst, cfl, cet, cmt, cmu, ctr = self._col_core
        row[k, ct] = t
        row[k, cs] = raw.s
        row[k, csd] = raw.sd
        row[k, csdd] = raw.sdd
        row[k, cv] = raw.v
        row[k, cb] = self.last_budget
        row[k, ce] = self._pred.e
        row[k, cst] = status
        row[k, cfl] = raw.flags
        row[k, cet] = raw.energy_tick
        row[k, cmt] = self.meter_tick
        row[k, cmu] = self.budget.consumed()
        q, q_d, qd, qd_d, command, current = self._vals
        np.copyto(q, self.q)
        np.copyto(qd, fb.qd_rad_s)
        np.copyto(command, self.cmd)
        np.copyto(current, fb.current_a)
        if self.joint_setpoint:
            np.copyto(q_d, out.q)
            np.copyto(qd_d, out.qd)
            err = self._err
            np.subtract(out.q, self.q, out=err)
            np.abs(err, out=err)
            worst = 0.0
            for i in self._joints:
                e = err.item(i)
                worst = e if e > worst else worst
            row[k, ctr] = worst
        else:
            row[k, ctr] = self._task_tracking_error(fb)
        self._row_base.fill(k * self._ncols)
        np.add(self._joint_cols, self._row_base, out=self._joint_flat)
        row.put(self._joint_flat, self._joint_vals)
        self._record_task(k, fb)
        self._counts[0] = k + 1

    def _task_tracking_error(self, fb: Feedback) -> float:
        """The tracking error of a task-space setpoint (``sim``'s tick knows the task map)."""
        return math.nan

    def _record_task(self, k: int, fb: Feedback) -> None:
        """The task columns of row ``k`` (``sim``'s tick; the service's trace has none)."""


def service_tick(cfg: ServiceConfig, planner: PathPlanner, budget: BudgetSource, trace: F64) -> ControlTick:
    """The tick of a service run (``ebplan run``, the daemon): the velocity law, the guard of
    ``[guard]`` (None when ``guard.enabled = false``), the correction of ``planner.model_correction``."""
    n = planner.dim
    return ControlTick(
        planner,
        budget,
        velocity_law(cfg, n),
        trace,
        guard=SetpointGuard(guard_limits(cfg, n)) if cfg.guard.enabled else None,
        correction=cfg.planner.correction(budget.initial_planner_units),
    )
