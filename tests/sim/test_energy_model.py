"""Issue 4: the budget in joules with the ``dynamic`` energy model, no calibration ratio."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from controller.robot import RobotModel, builtin, tetis_payload
from sim.scenarios.config import load_scenario
from sim.scenarios.runner import build_plant_model, energy_model_robot, run_scenario
from tools.energy_table import prediction_cost
from tools.scenario_runs import BASE


def _dynamic(scenario: str, *extra: str) -> dict[str, Any]:
    cfg = load_scenario(scenario, [*BASE, 'planner.energy_model="dynamic"', "energy_tables_payload=true", *extra])
    assert cfg.budget.measured_per_model == 1.0
    assert not cfg.budget.calibrate
    return run_scenario(cfg).summary


def _gravity(robot: RobotModel, q: np.ndarray) -> np.ndarray:
    z = np.zeros_like(q)
    return np.asarray(robot.rnea(q, z, z))


def test_energy_model_robot_payload_option() -> None:
    q = np.array([0.1, -0.8, 1.5, -0.9])
    cfg = load_scenario("tetis-friction")
    nominal = energy_model_robot(cfg)
    assert np.allclose(_gravity(nominal, q), _gravity(builtin("tetis"), q))
    assert not np.any(nominal.coulomb)
    both = energy_model_robot(cfg.model_copy(update={"energy_tables_payload": True, "energy_tables_friction": True}))
    assert np.allclose(_gravity(both, q), _gravity(tetis_payload(0.2), q))
    assert not np.allclose(_gravity(both, q), _gravity(builtin("tetis"), q))
    assert np.allclose(both.coulomb, build_plant_model(cfg).coulomb)


def test_tetis_joint_dynamic_budget_in_joules() -> None:
    # v0 = 40: above the flat (gravity-floor) region of J(v), where dJ/dv > 0; 17 J is 5 % above
    # the 16.2 J the path takes at v0 = 5 held. Shortened in time: the run takes about 3 s.
    sm = _dynamic("tetis-joint", "planner.v0=40.0", "budget.initial=17.0", "run.max_time_s=20.0")
    assert sm["finished"]
    assert abs(float(sm["budget_left"])) <= 0.005 * 17.0, sm["budget_left_fraction"]


def test_rr_planar_dynamic_budget_in_joules() -> None:
    # 1.25 × the 83 kJ of the v0 = 200 reference run; the 10 kg / 12.2 kg·m² payload in the model.
    sm = _dynamic("rr-planar", "budget.initial=103750.0", "run.max_time_s=60.0")
    assert sm["finished"]
    assert abs(float(sm["budget_left"])) <= 0.005 * 103750.0, sm["budget_left_fraction"]


def test_dynamic_prediction_cost_finite() -> None:
    cost = prediction_cost(horizon=10_000, repeats=5)
    assert cost["horizon_samples"] > 5_000
    for key in ("dynamic_us", "linearized_us", "ratio", "dynamic_J", "dynamic_dJ", "linearized_J"):
        assert math.isfinite(cost[key]), key
    for key in ("dynamic_us", "linearized_us", "ratio", "dynamic_J", "linearized_J"):
        assert cost[key] > 0.0, key


def test_tetis_fast_budget_closes_when_the_control_law_follows_the_planned_jerk() -> None:
    # 1.5 × the 16.165 J of the v0 = 5 reference: the path in about 1.7 s. With the quadratic
    # setpoint extension the PD's answer to the per-tick sawtooth is work the model does not see
    # (measured −2.8 %); with the planned jerk the plant does what the model predicts.
    budget = 1.5 * 16.165
    left = {}
    for extrapolation in ("cubic", "quadratic"):
        sm = _dynamic(
            "tetis-joint",
            "planner.v0=50.0",
            f"budget.initial={budget}",
            "run.max_time_s=10.0",
            f'controller.setpoint_extrapolation="{extrapolation}"',
        )
        assert sm["finished"]
        left[extrapolation] = float(sm["budget_left"]) / budget
    assert abs(left["cubic"]) <= 0.005, left
    assert left["quadratic"] < -0.01, left
