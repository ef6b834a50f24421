"""``ebplan serve`` and ``ebplan ctl``: the daemon and its command client (:mod:`controller.daemon`).

Both parse their own arguments (their parsers live with the daemon); ``register`` lists them in
``ebplan --help`` and :data:`DELEGATED` hands them the rest of the command line.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from typing import Any


def _serve(argv: Sequence[str]) -> int:
    from controller.commands.service import drive_factory
    from controller.daemon.entry import serve_command

    return serve_command(argv, drive_factory)


def _ctl(argv: Sequence[str]) -> int:
    from controller.daemon.ctl import main as ctl_main

    return ctl_main(argv)


#: commands that parse their own arguments (everything after the name is passed on)
DELEGATED: dict[str, Callable[[Sequence[str]], int]] = {"serve": _serve, "ctl": _ctl}


def parsers() -> dict[str, argparse.ArgumentParser]:
    """Their own parsers (for shell completion)."""
    from controller.daemon.ctl import build_parser as ctl_parser
    from controller.daemon.entry import build_parser as serve_parser

    return {"serve": serve_parser(), "ctl": ctl_parser()}


def register(sub: Any) -> None:
    sub.add_parser(
        "serve",
        add_help=False,
        help="run the controller daemon: idle until commanded over Zenoh (the systemd unit; --help)",
    )
    sub.add_parser(
        "ctl", add_help=False, help="command a running daemon: status, enable, run, stop, jog, goto-start, ... (--help)"
    )
