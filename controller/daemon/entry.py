"""``ebplan serve``: the daemon from arguments to exit code (the systemd unit's ExecStart).

Exit codes (docs/service.md): 0 shut down on request (``shutdown``, SIGTERM/SIGINT at any
moment, start-up included); 2 a configuration or usage error (nothing started; the unit does not
restart it); 3 a start-up step failed (telemetry port, bus, drives: nothing moved; restarted);
4 an internal error (a bug: the axes were stopped and disabled; restarted — the daemon always
comes back ``idle``, never moving). Faults while it runs do not end it: they are its ``fault``
state.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import signal
import sys
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TextIO

from controller.config import ConfigError, ServiceConfig, load_service_config
from controller.logs import LEVELS, setup_logging
from controller.service.protocols import DriveSetFactory
from controller.stopping import StopRequested, stop_signals

logger = logging.getLogger("ebplan.serve")

EXIT_CODES = """exit codes (docs/service.md):
  0  shut down on request (shutdown command, SIGTERM/SIGINT at any moment)
  2  configuration or usage error: nothing started
  3  a start-up step failed (telemetry port, CAN bus, drives): nothing moved
  4  internal error (a bug: traceback on stderr); the axes were stopped and disabled"""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="ebplan serve",
        description=(
            "The controller daemon: configures the drives, stays idle (drives disabled) and takes commands "
            "over Zenoh (ebplan ctl). It never moves by itself."
        ),
        epilog=EXIT_CODES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--config", help="service TOML (default: controller/config/demo.toml, the embedded demo)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a field (TOML value)")
    p.add_argument(
        "--out",
        metavar="BASE",
        help=(
            "base directory of the run records: each run writes BASE/<UTC start>-<id>/ (trace, summary, "
            "effective configuration, versions), the oldest beyond loops.keep_runs removed"
        ),
    )
    p.add_argument("--log-level", default="info", choices=LEVELS)
    return p


def _logging(level: str) -> None:
    # journald-native under systemd (the native protocol, EBPLAN_* fields; no second timestamp),
    # plain timestamped lines on a terminal
    setup_logging(level)


def serve_command(
    argv: Sequence[str], factory: Callable[[ServiceConfig], DriveSetFactory], stderr: TextIO | None = None
) -> int:
    """``ebplan serve ARGS``: the exit code."""
    err = stderr or sys.stderr
    try:
        args = build_parser().parse_args(list(argv))
    except SystemExit as exc:
        return int(exc.code or 0) and 2
    with stop_signals():
        try:
            return _serve(args, factory, err)
        except StopRequested as stop:
            err.write(f"ebplan serve: stopped on request ({stop}) before the drives were started\n")
            return 0


def _serve(args: argparse.Namespace, factory: Callable[[ServiceConfig], DriveSetFactory], err: TextIO) -> int:
    from controller.daemon.daemon import Daemon
    from controller.daemon.errors import DaemonError
    from controller.daemon.security import SecurityError, command_security

    overrides = tuple(args.set or ())
    try:
        cfg = load_service_config(args.config, overrides)
        if not cfg.telemetry.enabled:
            raise ConfigError("telemetry.enabled: the daemon takes its commands over Zenoh; it needs telemetry")
        security = command_security(cfg)
    except (ConfigError, SecurityError) as exc:
        err.write(f"ebplan serve: configuration error: {exc}\n")
        return 2
    _logging(args.log_level)
    if cfg.commands.auth == "none":
        logger.warning(
            'commands.auth = "none": anyone who reaches %s may command this (simulated) robot',
            ", ".join(cfg.telemetry.listen),
        )
    daemon = Daemon(
        cfg,
        factory(cfg),
        Path(args.out) if args.out else None,
        security,
        reload=lambda: load_service_config(args.config, overrides),
    )

    async def main() -> int:
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGTERM, signal.SIGINT):
            loop.add_signal_handler(sig, daemon.request_shutdown, signal.Signals(sig).name)
        loop.add_signal_handler(signal.SIGHUP, daemon.reload_signal)
        try:
            await daemon.serve()
        finally:
            for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
                with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
                    loop.remove_signal_handler(sig)
        return 4 if daemon.internal_error else 0

    try:
        code = asyncio.run(main())
    except DaemonError as exc:
        what = "configuration error" if exc.exit_code == 2 else "start-up failed, nothing moved"
        err.write(f"ebplan serve: {what}: {exc}\n")
        return exc.exit_code
    except Exception as exc:  # a bug: the exit stack has stopped and closed what was started
        traceback.print_exc(file=err)
        err.write(f"ebplan serve: internal error: {type(exc).__name__}: {exc} (a bug; the axes were stopped)\n")
        return 4
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, signal.SIG_IGN)  # on the way out: a late signal changes nothing
    if code:
        err.write(f"ebplan serve: {daemon.shutdown_reason} (a bug; the axes were stopped and disabled)\n")
    else:
        err.write(f"ebplan serve: shut down: {daemon.shutdown_reason}\n")
    return code
