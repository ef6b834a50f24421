"""CiA 402 sequences of the EPOS2 driver: drive every axis to a state, ramp down, fault reset.

Each sequence runs *non-control cycles*, one CiA 402 step per SYNC period: SYNC and host
heartbeat, a bounded wait for the drives' answers (:attr:`CycleIO.sync_and_wait`), then one
RxPDO1 per axis with the chosen controlword and zero velocity (:attr:`CycleIO.finish_cycle`).
Waiting lets the next controlword see the state the previous one produced. The sequences decide
only the controlwords; the frames, the bus state and the latches stay with the driver
(:mod:`drivers.epos2.axes`), which hands them in as a :class:`CycleIO`.
"""

from __future__ import annotations

import time
from collections.abc import Awaitable, Callable, Collection, Sequence
from dataclasses import dataclass

from drivers.cia402 import Controlword, State, next_controlword
from drivers.epos2.config import Epos2Config
from drivers.errors import DriveFaultError, DriveTimeoutError

_FAULTY = (State.FAULT, State.FAULT_REACTION_ACTIVE)


@dataclass(frozen=True, slots=True)
class CycleIO:
    """What a sequence needs from the driver (bound methods of :class:`~drivers.epos2.Epos2Axes`)."""

    config: Epos2Config
    #: SYNC + heartbeat, bounded wait for the TPDOs; returns (cycle start, state of every axis)
    sync_and_wait: Callable[[], Awaitable[tuple[float, list[State]]]]
    #: RxPDO1 per axis with these controlwords and velocity 0, then sleep out the period
    finish_cycle: Callable[[float, Sequence[int]], Awaitable[None]]
    #: latest averaged velocity of every axis [rpm]
    velocities_rpm: Callable[[], list[int]]
    #: latch ``axis`` as faulted and return the error naming its newest EMCY
    fault_of: Callable[[int], DriveFaultError]
    #: raise when the bus is lost or found silent (the step named by the argument)
    require_bus: Callable[[str], None]
    #: after a cycle: raise when no drive was heard for the heartbeat timeout
    require_heard: Callable[[str], None]


def hold_word(state: State) -> int:
    """Controlword that keeps an axis in ``state`` once it got there."""
    return {
        State.OPERATION_ENABLED: Controlword.ENABLE_OPERATION,
        State.SWITCHED_ON: Controlword.SWITCH_ON,
        State.READY_TO_SWITCH_ON: Controlword.SHUTDOWN,
    }.get(state, Controlword.DISABLE_VOLTAGE).value


async def drive_to(
    io: CycleIO, target: State, what: str, *, leave_faulted: bool = False, ignore: Collection[int] = ()
) -> None:
    """Cycle until every axis is in ``target``, one CiA 402 step per SYNC period.

    A faulted axis raises :class:`DriveFaultError`, or with ``leave_faulted`` counts as done (its
    controlword never has the fault-reset bit). The axes in ``ignore`` (unreachable: their
    statusword is stale) count as done and get the controlword of ``target``. Raises
    :class:`DriveTimeoutError` after ``state_timeout_s``.
    """
    deadline = time.monotonic() + io.config.state_timeout_s
    while True:
        if leave_faulted:  # disable(): the bus may go during the sequence
            io.require_bus(what)
        t0, states = await io.sync_and_wait()
        if leave_faulted:
            io.require_heard(what)
            states = [target if s in _FAULTY else s for s in states]
        states = [target if k in ignore else s for k, s in enumerate(states)]
        for k, s in enumerate(states):
            if s in _FAULTY:
                raise io.fault_of(k)
        cws = []
        for s in states:
            cw = next_controlword(s, target)
            cws.append(int(cw) if cw is not None else hold_word(target))
        await io.finish_cycle(t0, cws)
        if all(s is target for s in states):
            return
        if time.monotonic() > deadline:
            bad = [k for k, s in enumerate(states) if s is not target]
            raise DriveTimeoutError(
                f"{what}: axes {bad} in {[states[k].name for k in bad]}, "
                f"not {target.name} after {io.config.state_timeout_s} s",
                bad[0],
            )


async def ramp_to_standstill(io: CycleIO, *, stopping: bool, ignore: Collection[int] = ()) -> None:
    """Command velocity 0 until every axis reads < 1 rpm or ``disable_ramp_timeout_s`` passed.

    Axes in OPERATION ENABLED ramp with their profile deceleration (controlword 0x000F); after a
    fault (``stopping``), and for axes in any other state, quick stop (0x0002) is held. The
    velocities of the axes in ``ignore`` (unreachable) are not waited for.
    """
    deadline = time.monotonic() + io.config.disable_ramp_timeout_s
    while True:
        io.require_bus("disable")
        t0, states = await io.sync_and_wait()
        io.require_heard("disable")
        vel = io.velocities_rpm()
        cws = [
            int(Controlword.ENABLE_OPERATION)
            if s is State.OPERATION_ENABLED and not stopping
            else int(Controlword.QUICK_STOP)
            for s in states
        ]
        await io.finish_cycle(t0, cws)
        if all(abs(v) < 1 for k, v in enumerate(vel) if k not in ignore) or time.monotonic() > deadline:
            return


async def reset_faults(io: CycleIO, *, ignore: Collection[int] = ()) -> None:
    """Reset every axis in FAULT to SWITCH ON DISABLED: controlword 0x0000, then 0x0080 (the
    rising edge of bit 7), alternating until it leaves FAULT; the other axes hold quick stop.

    Raises :class:`DriveTimeoutError` if an axis stays in FAULT for ``state_timeout_s`` (its
    cause is still present). The axes in ``ignore`` (unreachable) are not waited for.
    """
    deadline = time.monotonic() + io.config.state_timeout_s
    edge = [False] * len(io.config.axes)
    while True:
        t0, states = await io.sync_and_wait()
        pending = [s in _FAULTY and k not in ignore for k, s in enumerate(states)]
        cws: list[int] = []
        for k, p in enumerate(pending):
            if p and states[k] is State.FAULT:
                # 0x0000 first guarantees the rising edge of bit 7.
                cws.append(int(Controlword.FAULT_RESET if edge[k] else 0))
                edge[k] = not edge[k]
            else:
                cws.append(int(Controlword.QUICK_STOP))
        await io.finish_cycle(t0, cws)
        if not any(pending):
            return
        if time.monotonic() > deadline:
            bad = [k for k, p in enumerate(pending) if p]
            raise DriveTimeoutError(f"fault reset: axes {bad} still in FAULT", bad[0])
