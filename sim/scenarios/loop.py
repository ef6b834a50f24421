"""The closed loop of a thesis scenario: the run core's tick on a simulated plant, in simulated time.

Per control tick k (period Δt, :class:`controller.service.clock.VirtualClock`):

1. the run core's tick plans (:meth:`ControlTick.plan_and_command`): the meter's remaining budget
   (through the online model correction) → ``planner.step`` → the command law (computed torque +
   PD, or kinematic control) → the setpoint guard;
2. the plant advances Δt under the command (:class:`~sim.scenarios.actuator.PlantActuator`);
3. the tick settles with the plant's feedback: the meter reads the tick and the budget drops by
   it (:class:`~sim.scenarios.meter.MeterBudget`), the correction learns from it, the guard checks
   the measured joints and the tracking error, one trace row (the state after the tick, the
   setpoint of the tick);
4. disturbances fire — ``s`` first reaching ``at_s`` or ``t`` reaching ``at_t`` removes that
   fraction of what is left — through the run core's budget change, as the daemon's ``budget``
   command does.

The run ends when the planner reports FINISHED (or STOPPED short), an error, when the guard trips,
at ``run.max_s`` or at ``run.max_time_s``. Pure: no I/O, no clock (``progress(s)`` now and then).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from controller.planner import ModelCorrection, PathPlanner, StepStatus
from controller.robot import RobotModel
from controller.service.clock import VirtualClock
from controller.service.core import RunCore
from controller.service.guard import SetpointGuard
from controller.service.laws import CommandLaw
from controller.service.protocols import Feedback
from controller.service.tick import GUARD_TRIPPED, ControlTick
from controller.trace import TraceSchema
from sim.scenarios.actuator import PlantActuator, PlantFeedback
from sim.scenarios.config import Disturbance
from sim.scenarios.meter import MeterBudget

F64 = npt.NDArray[np.float64]

#: trace rows allocated at the start, doubled when full (a run's length is not known before)
FIRST_ROWS = 4096


class SimTick(ControlTick):
    """The run core's tick, with what a simulated plant's trace has beside the service's: the task
    coordinates (measured and reference), and for a task-space path the tracking error and the
    guard's tracking check in task coordinates (the position components ``position``)."""

    def __init__(
        self,
        planner: PathPlanner,
        budget: MeterBudget,
        law: CommandLaw,
        *,
        guard: SetpointGuard | None,
        correction: ModelCorrection | None,
        schema: TraceSchema,
        nominal: RobotModel,
        task_path: bool,
        position: list[int],
    ) -> None:
        trace = np.full((FIRST_ROWS, len(schema.columns)), np.nan)
        super().__init__(
            planner,
            budget,
            law,
            trace,
            guard=guard,
            correction=correction,
            schema=schema,
            joint_setpoint=not task_path,
            timer=None,
        )
        self.nominal = nominal
        self.task_path = task_path
        self.position = position
        c = schema.index
        self._col_task = [(c(f"x{i}"), c(f"x{i}_d")) for i in range(1, schema.task + 1)]

    def _task_error(self, fb: Feedback) -> F64:
        assert isinstance(fb, PlantFeedback)
        err: F64 = (self.planner.out.q - fb.x)[self.position]
        return err

    def _check_measured(self, guard: SetpointGuard, fb: Feedback) -> int:
        if not self.task_path:
            return super()._check_measured(guard, fb)
        return guard.check_position(np.asarray(fb.q_rad, dtype=float)) or guard.check_error(self._task_error(fb))

    def _task_tracking_error(self, fb: Feedback) -> float:
        return float(np.max(np.abs(self._task_error(fb))))

    def _record_task(self, k: int, fb: Feedback) -> None:
        assert isinstance(fb, PlantFeedback)
        out = self.planner.out
        now, ref = (fb.x, out.q) if self.task_path else (self.nominal.task(fb.q_rad), self.nominal.task(out.q))
        row = self.trace
        for i, (cx, cxd) in enumerate(self._col_task):
            row[k, cx] = now[i]
            row[k, cxd] = ref[i]


@dataclass
class SimRun:
    """How the closed loop ended, and what the scenario's summary needs of its course."""

    status: int  #: the last tick's status (GUARD_TRIPPED: the guard)
    reason: str
    v_at_drop: list[float] = field(default_factory=list)  #: v when each disturbance fired
    drop_rows: list[int] = field(default_factory=list)  #: the trace row of each
    last_prediction: dict[str, float] = field(default_factory=dict)


def simulate(
    core: RunCore,
    actuator: PlantActuator,
    disturbances: list[Disturbance],
    *,
    max_time_s: float,
    max_s: float,
    progress: Callable[[float], None] | None = None,
) -> SimRun:
    """Runs the core's path on the plant (see the module's documentation)."""
    tick = core.tick
    planner = tick.planner
    clock = VirtualClock(actuator.dt)
    plant = actuator.plant
    np.copyto(tick.q, plant.q)  # the first tick's command law sees the plant where it starts
    np.copyto(tick.qd, plant.qd)
    fired = [False] * len(disturbances)
    run = SimRun(status=int(StepStatus.OK), reason=f"run.max_time_s = {max_time_s:g} reached")
    next_report = 0.0
    for _ in range(math.ceil(max_time_s / actuator.dt)):
        status = tick.plan_and_command(clock.t)
        run.status = status
        if status in (StepStatus.FINISHED, StepStatus.STOPPED):
            core.path_ended(clock.t, clock.t)
            run.reason = "path finished" if status == StepStatus.FINISHED else "stopped short: the budget ran out"
            break
        if status < 0:
            run.reason = _stopped(tick) if status == GUARD_TRIPPED else f"planner error {StepStatus(status).name}"
            break
        fb = actuator.tick(tick.cmd)
        clock.advance()
        if tick.rows == tick.trace.shape[0]:
            tick.grow_trace(2 * tick.rows)
        planned = status
        status = tick.settle(clock.t, status, fb)
        out = planner.out
        for i, d in enumerate(disturbances):
            if not fired[i] and (
                (d.at_s is not None and out.s >= d.at_s) or (d.at_t is not None and clock.t >= d.at_t)
            ):
                fired[i] = True
                run.v_at_drop.append(out.v)
                run.drop_rows.append(tick.rows - 1)
                left = core.budget.remaining(clock.t)
                why = f"disturbance: {d.drop_fraction:g} of what is left at " + (
                    f"s = {d.at_s:g}" if d.at_s is not None else f"t = {d.at_t:g} s"
                )
                core.change_budget(left - d.drop_fraction * max(left, 0.0), clock.t, clock.t, why)
        if planned == StepStatus.PREDICTED or tick.predictions == 0:
            pr = out.prediction()
            run.last_prediction = {"J": pr.J, "e": pr.e, "dJ": pr.dJ, "m": float(pr.m)}
        if progress is not None and out.s >= next_report:
            progress(out.s)
            next_report = out.s + 0.01
        if status == GUARD_TRIPPED:
            run.status, run.reason = status, _stopped(tick)
            break
        if out.s >= max_s:
            run.reason = f"run.max_s = {max_s:g} reached"
            break
    if progress is not None:
        progress(1.0)
    return run


def _stopped(tick: ControlTick) -> str:
    guard = tick.guard
    return f"guard: {guard.message() if guard is not None else 'tripped'}"
