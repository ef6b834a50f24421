"""The planner under hostile input: sequences of budgets (NaN, ±inf, negative, jumps), state
disturbances and corrupted states. Setpoints stay finite, v within bounds, a bad number is an
error code (never an exception), and a shrinking budget never makes the robot faster — at any
reachable state, not just the start (in the sense the damped update can keep: see that test)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

from controller.planner import (
    LiftedSystem,
    Planner,
    PlannerParams,
    SinusoidPath,
    SinusoidTerm,
    StepFlags,
    StepStatus,
    thesis_system,
)

LIFTED = LiftedSystem(*thesis_system(3e-3), 0.02, 20_000)
PATH = SinusoidPath([0.0, 0.0], [SinusoidTerm(0, 1.0, 4 * math.pi), SinusoidTerm(1, 1.0, 4 * math.pi, kind="cos")])
STATUSES = {s.value for s in StepStatus}

hostile = st.one_of(
    st.floats(0, 1e4, allow_nan=False),
    st.sampled_from([math.nan, math.inf, -math.inf, -1.0, -1e-12, 0.0, 1e308, 5e-324]),
    st.floats(width=64),
)
# a "jump": the budget holds, then drops or rises by a factor
jumps = st.lists(st.tuples(st.integers(1, 30), st.floats(1e-3, 1e3)), min_size=1, max_size=6)
corrupt = st.one_of(st.floats(width=64), st.sampled_from([math.nan, math.inf, -math.inf, 1e300, -1e300]))


def _planner(v0: float, update: str = "newton") -> Planner:
    params = PlannerParams(
        mu=1.0 if update == "newton" else 1e-4,
        update=update,  # type: ignore[arg-type]
        v_max=1e6,
    )
    return Planner(PATH, LIFTED, params, v0=v0, grid_n=513)


def _check(planner: Planner, status: int) -> None:
    assert status in STATUSES
    out = planner.out
    assert np.all(np.isfinite(out.q))
    assert np.all(np.isfinite(out.qd))
    assert np.all(np.isfinite(out.qdd))
    assert planner.v_min <= planner.v <= planner.v_max
    assert math.isfinite(planner.v)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    v0=st.floats(1.01, 1e3),
    update=st.sampled_from(["newton", "fixed-gain"]),
    seq=st.lists(hostile, min_size=1, max_size=60),
    base=st.floats(1e-3, 1e3),
    plan=jumps,
)
def test_hostile_budget_sequences_and_jumps(
    v0: float, update: str, seq: list[float], base: float, plan: list[tuple[int, float]]
) -> None:
    planner = _planner(v0, update)
    budgets = [base * f for n, f in plan for _ in range(n)] + seq
    for b in budgets:
        status = planner.step(b)
        _check(planner, status)
        if not (math.isfinite(b) and b >= 0):
            assert status == StepStatus.ERR_INVALID_BUDGET
            assert np.all(planner.out.qd == 0.0)  # the safe setpoint: stand still
        if status == StepStatus.FINISHED:
            break


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    v0=st.floats(1.01, 1e3),
    z=st.lists(corrupt, min_size=3, max_size=3),
    ticks=st.integers(1, 40),
    budget=st.floats(0, 1e3),
)
def test_corrupted_and_disturbed_states(v0: float, z: list[float], ticks: int, budget: float) -> None:
    """A state disturbance (reset to an arbitrary z, e.g. the robot pushed along the path) or a
    corrupted one (NaN/inf): an error code or a valid setpoint, never an exception or a NaN."""
    planner = _planner(100.0)
    for _ in range(ticks):
        planner.step(budget)
    before_v = planner.v
    rc = planner.reset(v0, z)
    if not all(math.isfinite(x) for x in z):
        assert rc == StepStatus.ERR_INVALID_STATE
        assert planner.v == before_v  # left as it was
    for _ in range(20):
        status = planner.step(budget)
        _check(planner, status)
        if status == StepStatus.FINISHED:
            break


def _converged_pace(planner: Planner, budget: float, v: float, z: list[float]) -> tuple[float, bool]:
    """The pace repeated updates at one state settle on: the v the planner heads for under
    ``budget``. Returns (v, settled)."""
    for _ in range(60):
        v_next, pred = planner.update(budget, v, z)
        if pred.flags & (StepFlags.FROZEN | StepFlags.BAD_DERIVATIVE | StepFlags.ARMIJO_REJECTED):
            return v_next, False
        if abs(v_next - v) <= 1e-12 * max(1.0, abs(v)):
            return v_next, True
        v = v_next
    return v, False


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    ticks=st.integers(0, 400),
    v=st.floats(2.0, 300.0),
    shrink=st.floats(0.05, 0.99),
    slack=st.floats(0.3, 3.0),
    driver=st.lists(st.floats(0.1, 10.0), min_size=1, max_size=5),
)
@example(ticks=25, v=2.0, shrink=0.875, slack=2.0, driver=[1.77101383825203])  # flat J: the secant
@example(ticks=295, v=197.5703125, shrink=0.875, slack=0.875, driver=[0.25])  # J concave in v: Armijo
def test_shrinking_budget_never_faster_at_any_reachable_state(
    ticks: int, v: float, shrink: float, slack: float, driver: list[float]
) -> None:
    """What a smaller budget guarantees at any state along the path, stated as the damped Newton
    update can keep it:

    - one update never moves v away from the budget: below the predicted energy v does not rise,
      above it v does not fall;
    - two updates that take the same step length (the same number of Armijo halvings) order their
      v as their budgets;
    - the pace the updates settle on is ordered as the budgets.

    One damped update alone is *not* monotone in the budget, and is not claimed to be: where J(v)
    is concave (the Newton step overshoots, here dJ = 6.3 at J = 24964, v = 198), the larger error
    of the smaller budget needs one more halving and lands nearer the old v (found by hypothesis:
    shrink 0.875 gave v 139.5 against 135.6). The next updates correct it; the settled pace and so
    the run are ordered as the budgets."""
    planner = _planner(50.0)
    # reach a state along the path under a varying budget
    for k in range(ticks):
        if planner.finished:
            break
        planner.step(planner.predict().J * driver[k % len(driver)])
    z = planner.z.tolist()
    if planner.finished or z[0] >= 1.0:
        return
    predicted = planner.predict(v, z).J
    budget = predicted * slack
    v_full, full = planner.update(budget, v, z)
    v_less, less = planner.update(budget * shrink, v, z)
    for budget_k, v_k in ((budget, v_full), (budget * shrink, v_less)):
        if budget_k < predicted:
            assert v_k <= v * (1 + 1e-12), (z, v, budget_k, predicted)
        elif budget_k > predicted:
            assert v_k >= v * (1 - 1e-12), (z, v, budget_k, predicted)
    if full.mu == less.mu:
        assert v_less <= v_full * (1 + 1e-9), (z, v, budget, shrink)
    settled_full, ok_full = _converged_pace(planner, budget, v, z)
    settled_less, ok_less = _converged_pace(planner, budget * shrink, v, z)
    # the terminal phase (planner.freeze_ticks) and a flat J have no pace to settle on
    assume(ok_full and ok_less)
    assert settled_less <= settled_full * (1 + 1e-9), (z, v, budget, shrink)
