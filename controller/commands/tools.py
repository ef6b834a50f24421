"""``ebplan bench``, ``ebplan bench-loop``, ``ebplan energy-table``, ``ebplan optimum``: measurements,
not tests."""

from __future__ import annotations

import argparse
from typing import Any


def _bench(args: argparse.Namespace) -> int:
    from tools import bench

    return bench.main(
        args.json,
        nodes=args.nodes,
        repeats=args.repeats,
        mode=args.mode,
        rounds=args.rounds,
        optimal_nodes=args.optimal_nodes,
    )


def _bench_loop(args: argparse.Namespace) -> int:
    from tools import loopbench

    return loopbench.main(args.json)


def _energy_table(args: argparse.Namespace) -> int:
    from tools import energy_table

    return energy_table.run(args)


def _optimum(args: argparse.Namespace) -> int:
    from tools import optimum

    return optimum.run(args)


def register(sub: Any) -> None:
    be = sub.add_parser(
        "bench",
        help="the cost of one prediction, exact and strided, beside a Python loop; the "
        "optimal timing's re-plan beside TOPP-RA and the yardstick",
    )
    be.add_argument("--json", metavar="FILE", help="write the records to this file")
    be.add_argument("--nodes", type=int, default=1024, help="quadrature nodes of the strided mode (default 1024)")
    be.add_argument("--repeats", type=int, default=300, help="repeats per case (default 300)")
    be.add_argument(
        "--mode",
        choices=["all", "thesis", "optimal"],
        default="all",
        help="thesis: the prediction cost; optimal: the optimal timing's re-plan beside TOPP-RA and "
        "the yardstick (extra: bench); all: both (default)",
    )
    be.add_argument("--rounds", type=int, default=5, help="optimal: interleaved rounds (default 5)")
    be.add_argument("--optimal-nodes", type=int, default=1000, help="optimal: planner segments (default 1000)")
    be.set_defaults(func=_bench)
    bl = sub.add_parser("bench-loop", help="the service loop's lateness beside a bare sleep loop, 50 and 200 Hz")
    bl.add_argument("--json", metavar="FILE", help="write the records to this file")
    bl.set_defaults(func=_bench_loop)
    et = sub.add_parser(
        "energy-table",
        help="full-dynamics vs linearized energy: budget closure in joules",
        description="The table of docs/energy-table.md: budget closure in joules per joint-space "
        "scenario, with and without the online model correction, and the prediction "
        "cost of both models.",
    )
    from tools.energy_table import add_arguments

    add_arguments(et)
    et.set_defaults(func=_energy_table)
    op = sub.add_parser(
        "optimum",
        help="the optimal timing's yardstick: the convex minimum time (extra: bench)",
        description="The convex minimum-time problem of a scenario's path, model, limits and budget "
        "(cvxpy + Clarabel), beside the optimal timing's closed-loop time; --table and "
        "--model-error print the tables of docs/optimal-timing.md.",
    )
    from tools.optimum import add_arguments as optimum_arguments

    optimum_arguments(op)
    op.set_defaults(func=_optimum)
