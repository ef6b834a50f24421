"""``ebplan fmu build|plant|cosim SCENARIO``: registered into the ``ebplan`` parser by
``add_parsers(subparsers)`` (controller/cli.py). The scenario is the positional argument, as for
``ebplan sim``: a built-in FMU scenario (``rr-planar``, ``one-joint``: the thesis's printed
planner) or any ``sim/scenarios`` name or ``.toml`` file."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict, replace
from typing import TYPE_CHECKING, Any

from .build import SCENARIOS, FmuBuildError, MeterSpec

if TYPE_CHECKING:
    from controller.planner import Timing


def _resolve(
    args: argparse.Namespace, config: str, overrides: dict[str, Any] | None = None
) -> tuple[Timing, MeterSpec, str]:
    """A built-in FMU scenario (``planner_for``) or else a TOML scenario name/file (sim/scenarios)."""
    from .build import from_scenario_file, meter_for, planner_for

    if config in SCENARIOS and not (getattr(args, "variant", None) or getattr(args, "set", None)):
        return planner_for(config, **(overrides or {})), meter_for(config), SCENARIOS[config][0]
    if overrides and any(v is not None for v in overrides.values()):
        raise FmuBuildError(
            "--v0/--update/--mu/--energy-sum/--armijo apply to the built-in scenarios "
            f"({', '.join(sorted(SCENARIOS))}); for TOML scenarios use --set planner.KEY=VALUE"
        )
    return from_scenario_file(config, getattr(args, "variant", None), tuple(getattr(args, "set", None) or ()))


def _overrides(args: argparse.Namespace) -> dict[str, Any]:
    return {"v0": args.v0, "update": args.update, "mu": args.mu, "energy_sum": args.energy_sum, "armijo": args.armijo}


def _build(args: argparse.Namespace) -> int:
    from controller.extras import MissingExtraError, require

    from .build import build_fmu

    validate_fmu = None
    note = ""
    if args.validate is not False:  # default (None): validate when FMPy, the fmu extra, is installed
        try:
            validate_fmu = require("fmpy.validation", "ebplan fmu build --validate").validate_fmu
        except MissingExtraError as exc:
            if args.validate:
                raise  # asked for: fail before building
            note = f"not validated: FMPy is not installed (pip install 'ebplan[{exc.extra}]')"
    try:
        planner, meter, desc = _resolve(args, args.scenario, _overrides(args))
        out = build_fmu(
            planner,
            args.output,
            model_name=args.model_name,
            budget0=meter.budget0,
            description=f"ebplan planner, scenario {args.scenario}: {desc}",
        )
    except FmuBuildError as exc:
        sys.stderr.write(f"ebplan fmu build: {exc}\n")
        return 2
    sys.stdout.write(f"wrote {out} ({out.stat().st_size} bytes)\n")
    if validate_fmu is None:
        if note:
            sys.stdout.write(note + "\n")
        return 0
    problems = validate_fmu(str(out))
    for p in problems:
        sys.stderr.write(f"validate: {p}\n")
    if problems:
        return 1
    sys.stdout.write("fmpy validate: no problems found\n")
    return 0


def _plant(args: argparse.Namespace) -> int:
    import numpy as np

    from .plant import build_plant_fmu

    try:
        planner, _, _ = _resolve(args, args.scenario)
        q0 = planner.path.values(np.array([0.0]), order=0)[0, 0]
        unit = "m" if getattr(planner.path, "space", "joint") == "task" else "rad"
        out = build_plant_fmu(
            [float(x) for x in q0],
            args.output,
            model_name=args.model_name,
            unit=unit,
            step_size=float(planner.lifted.dt_s),
        )
    except FmuBuildError as exc:
        sys.stderr.write(f"ebplan fmu plant: {exc}\n")
        return 2
    sys.stdout.write(f"wrote {out} ({out.stat().st_size} bytes)\n")
    return 0


def _cosim(args: argparse.Namespace) -> int:
    from .cosim import run_cosim

    try:
        _, meter, _ = _resolve(args, args.scenario)
    except FmuBuildError as exc:
        sys.stderr.write(f"ebplan fmu cosim: {exc}\n")
        return 2

    def log(status: int, category: str, message: str) -> None:
        sys.stderr.write(f"[{category}] {message}\n")

    if args.budget is not None:
        meter = replace(meter, budget0=args.budget)
    summary = run_cosim(args.fmu, meter, out_dir=args.out, log=log, plant_path=args.plant)
    sys.stdout.write(json.dumps(asdict(summary), indent=2) + "\n")
    return 0 if summary.status_code >= 0 else 1


def add_parsers(subparsers: Any) -> None:
    """Registers ``fmu build``, ``fmu plant`` and ``fmu cosim`` on an ``argparse`` subparsers object."""
    from controller.commands import common

    fmu = subparsers.add_parser(
        "fmu",
        help="the planner as an FMI 2.0 co-simulation FMU: build, plant, cosim",
        description="The planner as a native FMI 2.0 co-simulation FMU (the same C kernel), "
        "a joint plant FMU, and co-simulation with FMPy.",
    )
    fsub = fmu.add_subparsers(dest="fmu_command", required=True, metavar="build|plant|cosim")
    b = fsub.add_parser(
        "build",
        help="export a scenario's planner as an FMU",
        description="Export a scenario's planner as an FMI 2.0 co-simulation FMU. Its default "
        "experiment runs the whole path: `fmpy simulate planner.fmu` needs no options.",
    )
    common.scenario(
        b, f"the scenario whose planner is exported (built-in FMU scenarios: {', '.join(sorted(SCENARIOS))})"
    )
    b.add_argument("-o", "--output", default="planner.fmu", help="the .fmu to write (default planner.fmu)")
    b.add_argument("--model-name", default="EbplanPlanner", help="modelIdentifier (a C identifier)")
    b.add_argument("--v0", type=float, help="initial v (parameter v0's start value; built-in FMU scenarios)")
    b.add_argument("--update", choices=["fixed-gain", "newton"], help="the update of v (built-in FMU scenarios)")
    b.add_argument("--mu", type=float, help="step gain (built-in FMU scenarios)")
    b.add_argument("--energy-sum", choices=["per-sample", "integral"], help="energy sum (built-in FMU scenarios)")
    b.add_argument(
        "--armijo",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="Armijo backtracking (built-in FMU scenarios)",
    )
    b.add_argument(
        "--validate",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="check the FMU with FMPy (the fmu extra); default: when FMPy is installed",
    )
    b.set_defaults(func=_build)

    pl = fsub.add_parser(
        "plant",
        help="build the n-joint computed-torque plant FMU of a scenario",
        description="Build the n-joint computed-torque plant FMU of a scenario (its start at the "
        "path's start), for `ebplan fmu cosim --plant`.",
    )
    common.scenario(pl)
    pl.add_argument("-o", "--output", default="plant.fmu", help="the .fmu to write (default plant.fmu)")
    pl.add_argument("--model-name", default="JointsPlant", help="modelIdentifier (a C identifier)")
    pl.set_defaults(func=_plant)

    c = fsub.add_parser(
        "cosim",
        help="co-simulate a planner FMU against the scenario's budget meter (FMPy)",
        description="Co-simulate a planner FMU (FMPy) against the scenario's budget meter, or "
        "against a plant FMU; writes trace.csv, summary.json and run.mcap.",
    )
    common.scenario(c, "the scenario whose budget meter is used")
    c.add_argument("--fmu", required=True, metavar="FILE", help="the planner FMU (ebplan fmu build)")
    c.add_argument(
        "--out", default=".", metavar="DIR", help="directory for trace.csv, summary.json and run.mcap (default .)"
    )
    c.add_argument(
        "--plant", metavar="FILE", help="a plant FMU (ebplan fmu plant): the budget meter becomes the plant's energy"
    )
    c.add_argument("--budget", type=float, help="initial budget (default: the scenario's)")
    c.set_defaults(func=_cosim)
