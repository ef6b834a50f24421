"""The online model correction κ (controller.planner.correction)."""

from __future__ import annotations

import math

import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from controller.config import PlannerConfig
from controller.planner import ModelCorrection, PlannerParameterError
from tests.support.alloc import traced_bytes


def test_the_prior_holds_kappa_near_one_until_energy_is_spent() -> None:
    c = ModelCorrection(100.0, prior_fraction=0.02)  # prior weight 2 units
    c.observe(0.01, 0.02)  # a measured/model ratio of 2 on a tiny sample
    assert 1.0 < c.kappa < 1.01
    for _ in range(1000):  # 10 units of model energy at a true ratio of 1.05
        c.observe(0.01, 0.0105)
    assert c.kappa == pytest.approx((10.5 + 0.02 + 2.0) / (10.0 + 0.01 + 2.0), rel=1e-9)
    assert c.planner_budget(50.0) == pytest.approx(50.0 / c.kappa)


def test_kappa_is_clamped_and_bad_ticks_are_ignored() -> None:
    c = ModelCorrection(1.0, prior_fraction=0.01, limits=(0.8, 1.25))
    for _ in range(100):
        c.observe(0.01, 1.0)
    assert c.kappa == 1.25
    before = (c.model_energy, c.measured_energy, c.kappa)
    for bad in (math.nan, math.inf, -1.0):
        c.observe(bad, 0.01)
        c.observe(0.01, bad)
    assert (c.model_energy, c.measured_energy, c.kappa) == before
    assert math.isnan(c.planner_budget(math.nan))
    assert c.planner_budget(-1.0) < 0.0  # an overspend stays an overspend for the planner


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"initial_budget": 0.0}, "budget.initial"),
        ({"initial_budget": math.nan}, "budget.initial"),
        ({"prior_fraction": 0.0}, "planner.correction_prior"),
        ({"limits": (1.1, 2.0)}, "planner.correction_limits"),
        ({"limits": (0.5, 0.9)}, "planner.correction_limits"),
        ({"limits": (0.5, math.inf)}, "planner.correction_limits"),
    ],
)
def test_bad_parameters_name_the_field(kwargs: dict[str, object], field: str) -> None:
    args: dict[str, object] = {"initial_budget": 1.0, **kwargs}
    with pytest.raises(PlannerParameterError, match=field.replace(".", r"\.")):
        ModelCorrection(**args)  # type: ignore[arg-type]


def test_config_builds_it_only_when_selected() -> None:
    assert PlannerConfig(v0=1.0, mu=1.0).correction(10.0) is None  # the thesis: no correction
    c = PlannerConfig(
        v0=1.0, mu=1.0, model_correction="online", correction_prior=0.1, correction_limits=(0.9, 1.1)
    ).correction(10.0)
    assert c is not None
    assert c.prior == pytest.approx(1.0)
    assert (c.kappa_min, c.kappa_max) == (0.9, 1.1)
    with pytest.raises(ValueError, match="correction_limits"):
        PlannerConfig(v0=1.0, mu=1.0, correction_limits=(1.2, 2.0))


@given(
    st.lists(
        st.tuples(st.floats(allow_nan=True, allow_infinity=True), st.floats(allow_nan=True, allow_infinity=True)),
        max_size=200,
    ),
    st.floats(min_value=0.0, max_value=1e12),
)
# found by hypothesis: the two sums overflowed to inf, and κ = inf / inf was NaN
@example(
    ticks=[
        (0.0, 1.7976931348622658e308),
        (4.999579975384473e294, 4.999579975384473e294),
        (1.7976931348622658e308, 0.0),
    ],
    remaining=0.0,
)
def test_kappa_stays_finite_within_limits_and_a_smaller_budget_is_never_more(
    ticks: list[tuple[float, float]], remaining: float
) -> None:
    c = ModelCorrection(10.0)
    for model, measured in ticks:
        c.observe(model, measured)
        assert c.kappa_min <= c.kappa <= c.kappa_max
        small, large = c.planner_budget(0.5 * remaining), c.planner_budget(remaining)
        assert math.isfinite(large)
        assert 0.0 <= small <= large


@pytest.mark.alloc
def test_observe_and_scale_keep_no_memory() -> None:
    c = ModelCorrection(10.0)

    def tick() -> float:
        c.observe(0.001, 0.00103)
        return c.planner_budget(5.0)

    grown, _ = traced_bytes(tick)
    assert grown == 0
