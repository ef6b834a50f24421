"""``ebplan monitor``, ``ebplan record``, ``ebplan view``: watching a running service's telemetry.

All three find the service the same way (``--connect``, ``--prefix``), retry the connection every
100 ms and take the run from its first tick whatever the start order (docs/service.md).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from controller.commands import common


def _subscriber(args: argparse.Namespace, name: str) -> int:
    """``monitor`` / ``record``: says what it waits for; exit 1 when nothing arrived (after
    ``--wait`` seconds, or by the end of ``--duration``), 2 on a bad endpoint."""
    from pathlib import Path

    from controller.recording import Arrivals, monitor, record, waiting_line
    from controller.telemetry import TelemetryError

    wait = args.wait if args.wait > 0 else None
    sys.stderr.write(waiting_line(args.prefix, common.connect_of(args), wait))
    sys.stderr.flush()
    seen = Arrivals()
    try:
        if name == "record":
            try:
                out = Path(args.out)
                out.parent.mkdir(parents=True, exist_ok=True)
                if out.suffix == ".jsonl":  # the former format, kept for scripts that read it
                    n = record(
                        args.prefix,
                        out,
                        common.connect_of(args),
                        args.duration,
                        mode=args.mode,
                        wait_s=wait,
                        arrivals=seen,
                    )
                    print(f"recorded {n} samples to {args.out}")
                else:
                    from controller.views.recorder import record_mcap

                    rec = record_mcap(
                        args.prefix,
                        out,
                        common.connect_of(args),
                        args.duration,
                        mode=args.mode,
                        wait_s=wait,
                        arrivals=seen,
                    )
                    first = "" if rec.first_t is None else f", from t = {rec.first_t:.3f} s of the run"
                    print(f"recorded {rec.samples} samples ({rec.writer.messages} messages{first}) to {out}")
            except OSError as exc:
                sys.stderr.write(f"ebplan record: --out {args.out}: {exc.strerror or exc}\n")
                return 2
        else:
            monitor(args.prefix, common.connect_of(args), args.duration, mode=args.mode, wait_s=wait, arrivals=seen)
    except TelemetryError as exc:
        sys.stderr.write(f"ebplan {name}: {exc}\n")
        return 2
    if not seen.total:
        why = (
            f"within --wait {args.wait:g} s"
            if wait and (args.duration is None or args.duration > args.wait)
            else f"in --duration {args.duration:g} s"
            if args.duration
            else ""
        )
        sys.stderr.write(
            f"ebplan {name}: nothing arrived on {args.prefix}/** {why} (is the service running, "
            f"and reachable at {', '.join(common.connect_of(args))}?)\n"
        )
        return 1
    sys.stderr.write(f"ebplan {name}: received {seen.report()}\n")
    return 0


def _monitor(args: argparse.Namespace) -> int:
    return _subscriber(args, "monitor")


def _record(args: argparse.Namespace) -> int:
    return _subscriber(args, "record")


def _view(args: argparse.Namespace) -> int:
    from controller.views.live import ViewError, serve

    def ready(view: object) -> None:
        print(
            f"ebplan view: serving {args.prefix}/** from {', '.join(common.connect_of(args))} at {view.url}"  # type: ignore[attr-defined]
            " (Foxglove: Open connection, Foxglove WebSocket; layout: controller/views/layout.json)",
            flush=True,
        )

    try:
        stats = serve(
            args.prefix,
            common.connect_of(args),
            host=args.host,
            port=args.port,
            duration_s=args.duration,
            mode=args.mode,
            on_ready=ready,
        )
    except ViewError as exc:
        sys.stderr.write(f"ebplan view: {exc}\n")
        return 2
    print(f"ebplan view: {stats.samples} samples bridged")
    return 0


def register(sub: Any) -> None:
    mon = sub.add_parser(
        "monitor",
        help="print a running service's planner state and status lines",
        description="Print the planner state of a running service twice a second and every status message.",
    )
    common.telemetry(mon)
    mon.set_defaults(func=_monitor)
    rec = sub.add_parser(
        "record",
        help="record a running service's telemetry into an MCAP file",
        description="Record the telemetry of a running service into an MCAP file (Foxglove, "
        "PlotJuggler, Rerun open it) with the service's effective config and the "
        "software versions inside; stops when the service stops. Start it before or "
        "after the service: the file begins at the run's first tick.",
    )
    common.telemetry(rec)
    rec.add_argument(
        "--out",
        required=True,
        metavar="FILE",
        help="the .mcap file to write (a name ending in .jsonl: JSON lines, the former format)",
    )
    rec.set_defaults(func=_record)
    view = sub.add_parser(
        "view",
        help="serve a running service's telemetry to Foxglove, live (extra: view)",
        description="A Foxglove WebSocket server bridging a running service's telemetry: in "
        "Foxglove open a connection to ws://HOST:PORT and import the layout "
        "controller/views/layout.json.",
    )
    common.telemetry(view, waits=False)
    view.add_argument("--host", default="127.0.0.1", help="the address to serve on (default 127.0.0.1)")
    view.add_argument("--port", type=int, default=8765, help="the WebSocket port (default 8765; 0: any free one)")
    view.set_defaults(func=_view)
