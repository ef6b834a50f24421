"""Hypothesis: random valid paths, budgets and v0 keep v finite and bounded, setpoints finite."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from controller.planner import (
    LiftedSystem,
    OptimalPlanner,
    Planner,
    PlannerError,
    PlannerParams,
    SinusoidPath,
    SinusoidTerm,
    StepStatus,
    TimingParams,
    thesis_system,
)

LIFTED = {a: LiftedSystem(*thesis_system(a), 0.02, 20_000) for a in (3e-2, 3e-3)}

terms = st.lists(
    st.builds(
        SinusoidTerm,
        component=st.integers(0, 2),
        amplitude=st.floats(-5, 5, allow_nan=False),
        omega=st.floats(0.1, 80, allow_nan=False),
        phase=st.floats(-math.pi, math.pi),
    ),
    min_size=1,
    max_size=5,
)
budgets = st.one_of(
    st.floats(0, 1e9, allow_nan=False),
    st.floats(width=64),  # NaN, ±inf, negatives, 1e308
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    terms=terms,
    a=st.sampled_from(sorted(LIFTED)),
    v0=st.floats(1.01, 1e4),
    update=st.sampled_from(["newton", "fixed-gain"]),
    energy_sum=st.sampled_from(["per-sample", "integral"]),
    stride=st.sampled_from([0, 64]),
    budget_seq=st.lists(budgets, min_size=1, max_size=40),
)
def test_setpoints_stay_finite_and_v_bounded(
    terms: list[SinusoidTerm], a: float, v0: float, update: str, energy_sum: str, stride: int, budget_seq: list[float]
) -> None:
    path = SinusoidPath([0.1, -0.2, 0.3], terms)
    params = PlannerParams(
        mu=1.0 if update == "newton" else 1e-4,
        update=update,  # type: ignore[arg-type]
        energy_sum=energy_sum,  # type: ignore[arg-type]
        stride_nodes=stride,
        v_max=1e6,
    )
    planner = Planner(path, LIFTED[a], params, v0=v0, grid_n=513)
    for k in range(200):
        budget = budget_seq[k % len(budget_seq)]
        status = planner.step(budget)
        assert status in {s.value for s in StepStatus}
        out = planner.out
        assert np.all(np.isfinite(out.q))
        assert np.all(np.isfinite(out.qd))
        assert np.all(np.isfinite(out.qdd))
        assert planner.v_min <= planner.v <= planner.v_max
        if not (math.isfinite(budget) and budget >= 0):
            assert status == StepStatus.ERR_INVALID_BUDGET
            assert np.all(out.qd == 0.0)
        if status == StepStatus.FINISHED:
            break


@settings(max_examples=30, deadline=None)
@given(shrink=st.floats(0.05, 0.95), v0=st.floats(5.0, 300.0))
def test_a_smaller_budget_never_makes_the_robot_faster(shrink: float, v0: float) -> None:
    path = SinusoidPath([0.0, 0.0], [SinusoidTerm(0, 1.0, 4 * math.pi), SinusoidTerm(1, 1.0, 4 * math.pi, kind="cos")])
    lifted = LIFTED[3e-3]
    base = Planner(path, lifted, PlannerParams(mu=1.0), v0=v0, grid_n=1025)
    less = Planner(path, lifted, PlannerParams(mu=1.0), v0=v0, grid_n=1025)
    budget = base.predict(v0).J
    base.step(budget)
    less.step(budget * shrink)
    assert less.v <= base.v


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    terms=terms,
    budget0=st.floats(1e-3, 1e6, allow_nan=False),
    policy=st.sampled_from(["stop", "finish"]),
    follower=st.sampled_from(["smooth", "exact", "switch-step"]),
    budget_seq=st.lists(budgets, min_size=1, max_size=40),
)
def test_the_optimal_timing_never_emits_nan(
    terms: list[SinusoidTerm], budget0: float, policy: str, follower: str, budget_seq: list[float]
) -> None:
    """Random paths, cold budgets and hostile budget sequences (NaN, inf, negative, 1e308):
    every status is a known one, every setpoint and energy finite, a bad budget a safe setpoint."""
    path = SinusoidPath([0.1, -0.2, 0.3], terms)
    timing = TimingParams(nodes=64, short_budget=policy, follower=follower, iter_budget=4)  # type: ignore[arg-type]
    try:
        planner = OptimalPlanner(
            path, LIFTED[3e-2], PlannerParams(mu=1.0, predict_every=2), timing, budget=budget0, grid_n=257
        )
    except PlannerError:
        return  # construction may refuse (e.g. a path that does not move); step() never raises

    for k in range(150):
        budget = budget_seq[k % len(budget_seq)]
        status = planner.step(budget)
        assert status in {s.value for s in StepStatus}
        out = planner.out
        assert np.all(np.isfinite(out.q))
        assert np.all(np.isfinite(out.qd))
        assert np.all(np.isfinite(out.qdd))
        assert math.isfinite(out.s)
        assert math.isfinite(out.sd)
        assert math.isfinite(out.sdd)
        assert math.isfinite(out.energy_tick)
        assert out.energy_tick >= 0.0
        if not (math.isfinite(budget) and budget >= 0.0):
            assert status == StepStatus.ERR_INVALID_BUDGET
            assert np.all(out.qd == 0.0)
            assert out.sd == 0.0
        if status in (StepStatus.FINISHED, StepStatus.STOPPED):
            assert out.sd == 0.0
