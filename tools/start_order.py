"""Measures what a recorder misses of a run's start, for both start orders (docs/service.md).

    python -m tools.start_order [--trials 5] [--json F]

A publisher process stands in for the service: :class:`controller.telemetry.Telemetry` on a free
loopback port, publishing ``planner`` samples at 50 Hz from its first instant (sample ``k`` at
``t = k / 50``). A subscriber stands in for ``ebplan record``: :func:`controller.telemetry.subscribe`.
Each trial starts one of them, waits ``W`` (0.5 … 3 s), starts the other, and reports the first
sample the subscriber got (``missed`` = its ``t``: how much of the run's start the recording lacks).

Settings compared: the former (Zenoh's default connect backoff 1 → 2 → 4 s, plain publishers and
subscriber) and the current (connect retried every ``CONNECT_RETRY_MS`` = 100 ms, publishers caching
``telemetry.history_s`` = 10 s, the subscriber querying them when it discovers them).
"""

from __future__ import annotations

import argparse
import json
import random
import socket
import statistics
import subprocess
import sys
import threading
import time
from typing import Any

from controller.streams import PlannerSample
from controller.telemetry import Telemetry, ZenohSettings, subscribe

RATE_HZ = 50.0
RUN_S = 4.0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _publish(port: int, history: int) -> None:
    tel = Telemetry(ZenohSettings(listen=(f"tcp/127.0.0.1:{port}",)), "ebplan/probe", "{}", history=(history, 0, 0))
    tel.start()
    t0 = time.monotonic()
    for k in range(int(RUN_S * RATE_HZ)):
        delay = t0 + k / RATE_HZ - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        tel.offer(PlannerSample(k / RATE_HZ, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 1.0, 1, 0))
    time.sleep(0.5)
    tel.stop()


def _trial(port: int, current: bool, recorder_first: bool, wait_s: float) -> dict[str, Any]:
    got: list[float] = []
    lock = threading.Lock()

    def on_sample(stream: str, payload: dict[str, Any]) -> None:
        if stream == "planner":
            with lock:
                got.append(float(payload["t"]))

    # the former: Zenoh's default connect backoff (1 s, doubling, at most 4 s)
    backoff = (
        {}
        if current
        else {"connect": {"retry": {"period_init_ms": 1000, "period_max_ms": 4000, "period_increase_factor": 2.0}}}
    )
    settings = ZenohSettings(listen=(), connect=(f"tcp/127.0.0.1:{port}",), extra=backoff)
    cmd = [
        sys.executable,
        "-m",
        "tools.start_order",
        "--publish",
        str(port),
        "--history",
        str(int(10 * RATE_HZ) if current else 0),
    ]
    if recorder_first:
        session, sub = subscribe(settings, "ebplan/probe", on_sample, history=current)
        time.sleep(wait_s)
        proc = subprocess.Popen(cmd)
    else:
        proc = subprocess.Popen(cmd)
        time.sleep(wait_s)
        session, sub = subscribe(settings, "ebplan/probe", on_sample, history=current)
    proc.wait(30)
    time.sleep(0.3)
    sub.undeclare()  # type: ignore[no-untyped-call]
    session.close()  # type: ignore[no-untyped-call]
    with lock:
        first = min(got) if got else float("nan")
        return {"received": len(got), "of": int(RUN_S * RATE_HZ), "missed_s": first}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tools.start_order", description=__doc__)
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--json", help="write the records to this file")
    ap.add_argument("--publish", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--history", type=int, default=0, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.publish:
        _publish(args.publish, args.history)
        return 0
    rng = random.Random(1)
    waits = [round(rng.uniform(0.5, 3.0), 2) for _ in range(args.trials)]
    records = []
    print(f"{'settings':10} {'order':16} {'n':>2} {'missed median':>14} {'missed max':>11} {'received':>9}")
    for current in (False, True):
        for recorder_first in (True, False):
            rows = [_trial(free_port(), current, recorder_first, w) for w in waits]
            missed = [r["missed_s"] for r in rows]
            received = [int(r["received"]) for r in rows]
            rec: dict[str, Any] = {
                "settings": "current" if current else "former",
                "recorder_first": recorder_first,
                "waits_s": waits,
                "missed_s": missed,
                "received": received,
            }
            records.append(rec)
            print(
                f"{rec['settings']:10} {'recorder first' if recorder_first else 'service first':16} "
                f"{len(rows):>2} {statistics.median(missed):>13.3f}s {max(missed):>10.3f}s "
                f"{min(received):>4}-{max(received)}/{rows[0]['of']}"
            )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(records, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
