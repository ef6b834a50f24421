"""What a drive does when the host goes silent is what 0x6007 (abort connection option code) and
0x605E (fault reaction option code) say, and the driver writes them: in-process, virtual bus.

The simulated EPOS2 leaves the factory with 0x6007 = 0 (no action). With the driver's start-up
(0x6007 := 1, 0x605E := 2) a silent host makes every drive send EMCY 0x8130, ramp down with the
quick-stop deceleration 0x6085 and end in FAULT. The same run with 0x6007 forced back to
"no action" after the start-up leaves the motors turning at the last commanded speed, and with
"quick stop" (3) it stops them without a FAULT: the configuration, not the simulator, decides.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable

import pytest

from drivers import od
from drivers.bus import BusSpec
from drivers.cia402 import State
from tests.support.can_rig import axes_config, rig, run

pytestmark = pytest.mark.integration
NODES = (1, 2)
PERIOD_S = 0.02
CONSUMER_S = 0.2  # consumer_heartbeat_ms of axes_config()
QS_DEC, DEC = 8000, 30000  # 0x6085 and 0x6084 [rpm/s]: different, so the ramp used shows


def _wait(pred: Callable[[], bool], timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while not pred() and time.monotonic() < deadline:
        time.sleep(0.002)
    return pred()


@pytest.mark.parametrize(
    ("forced", "after"),
    [
        (None, State.FAULT),  # as the driver configured it
        (0, State.OPERATION_ENABLED),  # "no action": keeps running
        (3, State.QUICK_STOP_ACTIVE),  # "quick stop": stops, no FAULT
    ],
    ids=["driver-configured", "forced-no-action", "forced-quick-stop"],
)
def test_host_silence_does_what_0x6007_says(request: pytest.FixtureRequest, forced: int | None, after: State) -> None:
    spec = BusSpec(interface="virtual", channel=f"vcan-hb-reaction-{request.node.callspec.id}")
    cfg = axes_config(
        axes=tuple(
            a
            for a in axes_config(axis_quick_stop_deceleration_rpm_s=QS_DEC, axis_deceleration_rpm_s=DEC).axes
            if a.node_id in NODES
        )
    )

    async def body() -> None:
        async with rig(spec, cfg) as r:
            drives = [r.sim.drive(n) for n in NODES]
            assert [d.setting(od.ABORT_CONNECTION_OPTION) for d in drives] == [0, 0]  # factory: no action
            await r.axes.start()
            for d in drives:  # written and read back by the driver's start-up
                assert d.setting(od.ABORT_CONNECTION_OPTION) == od.ABORT_CONNECTION_FAULT
                assert d.setting(od.FAULT_REACTION_OPTION) == od.FAULT_REACTION_QUICK_STOP_RAMP
                if forced is not None:
                    d.store_setting(od.ABORT_CONNECTION_OPTION, forced)
            await r.axes.enable()
            due = time.monotonic()
            for _ in range(30):  # 0.6 s at 50 Hz: 2 rad/s × gear 100 = 1910 rpm, reached
                r.axes.tick([2.0, -2.0])
                due += PERIOD_S
                await asyncio.sleep(max(0.0, due - time.monotonic()))
            moving = [d.demand_rpm for d in drives]
            assert min(abs(v) for v in moving) > 1800, moving
            t_silent = time.monotonic()
            # the host goes silent: quick-stop ramp 1910 rpm / 8000 rpm/s = 0.24 s after the timeout
            await asyncio.sleep(CONSUMER_S + 0.24 + 0.25)
            for d, v in zip(drives, moving, strict=True):
                assert [c for _, c in d.emcy_log] == [od.EMCY_HEARTBEAT]  # reported in every case
                assert d.emcy_log[0][0] - t_silent <= CONSUMER_S + PERIOD_S + 0.05
                assert d.state is after, (forced, d.state)
                if after is State.OPERATION_ENABLED:
                    assert d.demand_rpm == v  # still the last commanded speed: nothing stopped it
                else:
                    assert d.demand_rpm == 0.0
            if forced is None:
                assert [d.error_history[0] for d in drives] == [od.EMCY_HEARTBEAT] * 2  # 0x1003:01

    run(body())


def test_the_fault_reaction_ramps_with_the_quick_stop_deceleration(request: pytest.FixtureRequest) -> None:
    """0x605E = 2 (the driver's): from 1910 rpm at 8000 rpm/s the drive needs ~0.24 s to reach 0
    and FAULT; with the profile deceleration (30000 rpm/s, 0x605E = 1) it would take ~0.06 s."""
    spec = BusSpec(interface="virtual", channel=f"vcan-hb-ramp-{request.node.name}")
    cfg = axes_config(
        axes=tuple(
            a
            for a in axes_config(axis_quick_stop_deceleration_rpm_s=QS_DEC, axis_deceleration_rpm_s=DEC).axes
            if a.node_id == 1
        )
    )

    async def body() -> None:
        async with rig(spec, cfg) as r:
            await r.axes.start()
            await r.axes.enable()
            due = time.monotonic()
            for _ in range(30):
                r.axes.tick([2.0])
                due += PERIOD_S
                await asyncio.sleep(max(0.0, due - time.monotonic()))
            d = r.sim.drive(1)
            # the host is silent from here on (nothing to tick): wait on the simulated drive
            assert _wait(lambda: bool(d.emcy_log), CONSUMER_S + 0.5)
            t_emcy = d.emcy_log[0][0]
            assert _wait(lambda: d.state is State.FAULT, 1.0)
            ramp_s = time.monotonic() - t_emcy
            assert 0.18 < ramp_s < 0.6, ramp_s  # 0x605E = 1 (0x6084) would take 0.06 s

    run(body())
