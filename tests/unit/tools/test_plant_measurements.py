"""The issue-21 measurement tools on short runs: the executed-torque probe hands ``ebplan sim``'s
plant the scenario's limit and records every tick; the identification harness finds Tetis's 200 g."""

from __future__ import annotations

import numpy as np
import pytest

from tools.executed_torque import recording_plants, table
from tools.identify_payload import identify


def test_the_probe_saturates_the_plant_and_records_every_tick() -> None:
    from sim.scenarios.config import load_scenario
    from sim.scenarios.runner import run_scenario, scenario_limits

    cfg = load_scenario("tetis-joint", ["run.max_time_s=0.1"], variant="optimal")
    limit = scenario_limits(cfg).torque
    with recording_plants(limit) as rec:
        sm = run_scenario(cfg).summary
    assert rec.saturating
    assert len(rec.applied) == sm["ticks"]
    applied, commanded = np.abs(np.array(rec.applied)), np.abs(np.array(rec.commanded))
    assert np.all(applied <= limit)
    assert np.any(commanded > limit)  # the PD asks for more than joint 3 has at the start


def test_the_table_says_when_a_run_was_refused() -> None:
    from tools.executed_torque import Row

    nan = [float("nan")] * 2
    row = Row(
        "rr-planar", 1.5, 3.0, True, [1.0, 1.0], nan, nan, nan, nan, float("nan"), float("nan"), "refused: x", None
    )
    assert "| refused: x |" in table([row])


def test_the_harness_identifies_the_tetis_payload() -> None:
    track = identify("tetis-joint", "optimal", ("budget.initial=13.9144", "run.max_time_s=0.3"))
    est = track.reports[-1].estimate
    assert est is not None
    assert est.mass_kg == pytest.approx(0.2, rel=1e-2)
    assert track.table_errors["identified"] < 0.1 * track.table_errors["nominal"]
