"""The ``optimal`` variants in closed loop: the path ends at rest with the budget spent (model
meter), and, marked slow, the unmodelled payload's model error closed by the shipped defaults."""

from __future__ import annotations

import pytest

from sim.scenarios.config import load_scenario
from sim.scenarios.runner import run_scenario


def test_tetis_joint_optimal_ends_at_rest_with_the_budget_spent_and_the_torque_binding() -> None:
    sm = run_scenario(load_scenario("tetis-joint", variant="optimal")).summary
    assert sm["finished"]
    opt = sm["optimal"]
    assert opt["at_rest"]
    assert abs(sm["budget_left_fraction"]) <= 5e-3
    assert "torque" in opt["binding"]
    assert opt["cold_plan"]["peak_tau_ratio"] <= 1.0 + 1e-9
    assert opt["time_at_rest_s"] == pytest.approx(opt["cold_plan"]["time_s"], rel=0.02)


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
