"""The open planner loop (sim/openloop.py): the order of step, meter, drop and callback; what ends
a run; the drop at s and at t; the thesis's §4.3.1 figures through it."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from controller.planner import StepStatus
from sim.openloop import BudgetDrop, OpenLoopTick, run_open_loop
from sim.thesis import rr_planar_planner


@dataclass
class Out:
    s: float = 0.0
    sd: float = 0.1
    v: float = 0.0
    energy_tick: float = 1.0


class Ramp:
    """s advances 0.1 per tick and costs 1 unit; FINISHED at s >= 1 (or ``end`` at tick ``end_at``)."""

    def __init__(self, end_at: int = 0, end: int = StepStatus.FINISHED) -> None:
        self.out = Out()
        self.budgets: list[float] = []
        self.k = 0
        self.end_at, self.end = end_at, end

    def step(self, budget: float) -> int:
        self.budgets.append(budget)
        self.k += 1
        self.out.s = round(0.1 * self.k, 12)
        self.out.v = float(self.k)
        if self.end_at and self.k == self.end_at:
            return self.end
        return StepStatus.FINISHED if self.out.s >= 1.0 else StepStatus.OK


def test_the_budget_loses_each_metered_tick_then_the_drop_then_the_callback_sees_it() -> None:
    seen: list[OpenLoopTick] = []
    ramp = Ramp()
    run = run_open_loop(ramp, 10.0, BudgetDrop(0.5, at_s=0.3), on_tick=seen.append, record=True)
    assert run.status == StepStatus.FINISHED
    assert run.ticks == 10  # the ending step counts, but is not metered
    assert [t.k for t in seen] == list(range(1, 10))
    assert ramp.budgets[:4] == [10.0, 9.0, 8.0, 3.5]  # 7 left after tick 3, halved
    assert seen[2].dropped
    assert not any(t.dropped for t in seen[3:])
    assert run.drop_tick == 3
    assert run.v_before_drop == 3.0
    assert run.budget_left == pytest.approx(3.5 - 6.0)
    assert ramp.budgets[-1] == 0.0  # max(budget, 0) is what the planner is given
    assert run.energy_used == 9.0
    assert run.budget.tolist() == [t.budget for t in seen]
    assert run.s.tolist() == pytest.approx([0.1 * k for k in range(1, 10)])


def test_a_drop_at_t_uses_the_control_period() -> None:
    run = run_open_loop(Ramp(), 10.0, BudgetDrop(0.5, at_t_s=0.04), dt_s=0.01)
    assert run.drop_tick == 4
    with pytest.raises(ValueError, match="dt_s"):
        run_open_loop(Ramp(), 10.0, BudgetDrop(0.5, at_t_s=0.04))
    with pytest.raises(ValueError, match="exactly one"):
        BudgetDrop(0.5)


@pytest.mark.parametrize("end", [StepStatus.STOPPED, StepStatus.ERR_NUMERIC, StepStatus.ERR_INVALID_BUDGET])
def test_a_stop_or_an_error_ends_the_run_unmetered(end: int) -> None:
    run = run_open_loop(Ramp(end_at=4, end=end), 10.0)
    assert run.status == end
    assert run.ended
    assert run.ticks == 4
    assert run.budget_left == 7.0


def test_the_tick_limit_ends_a_run_that_goes_on() -> None:
    run = run_open_loop(Ramp(), 100.0, max_ticks=5, meter=lambda: 2.0)
    assert not run.ended
    assert run.ticks == 5
    assert run.budget_left == 90.0


def test_the_thesis_rr_planar_figures_through_the_loop() -> None:
    run = rr_planar_planner(200.0)
    assert round(run.v_before_drop, 4) == 42.2931
    assert round(run.v_after_drop, 4) == 33.6170
