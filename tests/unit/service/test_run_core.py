"""The run core's pure parts: the loop clock, the velocity law, the budget change every writer
shares, the one summary schema (its generated file, its unit convention)."""

from __future__ import annotations

import asyncio
import json
import math

import numpy as np
import pytest

from controller.config import load_service_config
from controller.daemon.moves import Setpoint
from controller.service.budget import CurrentsBudget, ModelBudget, budget_unit
from controller.service.clock import LoopClock, VirtualClock
from controller.service.laws import VelocityLaw
from controller.service.summary import SCHEMA_FILE, complete, schema_text, validate
from tests.support.alloc import traced_bytes


class FakeTime:
    def __init__(self) -> None:
        self.now = 100.0
        self.slept: list[float] = []

    def __call__(self) -> float:
        return self.now

    async def sleep(self, s: float) -> None:
        self.slept.append(s)
        self.now += s


def test_the_clock_keeps_absolute_deadlines_counts_overruns_and_skips_ahead() -> None:
    fake = FakeTime()
    clock = LoopClock(0.01, now=fake)
    clock.restart()
    asyncio.run(clock.wait(fake.sleep))  # tick 0 is due at once
    assert fake.slept == []
    clock.advance()
    fake.now += 0.003  # the tick's work
    asyncio.run(clock.wait(fake.sleep))  # sleeps to t0 + 1·Δt, not 3 ms + Δt: no drift
    assert fake.slept == [pytest.approx(0.007)]
    assert clock.t == pytest.approx(0.01)
    clock.advance()
    fake.now += 0.035  # stalled: ticks 2 and 3 missed entirely
    asyncio.run(clock.wait(fake.sleep))
    assert clock.overruns == 2
    assert clock.k == 4  # skipped ahead to the period it woke in, no burst of catch-up ticks
    assert clock.late_s[-1] == pytest.approx(0.005)
    assert len(clock.late_s) == 3


def test_the_virtual_clock_sums_its_ticks_as_the_thesis_simulations_step() -> None:
    clock = VirtualClock(0.01)
    for _ in range(10):
        clock.advance()
    t = 0.0
    for _ in range(10):
        t += 0.01
    assert clock.t == t  # bit for bit: a disturbance at t fires on the tick it always fired on
    assert clock.t != 10 * 0.01


def test_the_velocity_law_is_the_feed_forward_plus_the_position_error_clamped_without_allocating() -> None:
    law = VelocityLaw(2.0, 1.0, 3)
    sp = Setpoint(np.array([0.5, 0.0, -3.0]), np.array([0.1, -0.2, 0.0]), np.zeros(3))
    q = np.array([0.4, 0.0, 0.0])
    out = np.zeros(3)
    law.command(sp, q, np.zeros(3), out)
    assert out.tolist() == pytest.approx([0.1 + 2.0 * 0.1, -0.2, -1.0])  # the last one clamped
    _, one_temporary = traced_bytes(lambda: np.negative(q))
    grown, peak = traced_bytes(lambda: law.command(sp, q, q, out))
    assert grown == 0
    assert peak < one_temporary


@pytest.mark.parametrize("source", ["model", "currents"])
def test_a_budget_change_sets_what_is_left_and_the_path_s_budget_follows(source: str) -> None:
    cfg = load_service_config(None, [f'budget.source="{source}"', "budget.initial=2.0"])
    budget = ModelBudget(cfg.budget) if source == "model" else CurrentsBudget(cfg.budget)
    if isinstance(budget, ModelBudget):
        budget.on_planned(0.3 / budget.measured_per_model)  # 0.3 of the source's unit used
    else:
        budget.measured_used = 0.3
    assert budget.remaining(0.0) == pytest.approx(1.7)
    budget.set_left(1.0)
    assert budget.remaining(0.0) == pytest.approx(1.0)
    assert budget.initial == pytest.approx(1.3)  # used so far + what is left


def test_the_reservoir_s_budget_cannot_be_changed() -> None:
    from controller.service.budget import ReservoirBudget

    cfg = load_service_config(None, ['budget.source="reservoir"', "budget.initial=10"])
    with pytest.raises(ValueError, match="reservoir"):
        ReservoirBudget(cfg.budget).set_left(5.0)


def test_the_budget_s_unit_is_the_source_s() -> None:
    assert budget_unit("currents", 0.51, "J") == "A·rad"
    assert budget_unit("reservoir", 1.0, "planner unit") == "J"
    assert budget_unit("model", 1.0, "J") == "J"
    assert budget_unit("model", 0.5, "J") == "J × budget.measured_per_model"


def test_the_summary_schema_file_is_generated_from_the_models() -> None:
    assert SCHEMA_FILE.read_text(encoding="utf-8") == schema_text(), "python -m tools.summary_schema --write"
    schema = json.loads(schema_text())
    kinds = {d["properties"]["kind"]["const"] for d in schema["$defs"].values() if "kind" in d.get("properties", {})}
    assert kinds == {"run", "daemon", "sim"}  # ebplan run, the daemon, ebplan sim: one schema


def test_a_record_that_does_not_fit_the_schema_is_refused_naming_the_field() -> None:
    with pytest.raises(ValueError, match="budget_unit"):
        validate({"kind": "sim", "completed": True})
    # non-finite figures become null, each with its reason
    out = complete({"ticks": 3, "budget_left": math.nan, "optimal": None, "lateness_p50_ms": math.inf})
    assert out["budget_left"] is None
    assert out["null_reasons"] == {
        "budget_left": "the path end was not reached",
        "lateness_p50_ms": "simulated time: no deadlines",
    }


def test_the_daemon_s_budget_command_and_a_scenario_s_disturbance_are_one_operation_on_the_core() -> None:
    """Both go through RunCore.change_budget: from now on the path has this much left. The
    service's source counts it into the path's budget (used + left); the scenario's meter keeps
    its J̃_B (the dropped energy is lost outside the meter), so its fractions stay of J̃_B."""
    from controller.robot import builtin
    from controller.service import ControllerService, Epos2Drives
    from sim.scenarios.config import load_scenario
    from sim.scenarios.runner import _closed_loop, _planner, build_path

    service = ControllerService(
        load_service_config(None, ["telemetry.enabled=false", "sim.enabled=false", 'budget.source="model"']),
        Epos2Drives(),
    )
    change = service.core.change_budget(1.0, 0.5, 0.0, "budget command (op)")
    assert (change.left_before, change.left_after, change.budget_after) == (service.cfg.budget.initial, 1.0, 1.0)
    assert service.budget.remaining(0.0) == 1.0

    cfg = load_scenario("rr-planar", ["run.max_s=0.01"])
    core, _ = _closed_loop(cfg, _planner(cfg, build_path(cfg), cfg.budget.initial), builtin("rr-planar"), 1.0)
    change = core.change_budget(0.8 * cfg.budget.initial, 0.1, 0.1, "disturbance")
    assert change.budget_after == cfg.budget.initial
    assert core.budget.remaining(0.0) == 0.8 * cfg.budget.initial
    assert [c.why for c in core.budget_changes] == ["disturbance"]
