"""The loop clock: absolute deadlines, overruns, skip-ahead and lateness — one for every loop.

The service's run loop (:mod:`.loop`) and the daemon's hold/jog/goto cycle tick on a
:class:`LoopClock`: tick ``k`` is due at ``t0 + k·Δt`` (no drift: a late wake-up does not move
the later deadlines), a wake-up later than a whole period counts the periods it missed as
overruns and skips them (no burst of catch-up ticks), and every tick's lateness is kept for the
run's summary. ``ebplan sim`` advances a :class:`VirtualClock` instead: simulated time, no waiting.

Neither reads a clock or sleeps by itself: the time source and the sleep are given (the loops
give ``time.monotonic`` and ``asyncio.sleep``), so a real-time thread can drive the same clock
with its own sleep and :meth:`LoopClock.arrive` at the measured time it woke up.
"""

from __future__ import annotations

import time
from collections.abc import Awaitable, Callable


class LoopClock:
    """Deadlines ``t0 + k·Δt`` on a monotonic time source.

    Args:
        dt_s: the control period [s].
        now: the time source [s] (monotonic).
        keep_lateness: keep every tick's lateness in :attr:`late_s` (a run's; the daemon's
            lifelong cycle counts overruns only).
    """

    def __init__(self, dt_s: float, now: Callable[[], float] = time.monotonic, keep_lateness: bool = True) -> None:
        self.dt_s = dt_s
        self.now = now
        self.keep_lateness = keep_lateness
        self.t0 = now()
        self.k = 0  #: the tick due next (or being run)
        self.overruns = 0  #: control periods missed entirely
        self.late_s: list[float] = []  #: lateness of each tick vs its deadline [s]

    def restart(self) -> None:
        """Tick 0 is due now (a new run, or the cycle taking the axes back after one)."""
        self.t0 = self.now()
        self.k = 0

    @property
    def t(self) -> float:
        """The run time of tick ``k``: ``k·Δt`` [s]."""
        return self.k * self.dt_s

    @property
    def deadline(self) -> float:
        return self.t0 + self.k * self.dt_s

    def arrive(self, now: float) -> float:
        """The loop woke at ``now`` for tick ``k``: whole periods missed are counted and skipped;
        returns the lateness against the (new) deadline [s]."""
        late = now - self.deadline
        if late > self.dt_s:  # missed whole periods: count them and skip ahead, no burst
            missed = int(late / self.dt_s)
            self.overruns += missed
            self.k += missed
            late = now - self.deadline
        if self.keep_lateness:
            self.late_s.append(late)
        return late

    async def wait(self, sleep: Callable[[float], Awaitable[object]]) -> float:
        """Sleeps until tick ``k`` is due and :meth:`arrive`\\ s; returns the time it woke [s]."""
        now = self.now()
        due = self.deadline - now
        if due > 0:
            await sleep(due)
            now = self.now()
        self.arrive(now)
        return now

    def advance(self) -> None:
        """On to the next tick."""
        self.k += 1


class VirtualClock:
    """Simulated time for ``ebplan sim``: each tick advances ``t`` by ``Δt``.

    The time is summed tick by tick (``t += Δt``), as the thesis's simulations step it, so the
    scenarios' disturbances at ``t`` fire on the tick they always fired on. Never late.
    """

    def __init__(self, dt_s: float) -> None:
        self.dt_s = dt_s
        self.t = 0.0  #: simulated time after the ticks so far [s]
        self.k = 0
        self.overruns = 0
        self.late_s: list[float] = []

    def advance(self) -> None:
        self.t += self.dt_s
        self.k += 1
