"""``ebplan monitor``, ``ebplan record`` and ``ebplan plot``: the engineer's side of the telemetry.

``ebplan record`` writes MCAP (:mod:`controller.views.recorder`), or a rosbag2 directory with
``--ros2``; an ``--out`` ending in ``.jsonl`` writes the former JSON lines, one telemetry sample
per line::

    {"stream": "planner", "t_recv": 1765562345.123, "payload": {"t": 1.02, "s": 0.11, ...}}

A recorder follows the service (:func:`follow`): across runs, stops and faults of a daemon, until
it is stopped (SIGINT, SIGTERM, ``--duration``) or the service shuts down (its liveliness token
``<prefix>/alive`` goes away); with nothing seen within ``--wait`` it gives up and leaves no file.

``ebplan plot`` draws a recording, a run's ``run.mcap`` or a ``trace.csv`` of ``ebplan run`` /
``ebplan sim`` (:mod:`controller.views.figures`).
"""

from __future__ import annotations

import contextlib
import json
import math
import signal
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path as FsPath
from typing import Any, Protocol, TextIO

from controller.telemetry import ZenohSettings, subscribe, watch_alive

#: how many times (once a second) a recorder asks a silent service for its config before it goes on without
CONFIG_ASKS = 10
#: at the end a recorder takes samples until none came for QUIET_S, at most QUIET_MAX_S [s]
QUIET_S, QUIET_MAX_S = 0.3, 5.0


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


class Sink(Protocol):
    """What :func:`follow` feeds: every sample, and the service's config once it has answered."""

    def on_sample(self, stream: str, payload: dict[str, Any], ns: int | None) -> None: ...

    def describe_service(self, config: dict[str, Any] | None) -> None: ...


class Followed:
    """How a :func:`follow` went: samples per stream, and why it ended."""

    def __init__(self, arrivals: Arrivals | None = None) -> None:
        self.arrivals = arrivals or Arrivals()
        self.ended = ""  #: signal, duration, wait, stopped, service ended
        self.session: Any = None  #: the session, open while following (for the caller's diagnosis)


def follow(
    settings: ZenohSettings,
    prefix: str,
    sink: Sink,
    duration_s: float | None = None,
    wait_s: float | None = None,
    until_stopped: Callable[[], bool] | None = None,
    on_first: Callable[[], None] | None = None,
    arrivals: Arrivals | None = None,
    on_unreached: Callable[[Any], None] | None = None,
) -> Followed:
    """Feeds ``<prefix>/**`` (with the publishers' history) to ``sink`` until SIGTERM/SIGINT,
    ``duration_s``, ``until_stopped()``, ``wait_s`` with nothing seen, or the service's liveliness
    token going away after it was seen (the service shut down); a daemon's runs, stops and faults
    in between are all recorded. When the first sample arrives it asks the service for its config
    (``…/config``) and hands it to ``sink.describe_service``; ``on_unreached(session)`` runs just
    before a ``wait_s`` give-up, while the session is open (to say why nothing came)."""
    from controller.telemetry import query_config

    done = Followed(arrivals)
    stop = threading.Event()
    gone = threading.Event()
    alive = threading.Event()
    previous: dict[signal.Signals, Any] = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGTERM, signal.SIGINT):
            previous[sig] = signal.signal(sig, lambda *_: stop.set())

    last = [time.monotonic()]

    def on_sample(stream: str, payload: dict[str, Any], ns: int | None) -> None:
        done.arrivals.add(stream)
        sink.on_sample(stream, payload, ns)
        last[0] = time.monotonic()

    def on_alive(present: bool) -> None:
        if present:
            alive.set()
            gone.clear()
        elif alive.is_set():
            gone.set()

    try:
        session, sub = subscribe(settings, prefix, lambda s, p: None, on_timed=on_sample)
        done.session = session
        token = None
        try:
            token = watch_alive(session, prefix, on_alive)
            start = time.monotonic()
            deadline = None if duration_s is None else start + duration_s
            described, asked, asks = False, -math.inf, 0
            while True:
                if stop.is_set():
                    done.ended = "signal"
                    break
                if deadline is not None and time.monotonic() >= deadline:
                    done.ended = "duration"
                    break
                if until_stopped is not None and until_stopped():
                    done.ended = "stopped"
                    break
                if gone.is_set():
                    done.ended = "service ended"
                    break
                if wait_s and not done.arrivals.seen.is_set() and time.monotonic() - start > wait_s:
                    done.ended = "wait"
                    if on_unreached is not None:
                        on_unreached(session)
                    break
                if done.arrivals.seen.is_set() and not described and time.monotonic() - asked >= 1.0:
                    if asks == 0 and on_first is not None:
                        on_first()
                    asked, asks = time.monotonic(), asks + 1
                    config = query_config(session, prefix)
                    if config is not None or asks >= CONFIG_ASKS:  # asked once a second, then without
                        described = True
                        sink.describe_service(config)
                stop.wait(0.05)
            # the last samples in flight: the service's token can go before a subscriber that came
            # late (catching up on the cache) has taken every sample, so wait for the flow to stop
            end = time.monotonic()
            while time.monotonic() - last[0] < QUIET_S and time.monotonic() - end < QUIET_MAX_S:
                time.sleep(0.05)
        finally:
            for declared in (sub, token):
                with contextlib.suppress(Exception):  # a dead transport: nothing left to lose
                    if declared is not None:
                        declared.undeclare()  # type: ignore[no-untyped-call]
            session.close()  # type: ignore[no-untyped-call]
            done.session = None
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return done


class JsonLines:
    """The former recording format: one JSON line per sample (``--out F.jsonl``)."""

    def __init__(self, out: FsPath) -> None:
        self.out = out
        self._fh = out.open("w")
        self._lock = threading.Lock()
        self.count = 0

    def on_sample(self, stream: str, payload: dict[str, Any], ns: int | None) -> None:
        line = json.dumps({"stream": stream, "t_recv": time.time(), "payload": payload})
        with self._lock:
            self._fh.write(line + "\n")
            self.count += 1

    def describe_service(self, config: dict[str, Any] | None) -> None:
        pass

    def close(self) -> None:
        """Closes the file; removes it when nothing was written."""
        with self._lock:
            self._fh.close()
            if not self.count:
                self.out.unlink(missing_ok=True)


def record(
    settings: ZenohSettings,
    prefix: str,
    out: FsPath,
    duration_s: float | None,
    until_stopped: Callable[[], bool] | None = None,
    wait_s: float | None = None,
    arrivals: Arrivals | None = None,
    on_unreached: Callable[[Any], None] | None = None,
) -> int:
    """Writes every sample under ``prefix`` to ``out`` (JSON lines) while :func:`follow` goes;
    returns the samples written (0: no file left)."""
    sink = JsonLines(out)
    try:
        follow(
            settings,
            prefix,
            sink,
            duration_s,
            wait_s,
            until_stopped,
            arrivals=arrivals,
            on_unreached=on_unreached,
        )
    finally:
        sink.close()
    return sink.count


class _Printer:
    def __init__(self, stream: TextIO, every_s: float) -> None:
        self.stream = stream
        self.every_s = every_s
        self.last = 0.0

    def on_sample(self, name: str, payload: dict[str, Any], ns: int | None) -> None:
        now = time.monotonic()
        if name == "status":
            self.stream.write(
                f"[status] {payload.get('state')} overruns={payload.get('overruns')} "
                f"dropped={payload.get('dropped')} {payload.get('message', '')}\n"
            )
        elif name == "planner" and now - self.last >= self.every_s:
            self.last = now
            self.stream.write(
                "t={t:8.2f}s s={s:.4f} sd={sd:.4f} v={v:9.4f} budget={budget:.5g} "
                "e={error:+.3g} step={step_us:.0f}us\n".format(**payload)
            )
        self.stream.flush()

    def describe_service(self, config: dict[str, Any] | None) -> None:
        pass


def monitor(
    settings: ZenohSettings,
    prefix: str,
    duration_s: float | None,
    stream: TextIO = sys.stdout,
    every_s: float = 0.5,
    wait_s: float | None = None,
    arrivals: Arrivals | None = None,
    on_unreached: Callable[[Any], None] | None = None,
) -> int:
    """Prints the planner state (at most every ``every_s``) and every status message while
    :func:`follow` goes (it ends with the service, like a recording); returns the samples seen."""
    done = follow(
        settings, prefix, _Printer(stream, every_s), duration_s, wait_s, arrivals=arrivals, on_unreached=on_unreached
    )
    return done.arrivals.total


def plot(path: FsPath, out_dir: FsPath) -> list[FsPath]:
    """The figures of a recording (``.mcap``, ``.jsonl``) or a ``trace.csv``
    (:mod:`controller.views.figures`); :class:`~controller.views.figures.FigureError` if there is
    nothing to draw."""
    from controller.views.figures import plot_file

    return plot_file(path, out_dir)
