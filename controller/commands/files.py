"""``ebplan plot``, ``ebplan trace-recover`` and ``ebplan config show|schema``: a run's files, the config."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from controller.commands import common


def _plot(args: argparse.Namespace) -> int:
    from pathlib import Path

    from controller.views.figures import FigureError, plot_file

    try:
        paths = plot_file(Path(args.file), Path(args.out) if args.out else None)
    except FigureError as exc:
        sys.stderr.write(f"ebplan plot: {exc}\n")
        return 2
    except OSError as exc:
        sys.stderr.write(f"ebplan plot: cannot write the figures: {exc}\n")
        return 2
    for p in paths:
        print(p)
    return 0


def _trace_recover(args: argparse.Namespace) -> int:
    """0 recovered, 1 refused (the run is alive, the raw trace is invalid, or trace.csv would lose
    rows: nothing changed), 2 nothing to recover (no such run directory or no trace.f64)."""
    from pathlib import Path

    from controller.trace.file import RAW_META, RAW_NAME, RecoverError, recover

    out = Path(args.dir)
    if not (out / RAW_NAME).is_file() or not (out / RAW_META).is_file():
        hint = " (a base directory? give the run's directory, e.g. BASE/latest)" if (out / "latest").exists() else ""
        print(f"trace-recover: {out}: no {RAW_NAME} and {RAW_META} to recover from{hint}", file=sys.stderr)
        return 2
    try:
        n = recover(out)
    except RecoverError as exc:
        print(f"trace-recover: refused, nothing changed: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        print(f"trace-recover: {out / RAW_NAME}: {exc}", file=sys.stderr)
        return 1
    print(f"{out / 'trace.csv'}: {n} rows recovered from {RAW_NAME}")
    return 0


def _config_show(args: argparse.Namespace) -> int:
    from controller.commands.service import load_service_config
    from controller.config.reference import to_toml

    cfg = load_service_config(args)
    if cfg is None:
        return 2
    if args.format == "json":
        print(cfg.model_dump_json(indent=2))
    else:
        source = args.config or "controller/config/demo.toml (the embedded demo)"
        overrides = "".join(f"\n# --set {o}" for o in args.set or ())
        print(f"# the effective configuration of {source}, every default filled in{overrides}")
        print(to_toml(cfg.model_dump(mode="json")))
    return 0


def _config_schema(args: argparse.Namespace) -> int:
    from controller.config.reference import json_schema

    if args.scenario:
        from sim.scenarios.config import ScenarioConfig

        sys.stdout.write(json_schema(ScenarioConfig, "ebplan scenario (ebplan sim)"))
    else:
        from controller.config import ServiceConfig

        sys.stdout.write(json_schema(ServiceConfig, "ebplan service configuration (ebplan run --config)"))
    return 0


def register(sub: Any) -> None:
    pl = sub.add_parser(
        "plot",
        help="draw the figures of a run (trace.csv, run.mcap) or of a recording",
        description="Figures (PNG) of a trace.csv (ebplan run, sim, fmu cosim), a run's run.mcap or "
        "an MCAP recording: budget and v, joints against setpoints, tracking error, "
        "velocity, commands, currents, the task path.",
    )
    pl.add_argument("file", metavar="FILE", help="trace.csv, run.mcap, or a recording (.mcap, .jsonl)")
    pl.add_argument("--out", metavar="DIR", help="directory for the PNGs (default: beside FILE)")
    pl.set_defaults(func=_plot)

    tr = sub.add_parser(
        "trace-recover",
        help="rebuild a killed run's trace.csv from its trace.f64",
        description="After a killed run: rebuild DIR/trace.csv with every recorded tick from "
        "DIR/trace.f64 (refused while the run is alive).",
    )
    tr.add_argument("dir", metavar="DIR", help="the run's directory (e.g. BASE/latest)")
    tr.set_defaults(func=_trace_recover)

    cf = sub.add_parser(
        "config",
        help="the service configuration: effective values, JSON Schema",
        description="The service configuration (docs/config.md is its reference).",
    )
    csub = cf.add_subparsers(dest="config_command", required=True, metavar="show|schema")
    show = csub.add_parser(
        "show",
        help="print the effective configuration (file + --set + defaults)",
        description="Print the effective configuration: the file, the --set overrides and every default filled in.",
    )
    common.service_config(show)
    show.add_argument("--format", choices=["toml", "json"], default="toml", help="output format (default toml)")
    show.set_defaults(func=_config_show)
    sch = csub.add_parser(
        "schema",
        help="print the JSON Schema editors validate a config file with",
        description="Print the JSON Schema of the service configuration (docs/config.schema.json)"
        " or, with --scenario, of the scenario files.",
    )
    sch.add_argument("--scenario", action="store_true", help="the schema of the scenario files instead")
    sch.set_defaults(func=_config_schema)
