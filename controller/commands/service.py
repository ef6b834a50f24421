"""``ebplan run`` and ``ebplan calibrate``: the service on the robot (or the embedded demo)."""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING, Any

from controller.commands import common

if TYPE_CHECKING:
    from controller.config import ServiceConfig
    from controller.service.protocols import DriveSetFactory

RUN_EXIT_CODES = """exit codes (docs/service.md):
  0  the path completed, or a stop was requested (SIGTERM/SIGINT) at any moment
  1  the run failed after it started: drive fault, setpoint guard, planner error, max duration
  2  configuration or usage error, or the guard's start check refused the budget: nothing started
  3  a start-up step failed (output directory, telemetry port, CAN bus, another master, drives,
     start position): nothing moved
  4  internal error (a bug: traceback on stderr); the teardown ran"""


def _quiet_libraries(level: str = "info") -> None:
    from controller.logs import setup_logging

    setup_logging(level)


def add_log_level(p: argparse.ArgumentParser) -> None:
    """``--log-level`` (journald-native under systemd, plain lines on a terminal: controller/logs.py)."""
    from controller.logs import LEVELS

    p.add_argument("--log-level", choices=LEVELS, default="info", help="least severe level logged (default info)")


def load_service_config(args: argparse.Namespace) -> Any:
    """The service config of ``--config``/``--set``, or None (the error said on stderr)."""
    from controller.config import ConfigError
    from controller.config import load_service_config as load

    try:
        return load(args.config, args.set or ())
    except ConfigError as exc:
        sys.stderr.write(f"ebplan: configuration error: {exc}\n")
        return None


def drive_factory(cfg: ServiceConfig) -> DriveSetFactory:
    """The embedded simulation (``sim.enabled``) or the EPOS2 drives: the only place that chooses."""
    from sim.embedded import drive_factory as factory

    return factory(cfg)


def _run(args: argparse.Namespace) -> int:
    from controller.service.entry import run_command

    return run_command(args.config, args.set or (), args.out, drive_factory, log_level=args.log_level)


#: the reference run's planner: the thesis timing with v held at v0 (a fixed-gain step so small
#: that v cannot move: v ← v − μ e with μ = 1e-300), whatever timing the configuration runs
HELD_PACE = {"timing": "thesis", "update": "fixed-gain", "mu": 1e-300, "armijo": False}


def held_pace(planner: Any) -> Any:
    """A planner config (service or scenario) made the calibration's reference: the thesis
    timing at ``v0`` held (Remark 5). The optimal timing has no pace to hold (its ``v`` is an
    energy price and a large budget makes it the fastest motion the limits allow), so a
    reference run of it would measure another motion than the one the ratio is quoted for."""
    if planner.v0 is None:
        raise ValueError("planner.v0 is not set: the reference run holds the thesis timing at v0 (--set planner.v0=V)")
    return planner.model_copy(update=HELD_PACE)


def _other_timing_note(planner: Any) -> str | None:
    """What the ratio means for a configuration that runs another timing (None: the thesis's)."""
    if planner.timing == "thesis":
        return None
    return (
        f'note: the configuration runs planner.timing = "{planner.timing}", another motion than this reference; '
        "the ratio holds for it as far as the model's error does not depend on the speed (Remark 5)"
    )


def _calibrate(args: argparse.Namespace) -> int:
    if args.service or (args.config and not args.scenario):
        if args.scenario:
            sys.stderr.write("ebplan calibrate: give a scenario or --service, not both\n")
            return 2
        return _calibrate_service(args)
    if not args.scenario:
        from sim.scenarios.runner import scenario_list

        sys.stderr.write(
            "ebplan calibrate: what? a scenario (one of these, or a .toml file), or --service "
            "[--config FILE] for the service config:\n" + scenario_list()
        )
        return 2
    from sim.scenarios.config import ScenarioError, load_scenario
    from sim.scenarios.runner import run_scenario

    try:
        cfg = load_scenario(args.scenario, args.set or (), variant=args.variant)
        ref = cfg.model_copy(
            update={
                "budget": cfg.budget.model_copy(update={"meter": "model", "calibrate": False, "disturbances": []}),
                "planner": held_pace(cfg.planner),
            }
        )
    except (ScenarioError, ValueError) as exc:
        sys.stderr.write(f"ebplan calibrate: {exc}\n")
        return 2
    result = run_scenario(ref)
    totals = result.summary["meter_totals"]
    model = totals["model"]
    print(
        f"reference run of {cfg.name}: the thesis timing at v = {cfg.planner.v0:g} held "
        f"(v at the end {result.summary.get('v_final', float('nan')):g}), Remark 5 / eq. 3.22:"
    )
    print(f"{'meter':18} {'energy':>14} {'meter / model':>14}")
    for meter, value in totals.items():
        print(f"{meter:18} {value:>14.6g} {value / model:>14.6g}")
    print(
        "budget.measured_per_model = meter / model (eq. 3.22) on this held-pace motion, "
        "the same key in scenarios and service configs"
    )
    note = _other_timing_note(cfg.planner)
    if note:
        print(note)
    return 0


def _calibrate_service(args: argparse.Namespace) -> int:
    import asyncio

    from controller.config import commissioning_problem
    from controller.service import ControllerService

    cfg = load_service_config(args)
    if cfg is None:
        return 2
    problem = commissioning_problem(cfg)
    if problem is not None:
        sys.stderr.write(f"ebplan calibrate: {problem}\n")
        return 2
    try:
        planner = held_pace(cfg.planner)
    except ValueError as exc:
        sys.stderr.write(f"ebplan calibrate: {exc}\n")
        return 2
    _quiet_libraries()
    # budget 1e12: with v held it sets nothing, and the guard's start check passes at any budget
    ref = cfg.model_copy(
        update={"budget": cfg.budget.model_copy(update={"source": "currents", "initial": 1e12}), "planner": planner}
    )
    service = ControllerService(ref, drive_factory(ref))
    result = asyncio.run(service.run())
    if not result.completed:
        sys.stderr.write(f"ebplan calibrate: the reference run did not complete: {result.reason}\n")
        return 1
    measured = result.summary["meter_used"]
    model = result.summary["model_energy_used"]
    unit = result.summary["planner_unit"]  # model_energy_used is the planner's (budget_unit: the source's)
    print(
        f"reference run: the thesis timing at v = {planner.v0:g} held (v at the end {result.summary['v_final']:g}): "
        f"{result.summary['duration_s']:.2f} s, model energy {model:.6g} {unit}, eq. 5.1 estimate {measured:.6g} A·rad"
    )
    print(
        f"budget.measured_per_model = {measured / model:.6g}  (A·rad per {unit}, eq. 3.22: what the drives' "
        "currents meter per unit the planner predicts, on this held-pace motion)"
    )
    note = _other_timing_note(cfg.planner)
    if note:
        print(note)
    return 0


def register(sub: Any) -> None:
    run = sub.add_parser(
        "run",
        help="run the controller service (default: the embedded demo)",
        description="Run the energy-budget controller: plan the path, drive the axes, publish "
        "telemetry, write the run's files. With no --config: the embedded demo "
        "(simulated EPOS2 drives moving a simulated Tetis).",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=RUN_EXIT_CODES,
    )
    common.service_config(run)
    run.add_argument(
        "--out",
        metavar="BASE",
        help=(
            "where the run's files go: each run writes BASE/<UTC start>-<id>/ (trace.csv appended while running, "
            "run.mcap, progress.json, summary.json, run.json) and BASE/latest points at it"
        ),
    )
    add_log_level(run)
    run.set_defaults(func=_run)

    cal = sub.add_parser(
        "calibrate",
        help="measure budget.measured_per_model (Remark 5) in a reference run",
        description="A reference run of the thesis timing at planner.v0 held (Remark 5), whatever "
        "planner.timing the configuration runs: prints budget.measured_per_model (eq. 3.22, measured "
        "energy per planner unit), the key scenario and service configs share. Give a scenario, or "
        "--service for the service config.",
    )
    cal.add_argument(
        "scenario",
        nargs="?",
        metavar="SCENARIO",
        help="a built-in scenario (ebplan sim --list) or a scenario .toml file",
    )
    cal.add_argument("--variant", help="a [variants.NAME] table of the scenario")
    cal.add_argument(
        "--service",
        action="store_true",
        help="calibrate the service config (--config, default the embedded demo) on its drives",
    )
    common.service_config(cal)
    cal.set_defaults(func=_calibrate)

    from controller.commission import add_parsers as add_commissioning

    add_commissioning(sub, drive_factory)  # ebplan home, ebplan drives scan
