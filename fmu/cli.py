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
    """Checks the FMU against the scenario (fmu/check.py), then co-simulates within the bounds."""
    import math

    from controller.extras import require
    from controller.progress import Progress

    require("fmpy.fmi2", "ebplan fmu cosim")  # one clear line without the fmu extra, before any work
    from .check import FmuCheckError, check_planner_fmu
    from .cosim import FmuError, run_cosim
    from .scenarios import run_time_limit_s

    def fail(message: str, code: int = 2) -> int:
        sys.stderr.write(f"ebplan fmu cosim: {message}\n")
        return code

    try:
        planner, meter, _ = _resolve(args, args.scenario, _overrides(args))
        max_time_s = run_time_limit_s(args.scenario, args.variant, tuple(args.set or ()))
        check = check_planner_fmu(args.fmu, planner)
    except (FmuBuildError, FmuCheckError) as exc:
        return fail(str(exc))
    if not check.matches:
        named = check.described_scenario
        said = f" (its description names scenario {named})" if named and named != args.scenario else ""
        shown = "; ".join(check.differences[:6])
        more = f"; and {len(check.differences) - 6} more" if len(check.differences) > 6 else ""
        return fail(
            f"{args.fmu}{said} does not hold the planner of scenario {args.scenario} with these options: "
            f"{shown}{more}. "
            f"Build it with `ebplan fmu build {args.scenario} ...` and the same options (--variant, --set, "
            "--v0, --update, --mu, --energy-sum, --armijo) given here"
        )
    built = (
        f"GUID {check.guid}"
        if check.same_build
        else f"its parameters and tables; compiled from other sources than this ebplan's, GUID {check.guid}, "
        f"here {check.expected_guid}"
    )
    sys.stderr.write(f"fmu cosim: {args.fmu} holds the planner of scenario {args.scenario} ({built})\n")

    def log(status: int, category: str, message: str) -> None:
        sys.stderr.write(f"[{category}] {message}\n")

    if args.budget is not None:
        meter = replace(meter, budget0=args.budget)
    dt = float(planner.kernel_block().float_param("dt"))
    max_ticks = math.ceil(max_time_s / dt)
    max_wall_s = max_time_s if args.max_wall_s is None else args.max_wall_s
    sys.stderr.write(
        f"fmu cosim: at most {max_ticks} ticks (run.max_time_s = {max_time_s:g} s of simulated time) "
        f"and {max_wall_s:g} s of wall time (--max-wall-s)\n"
    )
    try:
        summary = run_cosim(
            args.fmu,
            meter,
            out_dir=args.out,
            log=log,
            plant_path=args.plant,
            max_ticks=max_ticks,
            max_wall_s=max_wall_s,
            progress=Progress(sys.stderr),
        )
    except FmuError as exc:
        return fail(str(exc))
    sys.stdout.write(json.dumps(asdict(summary), indent=2) + "\n")
    t_end = summary.duration_s
    if summary.ended_by == "max_ticks":
        return fail(f"not finished at run.max_time_s = {max_time_s:g} s of simulated time ({summary.ticks} ticks)", 1)
    if summary.ended_by == "wall_time":
        return fail(
            f"not finished within --max-wall-s {max_wall_s:g} s of wall time (at t = {t_end:g} s of simulated time)", 1
        )
    return 0 if summary.status_code >= 0 else 1


def _build_overrides(p: argparse.ArgumentParser, what: str = "") -> None:
    """``--v0 --update --mu --energy-sum --armijo``: the built-in FMU scenarios' planner options."""
    tail = f"; {what}" if what else ""
    p.add_argument("--v0", type=float, help=f"initial v (parameter v0's start value; built-in FMU scenarios{tail})")
    p.add_argument("--update", choices=["fixed-gain", "newton"], help=f"the update of v (built-in FMU scenarios{tail})")
    p.add_argument("--mu", type=float, help=f"step gain (built-in FMU scenarios{tail})")
    p.add_argument(
        "--energy-sum", choices=["per-sample", "integral"], help=f"energy sum (built-in FMU scenarios{tail})"
    )
    p.add_argument(
        "--armijo",
        action=argparse.BooleanOptionalAction,
        default=None,
        help=f"Armijo backtracking (built-in FMU scenarios{tail})",
    )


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
    _build_overrides(b)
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
        "against a plant FMU; writes trace.csv, summary.json and run.mcap. The FMU is first compared "
        "with the planner `ebplan fmu build` makes of the scenario and these options (parameters and "
        "tables): a mismatch is refused (exit 2) naming what differs. The run ends at the path end, "
        "at the scenario's run.max_time_s of simulated time, or at --max-wall-s (exit 1 for either bound).",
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
    c.add_argument(
        "--max-wall-s",
        type=float,
        metavar="S",
        help="end the co-simulation after this much wall time [s] (default: the scenario's run.max_time_s, "
        "which also bounds the simulated time)",
    )
    _build_overrides(c, "the FMU was built with (the check compares it with the scenario's planner)")
    c.set_defaults(func=_cosim)
