"""Motor ↔ joint coordinates (drivers/epos2/joints.py) and the simulator's mounting (MountedPlant):
q = sign · encoder angle / gear + zero_offset, both ways, for every sign and offset."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from drivers.epos2.config import AxisConfig
from drivers.epos2.joints import JointMap
from sim.devices.plant import FirstOrderVelocityPlant, MountedPlant

AXES = (
    AxisConfig(node_id=1, gear_ratio=100.0, encoder_lines=500),
    AxisConfig(node_id=2, gear_ratio=50.0, encoder_lines=1024, sign=-1, zero_offset_rad=0.7),
    AxisConfig(node_id=3, gear_ratio=1.0, sign=-1, zero_offset_rad=-2.5),
    AxisConfig(node_id=4, gear_ratio=160.0, encoder_lines=2048, sign=1, zero_offset_rad=1.25),
)


def test_the_definition_on_one_axis() -> None:
    """One motor revolution of axis 2 (4096 qc) turns the joint back by 2π/50 from 0.7 rad."""
    m = JointMap.of(AXES)
    assert m.joint_rad(1, 0) == pytest.approx(0.7)  # the zero offset is the joint angle at encoder zero
    assert m.joint_rad(1, 4 * 1024) == pytest.approx(0.7 - 2 * math.pi / 50)
    assert m.joint_rad(0, 2000 * 100) == pytest.approx(2 * math.pi)
    assert m.joint_rad_s(1, 60.0) == pytest.approx(-2 * math.pi / 50)  # 60 rpm = 1 rev/s at the motor
    assert m.command_rpm(1, 2 * math.pi / 50) == -60


def test_round_trips_positions_velocities_commands() -> None:
    m = JointMap.of(AXES)
    rng = np.random.default_rng(7)
    qc = rng.integers(-(2**31), 2**31 - 1, size=4).astype(float)
    q = m.positions(qc, out=np.empty(4))
    assert [m.position_qc(k, q[k]) for k in range(4)] == pytest.approx(qc.tolist(), abs=1e-3)
    for k in range(4):
        assert m.joint_rad(k, qc[k]) == pytest.approx(q[k])
        for v in (-1.5, -0.01, 0.0, 0.3, 2.0):
            rpm = m.command_rpm(k, v)  # the velocity the drive is told, seen back through the feedback
            assert m.joint_rad_s(k, rpm) == pytest.approx(v, abs=abs(m.rad_s_per_rpm[k]))
    rpms = np.array([100.0, -250.0, 3.0, 0.0])
    qd = m.velocities(rpms, out=np.empty(4))
    assert qd.tolist() == pytest.approx([m.joint_rad_s(k, rpms[k]) for k in range(4)])
    cur = m.currents(np.array([1000.0, 1000.0, -500.0, 0.0]), out=np.empty(4))
    assert cur.tolist() == pytest.approx([1.0, -1.0, 0.5, 0.0])  # positive: driving the joint positive


def test_sign_plus_one_offset_zero_is_the_plain_gear_conversion() -> None:
    """The default mapping is the one the wire transcripts were written with."""
    m = JointMap.of((AxisConfig(node_id=1, gear_ratio=100.0),))
    assert m.joint_rad(0, 2000) == pytest.approx(2 * math.pi / 100)
    assert m.command_rpm(0, 1.0) == round(100 * 60 / (2 * math.pi))


def test_the_simulated_mounting_is_what_the_driver_inverts() -> None:
    """A joint-side plant behind MountedPlant, read through the drive's units (qc, rpm) and the
    driver's JointMap, is the plant itself: the drives stay in motor coordinates."""
    gear = [a.gear_ratio for a in AXES]
    joint_plant = FirstOrderVelocityPlant([1.0] * 4, tau_s=0.01)  # in joint rad/s (gear 1)
    mounted = MountedPlant(
        lambda dt, rpm: joint_plant(dt, rpm / np.array(gear)), [a.sign for a in AXES], [a.zero_offset_rad for a in AXES]
    )
    m = JointMap.of(AXES)
    u = np.array([0.5, -0.25, 1.0, 0.1])  # joint velocity commands [rad/s]
    rpm = np.array([m.command_rpm(k, u[k]) for k in range(4)], dtype=float)
    for _ in range(200):
        q_motor, qd_motor, _ = mounted(0.002, rpm)  # motor-side joint units: θ / G
    qpr = np.array([4.0 * a.encoder_lines for a in AXES])
    qc = q_motor * np.array(gear) / (2 * math.pi) * qpr  # what 0x6064 reports
    motor_rpm = qd_motor * np.array(gear) * 60 / (2 * math.pi)
    q = m.positions(qc, out=np.empty(4))
    assert q == pytest.approx(joint_plant._q, abs=1e-9)  # the joint angles themselves, offsets and signs undone
    assert np.sign(q).tolist() == np.sign(u).tolist()  # each joint moved the commanded way, whatever the sign
    commanded = [m.joint_rad_s(k, rpm[k]) for k in range(4)]  # u, to the drive's 1 rpm
    assert m.velocities(motor_rpm, out=np.empty(4)) == pytest.approx(commanded, rel=1e-3)


@pytest.mark.parametrize(("kw", "match"), [({"sign": 0}, "sign"), ({"zero_offset_rad": math.inf}, "finite")])
def test_axis_config_refuses_a_bad_mapping(kw: dict[str, float], match: str) -> None:
    with pytest.raises(ValidationError, match=match):
        AxisConfig(node_id=1, gear_ratio=100.0, **kw)
