"""PNG figures of a scenario run (``ebplan sim --plot``): the one figures module,
:mod:`controller.views.figures`, on the run's trace columns, with the scenario's units and its
budget drops marked where the scenario puts them (``budget.disturbances``)."""

from __future__ import annotations

from pathlib import Path as FsPath
from typing import TYPE_CHECKING

from controller.extras import require
from controller.views.figures import RunData, budget_drops, plot

require("matplotlib", "ebplan sim --plot")  # this module exists for the plot extra: say so at once

if TYPE_CHECKING:
    from sim.scenarios.runner import Result


def run_data(result: Result) -> RunData:
    """The run as the figures read it: trace columns, units, disturbances."""
    sm = result.summary
    run = RunData(
        dict(result.trace),
        title=str(result.config.name),
        energy_unit=str(sm.get("planner_unit", "")),  # the trace's budget column
        task_units=[str(u) for u in sm.get("task_units", [])],
    )
    run.disturbances = budget_drops(run)
    return run


def plot_result(result: Result, out_dir: FsPath) -> list[FsPath]:
    """Writes ``budget_v.png``, ``joints.png`` and (with task columns) ``task_path.png``."""
    return plot(run_data(result), out_dir)
