"""The FMU carries the optimal timing (``planner.timing = "optimal"``): the same C code as the
Python :class:`OptimalPlanner` (``ebt_step``), so setpoints, energy and status agree tick by tick."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from controller.planner import OptimalPlanner, StepStatus
from fmu.build import build_fmu, from_scenario_file
from fmu.cosim import PlannerFmu

pytestmark = pytest.mark.fmu

RTOL = 1e-9


def _values(p: OptimalPlanner) -> list[float]:
    o = p.out
    return [o.s, o.sd, o.sdd, o.v, o.energy_tick, *o.q, *o.qd, *o.qdd]


def _fmu_values(f: PlannerFmu) -> list[float]:
    out = f.outputs()
    keep = [i for i, n in enumerate(f.out_names) if n not in ("error", "predicted_energy")]
    return [out[i] for i in keep]


@pytest.fixture(scope="module")
def tetis_optimal(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, float]:
    planner, meter, _ = from_scenario_file("tetis-joint", "optimal")
    assert isinstance(planner, OptimalPlanner)
    out = tmp_path_factory.mktemp("fmu") / "tetis_optimal.fmu"
    return build_fmu(planner, out, model_name="TetisOptimal", budget0=meter.budget0), meter.budget0


def test_the_optimal_fmu_agrees_with_python_bit_for_bit(tetis_optimal: tuple[Path, float]) -> None:
    path, budget0 = tetis_optimal
    planner, _, _ = from_scenario_file("tetis-joint", "optimal")
    assert isinstance(planner, OptimalPlanner)
    with PlannerFmu(path) as fmu:
        bp = bf = budget0
        rows_p, rows_f = [], []
        dropped = False
        for _ in range(1000):
            sp, sf = planner.step(max(bp, 0.0)), fmu.step(max(bf, 0.0))
            assert sp == sf
            rows_p.append(_values(planner))
            rows_f.append(_fmu_values(fmu))
            if sp < 0 or sp == StepStatus.FINISHED:
                break
            bp -= rows_p[-1][4]
            bf -= rows_f[-1][4]
            if not dropped and rows_p[-1][0] >= 0.5:  # a 30 % budget drop mid-path: the anytime re-plan
                bp *= 0.7
                bf *= 0.7
                dropped = True
        assert sp == StepStatus.FINISHED
        r, g = np.array(rows_p), np.array(rows_f)
        assert r.shape == g.shape
        scale = np.maximum(np.abs(r), 1e-9 * np.max(np.abs(r), axis=0))
        scale[scale == 0.0] = 1.0
        assert float(np.max(np.abs(g - r) / scale)) <= RTOL
        assert np.array_equal(r, g)  # the same code on the same inputs: identical


def test_a_budget_below_the_least_energy_is_an_fmi_error_under_refuse(
    tetis_optimal: tuple[Path, float], tmp_path: Path
) -> None:
    planner, _, _ = from_scenario_file("tetis-joint", "optimal", ('planner.short_budget="refuse"',))
    out = build_fmu(planner, tmp_path / "refuse.fmu", model_name="TetisRefuse", budget0=17.4)
    messages: list[str] = []
    with pytest.raises(Exception, match=r"fmi2ExitInitializationMode|Error"):
        PlannerFmu(out, start_values={"budget": 5.0}, log=lambda status, cat, msg: messages.append(msg))
    assert any("below the least energy" in m for m in messages), messages
