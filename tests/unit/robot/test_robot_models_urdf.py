"""URDF files: generated from the DH tables, committed, and equal to the DH builds."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from controller.robot import builtin, builtin_urdf, builtin_urdf_path, load_urdf
from controller.robot.builtin import builtin_spec
from controller.robot.urdf_export import URDF_BUILTINS, dh_to_urdf


@pytest.mark.parametrize("name", URDF_BUILTINS)
def test_committed_urdf_is_up_to_date(name: str) -> None:
    assert builtin_urdf_path(name).read_text(encoding="utf-8") == dh_to_urdf(builtin_spec(name))


@pytest.mark.parametrize("name", URDF_BUILTINS)
def test_urdf_and_dh_builds_agree(name: str) -> None:
    dh = builtin(name)
    urdf = builtin_urdf(name)
    assert urdf.nq == dh.nq
    np.testing.assert_array_equal(urdf.armature, dh.armature)
    np.testing.assert_array_equal(urdf.rated_torque, dh.rated_torque)
    np.testing.assert_array_equal(urdf.gravity_acceleration, dh.gravity_acceleration)
    rng = np.random.default_rng(3)
    frames = [f"frame{i + 1}" for i in range(dh.nq)] + ["ee"]
    for _ in range(20):
        q = rng.uniform(-np.pi, np.pi, dh.nq)
        qd = rng.uniform(-2 * np.pi, 2 * np.pi, dh.nq)
        qdd = rng.uniform(-5 * np.pi, 5 * np.pi, dh.nq)
        tau = dh.rnea(q, qd, qdd)
        scale = max(1.0, float(np.abs(tau).max()))
        np.testing.assert_allclose(urdf.rnea(q, qd, qdd), tau, rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(urdf.mass_matrix(q), dh.mass_matrix(q), rtol=0, atol=1e-12)
        for f in frames:
            np.testing.assert_allclose(urdf.frame_placement(q, f), dh.frame_placement(q, f), rtol=0, atol=1e-12)
        np.testing.assert_allclose(urdf.task(q), dh.task(q), rtol=0, atol=1e-12)


def test_load_urdf_reads_friction_and_actuators(tmp_path: Path) -> None:
    spec = builtin_spec("tetis")
    from dataclasses import replace

    links = tuple(replace(link, viscous=0.01 * (i + 1), coulomb=0.1 * (i + 1)) for i, link in enumerate(spec.links))
    path = tmp_path / "t.urdf"
    path.write_text(dh_to_urdf(replace(spec, links=links)), encoding="utf-8")
    robot = load_urdf(path)
    np.testing.assert_allclose(robot.viscous, [0.01, 0.02, 0.03, 0.04])
    np.testing.assert_allclose(robot.coulomb, [0.1, 0.2, 0.3, 0.4])
    np.testing.assert_allclose(robot.armature, [0.067, 0.067, 0.029, 0.029], rtol=1e-12)
    assert robot.name == "tetis"
    assert robot.task_dim == 3  # default task: [x, y, z] of "ee" in metres
