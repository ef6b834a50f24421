"""The FMU's v and setpoints agree with the Python planner stepped in the same run (same kernel)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from controller.planner import PathPlanner, StepStatus, Timing
from fmu.build import planner_for
from fmu.cosim import PlannerFmu

pytestmark = pytest.mark.fmu

RTOL = 1e-9


def _reference(p: Timing) -> list[float]:
    o = p.out
    return [o.s, o.sd, o.sdd, o.v, o.energy_tick, *o.q, *o.qd, *o.qdd]


def _fmu_values(f: PlannerFmu) -> list[float]:
    out = f.outputs()
    names = f.out_names
    keep = [i for i, n in enumerate(names) if n not in ("error", "predicted_energy")]
    return [out[i] for i in keep]


def lockstep(
    planner: Timing,
    fmu: PlannerFmu,
    budget0: float,
    drop_at_s: float | None = 0.3,
    drop_fraction: float = 0.2,
    max_ticks: int = 100_000,
) -> tuple[int, float, float]:
    """Steps both with their own model budget meters; returns (ticks, max rel error, max abs error).

    Relative error of a channel: |fmu - python| / max(|python|, 1e-9 * max |python| over the run).
    """
    budget_p = budget_f = budget0
    dropped = drop_at_s is None
    ref_rows: list[list[float]] = []
    fmu_rows: list[list[float]] = []
    ticks = 0
    while ticks < max_ticks:
        sp = planner.step(max(budget_p, 0.0))
        sf = fmu.step(max(budget_f, 0.0))
        ticks += 1
        assert sp == sf, f"tick {ticks}: status python {sp} fmu {sf}"
        ref, got = _reference(planner), _fmu_values(fmu)
        ref_rows.append(ref)
        fmu_rows.append(got)
        if sp < 0 or sp == StepStatus.FINISHED:
            break
        budget_p -= ref[4]
        budget_f -= got[4]
        if not dropped and drop_at_s is not None and ref[0] >= drop_at_s:
            budget_p *= 1.0 - drop_fraction
            budget_f *= 1.0 - drop_fraction
            dropped = True
    r, g = np.array(ref_rows), np.array(fmu_rows)
    assert np.all(np.isfinite(g))
    scale = np.maximum(np.abs(r), 1e-9 * np.max(np.abs(r), axis=0))
    scale[scale == 0.0] = 1.0
    diff = np.abs(g - r)
    return ticks, float(np.max(diff / scale)), float(np.max(diff))


@pytest.mark.parametrize(
    ("v0", "start", "overrides"),
    [
        pytest.param(10.0, {}, {}, id="fixed-gain-v0-10"),
        pytest.param(200.0, {}, {}, id="fixed-gain-v0-200"),
        pytest.param(
            200.0,
            {"update_rule": 1, "mu": 1.0, "armijo": True},
            {"update": "newton", "mu": 1.0, "armijo": True},
            id="newton-armijo-v0-200",
        ),
    ],
)
def test_rr_planar_agrees_with_python(
    rr_fmu: Path, v0: float, start: dict[str, float | int | bool], overrides: dict[str, object]
) -> None:
    planner = planner_for("rr-planar", v0=v0, **overrides)  # type: ignore[arg-type]
    with PlannerFmu(rr_fmu, start_values={"v0": v0, **start}) as fmu:
        assert fmu.get("v") == planner.v
        ticks, rel, _ = lockstep(planner, fmu, 2e5)
        assert fmu.get("finished") is True
    assert ticks > 9000  # the whole run (thesis: ~95 s at 10 ms)
    assert rel <= RTOL, f"max relative error {rel:.3g}"
    assert planner.finished


def test_integral_sum_agrees(rr_fmu: Path) -> None:
    planner = planner_for("rr-planar", v0=50.0, energy_sum="integral", update="newton", mu=1.0)
    with PlannerFmu(rr_fmu, start_values={"v0": 50.0, "energy_sum": 1, "update_rule": 1, "mu": 1.0}) as fmu:
        ticks, rel, _ = lockstep(planner, fmu, 2e5 * 0.01 * 0.2, max_ticks=20_000)
    assert ticks > 1000  # the whole run
    assert rel <= RTOL


def test_one_joint_agrees(one_joint_fmu: Path) -> None:
    planner = planner_for("one-joint")
    with PlannerFmu(one_joint_fmu) as fmu:
        assert fmu.dt == pytest.approx(1e-3)
        ticks, rel, _ = lockstep(planner, fmu, 1.3e5, drop_at_s=None, max_ticks=5000)
    assert ticks == 5000
    assert rel <= RTOL


def test_tetis_kinematic_scenario_agrees(tmp_path: Path) -> None:
    from fmu.build import build_fmu, from_scenario_file

    planner, meter, _ = from_scenario_file("tetis-kinematic")
    fmu_path = build_fmu(planner, tmp_path / "tetis.fmu", budget0=meter.budget0)
    reference, _, _ = from_scenario_file("tetis-kinematic")
    with PlannerFmu(fmu_path) as fmu:
        ticks, rel, _ = lockstep(
            reference, fmu, meter.budget0, drop_at_s=meter.drop_at_s, drop_fraction=meter.drop_fraction
        )
    assert reference.finished
    assert ticks > 100
    assert rel <= RTOL


def _dynamic_tetis_planner() -> PathPlanner:
    """tetis-friction with the full-dynamics model: payload and smoothed Coulomb friction tabulated
    (resources dyn.f64 and coulomb.f64), newton, integral sum."""
    from sim.scenarios.config import load_scenario
    from sim.scenarios.runner import _planner, build_path

    cfg = load_scenario(
        "tetis-friction",
        [
            'planner.energy_model="dynamic"',
            'planner.energy_sum="integral"',
            'planner.update="newton"',
            "planner.newton_step=1.0",
            "planner.v0=20.0",
            "energy_tables_payload=true",
            "energy_tables_friction=true",
        ],
    )
    return _planner(cfg, build_path(cfg))


def test_dynamic_model_with_smoothed_friction_agrees(tmp_path: Path) -> None:
    from fmu.build import build_fmu

    planner = _dynamic_tetis_planner()
    tables = planner.kernel_block().tables
    assert tables["dyn"] is not None
    assert tables["coulomb"] is not None
    fmu_path = build_fmu(planner, tmp_path / "tetis_dynamic.fmu", model_name="TetisDynamic", budget0=17.0)
    reference = _dynamic_tetis_planner()
    with PlannerFmu(fmu_path) as fmu:
        ticks, rel, _ = lockstep(reference, fmu, 17.0, drop_at_s=0.4, drop_fraction=0.05, max_ticks=3000)
    assert ticks > 100
    assert rel <= RTOL
