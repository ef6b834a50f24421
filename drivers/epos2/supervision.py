"""Fault classification of the EPOS2 driver's control tick (pure: no I/O, no clock).

Every tick takes a :class:`Snapshot` of what the receive thread last saw (statuswords, the
oldest queued EMCY, heartbeat times and NMT states, TxPDO1 counters, the last frame from any
drive) and asks :meth:`Supervisor.check` for a :class:`Verdict` at time ``now``: the first *new*
fault, or none. In this order:

1. an EMCY with an error code (``code & 0xFF00``): :class:`~drivers.errors.DriveFaultError`;
2. a statusword in FAULT or FAULT REACTION ACTIVE: :class:`~drivers.errors.DriveFaultError`
   with the newest queued EMCY of that axis;
3. nothing at all from *any* drive for half ``drive_heartbeat_timeout_s`` while a drive is about
   to be declared lost and this loop kept ticking: "CAN bus silent" (the bus, not one drive);
4. TxPDO1 of one drive stopped advancing (feedback frozen), then a drive heartbeat older than
   the timeout: :class:`~drivers.errors.DriveLostError` naming that axis;
5. unless the axes are stopping: a drive that rebooted or left NMT OPERATIONAL, or left
   OPERATION ENABLED: :class:`~drivers.errors.DriveLostError`.

A reported fault is latched per axis (:attr:`Supervisor.faulted`) until :meth:`clear_faults`,
so it is raised once.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from drivers import od
from drivers.cia402 import State, state_from_statusword
from drivers.errors import DriveError, DriveFaultError, DriveLostError


@dataclass(slots=True)
class Snapshot:
    """What the host knew at one tick; the lists have one entry per axis."""

    statusword: list[int]  #: latest 0x6041
    heartbeat_t: list[float]  #: monotonic arrival time of the latest drive heartbeat
    heartbeat_state: list[int]  #: NMT state in it (-1: none yet)
    operational_seen: list[bool]  #: an OPERATIONAL heartbeat arrived since start
    tpdo1_count: list[int]  #: TxPDO1 frames received
    last_frame_t: float = 0.0  #: monotonic time of the last frame from any drive
    emcy: tuple[int, int, int] | None = None  #: the oldest queued EMCY (axis, code, register)
    queued_emcy: tuple[tuple[int, int, int], ...] = ()  #: the EMCYs still queued behind it
    stopping: bool = False  #: the axes are commanded to quick stop (after a fault)

    @classmethod
    def empty(cls, n_axes: int) -> Snapshot:
        """Buffers for ``n_axes`` axes (filled in place every tick)."""
        return cls(
            statusword=[0] * n_axes,
            heartbeat_t=[0.0] * n_axes,
            heartbeat_state=[-1] * n_axes,
            operational_seen=[False] * n_axes,
            tpdo1_count=[0] * n_axes,
        )


@dataclass(frozen=True, slots=True)
class Verdict:
    """Outcome of one check: the new fault to raise (or None), and the axis whose queued EMCYs
    it reported (the caller drops them from its queue)."""

    error: DriveError | None = None
    reported_emcy_axis: int | None = None


OK = Verdict()


@dataclass(slots=True)
class Supervisor:
    """Latches and timers of the fault classification of :class:`~drivers.epos2.Epos2Axes`.

    :param node_ids: node id of every axis (for the messages).
    :param timeout_s: ``drive_heartbeat_timeout_s``: a drive silent this long is lost.
    """

    node_ids: Sequence[int]
    timeout_s: float
    faulted: list[bool] = field(default_factory=list)  #: latched per axis until clear_faults()
    tpdo_seen: list[int] = field(default_factory=list)  #: TxPDO1 count at the last check
    tpdo_t: list[float] = field(default_factory=list)  #: when it last advanced (inf: not armed)
    check_t: float = -math.inf  #: when the previous check ran (a stall of the host vs a silent bus)
    bus_silent: str | None = None  #: why the bus was found silent (latched until enable)

    def __post_init__(self) -> None:
        n = len(self.node_ids)
        self.faulted = [False] * n
        self.tpdo_seen = [0] * n
        self.tpdo_t = [math.inf] * n

    @property
    def n_axes(self) -> int:
        """Number of axes."""
        return len(self.node_ids)

    def rearm(self) -> None:
        """Forget when TxPDO1 last advanced (after enable: the first check re-arms the timers)."""
        self.tpdo_t = [math.inf] * self.n_axes

    def clear_faults(self) -> None:
        """Forget the latched faults (after a fault reset)."""
        self.faulted = [False] * self.n_axes

    def _axis(self, k: int) -> str:
        return f"axis {k} (node {self.node_ids[k]})"

    def check(self, snap: Snapshot, now: float) -> Verdict:
        """The first new fault in ``snap`` at monotonic time ``now`` (see the module docstring)."""
        faulted = self.faulted
        if snap.emcy is not None:
            axis, code, reg = snap.emcy
            if code & 0xFF00 and not faulted[axis]:
                faulted[axis] = True
                return Verdict(DriveFaultError(axis, self.node_ids[axis], code, reg))
        for k in range(self.n_axes):
            state = state_from_statusword(snap.statusword[k])
            if state in (State.FAULT, State.FAULT_REACTION_ACTIVE) and not faulted[k]:
                faulted[k] = True
                found = [(c, r) for a, c, r in snap.queued_emcy if a == k and c & 0xFF00]
                code, reg = found[-1] if found else (0, 0)
                return Verdict(DriveFaultError(k, self.node_ids[k], code, reg), k if found else None)
        timeout = self.timeout_s
        gap, self.check_t = now - self.check_t, now  # since the previous tick
        hb_t = min(snap.heartbeat_t)
        lost = now - hb_t > timeout
        for k in range(self.n_axes):  # TxPDO1 answers every SYNC: when did each last advance
            count = snap.tpdo1_count[k]
            if count != self.tpdo_seen[k] or self.tpdo_t[k] == math.inf:
                self.tpdo_seen[k] = count
                self.tpdo_t[k] = now
            elif now - self.tpdo_t[k] > timeout:
                lost = True
        if lost and gap < timeout / 2 and not all(faulted):
            # A drive is about to be declared lost while this loop kept ticking (not a stall of
            # this process). If nothing at all came from any drive for half the timeout (live
            # drives answer every SYNC and beat every producer period), it is the bus (cable,
            # adapter, hub), not that drive.
            quiet = now - snap.last_frame_t
            if quiet > timeout / 2:
                self.faulted = [True] * self.n_axes
                self.bus_silent = (
                    f"CAN bus silent: no frame from any of the {self.n_axes} drives "
                    f"(nodes {list(self.node_ids)}) for {quiet:.3f} s"
                )
                return Verdict(DriveLostError(self.bus_silent))
        for k in range(self.n_axes):  # frozen feedback: TxPDO1 stopped coming from one drive
            if now - self.tpdo_t[k] > timeout and not faulted[k]:
                faulted[k] = True
                return Verdict(
                    DriveLostError(
                        f"{self._axis(k)}: no TPDO feedback for {now - self.tpdo_t[k]:.3f} s (feedback frozen)", k
                    )
                )
        if now - hb_t > timeout:
            ages = [now - t for t in snap.heartbeat_t]
            k = max(range(self.n_axes), key=ages.__getitem__)
            if not faulted[k]:
                faulted[k] = True
                return Verdict(DriveLostError(f"{self._axis(k)}: no heartbeat for {ages[k]:.3f} s", k))
        if not snap.stopping:
            for k in range(self.n_axes):
                hb = snap.heartbeat_state[k]
                left = hb == od.NMT_STATE_BOOTUP or (snap.operational_seen[k] and hb != od.NMT_STATE_OPERATIONAL)
                if left and not faulted[k]:
                    faulted[k] = True
                    return Verdict(
                        DriveLostError(f"{self._axis(k)}: NMT state 0x{hb:02X} (rebooted or left OPERATIONAL)", k)
                    )
                sw = snap.statusword[k]
                state = state_from_statusword(sw)
                if state is not State.OPERATION_ENABLED and not faulted[k]:
                    faulted[k] = True
                    return Verdict(
                        DriveLostError(
                            f"{self._axis(k)}: left OPERATION ENABLED (statusword 0x{sw:04X}, {state.name})", k
                        )
                    )
        return OK
