"""Simulated joints saturate at their actuators' torque (sim/plants/actuators.py): the joint plant
clips the law's torque, velocity-mode drives keep the unsaturated joints' lag, and without a limit
every plant moves exactly as before."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.robot import builtin, rr_planar_payload, tetis_payload
from sim.plants import ComputedTorquePD, JointPlant, KinematicPlant
from sim.plants.actuators import torque_limit, velocity_loop_motion
from sim.plants.velocity_robot import VelocityDrivenRobot

DT = 0.002
Q0 = np.array([0.3, -0.4])


def test_a_limit_must_be_one_positive_number_per_joint() -> None:
    assert torque_limit(None, 2) is None
    assert torque_limit([math.inf, math.inf], 2) is None  # no joint limited: nothing to clip
    np.testing.assert_array_equal(torque_limit([5.0, math.inf], 2), [5.0, math.inf])
    for bad, why in (([1.0], "need 2 entries"), ([1.0, 0.0], "> 0"), ([1.0, math.nan], "> 0"), ([-1.0, 2.0], "> 0")):
        with pytest.raises(ValueError, match=why):
            torque_limit(bad, 2, "plant.torque")


def test_the_held_torque_is_clipped_and_the_motion_and_work_follow_the_clipped_one() -> None:
    robot = builtin("rr-planar")
    limit = np.array([100.0, 50.0])
    cmd = np.array([400.0, -20.0])
    sat = JointPlant(robot, Q0, torque_limit_nm=limit)
    ref = JointPlant(robot, Q0)  # no limit, given the torque the actuators can give
    tick = sat.advance(cmd, DT)
    ref_tick = ref.advance(np.array([100.0, -20.0]), DT)
    np.testing.assert_array_equal(tick.torque_commanded, cmd)
    np.testing.assert_array_equal(tick.torque_applied, [100.0, -20.0])
    np.testing.assert_array_equal(tick.command, tick.torque_applied)  # the trace's tau columns: applied
    assert tick.saturated
    np.testing.assert_array_equal(sat.q, ref.q)
    np.testing.assert_array_equal(sat.qd, ref.qd)
    assert tick.work_j == ref_tick.work_j
    assert tick.current_energy == ref_tick.current_energy


def _track(limit: np.ndarray | None, ticks: int = 200) -> tuple[JointPlant, list[np.ndarray], bool]:
    """The computed-torque PD of tetis-joint (Kp 5000, Kd 2000, continuous) on a payload it does not
    know, following a fast swing of joint 2."""
    nominal, true = builtin("tetis"), tetis_payload(0.2)
    q0 = np.array([0.0, -0.8746, 1.804, -0.9298])
    plant = JointPlant(true, q0, torque_limit_nm=limit)
    ctl = ComputedTorquePD(nominal, 5000.0, 2000.0)
    applied, saturated = [], False
    w, amp = 8.0, np.array([0.0, 0.6, 0.0, 0.0])
    for k in range(ticks):
        t = k * DT
        q_d = q0 + amp * np.sin(w * t)
        qd_d = amp * w * np.cos(w * t)
        qdd_d = -amp * w * w * np.sin(w * t)
        tick = plant.advance_continuous(ctl, q_d, qd_d, qdd_d, DT)
        applied.append(tick.torque_applied)
        saturated = saturated or tick.saturated
    return plant, applied, saturated


def test_the_continuous_law_is_clipped_inside_the_solver() -> None:
    limit = np.array([11.0, 11.0, 4.8, 4.8])
    free, free_tau, free_sat = _track(None)
    held, held_tau, held_sat = _track(limit)
    assert not free_sat
    assert np.max(np.abs(free_tau), axis=0)[1] > 11.0  # the swing asks for more than joint 2 has
    assert held_sat
    assert np.all(np.abs(held_tau) <= limit)
    assert float(np.max(np.abs(held.q - free.q))) > 1e-4  # the saturated joint lags


def test_no_limit_or_one_that_never_binds_changes_nothing() -> None:
    free, free_tau, _ = _track(None, ticks=50)
    loose, loose_tau, loose_sat = _track(np.full(4, 1e6), ticks=50)
    assert not loose_sat
    np.testing.assert_array_equal(free.q, loose.q)
    np.testing.assert_array_equal(free_tau, loose_tau)


def test_velocity_loops_keep_the_unsaturated_joints_demand() -> None:
    robot = rr_planar_payload()
    q, qd = np.array([0.2, 0.5]), np.array([0.3, -0.1])
    demand = np.array([40.0, 1.0])
    a, tau, sat = velocity_loop_motion(robot, q, qd, demand, None)
    np.testing.assert_array_equal(a, demand)
    assert not sat
    limit = np.array([0.5 * abs(float(tau[0])), math.inf])
    a, tau, sat = velocity_loop_motion(robot, q, qd, demand, limit)
    assert sat
    assert tau[0] == pytest.approx(math.copysign(limit[0], demand[0]), rel=0, abs=0)
    assert a[1] == demand[1]  # joint 2's loop is not saturated: it gets its acceleration
    assert 0.0 < a[0] < demand[0]  # joint 1 accelerates, less than it asked
    np.testing.assert_allclose(robot.inverse_dynamics(q, qd, a), tau, rtol=1e-12, atol=1e-9)


def test_the_kinematic_plant_saturates_and_is_unchanged_within_its_limits() -> None:
    robot = builtin("rr-planar")
    u = np.array([3.0, -2.0])  # a velocity step: the lag asks for 150 rad/s² at once
    free = KinematicPlant(robot, Q0, 0.02)
    loose = KinematicPlant(robot, Q0, 0.02, torque_limit_nm=[1e6, 1e6])
    held = KinematicPlant(robot, Q0, 0.02, torque_limit_nm=[500.0, 200.0])
    ticks = [(free.advance(u, DT), loose.advance(u, DT), held.advance(u, DT)) for _ in range(20)]
    np.testing.assert_array_equal(free.q, loose.q)
    assert all(a.work_j == b.work_j for a, b, _ in ticks)
    assert held.saturated_ticks > 0
    assert all(np.all(np.abs(h.torque_applied) <= [500.0, 200.0]) for _, _, h in ticks)
    assert any(np.any(np.abs(h.torque_commanded) > [500.0, 200.0]) for _, _, h in ticks)
    assert abs(held.qd[0]) < abs(free.qd[0])  # the saturated drive follows its command later


def test_the_velocity_driven_robot_saturates_at_the_drives_current_limit() -> None:
    robot = builtin("tetis")
    kt, gear = [0.0242, 0.0242, 0.0187, 0.0187], [100.0] * 4
    q0 = [0.0, -0.44, 1.8, -1.37]
    free = VelocityDrivenRobot(robot, gear, kt, 0.01, q0)
    held = VelocityDrivenRobot(robot, gear, kt, 0.01, q0)
    held.limit_current(np.array([2.0, 2.0, 2.0, 2.0]))  # [A]: 4.84 / 3.74 N·m at the joints
    limit = held.torque_limit
    assert limit is not None
    np.testing.assert_allclose(limit, [4.84, 4.84, 3.74, 3.74])
    rpm = np.array([3000.0, 3000.0, 0.0, 0.0])  # 3.1 rad/s at joints 1, 2 from rest
    for _ in range(20):
        free(0.002, rpm)
        _, _, current = held(0.002, rpm)
        assert np.all(np.abs(held.tau) <= limit * (1 + 1e-12))
        assert np.all(np.abs(current) <= 2.0 * (1 + 1e-12))
    assert held.saturated_steps > 0
    assert np.any(np.abs(held.tau_commanded) > limit)
    assert held.qd[0] < free.qd[0]


def test_a_stuck_joint_holds_whatever_the_limit() -> None:
    robot = builtin("tetis")
    q0 = [0.0, -0.44, 1.8, -1.37]
    held = VelocityDrivenRobot(robot, [100.0] * 4, [0.0242] * 4, 0.01, q0, stuck=[1], torque_limit_nm=[1.0] * 4)
    limit = held.torque_limit
    assert limit is not None
    assert limit[1] == math.inf
    for _ in range(20):
        held(0.002, np.array([3000.0, 3000.0, 0.0, 0.0]))
    assert held.q[1] == q0[1]
    assert held.qd[1] == 0.0


@pytest.mark.parametrize("limit", [None, [0.05]])
def test_the_tick_mean_torque_is_the_one_that_moved_the_joint(limit: list[float] | None) -> None:
    """one-joint turns in a horizontal plane without friction: τ = I q̈ exactly, so the applied
    torque's mean over a tick is I times the tick's mean acceleration (saturated or not)."""
    robot = builtin("one-joint")
    inertia = float(robot.mass_matrix(np.zeros(1))[0, 0])
    plant = JointPlant(robot, np.zeros(1), torque_limit_nm=limit)
    ctl = ComputedTorquePD(robot, 500.0, 200.0)
    kin = KinematicPlant(robot, np.zeros(1), 0.02, torque_limit_nm=limit)
    for k in range(20):
        tick = plant.advance_continuous(ctl, np.array([0.5]), np.array([2.0]), np.zeros(1), DT)
        assert tick.torque_mean[0] == pytest.approx(inertia * tick.qdd_mean[0], rel=1e-6, abs=1e-9)
        kt = kin.advance(np.array([3.0 if k < 10 else -1.0]), DT)
        assert kt.torque_mean[0] == pytest.approx(inertia * kt.qdd_mean[0], rel=1e-6, abs=1e-9)
    held = plant.advance(np.array([1.0]), DT)
    np.testing.assert_array_equal(held.torque_mean, held.torque_applied)
    assert (limit is not None) == (kin.saturated_ticks > 0)
