"""Homing Mode (0x6060 = 6) of the simulated EPOS2: a home switch and an encoder index on the motor.

The reference hardware of a simulated axis (:class:`HomeReference`) is given in *raw* motor
quadcounts — the plant's motor angle, which is what the encoder counted since power-up before any
homing: a home switch active on ``[switch_qc, switch_qc + switch_width_qc]`` (``switch_qc`` None:
no switch wired), index pulses at ``index_qc + k · qc_per_rev`` (an encoder with index,
0x2210:02 = 1). :class:`SimHoming` runs one homing on that hardware (the methods of
``models.toml [homing]``; the numbers below are 0x6098 values), turning it into a velocity demand
[rpm] ramped with 0x609A:

- 35 actual position: home is where the motor is; no move;
- 23 / 27 home switch, positive / negative speed: search the switch at 0x6099:01 in that
  direction (starting on the switch skips the search), then leave it at 0x6099:02 the opposite
  way; home is the edge it leaves by — the switch's negative edge (23) or its positive edge (27);
- 7 / 11 the same, then on at 0x6099:02 to the first index pulse past that edge;
- 34 / 33 index, positive / negative speed: at 0x6099:02 to the next index pulse that way.

When home is found the drive's position is re-referenced so that 0x6064 reads ``-home_offset``
(0x607C) there (CiA 402: the zero lies ``home_offset`` past the home position; 0x2081, the home
position, is taken as 0, as the driver writes it), then it decelerates to standstill with 0x609A
and reports attained (statusword bit 12) and target reached (bit 10). It reports a homing error
(bit 13) for a method outside that list, an index method without an index channel, and a search
that travels ``travel_limit_qc`` without finding its reference (an end stop; None: it searches
until the host halts it, as a drive without limit switches would). Halt (controlword bit 8) and
bit 4 falling end a homing early: standstill, target reached, not attained.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from drivers.epos2.models import HOMING_METHODS


@dataclass(frozen=True, slots=True)
class HomeReference:
    """The reference hardware of one simulated axis, in raw motor quadcounts (module docstring)."""

    switch_qc: float | None = None  #: the home switch's negative edge; None: no switch
    switch_width_qc: float = 2000.0  #: the switch is active up to switch_qc + this
    index_qc: float = 0.0  #: an index pulse at index_qc + k · qc_per_rev
    has_index: bool = True  #: the encoder has an index channel (0x2210:02 = 1)
    travel_limit_qc: float | None = None  #: a search that travels this far fails (bit 13)

    def switch_active(self, raw_qc: float) -> bool:
        """Whether the home switch is pressed at ``raw_qc``."""
        lo = self.switch_qc
        return lo is not None and lo <= raw_qc <= lo + self.switch_width_qc

    def next_index(self, raw_qc: float, direction: int, qc_per_rev: float) -> float:
        """The first index pulse strictly beyond ``raw_qc`` in ``direction`` (+1 / -1)."""
        k = (raw_qc - self.index_qc) / qc_per_rev
        n = math.floor(k) + 1 if direction > 0 else math.ceil(k) - 1
        return self.index_qc + n * qc_per_rev


class Phase(enum.Enum):
    """Where a homing is."""

    IDLE = "idle"  #: not started (or a new one may start)
    SEARCH = "search"  #: towards the switch at the switch search speed
    LEAVE = "leave"  #: off the switch at the zero search speed, the edge is home
    INDEX = "index"  #: to an index pulse at the zero search speed
    STOPPING = "stopping"  #: home found (or halted, or failed): decelerating
    DONE = "done"  #: standing still at the end


@dataclass(slots=True)
class SimHoming:
    """One axis's homing state machine (module docstring); ``step`` returns the velocity target [rpm]."""

    reference: HomeReference
    qc_per_rev: float  #: 4 × encoder pulses
    method: int = 0
    speed_switch: float = 0.0
    speed_zero: float = 0.0
    home_offset: int = 0
    phase: Phase = Phase.IDLE
    attained: bool = False  #: statusword bit 12
    error: bool = False  #: statusword bit 13
    homed: bool = False  #: a home was found since power-up (the position is referenced)
    shift_qc: float = 0.0  #: reported position = raw + shift
    _direction: int = 0
    _goal_qc: float = 0.0  # the index pulse aimed at (INDEX)
    _start_qc: float = 0.0
    _last_qc: float = 0.0

    @property
    def active(self) -> bool:
        """A homing is under way (the drive moves by itself)."""
        return self.phase not in (Phase.IDLE, Phase.DONE)

    def start(self, method: int, speed_switch: int, speed_zero: int, home_offset: int, raw_qc: float) -> None:
        """The rising edge of controlword bit 4: start homing with these 0x6098/0x6099/0x607C values."""
        self.method, self.home_offset = method, home_offset
        self.speed_switch, self.speed_zero = float(speed_switch), float(speed_zero)
        self.attained = self.error = False
        self._start_qc = self._last_qc = raw_qc
        m = HOMING_METHODS.get(method)
        if m is None or (m.index and not self.reference.has_index):
            self._fail()
            return
        self._direction = m.direction
        if m.direction == 0:
            self._found(raw_qc)
        elif m.switch:
            self.phase = Phase.LEAVE if self.reference.switch_active(raw_qc) else Phase.SEARCH
        else:
            self._aim_index(raw_qc, m.direction)

    def interrupt(self) -> None:
        """Halt or bit 4 falling: stop where it is, not attained."""
        if self.active:
            self.phase = Phase.STOPPING

    def _fail(self) -> None:
        self.error = True
        self.phase = Phase.STOPPING

    def _found(self, home_raw_qc: float) -> None:
        self.shift_qc = -self.home_offset - home_raw_qc
        self.attained = self.homed = True
        self.phase = Phase.STOPPING

    def _aim_index(self, raw_qc: float, direction: int) -> None:
        self._goal_qc = self.reference.next_index(raw_qc, direction, self.qc_per_rev)
        self._direction = direction
        self.phase = Phase.INDEX

    def step(self, raw_qc: float, standing: bool) -> float:
        """Advance on the motor's raw position; the velocity target [rpm] (0 when stopping).

        ``standing``: the demand has reached 0 (ends STOPPING)."""
        ref, last, self._last_qc = self.reference, self._last_qc, raw_qc
        m = HOMING_METHODS.get(self.method)
        if self.phase is Phase.SEARCH:
            limit = ref.travel_limit_qc
            if limit is not None and abs(raw_qc - self._start_qc) > limit:
                self._fail()
            elif ref.switch_active(raw_qc):
                self.phase = Phase.LEAVE
            else:
                return self._direction * self.speed_switch
        if self.phase is Phase.LEAVE:
            back = -self._direction
            lo = ref.switch_qc if ref.switch_qc is not None else raw_qc
            edge = lo if self._direction > 0 else lo + ref.switch_width_qc
            # the edge crossed moving back (an overshoot past the switch's far side comes back through it)
            if (last - edge) * back <= 0 < (raw_qc - edge) * back:
                if m is not None and m.index:
                    self._aim_index(edge, back)
                else:
                    self._found(edge)
            else:
                return back * self.speed_zero
        if self.phase is Phase.INDEX:
            if (raw_qc - self._goal_qc) * self._direction >= 0:
                self._found(self._goal_qc)
            else:
                return self._direction * self.speed_zero
        if self.phase is Phase.STOPPING and standing:
            self.phase = Phase.DONE
        return 0.0
