"""Zenoh telemetry: the only module of the project that imports zenoh.

Key layout under ``<prefix>/<robot>`` (default ``ebplan/<robot>``):

| key | payload (JSON, encoding ``application/json;<schema>``) |
|---|---|
| ``…/planner`` | ``ebplan.planner/v1``: :class:`controller.streams.PlannerSample` |
| ``…/joints``  | ``ebplan.joints/v2``: :class:`controller.streams.JointsSample` |
| ``…/status``  | ``ebplan.status/v1``: :class:`controller.streams.StatusSample` |
| ``…/alive``   | liveliness token while the service runs |
| ``…/config``  | queryable: the effective configuration (``ebplan.config/v1``) |

The control loop never touches Zenoh: :meth:`Telemetry.offer` appends a record to a bounded
deque and returns at once; a full buffer drops the sample and counts it. A publisher thread
drains the deque, encodes JSON and calls ``put`` with congestion control DROP (a stalled
subscriber can then delay the thread by at most ``wait_before_drop``, never the loop).

The one inbound key (the battery reading) is subscribed latest-value only: a Zenoh ring channel
of capacity 1 keeps the newest sample and drops the older ones in Rust, and a low-rate thread
takes it every ``poll_s`` (10 ms), parses it and hands it on — a flood costs no Python per
sample, at most one JSON parse per ``poll_s``.

ROS 2. With a ROS 2 source (:class:`controller.ros2.node.Ros2Node`, ``telemetry.ros2.enabled``)
the same publisher thread also encodes every joints and planner sample as ROS 2 messages and puts
them in rmw_zenoh's format (its keys, its 33-byte attachment), with the node's and each
publisher's liveliness tokens declared on the session: ROS 2 nodes on rmw_zenoh, ``ros2 topic
list`` and ``ros2 topic echo`` see the robot. ``/robot_description`` is an advanced publisher with a
cache of one (what rmw_zenoh does for transient-local QoS), re-published every few seconds.

Sessions are opened in peer mode (or client/router) with multicast and gossip scouting off
and explicit endpoints; by default the session listens on ``tcp/127.0.0.1:7447`` only.
Security settings (TLS, user/password, ACL) pass through as a Zenoh config fragment.

Start order. The streams are Zenoh *advanced* publishers with a cache of the last
``telemetry.history_s`` seconds of samples, and the tools subscribe with an advanced subscriber
that detects late publishers and queries their cache. So a recorder started after the service
still gets the run from its first tick (if it comes within ``history_s``), and a recorder started
first gets it too: Zenoh's own connect retry backs off 1, 2, 4 s (a first sample 0.99 s median,
2.84 s max after the service opened, measured), so a connecting session retries every :data:`CONNECT_RETRY_MS` instead,
and the cache fills the gap between the service's first put and the subscriber's arrival.
"""

from __future__ import annotations

import collections
import contextlib
import json
import logging
import math
import socket
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import zenoh
import zenoh.ext

from controller.streams import SCHEMAS, STATUS, STREAM_OF, STREAMS, Sample
from controller.streams import payload as sample_payload

logger = logging.getLogger(__name__)


#: how often a connecting session retries an endpoint that is not (yet) listening [ms]
CONNECT_RETRY_MS = 100


def history_samples(history_s: float, dt_s: float, decimation: int) -> tuple[int, int, int]:
    """Samples each stream's publisher keeps for late subscribers (planner, joints: one per
    ``dt_s × decimation``; status: one a second); zeros when ``history_s`` is 0."""
    if history_s <= 0:
        return (0, 0, 0)
    per_tick = math.ceil(history_s / (dt_s * decimation)) + 1
    return (per_tick, per_tick, math.ceil(history_s) + 1)


class TelemetryError(RuntimeError):
    """Zenoh could not be configured or opened (the message names the setting)."""


@dataclass(frozen=True)
class ZenohSettings:
    """Plain settings of a Zenoh session (the pydantic config maps onto this).

    ``extra`` is a Zenoh configuration fragment merged last (TLS, usrpwd, ACL, transport).
    """

    mode: str = "peer"
    listen: tuple[str, ...] = ("tcp/127.0.0.1:7447",)
    connect: tuple[str, ...] = ()
    extra: Mapping[str, Any] = field(default_factory=dict)


def tool_settings(connect: Sequence[str], mode: str = "peer", login: Mapping[str, Any] | None = None) -> ZenohSettings:
    """The session of a tool that watches a service: connects (retried every
    :data:`CONNECT_RETRY_MS`), listens nowhere; ``login``: :func:`login_fragment`'s."""
    return ZenohSettings(mode=mode, listen=(), connect=tuple(connect), extra=dict(login or {}))


# ---- logging in: one credentials file format for every tool ---------------------------------


def login_fragment(path: str | None) -> dict[str, Any]:
    """The Zenoh fragment that logs in with the ``user:password`` line of the file ``path`` (``{}``
    without one): ``--credentials FILE`` / ``$EBPLAN_CREDENTIALS`` of ``ebplan ctl``, ``monitor``,
    ``record`` and ``view``. Raises TelemetryError naming the file."""
    if not path:
        return {}
    try:
        line = Path(path).read_text(encoding="utf-8").strip().splitlines()[0]
    except (OSError, IndexError, UnicodeDecodeError) as exc:
        raise TelemetryError(f"--credentials {path}: cannot read user:password ({exc})") from None
    user, sep, password = line.partition(":")
    if not sep or not user or not password:
        raise TelemetryError(f"--credentials {path}: expected one line user:password")
    return {"transport": {"auth": {"usrpwd": {"user": user, "password": password}}}}


def login_user(settings: ZenohSettings) -> str | None:
    """The user a session logs in as, or None."""
    usrpwd = settings.extra.get("transport", {}).get("auth", {}).get("usrpwd", {})
    user = usrpwd.get("user") if isinstance(usrpwd, Mapping) else None
    return str(user) if user else None


def _listening(endpoint: str, timeout_s: float = 0.5) -> bool:
    """Whether something accepts a TCP connection at a ``tcp/`` or ``tls/`` endpoint (True for any
    other kind: nothing to probe)."""
    proto, _, address = endpoint.partition("/")
    if proto not in ("tcp", "tls"):
        return True
    host, _, port = address.split("#")[0].rpartition(":")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            return True
    except (OSError, ValueError):
        return False


@dataclass(frozen=True)
class Unreached:
    """Why a tool saw nothing: ``kind`` is ``nothing`` (nobody listens), ``login`` (the link was
    refused) or ``prefix`` (linked, but no such service); ``str()`` is the sentence."""

    kind: str
    text: str

    def __str__(self) -> str:
        return self.text


def unreachable_reason(
    settings: ZenohSettings, session: zenoh.Session | None, prefix: str, what: str = "service"
) -> Unreached:
    """Why a session saw nothing of ``prefix``, told apart from what the link shows:

    - ``no <what> at <endpoint>: nothing listens there``;
    - ``login refused for user X at <endpoint>``: something listens but took no Zenoh link (Zenoh
      closes a link whose user/password it refuses);
    - ``<endpoint> takes no link without a login``: the same, without credentials;
    - ``linked to …, but no <what> under <prefix>``: the link is up, the service is not (another
      ``--prefix``, or it has ended).
    """
    endpoints = ", ".join(settings.connect) or "any peer"

    def linked() -> bool:
        try:
            return session is not None and bool(list(session.info.peers_zid()) or list(session.info.routers_zid()))
        except zenoh.ZError:
            return False

    in_prefix = Unreached(
        "prefix", f"linked to {endpoints}, but no {what} under {prefix} (another --prefix, or it has ended)"
    )
    if linked():
        return in_prefix
    listening = [ep for ep in settings.connect if _listening(ep)]
    if not listening:
        return Unreached("nothing", f"no {what} at {endpoints}: nothing listens there")
    # a listener that has just come up: the session retries every CONNECT_RETRY_MS, so a link it
    # takes comes within a few retries; only one it never takes is a refusal
    deadline = time.monotonic() + 10 * CONNECT_RETRY_MS / 1000.0
    while session is not None and time.monotonic() < deadline:
        if linked():
            return in_prefix
        time.sleep(CONNECT_RETRY_MS / 1000.0)
    user = login_user(settings)
    if user is not None:
        return Unreached(
            "login",
            f"login refused for user {user!r} at {listening[0]}: it listens but took no link "
            f"(a user or password its commands.users_file does not have)",
        )
    return Unreached(
        "login",
        f"{listening[0]} takes no link without a login: --credentials FILE (one line user:password) "
        "or $EBPLAN_CREDENTIALS",
    )


def _merge(base: dict[str, Any], extra: Mapping[str, Any]) -> dict[str, Any]:
    for key, value in extra.items():
        if isinstance(value, Mapping) and isinstance(base.get(key), dict):
            _merge(base[key], value)
        else:
            base[key] = value
    return base


def session_config(settings: ZenohSettings) -> zenoh.Config:
    """A Zenoh config with scouting off and only the given endpoints."""
    cfg: dict[str, Any] = {
        "mode": settings.mode,
        "listen": {"endpoints": list(settings.listen)},
        # a session that connects (ebplan record/monitor, a battery publisher, a peer started
        # before the service) retries every 100 ms, not Zenoh's default 1 s doubling to 4 s: a
        # subscriber started first then misses ~0.1 s of a run, not up to 3 s (measured)
        "connect": {
            "endpoints": list(settings.connect),
            "timeout_ms": -1,
            "exit_on_failure": False,
            "retry": {
                "period_init_ms": CONNECT_RETRY_MS,
                "period_max_ms": CONNECT_RETRY_MS,
                "period_increase_factor": 1.0,
            },
        },
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}, "delay": 0},
        "timestamping": {"enabled": True},  # the advanced publishers' cache needs timestamps
    }
    _merge(cfg, settings.extra)
    try:
        return zenoh.Config.from_json5(json.dumps(cfg))
    except zenoh.ZError as exc:
        raise TelemetryError(f"telemetry.zenoh: invalid Zenoh configuration: {exc}") from exc


def _wild(key: str) -> bool:
    """``key`` holds a wildcard (``*``, ``**``, ``$*``) or a reserved character."""
    return any(c in key for c in "*$?#")


def open_session(settings: ZenohSettings) -> zenoh.Session:
    """Opens a session; raises TelemetryError naming the endpoints on failure."""
    try:
        return zenoh.open(session_config(settings))
    except zenoh.ZError as exc:
        raise TelemetryError(
            f"telemetry: cannot open a Zenoh {settings.mode} session (listen {list(settings.listen)}, "
            f"connect {list(settings.connect)}): {exc}"
        ) from exc


def _jsonable(x: object) -> object:
    if hasattr(x, "tolist"):
        return x.tolist()
    return x


def _finite(x: object) -> object:
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, list | tuple):
        return [_finite(v) for v in x]
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    return x


def _strict_json(data: dict[str, object]) -> str:
    """Strict JSON (no NaN/inf: ``null``); the common case costs one ``dumps``."""
    try:
        return json.dumps(data, allow_nan=False)
    except ValueError:
        return json.dumps(_finite(data), allow_nan=False)


class Ros2Source(Protocol):
    """What the publisher thread also publishes as ROS 2 topics (:class:`controller.ros2.node.Ros2Node`):
    ``topics`` have ``key`` and ``qos`` (``depth``, ``transient_local``)."""

    @property
    def topics(self) -> Sequence[Any]: ...

    @property
    def relatch_s(self) -> float: ...

    def bind(self, zid: str) -> list[str]: ...

    def encode(self, stream: str, fields: Mapping[str, Any], ns: int) -> Sequence[tuple[Any, bytes, bytes]]: ...

    def latched(self, ns: int) -> Sequence[tuple[Any, bytes, bytes]]: ...


class _Ros2Publishers:
    """A :class:`Ros2Source`'s publishers and liveliness tokens on the telemetry session."""

    def __init__(self, session: zenoh.Session, source: Ros2Source) -> None:
        self.source = source
        self.errors = 0  #: puts refused and samples that could not be encoded
        self._pubs: dict[str, zenoh.Publisher | zenoh.ext.AdvancedPublisher] = {}
        for topic in source.topics:
            if topic.qos.transient_local:  # rmw_zenoh: a cache late subscribers query, and detection
                self._pubs[topic.key] = zenoh.ext.declare_advanced_publisher(
                    session,
                    topic.key,
                    congestion_control=zenoh.CongestionControl.DROP,
                    cache=zenoh.ext.CacheConfig(max_samples=topic.qos.depth),
                    publisher_detection=True,
                    sample_miss_detection=zenoh.ext.MissDetectionConfig(heartbeat=None, sporadic_heartbeat=0.5),
                )
            else:
                self._pubs[topic.key] = session.declare_publisher(
                    topic.key, congestion_control=zenoh.CongestionControl.DROP, reliability=zenoh.Reliability.RELIABLE
                )
        self._tokens = [session.liveliness().declare_token(t) for t in source.bind(str(session.info.zid()))]
        self._latched_at = -math.inf

    def put(self, items: Sequence[tuple[Any, bytes, bytes]]) -> None:
        for topic, payload, attachment in items:
            try:
                self._pubs[topic.key].put(payload, attachment=attachment)
            except zenoh.ZError as exc:
                self.errors += 1
                logger.debug("ROS 2 put on %s failed: %s", topic.key, exc)

    def sample(self, stream: str, fields: Mapping[str, Any]) -> None:
        try:
            items = self.source.encode(stream, fields, time.time_ns())
        except Exception:  # a bug in the encoding must not end the telemetry thread
            self.errors += 1
            if self.errors == 1:
                logger.exception("ROS 2: a %s sample could not be encoded", stream)
            return
        self.put(items)

    def relatch(self) -> None:
        now = time.monotonic()
        if now - self._latched_at >= self.source.relatch_s:
            self._latched_at = now
            self.put(self.source.latched(time.time_ns()))

    def close(self) -> None:
        for token in self._tokens:
            with contextlib.suppress(zenoh.ZError):
                token.undeclare()  # type: ignore[no-untyped-call]


class Telemetry:
    """Non-blocking telemetry publisher.

    Args:
        settings: Zenoh session settings.
        prefix: key prefix, e.g. ``ebplan/tetis``.
        config_json: the effective configuration served by the ``…/config`` queryable.
        capacity: samples buffered between the loop and the publisher thread.
        poll_s: period of the thread that drains the latest-value subscriptions.
        history: per stream (planner, joints, status), the samples its publisher keeps for
            subscribers that arrive late (0: a plain publisher, no cache).
        ros2: also publish these ROS 2 topics (``telemetry.ros2``), from the publisher thread.
    """

    def __init__(
        self,
        settings: ZenohSettings,
        prefix: str,
        config_json: str,
        capacity: int = 1024,
        poll_s: float = 0.01,
        history: tuple[int, int, int] = (0, 0, 0),
        ros2: Ros2Source | None = None,
    ) -> None:
        self.settings = settings
        self.ros2 = ros2
        self._ros2: _Ros2Publishers | None = None
        self.prefix = prefix.rstrip("/")
        self.config_json = config_json
        self._queue: collections.deque[Sample] = collections.deque()
        self._capacity = capacity
        self.offered = 0
        self.dropped = 0
        self.published = 0
        self.put_errors = 0
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._session: zenoh.Session | None = None
        self.history = history
        self._publishers: list[zenoh.Publisher | zenoh.ext.AdvancedPublisher] = []
        self._token: zenoh.LivelinessToken | None = None
        self._queryable: zenoh.Queryable[None] | None = None
        self._served: list[zenoh.Queryable[None]] = []
        self.poll_s = poll_s
        self.received = 0  #: samples taken from the latest-value subscriptions
        self.wildcard_queries = 0  #: queries on a wildcard key expression, dropped unanswered
        self.wildcard_puts = 0  #: samples put on a wildcard key expression, ignored
        self._latest: list[tuple[zenoh.Subscriber[zenoh.Handler[zenoh.Sample]], Callable[[dict[str, Any]], None]]] = []
        self._sub_thread: threading.Thread | None = None

    # -- lifecycle (not from the control loop) ----------------------------------------------
    def start(self, announce: bool = True) -> None:
        """Opens the session, declares publishers and queryable, starts the thread, and (``announce``)
        the liveliness token: the daemon announces itself once its command queryables are served
        too (:meth:`announce`), so a client that saw ``<prefix>/alive`` is answered.

        Raises TelemetryError naming the endpoint or key; the session is closed again then.
        """
        self._session = open_session(self.settings)
        try:
            for stream, schema, keep in zip(STREAMS, SCHEMAS, self.history, strict=True):
                key = f"{self.prefix}/{stream}"
                encoding = zenoh.Encoding.APPLICATION_JSON.with_schema(schema)
                if keep > 0:  # late subscribers query this cache (see the module docstring)
                    self._publishers.append(
                        zenoh.ext.declare_advanced_publisher(
                            self._session,
                            key,
                            encoding=encoding,
                            congestion_control=zenoh.CongestionControl.DROP,
                            priority=zenoh.Priority.DATA,
                            express=False,
                            cache=zenoh.ext.CacheConfig(max_samples=keep),
                            publisher_detection=True,
                        )
                    )
                else:
                    self._publishers.append(
                        self._session.declare_publisher(
                            key,
                            encoding=encoding,
                            congestion_control=zenoh.CongestionControl.DROP,
                            priority=zenoh.Priority.DATA,
                            express=False,
                        )
                    )
            self._queryable = self._session.declare_queryable(f"{self.prefix}/config", self._on_query)
            if self.ros2 is not None:
                self._ros2 = _Ros2Publishers(self._session, self.ros2)
        except zenoh.ZError as exc:
            self.stop()
            raise TelemetryError(f"telemetry: cannot declare the keys under {self.prefix!r}: {exc}") from exc
        self._thread = threading.Thread(target=self._run, name="ebplan-telemetry", daemon=True)
        self._thread.start()
        if announce:
            self.announce()

    def announce(self) -> None:
        """The liveliness token ``<prefix>/alive``, declared last: a peer that sees it finds every
        key and queryable already there (before, a ``state`` query right after it saw the token
        could get no reply: the daemon's queryables came after the token)."""
        if self._session is None:
            raise TelemetryError("telemetry: announce before start()")
        if self._token is not None:
            return
        try:
            self._token = self._session.liveliness().declare_token(f"{self.prefix}/alive")
        except zenoh.ZError as exc:
            raise TelemetryError(f"telemetry: cannot declare {self.prefix}/alive: {exc}") from exc

    def stop(self, timeout_s: float = 2.0) -> None:
        """Flushes what is buffered (bounded by ``timeout_s``), undeclares and closes."""
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
        if self._sub_thread is not None:
            self._sub_thread.join(timeout_s)
        if self._session is not None:
            try:
                for queryable in self._served:
                    queryable.undeclare()  # type: ignore[no-untyped-call]
                self._served.clear()
                if self._token is not None:
                    self._token.undeclare()  # type: ignore[no-untyped-call]
                if self._ros2 is not None:
                    self._ros2.close()
                self._session.close()  # type: ignore[no-untyped-call]
            except zenoh.ZError as exc:  # closing twice or a dead transport: nothing to lose
                logger.debug("zenoh close: %s", exc)
        self._session = None

    def serve(self, key: str, on_query: Callable[[str, str, PendingQuery], None]) -> None:
        """A queryable on the concrete ``key``: ``on_query(key, payload text, pending)`` runs in a
        Zenoh thread and must return at once; ``pending.reply(text)`` answers, from any thread, later.

        Only a query on exactly ``key`` reaches ``on_query``. Zenoh hands a queryable every query
        whose key expression *intersects* its key (``**/lease`` reaches ``<prefix>/cmd/lease``);
        what the daemon serves is authorised by the key a peer may use, so a wildcard query is
        dropped here, unanswered (:attr:`wildcard_queries` counts them).
        """
        if self._session is None:
            raise TelemetryError("telemetry: serve before start()")
        if _wild(key):
            raise TelemetryError(f"telemetry: serve {key!r}: a queryable answers one concrete key")

        def callback(query: zenoh.Query) -> None:
            if str(query.key_expr) != key:
                self.wildcard_queries += 1
                query.drop()  # type: ignore[no-untyped-call]
                return
            payload = query.payload.to_string() if query.payload is not None else ""
            pending = PendingQuery(query)
            try:
                on_query(str(query.key_expr), payload, pending)
            except Exception:  # a consumer bug must not kill the queryable
                logger.exception("queryable %s: the handler raised", key)
                pending.drop()

        try:
            self._served.append(self._session.declare_queryable(key, callback))
        except zenoh.ZError as exc:
            raise TelemetryError(f"telemetry: cannot declare a queryable on {key!r}: {exc}") from exc

    def subscribe_json(self, key: str, on_value: Callable[[dict[str, Any]], None]) -> None:
        """Latest value only: calls ``on_value(payload)`` (in the subscription thread, at most
        once per ``poll_s``) with the newest JSON sample on ``key`` received since the last call.

        Samples are kept by a Zenoh ring channel of capacity 1: a newer sample replaces an
        older one in Zenoh (Rust, no GIL), so a flood on ``key`` costs no Python per sample.
        A payload that is not a JSON object is passed as ``{}`` so the consumer sees it as bad.
        """
        if self._session is None:
            raise TelemetryError("telemetry: subscribe_json before start()")
        if _wild(key):
            raise TelemetryError(f"telemetry: subscribe_json {key!r}: one concrete key expected")
        try:
            sub = self._session.declare_subscriber(key, zenoh.handlers.RingChannel(1))
        except zenoh.ZError as exc:
            raise TelemetryError(f"telemetry: cannot subscribe to {key!r}: {exc}") from exc
        self._latest.append((sub, on_value))
        if self._sub_thread is None:
            self._sub_thread = threading.Thread(
                target=self._run_subscriptions, name="ebplan-subscriptions", daemon=True
            )
            self._sub_thread.start()

    def _run_subscriptions(self) -> None:
        while not self._stop.wait(self.poll_s):
            self.poll_subscriptions()

    def poll_subscriptions(self) -> int:
        """Takes the latest sample of each subscription and hands it on; returns how many."""
        taken = 0
        for sub, on_value in tuple(self._latest):
            try:
                sample = sub.try_recv()
            except zenoh.ZError as exc:  # undeclared or the session closed: nothing more to take
                logger.debug("latest-value subscription: %s", exc)
                continue
            if sample is None:
                continue
            if str(sample.key_expr) != str(sub.key_expr):
                # a put on a wildcard (``**/battery``) intersects the key: not a reading of it
                self.wildcard_puts += 1
                continue
            try:
                value = json.loads(sample.payload.to_string())
            except ValueError:
                value = {}
            taken += 1
            try:
                on_value(value if isinstance(value, dict) else {})
            except Exception:  # a consumer bug must not end the subscriptions
                logger.exception("latest-value subscription %s: the consumer raised", sub.key_expr)
        self.received += taken
        return taken

    # -- the control loop's side -------------------------------------------------------------
    def offer(self, sample: Sample) -> bool:
        """Queues one sample (its record type names the stream); never blocks. Returns False (and
        counts) when the buffer is full."""
        self.offered += 1
        if len(self._queue) >= self._capacity:
            self.dropped += 1
            return False
        self._queue.append(sample)
        if STREAM_OF[type(sample)] == STATUS:
            self._wake.set()
        return True

    # -- publisher thread --------------------------------------------------------------------
    def _on_query(self, query: zenoh.Query) -> None:
        if str(query.key_expr) != f"{self.prefix}/config":  # see serve(): exact keys only
            self.wildcard_queries += 1
            query.drop()  # type: ignore[no-untyped-call]
            return
        query.reply(
            f"{self.prefix}/config",
            self.config_json,
            encoding=zenoh.Encoding.APPLICATION_JSON.with_schema("ebplan.config/v1"),
        )

    def _run(self) -> None:
        while True:
            self._wake.wait(0.005)
            self._wake.clear()
            self._drain()
            if self._ros2 is not None:
                self._ros2.relatch()
            if self._stop.is_set():
                self._drain()
                return

    def _drain(self) -> None:
        q = self._queue
        while q:
            sample = q.popleft()
            stream = STREAM_OF[type(sample)]
            fields = {k: _jsonable(v) for k, v in sample_payload(sample).items()}
            text = _strict_json(fields)
            try:
                self._publishers[stream].put(text)
                self.published += 1
            except zenoh.ZError as exc:
                self.put_errors += 1
                logger.debug("telemetry put failed: %s", exc)
            if self._ros2 is not None:
                self._ros2.sample(STREAMS[stream], fields)


class PendingQuery:
    """A query to answer once, later, from any thread (Zenoh finalizes it when dropped)."""

    def __init__(self, query: zenoh.Query) -> None:
        self._query: zenoh.Query | None = query
        self._lock = threading.Lock()
        self.key = str(query.key_expr)

    def reply(self, text: str, schema: str = "") -> None:
        """Sends ``text`` (JSON) as the one reply; later calls do nothing."""
        with self._lock:
            query, self._query = self._query, None
        if query is None:
            return
        encoding = zenoh.Encoding.APPLICATION_JSON.with_schema(schema) if schema else zenoh.Encoding.APPLICATION_JSON
        try:
            query.reply(self.key, text, encoding=encoding)
        except zenoh.ZError as exc:  # the querier gave up (timeout) or left
            logger.debug("reply on %s: %s", self.key, exc)
        finally:
            query.drop()  # type: ignore[no-untyped-call]

    def drop(self) -> None:
        """No reply (the querier's get ends without one)."""
        with self._lock:
            query, self._query = self._query, None
        if query is not None:
            query.drop()  # type: ignore[no-untyped-call]


class CommandClient:
    """A Zenoh session that sends queries to a daemon (``ebplan ctl``) and waits for its replies.

    Args:
        settings: the session (peer mode, ``connect`` to the daemon, credentials in ``extra``).
        prefix: the daemon's key prefix, e.g. ``ebplan/tetis``.
    """

    def __init__(self, settings: ZenohSettings, prefix: str) -> None:
        self.prefix = prefix.rstrip("/")
        self.settings = settings
        self.session = open_session(settings)

    def why_not(self) -> str:
        """Why the daemon was not seen (:func:`unreachable_reason`)."""
        return str(unreachable_reason(self.settings, self.session, self.prefix, "daemon"))

    def wait_for_daemon(self, timeout_s: float) -> bool:
        """Until the daemon's liveliness token ``<prefix>/alive`` is seen (the link is up and the
        login passed), at most ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                replies = list(self.session.liveliness().get(f"{self.prefix}/alive", timeout=0.3))
            except zenoh.ZError:
                replies = []
            if any(r.ok is not None for r in replies):
                return True
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.05)

    def query(self, key: str, payload: str = "", timeout_s: float = 10.0) -> dict[str, Any] | None:
        """The first reply to a query on ``<prefix>/<key>`` as JSON, or None when none came within
        ``timeout_s`` (no such daemon, or its access control dropped the query)."""
        try:
            replies = self.session.get(f"{self.prefix}/{key}", payload=payload, timeout=timeout_s)
            for reply in replies:
                if reply.ok is not None:
                    value = json.loads(reply.ok.payload.to_string())
                    return value if isinstance(value, dict) else None
        except (zenoh.ZError, ValueError) as exc:
            logger.debug("query %s: %s", key, exc)
        return None

    def close(self) -> None:
        with contextlib.suppress(zenoh.ZError):
            self.session.close()  # type: ignore[no-untyped-call]


# ---- subscribers: ebplan monitor / record ---------------------------------------------------


def sample_time_ns(sample: zenoh.Sample) -> int | None:
    """The publisher's timestamp of a sample [ns since the epoch], or None (timestamping off)."""
    ts = sample.timestamp
    if ts is None:
        return None
    return round(ts.get_time().timestamp() * 1e9)


def subscribe(
    settings: ZenohSettings,
    prefix: str,
    on_sample: Callable[[str, dict[str, Any]], None],
    history: bool = True,
    on_timed: Callable[[str, dict[str, Any], int | None], None] | None = None,
) -> tuple[zenoh.Session, zenoh.ext.AdvancedSubscriber[None] | zenoh.Subscriber[None]]:
    """Subscribes to ``<prefix>/**``; ``on_sample(stream, payload)`` runs in a Zenoh thread
    (``on_timed(stream, payload, publisher_time_ns)`` instead, when given).

    ``history``: an advanced subscriber that also gets what each publisher still caches when it is
    discovered (the start of a run the subscriber came late to, or the first samples put before
    the subscription reached the service), in order, before the live samples.
    """
    session = open_session(settings)
    root = prefix.rstrip("/")

    def callback(sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        try:
            payload = json.loads(sample.payload.to_string())
        except ValueError:
            return
        stream = key[len(root) + 1 :] if key.startswith(root + "/") else key
        if on_timed is not None:
            on_timed(stream, payload, sample_time_ns(sample))
        else:
            on_sample(stream, payload)

    if history:
        try:
            return session, zenoh.ext.declare_advanced_subscriber(
                session, f"{root}/**", callback, history=zenoh.ext.HistoryConfig(detect_late_publishers=True)
            )
        except zenoh.ZError as exc:
            session.close()  # type: ignore[no-untyped-call]
            raise TelemetryError(f"telemetry: cannot subscribe to {root}/**: {exc}") from exc
    return session, session.declare_subscriber(f"{root}/**", callback)


def watch_alive(session: zenoh.Session, prefix: str, on_change: Callable[[bool], None]) -> zenoh.Subscriber[None]:
    """Follows the service's liveliness token ``<prefix>/alive``: ``on_change(True)`` when it is
    (or already was) there, ``on_change(False)`` when it goes away (the service shut down, or its
    process died: Zenoh drops the token with the session)."""

    def callback(sample: zenoh.Sample) -> None:
        on_change(sample.kind == zenoh.SampleKind.PUT)

    return session.liveliness().declare_subscriber(f"{prefix.rstrip('/')}/alive", callback, history=True)


def query_config(settings: ZenohSettings | zenoh.Session, prefix: str, timeout_s: float = 2.0) -> dict[str, Any] | None:
    """The effective configuration of a running service, or None if none answers.

    Pass an open session to reuse its links (a fresh session needs a moment to connect).
    """
    own = not isinstance(settings, zenoh.Session)
    session: zenoh.Session = settings if isinstance(settings, zenoh.Session) else open_session(settings)
    try:
        for reply in session.get(f"{prefix.rstrip('/')}/config", timeout=timeout_s):
            if reply.ok is not None:
                result: dict[str, Any] = json.loads(reply.ok.payload.to_string())
                return result
        return None
    finally:
        if own:
            session.close()  # type: ignore[no-untyped-call]


def iter_jsonl(path: str) -> Iterator[dict[str, Any]]:
    """Reads a recording written by ``ebplan record`` (one JSON object per line)."""
    with open(path) as fh:
        for line in fh:
            line = line.strip()
            if line:
                yield json.loads(line)
