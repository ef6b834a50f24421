"""The ``optimal`` variants in closed loop: the path ends at rest with the budget spent (model
meter), and, marked slow, the unmodelled payload's model error closed by the shipped defaults."""

from __future__ import annotations

import pytest

from sim.scenarios.config import load_scenario
from sim.scenarios.runner import run_scenario


def test_tetis_joint_optimal_ends_at_rest_with_the_budget_spent_and_the_torque_binding() -> None:
    sm = run_scenario(load_scenario("tetis-joint", variant="optimal")).summary
    assert sm["finished"]
    opt = sm["optimal"]  # the timing's own summary (Timing.summary)
    assert opt["time_at_rest_s"] is not None  # at rest
    assert abs(sm["budget_left_fraction"]) <= 5e-3
    assert "torque" in opt["binding"]
    assert opt["peak_tau_ratio_planned"] <= 1.0 + 1e-9
    assert opt["time_at_rest_s"] == pytest.approx(opt["planned_time_s"], rel=0.02)
    # the torque the computed-torque law commanded, against the Tetis torque limits (the plant does
    # not saturate in ebplan sim yet: the law's PD asks up to 5.6x the limit for a tick here)
    assert len(sm["peak_torque_commanded_nm"]) == 4
    assert sm["peak_torque_ratio_commanded"] > 1.0


@pytest.mark.slow
@pytest.mark.parametrize(("scenario", "w_ref"), [("tetis-joint", 16.164661527720774), ("rr-planar", 83000.0)])
def test_the_unmodelled_payload_is_closed_by_the_shipped_defaults(scenario: str, w_ref: float) -> None:
    """Plant-work meter, budget 1.5 × the default run's work (tools/energy_table.py's reference,
    the thesis timing at v0 held: W_ref), the online correction: within ±0.5 % at rest."""
    ov = [
        "budget.disturbances=[]",
        'budget.meter="plant-work"',
        "budget.measured_per_model=1.0",
        f"budget.initial={1.5 * w_ref!r}",
        "run.max_time_s=60",
    ]
    sm = run_scenario(load_scenario(scenario, ov, variant="optimal")).summary
    assert sm["finished"]
    assert abs(sm["budget_left_fraction"]) <= 5e-3


@pytest.mark.parametrize("multiple", [1.5, 2.5])
def test_a_budget_drop_mid_path_keeps_the_executed_torque_at_the_limit(multiple: float) -> None:
    """tetis-joint, the Tetis torque limits bind, 30 % of the budget removed at s = 0.5 (at 1.5x
    the budget is then short: policy finish). A re-plan takes tens of ticks here; its result,
    from a state the follower has since left, is joined where it is reachable within the limits
    or refused. Before: one tick asked 5.1x (1.5x) and 2.2x (2.5x) the torque limit."""
    from tools.optimum import Problem, run_closed_loop, scenario_optimal_planner

    planner, _ = scenario_optimal_planner("tetis-joint", ['planner.short_budget="finish"'], budget=1e12)
    cl = run_closed_loop(planner, multiple * Problem.of(planner).floor(), drop_at_s=0.5)
    assert cl.finished
    assert cl.final_speed == 0.0
    assert cl.peak_tau_plan <= 1.0 + 1e-6
    assert cl.peak_tau_exec <= 1.1  # measured 1.005 / 1.068 (the follower's C1 smoothing on top)
