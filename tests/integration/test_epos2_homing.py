"""Sign, zero offset and homing end to end: the driver over a bus to simulated EPOS2 drives that
stay in motor coordinates (their reports are raw quadcounts and motor rpm; the driver maps)."""

from __future__ import annotations

import asyncio
import math
import time

import numpy as np
import pytest

from drivers import od
from drivers.bus import BusSpec
from drivers.cia402 import State
from drivers.epos2 import AxisConfig, Epos2Axes, Epos2Config, HomingConfig
from drivers.errors import DriveCommandError, DriveConfigError, HomingError, HomingTimeoutError
from sim.devices.epos2 import HomeReference, SimAxisConfig
from tests.support.can_rig import rig, run

GEAR = 10.0
QPR = 2000.0  # 500 lines


def config(*axes: AxisConfig) -> Epos2Config:
    return Epos2Config(
        axes=axes,
        consumer_heartbeat_ms=200,
        producer_heartbeat_ms=50,
        drive_heartbeat_timeout_s=0.3,
        master_listen_s=0.0,
    )


async def ticks(axes: Epos2Axes, velocities: list[float], n: int) -> None:
    due = time.monotonic()
    for _ in range(n):
        axes.tick(velocities)
        due += 0.02
        await asyncio.sleep(max(0.0, due - time.monotonic()))


def test_sign_and_offset_map_motor_to_joint_both_ways(spec: BusSpec) -> None:
    """Axis 1 inverted with an offset, axis 2 plain: the same joint command turns the motors
    opposite ways, and both joints read (and move) as commanded."""
    cfg = config(
        AxisConfig(node_id=1, gear_ratio=GEAR, sign=-1, zero_offset_rad=0.5), AxisConfig(node_id=2, gear_ratio=GEAR)
    )

    async def body() -> None:
        async with rig(spec, cfg) as r:
            await r.axes.start()
            await r.axes.enable()
            fb = r.axes.tick([0.0, 0.0])
            await ticks(r.axes, [0.0, 0.0], 3)
            fb = r.axes.tick([0.0, 0.0])
            assert fb.q_rad.tolist() == pytest.approx([0.5, 0.0], abs=1e-3)  # encoder zero = zero_offset
            await ticks(r.axes, [0.4, 0.4], 40)
            fb = r.axes.tick([0.4, 0.4])
            d1, d2 = r.sim.drive(1), r.sim.drive(2)
            assert d1.demand_rpm < 0 < d2.demand_rpm  # motor 1 turns backwards
            assert abs(d1.demand_rpm) == pytest.approx(d2.demand_rpm)
            assert fb.qd_rad_s.tolist() == pytest.approx([0.4, 0.4], rel=0.05)
            moved = fb.q_rad - np.array([0.5, 0.0])
            assert moved[0] == pytest.approx(moved[1], abs=0.01)
            assert moved[0] > 0.2
            assert d1.position_qc == pytest.approx(-moved[0] * GEAR / (2 * math.pi) * QPR, rel=0.05)
            await r.axes.disable()

    run(body())


def test_home_switch_then_back_to_profile_velocity(spec: BusSpec) -> None:
    """Method 23 on axis 1 (switch at raw 3000 qc, home offset 100): 0x6064 reads about -100 at the
    edge, the joint angle follows sign and offset; axis 2 stood still; PVM works afterwards."""
    h = HomingConfig(
        method=23, speed_switch_rpm=600, speed_zero_rpm=60, acceleration_rpm_s=5000, home_offset_qc=100, timeout_s=10
    )
    cfg = config(
        AxisConfig(node_id=1, gear_ratio=GEAR, sign=-1, zero_offset_rad=0.5, homing=h),
        AxisConfig(node_id=2, gear_ratio=GEAR),
    )
    drives = [SimAxisConfig(1, GEAR, home=HomeReference(switch_qc=3000.0)), SimAxisConfig(2, GEAR)]

    async def body() -> None:
        async with rig(spec, cfg, drives) as r:
            await r.axes.start()
            with pytest.raises(DriveCommandError, match="enable"):
                await r.axes.home()
            await r.axes.enable()
            with pytest.raises(DriveConfigError, match=r"axis 1 \(node 2\): no homing configured"):
                await r.axes.home([1])
            (res,) = await r.axes.home()
            d1 = r.sim.drive(1)
            assert d1.raw_qc == pytest.approx(3000.0, abs=60.0)  # stopped just past the edge
            assert res.position_qc == round(d1.position_qc)
            assert res.position_qc == pytest.approx(-100.0, abs=60.0)
            assert res.q_rad == pytest.approx(0.5 + 100 / QPR / GEAR * 2 * math.pi, abs=0.02)
            assert r.sim.drive(2).raw_qc == pytest.approx(0.0, abs=1.0)
            assert await r.axes.read_object(0, od.MODES_OF_OPERATION_DISPLAY) == od.MODE_PROFILE_VELOCITY
            assert r.axes.states() == (State.OPERATION_ENABLED,) * 2
            await ticks(r.axes, [0.3, 0.0], 20)
            assert r.axes.tick([0.3, 0.0]).qd_rad_s[0] == pytest.approx(0.3, rel=0.1)
            await r.axes.disable()

    run(body())


def test_homing_error_and_timeout_halt_and_restore_profile_velocity(spec: BusSpec) -> None:
    """A search that runs into the simulated end stop is a HomingError (bit 13); no switch at all,
    a HomingTimeoutError after the axis's timeout; both leave the axis halted, in PVM."""
    fail = HomingConfig(method=23, speed_switch_rpm=600, speed_zero_rpm=60, acceleration_rpm_s=5000, timeout_s=10)
    slow = HomingConfig(method=27, speed_switch_rpm=300, speed_zero_rpm=30, acceleration_rpm_s=5000, timeout_s=0.5)
    cfg = config(
        AxisConfig(node_id=1, gear_ratio=GEAR, homing=fail), AxisConfig(node_id=2, gear_ratio=GEAR, homing=slow)
    )
    drives = [
        SimAxisConfig(1, GEAR, home=HomeReference(switch_qc=-5000.0, travel_limit_qc=1000.0)),
        SimAxisConfig(2, GEAR),
    ]

    async def body() -> None:
        async with rig(spec, cfg, drives) as r:
            await r.axes.start()
            await r.axes.enable()
            with pytest.raises(DriveCommandError, match="no axis 5"):
                await r.axes.home([5])
            with pytest.raises(HomingError, match=r"axis 0 \(node 1\): homing \(method 23\) failed.*bit 13"):
                await r.axes.home([0])
            with pytest.raises(HomingTimeoutError, match=r"axis 1 \(node 2\).*within 0.5 s"):
                await r.axes.home([1])
            for k in (0, 1):
                assert await r.axes.read_object(k, od.MODES_OF_OPERATION_DISPLAY) == od.MODE_PROFILE_VELOCITY
            assert abs(r.sim.drive(2).demand_rpm) < 1.0  # halted
            assert r.axes.states() == (State.OPERATION_ENABLED,) * 2
            await r.axes.disable()

    run(body())
