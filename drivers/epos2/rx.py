"""The receive side of the EPOS2 driver: what python-can's receive thread writes, and how.

canopen calls the handlers of :class:`Receiver` in its notifier thread with every frame of a
subscribed COB-ID (TxPDO1, TxPDO2, EMCY, drive heartbeat). Each handler parses the frame (wrong
lengths are counted and ignored, never raised: canopen would swallow the exception anyway) and
writes the values into :class:`RxState` under :attr:`Receiver.lock`. The control loop copies them
out under the same lock (:meth:`Epos2Axes.tick <drivers.epos2.axes.Epos2Axes.tick>`) into the
:class:`Feedback` buffers. :class:`FrameCounter` counts what no handler wants (unknown COB-IDs and
error frames). Nothing here sends a frame.
"""

from __future__ import annotations

import collections
import logging
import struct
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import can
import numpy as np
from numpy.typing import NDArray

from drivers import od
from drivers.status import EMCY_LOG, DriveEvent, DriveStatus, Emcy, EventKind, NmtState

logger = logging.getLogger("drivers.epos2")

F64 = NDArray[np.float64]
EMCY_FRAME = struct.Struct("<HB5s")  #: error code, error register, 5 bytes manufacturer field
EVENT_QUEUE = 256  #: events kept for the next look


@dataclass(slots=True)
class Feedback:
    """Latest drive feedback, one entry per axis; arrays are written in place by ``tick``."""

    q_rad: F64  #: joint position from 0x6064 [rad]
    qd_rad_s: F64  #: joint velocity from 0x2028 (5 Hz averaged) [rad/s]
    current_a: F64  #: motor current from 0x2027 (averaged) [A]
    statusword: NDArray[np.uint16]  #: 0x6041
    energy_a_rad: float = 0.0  #: running eq. 5.1 estimate Σ|i|ᵀ|q̇|Δt [A·rad]
    sync_count: int = 0  #: SYNCs sent since start

    @classmethod
    def zeros(cls, n_axes: int) -> Feedback:
        """Feedback buffers for ``n_axes`` axes, all zero."""
        return cls(
            q_rad=np.zeros(n_axes),
            qd_rad_s=np.zeros(n_axes),
            current_a=np.zeros(n_axes),
            statusword=np.zeros(n_axes, dtype=np.uint16),
        )


@dataclass(slots=True)
class RxState:
    """Values written by the CAN receive thread (guarded by :attr:`Receiver.lock`)."""

    statusword: list[int]
    velocity_rpm: list[int]
    position_qc: list[int]
    current_ma: list[int]
    tpdo1_count: list[int]
    heartbeat_t: list[float]  #: the latest heartbeat, or the grace given at configuration (supervision)
    heartbeat_seen_t: list[float]  #: the latest heartbeat's arrival (monotonic), 0: none
    heartbeat_state: list[int]
    booted: list[threading.Event]
    operational_seen: list[bool]
    emcy: collections.deque[tuple[int, int, int]] = field(default_factory=collections.deque)
    #: per axis the last EMCYs (what a status reports; the tick consumes ``emcy`` instead)
    emcy_log: list[collections.deque[Emcy]] = field(default_factory=list)
    #: what changed, for the next look (Epos2Axes.watch); bounded: the oldest go when nobody looks
    events: collections.deque[DriveEvent] = field(default_factory=lambda: collections.deque(maxlen=EVENT_QUEUE))
    events_dropped: int = 0
    configured: list[bool] = field(default_factory=list)  #: configured by this host (and not lost since)
    rebooted: list[bool] = field(default_factory=list)  #: a boot-up since configured
    left_operational: list[bool] = field(default_factory=list)  #: OPERATIONAL, then another NMT state
    malformed: int = 0
    unknown: int = 0
    error_frames: int = 0
    last_frame_t: float = 0.0  #: monotonic time of the last well-formed frame from any drive

    @classmethod
    def empty(cls, n_axes: int) -> RxState:
        """Nothing received yet from ``n_axes`` drives."""
        return cls(
            statusword=[0] * n_axes,
            velocity_rpm=[0] * n_axes,
            position_qc=[0] * n_axes,
            current_ma=[0] * n_axes,
            tpdo1_count=[0] * n_axes,
            heartbeat_t=[0.0] * n_axes,
            heartbeat_seen_t=[0.0] * n_axes,
            heartbeat_state=[-1] * n_axes,
            booted=[threading.Event() for _ in range(n_axes)],
            operational_seen=[False] * n_axes,
            emcy_log=[collections.deque(maxlen=EMCY_LOG) for _ in range(n_axes)],
            configured=[False] * n_axes,
            rebooted=[False] * n_axes,
            left_operational=[False] * n_axes,
        )

    def needs_configuration(self, axis: int, now: float, timeout_s: float) -> bool:
        """Whether ``axis`` lost what this host configured: it booted again, left OPERATIONAL or has
        been silent for ``timeout_s`` (a drive that rebooted without its heartbeat, 0x1017 = 0)."""
        return (
            not self.configured[axis]
            or self.rebooted[axis]
            or self.left_operational[axis]
            or now - self.heartbeat_t[axis] > timeout_s
        )


class Receiver:
    """Frame handlers of the receive thread and the state they write.

    :param node_ids: node id of every drive, in axis order; :attr:`axis_of` maps a node id to its
        axis once the driver subscribed it.
    """

    def __init__(self, node_ids: Sequence[int]) -> None:
        self.node_ids = tuple(node_ids)
        self.lock = threading.Lock()  #: guards :attr:`state`
        self.state = RxState.empty(len(self.node_ids))  #: what the drives last sent
        self.axis_of: dict[int, int] = {}  #: node id → axis

    def _event(self, event: DriveEvent) -> None:
        """Queue ``event`` for the next look (lock held)."""
        q = self.state.events
        if q.maxlen is not None and len(q) == q.maxlen:
            self.state.events_dropped += 1
        q.append(event)

    def _axis(self, can_id: int) -> int | None:
        return self.axis_of.get(can_id & 0x7F)

    def on_tpdo1(self, can_id: int, data: bytearray, timestamp: float) -> None:
        """TxPDO1: statusword, averaged velocity [rpm]."""
        axis = self._axis(can_id)
        if axis is None or len(data) != od.TPDO1_STRUCT.size:
            self.state.malformed += 1
            return
        sw, vel = od.TPDO1_STRUCT.unpack(data)
        with self.lock:
            self.state.last_frame_t = time.monotonic()
            self.state.statusword[axis] = sw
            self.state.velocity_rpm[axis] = vel
            self.state.tpdo1_count[axis] += 1

    def on_tpdo2(self, can_id: int, data: bytearray, timestamp: float) -> None:
        """TxPDO2: position [qc], averaged current [mA]."""
        axis = self._axis(can_id)
        if axis is None or len(data) != od.TPDO2_STRUCT.size:
            self.state.malformed += 1
            return
        pos, cur = od.TPDO2_STRUCT.unpack(data)
        with self.lock:
            self.state.last_frame_t = time.monotonic()
            self.state.position_qc[axis] = pos
            self.state.current_ma[axis] = cur

    def on_emcy(self, can_id: int, data: bytearray, timestamp: float) -> None:
        """EMCY: queued as (axis, error code, error register) for the control loop."""
        axis = self._axis(can_id)
        if axis is None or len(data) != EMCY_FRAME.size:
            self.state.malformed += 1
            return
        code, register, _ = EMCY_FRAME.unpack(data)
        logger.warning("axis %d: EMCY 0x%04X register 0x%02X", axis, code, register)
        now = time.monotonic()
        emcy = Emcy(code, register, now)
        node = self.node_ids[axis]
        with self.lock:
            self.state.last_frame_t = now
            self.state.emcy.append((axis, code, register))
            self.state.emcy_log[axis].append(emcy)
            self._event(DriveEvent(EventKind.EMCY, now, f"axis {axis} (node {node}): {emcy}", axis, node, emcy))

    def on_heartbeat(self, can_id: int, data: bytearray, timestamp: float) -> None:
        """Drive heartbeat / boot-up: NMT state and arrival time."""
        axis = self._axis(can_id)
        if axis is None or len(data) != 1:
            self.state.malformed += 1
            return
        state = data[0] & 0x7F  # bit 7 is the guarding toggle bit
        now = time.monotonic()
        node = self.node_ids[axis]
        with self.lock:
            rx = self.state
            rx.heartbeat_t[axis] = rx.heartbeat_seen_t[axis] = rx.last_frame_t = now
            previous, rx.heartbeat_state[axis] = rx.heartbeat_state[axis], state
            if state == od.NMT_STATE_OPERATIONAL:
                rx.operational_seen[axis] = True
            elif rx.configured[axis] and state == od.NMT_STATE_BOOTUP and not rx.rebooted[axis]:
                rx.rebooted[axis] = True
                self._event(
                    DriveEvent(
                        EventKind.REBOOTED,
                        now,
                        f"axis {axis} (node {node}): booted again (a boot-up frame: power cycle or reset), its "
                        "configuration is lost: it is configured again on the next enable or reset",
                        axis,
                        node,
                    )
                )
            elif rx.configured[axis] and previous == od.NMT_STATE_OPERATIONAL and not rx.left_operational[axis]:
                rx.left_operational[axis] = True
                self._event(
                    DriveEvent(
                        EventKind.LEFT_OPERATIONAL,
                        now,
                        f"axis {axis} (node {node}): left NMT OPERATIONAL ({NmtState.of(state).name}): it is "
                        "configured again on the next enable or reset",
                        axis,
                        node,
                    )
                )
        if state == od.NMT_STATE_BOOTUP:
            rx.booted[axis].set()

    def statuswords(self) -> list[int]:
        """Copy of the latest statusword of every axis."""
        with self.lock:
            return list(self.state.statusword)

    def tpdo_counts(self) -> list[int]:
        """Copy of the TxPDO1 counters."""
        with self.lock:
            return list(self.state.tpdo1_count)

    def velocities_rpm(self) -> list[int]:
        """Copy of the latest averaged velocities [rpm]."""
        with self.lock:
            return list(self.state.velocity_rpm)

    def quiet_s(self, now: float) -> float:
        """Seconds since the last frame from *any* of the drives (TPDO, heartbeat, EMCY)."""
        with self.lock:
            return now - self.state.last_frame_t

    def status(
        self,
        axis: int,
        now: float,
        timeout_s: float,
        statusword: int | None,
        error_code: int = 0,
        problem: str = "",
    ) -> DriveStatus:
        """``axis`` as heard (heartbeat, EMCYs, configuration lost after ``timeout_s`` of silence),
        with the statusword and error code the caller has (a TPDO's or an SDO read's)."""
        with self.lock:
            rx = self.state
            nmt = NmtState.of(rx.heartbeat_state[axis]) if rx.heartbeat_state[axis] >= 0 else None
            return DriveStatus(
                axis=axis,
                node_id=self.node_ids[axis],
                statusword=statusword,
                nmt=nmt,
                heartbeat_age_s=None if nmt is None else now - rx.heartbeat_seen_t[axis],
                emcy=tuple(rx.emcy_log[axis]),
                error_code=error_code,
                needs_configuration=rx.needs_configuration(axis, now, timeout_s),
                problem=problem,
            )

    def take_events(self) -> tuple[tuple[DriveEvent, ...], int]:
        """The queued events, oldest first, and how many were dropped since the previous call."""
        with self.lock:
            events = tuple(self.state.events)
            self.state.events.clear()
            dropped, self.state.events_dropped = self.state.events_dropped, 0
        return events, dropped

    def last_emcy(self, axis: int) -> tuple[int, int]:
        """Code and register of the newest queued EMCY of ``axis`` (0, 0 if none); that axis's
        queued EMCYs are dropped when one is found (it has been reported)."""
        with self.lock:
            found = [(c, r) for a, c, r in self.state.emcy if a == axis and c & 0xFF00]
            if found:
                self.state.emcy = collections.deque(e for e in self.state.emcy if e[0] != axis)
        return found[-1] if found else (0, 0)


class FrameCounter(can.Listener):
    """Counts frames no canopen subscriber wants (unknown COB-IDs) and error frames.

    :param state: where to count.
    :param subscribers: canopen's ``Network.subscribers`` (COB-ID → callbacks), read live.
    """

    def __init__(self, state: RxState, subscribers: Mapping[int, object]) -> None:
        self._state = state
        self._subscribers = subscribers

    def on_message_received(self, msg: can.Message) -> None:
        if msg.is_error_frame:
            self._state.error_frames += 1
        elif msg.arbitration_id not in self._subscribers:
            self._state.unknown += 1

    def stop(self) -> None:
        """Nothing to release."""
