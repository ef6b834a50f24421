"""One closed-loop scenario run reduced to the figures the tables compare (``ebplan
energy-table``, ``ebplan optimum --model-error``): the shared overrides of those tables and the
reference run, in one place both tables import.

Every run of the tables has the disturbances removed and uses ``update = newton, mu = 1,
armijo = true, energy_sum = integral``, the plant's mechanical work as the budget meter and no
calibration ratio (:data:`BASE`); the reference run holds the scenario's ``v0`` (fixed-gain,
``mu = 1e-300``) with a budget that never binds (:data:`REFERENCE`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

#: the overrides of every run of the tables
BASE = (
    "budget.disturbances=[]",
    'planner.update="newton"',
    "planner.newton_step=1.0",
    "planner.armijo=true",
    'planner.energy_sum="integral"',
    'budget.meter="plant-work"',
    "budget.measured_per_model=1.0",
    "budget.calibrate=false",
)
#: the reference run: the scenario's v0 held, the budget never binding
REFERENCE = ('planner.update="fixed-gain"', "planner.mu=1e-300", "budget.initial=1e12")


def run_figures(scenario: str, overrides: Sequence[str]) -> dict[str, Any]:
    """Runs ``scenario`` with :data:`BASE` and ``overrides`` (``ebplan sim``'s closed loop) and
    returns what the tables read of its summary: finished, budget left and initial, duration,
    final v, worst tracking error, every meter's total."""
    from sim.scenarios.config import load_scenario
    from sim.scenarios.runner import run_scenario

    cfg = load_scenario(scenario, [*BASE, *overrides])
    sm = run_scenario(cfg).summary
    return {
        "finished": bool(sm["finished"]),
        "left": float(sm["budget_left"]),
        "initial": float(sm["budget_initial"]),
        "duration": float(sm["duration_s"]),
        "v_final": float(sm["v_final"]),
        "err": float(sm["max_tracking_error"]),
        "totals": dict(sm["meter_totals"]),
    }
