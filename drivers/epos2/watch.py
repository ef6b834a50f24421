"""Watching the bus while nobody drives it: another master, the host's own heartbeat, lost drives.

- :class:`MasterWatch` (a python-can listener in the receive thread) counts every frame that only
  a CANopen master sends — NMT 0x000, SYNC 0x080, TIME 0x100, RPDOs 0x200..0x57F, SDO requests
  0x600..0x67F, a heartbeat with this host's node id — from the moment the bus is connected. The
  bus never hands this process its own frames (python-can ``virtual`` and SocketCAN without
  ``receive_own_messages``, the socketcand hub, which relays to the *other* clients), so each
  one counted was sent by another process or host: another master.
- :class:`HostBeat` sends this host's heartbeat from a thread while no control loop does (the
  drives disabled, their consumer heartbeat 0x1016 disarmed), so that another host starting on
  the same bus hears this one even when it is idle. It never runs while a drive watches the
  host: a stalled control loop must still stop the drives.
- :class:`DriveWatcher` turns what the receive thread saw into :class:`~drivers.status.DriveEvent`
  s once per look (pure: the time is an argument): heartbeats lost and back, another master
  appearing.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Sequence

import can

from drivers import od
from drivers.errors import DriveError, OtherMasterError
from drivers.status import DriveEvent, EventKind, ForeignTraffic

logger = logging.getLogger("drivers.epos2")

_RPDO_BASES = {base: k + 1 for k, base in enumerate(od.RPDO_BASE)}
_SDO_RX_BASE = 0x600  #: SDO client → server (a master's request)
_TIME_COB = 0x100


def master_frame_kind(cob_id: int, host_node_id: int) -> str | None:
    """What a standard frame with ``cob_id`` is if only a master sends it, else None."""
    if cob_id == od.NMT_COB:
        return "NMT"
    if cob_id == od.SYNC_COB:
        return "SYNC"
    if cob_id == _TIME_COB:
        return "TIME"
    base, node = cob_id & 0x780, cob_id & 0x7F
    if node == 0:
        return None
    if base in _RPDO_BASES:
        return f"RPDO{_RPDO_BASES[base]} to node {node}"
    if base == _SDO_RX_BASE:
        return f"SDO request to node {node}"
    if base == od.HEARTBEAT_BASE and node == host_node_id:
        return f"heartbeat of node {node} (this host's node id)"
    return None


class MasterWatch(can.Listener):
    """Counts the frames only a master sends (module docstring), per COB-ID, in the receive thread.

    :param axes_ids: node ids of this host's axes (their heartbeats are expected).
    :param host_id: this host's node id.
    """

    def __init__(self, axes_ids: Sequence[int], host_id: int) -> None:
        self._lock = threading.Lock()
        self._host = host_id
        self._axes = frozenset(axes_ids)
        self._seen: dict[int, list[float]] = {}  # COB-ID → [count, first_t, last_t]
        self._kinds: dict[int, str] = {}
        self._other_nodes: set[int] = set()
        self.clock: Callable[[], float] = time.monotonic  #: time of arrival (a test may replace it)

    def on_message_received(self, msg: can.Message) -> None:
        if msg.is_error_frame or msg.is_extended_id:
            return
        cob = msg.arbitration_id
        kind = master_frame_kind(cob, self._host)
        if kind is None:
            if od.HEARTBEAT_BASE < cob <= od.HEARTBEAT_BASE + 0x7F and cob - od.HEARTBEAT_BASE not in self._axes:
                with self._lock:
                    self._other_nodes.add(cob - od.HEARTBEAT_BASE)
            return
        now = self.clock()
        with self._lock:
            entry = self._seen.get(cob)
            if entry is None:
                self._seen[cob] = [1.0, now, now]
                self._kinds[cob] = kind
            else:
                entry[0] += 1
                entry[2] = now

    def stop(self) -> None:
        """Nothing to release."""

    def heard(self, since: float) -> tuple[ForeignTraffic, ...]:
        """The master traffic whose last frame came at or after ``since`` (monotonic), by COB-ID."""
        with self._lock:
            return tuple(
                ForeignTraffic(cob, self._kinds[cob], int(c), first, last)
                for cob, (c, first, last) in sorted(self._seen.items())
                if last >= since
            )

    @property
    def other_nodes(self) -> tuple[int, ...]:
        """Node ids that beat but are not axes of this host (another host's id, or another device)."""
        with self._lock:
            return tuple(sorted(self._other_nodes))

    def refusal(self, what: str, since: float, now: float) -> OtherMasterError | None:
        """The error naming the master traffic heard since ``since`` (``what`` is refused), or None."""
        heard = self.heard(since)
        if not heard:
            return None
        others = self.other_nodes
        beating = f"; heartbeats of node(s) {list(others)}, not axes of this host" if others else ""
        return OtherMasterError(
            f"another CANopen master is on the bus: {describe_masters(heard, now)}{beating}; {what} (two "
            "masters would reset and command each other's drives)",
            heard,
        )


def describe_masters(traffic: Sequence[ForeignTraffic], now: float) -> str:
    """``0x080 SYNC x15 (first 0.30 s ago, last 0.01 s ago); 0x77F heartbeat ...``."""
    return "; ".join(t.describe(now) for t in traffic)


class HostBeat:
    """The host's heartbeat from a thread, every ``period_s``, between :meth:`start` and :meth:`stop`.

    :param send: sends one heartbeat frame (raises when the bus is gone: the thread then ends).
    :param period_s: the heartbeat period [s].
    """

    def __init__(self, send: Callable[[], None], period_s: float) -> None:
        self._send = send
        self.period_s = period_s
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.sent = 0  #: heartbeats sent
        self.error: str | None = None  #: why the thread ended early (the bus), or None

    @property
    def running(self) -> bool:
        """The thread is beating."""
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> None:
        """Start beating (at once, then every period); no-op when already running."""
        if self.running:
            return
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(self._stop,), name="epos2-host-heartbeat", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop beating; returns once no further heartbeat will be sent by the thread."""
        self._stop.set()
        thread, self._thread = self._thread, None
        if thread is not None and thread is not threading.current_thread():
            thread.join(max(1.0, 2 * self.period_s))

    def _run(self, stop: threading.Event) -> None:
        while not stop.is_set():
            try:
                self._send()
            except DriveError as exc:  # the bus is gone; the driver latched why
                self.error = str(exc)
                logger.warning("host heartbeat stopped: %s", exc)
                return
            self.sent += 1
            if stop.wait(self.period_s):
                return


class DriveWatcher:
    """Heartbeat lost/back and another-master edges, as events (pure: ``now`` is an argument).

    :param node_ids: node id of every axis.
    :param timeout_s: ``drive_heartbeat_timeout_s``: a drive silent this long is lost.
    :param master_window_s: ``master_listen_s``: master traffic within this long counts; 0 = not looked for.
    """

    def __init__(self, node_ids: Sequence[int], timeout_s: float, master_window_s: float) -> None:
        self.node_ids = tuple(node_ids)
        self.timeout_s = timeout_s
        self.master_window_s = master_window_s
        self._lost_at: list[float | None] = [None] * len(self.node_ids)  # when each was declared lost
        self._master_active = False

    def heartbeats(self, expected_t: Sequence[float], seen_t: Sequence[float], now: float) -> list[DriveEvent]:
        """Edges of each drive's heartbeat: lost when ``now`` is ``timeout_s`` past ``expected_t``
        (the latest heartbeat, or the grace a configuration gave), back when one arrives after
        the loss (``seen_t``: the latest heartbeat's arrival)."""
        events = []
        for k, (expected, seen) in enumerate(zip(expected_t, seen_t, strict=True)):
            node = self.node_ids[k]
            lost_at = self._lost_at[k]
            if lost_at is None and now - expected > self.timeout_s:
                self._lost_at[k] = now
                events.append(
                    DriveEvent(
                        EventKind.HEARTBEAT_LOST,
                        now,
                        f"axis {k} (node {node}): no heartbeat for {now - max(expected, seen):.2f} s (powered off, "
                        "cable, or booted again without its heartbeat): it is configured again on the next enable "
                        "or reset",
                        axis=k,
                        node_id=node,
                    )
                )
            elif lost_at is not None and seen > lost_at:
                self._lost_at[k] = None
                events.append(
                    DriveEvent(EventKind.HEARTBEAT_RESTORED, now, f"axis {k} (node {node}): heartbeat back", k, node)
                )
        return events

    def masters(self, watch: MasterWatch, now: float) -> list[DriveEvent]:
        """One event when master traffic appears after none within ``master_window_s``."""
        if self.master_window_s <= 0:
            return []
        heard = watch.heard(now - self.master_window_s)
        if not heard:
            self._master_active = False
            return []
        if self._master_active:
            return []
        self._master_active = True
        return [
            DriveEvent(
                EventKind.OTHER_MASTER,
                now,
                f"another CANopen master is on the bus: {describe_masters(heard, now)}",
                traffic=heard,
            )
        ]
