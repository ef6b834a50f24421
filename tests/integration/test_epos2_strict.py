"""The simulated EPOS2 refuses what a real EPOS2 refuses, with the abort code a real one sends.

Each case: SDO transfers that prepare the drive, then the one under test, and the abort code
expected. The source of every code is in docs/epos2-sim-strictness.md (maxon's EPOS abort code
list; CiA 301 rules as Lely / CANopenNode implement them; A = this project's assumption where no
EPOS2 document says which code). In-process virtual bus, a fresh drive per case.
"""

from __future__ import annotations

import asyncio
import dataclasses
import itertools
import re
import struct
import time

import can
import pytest
from pydantic import ValidationError

from drivers import od
from drivers.bus import BusSpec, open_bus
from drivers.epos2 import AxisConfig, Epos2Config
from drivers.errors import DriveConfigError
from sim.devices.epos2 import SimAxisConfig
from sim.devices.epos2.od import (
    ABORT_DEVICE_STATE,
    ABORT_LENGTH_HIGH,
    ABORT_LENGTH_LOW,
    ABORT_NO_OBJECT,
    ABORT_NO_SUBINDEX,
    ABORT_NOT_MAPPABLE,
    ABORT_PARAM_INCOMPATIBLE,
    ABORT_PDO_LENGTH,
    ABORT_PDO_WHILE_VALID,
    ABORT_RANGE,
    ABORT_STORE,
    ABORT_WRITE_READ_ONLY,
)
from tests.support.can_rig import Sniffer, rig, run, sim_axes
from tests.support.sdo_rig import sdo_rig

pytestmark = pytest.mark.integration

Write = tuple[int, int, str, int]  # index, sub-index, struct code, value
RPDO1_INVALID: list[Write] = [(0x1400, 1, "I", 0x8000_0201), (0x1600, 0, "B", 0)]
TPDO1_INVALID: list[Write] = [(0x1800, 1, "I", 0xC000_0181), (0x1A00, 0, "B", 0)]


def _channel(request: pytest.FixtureRequest) -> str:
    return "vcan-" + re.sub(r"[^A-Za-z0-9_.-]", "_", request.node.name)


def _pack(fmt: str, value: int) -> bytes:
    return struct.pack("<" + fmt, value)


# (case, model, writes before, the transfer: index, sub, struct code (None: an upload), value, expected code)
REFUSALS: list[tuple[str, str, list[Write], int, int, str | None, int, int]] = [
    # --- the PDO mapping: what the drive can map, and when ------------------------------------------
    ("RPDO1 maps 0x607F, not mappable", "70/10", RPDO1_INVALID, 0x1600, 1, "I", 0x607F0020, ABORT_NOT_MAPPABLE),
    ("RPDO1 maps 0x6041, read-only", "70/10", RPDO1_INVALID, 0x1600, 1, "I", 0x60410010, ABORT_NOT_MAPPABLE),
    ("RPDO1 maps 0x60FF as 16 bit", "70/10", RPDO1_INVALID, 0x1600, 1, "I", 0x60FF0010, ABORT_NOT_MAPPABLE),
    ("RPDO1 maps 0x603F, absent", "70/10", RPDO1_INVALID, 0x1600, 1, "I", 0x603F0010, ABORT_NO_OBJECT),
    ("RPDO1 maps 0x6410:06, absent", "70/10", RPDO1_INVALID, 0x1600, 1, "I", 0x64100610, ABORT_NO_SUBINDEX),
    ("TPDO1 maps 0x2028 as 16 bit", "70/10", TPDO1_INVALID, 0x1A00, 1, "I", 0x20280010, ABORT_NOT_MAPPABLE),
    ("RPDO1 entry while the PDO is valid", "70/10", [], 0x1600, 1, "I", 0x60400010, ABORT_PDO_WHILE_VALID),
    ("RPDO1 sub0 while the PDO is valid", "70/10", [], 0x1600, 0, "B", 0, ABORT_PDO_WHILE_VALID),
    ("RPDO1 entry while sub0 != 0", "70/10", RPDO1_INVALID[:1], 0x1600, 1, "I", 0x60400010, ABORT_PDO_WHILE_VALID),
    ("RPDO1 sub0 = 2 with entry 2 empty", "70/10", RPDO1_INVALID, 0x1600, 0, "B", 2, ABORT_PDO_WHILE_VALID),
    ("RPDO1 sub0 = 9 (8 entries)", "70/10", RPDO1_INVALID, 0x1600, 0, "B", 9, ABORT_RANGE),
    (
        "TPDO1 3 x 32 bit = 96 bit",
        "70/10",
        [*TPDO1_INVALID, *((0x1A00, k, "I", 0x60640020) for k in (1, 2, 3))],
        0x1A00,
        0,
        "B",
        3,
        ABORT_PDO_LENGTH,
    ),
    # --- PDO communication parameters --------------------------------------------------------------
    ("TPDO1 communication sub-index 5 (write)", "70/10", [], 0x1800, 5, "H", 10, ABORT_NO_SUBINDEX),
    ("TPDO1 communication sub-index 5 (read)", "70/10", [], 0x1800, 5, None, 0, ABORT_NO_SUBINDEX),
    ("TPDO1 inhibit time while valid", "70/10", [], 0x1800, 3, "H", 100, ABORT_RANGE),
    ("TPDO1 CAN-ID changed while valid", "70/10", [], 0x1800, 1, "I", 0x4000_0190, ABORT_RANGE),
    ("RPDO1 29-bit CAN-ID", "70/10", [], 0x1400, 1, "I", 0xA000_0201, ABORT_RANGE),
    ("RPDO1 transmission type 2", "70/10", [], 0x1400, 2, "B", 2, ABORT_RANGE),
    ("TPDO1 transmission type 254", "70/10", [], 0x1800, 2, "B", 254, ABORT_RANGE),
    # --- motor data per model ---------------------------------------------------------------------
    ("0x6410:01 above the 70/10 range", "70/10", [], 0x6410, 1, "H", 10001, ABORT_RANGE),
    ("0x6410:02 above the 70/10 range", "70/10", [], 0x6410, 2, "H", 25001, ABORT_RANGE),
    ("0x6410:01 above the 24/5 range", "24/5", [], 0x6410, 1, "H", 5001, ABORT_RANGE),
    ("0x6410:02 above the 50/5 range", "50/5", [], 0x6410, 2, "H", 10001, ABORT_RANGE),
    ("0x6410:05 thermal time constant 0", "70/10", [], 0x6410, 5, "H", 0, ABORT_RANGE),
    ("0x6410:05 thermal time constant 5401", "70/10", [], 0x6410, 5, "H", 5401, ABORT_RANGE),
    # --- objects, sub-indices, access, sizes ------------------------------------------------------
    ("read 0x603F (EPOS4 only)", "70/10", [], 0x603F, 0, None, 0, ABORT_NO_OBJECT),
    ("write 0x605A (EPOS4 only)", "70/10", [], 0x605A, 0, "h", 6, ABORT_NO_OBJECT),
    ("0x1016:03 (two consumers)", "70/10", [], 0x1016, 3, "I", 0, ABORT_NO_SUBINDEX),
    ("0x6099:03 (two homing speeds)", "70/10", [], 0x6099, 3, None, 0, ABORT_NO_SUBINDEX),
    ("0x6041:01 (a VAR)", "70/10", [], 0x6041, 1, None, 0, ABORT_NO_SUBINDEX),
    ("write read-only 0x6041", "70/10", [], 0x6041, 0, "H", 6, ABORT_WRITE_READ_ONLY),
    ("write const 0x6099:00", "70/10", [], 0x6099, 0, "B", 3, ABORT_WRITE_READ_ONLY),
    ("0x6060 written with 2 bytes", "70/10", [], 0x6060, 0, "h", 3, ABORT_LENGTH_HIGH),
    ("0x607F written with 2 bytes", "70/10", [], 0x607F, 0, "H", 100, ABORT_LENGTH_LOW),
    # --- ranges and value sets --------------------------------------------------------------------
    ("0x6060 mode -4 (no diagnostic mode)", "70/10", [], 0x6060, 0, "b", -4, ABORT_RANGE),
    ("0x607F 30000 rpm", "70/10", [], 0x607F, 0, "I", 30000, ABORT_RANGE),
    ("0x1005 COB-ID SYNC 0x81", "70/10", [], 0x1005, 0, "I", 0x81, ABORT_RANGE),
    ("0x608B velocity notation -4", "70/10", [], 0x608B, 0, "b", -4, ABORT_RANGE),
    ("0x608C velocity dimension 0xA5", "70/10", [], 0x608C, 0, "B", 0xA5, ABORT_RANGE),
    ("0x6007 abort connection option 4", "70/10", [], 0x6007, 0, "h", 4, ABORT_RANGE),
    ("0x605E fault reaction option 5", "70/10", [], 0x605E, 0, "h", 5, ABORT_RANGE),
    ("0x2210:01 encoder 8 pulses", "70/10", [], 0x2210, 1, "I", 8, ABORT_RANGE),
    ("0x1003:00 := 1 (only 0 clears)", "70/10", [], 0x1003, 0, "B", 1, ABORT_RANGE),
    # --- heartbeat, store -------------------------------------------------------------------------
    (
        "0x1016:02 watches the producer of :01",
        "70/10",
        [(0x1016, 1, "I", 0x007F00FA)],
        0x1016,
        2,
        "I",
        0x007F0100,
        ABORT_PARAM_INCOMPATIBLE,
    ),
    ("0x1016:01 watches node 0", "70/10", [], 0x1016, 1, "I", 0x000000FA, ABORT_RANGE),
    ("0x1010:01 store, wrong signature", "70/10", [], 0x1010, 1, "I", 1, ABORT_STORE),
    ("0x1011:05 restore, wrong signature", "70/10", [], 0x1011, 5, "I", 1, ABORT_STORE),
]


@pytest.mark.parametrize(
    ("case", "model", "before", "index", "sub", "fmt", "value", "code"), REFUSALS, ids=[r[0] for r in REFUSALS]
)
def test_the_simulated_epos2_refuses_with_the_real_abort_code(
    request: pytest.FixtureRequest,
    case: str,
    model: str,
    before: list[Write],
    index: int,
    sub: int,
    fmt: str | None,
    value: int,
    code: int,
) -> None:
    with sdo_rig(_channel(request), SimAxisConfig(1, model=model)) as r:
        for w in before:
            r.write(*w)
        data = None if fmt is None else _pack(fmt, value)
        got = r.abort_of(index, sub, data)
        assert got == code, f"{case}: 0x{got:08X}, a real EPOS2 sends 0x{code:08X}"
        assert not r.sim.errors


def test_pdo_parameters_are_refused_in_operational(request: pytest.FixtureRequest) -> None:
    with sdo_rig(_channel(request)) as r:
        r.nmt(od.NMT_START)
        deadline = time.monotonic() + 1.0
        while r.drive.nmt_state != "OPERATIONAL" and time.monotonic() < deadline:
            time.sleep(0.005)
        assert r.abort_of(0x1800, 2, _pack("B", 1)) == ABORT_DEVICE_STATE
        assert r.abort_of(0x1A00, 0, _pack("B", 0)) == ABORT_DEVICE_STATE


def test_the_refused_write_changes_nothing(request: pytest.FixtureRequest) -> None:
    """A refusal leaves the stored value (and its side effects) as they were."""
    with sdo_rig(_channel(request)) as r:
        assert r.abort_of(0x6060, 0, _pack("b", -4)) == ABORT_RANGE
        assert r.read(0x6061) == _pack("b", 1)
        assert r.abort_of(0x1017, 0, _pack("I", 100)) == ABORT_LENGTH_HIGH  # no heartbeat started
        assert r.read(0x1017) == _pack("H", 0)


def test_what_a_real_epos2_has(request: pytest.FixtureRequest) -> None:
    """Objects, sizes, identity and defaults of the EDS, as the drive answers them."""
    with sdo_rig(_channel(request), SimAxisConfig(3, model="70/10", encoder_lines=1024)) as r:
        assert r.read(0x6099, 0) == b"\x02"  # homing speeds exist: an ARRAY of 2 (U8 const sub0)
        assert r.read(0x6099, 1) == _pack("I", 100)
        assert r.read(0x1018, 1) == _pack("I", 0xFB)
        assert r.read(0x1018, 2) == _pack("I", 0x64200000)  # an EPOS2 70/10, not the EPOS4 0x60500000
        assert r.read(0x1018, 4) == _pack("I", 3)  # the serial number: the node id here
        assert r.read(0x2003, 2) == _pack("H", 0x6420)
        assert r.read(0x1800, 0) == b"\x03"  # TPDO communication: sub 0..3
        assert r.read(0x1800, 3) == _pack("H", 10)  # inhibit 1 ms
        assert r.read(0x6410, 4) == _pack("I", 25000)  # maximal motor speed
        assert r.read(0x6410, 1) == _pack("H", 10000)
        assert r.read(0x6410, 2) == _pack("H", 25000)
        assert r.read(0x2210, 1) == _pack("I", 1024)  # the encoder this drive was set up with
        assert r.read(0x608C) == b"\xa4"
        assert r.read(0x6007) == _pack("h", 0)  # factory: no action on a silent host
        assert r.read(0x605E) == _pack("h", 2)
        assert r.read(0x1003, 0) == b"\x00"
    with sdo_rig(_channel(request) + "-24_5", SimAxisConfig(1, model="24/5")) as r:
        assert r.read(0x1018, 2) == _pack("I", 0x62200000)
        assert r.read(0x6410, 1) == _pack("H", 5000)


def test_event_driven_tpdo_respects_the_inhibit_time(request: pytest.FixtureRequest) -> None:
    """TPDO1 at type 255 with a 50 ms inhibit time: sent when the statusword changes, never
    sooner than 50 ms after the previous one, the last change not lost."""
    channel = _channel(request)
    sniffer = Sniffer()
    with open_bus(BusSpec(interface="virtual", channel=channel)) as bus:
        notifier = can.Notifier(bus, [sniffer], timeout=0.02)
        try:
            with sdo_rig(channel) as r:
                for w in [
                    *TPDO1_INVALID,
                    (0x1A00, 1, "I", 0x60410010),
                    (0x1A00, 0, "B", 1),
                    (0x1800, 2, "B", 255),
                    (0x1800, 3, "H", 500),
                    (0x1800, 1, "I", 0x4000_0181),
                ]:
                    r.write(*w)
                r.nmt(od.NMT_START)
                time.sleep(0.1)
                for cw in (0x0006, 0x0007):  # two changes of the statusword within the inhibit time
                    r.write(0x6040, 0, "H", cw)
                time.sleep(0.2)
        finally:
            notifier.stop()
    times = [t for cob, _, t in sniffer.timed if cob == 0x181]
    words = [int.from_bytes(bytes.fromhex(d), "little") for cob, d, _ in sniffer.timed if cob == 0x181]
    assert words[0] & 0x4F == 0x40, [hex(w) for w in words]  # switch on disabled at NMT start
    assert words[-1] & 0x6F == 0x23, [hex(w) for w in words]  # switched on: the last change was sent
    assert len(words) <= 3
    assert all(b - a >= 0.045 for a, b in itertools.pairwise(times)), times


# --- the driver refuses a drive whose stored settings differ from the configuration ---------------
MISMATCHES = [
    (
        "another encoder",
        {"encoder_lines": 1024},
        None,
        r"axis 0 \(node 1\): 0x2210:01 \(encoder pulse number\) reads 1024, expected 500 \(encoder_lines of the "
        r"configuration\)",
    ),
    ("Hall sensors", {"sensor_type": 3}, None, r"0x2210:02 \(position sensor type\) reads 3, expected 1"),
    (
        "inverted encoder",
        {"sensor_polarity": 1},
        None,
        r"0x2210:04 \(position sensor polarity\) reads 0x0001, "
        r"expected 0x0000",
    ),
    (
        "velocities in 0.1 rpm",
        {},
        (od.VELOCITY_NOTATION, -1),
        r"0x608B:00 \(velocity notation index\) reads -1, "
        r"expected 0 \(velocities in rpm × 10\^0\)",
    ),
    (
        "another EPOS2 model",
        {"model": "24/5"},
        None,
        r"0x1018:02 \(product code\) reads 0x62200000, "
        r"expected 0x64200000 \(EPOS2 70/10\)",
    ),
]


@pytest.mark.parametrize(("case", "drive", "stored", "message"), MISMATCHES, ids=[m[0] for m in MISMATCHES])
def test_the_driver_refuses_a_drive_set_up_differently(
    request: pytest.FixtureRequest,
    case: str,
    drive: dict[str, object],
    stored: tuple[od.Entry, int] | None,
    message: str,
) -> None:
    spec = BusSpec(interface="virtual", channel=_channel(request))
    cfg = Epos2Config(axes=(AxisConfig(node_id=1, gear_ratio=100.0),), consumer_heartbeat_ms=100, master_listen_s=0.0)
    drives = [dataclasses.replace(sim_axes(cfg)[0], **drive)]  # type: ignore[arg-type]

    async def body() -> None:
        async with rig(spec, cfg, drives) as r:
            if stored is not None:
                r.sim.drive(1).store_setting(*stored)
            with pytest.raises(DriveConfigError, match=message):
                await r.axes.start()
            assert r.sim.drive(1).nmt_state == "PRE-OPERATIONAL"  # refused before NMT start

    run(body())


def test_motor_limits_are_bounded_per_model_before_anything_starts() -> None:
    AxisConfig(
        node_id=1,
        gear_ratio=100.0,
        model="70/10",
        continuous_current_ma=10000,
        output_current_ma=25000,
        thermal_time_constant_100ms=5400,
    )
    with pytest.raises(
        ValidationError,
        match=r"continuous_current_ma\n  Value error, 5001 outside 0..5000, the range of 0x6410:01 on an EPOS2 24/5",
    ):
        AxisConfig(node_id=1, gear_ratio=100.0, model="24/5", continuous_current_ma=5001)
    with pytest.raises(
        ValidationError, match=r"thermal_time_constant_100ms\n.*0 outside 1..5400, the range of 0x6410:05"
    ):
        AxisConfig(node_id=1, gear_ratio=100.0, thermal_time_constant_100ms=0)
    with pytest.raises(ValidationError, match=r"model\n  Input should be '24/2', '24/5', '50/5' or '70/10'"):
        AxisConfig(node_id=1, gear_ratio=100.0, model="70/5")
    with pytest.raises(ValidationError, match=r"sensor_type\n  Input should be 1 or 2"):
        AxisConfig(node_id=1, gear_ratio=100.0, sensor_type=3)


def test_a_valid_start_with_every_setting_configured(request: pytest.FixtureRequest) -> None:
    """Motor limits at the top of the 24/5 ranges, another encoder and an inverted one: accepted
    by the strict drive, written and read back as configured."""
    spec = BusSpec(interface="virtual", channel=_channel(request))
    ax = AxisConfig(
        node_id=1,
        gear_ratio=50.0,
        model="24/5",
        encoder_lines=1024,
        sensor_type=2,
        sensor_polarity=1,
        continuous_current_ma=5000,
        output_current_ma=10000,
        thermal_time_constant_100ms=5400,
    )
    cfg = Epos2Config(axes=(ax,), consumer_heartbeat_ms=100, master_listen_s=0.0)

    async def body() -> None:
        async with rig(spec, cfg) as r:
            await r.axes.start()
            d = r.sim.drive(1)
            assert [
                d.setting(e)
                for e in (od.MOTOR_CONTINUOUS_CURRENT, od.MOTOR_OUTPUT_CURRENT, od.MOTOR_THERMAL_TIME_CONSTANT)
            ] == [5000, 10000, 5400]
            assert d.setting(od.ABORT_CONNECTION_OPTION) == od.ABORT_CONNECTION_FAULT
            assert d.setting(od.FAULT_REACTION_OPTION) == od.FAULT_REACTION_QUICK_STOP_RAMP
            await asyncio.sleep(0)

    run(body())
