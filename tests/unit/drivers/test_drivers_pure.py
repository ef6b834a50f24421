"""Pure parts of drivers/: CiA 402, OD entries, errors, bus load, energy, config, bus factory."""

from __future__ import annotations

import math

import numpy as np
import pytest
from can.interfaces import virtual
from pydantic import ValidationError

from drivers import od
from drivers.bus import BusSpec, open_bus, socketcan_available
from drivers.busload import cyclic_bus_load, frame_bits
from drivers.cia402 import (
    Command,
    Controlword,
    State,
    decode_command,
    device_transition,
    epos_statusword,
    next_controlword,
    state_from_statusword,
)
from drivers.energy import EnergyEstimator
from drivers.epos2 import AxisConfig, Epos2Config, rpm_from_rad_s
from drivers.epos2.config import timing_problem
from drivers.errors import DriveFaultError, SdoAbortError


@pytest.mark.parametrize(
    ("sw", "state"),
    [
        (0x0000, State.NOT_READY_TO_SWITCH_ON),
        (0x0140, State.SWITCH_ON_DISABLED),
        (0x0740, State.SWITCH_ON_DISABLED),
        (0x0121, State.READY_TO_SWITCH_ON),
        (0x0721, State.READY_TO_SWITCH_ON),
        (0x0723, State.SWITCHED_ON),
        (0x0137, State.OPERATION_ENABLED),
        (0x1737, State.OPERATION_ENABLED),
        (0x0117, State.QUICK_STOP_ACTIVE),
        (0x011F, State.FAULT_REACTION_ACTIVE),
        (0x0108, State.FAULT),
        (0x4123, State.SWITCHED_ON),  # EPOS "refresh" reads as switched on
    ],
)
def test_statusword_decoding_of_epos_values(sw: int, state: State) -> None:
    assert state_from_statusword(sw) is state


def test_epos_statusword_values_of_the_enable_trace() -> None:
    kw = {"remote": True, "target_reached": True, "speed_zero": True}
    seq = [State.SWITCH_ON_DISABLED, State.READY_TO_SWITCH_ON, State.SWITCHED_ON,
           State.OPERATION_ENABLED]  # fmt: skip
    assert [epos_statusword(s, **kw) for s in seq] == [0x0740, 0x0721, 0x0723, 0x1737]
    assert epos_statusword(State.FAULT, remote=False, target_reached=False, speed_zero=True) == 0x108


def test_host_and_device_state_machines_agree_on_the_enable_sequence() -> None:
    state, prev, sent = State.SWITCH_ON_DISABLED, 0, []
    while (cw := next_controlword(state, State.OPERATION_ENABLED)) is not None:
        sent.append(int(cw))
        state = device_transition(state, decode_command(int(cw), prev))
        prev = int(cw)
    assert sent == [0x0006, 0x0007, 0x000F]
    assert state is State.OPERATION_ENABLED


def test_device_transitions() -> None:
    t, d = device_transition, decode_command
    assert t(State.OPERATION_ENABLED, d(0x0002, 0x000F)) is State.QUICK_STOP_ACTIVE
    assert t(State.QUICK_STOP_ACTIVE, d(0x000F, 0x0002)) is State.OPERATION_ENABLED
    assert t(State.READY_TO_SWITCH_ON, d(0x000F, 0x0006)) is State.OPERATION_ENABLED
    assert t(State.FAULT, d(0x0080, 0x0000)) is State.SWITCH_ON_DISABLED
    assert decode_command(0x0080, 0x0080) is None  # no rising edge
    assert t(State.FAULT, d(0x000F, 0)) is State.FAULT
    assert decode_command(0x0000, 0) is Command.DISABLE_VOLTAGE
    assert next_controlword(State.FAULT, State.OPERATION_ENABLED) is None
    assert next_controlword(State.OPERATION_ENABLED, State.SWITCH_ON_DISABLED) is (Controlword.DISABLE_VOLTAGE)


def test_od_entries_encode_and_map() -> None:
    assert od.TARGET_VELOCITY.mapping() == 0x60FF0020
    assert od.CONTROLWORD.mapping() == 0x60400010
    assert od.TARGET_VELOCITY.encode(-1) == b"\xff\xff\xff\xff"
    assert od.MODES_OF_OPERATION.decode(b"\xfe") == -2
    assert str(od.MAX_PROFILE_VELOCITY) == "0x607F:00 (max profile velocity)"
    assert od.RPDO1_STRUCT.size == od.TPDO1_STRUCT.size == od.TPDO2_STRUCT.size == 6
    assert od.emcy_text(0x8130).startswith("CAN life guard")
    assert od.emcy_text(0xFF77) == "device specific error"


def test_error_messages_name_axis_object_and_code() -> None:
    e = SdoAbortError(2, 3, 0x607F, 0, 0x06090030, "max profile velocity")
    assert str(e) == (
        "axis 2 (node 3): SDO abort 0x06090030 (value range of parameter exceeded) "
        "on object 0x607F:00 (max profile velocity)"
    )
    f = DriveFaultError(1, 2, 0x81FD, 0x11)
    assert "axis 1 (node 2)" in str(f)
    assert "0x81FD" in str(f)
    assert "bus off" in str(f)


def test_frame_bits_and_bus_load_check() -> None:
    assert frame_bits(0) == 47 + 8
    assert frame_bits(8) == 64 + 47 + 24
    load = cyclic_bus_load(4, 0.02, 1_000_000, 0.1)
    # 1 SYNC + 1 host heartbeat + 4 × (RxPDO + 2 TxPDO of 6 B) + drive heartbeats = 1552 bit
    # per 20 ms at worst-case stuffing: 7.8 % (the notes' "about 2.5 %" undercounts).
    assert load == pytest.approx(1552 / 20_000)
    axes = tuple(AxisConfig(node_id=n, gear_ratio=100.0) for n in range(1, 9))
    slow = Epos2Config(axes=axes, bitrate=125_000, consumer_heartbeat_ms=10)
    problem = timing_problem(slow, 0.001)
    assert problem is not None
    assert problem.field == "max_bus_load"
    assert "8 axes" in problem.text
    assert timing_problem(Epos2Config(axes=axes[:4]), 0.02) is None


def test_energy_estimate_of_eq_5_1() -> None:
    est = EnergyEstimator(2)
    inc = est.update(np.array([-2.0, 1.0]), np.array([3.0, -4.0]), 0.02)
    assert inc == pytest.approx((2 * 3 + 1 * 4) * 0.02)
    est.update(np.array([1.0, 1.0]), np.array([1.0, 1.0]), 0.5)
    assert est.total == pytest.approx(0.2 + 1.0)


def test_config_validation_and_unit_conversion() -> None:
    one = AxisConfig(node_id=1, gear_ratio=100.0)
    with pytest.raises(ValidationError, match="node ids must be unique"):
        Epos2Config(axes=(one, one))
    problem = timing_problem(Epos2Config(axes=(one,), consumer_heartbeat_ms=20), 0.02)
    assert problem is not None
    assert problem.field == "consumer_heartbeat_ms"
    with pytest.raises(ValidationError, match="gear_ratio"):
        AxisConfig(node_id=1, gear_ratio=math.nan)
    with pytest.raises(ValidationError, match="gear_ratio"):
        AxisConfig(node_id=1)  # type: ignore[call-arg]  # required: no guessed gear
    with pytest.raises(ValidationError, match="host_node_id"):
        Epos2Config(axes=(AxisConfig(node_id=127, gear_ratio=1.0),))  # host id 127 taken
    with pytest.raises(ValidationError, match="master_listen_s"):
        Epos2Config(axes=(one,), master_listen_s=0.1)  # hears an idle host (every 100 ms) once at most
    assert rpm_from_rad_s(1.0, 100.0) == 955
    assert rpm_from_rad_s(-2 * math.pi, 1.0) == -60


def test_bus_factory_opens_virtual_ignoring_config(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CAN_INTERFACE", "socketcan")  # must be ignored
    monkeypatch.setenv("CAN_CHANNEL", "can9")
    with open_bus(BusSpec(interface="virtual", channel="unit-bus-factory")) as bus:
        assert bus.channel_info.startswith("Virtual bus channel unit-bus-factory")
    assert "unit-bus-factory" not in virtual.channels
    ok, why = socketcan_available("vcan0")
    assert ok == (why == "")  # either usable, or a reason naming what is missing
    if not ok:
        assert "vcan0" in why or "AF_CAN" in why
    ok, why = socketcan_available("nosuchcan99")  # no such interface anywhere
    assert not ok
    assert "nosuchcan99" in why or "AF_CAN" in why
