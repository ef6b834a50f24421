"""``[limits]``: built-in joint limits, overlaid by the config, counted per joint."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.config import ConfigError, LimitsConfig, load_service_config
from controller.robot import builtin
from controller.robot.limits import TETIS_MAX_TORQUE_NM
from sim.scenarios.config import ROBOT_JOINTS, ScenarioError, load_scenario


def test_tetis_carries_its_actuators_limits_and_the_config_overlays_them() -> None:
    limits = LimitsConfig().resolve("tetis", 4)
    assert limits.torque.tolist() == list(TETIS_MAX_TORQUE_NM)
    assert np.all(np.isinf(limits.acceleration))
    assert np.all(limits.position_min == -math.inf)
    over = LimitsConfig(joint_torque_nm=[5.0, 5.0, 2.0, 2.0], joint_position_rad=[(-1.0, 1.0)] * 4).resolve("tetis", 4)
    assert over.torque.tolist() == [5.0, 5.0, 2.0, 2.0]
    assert over.position_max.tolist() == [1.0] * 4
    assert over.velocity.tolist() == limits.velocity.tolist()  # not given: the built-in stays


def test_a_robot_without_documented_limits_has_none() -> None:
    limits = LimitsConfig().resolve("rr-planar", 2)
    assert np.all(np.isinf(limits.torque))
    assert np.all(np.isinf(limits.velocity))


@pytest.mark.parametrize(
    ("override", "field"),
    [
        ("limits.joint_torque_nm=[1.0, 2.0]", "limits.joint_torque_nm"),  # 2 of 4 axes
        ("limits.joint_velocity_rad_s=[1.0, -1.0, 1.0, 1.0]", "joint_velocity_rad_s"),
        ("limits.joint_position_rad=[[1.0, -1.0], [0, 1], [0, 1], [0, 1]]", "joint_position_rad"),
    ],
)
def test_bad_limits_are_refused_naming_the_field(override: str, field: str) -> None:
    with pytest.raises(ConfigError, match=field):
        load_service_config(None, [override])


def test_scenario_limits_are_counted_per_joint_of_its_robot() -> None:
    with pytest.raises(ScenarioError, match=r"limits\.joint_torque_nm"):
        load_scenario("rr-planar", ["limits.joint_torque_nm=[1.0]"])
    assert load_scenario("rr-planar", ["limits.joint_torque_nm=[1.0, 2.0]"]).limits.joint_torque_nm == [1.0, 2.0]


def test_the_joint_counts_of_the_scenario_config_match_the_robot_models() -> None:
    assert {name: builtin(name).nq for name in ROBOT_JOINTS} == ROBOT_JOINTS
