"""The one surface of both timings (controller/planner/timing_api.py: Timing): restart, the pure
run prediction, the run record's entries, the status text."""

from __future__ import annotations

import numpy as np
import pytest

from controller.planner import (
    DynamicTables,
    LiftedSystem,
    LinePath,
    OptimalPlanner,
    Planner,
    PlannerParameterError,
    PlannerParams,
    SinusoidPath,
    Timing,
    TimingParams,
    thesis_system,
)
from controller.planner.offline import plan_offline


def optimal_line(budget: float = 0.2) -> OptimalPlanner:
    tab = np.zeros((8, 257, 1))
    tab[0, :, 0] = 1.0
    return OptimalPlanner(
        LinePath([0.0], [2.0]),
        LiftedSystem(*thesis_system(3e-2), 0.01, 10),
        PlannerParams(mu=1.0, predict_every=5),
        TimingParams(nodes=400, short_budget="finish", tau_max=(1.0,)),
        budget=budget,
        dynamic=DynamicTables(tab),
        grid_n=257,
    )


def thesis(rr_path: SinusoidPath, rr_lifted: LiftedSystem) -> Planner:
    return Planner(rr_path, rr_lifted, PlannerParams(mu=1e-5, update="fixed-gain"), v0=200.0)


def steps(planner: Timing, budget: float, n: int) -> np.ndarray:
    rows = []
    for _ in range(n):
        rows.append([planner.step(budget), planner.out.s, planner.out.sd, planner.out.v, *planner.out.q])
        budget -= planner.out.energy_tick
    return np.array(rows)


def test_both_timings_present_the_surface(rr_path: SinusoidPath, rr_lifted: LiftedSystem) -> None:
    assert isinstance(thesis(rr_path, rr_lifted), Timing)
    assert isinstance(optimal_line(), Timing)


def test_a_restart_is_the_run_of_a_fresh_planner(rr_path: SinusoidPath, rr_lifted: LiftedSystem) -> None:
    fresh = steps(thesis(rr_path, rr_lifted), 2e5, 80)
    planner = thesis(rr_path, rr_lifted)
    steps(planner, 2e5, 50)
    planner.restart(2e5)
    assert planner.tick == 0
    assert np.array_equal(steps(planner, 2e5, 80), fresh)


def test_an_optimal_restart_is_a_fresh_cold_plan() -> None:
    fresh = optimal_line(0.2)
    planner = optimal_line(0.2)
    steps(planner, 0.2, 50)
    planner.restart(0.3)
    planner.restart(0.2)
    assert planner.tick == 0
    assert planner.state == (0.0, 0.0, 0.0)
    assert planner.cold_plan.time == fresh.cold_plan.time
    assert planner.cold_plan.energy == fresh.cold_plan.energy
    # (the re-plans after it start warm from the iterate before the restart: ebt_reset keeps it,
    # so the run agrees with a fresh planner's to ~1e-4 in λ, not bit for bit)


def test_the_thesis_timing_restarts_from_a_state(rr_path: SinusoidPath, rr_lifted: LiftedSystem) -> None:
    planner = thesis(rr_path, rr_lifted)
    planner.restart(2e5, (0.25, 0.0, 0.0))
    assert planner.z[0] == 0.25
    with pytest.raises(PlannerParameterError, match="state"):
        planner.restart(2e5, (float("nan"), 0.0, 0.0))
    with pytest.raises(PlannerParameterError, match="budget"):
        planner.restart(float("inf"))


def test_the_optimal_timing_restarts_at_rest_only_and_plans_once() -> None:
    planner = optimal_line(0.2)
    with pytest.raises(PlannerParameterError, match="at rest at s = 0"):
        planner.restart(0.2, (0.5, 0.0, 0.0))
    cold = planner.cold_status
    planner._reset_result.iterations = -7  # a second cold plan would rewrite the result
    planner.restart(0.2)
    assert planner._reset_result.iterations == -7
    assert planner.cold_status == cold
    planner.restart(0.3)  # another budget: a new cold plan
    assert planner.cold_plan.budget == 0.3


def test_the_thesis_prediction_is_the_offline_plan_held(rr_path: SinusoidPath, rr_lifted: LiftedSystem) -> None:
    planner = thesis(rr_path, rr_lifted)
    pred = planner.predict_run(2e5)
    v = plan_offline(planner, 2e5, planner.v, tol=1e-4, max_iterations=40).v_final
    assert pred.v == v
    assert pred.reach_ticks == rr_lifted.time_to_reach(v)
    assert pred.reach_ticks is not None
    assert pred.duration_s == pytest.approx(pred.reach_ticks * 0.01)
    assert pred.s[-1] == 1.0
    assert np.all(np.diff(pred.s) >= 0)
    assert planner.v == 200.0
    assert planner.tick == 0


def test_the_optimal_prediction_at_its_budget_is_the_followed_cold_plan() -> None:
    planner = optimal_line(0.2)
    pred = planner.predict_run(0.2)
    assert pred.v == planner.v
    assert pred.duration_s == pytest.approx(planner.cold_plan.time, abs=0.011)
    assert pred.peak_torque_ratio == planner.cold_plan.peak_tau_ratio
    (peak_v,), _ = pred.joint_peaks(planner.path)
    assert peak_v == pytest.approx(2.0 * float(np.max(pred.sd)))


def test_the_run_record_entries_and_the_status_text(rr_path: SinusoidPath, rr_lifted: LiftedSystem) -> None:
    assert thesis(rr_path, rr_lifted).summary() == {"timing": "thesis", "budget_unit": "planner unit"}
    assert thesis(rr_path, rr_lifted).status_text() == ""
    planner = optimal_line(0.2)
    summary = planner.summary()
    assert summary["timing"] == "optimal"
    assert summary["budget_unit"] == "J"
    assert summary["optimal"]["planned_time_s"] == planner.cold_plan.time
    assert planner.status_text() == f"binding: {planner.binding}"


def test_the_thesis_path_jerk_is_the_lifted_systems_third_row(rr_path: SinusoidPath, rr_lifted: LiftedSystem) -> None:
    planner = thesis(rr_path, rr_lifted)
    steps(planner, 2e5, 30)
    z = planner.z
    want = float(rr_lifted.a_z[2] @ np.array([planner.out.s, planner.out.sd, planner.out.sdd]))
    assert planner.path_jerk() == want + float(rr_lifted.b_z[2]) * planner.out.v
    assert np.isfinite(z).all()
