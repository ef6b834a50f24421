"""The guard's start check (controller/service/guard.py: start_check) is pure: run between two
ticks, at another budget, it leaves the plan being followed as it was, bit for bit, and its
verdict is the one a planner at that budget gets."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.planner import (
    DynamicTables,
    LiftedSystem,
    LinePath,
    OptimalPlanner,
    Planner,
    PlannerParams,
    SinusoidPath,
    SinusoidTerm,
    StepStatus,
    Timing,
    TimingParams,
    thesis_system,
)
from controller.robot.limits import JointLimits
from controller.service.guard import GuardLimits, start_check


def optimal_line(budget: float, short_budget: str = "finish", load_nm: float = 0.0) -> OptimalPlanner:
    """One joint ``q = 2 s`` of inertia 0.5 under a 1 N·m torque limit (tests/unit/planner/test_optimal.py),
    ``load_nm`` a constant torque to hold (the least energy is then 2 · load_nm)."""
    tab = np.zeros((8, 257, 1))
    tab[0, :, 0] = 0.5 * 2.0
    tab[4, :, 0] = load_nm
    return OptimalPlanner(
        LinePath([0.0], [2.0]),
        LiftedSystem(*thesis_system(3e-2), 0.01, 10),
        PlannerParams(mu=1.0, predict_every=5),
        TimingParams(nodes=400, short_budget=short_budget, tau_max=(1.0,)),  # type: ignore[arg-type]
        budget=budget,
        dynamic=DynamicTables(tab),
        grid_n=257,
    )


def thesis_circle() -> Planner:
    """The thesis's RR circle at the §4.3.1 settings, v0 = 200."""
    w = 20 * math.pi
    path = SinusoidPath([0.0, 0.0], [SinusoidTerm(0, 1.0, w), SinusoidTerm(1, 1.0, w, kind="cos")])
    return Planner(
        path, LiftedSystem(*thesis_system(3e-4), 0.01, 60_000), PlannerParams(mu=1e-5, update="fixed-gain"), 200.0
    )


def limits_for(planner: Timing) -> GuardLimits:
    n = planner.dim
    lim = JointLimits.none(n).replaced(position=[(-10.0, 10.0)] * n, velocity=[100.0] * n, acceleration=[1e4] * n)
    return GuardLimits.of(lim, path_speed_step=1.0, tracking_error=1.0, dt_s=planner.lifted.dt_s)


def trace(planner: Timing, budget: float, ticks: int, check_at: int | None, check_budget: float) -> np.ndarray:
    """Every tick's setpoint and status; the start check at ``check_budget`` before tick ``check_at``."""
    rows = []
    out = planner.out
    for k in range(ticks):
        if k == check_at:
            start_check(planner, check_budget, limits_for(planner), planner.path)
        status = planner.step(budget)
        rows.append([status, out.raw.flags, out.s, out.sd, out.sdd, out.v, out.energy_tick, *out.q, *out.qd, *out.qdd])
        budget -= out.energy_tick
    return np.array(rows)


@pytest.mark.parametrize(
    ("make", "budget", "other"),
    [(lambda: optimal_line(0.2), 0.2, 0.35), (thesis_circle, 2e5, 1.5e5)],
    ids=["optimal", "thesis"],
)
@pytest.mark.parametrize("check_at", [0, 40])
def test_the_start_check_between_ticks_leaves_the_followed_plan_bit_for_bit(
    make: object, budget: float, other: float, check_at: int
) -> None:
    assert callable(make)
    plain = trace(make(), budget, 120, None, other)
    checked = trace(make(), budget, 120, check_at, other)
    assert plain.shape == checked.shape
    assert np.array_equal(plain.view(np.uint64), checked.view(np.uint64))  # bit for bit, NaN included


def test_the_verdict_at_another_budget_is_that_budgets_plan() -> None:
    planner = optimal_line(0.2)
    fresh = optimal_line(0.35)
    got = start_check(planner, 0.35, limits_for(planner), planner.path)
    want = start_check(fresh, 0.35, limits_for(fresh), fresh.path)
    assert got.ok
    assert want.ok
    assert got.duration_s == want.duration_s
    assert got.v == want.v
    assert np.array_equal(got.peak_velocity, want.peak_velocity)
    assert got.peak_path_speed_step == want.peak_path_speed_step
    assert planner.budget0 == 0.2  # the planner still follows its own cold plan


def test_a_short_budget_is_refused_naming_the_least_energy_and_the_plan_is_kept() -> None:
    planner = optimal_line(0.3, short_budget="refuse", load_nm=0.05)  # least energy about 0.1
    verdict = start_check(planner, 0.05, limits_for(planner), planner.path)
    assert not verdict.ok
    assert "below the least energy" in verdict.problem
    assert planner.cold_plan.budget == 0.3
    assert planner.step(0.3) >= StepStatus.OK
