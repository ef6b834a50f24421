"""Fuzz: malformed CAN frames (random ids, DLC, bytes, and wrong-length frames on the driver's own
TPDO/EMCY/heartbeat ids) into a running Epos2Axes with simulated drives. No crash; the wrong
lengths are counted; the driver keeps ticking (or reports a typed DriveError, never another
exception) and the axes end stopped."""

from __future__ import annotations

import asyncio
import random

import can
import pytest

from drivers import od
from drivers.bus import BusSpec, open_bus
from drivers.errors import DriveError
from tests.support.can_rig import NODE_IDS, rig, run

pytestmark = pytest.mark.integration
DRIVER_IDS = [base + n for n in NODE_IDS for base in (0x180, 0x280, 0x80, od.HEARTBEAT_BASE)]


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_malformed_frames_do_not_crash_the_driver(seed: int) -> None:
    spec = BusSpec(interface="virtual", channel=f"vcan-fuzz-{seed}")
    rnd = random.Random(seed)

    async def body() -> None:
        async with rig(spec) as r:
            await r.axes.start()
            await r.axes.enable()
            fuzz = open_bus(spec)
            wrong_length = 0
            errors: list[DriveError] = []
            try:
                for _ in range(100):  # 2 s of control ticks at 20 ms
                    for _ in range(20):
                        if rnd.random() < 0.5:  # a frame on an id the driver listens to, wrong length
                            cid = rnd.choice(DRIVER_IDS)
                            n = rnd.choice([0, 1, 3, 5, 7])
                            if cid >= od.HEARTBEAT_BASE and n == 1:
                                n = 2
                            if cid & 0x780 == 0x80 and n == 8:
                                n = 7
                            wrong_length += 1
                        else:  # anything: random id (incl. NMT, SYNC, SDO), DLC and bytes
                            cid = rnd.randrange(0x800)
                            if cid in DRIVER_IDS or cid == 0:  # keep NMT commands and the driver's ids valid
                                continue
                            n = rnd.randrange(9)
                        data = bytes(rnd.randrange(256) for _ in range(n))
                        fuzz.send(can.Message(arbitration_id=cid, data=data, is_extended_id=False))
                    try:
                        r.axes.tick([0.1, -0.1, 0.05, 0.0])
                    except DriveError as exc:  # typed: a fault or a lost drive, the axes stopped
                        errors.append(exc)
                    await asyncio.sleep(0.02)
                await asyncio.sleep(0.1)
                assert r.axes.malformed_frames > 0
                assert r.axes.malformed_frames <= wrong_length
                await r.axes.disable()
            finally:
                fuzz.shutdown()
            assert not r.sim.errors

    run(body(), timeout_s=40)
