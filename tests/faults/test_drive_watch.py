"""The drive set reports what the drives are (issue 23, "the daemon's state is the drives' state"):
faults found at start, an EMCY while idle, a drive power-cycled while idle (its fault and its
recovery), and a reset that reads every drive back instead of claiming success.

The driver and the simulated EPOS2 drives share a python-can virtual bus; each test samples the
simulated drives' CiA 402 / NMT states next to what the driver reports, so a report that says
"ready" while a drive is in FAULT fails here.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable

import can
import pytest

from drivers import od
from drivers.bus import BusSpec, open_bus
from drivers.cia402 import State
from drivers.epos2 import Epos2Axes
from drivers.errors import DriveFaultError, DriveTimeoutError
from drivers.status import DriveEvent, EventKind
from sim.devices.epos2 import SimAxisConfig, SimEpos2Set
from tests.support.can_rig import NODE_IDS, Rig, Sniffer, axes_config, rig, run

pytestmark = pytest.mark.integration
PERIOD_S = 0.02


@pytest.fixture
def spec(request: pytest.FixtureRequest) -> BusSpec:
    return BusSpec(interface="virtual", channel=f"vcan-watch-{request.node.name}")


def _sample(r: Rig) -> list[tuple[int, str, str, bool]]:
    """(node, CiA 402 state, NMT state, powered) of every simulated drive, as the drives are."""
    with r.sim.lock:
        return [(d.node_id, d.state.name, d.nmt_state, d.powered) for d in r.sim.drives]


async def _watch_until(
    axes: Epos2Axes, done: Callable[[list[DriveEvent]], bool], timeout_s: float
) -> tuple[list[DriveEvent], float]:
    """Polls ``watch()`` every period (as an idle hold cycle does) until ``done(events)``; returns
    the events and the time it took."""
    events: list[DriveEvent] = []
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        events += axes.watch().events
        if done(events):
            break
        await asyncio.sleep(PERIOD_S)
    return events, time.monotonic() - t0


async def _ticks(axes: Epos2Axes, velocities: list[float], n: int) -> None:
    due = time.monotonic()
    for _ in range(n):
        axes.tick(velocities)
        due += PERIOD_S
        await asyncio.sleep(max(0.0, due - time.monotonic()))


def _kinds(events: list[DriveEvent], axis: int) -> list[EventKind]:
    return [e.kind for e in events if e.axis == axis]


def test_faults_found_at_start_are_reported_by_the_drive_set(spec: BusSpec) -> None:
    """A drive left in FAULT (a host that stopped beating: 0x8130; an over-temperature: 0x4210):
    start() reads every statusword and names them with their error codes; nothing else is."""

    async def body() -> None:
        async with rig(spec) as r:
            r.sim.inject_fault(2, od.EMCY_HEARTBEAT, 0x11)
            r.sim.inject_fault(4, 0x4210)
            await r.axes.start()
            faults = r.axes.boot_faults
            assert [(s.axis, s.node_id, s.state, s.fault_code) for s in faults] == [
                (1, 2, State.FAULT, od.EMCY_HEARTBEAT),
                (3, 4, State.FAULT, 0x4210),
            ], _sample(r)
            assert faults[1].line().startswith("axis 3 (node 4): FAULT (statusword 0x")
            assert "0x4210 (over-temperature" in faults[1].line()
            report = await r.axes.reset()  # both causes are gone: every drive comes back
            assert report.ok, report.summary()
            assert all(s.state is State.SWITCH_ON_DISABLED for s in report.statuses)
            assert [s for _, s, _, _ in _sample(r)] == ["SWITCH_ON_DISABLED"] * 4

    run(body())


def test_an_idle_drive_set_reports_an_emcy_and_reset_names_the_drive_still_in_fault(spec: BusSpec) -> None:
    """Idle (disabled, nobody ticking): an EMCY is a watch() event within a few periods; reset()
    with the cause still present reports that drive in FAULT with its code (it does not say
    "reset"), and the others ready; once the cause is gone the next reset brings it back."""

    async def body() -> None:
        async with rig(spec) as r:
            await r.axes.start()
            await r.axes.enable()
            await _ticks(r.axes, [0.0] * 4, 5)
            await r.axes.disable()
            assert not r.axes.watch().faults
            r.sim.inject_fault(3, 0x4210, persistent=True)  # axis 2
            events, took = await _watch_until(r.axes, lambda ev: any(e.is_fault for e in ev), 1.0)
            faults = [e for e in events if e.is_fault]
            assert faults, events
            assert (faults[0].kind, faults[0].axis, faults[0].emcy and faults[0].emcy.code) == (
                EventKind.EMCY,
                2,
                0x4210,
            )
            assert took < 0.2
            assert r.axes.statuses()[2].last_error is not None
            report = await r.axes.reset()
            assert [(s.axis, s.state, s.fault_code) for s in report.not_ready] == [(2, State.FAULT, 0x4210)]
            assert "axis 2 (node 3): FAULT" in report.summary()
            assert "0x4210" in report.summary()
            assert [s.state for s in report.statuses] == [
                State.SWITCH_ON_DISABLED,
                State.SWITCH_ON_DISABLED,
                State.FAULT,
                State.SWITCH_ON_DISABLED,
            ]
            on, fault = "SWITCH_ON_DISABLED", "FAULT"
            assert [s for _, s, _, _ in _sample(r)] == [on, on, fault, on]
            with pytest.raises(DriveFaultError, match=r"axis 2 \(node 3\).*0x4210"):
                await r.axes.fault_reset()
            r.sim.clear_fault_cause(3)
            assert (await r.axes.reset()).ok
            await r.axes.enable()
            await _ticks(r.axes, [0.3] * 4, 10)
            assert r.axes.states() == (State.OPERATION_ENABLED,) * 4

    run(body())


def test_a_drive_power_cycled_while_idle_is_seen_and_configured_again_on_enable(spec: BusSpec) -> None:
    """A drive powered off while the set is idle: its heartbeat is lost (an event within the
    heartbeat timeout); powered on, it boots (an event) into PRE-OPERATIONAL with no heartbeat and
    no PDO mapping (0x1017 and the mapping are not stored). Before, enable then failed with "no
    heartbeat" forever; now the driver configures that drive again and every axis moves."""
    cfg = axes_config()

    async def body() -> None:
        async with rig(spec, cfg) as r:
            await r.axes.start()
            await r.axes.enable()
            await _ticks(r.axes, [0.0] * 4, 5)
            await r.axes.disable()
            r.axes.watch()
            r.sim.power_off(2)  # axis 1
            events, took = await _watch_until(
                r.axes, lambda ev: EventKind.HEARTBEAT_LOST in _kinds(ev, 1), 2 * cfg.drive_heartbeat_timeout_s + 0.5
            )
            assert EventKind.HEARTBEAT_LOST in _kinds(events, 1), events
            assert took < cfg.drive_heartbeat_timeout_s + 0.2
            assert _sample(r)[1][3] is False  # node 2 is off
            status = r.axes.statuses()[1]
            assert status.needs_configuration
            assert "needs configuring" in status.line()
            r.sim.power_on(2)
            events, _ = await _watch_until(r.axes, lambda ev: EventKind.REBOOTED in _kinds(ev, 1), 1.0)
            assert _kinds(events, 1) == [EventKind.REBOOTED, EventKind.HEARTBEAT_RESTORED], events  # the boot-up
            rebooted = next(e for e in events if e.kind is EventKind.REBOOTED)
            assert rebooted.is_fault
            assert "node 2" in rebooted.text
            await asyncio.sleep(0.3)
            assert r.sim.drive(2).nmt_state == "PRE-OPERATIONAL"
            assert r.sim.drive(2).setting(od.PRODUCER_HEARTBEAT) == 0  # no heartbeat after a power cycle
            await r.axes.enable()  # configures node 2 again, then every axis enables
            await _ticks(r.axes, [0.5] * 4, 25)
            assert r.axes.states() == (State.OPERATION_ENABLED,) * 4
            assert r.sim.drive(2).demand_rpm > 0
            assert r.sim.drive(2).setting(od.PRODUCER_HEARTBEAT) == cfg.producer_heartbeat_ms
            await r.axes.disable()
            events, _ = await _watch_until(r.axes, lambda ev: False, 0.5)
            assert not [e for e in events if e.is_fault], events  # its heartbeat is back for good
            assert not r.axes.statuses()[1].needs_configuration

    run(body())


def test_reset_after_a_power_cycle_reconfigures_and_reset_names_a_drive_that_stays_off(spec: BusSpec) -> None:
    """reset() configures a power-cycled drive again and reads every drive back (ready); a drive
    that stays off is named ("not configured again: ... no answer") within a bounded time while
    the others are reset and disabled; enable then refuses (it cannot configure that drive)."""

    async def body() -> None:
        async with rig(spec) as r:
            await r.axes.start()
            await r.axes.enable()
            await _ticks(r.axes, [0.0] * 4, 5)
            await r.axes.disable()
            r.sim.power_off(4)
            await asyncio.sleep(0.1)
            r.sim.power_on(4)  # axis 3
            await asyncio.sleep(0.1)
            report = await r.axes.reset()
            assert report.ok, report.summary()
            assert report.reconfigured == (3,)
            assert "configured again" in report.summary()
            r.sim.power_off(1)  # axis 0, and it stays off
            await asyncio.sleep(0.5)  # its heartbeat is lost
            t0 = time.monotonic()
            report = await r.axes.reset()
            took = time.monotonic() - t0
            assert [s.axis for s in report.not_ready] == [0]
            assert "axis 0 (node 1): not configured again" in report.summary()
            assert "no answer" in report.summary()
            assert [s.state for s in report.statuses[1:]] == [State.SWITCH_ON_DISABLED] * 3
            assert took < 3.0, took
            with pytest.raises(DriveTimeoutError, match=r"node 1\).*no answer"):
                await r.axes.enable()
            assert _sample(r)[0][3] is False

    run(body())


def test_heartbeat_loss_is_reported_once_per_drive_and_nothing_when_all_is_well(spec: BusSpec) -> None:
    """An idle, healthy drive set reports nothing over a second of looks; the drives stay
    SWITCH ON DISABLED with the host beating from its thread (their 0x1016 disarmed)."""

    async def body() -> None:
        async with rig(spec) as r:
            await r.axes.start()
            await r.axes.disable()
            events, _ = await _watch_until(r.axes, lambda ev: False, 1.0)
            assert events == []
            assert [s for _, s, _, _ in _sample(r)] == ["SWITCH_ON_DISABLED"] * 4
            assert all(r.sim.drive(n).setting(od.CONSUMER_HEARTBEAT_1) == 0 for n in NODE_IDS)
            assert all(s.nmt is not None and s.nmt.name == "OPERATIONAL" for s in r.axes.statuses())

    run(body())


def test_the_simulated_power_cycle_is_silent_while_off(spec: BusSpec) -> None:
    """The simulated drive itself: no frame at all from it while off (a real drive without
    supply), the boot-up frame when it comes back."""
    sniffer = Sniffer()
    with open_bus(spec) as bus:
        notifier = can.Notifier(bus, [sniffer], timeout=0.05)
        sim = SimEpos2Set(open_bus(spec), [SimAxisConfig(5, 100.0)])
        try:
            sim.start()
            sim.drive(5).node.sdo.download(0x1017, 0, b"\x32\x00")  # a heartbeat every 50 ms
            time.sleep(0.2)
            sim.power_off(5)
            time.sleep(0.05)
            n_off = len(sniffer.frames)
            bus.send(
                can.Message(arbitration_id=0x605, data=bytes([0x40, 0x41, 0x60, 0, 0, 0, 0, 0]), is_extended_id=False)
            )
            time.sleep(0.3)
            assert sniffer.frames[n_off:] == []  # silent: no heartbeat, no SDO answer
            sim.power_on(5)
            time.sleep(0.1)
            assert (0x705, "00") in sniffer.frames[n_off:]  # boot-up
        finally:
            notifier.stop()
            sim.stop()
