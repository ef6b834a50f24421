"""Driver against simulated EPOS2 drives on a shared bus (virtual, and vcan0 where available)."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Sequence

import can
import numpy as np
import numpy.typing as npt
import pytest

from drivers import od
from drivers.bus import BusSpec, open_bus
from drivers.cia402 import State
from drivers.epos2 import Epos2Axes
from drivers.errors import DriveFaultError, SdoAbortError
from tests.support.can_rig import GEAR, NODE_IDS, Sniffer, axes_config, rig, run

pytestmark = pytest.mark.integration
PERIOD = 0.02
STARTUP_TRANSCRIPT = [  # NMT reset comm, SDO configuration of node 1 (request, response), NMT start
    # (against the strict simulated EPOS2, which refuses what a real one refuses)
    (0x000, "8201"),
    (0x601, "2f60600003000000"),
    (0x581, "6060600000000000"),
    (0x601, "4061600000000000"),
    (0x581, "4f61600003000000"),
    # identity 0x1018:01..03: maxon, EPOS2 70/10 (0x64200000), revision (logged)
    (0x601, "4018100100000000"),
    (0x581, "43181001fb000000"),
    (0x601, "4018100200000000"),
    (0x581, "4318100200002064"),
    (0x601, "4018100300000000"),
    (0x581, "4318100300002621"),
    # units: 0x2210:01 500 pulses, :02 type 1, :04 polarity 0; 0x608B..0x608E: 0, 0xA4, 0, 0xA4
    (0x601, "4010220100000000"),
    (0x581, "43102201f4010000"),
    (0x601, "4010220200000000"),
    (0x581, "4b10220201000000"),
    (0x601, "4010220400000000"),
    (0x581, "4b10220400000000"),
    (0x601, "408b600000000000"),
    (0x581, "4f8b600000000000"),
    (0x601, "408c600000000000"),
    (0x581, "4f8c6000a4000000"),
    (0x601, "408d600000000000"),
    (0x581, "4f8d600000000000"),
    (0x601, "408e600000000000"),
    (0x581, "4f8e6000a4000000"),
    (0x601, "237f6000401f0000"),
    (0x581, "607f600000000000"),
    (0x601, "2383600010270000"),
    (0x581, "6083600000000000"),
    (0x601, "2384600010270000"),
    (0x581, "6084600000000000"),
    (0x601, "2385600010270000"),
    (0x581, "6085600000000000"),
    (0x601, "2b86600000000000"),
    (0x581, "6086600000000000"),
    (0x601, "23ff600000000000"),
    (0x581, "60ff600000000000"),
    (0x601, "2300140101020080"),
    (0x581, "6000140100000000"),
    (0x601, "2301140101030080"),
    (0x581, "6001140100000000"),
    (0x601, "2302140101040080"),
    (0x581, "6002140100000000"),
    (0x601, "2303140101050080"),
    (0x581, "6003140100000000"),
    (0x601, "2300180181010080"),
    (0x581, "6000180100000000"),
    (0x601, "2301180181020080"),
    (0x581, "6001180100000000"),
    (0x601, "2302180181030080"),
    (0x581, "6002180100000000"),
    (0x601, "2303180181040080"),
    (0x581, "6003180100000000"),
    (0x601, "2f00160000000000"),
    (0x581, "6000160000000000"),
    (0x601, "2300160110004060"),
    (0x581, "6000160100000000"),
    (0x601, "230016022000ff60"),
    (0x581, "6000160200000000"),
    (0x601, "2f00160002000000"),
    (0x581, "6000160000000000"),
    (0x601, "2f001402ff000000"),
    (0x581, "6000140200000000"),
    (0x601, "2300140101020000"),
    (0x581, "6000140100000000"),
    (0x601, "2f001a0000000000"),
    (0x581, "60001a0000000000"),
    (0x601, "23001a0110004160"),
    (0x581, "60001a0100000000"),
    (0x601, "23001a0220002820"),
    (0x581, "60001a0200000000"),
    (0x601, "2f001a0002000000"),
    (0x581, "60001a0000000000"),
    (0x601, "2f00180201000000"),
    (0x581, "6000180200000000"),
    (0x601, "2300180181010040"),
    (0x581, "6000180100000000"),
    (0x601, "2f011a0000000000"),
    (0x581, "60011a0000000000"),
    (0x601, "23011a0120006460"),
    (0x581, "60011a0100000000"),
    (0x601, "23011a0210002720"),
    (0x581, "60011a0200000000"),
    (0x601, "2f011a0002000000"),
    (0x581, "60011a0000000000"),
    (0x601, "2f01180201000000"),
    (0x581, "6001180200000000"),
    (0x601, "2301180181020040"),
    (0x581, "6001180100000000"),
    # the reaction to a silent host, written and read back: 0x6007 = 1 (fault), 0x605E = 2 (0x6085 ramp)
    (0x601, "2b07600001000000"),
    (0x581, "6007600000000000"),
    (0x601, "4007600000000000"),
    (0x581, "4b07600001000000"),
    (0x601, "2b5e600002000000"),
    (0x581, "605e600000000000"),
    (0x601, "405e600000000000"),
    (0x581, "4b5e600002000000"),
    (0x601, "2316100164007f00"),
    (0x581, "6016100100000000"),
    (0x601, "2b17100064000000"),
    (0x581, "6017100000000000"),
    (0x601, "4041600000000000"),  # read 0x6041: is the drive in FAULT at start (Epos2Axes.boot_faults)?
    (0x581, "4b41600040050000"),  # 0x0540: SWITCH ON DISABLED
    (0x000, "0101"),
]


async def ticks(axes: Epos2Axes, velocities: Sequence[float] | npt.NDArray[np.float64], n: int) -> None:
    """``n`` control ticks at 50 Hz on absolute due times."""
    due = time.monotonic()
    for _ in range(n):
        axes.tick(velocities)
        due += PERIOD
        await asyncio.sleep(max(0.0, due - time.monotonic()))


def test_enable_command_4_axes_at_50hz_and_disable(spec: BusSpec) -> None:
    qd_cmd = np.array([1.0, 0.5, -0.5, 0.0])  # rad/s at the joint

    async def body() -> None:
        async with rig(spec) as r:
            await r.axes.start()
            await r.axes.enable()
            assert r.axes.states() == (State.OPERATION_ENABLED,) * 4
            q0 = r.axes.feedback.q_rad.copy()
            await ticks(r.axes, qd_cmd, 50)  # 1 s
            fb = r.axes.feedback
            # 5 Hz averaged velocity, gear 100, ramps 10000 rpm/s: settled after 1 s.
            np.testing.assert_allclose(fb.qd_rad_s, qd_cmd, atol=0.02)
            dq = fb.q_rad - q0
            assert dq[0] > 0.7
            assert dq[1] > 0.35
            assert dq[2] < -0.35
            assert abs(dq[3]) < 1e-6
            assert fb.current_a[0] > 0
            assert fb.current_a[2] < 0
            assert fb.energy_a_rad > 0
            assert all(int(sw) & 0x6F == 0x27 and int(sw) & 0x0200 for sw in fb.statusword)
            for n in NODE_IDS:
                d = r.sim.drive(n)
                assert d.mode == od.MODE_PROFILE_VELOCITY
                assert d.nmt_state == "OPERATIONAL"
            assert round(r.sim.drive(1).target_rpm) == round(1.0 * GEAR * 60 / (2 * np.pi))
            await r.axes.disable()
            assert r.axes.states() == (State.SWITCH_ON_DISABLED,) * 4
            for n in NODE_IDS:
                d = r.sim.drive(n)
                assert d.state is State.SWITCH_ON_DISABLED
                assert d.demand_rpm == 0.0
                assert not d.emcy_log
            assert r.axes.malformed_frames == 0
            # Consumer heartbeat disarmed by disable(): silence no longer faults the drives.
            await asyncio.sleep(0.25)
            assert all(r.sim.drive(n).state is State.SWITCH_ON_DISABLED for n in NODE_IDS)

    run(body())


def test_silent_host_quick_stops_and_faults_every_drive(spec: BusSpec) -> None:
    consumer_s = 0.200  # 100 ms gets tripped by VM scheduling stalls of the tick loop

    async def body() -> None:
        async with rig(spec) as r:
            await r.axes.start()
            await r.axes.enable()
            await ticks(r.axes, [2.0, 2.0, -2.0, 1.0], 25)
            moving = [abs(r.sim.drive(n).demand_rpm) for n in NODE_IDS]
            assert min(moving) > 500
            t_silent = time.monotonic()
            await asyncio.sleep(consumer_s + PERIOD + 0.3)  # controller "stalls"
            for n in NODE_IDS:
                d = r.sim.drive(n)
                assert [c for _, c in d.emcy_log] == [od.EMCY_HEARTBEAT]
                assert d.heartbeat_fault_latency_s is not None
                # Detected within the consumer time plus one period.
                assert d.heartbeat_fault_latency_s <= consumer_s + PERIOD
                t_emcy = d.emcy_log[0][0]
                assert t_emcy - t_silent <= consumer_s + PERIOD
                assert d.state is State.FAULT
                assert d.demand_rpm == 0.0
            await r.axes.fault_reset()
            await r.axes.enable()
            assert r.axes.states() == (State.OPERATION_ENABLED,) * 4
            await ticks(r.axes, [0.5] * 4, 20)
            assert r.sim.drive(1).demand_rpm > 0
            assert r.axes.faulted_axes == ()

    run(body())


def test_emcy_on_one_axis_raises_typed_fault_and_stops_the_others(spec: BusSpec) -> None:
    async def body() -> None:
        async with rig(spec) as r:
            await r.axes.start()
            await r.axes.enable()
            await ticks(r.axes, [1.0] * 4, 20)
            r.sim.inject_fault(2, 0x2310)  # over-current on node 2 = axis 1
            with pytest.raises(DriveFaultError) as info:
                await ticks(r.axes, [1.0] * 4, 10)
            err = info.value
            assert (err.axis, err.node_id, err.code) == (1, 2, 0x2310)
            assert "axis 1 (node 2)" in str(err)
            assert "0x2310" in str(err)
            assert "over-current" in str(err)
            assert r.axes.stopping
            assert r.axes.faulted_axes == (1,)
            await ticks(r.axes, [1.0] * 4, 25)  # velocities ignored, quick stop held
            for n in (1, 3, 4):
                d = r.sim.drive(n)
                assert d.state is State.QUICK_STOP_ACTIVE
                assert d.demand_rpm == 0.0
            assert r.sim.drive(2).state is State.FAULT
            await r.axes.fault_reset()
            await r.axes.enable()
            await ticks(r.axes, [1.0] * 4, 5)
            assert r.axes.states() == (State.OPERATION_ENABLED,) * 4

    run(body())


def test_sdo_abort_names_object_and_code(spec: BusSpec) -> None:
    cfg = axes_config()
    # past the configuration's own bound (model_copy does not validate): the drive's abort is the news
    too_fast = cfg.axes[0].model_copy(update={"max_velocity_rpm": 30000})
    cfg = cfg.model_copy(update={"axes": (too_fast, *cfg.axes[1:])})

    async def body() -> None:
        async with rig(spec, cfg) as r:
            with pytest.raises(SdoAbortError) as info:
                await r.axes.start()
            err = info.value
            assert (err.axis, err.node_id, err.index, err.subindex) == (0, 1, 0x607F, 0)
            assert err.code == 0x06090030
            text = str(err)
            assert "0x607F:00" in text
            assert "0x06090030" in text
            assert "value range of parameter exceeded" in text
            assert "max profile velocity" in text
            with pytest.raises(SdoAbortError, match=r"0x06090030.*0x6060:00"):
                await r.axes.write_object(2, od.MODES_OF_OPERATION, 99)
            with pytest.raises(SdoAbortError, match=r"0x06020000.*0x603F:00"):  # the EPOS2 has no 0x603F
                await r.axes.read_object(0, od.Entry(0x603F, 0, "H", "no such object"))

    run(body())


def test_malformed_frames_are_ignored_and_counted(spec: BusSpec) -> None:
    async def body() -> None:
        async with rig(spec) as r:
            await r.axes.start()
            await r.axes.enable()
            with open_bus(spec) as rogue:
                for cob, data in (
                    (0x181, b"\x37\x06\x00"),  # TPDO1 too short
                    (0x282, b"\x00" * 8),  # TPDO2 too long
                    (0x083, b"\x10\x23"),  # EMCY too short
                    (0x704, b""),  # heartbeat without state
                    (0x555, b"\x01\x02"),  # unknown COB-ID
                    (0x201, b"\x0f\x00"),  # RPDO1 too short (at the simulated drive)
                ):
                    rogue.send(can.Message(arbitration_id=cob, data=data, is_extended_id=False))
                await ticks(r.axes, [0.2] * 4, 10)
            assert r.axes.malformed_frames == 4
            assert r.axes.unknown_frames >= 1
            assert r.sim.drive(1).malformed_frames == 1
            assert r.axes.states() == (State.OPERATION_ENABLED,) * 4
            assert r.axes.faulted_axes == ()

    run(body())


def test_nmt_reset_restores_saved_parameters_only(spec: BusSpec) -> None:
    async def body() -> None:
        async with rig(spec) as r:
            await r.axes.start()
            net = r.axes.network
            # Unsaved PDO mapping and parameter are lost by reset node.
            net.send_message(0, bytes([od.NMT_PRE_OPERATIONAL, 1]))
            await r.axes.write_object(0, od.PROFILE_ACCELERATION, 1234)
            net.send_message(0, bytes([od.NMT_RESET_NODE, 1]))
            await asyncio.sleep(0.05)
            assert await r.axes.read_object(0, od.PROFILE_ACCELERATION) == 10000
            assert await r.axes.read_object(0, od.Entry(0x1A00, 0, "B", "TPDO1 count")) == 1
            # Saved values survive it.
            await r.axes.write_object(0, od.PROFILE_ACCELERATION, 1234)
            await r.axes.write_object(0, od.STORE_ALL, od.STORE_SIGNATURE)
            net.send_message(0, bytes([od.NMT_RESET_NODE, 1]))
            await asyncio.sleep(0.05)
            assert await r.axes.read_object(0, od.PROFILE_ACCELERATION) == 1234
            # PDO parameters are refused in OPERATIONAL.
            net.send_message(0, bytes([od.NMT_START, 1]))
            await asyncio.sleep(0.02)
            with pytest.raises(SdoAbortError, match="0x08000022"):
                await r.axes.write_object(0, od.Entry(0x1800, 2, "B", "TPDO1 type"), 1)

    run(body())


def test_wire_transcript_of_enable_sequence_and_one_tick(spec: BusSpec) -> None:
    """Pins the exact bytes the driver puts on the bus, and the drive's answers."""
    from drivers.epos2 import AxisConfig, Epos2Config

    cfg = Epos2Config(axes=(AxisConfig(node_id=1, gear_ratio=100.0),), consumer_heartbeat_ms=100, master_listen_s=0.0)

    async def body() -> None:
        sniffer = Sniffer()
        with open_bus(spec) as bus:
            notifier = can.Notifier(bus, [sniffer], timeout=0.05)
            try:
                async with rig(spec, cfg) as r:
                    await r.axes.start()
                    await r.axes.enable()
                    r.axes.tick([1.0])  # 1 rad/s × 100 × 60/2π = 954.9 → 955 rpm = 0x03BB
                    await asyncio.sleep(0.05)
            finally:
                notifier.stop()
        hb = [f for f in sniffer.frames if f[0] == 0x701]  # drive heartbeats: timing-dependent
        frames = [f for f in sniffer.frames if f[0] != 0x701]
        # The sniffer's receive thread lags: split the record by content, not by time.
        n_start = frames.index((0x000, "0101")) + 1
        startup, after = frames[:n_start], frames[n_start:]
        assert hb[0] == (0x701, "00")  # boot-up after NMT reset communication
        assert frames[:1] == [(0x000, "8201")]
        assert startup[1:5] == [
            (0x601, "2f60600003000000"),  # 0x6060 = 3 (PVM)
            (0x581, "6060600000000000"),
            (0x601, "4061600000000000"),  # read 0x6061
            (0x581, "4f61600003000000"),  # = 3
        ]
        assert (0x601, "2300160110004060") in startup  # RxPDO1 entry 1: 0x6040, 16 bit
        assert (0x601, "230016022000ff60") in startup  # RxPDO1 entry 2: 0x60FF, 32 bit
        assert (0x601, "23001a0220002820") in startup  # TxPDO1 entry 2: 0x2028, 32 bit
        assert (0x601, "2316100164007f00") in startup  # 0x1016:01 = host 0x7F, 100 ms
        assert startup[-1] == (0x000, "0101")  # NMT start node 1
        assert startup == STARTUP_TRANSCRIPT
        sync, host_hb = (0x080, ""), (0x77F, "05")
        tpdo2_rest = (0x281, "000000000000")

        # Frames of different senders interleave at random on the bus: pin each sender's own.
        def host(fs: list[tuple[int, str]]) -> list[tuple[int, str]]:
            return [f for f in fs if f[0] in (0x080, 0x77F, 0x201)]

        def drive(fs: list[tuple[int, str]]) -> list[tuple[int, str]]:
            return [f for f in fs if f[0] in (0x181, 0x281)]

        def cycle(cw: str) -> list[tuple[int, str]]:
            return [sync, host_hb, (0x201, cw)]

        # One CiA 402 step per SYNC: shutdown, switch on, enable operation, hold.
        host_after, drive_after = host(after), drive(after)
        enable, tick = host_after[:12], host_after[12:15]
        assert enable == (
            cycle("060000000000") + cycle("070000000000")
            + cycle("0f0000000000") + cycle("0f0000000000")
        )  # fmt: skip
        # EPOS statuswords: 0x0740 → 0x0721 → 0x0723 → 0x1737 (bit 9 remote, 10 target
        # reached, 12 speed = 0); TxPDO2 = position 0 qc, current 0 mA.
        assert drive_after[:8] == [
            (0x181, "400700000000"), tpdo2_rest, (0x181, "210700000000"), tpdo2_rest,
            (0x181, "230700000000"), tpdo2_rest, (0x181, "371700000000"), tpdo2_rest,
        ]  # fmt: skip
        assert tick == cycle("0f00bb030000")  # SYNC, heartbeat, RxPDO1 0x000F, 955 rpm
        assert drive_after[8:10] == [(0x181, "371700000000"), tpdo2_rest]

    run(body())
