"""One master per bus (issue 22): a second master starting beside an idle one is refused before it
sends anything, and an idle master that sees another one's traffic refuses to enable.

Before, the listen at start only caught a master that ticked (SYNC, NMT): a second daemon took
the bus while the first was idle and jogged a joint. Now an idle host beats from a thread, and
every frame only a master sends that this process did not send is counted from the moment the
bus is connected. In process (two drivers on one virtual bus, as two processes see each other)
and across processes (the 127.0.0.1 socketcand hub).
"""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can
import pytest

from drivers import od
from drivers.bus import BusSpec, open_bus
from drivers.cia402 import State
from drivers.epos2 import Epos2Axes
from drivers.errors import OtherMasterError
from drivers.status import EventKind
from tests.support.can_rig import NODE_IDS, SYNC_S, Sniffer, axes_config, rig, run

pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[2]
HOST_HEARTBEAT = od.HEARTBEAT_BASE + 0x7F  #: 0x77F: both hosts use the default host_node_id


@pytest.fixture
def spec(request: pytest.FixtureRequest) -> BusSpec:
    return BusSpec(interface="virtual", channel=f"vcan-masters-{request.node.name}")


async def _ticks(axes: Epos2Axes, n: int) -> None:
    due = time.monotonic()
    for _ in range(n):
        axes.tick([0.0] * 4)
        due += SYNC_S
        await asyncio.sleep(max(0.0, due - time.monotonic()))


def test_a_second_master_beside_an_idle_one_is_refused_and_sends_nothing(spec: BusSpec) -> None:
    """The first host idle (drives disabled, nobody ticking): the second's start listens 0.3 s,
    hears the first's heartbeat (0x77F, every 100 ms) and refuses naming it, having sent nothing
    (no NMT reset reached the drives: the first sees no other master, its drives stay as they
    are). With the first ticking, the refusal names its SYNC and RPDOs."""
    listening = axes_config(master_listen_s=0.3, producer_heartbeat_ms=100, drive_heartbeat_timeout_s=0.35)

    async def body() -> None:
        async with rig(spec, listening) as r:
            await r.axes.start()
            await r.axes.disable()
            sniffer = Sniffer()
            with open_bus(spec) as watch_bus:
                notifier = can.Notifier(watch_bus, [sniffer], timeout=0.05)
                second = Epos2Axes(listening, open_bus(spec), SYNC_S)
                try:
                    t0 = time.monotonic()
                    with pytest.raises(OtherMasterError) as info:
                        await second.start()
                    took = time.monotonic() - t0
                finally:
                    await second.close()
                    notifier.stop()
            err = info.value
            heard = {t.cob_id: t for t in err.traffic}
            assert set(heard) == {HOST_HEARTBEAT}, err.traffic
            assert heard[HOST_HEARTBEAT].count >= 2
            assert "0x77F heartbeat of node 127 (this host's node id) x" in str(err)
            assert "refusing to take the bus" in str(err)
            assert took < 1.0
            assert not [f for f in sniffer.frames if f[0] in (od.NMT_COB, od.SYNC_COB) or 0x600 < f[0] < 0x680]
            assert not r.axes.watch().faults  # nothing reached the first host's drives
            assert all(s.state is State.SWITCH_ON_DISABLED for s in await r.axes.read_statuses())

            await r.axes.enable()  # the first host ticking: SYNC, RPDOs, its heartbeat
            second = Epos2Axes(listening, open_bus(spec), SYNC_S)
            try:
                ticking = asyncio.create_task(_ticks(r.axes, 40))
                with pytest.raises(OtherMasterError) as info:
                    await second.start()
                await ticking
            finally:
                await second.close()
            heard = {t.cob_id: t for t in info.value.traffic}
            assert {od.SYNC_COB, HOST_HEARTBEAT, *(0x200 + n for n in NODE_IDS)} <= set(heard), info.value.traffic
            assert heard[od.SYNC_COB].count >= 10
            await r.axes.disable()

    run(body())


def test_an_idle_master_sees_a_second_ones_traffic_and_refuses_to_enable(spec: BusSpec) -> None:
    """The reverse: a second host that does not look (master_listen_s = 0) takes the bus while the
    first is idle. The first's watch() reports another master (NMT 0x000, its SDO requests) and
    its drives booting again; its enable is refused naming the COB-IDs, counts and times, and
    nothing moves. Once the second is gone for master_listen_s, the first enables (its drives
    configured again) and drives."""
    first_cfg = axes_config(master_listen_s=0.3, producer_heartbeat_ms=100, drive_heartbeat_timeout_s=0.35)
    blind = axes_config(master_listen_s=0.0, producer_heartbeat_ms=100, drive_heartbeat_timeout_s=0.35)

    async def body() -> None:
        async with rig(spec, first_cfg) as r:
            await r.axes.start()
            await r.axes.disable()
            r.axes.watch()
            second = Epos2Axes(blind, open_bus(spec), SYNC_S)
            try:
                await second.start()
                await second.disable()  # idle, beating
                events: list[Any] = []
                deadline = time.monotonic() + 1.0
                while time.monotonic() < deadline and not any(e.kind is EventKind.OTHER_MASTER for e in events):
                    events += r.axes.watch().events
                    await asyncio.sleep(SYNC_S)
                masters = [e for e in events if e.kind is EventKind.OTHER_MASTER]
                assert len(masters) == 1, events
                cobs = {t.cob_id for t in masters[0].traffic}
                assert od.NMT_COB in cobs
                assert {0x600 + n for n in NODE_IDS} & cobs  # its SDO configuration
                assert masters[0].is_fault
                assert "another CANopen master is on the bus: 0x000 NMT x" in masters[0].text
                await asyncio.sleep(0.2)
                events += r.axes.watch().events
                assert {e.axis for e in events if e.kind is EventKind.REBOOTED} == {0, 1, 2, 3}  # its NMT reset
                with pytest.raises(OtherMasterError, match=r"0x77F heartbeat of node 127.*refusing to enable") as info:
                    await r.axes.enable()
                assert HOST_HEARTBEAT in {t.cob_id for t in info.value.traffic}
                assert all(abs(r.sim.drive(n).demand_rpm) == 0 for n in NODE_IDS)
                assert all(r.sim.drive(n).state is State.SWITCH_ON_DISABLED for n in NODE_IDS)
            finally:
                await second.close()
            await asyncio.sleep(first_cfg.master_listen_s + 0.1)
            await r.axes.enable()  # the second is gone: configured again (they rebooted), enabled
            await _ticks(r.axes, 10)
            assert r.axes.states() == (State.OPERATION_ENABLED,) * 4
            await r.axes.disable()

    run(body())


def test_master_frames_are_told_from_a_drives_own() -> None:
    """What counts as another master: NMT, SYNC, TIME, RPDOs, SDO requests, a heartbeat with this
    host's id; not the drives' TPDOs, EMCYs, SDO answers or heartbeats."""
    from drivers.epos2.watch import master_frame_kind

    host = 0x7F
    assert master_frame_kind(0x000, host) == "NMT"
    assert master_frame_kind(0x080, host) == "SYNC"
    assert master_frame_kind(0x100, host) == "TIME"
    assert master_frame_kind(0x203, host) == "RPDO1 to node 3"
    assert master_frame_kind(0x57F, host) == "RPDO4 to node 127"
    assert master_frame_kind(0x602, host) == "SDO request to node 2"
    assert master_frame_kind(0x77F, host) == "heartbeat of node 127 (this host's node id)"
    for drive_frame in (0x081, 0x181, 0x281, 0x381, 0x481, 0x581, 0x701, 0x77E, 0x200, 0x600):
        assert master_frame_kind(drive_frame, host) is None, hex(drive_frame)


# -- across processes: the 127.0.0.1 socketcand hub ------------------------------------------
def _spawn(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", *args], cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )


def _stop(proc: subprocess.Popen[str]) -> None:
    if proc.stdin:
        proc.stdin.close()
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(5)
    if proc.stdout:
        proc.stdout.close()


@pytest.fixture
def hub_and_drives() -> Iterator[int]:
    """A socketcand hub and four simulated EPOS2 drives, each in its own process; yields the port."""
    hub = _spawn("sim.devices.socketcand_hub", "--port", "0")
    assert hub.stdout is not None
    port = int(hub.stdout.readline().split()[2])
    nodes = [str(n) for n in NODE_IDS]
    drives = _spawn(
        "sim.devices.epos2", "--interface", "socketcand", "--port", str(port), "--gear", "100", "--nodes", *nodes
    )
    try:
        assert drives.stdout is not None
        assert drives.stdout.readline().strip() == "ready"
        yield port
    finally:
        _stop(drives)
        hub.terminate()
        _stop(hub)


def _line(proc: subprocess.Popen[str]) -> dict[str, Any]:
    assert proc.stdout is not None
    line = proc.stdout.readline()
    assert line, "the idle master ended"
    out: dict[str, Any] = json.loads(line)
    return out


def test_across_processes_the_second_master_is_refused_and_the_idle_first_refuses_to_enable(
    hub_and_drives: int,
) -> None:
    """Process 1 holds the bus idle; this process starting as a second master is refused (0x77F
    from process 1, nothing sent). Then a second master that does not look takes the bus anyway:
    process 1 reports another master (NMT 0x000) and refuses to enable."""
    port = hub_and_drives
    first = _spawn("tests.support.idle_master", "--port", str(port), "--listen", "0.3")
    try:
        assert _line(first) == {"state": "idle"}
        spec = BusSpec(interface="socketcand", channel="can0", port=port)

        async def second_refused() -> None:
            second = Epos2Axes(
                axes_config(interface="socketcand", channel="can0", port=port, master_listen_s=0.3),
                open_bus(spec),
                SYNC_S,
            )
            try:
                with pytest.raises(OtherMasterError, match=r"0x77F heartbeat of node 127") as info:
                    await second.start()
                assert info.value.traffic[0].count >= 2
            finally:
                await second.close()

        run(second_refused(), timeout_s=20)

        async def second_blind() -> None:
            blind = Epos2Axes(
                axes_config(interface="socketcand", channel="can0", port=port, master_listen_s=0.0),
                open_bus(spec),
                SYNC_S,
            )
            try:
                await blind.start()
                await blind.disable()
                lines = [_line(first)]  # the first's watch: its drives rebooting (the NMT reset), another master
                while lines[-1]["event"] != "other-master":
                    assert lines[-1]["event"] in ("rebooted", "heartbeat-lost", "heartbeat-restored"), lines
                    lines.append(_line(first))
                assert od.NMT_COB in lines[-1]["cob_ids"]
                assert first.stdin is not None
                first.stdin.write("enable\n")
                first.stdin.flush()
                while "enable" not in (reply := _line(first)):
                    assert reply.get("event") in ("rebooted", "heartbeat-lost", "heartbeat-restored", "emcy"), reply
                assert reply["enable"] == "refused", reply
                assert "another CANopen master" in reply["error"]
                assert HOST_HEARTBEAT in reply["cob_ids"]
            finally:
                await blind.close()

        run(second_blind(), timeout_s=20)
    finally:
        _stop(first)
    assert first.returncode == 0
