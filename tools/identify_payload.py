"""Issue 21: the unknown payload identified online, against the plant's true one, over time.

``python -m tools.identify_payload [--scenario NAME ...] [--every-s S] [--plot FILE]`` runs each
scenario's ``optimal`` variant as ``ebplan sim`` does (the planner's setpoints, the computed-torque
PD on the nominal model, the saturating plant carrying the unmodelled payload) and feeds a
:class:`controller.robot.identification.PayloadIdentifier` from the plant's measured state and
applied torque every tick; it updates at each re-plan (``planner.predict_every`` ticks). An open
harness: the estimate goes nowhere (the planner keeps its nominal model; the run core wires it
later). Printed: the estimate (mass, centre of mass, the inertia the motion identifies) every
``--every-s`` seconds beside the truth, its status, the final error, and the planner's dynamic
tables rebuilt from the identified model against the true model's (the nominal model's for scale).
``--fault nan|torque-scale|stall --fault-at-s T`` corrupts the measurements from T on (bad input:
refused or frozen with the reason, the last good estimate kept).

Each tick's sample is what a controller can form from its measurements: the mid-tick state (the
mean of the tick's two measured states), the tick's mean acceleration ``(q̇₁ − q̇₀)/Δt`` and the
applied torque averaged over the tick (``TickResult.torque_mean``: an integrating current
measurement; the held torque under ZOH).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from controller.robot.identification import (
    IdentificationParams,
    IdentificationReport,
    PayloadEstimate,
    PayloadIdentifier,
)
from controller.robot.model import RobotModel
from tools.executed_torque import recording_plants

F64 = npt.NDArray[np.float64]

__all__ = ["Track", "identify", "main", "table_error"]

#: (scenario, variant, overrides): the optimal timing's runs and Tetis's thesis timing. Tetis's
#: optimal run at its shipped budget (17.393 J) with saturating joints is stopped by the guard's
#: tracking-error bound after 0.84 s (issue 21's next steps fix that); at 0.8 × it runs to rest.
CASES: tuple[tuple[str, str | None, tuple[str, ...]], ...] = (
    ("rr-planar", "optimal", ()),
    ("tetis-joint", "optimal", ("budget.initial=13.9144",)),
    ("tetis-joint", None, ()),
)


@dataclass
class Track:
    """One scenario's run: the reports over time and the truth."""

    scenario: str
    truth: PayloadEstimate
    times: list[float] = field(default_factory=list)
    reports: list[IdentificationReport] = field(default_factory=list)
    summary: dict[str, Any] = field(default_factory=dict)
    table_errors: dict[str, float] = field(default_factory=dict)
    update_s: list[float] = field(default_factory=list)  #: wall time of each update() [s]


def _truth(nominal: RobotModel, true_model: RobotModel) -> PayloadEstimate:
    """The plant's payload: the difference of the two models' last bodies, in the last link frame."""
    import pinocchio as pin

    pm, pt = nominal.pin_model, true_model.pin_model
    frame = pm.frames[pm.getFrameId(nominal.link_frames[-1])]
    j = int(frame.parentJoint)
    pi = pt.inertias[j].toDynamicParameters() - pm.inertias[j].toDynamicParameters()
    body = pin.SE3(frame.placement).actInv(pin.Inertia.FromDynamicParameters(pi))
    inertia = np.array(body.inertia)
    inertia[np.abs(inertia) < 1e-12] = 0.0  # a point mass: round-off of the frame change
    return PayloadEstimate(float(body.mass), np.array(body.lever), inertia, pi)


def table_error(model: RobotModel, true_model: RobotModel, cfg: Any) -> float:
    """max |m, c, g rows of ``model``'s dynamic tables − the true model's| over the true rows' max."""
    from controller.robot.tables import dynamic_tables
    from sim.scenarios.runner import build_path

    tab = build_path(cfg).tabulate(cfg.path.grid_n)
    ref = dynamic_tables(true_model, tab).table[[0, 2, 4]]
    got = dynamic_tables(model, tab).table[[0, 2, 4]]
    return float(np.max(np.abs(got - ref)) / np.max(np.abs(ref)))


#: bad measurements from ``--fault-at-s`` on: a NaN torque reading, torques 1.5× (a wrong torque
#: constant), joint 1 stalled (its encoder still, its motor pushing as the law asks)
FAULTS = ("nan", "torque-scale", "stall")


def _faulty(fault: str, q: F64, qd: F64, qdd: F64, tau: F64, held: F64) -> tuple[F64, F64, F64, F64]:
    """The sample as ``fault`` corrupts it (copies)."""
    q, qd, qdd, tau = q.copy(), qd.copy(), qdd.copy(), tau.copy()
    if fault == "nan":
        tau[0] = math.nan
    elif fault == "torque-scale":
        tau *= 1.5
    elif fault == "stall":
        q[0], qd[0], qdd[0] = held[0], 0.0, 0.0
    return q, qd, qdd, tau


def identify(
    scenario: str,
    variant: str | None = "optimal",
    overrides: Sequence[str] = (),
    params: IdentificationParams | None = None,
    fault: str | None = None,
    fault_at_s: float = math.inf,
) -> Track:
    """Runs ``scenario`` (its ``variant``) with the identifier fed every tick (module doc); with
    ``fault``, the measurements are corrupted from ``fault_at_s`` on (:data:`FAULTS`)."""
    from controller.robot import builtin
    from sim.scenarios.config import load_scenario
    from sim.scenarios.runner import build_plant_model, run_scenario, scenario_limits

    cfg = load_scenario(scenario, list(overrides), variant=variant)
    nominal, true_model = builtin(cfg.plant.robot), build_plant_model(cfg)
    ident = PayloadIdentifier(nominal, params)
    label = (
        cfg.name
        + "".join(f", {o}" for o in overrides)
        + (f", fault {fault} from t = {fault_at_s:g} s" if fault else "")
    )
    track = Track(label, _truth(nominal, true_model))
    every = cfg.planner.predict_every
    ticks = [0]

    held: list[F64] = []

    def on_tick(plant: Any, q0: F64, qd0: F64, tick: Any) -> None:
        sample = (0.5 * (q0 + plant.q), 0.5 * (qd0 + plant.qd), tick.qdd_mean, tick.torque_mean)
        if fault is not None and plant.t >= fault_at_s:
            held.append(held[0] if held else sample[0].copy())
            sample = _faulty(fault, *sample, held[0])
        ident.observe(*sample)
        ticks[0] += 1
        if ticks[0] % every == 0:
            track.times.append(float(plant.t))
            start = time.perf_counter()
            track.reports.append(ident.update())
            track.update_s.append(time.perf_counter() - start)

    with recording_plants(scenario_limits(cfg).torque, on_tick):
        track.summary = run_scenario(cfg).summary
    track.table_errors = {
        "nominal": table_error(nominal, true_model, cfg),
        "identified": table_error(ident.identified_model(), true_model, cfg),
    }
    return track


def _fmt_est(e: PayloadEstimate | None) -> str:
    if e is None:
        return "— | — | —"
    com = ", ".join(f"{x:+.4f}" for x in e.com_m)
    return f"{e.mass_kg:.4f} | ({com}) | {e.inertia_zz:.4f}"


def report(track: Track, every_s: float) -> str:
    """The markdown table of one track (every ``every_s`` seconds, and the last update)."""
    t = track.truth
    lines = [
        f"### {track.scenario}: truth mass {t.mass_kg:g} kg, centre of mass ({', '.join(f'{x:+.4f}' for x in t.com_m)})"
        f" m (last link frame), I_zz about it {t.inertia_zz:g} kg·m²",
        "",
        "| t [s] | status | mass [kg] | centre of mass [m] | I_zz [kg·m²] | excited | residual/τ RMS |",
        "|---|---|---|---|---|---|---|",
    ]
    next_t = 0.0
    for i, (time_s, rep) in enumerate(zip(track.times, track.reports, strict=True)):
        if time_s + 1e-9 < next_t and i != len(track.reports) - 1:
            continue
        next_t = time_s + every_s
        res = f"{rep.residual_ratio:.2e}" if math.isfinite(rep.residual_ratio) else "—"
        lines.append(f"| {time_s:.2f} | {rep.status.name} | {_fmt_est(rep.estimate)} | {rep.excited}/10 | {res} |")
    last = next((r.estimate for r in reversed(track.reports) if r.estimate is not None), None)
    if last is not None:
        lines += [
            "",
            f"final error: mass {last.mass_kg - t.mass_kg:+.4g} kg ({100 * (last.mass_kg / t.mass_kg - 1):+.3f} %), "
            f"centre of mass {float(np.linalg.norm(last.com_m - t.com_m)) * 1000:.3g} mm, "
            f"I_zz {last.inertia_zz - t.inertia_zz:+.4g} kg·m²",
        ]
    refused = [r for r in track.reports if r.status < 0 or r.refused_samples]
    lines += [
        f"updates: {len(track.reports)}, refused (or with samples refused): {len(refused)}"
        + (f" (first: {refused[0].reason})" if refused else ""),
        f"dynamic tables (m, c, g rows) vs the true model's, max error / max value: nominal model "
        f"{100 * track.table_errors['nominal']:.3f} %, identified model {100 * track.table_errors['identified']:.4f} %",
        f"run: {track.summary.get('status')} in {track.summary.get('duration_s', math.nan):.2f} s; update() "
        f"median {1e3 * float(np.median(track.update_s)):.2f} ms, max {1e3 * max(track.update_s):.2f} ms (wall)",
        "",
    ]
    return "\n".join(lines)


def plot(tracks: Sequence[Track], path: str) -> None:
    """Mass estimate over time over the truth, one panel per scenario (needs matplotlib)."""
    from controller.extras import require

    require("matplotlib", "python -m tools.identify_payload --plot")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(tracks), 1, figsize=(7, 2.6 * len(tracks)), squeeze=False)
    for ax, tr in zip(axes[:, 0], tracks, strict=True):
        est = [(t, r.estimate.mass_kg) for t, r in zip(tr.times, tr.reports, strict=True) if r.estimate is not None]
        if est:
            ax.plot(*zip(*est, strict=True), label="identified mass")
        ax.axhline(tr.truth.mass_kg, color="k", ls="--", label="true mass")
        ax.set_title(tr.scenario)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("mass [kg]")
        ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tools.identify_payload", description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", action="append", choices=sorted({c for c, _, _ in CASES}), help="only these")
    ap.add_argument("--every-s", type=float, default=1.0, help="a table row every this many seconds")
    ap.add_argument("--plot", default=None, metavar="FILE", help="also draw the mass over time (PNG)")
    ap.add_argument("--fault", choices=FAULTS, default=None, help="corrupt the measurements (bad input)")
    ap.add_argument("--fault-at-s", type=float, default=1.0, help="from this time on [s]")
    args = ap.parse_args(argv)
    tracks = [
        identify(s, v, o, fault=args.fault, fault_at_s=args.fault_at_s)
        for s, v, o in CASES
        if not args.scenario or s in args.scenario
    ]
    for tr in tracks:
        sys.stdout.write(report(tr, args.every_s) + "\n")
    if args.plot:
        plot(tracks, args.plot)
        sys.stdout.write(f"wrote {args.plot}\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
