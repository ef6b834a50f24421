"""``ebplan view``: the service's telemetry, live in Foxglove (optional extra ``view``: foxglove-sdk).

A foxglove-sdk WebSocket server (Foxglove: *Open connection → Foxglove WebSocket →
ws://127.0.0.1:8765*, then *Layouts → Import* ``controller/views/layout.json``) serves the
channels of :mod:`controller.views.channels`, the same topics and schemas as a recording, so
the saved layout fits both: with the robot's URDF on ``/robot_description`` and its whole link
chain on ``/tf``, Foxglove's 3D panel draws the arm moving. The bridge subscribes to the Zenoh
telemetry like ``ebplan record`` (retry every 100 ms, history: started before or after the
service, it shows the run from its first tick, and it logs in with ``--credentials``); when the
first sample comes it asks the service for its config to build the robot. The WebSocket protocol
latches nothing, so the task path and the URDF are re-sent every 0.5 s for a viewer that connects
late. It says that it waits for the service, and it ends when the service ends (the service's
liveliness token goes away), or on SIGTERM/SIGINT.

Subprotocols. foxglove-sdk accepts only ``foxglove.sdk.v1``; Foxglove and Lichtblick releases
that offer the older name of the same protocol, ``foxglove.websocket.v1``, got HTTP 400. The
view therefore listens with a small WebSocket front (``websockets``) that accepts either name and
relays every frame, text and binary, unchanged to the SDK's server on a loopback port of its own.

The server listens on ``127.0.0.1`` unless told otherwise: the telemetry is not for the network
at large (docs/faults.md).
"""

from __future__ import annotations

import asyncio
import contextlib
import signal
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from controller.telemetry import (
    ZenohSettings,
    query_config,
    subscribe,
    tool_settings,
    unreachable_reason,
    watch_alive,
)
from controller.views import schemas
from controller.views.channels import INFO, TOPICS, Translator

DEFAULT_PORT = 8765
#: the subprotocols the view accepts, preferred first (the SDK's own, then its former name)
SUBPROTOCOLS = ("foxglove.sdk.v1", "foxglove.websocket.v1")
RESEND_S = 0.5
#: after this long without a link to the service the view says why it still waits [s]
DIAGNOSE_AFTER_S = 5.0


class ViewError(RuntimeError):
    """The live view cannot start (foxglove-sdk missing, port taken, login refused, …)."""


def _foxglove() -> Any:
    from controller.extras import require

    return require("foxglove", "ebplan view")


@dataclass
class ViewStats:
    """What the bridge did."""

    samples: int = 0
    messages: dict[str, int] = field(default_factory=dict)
    ended: str = ""  #: why the view ended: signal, duration, stopped, service ended


class SubprotocolFront:
    """A WebSocket server on ``host:port`` that accepts :data:`SUBPROTOCOLS` and relays each
    connection frame by frame to ``upstream`` (the SDK's server, spoken to as ``foxglove.sdk.v1``)."""

    def __init__(self, host: str, port: int, upstream: str) -> None:
        self.host = host
        self.upstream = upstream
        self.port = 0
        self.connections = 0
        self._loop = asyncio.new_event_loop()
        self._server: Any = None
        self._error: BaseException | None = None
        ready = threading.Event()

        def run() -> None:
            asyncio.set_event_loop(self._loop)
            try:
                self._loop.run_until_complete(self._start(port))
            except BaseException as exc:
                self._error = exc
                ready.set()
                return
            ready.set()
            self._loop.run_forever()

        self._thread = threading.Thread(target=run, name="ebplan-view-front", daemon=True)
        self._thread.start()
        ready.wait(10)
        if self._error is not None or not self.port:
            raise ViewError(f"cannot serve on {host}:{port}: {self._error or 'no socket'}")

    async def _start(self, port: int) -> None:
        from websockets.asyncio.server import serve

        self._server = await serve(
            self._relay,
            self.host,
            port,
            select_subprotocol=_select_subprotocol,
            max_size=None,
            compression=None,
            close_timeout=1.0,
        )
        self.port = int(next(iter(self._server.sockets)).getsockname()[1])

    async def _relay(self, client: Any) -> None:
        from websockets.asyncio.client import connect
        from websockets.exceptions import ConnectionClosed, InvalidHandshake
        from websockets.typing import Subprotocol

        self.connections += 1
        try:
            async with connect(
                self.upstream,
                subprotocols=[Subprotocol(SUBPROTOCOLS[0])],
                max_size=None,
                compression=None,
                close_timeout=1.0,
            ) as up:

                async def pump(src: Any, dst: Any) -> None:
                    """Copies frames until ``src`` closes, then closes ``dst`` (which ends the other pump)."""
                    try:
                        async for frame in src:
                            await dst.send(frame)
                    except ConnectionClosed:
                        pass
                    finally:
                        await dst.close()

                await asyncio.gather(pump(client, up), pump(up, client))
        except (OSError, InvalidHandshake, ConnectionClosed, TimeoutError):
            pass

    def stop(self) -> None:
        """Closes the listener and every relayed connection, then the loop."""

        async def close() -> None:
            self._server.close()
            with contextlib.suppress(Exception):
                await asyncio.wait_for(self._server.wait_closed(), 3.0)
            tasks = [t for t in asyncio.all_tasks() if t is not asyncio.current_task()]
            for task in tasks:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)

        if self._server is not None and self._loop.is_running():
            with contextlib.suppress(Exception):
                asyncio.run_coroutine_threadsafe(close(), self._loop).result(10)
        if self._loop.is_running():
            self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(5)
        if not self._thread.is_alive():
            self._loop.close()


def _select_subprotocol(connection: Any, offered: Sequence[str]) -> Any:
    """The SDK's subprotocol if offered, else its former name; neither: HTTP 400 naming both."""
    from websockets.exceptions import NegotiationError

    for name in SUBPROTOCOLS:
        if name in offered:
            return name
    raise NegotiationError(f"offer one of the subprotocols {', '.join(SUBPROTOCOLS)}")


class LiveView:
    """A Foxglove WebSocket server fed with channel messages.

    Args:
        host, port: where to listen (port 0: the OS picks; :attr:`port` tells).
        name: the server's name, shown by Foxglove.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = DEFAULT_PORT, name: str = "ebplan view") -> None:
        fg = _foxglove()
        self._ctx = fg.Context()
        try:  # the SDK's own server, reached only through the front
            self._server = fg.start_server(name=name, host="127.0.0.1", port=0, context=self._ctx)
        except Exception as exc:  # the SDK raises its own RuntimeError subclasses: name the cause
            raise ViewError(f"cannot start the Foxglove server: {exc}") from exc
        try:
            self._front = SubprotocolFront(host, port, f"ws://127.0.0.1:{int(self._server.port)}")
        except ViewError:
            self._server.stop()
            raise
        self._channels = {topic: self._channel(fg, topic, name_) for topic, name_ in TOPICS.items()}
        self.host = host
        self.stats = ViewStats()
        self._lock = threading.Lock()

    def _channel(self, fg: Any, topic: str, schema_name: str) -> Any:
        if schema_name in schemas.ROS2_NAMES:
            schema = fg.Schema(name=schema_name, encoding="ros2msg", data=schemas.ros2_schema(schema_name))
            return fg.Channel(topic, schema=schema, message_encoding="cdr", context=self._ctx)
        return fg.Channel(topic, schema=schemas.schema(schema_name), context=self._ctx)

    @property
    def port(self) -> int:
        return self._front.port

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def publish(self, topic: str, message: dict[str, Any], ns: int) -> None:
        """One message on ``topic`` (strict JSON, encoded here: the SDK's own encoder writes NaN;
        CDR on a ROS 2 channel)."""
        name = TOPICS[topic]
        data = schemas.encode_ros2(name, message) if name in schemas.ROS2_NAMES else schemas.encode(message)
        self._channels[topic].log(data, log_time=ns)
        with self._lock:
            self.stats.messages[topic] = self.stats.messages.get(topic, 0) + 1

    def stop(self) -> None:
        self._front.stop()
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
    login: dict[str, Any] | None = None,
    say: Callable[[str], None] | None = None,
) -> ViewStats:
    """Bridges ``<prefix>/**`` to a Foxglove WebSocket server until the service ends (its
    liveliness token goes away), ``duration_s``, ``stop`` or SIGTERM/SIGINT; ``on_ready(view)``
    once the server listens (e.g. to print its URL); ``say(line)`` tells what it waits for and
    when the service comes and goes. Raises ViewError when the service refuses the login."""
    settings = tool_settings(connect, mode, login)
    view = LiveView(host, port)
    translator = Translator(prefix)
    lock = threading.Lock()
    first = threading.Event()
    alive, gone = threading.Event(), threading.Event()
    stop = stop or threading.Event()
    tell = say or (lambda line: None)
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

    def on_alive(present: bool) -> None:
        if present and not alive.is_set():
            alive.set()
            tell(f"the service {prefix} is up")
        elif not present and alive.is_set():
            gone.set()

    try:
        if on_ready is not None:
            on_ready(view)
        tell(f"waiting for the service {prefix} at {', '.join(connect)}")
        session, sub = subscribe(settings, prefix, lambda s, p: None, on_timed=on_sample)
        token = None
        try:
            token = watch_alive(session, prefix, on_alive)
            _bridge(view, translator, lock, session, settings, prefix, first, alive, gone, stop, duration_s, tell)
        finally:
            for declared in (sub, token):
                with contextlib.suppress(Exception):  # a dead transport: nothing left to lose
                    if declared is not None:
                        declared.undeclare()  # type: ignore[no-untyped-call]
            session.close()  # type: ignore[no-untyped-call]
    finally:
        view.stop()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return view.stats


def _bridge(
    view: LiveView,
    translator: Translator,
    lock: threading.Lock,
    session: Any,
    settings: ZenohSettings,
    prefix: str,
    first: threading.Event,
    alive: threading.Event,
    gone: threading.Event,
    stop: threading.Event,
    duration_s: float | None,
    tell: Callable[[str], None],
) -> None:
    start = time.monotonic()
    deadline = None if duration_s is None else start + duration_s
    described = diagnosed = False
    last_sent = 0.0
    while True:
        now = time.monotonic()
        if stop.is_set():
            view.stats.ended = "signal"
            return
        if deadline is not None and now >= deadline:
            view.stats.ended = "duration"
            return
        if gone.is_set():
            view.stats.ended = "service ended"
            tell(f"the service {prefix} has ended")
            return
        if not alive.is_set() and not diagnosed and now - start > DIAGNOSE_AFTER_S:
            diagnosed = True
            reason = unreachable_reason(settings, session, prefix)
            if reason.kind == "login":
                raise ViewError(str(reason))  # waiting longer changes nothing
            tell(f"still waiting: {reason}")
        if first.is_set() and not described:
            described = True
            _describe(view, translator, lock, query_config(session, prefix))
        if translator.task is not None and now - last_sent >= RESEND_S:  # nothing is latched: re-send
            last_sent = now
            with lock:
                ns = time.time_ns()
                msgs = (translator.finish(ns) + translator.description(ns)) or translator.start(ns)
            for topic, msg in msgs:
                view.publish(topic, msg, time.time_ns())
        stop.wait(0.05)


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
