"""``ebplan view``: the service's telemetry, live in Foxglove (optional extra ``view``: foxglove-sdk).

A foxglove-sdk WebSocket server (Foxglove: *Open connection → Foxglove WebSocket →
ws://127.0.0.1:8765*, then *Layouts → Import* ``controller/views/layout.json``) serves the
channels of :mod:`controller.views.channels`, the same topics and schemas as a recording, so
the saved layout fits both. The bridge subscribes to the Zenoh telemetry like ``ebplan record``
(retry every 100 ms, history: started before or after the service, it shows the run from its
first tick); when the first sample comes it asks the service for its config to draw the robot's
end-effector path. The WebSocket protocol latches nothing, so the task path is re-sent every
0.5 s for a viewer that connects late.

The server listens on ``127.0.0.1`` unless told otherwise: the telemetry is not for the network
at large (docs/faults.md).
"""

from __future__ import annotations

import contextlib
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from controller.telemetry import query_config, subscribe, tool_settings
from controller.views import schemas
from controller.views.channels import INFO, TOPICS, Translator

DEFAULT_PORT = 8765


class ViewError(RuntimeError):
    """The live view cannot start (foxglove-sdk missing, port taken, …)."""


def _foxglove() -> Any:
    from controller.extras import require

    return require("foxglove", "ebplan view")


@dataclass
class ViewStats:
    """What the bridge did."""

    samples: int = 0
    messages: dict[str, int] = field(default_factory=dict)


class LiveView:
    """A Foxglove WebSocket server fed with channel messages.

    Args:
        host, port: where to listen (port 0: the OS picks; :attr:`port` tells).
        name: the server's name, shown by Foxglove.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = DEFAULT_PORT, name: str = "ebplan view") -> None:
        fg = _foxglove()
        self._ctx = fg.Context()
        try:
            self._server = fg.start_server(name=name, host=host, port=port, context=self._ctx)
        except Exception as exc:  # the SDK raises its own RuntimeError subclasses: name the cause
            raise ViewError(f"cannot serve on {host}:{port}: {exc}") from exc
        self._channels = {
            topic: fg.Channel(topic, schema=schemas.schema(name_), context=self._ctx) for topic, name_ in TOPICS.items()
        }
        self.host = host
        self.stats = ViewStats()
        self._lock = threading.Lock()

    @property
    def port(self) -> int:
        return int(self._server.port)

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def publish(self, topic: str, message: dict[str, Any], ns: int) -> None:
        """One message on ``topic`` (strict JSON, encoded here: the SDK's own encoder writes NaN)."""
        self._channels[topic].log(schemas.encode(message), log_time=ns)
        with self._lock:
            self.stats.messages[topic] = self.stats.messages.get(topic, 0) + 1

    def stop(self) -> None:
        self._server.stop()


def serve(
    prefix: str,
    connect: list[str],
    host: str = "127.0.0.1",
    port: int = DEFAULT_PORT,
    duration_s: float | None = None,
    mode: str = "peer",
    on_ready: Callable[[LiveView], None] | None = None,
    stop: threading.Event | None = None,
) -> ViewStats:
    """Bridges ``<prefix>/**`` to a Foxglove WebSocket server until ``duration_s``, ``stop`` or
    SIGTERM/SIGINT; ``on_ready(view)`` once the server listens (e.g. to print its URL)."""
    view = LiveView(host, port)
    translator = Translator(prefix)
    lock = threading.Lock()
    first = threading.Event()
    stop = stop or threading.Event()
    previous: dict[signal.Signals, Any] = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGTERM, signal.SIGINT):
            previous[sig] = signal.signal(sig, lambda *_: stop.set())

    def on_sample(stream: str, payload: dict[str, Any], ns: int | None) -> None:
        log_ns = time.time_ns() if ns is None else ns
        with lock:
            view.stats.samples += 1
            out = translator.sample(stream, payload, log_ns)
        for topic, msg in out:
            view.publish(topic, msg, log_ns)
        first.set()

    try:
        if on_ready is not None:
            on_ready(view)
        session, sub = subscribe(tool_settings(connect, mode), prefix, lambda s, p: None, on_timed=on_sample)
        try:
            deadline = None if duration_s is None else time.monotonic() + duration_s
            described = False
            last_path = 0.0
            while not stop.is_set() and (deadline is None or time.monotonic() < deadline):
                if first.is_set() and not described:
                    described = True
                    _describe(view, translator, lock, query_config(session, prefix))
                now = time.monotonic()
                if translator.task is not None and now - last_path >= 0.5:  # nothing is latched: re-send
                    last_path = now
                    with lock:
                        msgs = translator.finish(time.time_ns()) or translator.start(time.time_ns())
                    for topic, msg in msgs:
                        view.publish(topic, msg, time.time_ns())
                stop.wait(0.05)
        finally:
            with contextlib.suppress(Exception):  # a dead transport: nothing left to lose
                sub.undeclare()  # type: ignore[no-untyped-call]
            session.close()  # type: ignore[no-untyped-call]
    finally:
        view.stop()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return view.stats


def _describe(view: LiveView, translator: Translator, lock: threading.Lock, config: dict[str, Any] | None) -> None:
    from controller.views.recorder import task_view_of

    if config is None:
        return
    task = task_view_of(config)
    telemetry = config.get("telemetry") if isinstance(config.get("telemetry"), dict) else {}
    robot = str((telemetry or {}).get("robot_id", ""))
    with lock:
        translator.task = task
        translator.name = f"ebplan/{robot}"
        msgs = translator.log(time.time_ns(), INFO, f"ebplan view: robot {robot or '?'}")
        msgs += translator.start(time.time_ns())
    for topic, msg in msgs:
        view.publish(topic, msg, time.time_ns())
