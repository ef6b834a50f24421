"""The run core: one object owns one path's run, for ``ebplan run``, the daemon and ``ebplan sim``.

A :class:`RunCore` holds the planner, the budget source, the model correction and the guard (inside
its :class:`~controller.service.tick.ControlTick`), the run record, and the run's own story: the
start check's verdict, the budget changes, when the path ended and with how much left. It does:

- :meth:`RunCore.restart` — the planner's plan at the run's budget (the thesis timing at
  ``planner.v0``, the optimal timing's cold plan), then :meth:`RunCore.check_start`, the guard's
  start check (pure: the timing's own prediction, ``Timing.predict_run``, which reads the plan
  ``restart`` made rather than planning again). The daemon
  runs both in a thread (the optimal timing's cold plan takes 0.1–0.5 s while the hold cycle keeps
  ticking); ``ebplan run`` at start-up, before anything opens;
- the tick, through :attr:`RunCore.tick`, driven by a loop: :mod:`controller.service.loop` on
  the drives with a :class:`~controller.service.clock.LoopClock` (the service's runs), or
  ``ebplan sim`` on a plant with a :class:`~controller.service.clock.VirtualClock`;
- :meth:`RunCore.change_budget` — the daemon's ``budget`` command and a scenario's disturbance
  alike: from now on the path has this much left;
- :meth:`RunCore.summary` — the figures every ``summary.json`` holds (:mod:`.summary`), each budget
  figure in the budget source's unit and in planner units.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from controller.planner import TabulatedPath
from controller.service.budget import BudgetSource
from controller.service.guard import StartVerdict, start_check
from controller.service.record import versions
from controller.service.results import timing_summary
from controller.service.summary import BudgetChange, finite
from controller.service.tick import ControlTick
from controller.trace import TraceSchema

if TYPE_CHECKING:
    from controller.config import ServiceConfig
    from controller.service.motion import Motion
    from controller.service.record import RunRecord

F64 = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Clocked:
    """What the loop's clock says about a run's ticks (a LoopClock's, or a VirtualClock's: none late)."""

    overruns: int
    late_s: list[float]


class RunCore:
    """One path's run (see the module's documentation).

    Args:
        tick: the run's control tick (planner, budget source, law, guard, correction, trace).
        joint_path: the tabulated joint path the start check samples (None: a task-space path).
        restart: restarts the planner at a budget in planner units (None: it was built at it).
        start_check: run the guard's start check (``guard.start_check``; needs a guard).
        tracking_error_unit: the tracking error's unit (rad; mm for a task-space path in sim).
    """

    def __init__(
        self,
        tick: ControlTick,
        *,
        joint_path: TabulatedPath | None,
        restart: Callable[[float], None] | None = None,
        start_check: bool = True,
        tracking_error_unit: str = "rad",
    ) -> None:
        self.tick = tick
        self.planner = tick.planner
        self.budget: BudgetSource = tick.budget
        self.joint_path = joint_path
        self._restart = restart
        self._start_check = start_check and tick.guard is not None
        self.tracking_error_unit = tracking_error_unit
        self.timing = timing_summary(self.planner)
        self.planner_unit = self.timing.planner_unit
        self.verdict: StartVerdict | None = None  #: the start check's (None: not checked)
        self.budget_changes: list[BudgetChange] = []
        self.path_end_t: float | None = None  #: run time at which s reached 1 (or the stop short)
        self.left_at_path_end = math.nan  #: the budget left then [the source's unit]
        self.used_at_path_end = math.nan  #: metered by then [the source's unit]
        self.step_s: list[float] = []  #: planner.step() wall time per tick [s] (the loop appends)
        self.record: RunRecord | None = None  #: the run's directory and files (None: not recorded)

    # -- before the path starts ---------------------------------------------------------------
    def restart(self, budget: float) -> None:
        """The planner's plan at ``budget`` (planner units); raises what the restart raises
        (:class:`~controller.service.motion.MotionError`: a budget the plan refuses)."""
        if self._restart is not None:
            self._restart(budget)

    def check_start(self, budget: float) -> StartVerdict | None:
        """The guard's start check at ``budget`` (planner units, after the model correction): the
        run the planner predicts from rest, checked against the limits; it changes nothing. None
        when the check is off. Kept in :attr:`verdict`."""
        guard = self.tick.guard
        if not self._start_check or guard is None:
            return None
        self.verdict = start_check(self.planner, budget, guard.limits, self.joint_path)
        return self.verdict

    def planner_units_now(self, now: float) -> float:
        """The budget the planner gets at ``now`` before the first tick (the source's remaining in
        planner units, through the online correction's prior)."""
        units = self.budget.planner_budget(now)
        correction = self.tick.correction
        return units if correction is None else correction.planner_budget(units)

    # -- while it runs ------------------------------------------------------------------------
    def change_budget(self, left: float, t: float, now: float, why: str) -> BudgetChange:
        """From now on the path has ``left`` (the source's unit) to spend: the daemon's ``budget``
        command and a scenario's disturbance. ValueError: a source that cannot be changed."""
        before = self.budget.remaining(now)
        self.budget.set_left(left)
        change = BudgetChange(
            t=t, left_before=before, left_after=left, budget_after=self.budget.initial, used=self.budget.used(), why=why
        )
        self.budget_changes.append(change)
        return change

    def path_ended(self, t: float, now: float) -> None:
        """The planner reported the path's end (FINISHED, or STOPPED short) at run time ``t``."""
        if self.path_end_t is None:
            self.path_end_t = t
            self.left_at_path_end = self.budget.remaining(now)
            self.used_at_path_end = self.budget.used()

    @property
    def rows(self) -> F64:
        """The recorded trace rows (a view)."""
        return self.tick.trace[: self.tick.rows]

    # -- the record ---------------------------------------------------------------------------
    def summary(self, completed: bool, reason: str, clocked: Clocked | None, now: float) -> dict[str, Any]:
        """The figures of :class:`~controller.service.summary.RunSummary` (non-finite: None) at
        the run's end ``now``; ``clocked`` None: simulated time (no lateness, the step not timed)."""
        tick, budget = self.tick, self.budget
        rows = self.rows
        columns = tick.schema.columns
        n = rows.shape[0]
        col = columns.index
        initial = budget.initial
        left = self.left_at_path_end
        used = self.used_at_path_end
        guard = tick.guard
        verdict = self.verdict
        timing = timing_summary(self.planner)
        late = np.asarray(clocked.late_s) if clocked is not None and clocked.late_s else None
        steps = np.asarray(self.step_s) if clocked is not None and self.step_s else None
        out: dict[str, Any] = {
            "completed": completed,
            "reason": reason,
            "timing": timing.timing,
            "optimal": None if timing.optimal is None else timing.optimal.model_dump(),
            "duration_s": float(rows[-1, col("t")]) if n else 0.0,
            "path_end_s": self.path_end_t,
            "ticks": int(n),
            "predictions": tick.predictions,
            "budget_source": budget.kind,
            "budget_unit": budget.unit(self.planner_unit),
            "planner_unit": self.planner_unit,
            "measured_per_model": budget.measured_per_model,
            "budget_initial": initial,
            "budget_left": left,
            "budget_left_fraction": left / initial if initial else math.nan,
            "energy_used": used,
            "budget_initial_planner_units": budget.planner_units(initial),
            "budget_left_planner_units": budget.planner_units(left),
            "energy_used_planner_units": budget.planner_units(used),
            "budget_left_after_stop": budget.remaining(now),
            "budget_changes": [c.model_dump() for c in self.budget_changes],
            "meter_used": budget.consumed(),
            "model_energy_used": float(np.sum(rows[:, col("energy_tick")])) if n else 0.0,
            "v_final": float(rows[-1, col("v")]) if n else self.planner.v,
            "max_tracking_error": float(np.max(rows[:, col("tracking_error")])) if n else math.nan,
            "tracking_error_unit": self.tracking_error_unit,
            "model_correction": None if tick.correction is None else tick.correction.summary(),
            "guard": None
            if guard is None
            else {
                "tripped": guard.code.name if guard.code else None,
                "message": guard.message() or None,
                "start_check": None
                if verdict is None
                else {
                    "v": verdict.v,
                    "duration_s": verdict.duration_s,
                    "peak_joint_velocity_rad_s": verdict.peak_velocity.tolist(),
                    "peak_joint_acceleration_rad_s2": verdict.peak_acceleration.tolist(),
                    "peak_path_speed_step": verdict.peak_path_speed_step,
                    "joint_velocity_limit_rad_s": guard.limits.velocity.tolist(),
                },
            },
            "overruns": 0 if clocked is None else clocked.overruns,
            "lateness_p50_ms": math.nan if late is None else float(np.percentile(late, 50) * 1e3),
            "lateness_p99_ms": math.nan if late is None else float(np.percentile(late, 99) * 1e3),
            "planner_step_p50_us": math.nan if steps is None else float(np.percentile(steps, 50) * 1e6),
            "planner_step_p99_us": math.nan if steps is None else float(np.percentile(steps, 99) * 1e6),
            "versions": versions(),
        }
        if clocked is not None:  # a live run's: on drives, wall-clock time
            out["planner_fraction_of_period_p50"] = (
                math.nan if steps is None else float(np.percentile(steps, 50) / self.planner.lifted.dt_s)
            )
            out["reservoir_readings"] = getattr(budget, "readings", 0)
        strict: dict[str, Any] = finite(out)
        return strict


def max_rows(cfg: ServiceConfig) -> int:
    """The trace rows a run on the drives may record (``loops.max_duration_s`` at ``lifted.dt_s``)."""
    return int(cfg.loops.max_duration_s / cfg.lifted.dt_s) + 10


def service_core(cfg: ServiceConfig, motion: Motion, budget: BudgetSource, *, recorded: bool) -> RunCore:
    """The run core of a run on the drives (``ebplan run``'s, a run of the daemon): the service tick
    (:func:`~controller.service.tick.service_tick`) on the motion's planner, restarted through
    :func:`~controller.service.motion.restart`, the start check on its joint path. ``recorded``:
    the trace is the run record's mapping (:meth:`ControlTick.use_trace` at start; a placeholder
    row until then), else held in memory."""
    from controller.service.motion import restart
    from controller.service.tick import service_tick

    planner = motion.planner
    columns = TraceSchema(joints=motion.joints).columns
    trace = np.full((1 if recorded else max_rows(cfg), len(columns)), np.nan)
    return RunCore(
        service_tick(cfg, planner, budget, trace),
        joint_path=motion.joint_path,
        restart=lambda units: restart(planner, cfg, units),
        start_check=cfg.guard.start_check,
    )
