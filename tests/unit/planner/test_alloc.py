"""``Planner.step()`` allocates nothing after construction (style guide §2)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.planner import (
    LiftedSystem,
    OptimalPlanner,
    Planner,
    PlannerParams,
    SinusoidPath,
    StepStatus,
    TimingParams,
)
from tests.support.alloc import traced_bytes


@pytest.fixture(params=["newton", "fixed-gain", "strided", "rare-predictions"])
def planner(request: pytest.FixtureRequest, rr_path: SinusoidPath, rr_lifted: LiftedSystem) -> Planner:
    params = {
        "newton": PlannerParams(mu=1.0),
        "fixed-gain": PlannerParams(mu=1e-5, update="fixed-gain", armijo=False),
        "strided": PlannerParams(mu=1.0, stride_nodes=256),
        "rare-predictions": PlannerParams(mu=1.0, predict_every=10),
    }[request.param]
    return Planner(rr_path, rr_lifted, params, v0=45.0)


@pytest.mark.alloc
def test_step_allocates_less_than_one_temporary(planner: Planner) -> None:
    q = planner.out.q
    _, one_temporary = traced_bytes(lambda: np.negative(q))
    grown, peak = traced_bytes(lambda: planner.step(2e5))
    assert grown == 0
    assert peak < one_temporary


@pytest.mark.alloc
def test_the_check_catches_a_planted_temporary(planner: Planner) -> None:
    q = planner.out.q

    def leaky_step() -> int:
        _ = q - planner.out.qd  # the kind of temporary a careless change would add
        return planner.step(2e5)

    _, one_temporary = traced_bytes(lambda: np.negative(q))
    _, peak = traced_bytes(leaky_step)
    assert peak >= one_temporary


@pytest.mark.alloc
def test_error_path_allocates_nothing(planner: Planner) -> None:
    q = planner.out.q
    _, one_temporary = traced_bytes(lambda: np.negative(q))
    assert planner.step(math.nan) == StepStatus.ERR_INVALID_BUDGET
    grown, peak = traced_bytes(lambda: planner.step(math.nan))
    assert grown == 0
    assert peak < one_temporary


@pytest.fixture
def optimal(rr_path: SinusoidPath, rr_lifted: LiftedSystem) -> OptimalPlanner:
    """The optimal timing on the rr path (linearized model), a re-plan every tick."""
    return OptimalPlanner(
        rr_path,
        rr_lifted,
        PlannerParams(mu=1.0, predict_every=1),
        TimingParams(nodes=400, short_budget="finish"),
        budget=2e3,
    )


@pytest.mark.alloc
def test_the_optimal_step_allocates_less_than_one_temporary(optimal: OptimalPlanner) -> None:
    q = optimal.out.q
    _, one_temporary = traced_bytes(lambda: np.negative(q))
    budget = [2e3]

    def tick() -> int:
        st = optimal.step(budget[0])
        budget[0] -= 0.5 * optimal.out.energy_tick  # the budget moves: the re-plans do work
        return st

    grown, peak = traced_bytes(tick, calls=500)
    assert grown == 0
    assert peak < one_temporary
    assert optimal.step(math.nan) == StepStatus.ERR_INVALID_BUDGET
    grown, peak = traced_bytes(lambda: optimal.step(math.nan))
    assert grown == 0
    assert peak < one_temporary


@pytest.mark.alloc
def test_handing_the_measured_state_allocates_nothing(optimal: OptimalPlanner) -> None:
    q = optimal.out.q
    _, one_temporary = traced_bytes(lambda: np.negative(q))
    budget = [2e3]

    def tick() -> int:
        s, sd, _ = optimal.state  # (the tuple is the test's; the run core projects q, q̇ itself)
        optimal.set_measured_state(0.999 * s, sd)
        st = optimal.step(budget[0])
        budget[0] -= 0.5 * optimal.out.energy_tick
        return st

    for _ in range(20):  # warm: the first re-plans from the measured state are under way
        tick()
    grown, peak = traced_bytes(lambda: optimal.set_measured_state(0.5, 1.0), calls=500)
    assert grown == 0
    assert peak < one_temporary
    grown, _ = traced_bytes(tick, calls=300)
    assert grown == 0
    assert optimal.replanned_from_measured
