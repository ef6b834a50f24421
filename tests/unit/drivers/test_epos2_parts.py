"""The pure parts of the EPOS2 driver without a bus: the start-up plan and the fault classification."""

from __future__ import annotations

import math

import pytest

from drivers import od
from drivers.epos2.config import AxisConfig, Epos2Config
from drivers.epos2.setup import Check, Write, startup_plan
from drivers.epos2.supervision import Snapshot, Supervisor
from drivers.errors import DriveFaultError, DriveLostError

SW_ENABLED, SW_FAULT = 0x1737, 0x0108


def test_startup_plan_order_and_values() -> None:
    cfg = Epos2Config(axes=(AxisConfig(node_id=1, gear_ratio=100.0),), consumer_heartbeat_ms=100)
    plan = startup_plan(cfg.axes[0], cfg)
    assert plan[0] == Write(od.MODES_OF_OPERATION, 3)
    assert plan[1] == Check(od.MODES_OF_OPERATION_DISPLAY, 3, "Profile Velocity Mode")
    writes = [(s.entry.index, s.entry.subindex, s.value) for s in plan if isinstance(s, Write)]
    assert writes[1:6] == [
        (0x607F, 0, 8000),
        (0x6083, 0, 10000),
        (0x6084, 0, 10000),
        (0x6085, 0, 10000),
        (0x6086, 0, 0),
    ]
    assert (0x1600, 1, 0x60400010) in writes
    assert (0x1600, 2, 0x60FF0020) in writes
    assert writes[-2:] == [(0x1016, 1, 0x007F0064), (0x1017, 0, 100)]
    # the motor data only when configured, after the ramps
    with_motor = AxisConfig(
        node_id=1, gear_ratio=100.0, continuous_current_ma=2000, output_current_ma=4000, thermal_time_constant_100ms=70
    )
    extra = [s for s in startup_plan(with_motor, cfg) if s not in plan]
    assert extra == [
        Write(od.MOTOR_CONTINUOUS_CURRENT, 2000),
        Write(od.MOTOR_OUTPUT_CURRENT, 4000),
        Write(od.MOTOR_THERMAL_TIME_CONSTANT, 70),
    ]


def _snap(n: int, t: float, sw: int = SW_ENABLED) -> Snapshot:
    s = Snapshot.empty(n)
    s.statusword = [sw] * n
    s.heartbeat_t = [t] * n
    s.heartbeat_state = [od.NMT_STATE_OPERATIONAL] * n
    s.operational_seen = [True] * n
    s.last_frame_t = t
    return s


def test_supervisor_reports_each_fault_once() -> None:
    sup = Supervisor((1, 2), 0.3)
    snap = _snap(2, 10.0)
    assert sup.check(snap, 10.0).error is None
    snap.emcy = (1, 0x2310, 0x02)
    v = sup.check(snap, 10.02)
    assert isinstance(v.error, DriveFaultError)
    assert (v.error.axis, v.error.node_id, v.error.code) == (1, 2, 0x2310)
    assert sup.check(snap, 10.04).error is None  # latched: raised once
    # a statusword fault names the newest queued EMCY of that axis, which the caller then drops
    snap.emcy, snap.statusword[0], snap.queued_emcy = None, SW_FAULT, ((0, 0x8611, 0x20),)
    v = sup.check(snap, 10.06)
    assert isinstance(v.error, DriveFaultError)
    assert v.error.code == 0x8611
    assert v.reported_emcy_axis == 0
    sup.clear_faults()
    assert sup.faulted == [False, False]


def test_supervisor_tells_a_frozen_drive_from_a_silent_bus() -> None:
    sup = Supervisor((1, 2), 0.3)
    snap = _snap(2, 0.0)
    for k in range(20):  # drive 2's TxPDO1 stops advancing, drive 1's keeps going
        t = 0.02 * k
        snap.tpdo1_count[0] += 1
        snap.heartbeat_t = [t, t]
        snap.last_frame_t = t
        v = sup.check(snap, t)
        if v.error is not None:
            break
    assert isinstance(v.error, DriveLostError)
    assert v.error.axis == 1
    assert "feedback frozen" in str(v.error)
    sup = Supervisor((1, 2), 0.3)
    snap = _snap(2, 0.0)
    for k in range(30):  # nothing from anybody while the loop ticks
        v = sup.check(snap, 0.02 * k)
        if v.error is not None:
            break
    assert isinstance(v.error, DriveLostError)
    assert v.error.axis is None
    assert str(v.error).startswith("CAN bus silent: no frame from any of the 2 drives (nodes [1, 2])")
    assert sup.bus_silent == str(v.error)
    assert sup.faulted == [True, True]


@pytest.mark.parametrize(
    ("hb", "sw", "text"),
    [
        (od.NMT_STATE_BOOTUP, SW_ENABLED, "NMT state 0x00"),
        (od.NMT_STATE_PRE_OPERATIONAL, SW_ENABLED, "NMT state 0x7F"),
        (od.NMT_STATE_OPERATIONAL, 0x0140, "left OPERATION ENABLED (statusword 0x0140, SWITCH_ON_DISABLED)"),
    ],
)
def test_supervisor_state_checks_only_while_not_stopping(hb: int, sw: int, text: str) -> None:
    sup = Supervisor((5,), 0.3)
    snap = _snap(1, 1.0, sw)
    snap.heartbeat_state = [hb]
    snap.stopping = True
    assert sup.check(snap, 1.0).error is None
    snap.stopping = False
    err = sup.check(snap, 1.02).error
    assert isinstance(err, DriveLostError)
    assert text in str(err)
    assert "axis 0 (node 5)" in str(err)
    assert math.isinf(Supervisor((5,), 0.3).tpdo_t[0])
