"""Dynamics of the built-in robots against hand-written oracles and their own inverses."""

from __future__ import annotations

import numpy as np
import pytest

from controller.robot import (
    builtin,
    builtin_spec,
    rr_planar_payload,
    tetis_friction,
    tetis_payload,
)
from tests.support.robot_model_oracles import dh_fk, newton_euler, siciliano_rr

RNG_SEED = 20200101


def _states(n: int, count: int = 20) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(RNG_SEED + n)
    return [
        (rng.uniform(-np.pi, np.pi, n), rng.uniform(-2 * np.pi, 2 * np.pi, n), rng.uniform(-5 * np.pi, 5 * np.pi, n))
        for _ in range(count)
    ]


def test_rr_planar_matches_siciliano_closed_form() -> None:
    robot = builtin("rr-planar")
    for q, qd, qdd in _states(2):
        tau, bmat = siciliano_rr(q, qd, qdd)
        np.testing.assert_allclose(robot.rnea(q, qd, qdd), tau, rtol=0, atol=1e-10)
        np.testing.assert_allclose(robot.inverse_dynamics(q, qd, qdd), tau, rtol=0, atol=1e-10)
        np.testing.assert_allclose(robot.mass_matrix(q), bmat, rtol=0, atol=1e-10)
        tau_g, _ = siciliano_rr(q, np.zeros(2), np.zeros(2))
        np.testing.assert_allclose(robot.gravity(q), tau_g, rtol=0, atol=1e-10)
        np.testing.assert_allclose(robot.nonlinear_effects(q, qd), tau - bmat @ qdd, rtol=0, atol=1e-10)


def test_rr_planar_payload_matches_siciliano_with_heavier_link2() -> None:
    robot = rr_planar_payload()
    for q, qd, qdd in _states(2, 5):
        tau, _ = siciliano_rr(q, qd, qdd, m_l2=60.0, i_l2=22.2)
        np.testing.assert_allclose(robot.rnea(q, qd, qdd), tau, rtol=0, atol=1e-10)


@pytest.mark.parametrize("name", ["one-joint", "rr-planar", "tetis"])
def test_rnea_matches_numpy_newton_euler(name: str) -> None:
    robot = builtin(name)
    spec = builtin_spec(name)
    for q, qd, qdd in _states(robot.nq, 10):
        np.testing.assert_allclose(robot.rnea(q, qd, qdd), newton_euler(spec, q, qd, qdd), rtol=0, atol=1e-10)


@pytest.mark.parametrize("name", ["one-joint", "rr-planar", "tetis"])
def test_fk_matches_dh_product(name: str) -> None:
    robot = builtin(name)
    spec = builtin_spec(name)
    for q, _, _ in _states(robot.nq, 10):
        frames = dh_fk(spec, q)
        for i in range(robot.nq):
            np.testing.assert_allclose(robot.frame_placement(q, f"frame{i + 1}"), frames[i + 1], rtol=0, atol=1e-14)
        np.testing.assert_allclose(robot.frame_placement(q), frames[-1], rtol=0, atol=1e-14)


@pytest.mark.parametrize("name", ["one-joint", "rr-planar", "tetis"])
def test_coriolis_matrix_properties(name: str) -> None:
    robot = builtin(name)
    h = 1e-6
    for q, qd, _ in _states(robot.nq, 5):
        c = robot.coriolis_matrix(q, qd)
        np.testing.assert_allclose(c @ qd + robot.gravity(q), robot.nonlinear_effects(q, qd), rtol=0, atol=1e-10)
        mdot = (robot.mass_matrix(q + h * qd) - robot.mass_matrix(q - h * qd)) / (2 * h)
        skew = mdot - 2 * c
        np.testing.assert_allclose(skew, -skew.T, rtol=0, atol=1e-6)


def test_tetis_armature_and_rated_torque() -> None:
    robot = builtin("tetis")
    np.testing.assert_allclose(robot.armature, [0.067, 0.067, 0.029, 0.029], rtol=1e-12)
    np.testing.assert_allclose(robot.rated_torque, [4.2, 4.2, 2.0, 2.0])
    np.testing.assert_allclose(robot.gravity_acceleration, [0.0, 0.0, -9.81])
    q = np.array([0.3, -0.4, 1.2, -0.7])
    # the armature sits on the diagonal of M
    bare = robot.mass_matrix(q) - np.diag(robot.armature)
    assert np.all(np.linalg.eigvalsh(bare) > -1e-15)
    assert robot.mass_matrix(q)[1, 1] > 0.067


def test_one_joint_values() -> None:
    robot = builtin("one-joint")
    q = np.array([0.7])
    np.testing.assert_allclose(robot.mass_matrix(q), [[1.0 * 0.5**2 / 3.0 + 1e-6 * 0]], rtol=1e-5)
    np.testing.assert_allclose(robot.gravity(q), [0.0], atol=1e-15)
    np.testing.assert_allclose(robot.task(q), 0.5 * np.array([np.cos(0.7), np.sin(0.7)]))


def test_friction_torque_sign_and_tanh() -> None:
    robot = tetis_friction()
    np.testing.assert_allclose(robot.coulomb, [1.26, 1.26, 0.6, 0.6])
    qd = np.array([0.5, -0.5, 0.0, 1e-4])
    np.testing.assert_allclose(robot.friction_torque(qd), [1.26, -1.26, 0.0, 0.6])
    smooth = robot.with_friction(viscous=[0.1, 0.1, 0.1, 0.1], coulomb_velocity=1e-3)
    expected = 0.1 * qd + robot.coulomb * np.tanh(qd / 1e-3)
    np.testing.assert_allclose(smooth.friction_torque(qd), expected, rtol=1e-14)
    q = np.zeros(4)
    qdd = np.array([1.0, 2.0, -1.0, 0.5])
    np.testing.assert_allclose(smooth.inverse_dynamics(q, qd, qdd), smooth.rnea(q, qd, qdd) + expected, rtol=1e-14)


@pytest.mark.parametrize("coulomb_velocity", [0.0, 1e-3])
def test_forward_dynamics_inverts_inverse_dynamics(coulomb_velocity: float) -> None:
    robots = [
        builtin("one-joint"),
        rr_planar_payload(),
        tetis_payload(base=tetis_friction(coulomb_velocity=coulomb_velocity)).with_friction(
            viscous=[0.05, 0.05, 0.02, 0.02]
        ),
    ]
    for robot in robots:
        for q, qd, qdd in _states(robot.nq, 10):
            tau = robot.inverse_dynamics(q, qd, qdd)
            np.testing.assert_allclose(robot.forward_dynamics(q, qd, tau), qdd, rtol=1e-10, atol=1e-9)


def test_out_arguments_are_filled() -> None:
    robot = builtin("tetis")
    q, qd, qdd = _states(4, 1)[0]
    out = np.empty(4)
    res = robot.inverse_dynamics(q, qd, qdd, out=out)
    assert res is out
    np.testing.assert_allclose(out, robot.rnea(q, qd, qdd) + robot.friction_torque(qd))
