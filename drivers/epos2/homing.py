"""Homing with the EPOS2's Homing Mode: the cycles between "Homing Mode set" and "home attained".

:meth:`Epos2Axes.home <drivers.epos2.axes.Epos2Axes.home>` writes each homing axis's parameters and
Homing Mode over SDO (:func:`~drivers.epos2.setup.homing_plan`), runs :func:`run_homing`, and goes
back to Profile Velocity Mode (:func:`~drivers.epos2.setup.velocity_mode_plan`) whatever happened.
:func:`run_homing` cycles like the other CiA 402 sequences (:mod:`~drivers.epos2.sequences`:
SYNC, heartbeat, a bounded wait for the TPDOs, one RxPDO1 per axis with velocity 0), one
controlword per axis:

- the homing axes get 0x000F once (bit 4 low), then 0x001F: the rising edge of bit 4 starts
  homing; the drive moves by itself (method 0x6098, speeds 0x6099, acceleration 0x609A). Their
  statuswords count from the cycle after the edge (a drive homed before may still show bit 12);
- the other axes hold 0x000F with target velocity 0 (Profile Velocity Mode at standstill).

An axis is done when its statusword has bit 12 (homing attained) and bit 10 (target reached:
standing still at the end); bit 13 (homing error) raises :class:`~drivers.errors.HomingError`, no
attained home within the axis's ``homing.timeout_s`` :class:`~drivers.errors.HomingTimeoutError`;
either way every homing axis is first halted (bit 8, decelerating with 0x609A) until it stands
still or a second passes. An axis in FAULT raises :class:`~drivers.errors.DriveFaultError`, one
that left OPERATION ENABLED :class:`~drivers.errors.DriveLostError`; the bus lost or silent raises
as in the other sequences.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from drivers import od
from drivers.cia402 import Controlword, State
from drivers.epos2.config import HomingConfig
from drivers.epos2.sequences import CycleIO
from drivers.errors import DriveLostError, HomingError, HomingTimeoutError

_FAULTY = (State.FAULT, State.FAULT_REACTION_ACTIVE)
_HALT_S = 1.0
_START = int(Controlword.ENABLE_OPERATION) | od.CW_HOMING_START  # 0x001F
_HALT = int(Controlword.HALT) | od.CW_HOMING_START  # 0x011F: halt homing, keep the edge high


@dataclass(frozen=True, slots=True)
class HomingResult:
    """One homed axis: where its encoder and joint are after homing."""

    axis: int
    node_id: int
    method: int
    position_qc: int  #: 0x6064 after homing (the home position reads -home_offset_qc)
    q_rad: float  #: the joint angle there (drivers.epos2.joints)
    duration_s: float  #: from the start edge to home attained

    def line(self, number: int | None = None) -> str:
        """``axis 1 (node 2): homed (method 23) in 3.2 s: 0x6064 = -120 qc, joint 0.1234 rad``; the axis
        as ``number`` if given (the CLI counts from 1), else its index."""
        axis = self.axis if number is None else number
        return (
            f"axis {axis} (node {self.node_id}): homed (method {self.method}) in {self.duration_s:.1f} s: "
            f"0x6064 = {self.position_qc} qc, joint {self.q_rad:.4f} rad"
        )


def attained(statusword: int) -> bool:
    """Homing attained and standing still (statusword bits 12 and 10)."""
    return statusword & (od.SW_HOMING_ATTAINED | 0x0400) == od.SW_HOMING_ATTAINED | 0x0400


async def run_homing(
    io: CycleIO, statuswords: Callable[[], list[int]], homing: dict[int, HomingConfig], node_ids: Sequence[int]
) -> dict[int, float]:
    """Cycle until every axis in ``homing`` (axis → its configuration, already in Homing Mode) has
    attained its home (module docstring); returns axis → seconds it took."""
    n = len(node_ids)
    t_start = time.monotonic()
    done: dict[int, float] = {}
    cycle = 0  # 0: bit 4 low; from 1: the start edge; statuswords answer the previous cycle's RxPDO
    while True:
        io.require_bus("homing")
        t0, states = await io.sync_and_wait()
        io.require_heard("homing")
        sw = statuswords()
        now = time.monotonic()
        for k, s in enumerate(states):
            if s in _FAULTY:
                raise io.fault_of(k)
            if s is not State.OPERATION_ENABLED:
                raise DriveLostError(
                    f"homing: axis {k} (node {node_ids[k]}) left OPERATION ENABLED "
                    f"(statusword 0x{sw[k]:04X}, {s.name})",
                    k,
                )
        failure: HomingError | None = None
        for k, h in homing.items():
            if k in done or cycle < 2:  # before the drive has seen the edge: bit 12 may be an old home
                continue
            if sw[k] & od.SW_HOMING_ERROR:
                failure = HomingError(
                    k, node_ids[k], h.method, f"the drive reports a homing error (statusword 0x{sw[k]:04X}, bit 13)"
                )
                break
            if attained(sw[k]):
                done[k] = now - t_start
            elif now - t_start > h.timeout_s:
                failure = HomingTimeoutError(
                    k,
                    node_ids[k],
                    h.method,
                    f"home not attained within {h.timeout_s:g} s (statusword 0x{sw[k]:04X}); halted",
                )
                break
        if failure is not None:
            await io.finish_cycle(t0, [_HALT if k in homing else int(Controlword.ENABLE_OPERATION) for k in range(n)])
            await _halt(io, homing, n)
            raise failure
        cws = [int(Controlword.ENABLE_OPERATION)] * n
        for k in homing:
            cws[k] = int(Controlword.ENABLE_OPERATION) if cycle == 0 else _START
        await io.finish_cycle(t0, cws)
        cycle += 1
        if len(done) == len(homing):
            return done


async def _halt(io: CycleIO, homing: dict[int, HomingConfig], n: int) -> None:
    """Hold halt on the homing axes until all stand still (< 1 rpm) or :data:`_HALT_S` passed."""
    deadline = time.monotonic() + _HALT_S
    while time.monotonic() < deadline:
        io.require_bus("homing halt")
        t0, _ = await io.sync_and_wait()
        vel = io.velocities_rpm()
        await io.finish_cycle(t0, [_HALT if k in homing else int(Controlword.ENABLE_OPERATION) for k in range(n)])
        if all(abs(vel[k]) < 1 for k in homing):
            return
