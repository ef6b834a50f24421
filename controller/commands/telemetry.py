"""``ebplan monitor``, ``ebplan record``, ``ebplan view``: watching a running service's telemetry.

All three find the service the same way (``--connect``, ``--prefix``), log in the same way
(``--credentials FILE`` or ``$EBPLAN_CREDENTIALS``: one ``user:password`` line, ``ebplan ctl``'s
format), retry the connection every 100 ms and take the run from its first tick whatever the
start order (docs/service.md). They follow the service until it shuts down (its liveliness token
goes away) or they are stopped; when nothing arrives they say why: nothing listens at the
endpoint, the login was refused, or the link is up but no service runs under the prefix.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from controller.commands import common


def _subscriber(args: argparse.Namespace, name: str) -> int:
    """``monitor`` / ``record``: says what it waits for; exit 1 when nothing arrived (after
    ``--wait`` seconds, or by the end of ``--duration``; no file left), 2 on a bad endpoint,
    output or credentials file."""
    from pathlib import Path

    from controller.recording import Arrivals, monitor, record, waiting_line
    from controller.telemetry import TelemetryError, unreachable_reason

    wait = args.wait if args.wait > 0 else None
    try:
        settings = common.settings_of(args)
    except TelemetryError as exc:
        sys.stderr.write(f"ebplan {name}: {exc}\n")
        return 2
    sys.stderr.write(waiting_line(args.prefix, common.connect_of(args), wait))
    sys.stderr.flush()
    seen = Arrivals()
    why: list[str] = []

    def unreached(session: Any) -> None:
        why.append(str(unreachable_reason(settings, session, args.prefix)))

    try:
        if name == "record":
            try:
                out = Path(args.out)
                if args.ros2 and out.suffix in (".mcap", ".jsonl"):
                    sys.stderr.write(f"ebplan record: --ros2 writes a directory; --out {args.out} names a file\n")
                    return 2
                out.parent.mkdir(parents=True, exist_ok=True)
                if out.suffix == ".jsonl" and not args.ros2:  # the former format, kept for scripts
                    n = record(
                        settings, args.prefix, out, args.duration, wait_s=wait, arrivals=seen, on_unreached=unreached
                    )
                    if n:
                        print(f"recorded {n} samples to {args.out}")
                else:
                    from controller.views.recorder import record as record_file

                    rec, _ = record_file(
                        settings,
                        args.prefix,
                        out,
                        args.duration,
                        wait_s=wait,
                        arrivals=seen,
                        ros2=args.ros2,
                        on_unreached=unreached,
                    )
                    _recorded(rec, out)
            except OSError as exc:
                sys.stderr.write(f"ebplan record: --out {args.out}: {exc.strerror or exc}\n")
                return 2
        else:
            monitor(settings, args.prefix, args.duration, wait_s=wait, arrivals=seen, on_unreached=unreached)
    except TelemetryError as exc:
        sys.stderr.write(f"ebplan {name}: {exc}\n")
        return 2
    if not seen.total:
        limit = (
            f"within --wait {args.wait:g} s"
            if wait and (args.duration is None or args.duration > args.wait)
            else f"in --duration {args.duration:g} s"
            if args.duration
            else ""
        )
        reason = why[0] if why else f"is the service running, and reachable at {', '.join(common.connect_of(args))}?"
        sys.stderr.write(f"ebplan {name}: nothing arrived on {args.prefix}/** {limit}: {reason}\n")
        return 1
    sys.stderr.write(f"ebplan {name}: received {seen.report()}\n")
    return 0


def _recorded(rec: Any, out: Any) -> None:
    from controller.views.recorder import BagRecording

    if not rec.samples:
        return
    first = "" if rec.first_t is None else f", from t = {rec.first_t:.3f} s of the run"
    if isinstance(rec, BagRecording):
        if rec.problem:
            sys.stderr.write(f"ebplan record: no ROS 2 messages: {rec.problem}\n")
            return
        counts = ", ".join(f"{topic} {n}" for topic, n in rec.bag.counts.items())
        print(f"recorded {rec.samples} samples ({rec.messages} messages{first}: {counts}) to the rosbag2 {out}")
    else:
        print(f"recorded {rec.samples} samples ({rec.writer.messages} messages{first}) to {out}")


def _monitor(args: argparse.Namespace) -> int:
    return _subscriber(args, "monitor")


def _record(args: argparse.Namespace) -> int:
    return _subscriber(args, "record")


def _view(args: argparse.Namespace) -> int:
    from controller.telemetry import TelemetryError, login_fragment
    from controller.views.live import ViewError, serve

    def ready(view: object) -> None:
        print(
            f"ebplan view: serving {args.prefix}/** from {', '.join(common.connect_of(args))} at {view.url}"  # type: ignore[attr-defined]
            " (Foxglove: Open connection, Foxglove WebSocket; layout: controller/views/layout.json)",
            flush=True,
        )

    def say(line: str) -> None:
        print(f"ebplan view: {line}", flush=True)

    try:
        stats = serve(
            args.prefix,
            common.connect_of(args),
            host=args.host,
            port=args.port,
            duration_s=args.duration,
            mode=args.mode,
            on_ready=ready,
            login=login_fragment(args.credentials),
            say=say,
        )
    except TelemetryError as exc:
        sys.stderr.write(f"ebplan view: {exc}\n")
        return 2
    except ViewError as exc:
        sys.stderr.write(f"ebplan view: {exc}\n")
        return 1 if "login" in str(exc) else 2
    print(f"ebplan view: {stats.samples} samples bridged ({stats.ended})")
    return 0


def register(sub: Any) -> None:
    mon = sub.add_parser(
        "monitor",
        help="print a running service's planner state and status lines",
        description="Print the planner state of a running service twice a second and every status "
        "message, until the service shuts down or --duration.",
    )
    common.telemetry(mon)
    mon.set_defaults(func=_monitor)
    rec = sub.add_parser(
        "record",
        help="record a running service's telemetry into an MCAP file (or a rosbag2 directory)",
        description="Record the telemetry of a running service into an MCAP file (Foxglove, "
        "PlotJuggler, Rerun open it) with the service's effective config and the software versions "
        "inside, or with --ros2 into a rosbag2 directory (ros2 bag play, Foxglove). It follows the "
        "service across runs, stops and faults until SIGINT/SIGTERM, --duration or the service shuts "
        "down; started before or after the service, the file begins at the run's first tick; with "
        "nothing received there is no file.",
    )
    common.telemetry(rec)
    rec.add_argument(
        "--out",
        required=True,
        metavar="PATH",
        help="the .mcap file to write (a name ending in .jsonl: JSON lines, the former format); "
        "with --ros2 the rosbag2 directory",
    )
    rec.add_argument(
        "--ros2",
        action="store_true",
        help="write a rosbag2 directory (metadata.yaml + MCAP, CDR): /joint_states, /tf, "
        "/robot_description and the controller state, named as the service's telemetry.ros2",
    )
    rec.set_defaults(func=_record)
    view = sub.add_parser(
        "view",
        help="serve a running service's telemetry to Foxglove, live (extra: view)",
        description="A Foxglove WebSocket server (subprotocols foxglove.sdk.v1 and "
        "foxglove.websocket.v1) bridging a running service's telemetry, with its URDF and link "
        "chain for the 3D panel: in Foxglove open a connection to ws://HOST:PORT and import the "
        "layout controller/views/layout.json. It waits for the service and ends when it shuts down.",
    )
    common.telemetry(view, waits=False)
    view.add_argument("--host", default="127.0.0.1", help="the address to serve on (default 127.0.0.1)")
    view.add_argument("--port", type=int, default=8765, help="the WebSocket port (default 8765; 0: any free one)")
    view.set_defaults(func=_view)
