"""``ebplan ctl``: command a running daemon (``ebplan serve``) over Zenoh.

    ebplan ctl [--connect ENDPOINT] [--prefix P] [--credentials FILE] COMMAND ...

Each invocation opens a Zenoh session to the daemon (logging in with ``user:password`` from
``--credentials`` or ``$EBPLAN_CREDENTIALS``), waits for the daemon's liveliness token, takes the
lease (one command source at a time), sends the command, prints the reply and releases the lease.
``stop`` and ``quick-stop`` need no lease. ``run --wait`` and ``goto-start --wait`` keep renewing
the lease until the motion ends: if this process dies, the lease runs out and the daemon stops
the motion. ``jog`` sends jog commands for ``--duration`` seconds; when they stop, the daemon's
dead-man stops the axis.

Exit codes: 0 accepted (``run --wait``: the run completed; its summary printed as JSON);
1 refused (the reason on stderr) or the run did not complete; 2 usage error; 3 no daemon, or no
reply (not logged in, or not an operator: the daemon's access control drops other users'
commands).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import socket
import sys
import time
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

DEFAULT_CONNECT = "tcp/127.0.0.1:7447"
COMMANDS = (
    "status",
    "enable",
    "disable",
    "goto-start",
    "run",
    "budget",
    "stop",
    "quick-stop",
    "reset",
    "jog",
    "reload",
    "shutdown",
)


class CtlError(Exception):
    """Ends the command with a message and an exit code."""

    def __init__(self, message: str, code: int) -> None:
        super().__init__(message)
        self.code = code


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="ebplan ctl",
        description="Command a running ebplan daemon (ebplan serve).",
        epilog=__doc__.split("Exit codes: ", 1)[-1] if __doc__ else None,
    )
    p.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help=f"the daemon's Zenoh endpoint (default {DEFAULT_CONNECT})",
    )
    p.add_argument(
        "--prefix",
        default=os.environ.get("EBPLAN_PREFIX", "ebplan/tetis"),
        help="the daemon's key prefix <telemetry.prefix>/<robot_id> (default ebplan/tetis)",
    )
    p.add_argument(
        "--credentials",
        default=os.environ.get("EBPLAN_CREDENTIALS"),
        metavar="FILE",
        help="a file holding user:password (default $EBPLAN_CREDENTIALS)",
    )
    p.add_argument("--connect-timeout", type=float, default=5.0, help="wait this long for the daemon [s]")
    p.add_argument("--timeout", type=float, default=30.0, help="wait this long for a reply [s]")
    p.add_argument("--lease-s", type=float, default=None, help="lease time to ask for (default: the daemon's)")
    p.add_argument("--json", action="store_true", help="print the whole reply as JSON")
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--json", action="store_true", default=argparse.SUPPRESS, help="print the reply as JSON")
    sub = p.add_subparsers(dest="command", required=True)

    def add(name: str, text: str) -> argparse.ArgumentParser:
        return sub.add_parser(name, help=text, parents=[common])

    add("status", "print the state name (--json: everything)")
    st = add("stop", "ramp to zero and hold")
    st.add_argument("--wait", action="store_true", help="until the ramp has ended")
    for name, text in (
        ("enable", "power the drives, hold position"),
        ("disable", "ramp to zero, power off"),
        ("quick-stop", "quick stop, then disabled"),
        ("reset", "reset the drives' faults"),
        ("reload", "re-read the configuration (idle)"),
        ("shutdown", "stop the daemon"),
    ):
        add(name, text)
    g = add("goto-start", "slow move to a path's first point")
    g.add_argument("path", nargs="?", help="a named path (default: [path])")
    g.add_argument("--wait", action="store_true", help="until it has arrived")
    r = add("run", "run a path under an energy budget")
    r.add_argument("--path", help="a named path of the daemon's configuration (default: [path])")
    r.add_argument("--path-file", help="a TOML file with a [path] table, sent with the command")
    r.add_argument("--budget", type=float, help="the path's budget (budget.initial's unit)")
    r.add_argument("--budget-source", choices=["currents", "model", "reservoir"])
    r.add_argument("--wait", action="store_true", help="until the run ends; exit 0 only if it completed")
    b = add("budget", "change the running path's budget")
    b.add_argument("budget", type=float)
    j = add("jog", "jog one axis while this runs (dead-man)")
    j.add_argument("axis", type=int, help="1-based axis number")
    j.add_argument("velocity", type=float, help="joint speed [rad/s]")
    j.add_argument("--duration", type=float, default=1.0, help="keep jogging this long [s] (default 1, at most 60)")
    return p


def credentials(path: str | None) -> dict[str, Any]:
    """The Zenoh fragment that logs in with the ``user:password`` of ``path`` ({} without one; the
    one format of every tool: :func:`controller.telemetry.login_fragment`)."""
    from controller.telemetry import TelemetryError, login_fragment

    try:
        return login_fragment(path)
    except TelemetryError as exc:
        raise CtlError(str(exc), 2) from None


class Ctl:
    """One ``ebplan ctl`` invocation's session with the daemon."""

    def __init__(self, args: argparse.Namespace) -> None:
        from controller.telemetry import CommandClient, TelemetryError, ZenohSettings

        self.args = args
        self.client_name = f"ctl@{socket.gethostname()}:{os.getpid()}"
        connect = tuple(args.connect or [DEFAULT_CONNECT])
        settings = ZenohSettings(mode="peer", listen=(), connect=connect, extra=credentials(args.credentials))
        try:
            self.client = CommandClient(settings, args.prefix)
        except TelemetryError as exc:
            raise CtlError(str(exc), 3) from None
        self.token: str | None = None
        self.ttl = 3.0
        self._renewed = 0.0
        if not self.client.wait_for_daemon(args.connect_timeout):
            self.client.close()
            raise CtlError(f"{self.client.why_not()} (waited {args.connect_timeout:g} s)", 3)

    def close(self) -> None:
        self.client.close()

    def send(self, command: str, args: dict[str, Any] | None = None, timeout: float | None = None) -> dict[str, Any]:
        body = {"schema": "ebplan.command/v1", "client": self.client_name, "lease": self.token, "args": args or {}}
        wait = self.args.timeout if timeout is None else timeout
        reply = self.client.query(f"cmd/{command}", json.dumps(body), wait)
        if reply is None:
            raise CtlError(
                f"{command}: no reply within {wait:g} s (not an operator: the daemon's access control "
                "drops other users' commands; or the daemon is gone)",
                3,
            )
        return reply

    def state(self) -> dict[str, Any]:
        reply = self.client.query("state", "", self.args.timeout)
        if reply is None:
            raise CtlError("status: no reply", 3)
        return reply

    def acquire(self) -> None:
        args: dict[str, Any] = {"action": "acquire"}
        if self.args.lease_s is not None:
            args["ttl_s"] = self.args.lease_s
        reply = self.send("lease", args)
        if not reply.get("accepted"):
            raise CtlError(f"lease refused: {reply.get('reason')}", 1)
        lease = reply.get("lease") or {}
        self.token = lease.get("token")
        self.ttl = float(lease.get("expires_in_s") or 3.0)
        self._renewed = time.monotonic()

    def renew_due(self) -> None:
        if self.token is not None and time.monotonic() - self._renewed > self.ttl / 3.0:
            reply = self.send("lease", {"action": "renew"})
            if not reply.get("accepted"):
                raise CtlError(f"lease lost: {reply.get('reason')}", 1)
            self._renewed = time.monotonic()

    def release(self) -> None:
        if self.token is not None:
            with contextlib.suppress(CtlError):  # else it runs out by itself
                self.send("lease", {"action": "release"}, timeout=2.0)
            self.token = None


def _out(args: argparse.Namespace, reply: dict[str, Any]) -> int:
    """Prints the reply (to stderr before a --wait, whose stdout is the run's summary); 1 if refused."""
    wait = getattr(args, "wait", False)
    if args.json and not wait:
        print(json.dumps(reply, indent=2))
    if not reply.get("accepted"):
        sys.stderr.write(
            f"ebplan ctl: {reply.get('command')} refused: {reply.get('reason')} (state {reply.get('state')})\n"
        )
        return 1
    if not args.json or wait:
        reason = reply.get("reason") or "accepted"
        line = f"{reply.get('command')}: {reason} (state {reply.get('state')})"
        if wait:
            sys.stderr.write(line + "\n")
        else:
            print(line)
    return 0


def _path_config(path_file: str) -> dict[str, Any]:
    try:
        data = tomllib.loads(Path(path_file).read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise CtlError(f"--path-file {path_file}: {exc}", 2) from None
    table = data.get("path", data)
    if not isinstance(table, dict):
        raise CtlError(f"--path-file {path_file}: no [path] table", 2)
    return table


def _wait_run(ctl: Ctl, run_id: str) -> int:
    """Until the daemon's last run is ``run_id``; prints its summary; 0 if it completed."""
    while True:
        ctl.renew_due()
        state = ctl.state()
        last = state.get("last_run") or {}
        if last.get("run_id") == run_id and (state.get("run") or {}).get("run_id") != run_id:
            print(json.dumps(last, indent=2))
            return 0 if last.get("completed") else 1
        time.sleep(0.2)


def _wait_leaves(ctl: Ctl, command: str, transient: str) -> int:
    """Until the state is no longer ``transient``; 0 if it is then ``ready``."""
    while True:
        ctl.renew_due()
        state = ctl.state()
        if state.get("state") != transient:
            sys.stderr.write(f"{command}: {state.get('state')}: {state.get('message')}\n")
            return 0 if state.get("state") == "ready" else 1
        time.sleep(0.1)


def _jog(ctl: Ctl, args: argparse.Namespace) -> int:
    duration = min(max(args.duration, 0.0), 60.0)
    body = {"axis": args.axis, "velocity_rad_s": args.velocity}
    reply = ctl.send("jog", body)
    if not reply.get("accepted"):
        return _out(args, reply)
    interval = min(0.1, float(reply.get("data", {}).get("timeout_s", 0.3)) / 3.0)
    end = time.monotonic() + duration
    sent = 1
    while time.monotonic() < end:
        time.sleep(interval)
        reply = ctl.send("jog", body)
        sent += 1
        if not reply.get("accepted"):
            return _out(args, reply)
    print(
        f"jog: axis {args.axis} at {args.velocity:g} rad/s, {sent} commands over {duration:g} s; the dead-man "
        "stops it now"
    )
    return 0


def run_ctl(args: argparse.Namespace) -> int:
    if args.command == "jog" and args.axis < 1:
        raise CtlError("jog: axes are numbered from 1", 2)
    path_config = _path_config(args.path_file) if args.command == "run" and args.path_file else None
    ctl = Ctl(args)
    try:
        if args.command == "status":
            state = ctl.state()
            if args.json:
                print(json.dumps(state, indent=2))
            else:
                print(state.get("state"))
            return 0
        if args.command not in ("stop", "quick-stop"):
            ctl.acquire()
        try:
            if args.command == "jog":
                return _jog(ctl, args)
            body: dict[str, Any] = {}
            if args.command == "run":
                body = {
                    k: v
                    for k, v in (
                        ("path", args.path),
                        ("path_config", path_config),
                        ("budget", args.budget),
                        ("budget_source", args.budget_source),
                    )
                    if v is not None
                }
            elif args.command == "goto-start":
                body = {"path": args.path} if args.path else {}
            elif args.command == "budget":
                body = {"budget": args.budget}
            reply = ctl.send(args.command, body)
            code = _out(args, reply)
            if code or not getattr(args, "wait", False):
                return code
            if args.command == "run":
                return _wait_run(ctl, str(reply.get("data", {}).get("run_id")))
            return _wait_leaves(ctl, args.command, "moving" if args.command == "goto-start" else "stopping")
        except KeyboardInterrupt:
            sys.stderr.write("ebplan ctl: interrupted: stopping\n")
            ctl.send("stop", {}, timeout=5.0)
            return 1
        finally:
            ctl.release()
    finally:
        ctl.close()


def main(argv: Sequence[str]) -> int:
    """``ebplan ctl ARGS``: the exit code."""
    try:
        args = build_parser().parse_args(list(argv))
    except SystemExit as exc:
        return 0 if exc.code in (0, None) else 2
    try:
        return run_ctl(args)
    except BrokenPipeError:  # stdout closed early (| head): nothing more to say
        return 0
    except CtlError as exc:
        sys.stderr.write(f"ebplan ctl: {exc}\n")
        return exc.code
