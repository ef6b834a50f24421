"""The planner FMU as an FMI 2.0 slave: validation, model description, bad input, FMI errors."""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from fmu.build import meter_for, planner_for
from fmu.cosim import PlannerFmu, run_cosim
from sim.thesis import rr_planar_planner

pytestmark = pytest.mark.fmu


def test_validate_reports_no_problem(rr_fmu: Path, one_joint_fmu: Path) -> None:
    assert validate_fmu(str(rr_fmu)) == []
    assert validate_fmu(str(one_joint_fmu)) == []


def test_contents_and_model_description(rr_fmu: Path) -> None:
    with zipfile.ZipFile(rr_fmu) as zf:
        names = set(zf.namelist())
        md = ET.fromstring(zf.read("modelDescription.xml"))
    assert {
        "sources/kernel.c",
        "sources/kernel.h",
        "sources/kernel_abi.h",
        "sources/ebp_params_keys.h",
        "sources/fmi2_common.c",
        "sources/fmu_model.h",
        "sources/fmu_variables.h",
        "sources/planner_model.c",
        "binaries/linux64/RRPlanar.so",
        "resources/params.txt",
        "resources/path.f64",
        "resources/phi.f64",
        "resources/gamma.f64",
    } <= names
    assert not any(n.endswith("fmi2Functions.h") for n in names)
    cs = md.find("CoSimulation")
    assert cs is not None
    assert cs.get("canHandleVariableCommunicationStepSize") == "false"
    exp = md.find("DefaultExperiment")
    assert exp is not None
    assert float(exp.get("stepSize", "nan")) == 0.01
    by_name = {sv.get("name"): sv for sv in md.iter("ScalarVariable")}
    for name in ("budget", "v_override", "v_reset"):
        assert by_name[name].get("causality") == "input"
    for name in (
        "s",
        "sd",
        "sdd",
        "v",
        "error",
        "predicted_energy",
        "energy_tick",
        "status",
        "flags",
        "q_d[1]",
        "q_d[2]",
        "qd_d[1]",
        "qd_d[2]",
        "qdd_d[1]",
        "qdd_d[2]",
    ):
        assert by_name[name].get("causality") == "output", name
        assert by_name[name].get("variability") == "discrete", name
    for name in ("mu", "update_rule", "energy_sum", "armijo", "v_min", "v_max", "predict_every", "v0"):
        assert by_name[name].get("causality") == "parameter", name
    assert by_name["v0"].get("variability") == "fixed"
    assert by_name["mu"].get("variability") == "tunable"
    real = by_name["qd_d[1]"].find("Real")
    assert real is not None
    assert real.get("unit") == "rad/s"
    assert all(sv.get("description") for sv in by_name.values())


@pytest.mark.parametrize("bad", [math.nan, -1.0, math.inf, -math.inf])
def test_bad_budget_gives_error_status_and_finite_outputs(rr_fmu: Path, bad: float) -> None:
    logs: list[tuple[int, str, str]] = []
    with PlannerFmu(rr_fmu, start_values={"v0": 10.0}, log=lambda *a: logs.append(a)) as fmu:
        for _ in range(20):
            assert fmu.step(2e5) >= 0
        q_before = fmu.outputs()[fmu.out_names.index("q_d[1]")]
        for _ in range(3):
            assert fmu.step(bad) == -1
            out = fmu.outputs()
            assert all(math.isfinite(x) for x in out)
            assert out[fmu.out_names.index("sd")] == 0.0  # safe setpoint: at rest
            assert out[fmu.out_names.index("qd_d[1]")] == 0.0
            assert out[fmu.out_names.index("q_d[1]")] == q_before  # last good position held
        assert fmu.step(2e5) >= 0  # recovers with a good budget
    assert any("status -1" in msg for _, _, msg in logs)


def test_bad_budget_at_first_step(rr_fmu: Path) -> None:
    with PlannerFmu(rr_fmu) as fmu:
        assert fmu.step(math.nan) == -1
        assert all(math.isfinite(x) for x in fmu.outputs())


@pytest.mark.parametrize("h", [0.015, 0.005, 0.0, -0.01, math.nan])
def test_a_step_that_is_not_whole_ticks_is_rejected_with_a_message(rr_fmu: Path, h: float) -> None:
    logs: list[tuple[int, str, str]] = []
    with PlannerFmu(rr_fmu, log=lambda *a: logs.append(a)) as fmu:
        with pytest.raises(FMICallException):
            fmu.raw.doStep(currentCommunicationPoint=0.0, communicationStepSize=h)
        assert any("not a whole number of control ticks of dt = 0.01" in msg for _, _, msg in logs), logs
        assert fmu.step(2e5) == 1  # a step of exactly dt still works


def test_a_step_of_n_ticks_equals_n_steps_of_one_tick(rr_fmu: Path) -> None:
    """doStep(h = n dt) runs n ticks on the same inputs: the outputs of n single steps, energy_step
    their energy_tick summed (FMPy's time grid: h = t_next - t, a few ulps off n dt)."""
    names = ("s", "sd", "v", "error", "q_d[1]", "qd_d[2]", "tick")
    with PlannerFmu(rr_fmu) as one, PlannerFmu(rr_fmu) as many:
        t = 0.0
        for n in (1, 7, 32, 3):
            energy = 0.0
            for _ in range(n):
                one.step(2e5)
                energy += one.get("energy_tick")
            h = round(t + n * 0.01, 10) - t
            many.raw.doStep(currentCommunicationPoint=t, communicationStepSize=h)
            t += h
            assert [many.get(k) for k in names] == [one.get(k) for k in names]
            assert many.get("energy_step") == pytest.approx(energy, rel=1e-12)
            assert many.get("energy_tick") == one.get("energy_tick")


def test_default_experiment_runs_the_whole_path(rr_fmu: Path) -> None:
    """`fmpy simulate planner.fmu` with no options: the stop time of the default experiment is the
    path end (budget held at its start value) plus a few ticks, on FMPy's output grid."""
    from fmpy import simulate_fmu

    from fmu.build import HOLD_TICKS, default_experiment

    with zipfile.ZipFile(rr_fmu) as zf:
        exp = ET.fromstring(zf.read("modelDescription.xml")).find("DefaultExperiment")
    assert exp is not None
    stop = float(exp.get("stopTime", "nan"))
    twin = default_experiment(planner_for("rr-planar"), meter_for("rr-planar").budget0)
    assert twin.path_ticks is not None
    assert stop == twin.stop_time
    assert twin.path_ticks * 0.01 < stop <= (twin.path_ticks + HOLD_TICKS) * 0.01 + 1000 * 0.01
    result = simulate_fmu(str(rr_fmu), output=["s", "finished", "tick"])
    assert result["time"][-1] == pytest.approx(stop)
    assert result["s"][-1] == 1.0
    assert bool(result["finished"][-1])
    assert result["tick"][-1] == round(stop / 0.01)


def test_inconsistent_tunable_parameters_are_refused(rr_fmu: Path) -> None:
    with PlannerFmu(rr_fmu) as fmu:
        fmu.step(2e5)
        with pytest.raises(FMICallException):
            fmu.set("mu", -1.0)
        assert fmu.get("mu") == 1e-5
        with pytest.raises(FMICallException):
            fmu.set("update_rule", 7)
        with pytest.raises(FMICallException):
            fmu.set("v0", 3.0)  # fixed: only before initialization
        fmu.set("mu", 2e-5)  # a valid change is taken
        assert fmu.get("mu") == 2e-5
        assert fmu.step(2e5) >= 0


def test_bad_start_values_fail_initialization(rr_fmu: Path) -> None:
    with pytest.raises(FMICallException):
        PlannerFmu(rr_fmu, start_values={"v_min": 10.0, "v_max": 5.0})


def test_v_reset_restarts_v_from_the_override(rr_fmu: Path) -> None:
    planner = planner_for("rr-planar", v0=10.0)
    with PlannerFmu(rr_fmu, start_values={"v0": 10.0}) as fmu:
        for _ in range(50):
            planner.step(2e5)
            fmu.step(2e5)
        planner._state.v = 60.0  # what v_reset does, on the Python side
        fmu.set("v_override", 60.0)
        fmu.set("v_reset", True)
        planner.step(2e5)
        fmu.step(2e5)
        fmu.set("v_reset", False)
        for _ in range(50):
            planner.step(2e5)
            fmu.step(2e5)
        assert fmu.get("v") == planner.v
        assert fmu.get("q_d[1]") == float(planner.out.q[0])


def test_cosim_reproduces_the_thesis_planner_run(rr_fmu: Path, tmp_path: Path) -> None:
    summary = run_cosim(rr_fmu, meter_for("rr-planar"), out_dir=tmp_path, start_values={"v0": 10.0})
    ref = rr_planar_planner(10.0)
    assert summary.finished
    assert summary.v_before_drop == ref.v_before_drop
    assert summary.v_final == ref.v_after_drop
    assert summary.budget_left == ref.budget_left
    assert summary.ticks == len(ref.t)
    assert summary.status == "FINISHED"
    assert summary.duration_s == pytest.approx(ref.duration_s)  # both stamp tick k at t_{k+1}
    data = json.loads((tmp_path / "summary.json").read_text())
    assert data["finished"] is True
    lines = (tmp_path / "trace.csv").read_text().splitlines()
    assert lines[0].startswith("t,s,sd,sdd,v,")
    assert len(lines) == len(ref.t) + 1


def test_c_host_runs_the_fmu_without_python() -> None:
    from tools.fmu_bench import c_host

    result = c_host(10.0)
    ref = rr_planar_planner(10.0)
    assert result["status"] == 2
    assert result["v_final"] == ref.v_after_drop
    assert result["budget_left"] == pytest.approx(ref.budget_left, abs=1e-12)


def test_reset_returns_to_the_instantiated_state(rr_fmu: Path) -> None:
    with PlannerFmu(rr_fmu, start_values={"v0": 10.0}) as fmu:
        first = [fmu.step(2e5) for _ in range(30)]
        out_first = fmu.outputs()
        slave = fmu.raw
        slave.reset()
        assert fmu.get("v0") == 200.0  # the exported start value again
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        fmu.set("v0", 10.0)
        slave.exitInitializationMode()
        fmu.t, fmu.ticks = 0.0, 0
        again = [fmu.step(2e5) for _ in range(30)]
        assert again == first
        assert fmu.outputs() == out_first
