"""The ``ebplan`` command line.

Subcommands:
  sim SCENARIO  closed-loop thesis scenario (planner + controller + simulated robot + meter)
  thesis NAME   run a planner-level thesis experiment with its printed parameters
  bench         cost of one prediction (exact and strided) beside a plain Python loop
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

THESIS = {"one-joint": "§3.3 examples 1-3 (offline planning)",
          "rr-planar": "§4.3.1 RR planar, planner on its own energy model"}


def _thesis(args: argparse.Namespace) -> int:
    from sim import thesis

    if args.name == "one-joint":
        rows = thesis.one_joint_examples()
        reported = {"example-1": "J: 2.6e5 -> 1.3e5 in 3 iterations",
                    "example-2": "e: -6068, 384.5, -24.72, -1.6077, then +-1.608",
                    "example-3": "as ex. 2, then Armijo halves mu: e -> -8.5e-7"}
        for name, plan in rows.items():
            errs = ", ".join(f"{e:.6g}" for e in plan.errors[:7])
            print(f"{name}: v0={plan.v[0]:g} v_final={plan.v_final:.6g} converged={plan.converged} "
                  f"iterations={len(plan.errors)}")
            print(f"  errors: {errs}")
            print(f"  thesis: {reported[name]}")
        return 0
    if args.name == "rr-planar":
        print(f"{'v0':>6} {'v before drop':>14} {'v after drop':>13} {'duration s':>11} "
              f"{'budget left':>12}   thesis: v = 42.48 then 33.8")
        result = {}
        for v0 in args.v0 or [200.0, 10.0]:
            run = thesis.rr_planar_planner(v0, update=args.update, mu=args.mu)
            print(f"{v0:>6g} {run.v_before_drop:>14.4f} {run.v_after_drop:>13.4f} {run.duration_s:>11.2f} "
                  f"{run.budget_left:>12.4g}")
            result[str(v0)] = {"v_before_drop": run.v_before_drop, "v_after_drop": run.v_after_drop,
                               "duration_s": run.duration_s, "budget_left": run.budget_left}
        if args.json:
            with open(args.json, "w") as fh:
                json.dump(result, fh, indent=2)
        return 0
    return 2


def _bench(args: argparse.Namespace) -> int:
    from controller import bench

    return bench.main(args.json, nodes=args.nodes, repeats=args.repeats)


def _sim(argv: Sequence[str]) -> int:
    from sim.scenarios import runner

    return runner.main(argv)


#: subcommands that parse their own arguments (everything after the name is passed on)
DELEGATED = {"sim": _sim}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="ebplan", description=__doc__.splitlines()[0] if __doc__ else None)
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("sim", help="closed-loop thesis scenario: ebplan sim SCENARIO [--set k=v] [--out DIR] [--plot]",
                   add_help=False)

    th = sub.add_parser("thesis", help="planner-level thesis experiments")
    th.add_argument("name", choices=sorted(THESIS), help="; ".join(f"{k}: {v}" for k, v in THESIS.items()))
    th.add_argument("--v0", type=float, action="append", help="initial v (repeatable; rr-planar)")
    th.add_argument("--update", choices=["fixed-gain", "newton"], default="fixed-gain")
    th.add_argument("--mu", type=float, default=1e-5)
    th.add_argument("--json", help="write the figures to this file")
    th.set_defaults(func=_thesis)

    be = sub.add_parser("bench", help="prediction cost, exact vs strided, beside a Python loop")
    be.add_argument("--json", help="write the records to this file")
    be.add_argument("--nodes", type=int, default=1024, help="quadrature nodes of the strided mode")
    be.add_argument("--repeats", type=int, default=300)
    be.set_defaults(func=_bench)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in DELEGATED:
        return DELEGATED[argv[0]](argv[1:])
    args = build_parser().parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
