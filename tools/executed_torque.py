"""Issue 21: the torque the simulated actuators execute, per ``optimal`` scenario and budget.

``python -m tools.executed_torque [--jobs N] [--json FILE] [--scenario NAME ...]`` prints a markdown
table: for each optimal-variant scenario with a torque limit (rr-planar with the issue's
[2500, 900] N·m, as it documents none; tetis-joint and tetis-friction with Tetis's built-in
[11, 11, 4.8, 4.8] N·m), its unmodelled payload (and friction), the plant-work meter, the shipped
defaults otherwise (the budget drop of rr-planar included) and three budgets (the scenario's, ×0.8
and ×1.5): per joint the peak applied |τ| over its limit, the ticks at or over the limit and the
ticks whose *commanded* torque is over it; the max tracking error, the budget left and the time to
rest.

Runnable on any commit: the plant of ``ebplan sim`` (:class:`sim.plants.JointPlant`) is wrapped to
record each tick's :class:`~sim.plants.TickResult`; where the plant saturates (it takes
``torque_limit_nm``) the scenario's torque limit is handed to it, which the runner does not do yet
(``sim/scenarios/runner.py`` is being rewritten; the lead wires the argument there). Before that
the commanded torque *is* the applied one (``TickResult.command``). Torques are the samples at the
tick starts (the held torque of a ZOH tick; the continuous law's value as the tick begins).
"""

from __future__ import annotations

import argparse
import inspect
import json
import math
import sys
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from typing import Any
from unittest import mock

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]

__all__ = ["CASES", "Row", "main", "recording_plants", "run_case"]

#: the scenario and what it needs beside its optimal variant
CASES: dict[str, tuple[str, ...]] = {
    "rr-planar": ("limits.joint_torque_nm=[2500.0, 900.0]",),  # issue 21's limits; rr-planar documents none
    "tetis-joint": (),
    "tetis-friction": (),
}
BUDGET_FACTORS = (1.0, 0.8, 1.5)
PLANT_WORK = ('budget.meter="plant-work"', "budget.measured_per_model=1.0", "budget.calibrate=false")


@dataclass
class Row:
    """One run of the table."""

    scenario: str
    factor: float
    budget_j: float
    saturating: bool  #: the plant saturated at the limit (False: the commit's plant cannot)
    limit_nm: list[float]
    peak_ratio: list[float]  #: max |τ applied| / limit per joint
    at_limit_pct: list[float]  #: ticks with |τ applied| ≥ limit (within 1e-9), per joint
    commanded_over_pct: list[float]  #: ticks with |τ commanded| > limit, per joint
    peak_commanded_ratio: list[float]
    max_error_deg: float
    budget_left_pct: float
    status: str
    time_to_rest_s: float | None


@dataclass
class Recorder:
    """The tick-start torques of every tick of one run (rows: ticks)."""

    saturating: bool  #: the plant saturates at the limit (False: this commit's plant cannot)
    applied: list[F64]
    commanded: list[F64]


#: called after every tick with the plant, its state at the tick's start (q, q̇) and the TickResult
OnTick = Callable[[Any, F64, F64, Any], None]


@contextmanager
def recording_plants(limit: F64 | None, on_tick: OnTick | None = None) -> Iterator[Recorder]:
    """While open, ``ebplan sim``'s joint plants record every tick (and call ``on_tick``), and
    saturate at ``limit`` [N·m] where the plant can (its ``torque_limit_nm``; a limit the runner
    passes itself wins)."""
    from sim.plants import JointPlant, TickResult
    from sim.scenarios import runner

    takes_limit = "torque_limit_nm" in inspect.signature(JointPlant.__init__).parameters
    rec = Recorder(takes_limit and limit is not None, [], [])

    class RecordingJointPlant(JointPlant):
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            if takes_limit and limit is not None:
                kwargs.setdefault("torque_limit_nm", limit)
            super().__init__(*args, **kwargs)

        def advance(self, tau: F64, dt: float) -> TickResult:
            q0, qd0 = self.q, self.qd
            return self._record(q0, qd0, super().advance(tau, dt))

        def advance_continuous(self, *args: Any, **kwargs: Any) -> TickResult:
            q0, qd0 = self.q, self.qd
            return self._record(q0, qd0, super().advance_continuous(*args, **kwargs))

        def _record(self, q0: F64, qd0: F64, tick: TickResult) -> TickResult:
            applied = getattr(tick, "torque_applied", tick.command)
            rec.applied.append(np.array(applied, dtype=float))
            rec.commanded.append(np.array(getattr(tick, "torque_commanded", applied), dtype=float))
            if on_tick is not None:
                on_tick(self, q0, qd0, tick)
            return tick

    with mock.patch.object(runner, "JointPlant", RecordingJointPlant):
        yield rec


def _pct(mask: npt.NDArray[np.bool_]) -> list[float]:
    return [float(100.0 * x) for x in np.mean(mask, axis=0)]


def run_case(scenario: str, factor: float, extra: Sequence[str] = ()) -> Row:
    """One optimal-variant run at ``factor`` × the scenario's budget, plant-work meter."""
    from sim.scenarios.config import ScenarioError, load_scenario
    from sim.scenarios.runner import run_scenario, scenario_limits

    base = load_scenario(scenario, [*CASES.get(scenario, ()), *extra], variant="optimal")
    budget = factor * base.budget.initial
    cfg = load_scenario(
        scenario, [*CASES.get(scenario, ()), *extra, *PLANT_WORK, f"budget.initial={budget!r}"], variant="optimal"
    )
    limit = scenario_limits(cfg).torque
    with recording_plants(limit) as rec:
        try:
            sm = run_scenario(cfg).summary
        except ScenarioError as exc:  # refused before anything moved (the guard's start check)
            nan = [math.nan] * limit.size
            return Row(
                scenario,
                factor,
                budget,
                rec.saturating,
                limit.tolist(),
                nan,
                nan,
                nan,
                nan,
                math.nan,
                math.nan,
                f"refused: {exc}",
                None,
            )
    applied = np.abs(np.asarray(rec.applied)).reshape(-1, limit.size)
    commanded = np.abs(np.asarray(rec.commanded)).reshape(-1, limit.size)
    opt = sm.get("optimal") or {}
    err = sm.get("max_tracking_error_deg") or [math.degrees(sm["max_tracking_error"])]
    return Row(
        scenario=scenario,
        factor=factor,
        budget_j=budget,
        saturating=rec.saturating,
        limit_nm=limit.tolist(),
        peak_ratio=(applied.max(axis=0) / limit).tolist(),
        at_limit_pct=_pct(applied >= limit * (1.0 - 1e-9)),
        commanded_over_pct=_pct(commanded > limit * (1.0 + 1e-9)),
        peak_commanded_ratio=(commanded.max(axis=0) / limit).tolist(),
        max_error_deg=float(max(err)),
        budget_left_pct=100.0 * float(sm["budget_left_fraction"]),
        status=str(sm["status"]),
        time_to_rest_s=opt.get("time_at_rest_s") if opt.get("at_rest") else None,
    )


def _one(args: tuple[str, float]) -> Row:
    return run_case(*args)


def _join(values: Sequence[float], fmt: str) -> str:
    return " / ".join(format(v, fmt) for v in values)


def table(rows: Sequence[Row]) -> str:
    """The markdown table of ``rows``."""
    head = (
        "| scenario | budget [J] | peak applied |τ|/limit | ticks at/over limit [%] | commanded over limit [%] "
        "| peak commanded/limit | max error [°] | budget left [%] | time to rest [s] |\n"
        "|---|---|---|---|---|---|---|---|---|\n"
    )
    lines = []
    for r in rows:
        if r.status.startswith("refused"):
            lines.append(f"| {r.scenario} | {r.budget_j:.6g} (×{r.factor:g}) | {r.status} | | | | | | |")
            continue
        rest = f"{r.time_to_rest_s:.3f}" if r.time_to_rest_s is not None else f"not at rest ({r.status})"
        lines.append(
            f"| {r.scenario} | {r.budget_j:.6g} (×{r.factor:g}) | {_join(r.peak_ratio, '.3f')} "
            f"| {_join(r.at_limit_pct, '.1f')} | {_join(r.commanded_over_pct, '.1f')} "
            f"| {_join(r.peak_commanded_ratio, '.3f')} | {r.max_error_deg:.3f} | {r.budget_left_pct:+.3f} | {rest} |"
        )
    return head + "\n".join(lines) + "\n"


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--scenario", action="append", choices=sorted(CASES), help="only these (repeatable)")
    ap.add_argument("--factor", action="append", type=float, help="budget factors (default 1, 0.8, 1.5)")
    ap.add_argument("--jobs", type=int, default=1, help="runs in parallel (processes)")
    ap.add_argument("--json", default=None, metavar="FILE", help="also write the rows as JSON")


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tools.executed_torque", description=__doc__.split("\n\n")[0])
    add_arguments(ap)
    args = ap.parse_args(argv)
    jobs = [(s, k) for s in (args.scenario or list(CASES)) for k in (args.factor or BUDGET_FACTORS)]
    run: Callable[[tuple[str, float]], Row] = _one
    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as pool:
            rows = list(pool.map(run, jobs))
    else:
        rows = [run(j) for j in jobs]
    sys.stdout.write(table(rows))
    sat = {r.saturating for r in rows}
    sys.stdout.write(
        f"\nplants saturating at the limit: {'yes' if sat == {True} else 'no' if sat == {False} else 'mixed'}\n"
    )
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump([asdict(r) for r in rows], fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
