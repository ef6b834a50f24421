"""Full-dynamics tables: interpolated torque vs Pinocchio RNEA, and the kernel's predicted work."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from controller.planner import (
    FourierPath,
    LiftedSystem,
    PathError,
    Planner,
    PlannerParameterError,
    PlannerParams,
    SinusoidPath,
    SinusoidTerm,
    TabulatedPath,
    thesis_system,
)
from controller.robot import RobotModel, builtin, tetis_friction
from controller.robot.tables import dynamic_tables, path_torque
from controller.robot.task_path import joint_path_from_task

RR_PATH = SinusoidPath([0.0, 0.0], [SinusoidTerm(0, 1.0, 20 * math.pi), SinusoidTerm(1, 1.0, 20 * math.pi, kind="cos")])
TETIS_PATH = FourierPath(
    a0=[0.0, -0.8746, 1.804, -0.9298],
    a=[[0, 0], [0.1957, 0.003245], [0.07579, -0.007746], [-0.2717, 0.004388]],
    b=[[0, 0], [0.1441, -0.02521], [-0.3625, -0.003591], [0.2181, 0.02882]],
    omega=4 * math.pi,
)


def hermite_row(table: np.ndarray, row: int, s: float) -> np.ndarray:
    """Hermite value of table row ``row`` (with its derivative row ``row + 1``) at s."""
    tab = TabulatedPath(np.stack([table[row], table[row + 1], np.zeros_like(table[row]), np.zeros_like(table[row])]))
    return np.asarray(tab.values([s], order=0)[0, 0])


@pytest.mark.parametrize(("robot_name", "path"), [("rr-planar", RR_PATH), ("tetis", TETIS_PATH)])
def test_tabulated_torque_matches_rnea(robot_name: str, path: SinusoidPath | FourierPath) -> None:
    robot = builtin(robot_name)
    if robot_name == "tetis":
        robot = tetis_friction(base=robot).with_friction(viscous=[0.05, 0.05, 0.02, 0.02])
    tab_path = path.tabulate(8193)
    dyn = dynamic_tables(robot, tab_path, source=path)
    rng = np.random.default_rng(3)
    for _ in range(25):
        s, sd, sdd = rng.uniform(0.01, 0.99), rng.uniform(0.01, 0.3), rng.uniform(-0.05, 0.05)
        m, c, g, b = (hermite_row(dyn.table, r, s) for r in (0, 2, 4, 6))
        tau = m * sdd + c * sd * sd + b * sd + g
        f = path.values([s], order=1)[:, 0, :]
        ref = path_torque(robot.with_friction(coulomb_velocity=0.0), path, s, sd, sdd)
        # Coulomb friction is smoothed as tanh(f'/ε) in the table: compare where |f'| ≫ ε
        mask = np.abs(f[1]) > 0.05 * np.max(np.abs(f[1]))
        scale = np.max(np.abs(ref)) + 1e-12
        assert np.max(np.abs(tau - ref)[mask]) / scale < 1e-6


def test_dynamic_prediction_is_the_work_of_the_predicted_motion() -> None:
    robot = builtin("rr-planar")
    lifted = LiftedSystem(*thesis_system(3e-4), 0.01, 60_000)
    tab_path = RR_PATH.tabulate(8193)
    planner = Planner(
        tab_path,
        lifted,
        PlannerParams(mu=1.0, energy_sum="integral"),
        v0=40.0,
        dynamic=dynamic_tables(robot, tab_path, source=RR_PATH),
    )
    pred = planner.predict(40.0)
    z = lifted.simulate([0, 0, 0], 40.0, pred.m - 1)
    work = 0.0
    for s, sd, sdd in z:
        f = RR_PATH.values([s], order=1)[:, 0, :]
        work += float(np.sum(np.abs(f[1] * sd * path_torque(robot, RR_PATH, s, sd, sdd)))) * lifted.dt_s
    assert pytest.approx(work, rel=1e-6) == pred.J


def test_dynamic_derivative_matches_finite_differences() -> None:
    robot = builtin("rr-planar")
    lifted = LiftedSystem(*thesis_system(3e-4), 0.01, 60_000)
    tab_path = RR_PATH.tabulate(4097)
    planner = Planner(
        tab_path,
        lifted,
        PlannerParams(mu=1.0, energy_sum="integral", derivative="fixed-horizon"),
        v0=40.0,
        dynamic=dynamic_tables(robot, tab_path, source=RR_PATH),
    )
    z = (0.2, 0.004, 1e-5)
    h = 1e-7
    plus, minus, mid = planner.predict(40.0 + h, z), planner.predict(40.0 - h, z), planner.predict(40.0, z)
    assert plus.m == minus.m
    assert mid.dJ == pytest.approx((plus.J - minus.J) / (2 * h), rel=1e-5)


def test_task_path_maps_to_joints_and_reports_leaving_the_workspace() -> None:
    robot = builtin("tetis")
    circle = SinusoidPath(
        [500.0, 57.0, -67.0, 0.0],
        [SinusoidTerm(0, 50.0, 4 * math.pi), SinusoidTerm(2, 50.0, 4 * math.pi, kind="cos")],
        space="task",
    )
    q0 = robot.inverse_kinematics(circle.values([0.0], order=0)[0, 0], [0.0, -0.44, 1.8, -1.37])[0]
    joint_path, residual = joint_path_from_task(robot, circle, q0, grid_n=513)
    assert residual < 1e-6
    for s in (0.0, 0.3, 0.77):
        q = joint_path.values([s], order=0)[0, 0]
        assert robot.task(q) == pytest.approx(circle.values([s], order=0)[0, 0], abs=1e-3)
    too_far = SinusoidPath([900.0, 57.0, -67.0, 0.0], [SinusoidTerm(0, 50.0, 4 * math.pi)], space="task")
    with pytest.raises(PathError, match="leaves the workspace"):
        joint_path_from_task(robot, too_far, q0, grid_n=65)


def _tetis_smoothed_friction_planner(derivative: str = "total") -> tuple[Planner, RobotModel]:
    robot = tetis_friction(coulomb_velocity=0.02).with_friction(viscous=[0.05, 0.05, 0.02, 0.02])
    lifted = LiftedSystem(*thesis_system(3e-2), 0.01, 20_000)
    tab_path = TETIS_PATH.tabulate(8193)
    dyn = dynamic_tables(robot, tab_path, source=TETIS_PATH)
    params = PlannerParams(mu=1.0, energy_sum="integral", derivative=derivative)  # type: ignore[arg-type]
    return Planner(tab_path, lifted, params, v0=5.0, dynamic=dyn), robot


def test_smoothed_coulomb_friction_is_predicted_as_the_plant_applies_it() -> None:
    planner, robot = _tetis_smoothed_friction_planner()
    coulomb = planner.kernel_block().tables["coulomb"]
    assert coulomb is not None  # Coulomb moved out of g into the kernel's tanh term
    assert np.all(coulomb > 0)
    rng = np.random.default_rng(5)
    for _ in range(25):
        # slow path speeds too, where tanh(q̇ / v_c) is far from ±1
        s, sd, sdd = rng.uniform(0.01, 0.99), 10 ** rng.uniform(-3.0, -0.5), rng.uniform(-0.05, 0.05)
        f = TETIS_PATH.values([s], order=1)[:, 0, :]
        tau = path_torque(robot, TETIS_PATH, s, sd, sdd)  # rnea + viscous + Tc tanh(q̇ / v_c)
        ref = float(np.sum(np.abs(f[1] * sd * tau))) * 0.01
        assert planner.tick_energy((s, sd, sdd)) == pytest.approx(ref, rel=1e-6)


def test_smoothed_coulomb_derivative_matches_finite_differences() -> None:
    planner, _ = _tetis_smoothed_friction_planner(derivative="fixed-horizon")
    z = (0.3, 0.02, 1e-4)
    h = 1e-6
    plus, minus, mid = planner.predict(5.0 + h, z), planner.predict(5.0 - h, z), planner.predict(5.0, z)
    assert plus.m == minus.m
    assert mid.dJ == pytest.approx((plus.J - minus.J) / (2 * h), rel=1e-5)


def test_a_bad_coulomb_table_names_the_field() -> None:
    planner, robot = _tetis_smoothed_friction_planner()
    dyn = dynamic_tables(robot, planner.path, source=TETIS_PATH)
    with pytest.raises(PlannerParameterError, match=r"energy\.coulomb_velocity"):
        Planner(planner.path, planner.lifted, planner.params, v0=5.0, dynamic=replace(dyn, coulomb_velocity=0.0))
    with pytest.raises(PlannerParameterError, match=r"energy\.coulomb:"):
        Planner(planner.path, planner.lifted, planner.params, v0=5.0, dynamic=replace(dyn, coulomb=-np.ones(4)))
