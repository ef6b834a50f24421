"""What a run moves along: the robot model, the joint path and the planner, built from the config.

Task-space paths are mapped to joint space on the path grid by inverse kinematics at start-up,
so the control loop works on joints only (no Jacobian in the tick).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from controller.config import ServiceConfig
from controller.config.bounds import PlanRefusedError, ServicePlanBounds, planner_refusal
from controller.config.planner import build_planner
from controller.planner import PathPlanner, ShortBudgetError, TabulatedPath, Timing
from controller.planner.errors import KernelBuildError, PlannerError
from controller.robot import RobotModel, builtin, dynamic_tables, joint_path_from_task, load_urdf
from controller.ros2.robot import joint_names_problem

logger = logging.getLogger("ebplan.service")

F64 = npt.NDArray[np.float64]


class MotionError(ValueError):
    """The path or robot of the configuration cannot be planned (the message names the field)."""


@dataclass(frozen=True)
class Motion:
    """The robot model, the tabulated joint path, the planner on it and the path's first point."""

    robot: RobotModel
    joint_path: TabulatedPath
    planner: PathPlanner
    q_start: F64  #: f(0) [rad], where the robot must be when the run starts

    @property
    def joints(self) -> int:
        return self.robot.nq


def build_motion(cfg: ServiceConfig) -> Motion:
    """Robot model → joint path (IK for task paths) → planner tables. Raises MotionError.

    ``planner.timing = "optimal"``: the planner gets the joint limits (``[limits]`` over the robot's
    built-in ones, the speed capped at ``control.max_joint_velocity_rad_s``) and makes its cold plan
    for the initial budget here, before anything moves; a budget below the least energy under
    ``planner.short_budget = "refuse"`` is a MotionError naming the least energy in the budget's unit.

    Before any table: the plan's bounds (:mod:`controller.config.bounds`: length within
    ``loops.max_duration_s``, memory, preparation time), again with the joint path of a task path
    and with the optimal timing's cold plan; every refusal of the planner is a MotionError too."""
    try:
        bounds = ServicePlanBounds.of(cfg)
        bounds.refuse(cfg.path, "path")
        return _build_motion(cfg, bounds)
    except (PlannerError, PlanRefusedError) as exc:
        if isinstance(exc, KernelBuildError):  # the kernel did not compile: not the configuration's fault
            raise
        raise MotionError(planner_refusal(exc)) from None


def _build_motion(cfg: ServiceConfig, bounds: ServicePlanBounds) -> Motion:
    robot, joint_path = robot_and_joint_path(cfg)
    bounds.refuse_joint_path(joint_path)
    n = robot.nq
    optimal = cfg.planner.timing == "optimal"
    limits = cfg.limits.resolve(cfg.robot.model if not cfg.robot.urdf else robot.name, n) if optimal else None
    if limits is not None and cfg.control.max_joint_velocity_rad_s > 0:
        # a setpoint faster than the command clamp cannot be followed: the plan keeps below it
        limits = limits.replaced(velocity=np.minimum(limits.velocity, cfg.control.max_joint_velocity_rad_s).tolist())
    torque = limits is not None and bool(np.any(np.isfinite(limits.torque)))
    dynamic = (
        dynamic_tables(robot, joint_path, **cfg.planner.energy.table_options())
        if cfg.planner.energy_model == "dynamic" or torque
        else None
    )
    budget = cfg.budget.initial / cfg.budget.measured_per_model  # planner units
    try:
        planner = build_planner(
            cfg.planner,
            joint_path,
            cfg.lifted.build(),
            dynamic=dynamic,
            limits=limits,
            budget=budget,
            max_duration_s=cfg.loops.max_duration_s,  # a jerk limit the path cannot finish within is refused
        )
    except ShortBudgetError as exc:
        unit = budget_unit(cfg)
        mpm = cfg.budget.measured_per_model
        raise MotionError(
            f"budget.initial = {cfg.budget.initial:.6g} {unit} is below the least energy the path needs "
            f"within the limits, {exc.least_energy * mpm:.6g} {unit} (planner.short_budget = "
            f'"refuse"): not starting'
        ) from None
    planned = planner.summary().get("optimal")  # what the timing planned before moving (the optimal's)
    if planned is not None:
        bounds.refuse_plan_time(planned["planned_time_s"], planned["planned_binding"])
        logger.info(
            "optimal timing: %.3f s to rest at s = 1 planned, %s binding",
            planned["planned_time_s"],
            planned["planned_binding"],
        )
    q_start = joint_path.values([0.0], order=0)[0, 0].copy()
    return Motion(robot=robot, joint_path=joint_path, planner=planner, q_start=q_start)


def budget_unit(cfg: ServiceConfig) -> str:
    """The unit of the budget source's numbers (``budget.initial``)."""
    b = cfg.budget
    if b.source == "currents":
        return "A·rad"
    if b.source == "reservoir":
        return "J"
    return "planner units" if b.measured_per_model == 1.0 else "units (model × measured_per_model)"


def robot_and_joint_path(cfg: ServiceConfig) -> tuple[RobotModel, TabulatedPath]:
    """The robot model and the tabulated joint path of a configuration (IK for task paths; no
    planner tables: what a viewer needs to draw the end effector). Raises MotionError."""
    robot = load_urdf(cfg.robot.urdf) if cfg.robot.urdf else builtin(cfg.robot.model)
    problem = joint_names_problem([str(name) for name in list(robot.pin_model.names)[1:]])
    if problem is not None:  # the telemetry, the trace labels and the ROS 2 topics name every joint
        raise MotionError(f"robot.{'urdf' if cfg.robot.urdf else 'model'}: {problem}")
    n = len(cfg.drives.axes)
    if robot.nq != n:
        raise MotionError(f"drives.axes: {n} axes configured but robot {robot.name!r} has {robot.nq} joints")
    path = cfg.path.build()
    if path.space == "task":
        seed = cfg.robot.q_seed or [0.0] * n
        p0 = path.values([0.0], order=0)[0, 0]
        q_start, residual = robot.inverse_kinematics(p0, seed)
        if float(np.max(np.abs(residual))) > 1e-6:
            raise MotionError(f"path: the start {p0.tolist()} is out of reach (IK residual {residual.tolist()})")
        joint_path, worst = joint_path_from_task(robot, path, q_start, grid_n=cfg.path.grid_n or 2049)
        logger.info("task path mapped to joints (worst IK residual %.2e)", worst)
    else:
        joint_path = path.tabulate(cfg.path.grid_n)
    return robot, joint_path


def restart(planner: Timing, cfg: ServiceConfig, budget: float | None = None) -> None:
    """Restarts a run's planner at the path start at ``budget`` (planner units; default the
    configured initial budget): the thesis timing at ``planner.v0``, the optimal timing with its cold
    plan. Raises MotionError when the budget is below the least energy under policy refuse, or the
    plan cannot be made or run within ``loops.max_duration_s``."""
    units = cfg.budget.initial / cfg.budget.measured_per_model if budget is None else budget
    try:
        planner.restart(units)
        planned = planner.summary().get("optimal")  # a plan made before moving (the optimal's)
        if planned is not None:
            ServicePlanBounds.of(cfg).refuse_plan_time(planned["planned_time_s"], planned["planned_binding"])
    except ShortBudgetError as exc:
        unit = budget_unit(cfg)
        raise MotionError(
            f"the budget {units * cfg.budget.measured_per_model:.6g} {unit} is below the least "
            f"energy the path needs within the limits, "
            f"{exc.least_energy * cfg.budget.measured_per_model:.6g} {unit}"
        ) from None
    except (PlannerError, PlanRefusedError) as exc:
        raise MotionError(planner_refusal(exc)) from None
