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


def test_the_planner_matches_the_yardstick_with_friction_regeneration_and_copper() -> None:
    """Viscous friction (non-convex: Gauss-Newton in C, sequential convexification in the
    yardstick), regeneration at η = 0.5 and copper losses, on the line with a torque limit: the
    cold plan's time is the yardstick's on the same tables within 1 %."""
    import numpy as np

    from controller.planner import DynamicTables, LinePath, OptimalPlanner, PlannerParams, TimingParams
    from controller.planner.lifted import LiftedSystem, thesis_system
    from tools.optimum import Problem

    grid_n, length, inertia = 257, 2.0, 0.5
    tab = np.zeros((8, grid_n, 1))
    tab[0, :, 0] = inertia * length  # m
    tab[6, :, 0] = 0.3 * length  # viscous b = B f'
    lifted = LiftedSystem(*thesis_system(3e-2), 0.01, 10)
    for dyn in (
        DynamicTables(tab),
        DynamicTables(tab, regeneration=True, regen_efficiency=0.5),
        DynamicTables(tab, copper=np.array([0.05])),
    ):
        planner = OptimalPlanner(
            LinePath([0.0], [length]),
            lifted,
            PlannerParams(mu=1.0),
            TimingParams(nodes=400, short_budget="finish", tau_max=(1.0,)),
            budget=1.0,
            dynamic=dyn,
            grid_n=grid_n,
        )
        ys = solve(Problem.of(planner), 1.0, nodes=400)
        assert ys.b is not None
        assert planner.cold_plan.time == pytest.approx(ys.time, rel=1e-2)
