"""The yardstick (``ebplan optimum``) against a closed-form answer, and the planner against it."""

from __future__ import annotations

import pytest

pytest.importorskip("cvxpy", reason="the yardstick needs the bench extra (cvxpy, clarabel)")

from tools.optimum import closed_form_time, line_problem, solve


@pytest.mark.parametrize("energy", [0.05, 0.2, 0.5, 0.9])
def test_the_yardstick_is_the_closed_form_bang_coast_bang(energy: float) -> None:
    ys = solve(line_problem(2.0, 0.5, 1.0), energy, nodes=800)
    assert ys.status in ("optimal", "optimal_inaccurate")
    assert ys.time == pytest.approx(closed_form_time(2.0, 0.5, 1.0, energy), rel=1e-3)
    assert ys.energy == pytest.approx(energy, rel=1e-4)


def test_a_budget_too_large_for_coasting_is_refused_by_the_closed_form() -> None:
    with pytest.raises(ValueError, match="never coasts"):
        closed_form_time(2.0, 0.5, 1.0, 5.0)
