"""One gain per update rule: ``planner.mu`` (fixed-gain), ``planner.newton_step`` (newton)."""

from __future__ import annotations

import pytest

from sim.scenarios.config import ScenarioError, load_scenario


def test_newton_takes_newton_step_not_a_fixed_gain_mu() -> None:
    with pytest.raises(
        ScenarioError,
        match=r"mu: is the gain of update = \"fixed-gain\"; update = \"newton\" "
        r"takes planner.newton_step",
    ):
        load_scenario("rr-planar", ["planner.update=newton"])
    cfg = load_scenario("rr-planar", ["planner.update=newton", "planner.newton_step=1.0"])
    assert cfg.planner.to_params().mu == 1.0
    assert load_scenario("rr-planar", variant="newton").planner.to_params().mu == 1.0


def test_fixed_gain_takes_mu_and_newton_defaults_to_a_full_step() -> None:
    assert load_scenario("rr-planar").planner.to_params().mu == 1e-5
    cfg = load_scenario("one-joint")
    assert cfg.planner.update == "newton"
    assert cfg.planner.to_params().mu == 1.0
    with pytest.raises(ScenarioError, match="mu: required"):
        load_scenario("one-joint", ['planner.update="fixed-gain"'])


def test_the_optimal_timing_needs_no_v0_nor_gain() -> None:
    cfg = load_scenario("tetis-joint", variant="optimal")
    assert cfg.planner.timing == "optimal"
    assert cfg.planner.short_budget == "finish"
    assert cfg.planner.optimal.nodes == 1000
