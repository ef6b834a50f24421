"""``ebplan sim`` and ``ebplan thesis``: the thesis scenarios in closed loop, the planner-level experiments."""

from __future__ import annotations

import argparse
import json
from typing import Any

THESIS = {
    "one-joint": "§3.3 examples 1-3 (offline planning)",
    "rr-planar": "§4.3.1 RR planar, planner on its own energy model",
}


def _thesis(args: argparse.Namespace) -> int:
    from sim import thesis

    if args.name == "one-joint":
        rows = thesis.one_joint_examples()
        reported = {
            "example-1": "J: 2.6e5 -> 1.3e5 in 3 iterations",
            "example-2": "e: -6068, 384.5, -24.72, -1.6077, then +-1.608",
            "example-3": "as ex. 2, then Armijo halves mu: e -> -8.5e-7",
        }
        for name, plan in rows.items():
            errs = ", ".join(f"{e:.6g}" for e in plan.errors[:7])
            print(
                f"{name}: v0={plan.v[0]:g} v_final={plan.v_final:.6g} converged={plan.converged} "
                f"iterations={len(plan.errors)}"
            )
            print(f"  errors: {errs}")
            print(f"  thesis: {reported[name]}")
        return 0
    if args.name == "rr-planar":
        print(
            f"{'v0':>6} {'v before drop':>14} {'v after drop':>13} {'duration s':>11} "
            f"{'budget left':>12}   thesis: v = 42.48 then 33.8"
        )
        result = {}
        for v0 in args.v0 or [200.0, 10.0]:
            mu = args.mu if args.mu is not None else (1e-5 if args.update == "fixed-gain" else 1.0)
            run = thesis.rr_planar_planner(v0, update=args.update, mu=mu)
            print(
                f"{v0:>6g} {run.v_before_drop:>14.4f} {run.v_after_drop:>13.4f} {run.duration_s:>11.2f} "
                f"{run.budget_left:>12.4g}"
            )
            result[str(v0)] = {
                "v_before_drop": run.v_before_drop,
                "v_after_drop": run.v_after_drop,
                "duration_s": run.duration_s,
                "budget_left": run.budget_left,
            }
        if args.json:
            with open(args.json, "w") as fh:
                json.dump(result, fh, indent=2)
        return 0
    return 2


def _sim(args: argparse.Namespace) -> int:
    from sim.scenarios import runner

    return runner.run(args)


def register(sub: Any) -> None:
    sm = sub.add_parser(
        "sim",
        help="run a thesis scenario in closed loop (ebplan sim --list)",
        description="Run a thesis scenario in closed loop: planner, controller, simulated robot "
        "and budget meter. Writes trace.csv, summary.json and run.mcap (and the figures "
        "with --plot).",
    )
    from sim.scenarios.runner import add_arguments

    add_arguments(sm)
    sm.set_defaults(func=_sim)
    th = sub.add_parser(
        "thesis",
        help="a planner-level thesis experiment with its printed parameters",
        description="Planner-level thesis experiments: " + "; ".join(f"{k}: {v}" for k, v in THESIS.items()),
    )
    th.add_argument("name", choices=sorted(THESIS), metavar="NAME", help=" or ".join(sorted(THESIS)))
    th.add_argument("--v0", type=float, action="append", help="initial v (repeatable; rr-planar)")
    th.add_argument(
        "--update", choices=["fixed-gain", "newton"], default="fixed-gain", help="the update of v (default fixed-gain)"
    )
    th.add_argument(
        "--mu",
        type=float,
        default=None,
        help="the update's step gain (default: 1e-5 for fixed-gain, the thesis's; 1 for newton)",
    )
    th.add_argument("--json", metavar="FILE", help="write the figures to this file")
    th.set_defaults(func=_thesis)
