"""``ebplan fmu build``, ``ebplan fmu plant`` and ``ebplan cosim``: registered into the ``ebplan`` parser by
``add_parsers(subparsers)`` (controller/cli.py)."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

from .build import SCENARIOS, FmuBuildError


def _scenario_name(config: str) -> str:
    if config in SCENARIOS:
        return config
    if Path(config).exists():
        known = ", ".join(sorted(SCENARIOS))
        raise FmuBuildError(f"{config}: scenario files are not supported yet; use one of {known}")
    raise FmuBuildError(f"unknown scenario {config!r}; known: {', '.join(sorted(SCENARIOS))}")


def _overrides(args: argparse.Namespace) -> dict[str, Any]:
    return {"v0": args.v0, "update": args.update, "mu": args.mu, "energy_sum": args.energy_sum,
            "armijo": args.armijo}


def _build(args: argparse.Namespace) -> int:
    from .build import build_fmu, meter_for, planner_for

    try:
        name = _scenario_name(args.config)
        planner = planner_for(name, **_overrides(args))
        out = build_fmu(planner, args.output, model_name=args.model_name, budget0=meter_for(name).budget0,
                        description=f"ebplan planner, scenario {name}: {SCENARIOS[name][0]}")
    except FmuBuildError as exc:
        sys.stderr.write(f"ebplan fmu build: {exc}\n")
        return 2
    sys.stdout.write(f"wrote {out} ({out.stat().st_size} bytes)\n")
    if args.validate:
        from fmpy.validation import validate_fmu

        problems = validate_fmu(str(out))
        for p in problems:
            sys.stderr.write(f"validate: {p}\n")
        if problems:
            return 1
        sys.stdout.write("fmpy validate: no problems found\n")
    return 0


def _plant(args: argparse.Namespace) -> int:
    import numpy as np

    from .build import planner_for
    from .plant import build_plant_fmu

    try:
        name = _scenario_name(args.config)
        planner = planner_for(name)
        q0 = planner.path.values(np.array([0.0]), order=0)[0, 0]
        unit = "m" if getattr(planner.path, "space", "joint") == "task" else "rad"
        out = build_plant_fmu([float(x) for x in q0], args.output, model_name=args.model_name, unit=unit,
                              step_size=float(planner.lifted.dt_s))
    except FmuBuildError as exc:
        sys.stderr.write(f"ebplan fmu plant: {exc}\n")
        return 2
    sys.stdout.write(f"wrote {out} ({out.stat().st_size} bytes)\n")
    return 0


def _cosim(args: argparse.Namespace) -> int:
    from .build import meter_for
    from .cosim import run_cosim

    try:
        name = _scenario_name(args.scenario)
    except FmuBuildError as exc:
        sys.stderr.write(f"ebplan cosim: {exc}\n")
        return 2
    def log(status: int, category: str, message: str) -> None:
        sys.stderr.write(f"[{category}] {message}\n")

    meter = meter_for(name)
    if args.budget is not None:
        meter = replace(meter, budget0=args.budget)
    summary = run_cosim(args.fmu, meter, out_dir=args.out, log=log, plant_path=args.plant)
    sys.stdout.write(json.dumps(asdict(summary), indent=2) + "\n")
    return 0 if summary.status >= 0 else 1


def add_parsers(subparsers: Any) -> None:
    """Registers ``fmu build``, ``fmu plant`` and ``cosim`` on an ``argparse`` subparsers object."""
    fmu = subparsers.add_parser("fmu", help="native FMI 2.0 co-simulation FMU of the planner")
    fsub = fmu.add_subparsers(dest="fmu_command", required=True)
    b = fsub.add_parser("build", help="export a scenario's planner as an FMI 2.0 CS FMU")
    b.add_argument("--config", required=True, metavar="SCENARIO_OR_FILE",
                   help=f"scenario name ({', '.join(sorted(SCENARIOS))})")
    b.add_argument("-o", "--output", default="planner.fmu", help="the .fmu to write (default planner.fmu)")
    b.add_argument("--model-name", default="EbplanPlanner", help="modelIdentifier (a C identifier)")
    b.add_argument("--v0", type=float, help="initial v (parameter v0's start value)")
    b.add_argument("--update", choices=["fixed-gain", "newton"])
    b.add_argument("--mu", type=float)
    b.add_argument("--energy-sum", choices=["per-sample", "integral"])
    b.add_argument("--armijo", action=argparse.BooleanOptionalAction, default=None)
    b.add_argument("--no-validate", dest="validate", action="store_false", help="skip fmpy validation")
    b.set_defaults(func=_build)

    pl = fsub.add_parser("plant", help="build the n-joint computed-torque plant FMU of a scenario")
    pl.add_argument("--config", required=True, metavar="SCENARIO",
                    help=f"scenario name ({', '.join(sorted(SCENARIOS))})")
    pl.add_argument("-o", "--output", default="plant.fmu")
    pl.add_argument("--model-name", default="JointsPlant")
    pl.set_defaults(func=_plant)

    c = subparsers.add_parser("cosim", help="co-simulate the planner FMU against the scenario's budget meter")
    c.add_argument("scenario", help=f"scenario name ({', '.join(sorted(SCENARIOS))})")
    c.add_argument("--fmu", required=True, help="the planner FMU (ebplan fmu build)")
    c.add_argument("--out", default=".", help="directory for trace.csv and summary.json (default .)")
    c.add_argument("--plant", help="a plant FMU (ebplan fmu plant): the budget meter becomes the plant's energy")
    c.add_argument("--budget", type=float, help="initial budget (default: the scenario's)")
    c.set_defaults(func=_cosim)
