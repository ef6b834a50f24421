"""The control tick: budget → planner step → joint velocity command → trace row (allocation-free).

Per tick (called by :mod:`controller.service.loop` every control period):

1. read the budget source (a number, never a wait) in planner units; with the online model
   correction divide it by κ, the measured/model energy of the executed ticks;
2. ``planner.step(budget)``: the setpoint, and every ``predict_every`` ticks a prediction;
3. ``u = q̇_d + k (q_d − q)`` on the latest drive feedback, clamped (no numpy allocation);
4. the setpoint guard (:mod:`controller.service.guard`): setpoint, command and tracking error
   within their bounds, or the tick returns :data:`GUARD_TRIPPED` and the command stays the
   last one accepted (the loop then ramps it to zero);
5. after the drives took ``u``: record the row (:mod:`controller.trace.schema` columns) into
   the preallocated trace.

Once the path is finished the budget handed to the planner is 0 and only recorded: braking to
rest costs energy the thesis's timing family (which ends at speed) does not predict, and must not
fault the stop.
"""

from __future__ import annotations

import math
import time

import numpy as np
import numpy.typing as npt

from controller.config import ServiceConfig
from controller.planner import ModelCorrection, PathPlanner, StepStatus
from controller.service.budget import BudgetSource
from controller.service.guard import GuardLimits, SetpointGuard
from controller.service.protocols import Feedback
from controller.trace import TraceSchema

F64 = npt.NDArray[np.float64]

#: the status :meth:`ControlTick.plan_and_command` returns when the setpoint guard tripped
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


class ControlTick:
    """The per-tick computation of the service; buffers are allocated here, never in a tick.

    Args:
        cfg: the service configuration (control gains, limits).
        planner: the run's planner.
        budget: the budget source.
        trace: the preallocated trace array (rows × :attr:`schema` columns), NaN-filled.
    """

    def __init__(self, cfg: ServiceConfig, planner: PathPlanner, budget: BudgetSource, trace: F64) -> None:
        n = planner.dim
        self.planner = planner
        self.budget = budget
        self.schema = TraceSchema(joints=n)
        if trace.shape[1] != len(self.schema.columns):
            raise ValueError(f"trace: {trace.shape[1]} columns, the schema has {len(self.schema.columns)}")
        self.trace = trace
        #: planner.model_correction = "online": κ from the source's measured consumption
        self.correction: ModelCorrection | None = cfg.planner.correction(budget.initial_planner_units)
        self.q = np.zeros(n)  #: latest measured joint positions [rad]
        self.cmd = np.zeros(n)  #: the joint velocity command of the tick [rad/s]
        self._cand = np.zeros(n)  #: the command before the guard accepted it
        #: the setpoint guard (None: ``guard.enabled = false``)
        self.guard: SetpointGuard | None = SetpointGuard(guard_limits(cfg, n)) if cfg.guard.enabled else None
        self._err = np.zeros(n)
        self._k = np.array(cfg.control.k_per_s)
        self._vmax = np.array(cfg.control.max_joint_velocity_rad_s)
        self._vmin = np.array(-cfg.control.max_joint_velocity_rad_s)
        self.rows = 0  #: complete rows in the trace (written last: see record())
        self.last_budget = math.nan  #: the budget the last tick gave the planner
        self.last_step_s = 0.0  #: wall time of the last planner.step()
        self._used_seen = 0.0  #: planner-unit consumption the correction and the meter column have seen
        self._model_tick = 0.0  #: the model energy of the last executed tick
        self._meter_tick = math.nan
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
        self._col_joint = tuple(
            (j("q{i}", i), j("q{i}_d", i), j("qd{i}", i), j("qd{i}_d", i), j("u{i}", i), j("i{i}", i)) for i in range(n)
        )

    def use_trace(self, trace: F64) -> None:
        """Record into ``trace`` (e.g. the run's file mapping) instead; before the first tick."""
        if self.rows:
            raise ValueError("use_trace: rows were recorded already")
        if trace.ndim != 2 or trace.shape[1] != len(self.schema.columns):
            raise ValueError(f"trace: shape {trace.shape}, the schema has {len(self.schema.columns)} columns")
        self.trace = trace

    def plan_and_command(self, now: float) -> int:
        """Budget → planner step → joint velocity command in :attr:`cmd`; returns the step status,
        or :data:`GUARD_TRIPPED` (:attr:`cmd` then keeps the last accepted command)."""
        planner = self.planner
        budget = 0.0 if planner.finished else self.budget.planner_budget(now)
        used = self.budget.consumed_planner_units()
        self._meter_tick = used - self._used_seen
        if self.correction is not None:
            self.correction.observe(self._model_tick, self._meter_tick)
            budget = self.correction.planner_budget(budget)
        self._used_seen = used
        self.last_budget = budget
        t0 = time.perf_counter()
        status = planner.step(budget)
        self.last_step_s = time.perf_counter() - t0
        out = planner.out
        if status < 0:
            self.cmd.fill(0.0)
            return status
        self._model_tick = out.energy_tick
        self.budget.on_planned(out.energy_tick)
        cand = self._cand
        np.subtract(out.q, self.q, out=self._err)
        np.multiply(self._err, self._k, out=cand)
        np.add(cand, out.qd, out=cand)
        np.minimum(cand, self._vmax, out=cand)
        np.maximum(cand, self._vmin, out=cand)
        guard = self.guard
        if guard is not None:
            stopping = status in (StepStatus.FINISHED, StepStatus.STOPPED)
            if (
                guard.check_setpoint(out.q, out.qd, out.qdd, out.raw.s, out.raw.sd, stopping)
                or guard.check_command(cand, stopping)
                or guard.check_tracking(out.q, self.q)
            ):
                return GUARD_TRIPPED
        np.copyto(self.cmd, cand)
        return status

    def status_message(self) -> str:
        """The planner's state in words for the status telemetry (the optimal timing: the limit that
        binds in the plan being followed, e.g. ``"binding: energy+torque"``); allocates."""
        return self.planner.status_text()

    def on_feedback(self, fb: Feedback) -> None:
        """The drives' answer to the tick's command: latest positions, the meter."""
        np.copyto(self.q, fb.q_rad)
        self.budget.on_feedback(fb)

    def record(self, t: float, status: int, fb: Feedback) -> None:
        """One trace row; the row count advances last (a reader thread never sees half a row)."""
        k = self.rows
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
        row[k, ce] = raw.pred.e
        row[k, cst] = status
        row[k, cfl] = raw.flags
        row[k, cet] = raw.energy_tick
        row[k, cmt] = self._meter_tick
        row[k, cmu] = self.budget.consumed()
        worst = 0.0
        for i, (cq, cqd_, cqv, cqvd, cu, ci) in enumerate(self._col_joint):
            q, qd = self.q[i], out.q[i]
            row[k, cq] = q
            row[k, cqd_] = qd
            row[k, cqv] = fb.qd_rad_s[i]
            row[k, cqvd] = out.qd[i]
            row[k, cu] = self.cmd[i]
            row[k, ci] = fb.current_a[i]
            worst = max(worst, abs(qd - q))
        row[k, ctr] = worst
        self.rows = k + 1
