"""The arguments every command spells the same way."""

from __future__ import annotations

import argparse
import os
from typing import Any

DEFAULT_CONNECT = "tcp/127.0.0.1:7447"
DEFAULT_PREFIX = "ebplan/tetis"
SERVICE_CONFIG_HELP = "service configuration file (TOML; default: the embedded demo, controller/config/demo.toml)"


def service_config(p: argparse.ArgumentParser) -> None:
    """``--config FILE`` (a service configuration) and ``--set KEY=VALUE``."""
    p.add_argument("--config", metavar="FILE", help=SERVICE_CONFIG_HELP)
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override one key of the configuration, the value as TOML (repeatable; docs/config.md)",
    )


def scenario(p: argparse.ArgumentParser, what: str = "the scenario") -> None:
    """``SCENARIO`` (a built-in name or a .toml file), ``--variant`` and ``--set``."""
    p.add_argument(
        "scenario",
        metavar="SCENARIO",
        help=f"{what}: a built-in scenario name (ebplan sim --list) or a scenario .toml file",
    )
    p.add_argument("--variant", help="a [variants.NAME] table of the scenario (ebplan sim --list)")
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override one key of the scenario, the value as TOML (repeatable; docs/config.md)",
    )
    p.add_argument("--config", help=argparse.SUPPRESS, action=_NotAScenario)


class _NotAScenario(argparse.Action):
    """``--config`` on a scenario command: say what it means here instead."""

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: Any,
        option_string: str | None = None,
    ) -> None:
        parser.error(
            f"--config names a service configuration; this command takes a scenario as its argument: "
            f"{parser.prog} {values}"
        )


def telemetry(p: argparse.ArgumentParser, waits: bool = True) -> None:
    """Where the service is: ``--connect``, ``--prefix``, ``--mode``, ``--credentials``; how long:
    ``--duration``, ``--wait``."""
    p.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help=f"Zenoh endpoint of the service (repeatable; default {DEFAULT_CONNECT})",
    )
    p.add_argument(
        "--prefix",
        default=DEFAULT_PREFIX,
        help=f"the service's key prefix <telemetry.prefix>/<telemetry.robot_id> (default {DEFAULT_PREFIX})",
    )
    p.add_argument("--mode", default="peer", choices=["peer", "client"], help="Zenoh session mode (default peer)")
    p.add_argument(
        "--credentials",
        default=os.environ.get("EBPLAN_CREDENTIALS"),
        metavar="FILE",
        help="log in with the user:password line of FILE (default $EBPLAN_CREDENTIALS; ebplan ctl's format)",
    )
    p.add_argument("--duration", type=float, metavar="S", help="stop after this many seconds")
    if waits:
        p.add_argument(
            "--wait",
            type=float,
            default=10.0,
            metavar="S",
            help="give up (exit 1) after this many seconds with nothing received; 0: wait for ever (default 10)",
        )


def connect_of(args: argparse.Namespace) -> list[str]:
    return list(args.connect or [DEFAULT_CONNECT])


def settings_of(args: argparse.Namespace) -> Any:
    """The tool's Zenoh session (:func:`controller.telemetry.tool_settings`, logged in with
    ``--credentials``); raises TelemetryError naming an unreadable credentials file."""
    from controller.telemetry import login_fragment, tool_settings

    return tool_settings(connect_of(args), args.mode, login_fragment(args.credentials))
