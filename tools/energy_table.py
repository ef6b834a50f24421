"""Issue 4 "Must show": the budget in joules with the ``dynamic`` energy model, against the
linearized model plus a one-speed calibration, and the prediction cost of the two models.

``ebplan energy-table [--jobs N] [--quick]`` (or ``python -m tools.energy_table``) prints
a markdown table for the joint-space scenarios rr-planar, tetis-joint and tetis-friction
(friction modelled and not modelled: two rows). Every run has the disturbances removed and uses
``update = newton, mu = 1, armijo = true, energy_sum = integral``; the budget meter is the plant's
mechanical work ``Σ|q̇|ᵀ|τ|Δt`` [J] with no calibration ratio unless stated:

* reference: the scenario's ``v0`` held (fixed-gain, ``mu = 1e-300``) → the plant work ``W_ref``,
  the duration ``T_ref`` and the linearized (integral) model energy ``E_ref`` of the same run;
* dynamic: ``planner.energy_model = "dynamic"``, budgets ``k·W_ref`` joules, the payload not in the
  energy model (the nominal robot) and in it (``energy_tables_payload = true``); on Tetis also
  started at ``v0 = 50`` (see below);
* linearized: ``measured_per_model = W_ref / E_ref`` (Remark 5 at the reference speed), replayed at
  the budgets ``W_ref`` and ``1.5·W_ref``;
* every row with ``planner.model_correction`` ``none`` (the planner's model as it is) and
  ``online`` (κ = measured/model energy of the executed ticks, re-estimated every tick: no
  reference run; see controller/planner/correction.py).

Each run is bounded by ``run.max_time_s = 3·T_ref``; a run that does not reach the end is reported
"did not finish (crawl)" with the budget it had left. The controller's computed torque always uses
the nominal robot (the payload is unmodelled for the controller in every row).

Every run uses ``controller.setpoint_extrapolation = "cubic"`` (``--extrapolation quadratic``
for the thesis-style law; see docs/thesis-decisions.md).

Tetis: the Table 4.1 path is gravity dominated; its work is flat in ``v`` (within 0.3 %) from
``v = 1.5`` to ``20`` and the exact ``∂J/∂v`` is noise around zero there; the Newton update then
falls back to the central secant over ``v(1 ± 1 %)`` (kernel flag SECANT), which finds the slope
(before that fallback, ``v`` was kept and budgets above ``W_ref`` stayed unused: +9 % / +20 %);
the rows started at ``v0 = 50`` are in the region where ``J(v)`` increases.

:func:`prediction_cost` times one exact prediction (energy + ∂J/∂v) at a 1e4-sample horizon with
both models on the rr-planar path and robot, interleaved in the same run (ctypes kernel call, as
``ebplan bench``).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np

from sim.scenarios.config import ScenarioConfig, load_scenario
from tools.scenario_runs import REFERENCE, run_figures

__all__ = ["Case", "Row", "main", "prediction_cost", "run_table"]

#: how the joint plant's control law extends the tick's setpoint between ticks (sim/plants/joint.py):
#: "cubic" follows the planned jerk (the table's default), "quadratic" is the thesis-style extension
EXTRAPOLATIONS = ("cubic", "quadratic")


@dataclass(frozen=True)
class Case:
    """One row group: a scenario and whether the energy model tabulates the plant's friction."""

    label: str
    scenario: str
    friction_modelled: bool
    budgets: tuple[float, ...]  # multiples of W_ref for the dynamic model
    extra_v0: tuple[float, ...] = ()  # further starting v0 for the dynamic runs


CASES = (
    Case("rr-planar", "rr-planar", False, (0.8, 1.0, 1.25, 1.5)),
    Case("tetis-joint", "tetis-joint", False, (1.0, 1.1, 1.25, 1.5), (50.0,)),
    Case("tetis-friction, friction modelled", "tetis-friction", True, (1.0, 1.1, 1.25, 1.5), (50.0,)),
    Case("tetis-friction, friction not modelled", "tetis-friction", False, (1.0, 1.1, 1.25, 1.5), (50.0,)),
)
CORRECTIONS = ("none", "online")


@dataclass
class Row:
    case: str
    model: str
    payload_modelled: bool | None
    correction: str
    v0: float
    budget_j: float
    factor: float
    finished: bool
    left_pct: float
    duration_s: float
    v_final: float
    max_error: float
    note: str = ""


def _extrapolation(name: str) -> str:
    return f'controller.setpoint_extrapolation="{name}"'


def _reference(args: tuple[Case, str]) -> dict[str, Any]:
    case, extrapolation = args
    return run_figures(case.scenario, [*REFERENCE, _extrapolation(extrapolation)])


def _jobs(
    case: Case, ref: dict[str, Any], quick: bool, extrapolation: str = "cubic"
) -> list[tuple[dict[str, Any], list[str]]]:
    w, t_ref = ref["totals"]["plant-work"], ref["duration"]
    cfg: ScenarioConfig = load_scenario(case.scenario)
    bound = [
        f"run.max_time_s={3.0 * t_ref:.6g}",
        f"energy_tables_friction={str(case.friction_modelled).lower()}",
        _extrapolation(extrapolation),
    ]
    out: list[tuple[dict[str, Any], list[str]]] = []
    budgets = case.budgets[:2] if quick else case.budgets
    for v0 in (cfg.planner.v0, *case.extra_v0):
        for k in budgets:
            for payload in (True,) if quick else (False, True):
                for corr in CORRECTIONS:
                    meta = {
                        "case": case.label,
                        "model": "dynamic",
                        "payload": payload,
                        "v0": v0,
                        "k": k,
                        "budget": k * w,
                        "correction": corr,
                    }
                    out.append(
                        (
                            meta,
                            [
                                *bound,
                                'planner.energy_model="dynamic"',
                                f"planner.v0={v0}",
                                f"budget.initial={k * w!r}",
                                f"energy_tables_payload={str(payload).lower()}",
                                f'planner.model_correction="{corr}"',
                            ],
                        )
                    )
    ratio = w / ref["totals"]["model"]
    for k in (1.0, 1.5):
        for corr in CORRECTIONS:
            meta = {
                "case": case.label,
                "model": f"linearized, ratio {ratio:.4g} J/unit",
                "payload": None,
                "v0": cfg.planner.v0,
                "k": k,
                "budget": k * w,
                "correction": corr,
            }
            # the sim budget is in model units (budget -= reading / ratio): W joules = W / ratio units
            out.append(
                (
                    meta,
                    [
                        *bound,
                        f"budget.initial={k * w / ratio!r}",
                        f"budget.measured_per_model={ratio!r}",
                        f'planner.model_correction="{corr}"',
                    ],
                )
            )
    return out


def _one(args: tuple[str, dict[str, Any], list[str]]) -> Row:
    scenario, meta, overrides = args
    r = run_figures(scenario, overrides)
    return Row(
        case=meta["case"],
        model=meta["model"],
        payload_modelled=meta["payload"],
        correction=meta["correction"],
        v0=meta["v0"],
        budget_j=meta["budget"],
        factor=meta["k"],
        finished=r["finished"],
        left_pct=100.0 * r["left"] / r["initial"],
        duration_s=r["duration"],
        v_final=r["v_final"],
        max_error=r["err"],
    )


def run_table(
    cases: Sequence[Case] = CASES, jobs: int = 2, quick: bool = False, extrapolation: str = "cubic"
) -> tuple[list[dict[str, Any]], list[Row]]:
    """Reference runs, then every table run (in ``jobs`` processes); returns (references, rows)."""
    if extrapolation not in EXTRAPOLATIONS:
        raise ValueError(f"extrapolation: one of {list(EXTRAPOLATIONS)}, got {extrapolation!r}")
    pool = ProcessPoolExecutor(max_workers=jobs) if jobs > 1 else None
    ref_args = [(c, extrapolation) for c in cases]
    try:
        refs = list(pool.map(_reference, ref_args)) if pool else [_reference(a) for a in ref_args]
        work: list[tuple[str, dict[str, Any], list[str]]] = []
        for case, ref in zip(cases, refs, strict=True):
            work.extend((case.scenario, meta, ov) for meta, ov in _jobs(case, ref, quick, extrapolation))
        rows = list(pool.map(_one, work)) if pool else [_one(w) for w in work]
    finally:
        if pool:
            pool.shutdown()
    return refs, rows


def format_table(cases: Sequence[Case], refs: Sequence[dict[str, Any]], rows: Sequence[Row]) -> str:
    lines = ["| case | W_ref [J] (v0 held) | T_ref [s] |", "|---|---:|---:|"]
    for c, ref in zip(cases, refs, strict=True):
        lines.append(f"| {c.label} | {ref['totals']['plant-work']:.6g} | {ref['duration']:.2f} |")
    lines += [
        "",
        "| case | energy model | payload in model | correction | v0 | budget [J] | × W_ref | result | "
        "budget left [% of initial] | duration [s] | v final | max error [rad] |",
        "|---|---|---|---|---:|---:|---:|---|---:|---:|---:|---:|",
    ]
    for r in rows:
        pay = "—" if r.payload_modelled is None else ("yes" if r.payload_modelled else "no")
        result = "finished" if r.finished else "did not finish (crawl)"
        ok = " ✓" if r.finished and abs(r.left_pct) <= 0.5 else ""
        lines.append(
            f"| {r.case} | {r.model} | {pay} | {r.correction} | {r.v0:g} | {r.budget_j:.6g} | "
            f"{r.factor:g} | {result} | "
            f"{r.left_pct:+.3f}{ok} | {r.duration_s:.2f} | {r.v_final:.4g} | {r.max_error:.3g} |"
        )
    return "\n".join(lines)


NOTES = """
Notes (measured, see the module docstring of tools/energy_table.py and
docs/thesis-decisions.md):
- linearized rows: the sim budget is in model units; budget.initial = k·W_ref / ratio, the meter
  reading is divided by the ratio, so "budget left %" is the same fraction in joules.
- payload not in the energy model: its gravity work is missing from the prediction; the planner
  runs into the path's gravity floor (rr-planar: crawl at v_min; Tetis: −10 … −16 %); the online
  correction recovers most of those rows.
- Tetis from v0 = 5: J(v) is flat (gravity floor, ±0.3 % over v = 1.5 … 20) and the exact total
  ∂J/∂v is noise around zero; newton falls back to the central secant over v(1 ± 1 %) there
  (kernel flag SECANT).
- setpoint between ticks: with the quadratic extension (--extrapolation quadratic) the PD answers
  the per-tick sawtooth ½ q⃛ Δt² in q̇_d with work no model of the path sees: with v held the plant
  does 2.3 % (v = 60) / 4.6 % (v = 90) more than the model of the executed ticks, and Tetis at
  1.25–1.5·W_ref overspends 1–3 %; with the planned jerk (cubic, the default) 0.4 % / 1.1 %.
- tetis-friction, friction modelled, 1.0·W_ref: the model's floor (16.15 J at v = 1.5, Coulomb
  smoothed as the plant's tanh) is still above the plant's 16.10 J (the controller does not
  compensate friction: the plant's trajectory and its friction work differ), so without the
  correction it crawls; the online correction (κ < 1) finishes it.
- friction not modelled: a missing, speed-independent Coulomb share on a gravity-dominated path
  overspends 2–4 % at 1.0–1.1·W_ref even with the online correction (κ learned on the first part
  of the path is too small for the rest); the closure claim is for friction modelled.
- linearized + online: κ needs 0.26–0.28 at 1.5·W_ref on Tetis and is clamped at 0.5 by the
  default limits; with limits [0.1, 10] it still leaves 32.6 % unused (the linearized J(v) has
  the wrong shape in v, not only the wrong scale).
"""


# ------------------------------------------------------------------------- prediction cost
def prediction_cost(horizon: int = 10_000, repeats: int = 200) -> dict[str, float]:
    """Median µs of one exact prediction (energy + ∂J/∂v) with the dynamic and the linearized
    model, both ``energy_sum = integral``, on the rr-planar path (rr-planar robot tables), at the
    ``v`` whose horizon from rest is ``horizon`` samples; the calls are interleaved."""
    from controller.planner import Planner
    from controller.robot import builtin
    from controller.robot.tables import dynamic_tables
    from sim.scenarios.runner import build_path

    cfg = load_scenario("rr-planar")
    lifted = cfg.lifted.build()
    v = lifted.v_for_horizon(horizon)
    path = build_path(cfg)
    tab = path.tabulate(cfg.path.grid_n)
    params = cfg.planner.model_copy(
        update={"energy_sum": "integral", "update": "newton", "mu": 1.0, "stride_nodes": 0}
    ).to_params()
    dyn = Planner(tab, lifted, params, v0=v, dynamic=dynamic_tables(builtin("rr-planar"), tab, source=path))
    lin = Planner(tab, lifted, params, v0=v)
    preds = {
        "dynamic": dyn.prediction_probe((0.0, 0.0, 0.0), horizon),
        "linearized": lin.prediction_probe((0.0, 0.0, 0.0), horizon),
    }
    times: dict[str, list[float]] = {k: [] for k in preds}
    for _ in range(repeats):
        for name, probe in preds.items():
            t0 = time.perf_counter()
            probe.predict(v)
            times[name].append(time.perf_counter() - t0)
    med = {k: 1e6 * float(np.median(t)) for k, t in times.items()}
    return {
        "horizon_samples": float(preds["dynamic"].m),
        "v": v,
        "dynamic_us": med["dynamic"],
        "linearized_us": med["linearized"],
        "ratio": med["dynamic"] / med["linearized"],
        "dynamic_J": float(preds["dynamic"].J),
        "dynamic_dJ": float(preds["dynamic"].dJ),
        "linearized_J": float(preds["linearized"].J),
    }


def main(argv: Sequence[str] | None = None) -> int:
    """``ebplan energy-table [--jobs N] [--quick] [--cost-only]``: prints the markdown table."""
    ap = argparse.ArgumentParser(prog="ebplan energy-table", description=__doc__.split("\n\n")[0] if __doc__ else None)
    add_arguments(ap)
    return run(ap.parse_args(list(sys.argv[1:] if argv is None else argv)))


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """The options of ``ebplan energy-table``."""
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--quick", action="store_true", help="two budgets, payload modelled only")
    ap.add_argument("--cost-only", action="store_true", help="only the prediction cost")
    ap.add_argument(
        "--extrapolation",
        choices=EXTRAPOLATIONS,
        default="cubic",
        help="the joint plant's setpoint between ticks (default cubic: the planned jerk)",
    )


def run(args: argparse.Namespace) -> int:
    """``ebplan energy-table`` with parsed arguments."""
    t0 = time.perf_counter()
    cost = prediction_cost()
    out = sys.stdout
    out.write(
        f"prediction cost (exact, energy + dJ/dv, rr-planar path and robot, {cost['horizon_samples']:.0f} "
        f"samples, median, interleaved): dynamic {cost['dynamic_us']:.1f} µs, linearized "
        f"{cost['linearized_us']:.1f} µs, ratio {cost['ratio']:.2f}x\n\n"
    )
    if not args.cost_only:
        refs, rows = run_table(CASES, jobs=max(1, args.jobs), quick=args.quick, extrapolation=args.extrapolation)
        out.write(f"setpoint extrapolation between ticks: {args.extrapolation}\n\n")
        out.write(format_table(CASES, refs, rows) + "\n")
        for corr in CORRECTIONS:
            ok = [r for r in rows if r.model == "dynamic" and r.payload_modelled and r.correction == corr]
            n_ok = sum(1 for r in ok if r.finished and abs(r.left_pct) <= 0.5)
            claim = [r for r in ok if "not modelled" not in r.case]
            n_claim = sum(1 for r in claim if r.finished and abs(r.left_pct) <= 0.5)
            out.write(
                f"\ndynamic, payload modelled, correction {corr}: {n_ok}/{len(ok)} runs within 0.5 %; "
                f"{n_claim}/{len(claim)} without the friction-not-modelled rows"
            )
        out.write("\n(✓ marks every run within 0.5 %)\n")
        out.write(NOTES)
    out.write(f"wall time {time.perf_counter() - t0:.1f} s\n")
    if not math.isfinite(cost["ratio"]):
        return 1
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
