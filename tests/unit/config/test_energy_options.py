"""The dynamic model's options (regeneration, copper losses) reach the planner through the config."""

from __future__ import annotations

import pytest

from controller.config import ConfigError, load_service_config
from controller.planner import Planner
from controller.service import build_motion
from sim.scenarios.config import ScenarioError, load_scenario
from sim.scenarios.runner import _planner, build_path

DYNAMIC = [
    'planner.energy_model="dynamic"',
    'planner.energy_sum="integral"',
    "planner.update=newton",
    "planner.newton_step=1",
    "planner.armijo=true",
]
COPPER = (
    "planner.energy.copper={resistance_ohm = [1.2, 1.2], torque_constant_nm_per_a = [0.03, 0.03], "
    "gear_ratio = [50.0, 50.0]}"
)


def _predicted(*sets: str) -> float:
    cfg = load_scenario("rr-planar", [*DYNAMIC, *sets])
    planner = _planner(cfg, build_path(cfg))
    assert isinstance(planner, Planner)  # the thesis timing (rr-planar's default)
    return planner.predict(60.0).J


def test_regeneration_lowers_and_copper_losses_raise_the_predicted_work() -> None:
    plain = _predicted()
    regen = _predicted("planner.energy.regeneration=true", "planner.energy.regen_efficiency=0.6")
    copper = _predicted(COPPER)
    assert regen < plain  # braking power is partly recovered instead of paid
    assert copper > plain  # R (τ / (k_t G))² on top of the mechanical work
    # η = 0 with regeneration: negative power is free, never paid; still below the |P| model
    assert _predicted("planner.energy.regeneration=true") < plain


def test_the_service_config_reaches_the_tables() -> None:
    def work(*sets: str) -> float:
        planner = build_motion(
            load_service_config(None, ["telemetry.enabled=false", 'planner.timing="thesis"', *sets])
        ).planner
        assert isinstance(planner, Planner)
        return planner.predict(40.0).J

    plain = work()
    assert work("planner.energy.regeneration=true", "planner.energy.regen_efficiency=0.5") < plain
    copper = (
        "planner.energy.copper={resistance_ohm = [1.0, 1.0, 2.0, 2.0], torque_constant_nm_per_a = "
        "[0.0242, 0.0242, 0.0187, 0.0187], gear_ratio = [100.0, 100.0, 100.0, 100.0]}"
    )
    assert work(copper) > plain


@pytest.mark.parametrize(
    ("sets", "field"),
    [
        (['planner.energy_model="linearized"', "planner.energy.regeneration=true"], "energy"),
        (["planner.energy.regen_efficiency=1.5"], "planner.energy.regen_efficiency"),
        (
            ["planner.energy.copper={resistance_ohm = [1.0], torque_constant_nm_per_a = [0.03], gear_ratio = [50.0]}"],
            "planner.energy.copper",
        ),
    ],
)
def test_bad_energy_options_are_refused_naming_the_field(sets: list[str], field: str) -> None:
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        load_service_config(None, sets)


def test_a_scenario_copper_table_of_the_wrong_size_is_refused() -> None:
    cfg = load_scenario(
        "rr-planar",
        [
            *DYNAMIC,
            COPPER.replace("[1.2, 1.2]", "[1.2]").replace("[0.03, 0.03]", "[0.03]").replace("[50.0, 50.0]", "[50.0]"),
        ],
    )
    with pytest.raises(ScenarioError, match=r"planner\.energy\.copper"):
        _planner(cfg, build_path(cfg))
