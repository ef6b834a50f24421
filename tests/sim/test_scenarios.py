"""Closed-loop scenarios: thesis reproduction (fast subset), budget closure, CLI outputs, --set."""

from __future__ import annotations

from pathlib import Path

import pytest

from controller.trace import TraceSchema
from sim.scenarios.config import ScenarioError, builtin_scenarios, load_scenario
from sim.scenarios.runner import main, run_scenario
from tests.support.outputs import run_summary


def test_builtin_scenarios_load_with_variants() -> None:
    names = builtin_scenarios()
    for n in (
        "one-joint",
        "rr-planar",
        "tetis-joint",
        "tetis-friction",
        "tetis-kinematic",
        "tetis-circle",
        "tetis-star",
    ):
        assert n in names
        load_scenario(n)
    assert load_scenario("rr-planar", variant="v0-10").planner.v0 == 10.0
    assert load_scenario("tetis-joint", ["variant=budget-3200"]).budget.initial == 3200.0


def test_set_overrides_typed_and_validated() -> None:
    cfg = load_scenario(
        "rr-planar",
        [
            "planner.v0=10",
            "planner.update=newton",
            "planner.newton_step=1",
            "budget.disturbances=[{at_s = 0.5, drop_fraction = 0.1}]",
        ],
    )
    assert cfg.planner.v0 == 10.0
    assert cfg.planner.update == "newton"
    assert cfg.budget.disturbances[0].at_s == 0.5
    with pytest.raises(ScenarioError, match=r"planner\.v0"):
        load_scenario("rr-planar", ["planner.v0=fast"])
    with pytest.raises(ScenarioError, match=r"planner\.update"):
        load_scenario("rr-planar", ["planner.update=bisection"])
    with pytest.raises(ScenarioError, match=r"planner\.nonsense"):
        load_scenario("rr-planar", ["planner.nonsense=1"])
    with pytest.raises(ScenarioError, match=r"budget\.initial"):
        load_scenario("rr-planar", ["budget.initial=nan"])
    with pytest.raises(ScenarioError, match="unknown scenario"):
        load_scenario("no-such-scenario")
    with pytest.raises(ScenarioError, match="variant"):
        load_scenario("rr-planar", variant="nope")


@pytest.mark.parametrize("v0", [10.0, 200.0])
def test_rr_planar_reproduces_thesis_v(v0: float) -> None:
    res = run_scenario(load_scenario("rr-planar", [f"planner.v0={v0}"]))
    sm = res.summary
    assert sm["finished"]
    before, after = sm["v_plateaus"]
    assert before == pytest.approx(42.48, rel=0.01)
    assert after == pytest.approx(33.8, rel=0.01)
    assert abs(sm["budget_left"]) <= 0.01 * sm["budget_initial"]


@pytest.mark.parametrize(
    ("scenario", "sets"),
    [
        ("tetis-joint", ["planner.update=newton", "planner.newton_step=1", "planner.armijo=true"]),
        ("tetis-circle", ["budget.meter=model", "budget.calibrate=false"]),
    ],
)
def test_budget_used_within_one_percent(scenario: str, sets: list[str]) -> None:
    sm = run_scenario(load_scenario(scenario, sets)).summary
    assert sm["finished"]
    assert abs(sm["budget_left"]) <= 0.01 * sm["budget_initial"]


def test_cli_writes_trace_summary_and_plots(tmp_path: Path) -> None:
    out = tmp_path / "rr"
    rc = main(["rr-planar", "--set", "run.max_s=0.02", "--out", str(out), "--plot", "--quiet"])
    assert rc == 0
    header = (out / "trace.csv").read_text().splitlines()[0].split(",")
    # the one trace schema, the service's columns first: rr-planar has 2 joints and a 2-entry task map
    assert header == TraceSchema(joints=2, task=2).columns
    assert header[: len(TraceSchema(joints=2).columns)] == TraceSchema(joints=2).columns
    sm = run_summary(out / "summary.json")  # the one schema of every run record
    assert sm["kind"] == "sim"
    for key in (
        "duration_s",
        "budget_initial",
        "budget_left",
        "energy_used",
        "v_final",
        "predictions",
        "max_tracking_error",
        "mechanical_work_j",
    ):
        assert key in sm
    assert sm["mechanical_work_j"] > 0
    for png in ("budget_v.png", "joints.png", "task_path.png"):
        assert (out / png).stat().st_size > 1000


def test_cli_bad_override_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["rr-planar", "--set", "planner.v0=-1", "--out", str(tmp_path), "--quiet"]) == 2
    assert "planner.v0" in capsys.readouterr().err
    assert main(["nope", "--out", str(tmp_path), "--quiet"]) == 2


def test_kinematic_plant_short_run() -> None:
    sm = run_scenario(load_scenario("tetis-kinematic", ["run.max_s=0.2"])).summary
    assert sm["ticks"] > 0
    assert sm["max_tracking_error_settled"] < 60.0


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["tetis-star", "tetis-friction"])
def test_slow_scenarios_use_the_budget(scenario: str) -> None:
    sm = run_scenario(
        load_scenario(scenario, ["planner.update=newton", "planner.newton_step=1", "planner.armijo=true"])
    ).summary
    assert abs(sm["budget_left"]) <= 0.01 * sm["budget_initial"]
