"""The simulated EPOS2's output current limit (0x6410:02) reaches the robot behind it: the model's
default at power-up, what the host writes over SDO afterwards, and the robot's joint torque is
bounded by it (``i_max · k_t · G``)."""

from __future__ import annotations

import re
import struct
import time

import numpy as np
import pytest

from controller.robot import builtin
from drivers import od
from sim.devices.epos2 import SimAxisConfig
from sim.devices.plant import MountedPlant
from sim.plants.velocity_robot import VelocityDrivenRobot
from tests.support.sdo_rig import sdo_rig

pytestmark = pytest.mark.integration

KT, GEAR = 0.0242, 100.0


def _channel(request: pytest.FixtureRequest) -> str:
    return "vcan-" + re.sub(r"[^A-Za-z0-9_.-]", "_", request.node.name)


def _limit_after_a_step(robot: VelocityDrivenRobot, before: float) -> float:
    deadline = time.monotonic() + 2.0
    while time.monotonic() < deadline:
        lim = robot.torque_limit
        if lim is not None and float(lim[0]) != before:
            return float(lim[0])
        time.sleep(0.01)
    lim = robot.torque_limit
    return float(lim[0]) if lim is not None else float("inf")


def test_the_robot_saturates_at_the_current_limit_the_drive_holds(request: pytest.FixtureRequest) -> None:
    robot = VelocityDrivenRobot(builtin("one-joint"), [GEAR], [KT], 0.01, [0.0])
    with sdo_rig(_channel(request), SimAxisConfig(1, gear_ratio=GEAR, model="70/10")) as rig:
        assert rig.drive.output_current_limit_a == 25.0  # the 70/10's default 0x6410:02 (25000 mA)
        rig.sim.set_plant(MountedPlant(robot, [-1.0], [0.0]))  # the mounting's sign: a magnitude still
        assert _limit_after_a_step(robot, float("inf")) == pytest.approx(25.0 * KT * GEAR)
        rig.write(od.MOTOR_OUTPUT_CURRENT.index, od.MOTOR_OUTPUT_CURRENT.subindex, "H", 1500)  # the host: 1.5 A
        assert struct.unpack("<H", rig.read(0x6410, 2))[0] == 1500
        assert rig.drive.output_current_limit_a == 1.5
        assert _limit_after_a_step(robot, 25.0 * KT * GEAR) == pytest.approx(1.5 * KT * GEAR)
    # the robot under that limit: a demand from rest the lag would answer with far more torque
    for _ in range(10):
        robot(0.002, np.array([5000.0]))
        assert abs(float(robot.tau[0])) <= 1.5 * KT * GEAR * (1 + 1e-12)
        assert abs(float(robot.current[0])) <= 1.5 * (1 + 1e-12)
    assert robot.saturated_steps == 10
