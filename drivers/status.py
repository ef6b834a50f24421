"""What a drive set reports about its drives (pure: no I/O, no clock; times are monotonic seconds).

The types a caller of the drive set reads instead of decoding statuswords and EMCY frames itself:

- :class:`DriveStatus` — one drive: its CiA 402 state (from its statusword), NMT state and
  heartbeat age, its last EMCY codes, the newest entry of its error history;
- :class:`DriveEvent` / :class:`WatchReport` — what changed since the previous look (a new EMCY,
  a heartbeat lost or back, a drive that booted again or left OPERATIONAL, another master);
- :class:`ForeignTraffic` — frames only a CANopen master sends that this host did not send;
- :class:`ResetReport` — what a fault reset found when it read every drive back.

Axis numbers are indices into the configured axes (0-based), as everywhere in ``drivers``.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

from drivers import od
from drivers.cia402 import State, state_from_statusword

EMCY_LOG = 8  #: EMCYs kept per drive (the newest)


class NmtState(enum.IntEnum):
    """NMT state a heartbeat reports (CiA 301); UNKNOWN for any other byte."""

    BOOTUP = od.NMT_STATE_BOOTUP
    STOPPED = od.NMT_STATE_STOPPED
    OPERATIONAL = od.NMT_STATE_OPERATIONAL
    PRE_OPERATIONAL = od.NMT_STATE_PRE_OPERATIONAL
    UNKNOWN = 0xFF

    @classmethod
    def of(cls, code: int) -> NmtState:
        """The state of a heartbeat byte (bit 7, the guarding toggle, ignored)."""
        try:
            return cls(code & 0x7F)
        except ValueError:
            return cls.UNKNOWN


@dataclass(frozen=True, slots=True)
class Emcy:
    """One EMCY frame of a drive: error code (0x0000: error reset), error register, arrival time."""

    code: int
    register: int
    t: float  #: monotonic arrival time [s]

    @property
    def is_error(self) -> bool:
        """An error (not the 0x0000 "error reset / no error" a fault reset sends)."""
        return bool(self.code & 0xFF00)

    @property
    def text(self) -> str:
        """The meaning of the code."""
        return od.emcy_text(self.code) if self.code else "error reset / no error"

    def __str__(self) -> str:
        return f"EMCY 0x{self.code:04X} ({self.text}), register 0x{self.register:02X}"


@dataclass(frozen=True, slots=True)
class DriveStatus:
    """One drive as the host knows it.

    ``statusword`` comes from the latest TxPDO1 (:meth:`~drivers.epos2.Epos2Axes.statuses`) or an
    SDO read of 0x6041 (:meth:`~drivers.epos2.Epos2Axes.read_statuses`); ``error_code`` is the
    newest entry of the drive's error history 0x1003:01 (read with the statusword of a drive in
    FAULT, else 0).
    """

    axis: int
    node_id: int
    statusword: int | None  #: 0x6041; None: neither received nor read
    nmt: NmtState | None  #: the latest heartbeat's NMT state; None: no heartbeat since start
    heartbeat_age_s: float | None  #: since the latest heartbeat; None: none since start
    emcy: tuple[Emcy, ...] = ()  #: the drive's last EMCYs, oldest first (at most EMCY_LOG)
    error_code: int = 0  #: 0x1003:01 (low 16 bits), read from a drive in FAULT
    needs_configuration: bool = False  #: booted again, silent or left OPERATIONAL since configured
    problem: str = ""  #: why the drive could not be read (e.g. no SDO answer), else ""

    @property
    def state(self) -> State:
        """CiA 402 state from the statusword (UNKNOWN when there is none)."""
        return State.UNKNOWN if self.statusword is None else state_from_statusword(self.statusword)

    @property
    def faulted(self) -> bool:
        """In FAULT or FAULT REACTION ACTIVE."""
        return self.state in (State.FAULT, State.FAULT_REACTION_ACTIVE)

    @property
    def last_error(self) -> Emcy | None:
        """The newest EMCY with an error code, if any."""
        return next((e for e in reversed(self.emcy) if e.is_error), None)

    @property
    def fault_code(self) -> int:
        """The code of the drive's fault: its error history, else its newest error EMCY, else 0."""
        if self.error_code:
            return self.error_code
        last = self.last_error
        return last.code if last is not None else 0

    @property
    def ready(self) -> bool:
        """Reachable, not in FAULT and configured: it can be enabled."""
        return not self.problem and not self.faulted and not self.needs_configuration and self.statusword is not None

    def line(self) -> str:
        """One line: ``axis 1 (node 2): FAULT (statusword 0x0108), EMCY 0x8130 (...), heartbeat 0.04 s ago
        (OPERATIONAL)``."""
        head = f"axis {self.axis} (node {self.node_id})"
        if self.problem:
            return f"{head}: {self.problem}"
        sw = "no statusword" if self.statusword is None else f"statusword 0x{self.statusword:04X}"
        parts = [f"{head}: {self.state.name} ({sw})"]
        code = self.fault_code
        if self.faulted or code:
            parts.append(f"EMCY 0x{code:04X} ({od.emcy_text(code)})" if code else "no EMCY code")
        if self.heartbeat_age_s is None:
            parts.append("no heartbeat")
        else:
            nmt = self.nmt.name if self.nmt is not None else "?"
            parts.append(f"heartbeat {self.heartbeat_age_s:.2f} s ago ({nmt})")
        if self.needs_configuration:
            parts.append("needs configuring (booted again, silent or left OPERATIONAL)")
        return ", ".join(parts)


@dataclass(frozen=True, slots=True)
class ForeignTraffic:
    """Frames of one COB-ID that only a master sends, heard from another process or host."""

    cob_id: int
    kind: str  #: e.g. "NMT", "SYNC", "RPDO1 to node 3", "SDO request to node 2", "heartbeat of node 127"
    count: int
    first_t: float  #: monotonic [s]
    last_t: float  #: monotonic [s]

    def describe(self, now: float) -> str:
        """``0x000 NMT x3 (first 2.10 s ago, last 0.10 s ago)``."""
        return (
            f"0x{self.cob_id:03X} {self.kind} x{self.count} (first {now - self.first_t:.2f} s ago, "
            f"last {now - self.last_t:.2f} s ago)"
        )


class EventKind(enum.Enum):
    """What a :class:`DriveEvent` reports."""

    EMCY = "emcy"  #: a drive sent an EMCY (an error, or the 0x0000 of a reset)
    HEARTBEAT_LOST = "heartbeat-lost"  #: no heartbeat for drive_heartbeat_timeout_s
    HEARTBEAT_RESTORED = "heartbeat-restored"  #: heartbeats again after a loss
    REBOOTED = "rebooted"  #: a boot-up frame: the drive lost its configuration (power cycle, reset)
    LEFT_OPERATIONAL = "left-operational"  #: a heartbeat with another NMT state than OPERATIONAL
    OTHER_MASTER = "other-master"  #: master traffic this host did not send


@dataclass(frozen=True, slots=True)
class DriveEvent:
    """One change the host noticed; ``text`` says it in one line."""

    kind: EventKind
    t: float  #: monotonic [s]
    text: str
    axis: int | None = None
    node_id: int | None = None
    emcy: Emcy | None = None
    traffic: tuple[ForeignTraffic, ...] = ()

    @property
    def is_fault(self) -> bool:
        """Whether the drives can no longer be trusted as they were configured: an error EMCY, a
        lost heartbeat, a reboot, a drive out of OPERATIONAL, another master. Not a fault: a
        heartbeat back, an EMCY 0x0000."""
        if self.kind is EventKind.EMCY:
            return self.emcy is not None and self.emcy.is_error
        return self.kind is not EventKind.HEARTBEAT_RESTORED


@dataclass(frozen=True, slots=True)
class WatchReport:
    """What changed since the previous :meth:`~drivers.epos2.Epos2Axes.watch`, in order."""

    t: float  #: monotonic [s]
    events: tuple[DriveEvent, ...] = ()
    dropped: int = 0  #: events lost because nobody looked for a long while (a bounded queue)

    @property
    def faults(self) -> tuple[DriveEvent, ...]:
        """The events that are faults (:attr:`DriveEvent.is_fault`)."""
        return tuple(e for e in self.events if e.is_fault)


@dataclass(frozen=True, slots=True)
class ResetReport:
    """What :meth:`~drivers.epos2.Epos2Axes.reset` found when it read every drive back."""

    statuses: tuple[DriveStatus, ...]
    reconfigured: tuple[int, ...] = ()  #: axes configured again first (booted again, silent, out of OPERATIONAL)
    notes: tuple[str, ...] = field(default=())  #: what went wrong on the way (a sequence's timeout)

    @property
    def not_ready(self) -> tuple[DriveStatus, ...]:
        """The drives that cannot be enabled: still in FAULT, unreachable, or not configured."""
        return tuple(s for s in self.statuses if not s.ready)

    @property
    def ok(self) -> bool:
        """Every drive is ready to be enabled."""
        return not self.not_ready

    def summary(self) -> str:
        """One line: ``every drive ready`` or the drives that are not, each with its cause."""
        if self.ok:
            done = f" (axes {list(self.reconfigured)} configured again)" if self.reconfigured else ""
            return f"every drive ready{done}"
        return "; ".join(s.line() for s in self.not_ready)
