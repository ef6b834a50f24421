"""``ebplan monitor``, ``ebplan record`` and ``ebplan plot``: the engineer's side of the telemetry.

``ebplan record`` writes MCAP (:mod:`controller.views.recorder`); an ``--out`` ending in
``.jsonl`` writes the former JSON lines, one telemetry sample per line::

    {"stream": "planner", "t_recv": 1765562345.123, "payload": {"t": 1.02, "s": 0.11, ...}}

``ebplan plot`` draws a recording, a run's ``run.mcap`` or a ``trace.csv`` of ``ebplan run`` /
``ebplan sim`` (:mod:`controller.views.figures`).
"""

from __future__ import annotations

import json
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path as FsPath
from typing import Any, TextIO

from controller.telemetry import ZenohSettings, subscribe, tool_settings


def _settings(connect: list[str], mode: str) -> ZenohSettings:
    return tool_settings(connect, mode)


class Arrivals:
    """What a subscriber saw: samples per stream, and when the first one came."""

    def __init__(self) -> None:
        self.counts: dict[str, int] = {}
        self.first: float | None = None  #: monotonic time of the first sample
        self.seen = threading.Event()

    def add(self, stream: str) -> None:
        if self.first is None:
            self.first = time.monotonic()
        self.counts[stream] = self.counts.get(stream, 0) + 1
        self.seen.set()

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def report(self) -> str:
        """``N samples (planner 100, joints 100, status 2)`` or ``nothing``."""
        if not self.counts:
            return "nothing"
        return f"{self.total} samples ({', '.join(f'{k} {v}' for k, v in sorted(self.counts.items()))})"


def waiting_line(prefix: str, connect: list[str], wait_s: float | None) -> str:
    """What a subscriber waits for, said once at start (``ebplan monitor``/``record``)."""
    limit = f"; giving up after {wait_s:g} s with nothing seen" if wait_s else ""
    return f"waiting for telemetry on {prefix}/** from {', '.join(connect) or 'any peer'}{limit}\n"


def record(
    prefix: str,
    out: FsPath,
    connect: list[str],
    duration_s: float | None,
    mode: str = "peer",
    until_stopped: Callable[[], bool] | None = None,
    wait_s: float | None = None,
    arrivals: Arrivals | None = None,
) -> int:
    """Writes every sample under ``prefix`` to ``out`` until ``duration_s`` or a ``stopping`` status,
    or until ``wait_s`` passed with nothing seen; returns the samples written."""
    lock = threading.Lock()
    count = 0
    done = threading.Event()
    seen = arrivals or Arrivals()
    with out.open("w") as fh:

        def on_sample(stream: str, payload: dict[str, Any]) -> None:
            nonlocal count
            line = json.dumps({"stream": stream, "t_recv": time.time(), "payload": payload})
            with lock:
                fh.write(line + "\n")
                count += 1
            seen.add(stream)
            if stream == "status" and payload.get("state") == "stopping":
                done.set()

        session, sub = subscribe(_settings(connect, mode), prefix, on_sample)
        try:
            start = time.monotonic()
            deadline = None if duration_s is None else start + duration_s
            while not done.is_set() and (deadline is None or time.monotonic() < deadline):
                if until_stopped is not None and until_stopped():
                    break
                if wait_s and not seen.seen.is_set() and time.monotonic() - start > wait_s:
                    break
                done.wait(0.1)
            time.sleep(0.2)  # the last samples in flight
        finally:
            sub.undeclare()  # type: ignore[no-untyped-call]
            session.close()  # type: ignore[no-untyped-call]
    return count


def monitor(
    prefix: str,
    connect: list[str],
    duration_s: float | None,
    stream: TextIO = sys.stdout,
    mode: str = "peer",
    every_s: float = 0.5,
    wait_s: float | None = None,
    arrivals: Arrivals | None = None,
) -> int:
    """Prints the planner state (at most every ``every_s``) and every status message, until
    ``duration_s``, or until ``wait_s`` passed with nothing seen; returns the samples seen."""
    last = 0.0
    seen = arrivals or Arrivals()

    def on_sample(name: str, payload: dict[str, Any]) -> None:
        nonlocal last
        seen.add(name)
        now = time.monotonic()
        if name == "status":
            stream.write(
                f"[status] {payload.get('state')} overruns={payload.get('overruns')} "
                f"dropped={payload.get('dropped')} {payload.get('message', '')}\n"
            )
        elif name == "planner" and now - last >= every_s:
            last = now
            stream.write(
                "t={t:8.2f}s s={s:.4f} sd={sd:.4f} v={v:9.4f} budget={budget:.5g} "
                "e={error:+.3g} step={step_us:.0f}us\n".format(**payload)
            )
        stream.flush()

    session, sub = subscribe(_settings(connect, mode), prefix, on_sample)
    try:
        start = time.monotonic()
        deadline = None if duration_s is None else start + duration_s
        while deadline is None or time.monotonic() < deadline:
            if wait_s and not seen.seen.is_set() and time.monotonic() - start > wait_s:
                break
            time.sleep(0.1)
    except KeyboardInterrupt:
        pass
    finally:
        sub.undeclare()  # type: ignore[no-untyped-call]
        session.close()  # type: ignore[no-untyped-call]
    return seen.total


def plot(path: FsPath, out_dir: FsPath) -> list[FsPath]:
    """The figures of a recording (``.mcap``, ``.jsonl``) or a ``trace.csv``
    (:mod:`controller.views.figures`); :class:`~controller.views.figures.FigureError` if there is
    nothing to draw."""
    from controller.views.figures import plot_file

    return plot_file(path, out_dir)
