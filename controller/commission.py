"""Commissioning commands: ``ebplan home`` and ``ebplan drives scan`` (``docs/commissioning.md``).

- ``ebplan home [--config F] [--set K=V] [--axis N ...] [--at RAD]`` — opens the configured drive
  set (the EPOS2 drives, or the embedded simulation with ``sim.enabled``), enables it, homes the
  axes that have ``drives.axes[].homing`` (or those given, numbered from 1 as in ``drives.axes``)
  with the EPOS2's Homing Mode, prints where each axis is, disables and closes. ``--at RAD``: the
  joint angle the home position has on the robot (drawing or measurement); the line then says
  which ``zero_offset_rad`` makes the joint read that there. Exit 0 homed, 1 homing failed (the
  axis was halted), 2 configuration or usage, 3 the bus or the drives did not start. The
  reusable part is the driver's ``await axes.home(axes=...)`` (:meth:`drivers.epos2.Epos2Axes.home`).
- ``ebplan drives scan [--config F] [--listen S] [--no-reset]`` — the nodes on the configured bus
  (:func:`drivers.epos2.scan.scan`): node id, identity, firmware, compared with ``drives.axes``
  (missing, unexpected, another model); on SocketCAN also the link's bitrate and state
  (``ip -details``). Exit 0 when every configured axis answered as configured, 1 otherwise, 2
  configuration, 3 the bus (or another master on it).

Neither needs ``commissioning.done``: they are how it gets done. Both log through
:func:`controller.logs.setup_logging` (``--log-level``).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import shutil
import subprocess
import sys
from collections.abc import Callable, Sequence
from typing import Any, TextIO

from controller.config import ConfigError, ServiceConfig, load_service_config
from controller.logs import LEVELS, setup_logging

Factory = Callable[[ServiceConfig], Any]


def add_parsers(sub: Any, factory: Factory) -> None:
    """Register ``home`` and ``drives scan`` on the CLI's subparsers; ``factory`` picks the drive set."""
    home = sub.add_parser(
        "home",
        help="home the axes that have a reference (EPOS2 Homing Mode), then stop",
        description=__doc__.split("\n\n")[1] if __doc__ else None,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _common(home)
    home.add_argument(
        "--axis",
        type=int,
        action="append",
        metavar="N",
        help="home this axis (1-based, as in drivers.axes); repeatable; default every axis with homing",
    )
    home.add_argument(
        "--at",
        type=float,
        metavar="RAD",
        help="the joint angle of the home position on the robot: print the zero_offset_rad that gives it",
    )
    home.set_defaults(func=lambda a: home_command(a, factory))
    drives = sub.add_parser("drives", help="commissioning tools for the drives: scan")
    dsub = drives.add_subparsers(dest="drives_command", required=True)
    sc = dsub.add_parser("scan", help="list the CANopen nodes on the configured bus: id, identity, firmware")
    _common(sc)
    sc.add_argument("--listen", type=float, default=1.0, help="listen this long for boot-ups and heartbeats [s]")
    sc.add_argument(
        "--no-reset", action="store_true", help="do not send NMT reset communication: only nodes that beat are found"
    )
    sc.set_defaults(func=scan_command)


def _common(p: argparse.ArgumentParser) -> None:
    from controller.commands import common

    common.service_config(p)
    p.add_argument("--log-level", choices=LEVELS, default="warning", help="least severe level logged (default warning)")


def _load(args: argparse.Namespace, name: str, err: TextIO) -> ServiceConfig | None:
    try:
        return load_service_config(args.config, args.set or ())
    except ConfigError as exc:
        err.write(f"ebplan {name}: configuration error: {exc}\n")
        return None


# ---------------------------------------------------------------------------------------- home
def home_command(
    args: argparse.Namespace, factory: Factory, out: TextIO | None = None, err: TextIO | None = None
) -> int:
    """``ebplan home`` (module docstring); returns the exit code."""
    out, err = out or sys.stdout, err or sys.stderr
    cfg = _load(args, "home", err)
    if cfg is None:
        return 2
    setup_logging(args.log_level)
    n = len(cfg.drives.axes)
    homing = [k for k, a in enumerate(cfg.drives.axes) if a.homing is not None]
    if args.axis:
        bad = [k for k in args.axis if not 1 <= k <= n]
        if bad:
            err.write(f"ebplan home: --axis {bad[0]}: axes are numbered 1..{n} (drives.axes)\n")
            return 2
        chosen = [k - 1 for k in dict.fromkeys(args.axis)]
        missing = [k + 1 for k in chosen if k not in homing]
        if missing:
            err.write(
                f"ebplan home: axis {missing[0]} has no drives.axes[{missing[0] - 1}].homing (no reference "
                "configured): set its zero_offset_rad instead (docs/commissioning.md)\n"
            )
            return 2
    else:
        chosen = homing
    if not chosen:
        err.write(
            "ebplan home: no axis has drives.axes[].homing: nothing to home (set zero_offset_rad instead, "
            "docs/commissioning.md)\n"
        )
        return 2
    if args.at is not None and len(chosen) != 1:
        err.write("ebplan home: --at needs exactly one --axis\n")
        return 2
    try:
        return asyncio.run(_home(cfg, factory, chosen, args.at, out, err))
    except KeyboardInterrupt:
        err.write("ebplan home: interrupted\n")
        return 1


async def _home(
    cfg: ServiceConfig, factory: Factory, chosen: Sequence[int], at: float | None, out: TextIO, err: TextIO
) -> int:
    from controller.service.motion import MotionError, build_motion
    from drivers.errors import DriveError, HomingError

    try:
        motion = build_motion(cfg)  # the embedded simulation starts its robot at the path start
    except (MotionError, ValueError) as exc:
        err.write(f"ebplan home: {exc}\n")
        return 2
    started = False
    try:
        async with factory(cfg).open(cfg, motion) as axes:
            if not hasattr(axes, "home"):
                err.write("ebplan home: this drive set cannot home\n")
                return 2
            await axes.start()
            await axes.enable()
            started = True
            try:
                results = await axes.home(list(chosen))
            finally:
                with contextlib.suppress(DriveError):
                    await axes.disable()
    except HomingError as exc:
        err.write(f"ebplan home: {exc}\n")
        return 1
    except DriveError as exc:
        err.write(f"ebplan home: {'failed' if started else 'start-up failed, nothing moved'}: {exc}\n")
        return 1 if started else 3
    except OSError as exc:
        err.write(f"ebplan home: start-up failed, nothing moved: {exc}\n")
        return 3
    for r in results:
        out.write(r.line(number=r.axis + 1) + "\n")
        a = cfg.drives.axes[r.axis]
        if at is not None and a.homing is not None:
            # at the home position 0x6064 reads -home_offset_qc: sign · θ / G there, θ the encoder angle
            encoder_rad = a.sign * -a.homing.home_offset_qc * 2 * math.pi / (4 * a.encoder_lines * a.gear_ratio)
            out.write(
                f"axis {r.axis + 1}: for joint {at:.6g} rad at the home position, set "
                f"drives.axes[{r.axis}].zero_offset_rad = {at - encoder_rad:.6f}\n"
            )
    out.flush()
    return 0


# ---------------------------------------------------------------------------------------- scan
def scan_command(args: argparse.Namespace, out: TextIO | None = None, err: TextIO | None = None) -> int:
    """``ebplan drives scan`` (module docstring); returns the exit code."""
    out, err = out or sys.stdout, err or sys.stderr
    cfg = _load(args, "drives scan", err)
    if cfg is None:
        return 2
    if not (0.05 <= args.listen <= 60 and math.isfinite(args.listen)):
        err.write("ebplan drives scan: --listen must be within 0.05..60 s\n")
        return 2
    setup_logging(args.log_level)
    from drivers.bus import open_bus
    from drivers.epos2.scan import scan
    from drivers.errors import DriveError

    d = cfg.drives
    if cfg.sim.enabled:
        err.write(
            "ebplan drives scan: sim.enabled: the embedded simulation has no bus to scan "
            "(scan the simulated drives of another process through socketcand instead)\n"
        )
        return 2
    where = f"{d.interface} {d.channel}" + (f" at {d.host}:{d.port}" if d.interface == "socketcand" else "")
    out.write(f"bus: {where}; {_link(d.interface, d.channel)}\n")
    try:
        bus = open_bus(d)  # [drives] is a drivers.settings.BusSpec
        nodes = scan(
            bus,
            listen_s=args.listen,
            master_listen_s=d.master_listen_s,
            reset=not args.no_reset,
            host_node_id=d.host_node_id,
        )
    except DriveError as exc:
        err.write(f"ebplan drives scan: {exc}\n")
        return 3
    found = {n.node_id: n for n in nodes}
    out.write(f"{len(nodes)} node(s) answered\n")
    for info in nodes:
        out.write(info.describe() + "\n")
    problems = []
    for k, a in enumerate(d.axes):
        n = found.get(a.node_id)
        if n is None:
            problems.append(
                f"drives.axes[{k}] (node {a.node_id}): not on the bus (node id set on the drive's DIP "
                "switches? powered? wired? same bitrate?)"
            )
        elif n.model != a.model:
            problems.append(
                f"drives.axes[{k}] (node {a.node_id}): configured as EPOS2 {a.model}, the drive is "
                f"{('EPOS2 ' + n.model) if n.model else 'another device'}"
            )
    configured = {a.node_id for a in d.axes}
    problems += [f"node {n.node_id}: on the bus but not in drives.axes" for n in nodes if n.node_id not in configured]
    for p in problems:
        out.write(f"problem: {p}\n")
    out.write("all configured axes answered as configured\n" if not problems else f"{len(problems)} problem(s)\n")
    return 0 if not problems else 1


def _link(interface: str, channel: str) -> str:
    """The SocketCAN link's bitrate and state (``ip -details -json link show``), else why not."""
    if interface != "socketcan":
        return "bitrate: n/a (not SocketCAN)"
    ip = shutil.which("ip")
    if ip is None:
        return "bitrate: unknown (no `ip` command)"
    proc = subprocess.run(
        [ip, "-details", "-json", "link", "show", channel], capture_output=True, text=True, check=False, timeout=5
    )
    if proc.returncode != 0:
        return f"link: {proc.stderr.strip() or 'not found'}"
    try:
        (link,) = json.loads(proc.stdout)
        info = link.get("linkinfo", {}).get("info_data", {})
        bitrate = info.get("bittiming", {}).get("bitrate")
        return f"link {link.get('operstate', '?')}, bitrate {bitrate} bit/s, CAN state {info.get('state', '?')}"
    except (ValueError, TypeError, AttributeError):
        return "link: unreadable `ip -details -json` output"
