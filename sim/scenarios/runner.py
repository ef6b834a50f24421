"""Closed-loop scenario runner: planner + controller + plant + budget meter, and ``ebplan sim``.

``run_scenario(cfg)`` runs one :class:`ScenarioConfig` and returns a :class:`Result` (per-tick
trace columns and a summary). ``main(argv)`` is the ``ebplan sim`` command:

    ebplan sim SCENARIO [--variant NAME] [--set dotted.key=value ...] [--out DIR] [--plot]

Per control tick k (period Δt):
 1. ``status = planner.step(max(budget, 0))`` gives the setpoint ``f(s_k), f'ṡ, f''ṡ²+f's̈``;
 2. the controller turns it and the measured plant state into a torque (joint plant) or a
    joint velocity command (kinematic plant), held over the tick;
 3. the plant advances Δt; the meter reads the tick, ``budget -= reading / measured_per_model``;
    with ``planner.model_correction = "online"`` the planner is given ``budget / κ``, κ the
    measured-over-model energy of the executed ticks (controller.planner.correction);
 4. disturbances fire (``s`` first reaching ``at_s`` or ``t`` reaching ``at_t``: that fraction of
    the remaining budget is removed);
 5. one trace row is recorded (state after the tick, setpoint of the tick).
The run ends when the planner reports FINISHED or an error, or at ``run.max_time_s``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from typing import Any

import numpy as np
import numpy.typing as npt

from controller.config.bounds import plan_samples_problem
from controller.config.planner import build_planner
from controller.planner import (
    GeometricPath,
    OptimalPlanner,
    PathPlanner,
    ShortBudgetError,
    StepStatus,
)
from controller.robot import RobotModel, TaskSpec, builtin, rr_planar_payload, tetis_friction, tetis_payload
from controller.robot.limits import JointLimits
from controller.service.guard import GuardCode, GuardLimits, SetpointGuard, start_check
from controller.service.results import optimal_outcome
from controller.trace import TraceSchema
from controller.views.mcap_file import versions
from sim.plants import BudgetMeter, ComputedTorquePD, JointPlant, KinematicController, KinematicPlant
from sim.scenarios.config import (
    ROBOT_JOINTS,
    ScenarioConfig,
    ScenarioError,
    load_scenario,
    scenario_bounds,
    scenario_problems,
)

F64 = npt.NDArray[np.float64]

__all__ = [
    "Result",
    "build_path",
    "build_plant_model",
    "main",
    "run_scenario",
    "scenario_limits",
    "scenario_planner",
    "write_outputs",
]


@dataclass
class Result:
    """A finished run: ``trace`` columns (one value per control tick) and the ``summary``."""

    config: ScenarioConfig
    trace: dict[str, F64]
    summary: dict[str, Any]
    columns: list[str] = field(default_factory=list)


# ---------------------------------------------------------------------------------- building
def build_path(cfg: ScenarioConfig) -> GeometricPath:
    """The planner path of the scenario."""
    return cfg.path.build()


def _with_payload(cfg: ScenarioConfig) -> RobotModel:
    """The nominal built-in robot with the scenario's payload (mass / inertia) added."""
    pc = cfg.plant
    if pc.robot == "rr-planar":
        return (
            rr_planar_payload(pc.payload_kg, pc.payload_inertia_zz)
            if (pc.payload_kg or pc.payload_inertia_zz)
            else builtin("rr-planar")
        )
    if pc.robot == "tetis":
        return tetis_payload(pc.payload_kg) if pc.payload_kg else builtin("tetis")
    robot = builtin(pc.robot)
    return robot.with_payload(pc.payload_kg, (0.0, 0.0, 0.0)) if pc.payload_kg else robot


def build_plant_model(cfg: ScenarioConfig) -> RobotModel:
    """The *true* robot: the nominal built-in with the scenario's unmodelled payload / friction."""
    pc = cfg.plant
    robot = _with_payload(cfg)
    if pc.robot == "tetis" and pc.coulomb_fraction:
        robot = tetis_friction(pc.coulomb_fraction, base=robot, coulomb_velocity=pc.coulomb_velocity)
    return robot


def _current_scale(cfg: ScenarioConfig, n: int) -> F64 | None:
    d = cfg.drive
    if not d.kt:
        return None
    if len(d.kt) != n or len(d.gear) != n:
        raise ScenarioError(f"drive.kt / drive.gear: need {n} entries each")
    scale: F64 = 1.0 / (np.asarray(d.kt, dtype=float) * np.asarray(d.gear, dtype=float))
    return scale


def energy_model_robot(cfg: ScenarioConfig) -> RobotModel:
    """The robot the ``dynamic`` energy model tabulates: the nominal model, plus the plant's payload
    when ``energy_tables_payload`` and its Coulomb friction when ``energy_tables_friction`` (the
    controller's computed torque always uses the nominal model)."""
    pc = cfg.plant
    robot = _with_payload(cfg) if cfg.energy_tables_payload else builtin(pc.robot)
    if cfg.energy_tables_friction and pc.coulomb_fraction and pc.robot == "tetis":
        return tetis_friction(pc.coulomb_fraction, base=robot, coulomb_velocity=pc.coulomb_velocity)
    return robot


def scenario_limits(cfg: ScenarioConfig) -> JointLimits:
    """The joint limits of the scenario's robot: its built-in ones with ``[limits]`` overlaid."""
    return cfg.limits.resolve(cfg.plant.robot, ROBOT_JOINTS[cfg.plant.robot])


def _planner(cfg: ScenarioConfig, path: GeometricPath, budget: float = math.nan) -> PathPlanner:
    problems = scenario_problems(cfg, scenario_limits(cfg))  # before any table (a copy skips validation)
    if problems:
        raise ScenarioError("; ".join(problems))
    optimal = cfg.planner.timing == "optimal"
    limits = scenario_limits(cfg) if optimal else None
    torque_limited = limits is not None and bool(np.any(np.isfinite(limits.torque)))
    if cfg.planner.energy_model == "dynamic" or torque_limited:
        from controller.robot.tables import dynamic_tables

        if path.space != "joint":
            raise ScenarioError('planner.energy_model: "dynamic" (and torque limits) need a joint-space path')
        tab = path.tabulate(cfg.path.grid_n)
        copper = cfg.planner.energy.copper
        if copper is not None and len(copper.resistance_ohm) != path.dim:
            raise ScenarioError(f"planner.energy.copper: need {path.dim} entries per list (one per joint)")
        tables = dynamic_tables(energy_model_robot(cfg), tab, source=path, **cfg.planner.energy.table_options())
        try:
            return build_planner(cfg.planner, tab, cfg.lifted.build(), dynamic=tables, limits=limits, budget=budget)
        except ShortBudgetError as exc:
            raise ScenarioError(f'planner.short_budget = "refuse": {exc}') from None
    try:
        return build_planner(
            cfg.planner, path, cfg.lifted.build(), grid_n=cfg.path.grid_n, limits=limits, budget=budget
        )
    except ShortBudgetError as exc:
        raise ScenarioError(f'planner.short_budget = "refuse": {exc}') from None


def scenario_planner(cfg: ScenarioConfig, budget: float = math.nan) -> PathPlanner:
    """The planner of a scenario as ``ebplan sim`` builds it (the optimal timing's cold plan for
    ``budget``, planner units)."""
    return _planner(cfg, build_path(cfg), budget)


# ---------------------------------------------------------------------------------- running
def run_scenario(cfg: ScenarioConfig, progress: Callable[[float], None] | None = None) -> Result:
    """Runs one scenario in closed loop (pure: no I/O; ``progress(s)`` is called now and then)."""
    from controller.planner.errors import PlannerError

    ratio = cfg.budget.measured_per_model
    calibration: dict[str, float] | None = None
    if cfg.budget.calibrate and cfg.budget.meter != "model":
        ref = cfg.model_copy(
            update={"budget": cfg.budget.model_copy(update={"meter": "model", "calibrate": False, "disturbances": []})}
        )
        ref_res = run_scenario(ref)
        tot = ref_res.summary["meter_totals"]
        ratio = tot[cfg.budget.meter] / tot["model"]
        calibration = {
            "reference_model_energy": tot["model"],
            "reference_meter_energy": tot[cfg.budget.meter],
            "ratio": ratio,
        }
    try:
        return _run(cfg, ratio, calibration, progress)
    except PlannerError as exc:
        raise ScenarioError(str(exc)) from None


def _run(
    cfg: ScenarioConfig, ratio: float, calibration: dict[str, float] | None, progress: Callable[[float], None] | None
) -> Result:
    path = build_path(cfg)
    nominal = builtin(cfg.plant.robot)
    true_model = build_plant_model(cfg)
    n = nominal.nq
    dim = path.dim
    kinematic = cfg.plant.kind == "kinematic"
    continuous = not kinematic and cfg.controller.torque_update == "continuous"
    if kinematic and dim != nominal.task_dim:
        raise ScenarioError(
            f"path: task-space path has {dim} entries, the {cfg.plant.robot} task vector has {nominal.task_dim}"
        )
    if not kinematic and dim != n:
        raise ScenarioError(f"path: joint path has {dim} entries, {cfg.plant.robot} has {n} joints")
    planner = _planner(cfg, path, cfg.budget.initial)
    optimal = isinstance(planner, OptimalPlanner)
    if isinstance(planner, OptimalPlanner):  # before the start check samples the plan
        big = plan_samples_problem(planner.cold_plan.time, cfg.lifted.dt_s, n, scenario_bounds(cfg))
        if big:
            raise ScenarioError(big)
    guard = _guard(cfg, n, kinematic)
    if guard is not None and cfg.guard.start_check:
        verdict = start_check(planner, cfg.budget.initial, guard.limits, None if kinematic else planner.path)
        if not verdict.ok:
            raise ScenarioError(f"guard: budget.initial = {cfg.budget.initial:g}: {verdict.problem}")
    jerk_path = planner.path if continuous and cfg.controller.setpoint_extrapolation == "cubic" else None
    jerk_row, jerk_input = planner.lifted.a_z[2], float(planner.lifted.b_z[2])
    tau_limit = scenario_limits(cfg).torque if optimal else None
    peak_torque = np.zeros(n)
    dt = cfg.lifted.dt_s
    f0 = path.values([0.0], order=0)[0, 0]
    scale = _current_scale(cfg, n)

    # initial joint configuration
    if cfg.plant.q0 is not None:
        if len(cfg.plant.q0) != n:
            raise ScenarioError(f"plant.q0: need {n} entries")
        q0 = np.asarray(cfg.plant.q0, dtype=float)
    elif kinematic:
        guess = np.asarray(cfg.plant.q0_guess if cfg.plant.q0_guess else np.zeros(n), dtype=float)
        target = f0 + (np.asarray(cfg.plant.start_offset) if cfg.plant.start_offset else 0.0)
        q0, res = nominal.inverse_kinematics(target, guess)
        if float(np.max(np.abs(res))) > 1e-6:
            raise ScenarioError(f"plant.q0_guess: IK of the start {target} did not converge")
    else:
        q0 = np.array(f0)
    ctl_j: ComputedTorquePD | None = None
    ctl_k: KinematicController | None = None
    plant: JointPlant | KinematicPlant
    if kinematic:
        ctl_k = KinematicController(nominal, cfg.controller.k, cfg.controller.jacobian_inverse)
        plant = KinematicPlant(true_model, q0, cfg.plant.velocity_lag_s, current_scale=scale)
    else:
        ctl_j = ComputedTorquePD(nominal, cfg.controller.kp, cfg.controller.kd)
        plant = JointPlant(true_model, q0, current_scale=scale, rtol=cfg.plant.rtol, atol=cfg.plant.atol)
    meter = BudgetMeter(cfg.budget.meter, cfg.planner.energy_sum, dt, cfg.budget.sd_floor)
    totals = {"model": 0.0, "plant-linearized": 0.0, "plant-work": 0.0, "currents": 0.0}
    lin_meter = BudgetMeter("plant-linearized", cfg.planner.energy_sum, dt, cfg.budget.sd_floor)

    def path_coords(q: F64, qd: F64) -> tuple[F64, F64]:
        if kinematic:
            return nominal.task(q), nominal.task_jacobian(q) @ qd
        return q.copy(), qd.copy()

    budget0 = cfg.budget.initial
    budget = budget0
    correction = cfg.planner.correction(budget0)
    fired = [False] * len(cfg.budget.disturbances)
    v_at_drop: list[float] = []
    drop_ticks: list[int] = []
    schema = TraceSchema(joints=n, task=nominal.task_dim)
    rows: list[list[float]] = []  # one row per tick, in schema order
    errors: list[F64] = []  # x_d − x per path component (joints, or task entries), for the summary
    meter_used = 0.0
    pos_idx = list(range(min(3, dim))) if kinematic else list(range(dim))
    status = int(StepStatus.OK)
    predictions = 0
    last_pred: dict[str, float] = {}
    x, xd = path_coords(plant.q, plant.qd)
    t = 0.0
    max_ticks = math.ceil(cfg.run.max_time_s / dt)
    next_report = 0.0
    guard_code = 0
    for _ in range(max_ticks):
        status = planner.step(max(budget if correction is None else correction.planner_budget(budget), 0.0))
        if guard is not None and status in (StepStatus.FINISHED, StepStatus.STOPPED):  # the step onto the end
            guard_code = guard.check_path_speed(planner.out.s, planner.out.sd, stopping=True)  # must be a real one
        if status < 0 or status in (StepStatus.FINISHED, StepStatus.STOPPED):
            break
        out = planner.out
        if status == StepStatus.PREDICTED:
            predictions += 1
        sp_q, sp_qd, sp_qdd = out.q.copy(), out.qd.copy(), out.qdd.copy()
        if ctl_k is not None:
            cmd, _p = ctl_k.command(plant.q, sp_q, sp_qd)
        else:
            assert ctl_j is not None
            cmd = ctl_j.torque(plant.q, plant.qd, sp_q, sp_qd, sp_qdd)
        if guard is not None:  # before the command reaches the plant
            guard_code = (
                guard.check_path_speed(out.s, out.sd) or guard.check_command(np.asarray(cmd, dtype=float))
                if kinematic
                else guard.check_setpoint(sp_q, sp_qd, sp_qdd, out.s, out.sd)
            )
            if guard_code:
                break
        if continuous:
            assert isinstance(plant, JointPlant)
            assert ctl_j is not None
            jerk = None
            if jerk_path is not None:
                # the planned jerk: f3 sd^3 + 3 f2 sd sdd + f1 s3, with s3 = (A_z z + B_z v)[2] at
                # the tick start (f1..f3 the path's derivatives in s)
                f = jerk_path.values([min(out.s, 1.0)], order=3)[:, 0]
                s3 = (
                    planner.path_jerk()
                    if isinstance(planner, OptimalPlanner)
                    else float(jerk_row @ np.array([out.s, out.sd, out.sdd])) + jerk_input * out.v
                )
                jerk = f[3] * out.sd**3 + 3.0 * f[2] * out.sd * out.sdd + f[1] * s3
            tick = plant.advance_continuous(ctl_j, sp_q, sp_qd, sp_qdd, dt, jerk)
        else:
            tick = plant.advance(cmd, dt)
        t += dt
        if optimal and not kinematic:
            np.maximum(peak_torque, np.abs(tick.command), out=peak_torque)
        x_new, xd_new = path_coords(plant.q, plant.qd)
        reading = meter.reading(
            model_tick=out.energy_tick,
            sd=out.sd,
            x_prev=x,
            x_next=x_new,
            xd_prev=xd,
            xd_next=xd_new,
            work_j=tick.work_j,
            current_energy=tick.current_energy,
        )
        totals["model"] += out.energy_tick
        totals["plant-linearized"] += lin_meter.reading(
            model_tick=out.energy_tick,
            sd=out.sd,
            x_prev=x,
            x_next=x_new,
            xd_prev=xd,
            xd_next=xd_new,
            work_j=tick.work_j,
            current_energy=tick.current_energy,
        )
        totals["plant-work"] += tick.work_j
        totals["currents"] += tick.current_energy
        budget -= reading / ratio
        if correction is not None:
            correction.observe(out.energy_tick, reading / ratio)
        for i, d in enumerate(cfg.budget.disturbances):
            if not fired[i] and ((d.at_s is not None and out.s >= d.at_s) or (d.at_t is not None and t >= d.at_t)):
                fired[i] = True
                v_at_drop.append(out.v)
                drop_ticks.append(len(rows))
                budget -= d.drop_fraction * max(budget, 0.0)
        x, xd = x_new, xd_new
        err = sp_q - x
        if guard is not None:  # the tracking error after the tick, and the joints within their limits
            guard_code = guard.check_position(np.asarray(plant.q, dtype=float)) or guard.check_error(
                np.asarray(err[pos_idx], dtype=float)
            )
        meter_used += reading
        nan = math.nan
        row = [
            t,
            out.s,
            out.sd,
            out.sdd,
            out.v,
            budget,
            out.raw.pred.e,
            float(status),
            float(out.raw.flags),
            out.energy_tick,
            reading / ratio,
            meter_used,
            float(np.max(np.abs(err[pos_idx]))),
        ]
        cmd_now = tick.command
        for i in range(n):
            row += [
                plant.q[i],
                nan if kinematic else sp_q[i],
                plant.qd[i],
                nan if kinematic else sp_qd[i],
                cmd_now[i] if kinematic else nan,
                nan if kinematic else cmd_now[i],
                nan,
            ]
        p_now, p_ref = (x, sp_q) if kinematic else (nominal.task(plant.q), nominal.task(sp_q))
        for i in range(schema.task):
            row += [p_now[i], p_ref[i]]
        rows.append(row)
        errors.append(err)
        if status == StepStatus.PREDICTED or predictions == 0:
            pr = out.prediction()
            last_pred = {"J": pr.J, "e": pr.e, "dJ": pr.dJ, "m": float(pr.m)}
        if progress is not None and out.s >= next_report:
            progress(out.s)
            next_report = out.s + 0.01
        if guard_code or out.s >= cfg.run.max_s:
            break
    if progress is not None:
        progress(1.0)

    cols = schema.columns
    data = np.asarray(rows, dtype=float).reshape(-1, len(cols))
    trace: dict[str, F64] = {c: data[:, j] for j, c in enumerate(cols)}
    err_arr = np.asarray(errors, dtype=float).reshape(-1, dim)
    summary = _summary(
        cfg,
        trace,
        err_arr,
        budget0,
        budget,
        status,
        predictions,
        last_pred,
        v_at_drop,
        drop_ticks,
        totals,
        ratio,
        calibration,
        kinematic,
        pos_idx,
    )
    summary["model_correction"] = None if correction is None else correction.summary()
    if guard is not None and guard_code:  # a run that did not keep the bounds is not FINISHED
        summary["status"] = f"GUARD_{GuardCode(guard_code).name}"
        summary["finished"] = False
        summary["guard"] = guard.message()
    else:
        summary["guard"] = None
    if isinstance(planner, OptimalPlanner):
        summary["optimal"] = _optimal_summary(planner, status, peak_torque if not kinematic else None, tau_limit)
    return Result(config=cfg, trace=trace, summary=summary, columns=cols)


def _guard(cfg: ScenarioConfig, n: int, kinematic: bool) -> SetpointGuard | None:
    """The scenario's setpoint guard (the service's, :mod:`controller.service.guard`): joint limits
    from ``[limits]`` over the robot's built-in ones; the tracking error in rad (joint paths) or
    mm (task paths, the position components)."""
    if not cfg.guard.enabled:
        return None
    g = cfg.guard
    limits = GuardLimits.of(
        cfg.limits.resolve(cfg.plant.robot, n),
        path_speed_step=g.path_speed_step_max,
        tracking_error=g.tracking_error_mm if kinematic else g.tracking_error_rad,
        dt_s=cfg.lifted.dt_s,
        tracking_unit="mm" if kinematic else "rad",
    )
    return SetpointGuard(limits)


def _optimal_summary(
    planner: OptimalPlanner, status: int, peak_torque: F64 | None, tau_limit: F64 | None
) -> dict[str, Any]:
    """What the optimal timing planned and did: the cold plan, the rest, the binding limit."""
    cold = planner.cold_plan
    out: dict[str, Any] = {
        "time_at_rest_s": planner.time_at_rest,
        "at_rest": planner.finished,
        "stopped_short": status == StepStatus.STOPPED,
        "s_rest": planner.state[0] if planner.finished else None,
        "cold_plan": {
            "status": cold.status.name,
            "time_s": cold.time,
            "energy": cold.energy,
            "least_energy": cold.energy_least if cold.energy_least >= 0 else None,
            "quasi_static_floor": cold.energy_floor_qs,
            "binding": cold.binding,
            "peak_tau_ratio": cold.peak_tau_ratio,
            "peak_joint_speed_rad_s": cold.peak_velocity,
            "iterations": cold.iterations,
        },
        "last_plan": {
            "status": planner.last_plan.status.name,
            "binding": planner.last_plan.binding,
            "least_energy": planner.least_energy if planner.least_energy >= 0 else None,
        },
        "binding": planner.binding,
    }
    if peak_torque is not None and tau_limit is not None and bool(np.any(np.isfinite(tau_limit))):
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(np.isfinite(tau_limit), peak_torque / tau_limit, 0.0)
        out["peak_torque_commanded_nm"] = peak_torque.tolist()
        out["peak_torque_ratio_commanded"] = float(np.max(ratio))
    return out


def _summary(
    cfg: ScenarioConfig,
    tr: dict[str, F64],
    err: F64,
    budget0: float,
    budget: float,
    status: int,
    predictions: int,
    last_pred: dict[str, float],
    v_at_drop: list[float],
    drop_ticks: list[int],
    totals: dict[str, float],
    ratio: float,
    calibration: dict[str, float] | None,
    kinematic: bool,
    pos_idx: list[int],
) -> dict[str, Any]:
    t = tr["t"]
    v = tr["v"]
    s = tr["s"]
    n_ticks = int(t.size)
    settled = s >= 0.05
    max_err = np.max(np.abs(err), axis=0) if n_ticks else np.zeros(err.shape[1])
    max_err_settled = np.max(np.abs(err[settled]), axis=0) if np.any(settled) else max_err
    # v plateaus: the value held just before each disturbance, and the final value.
    plateaus = [*v_at_drop, float(v[-1]) if n_ticks else math.nan]
    # time for v to come within 1 % of its first plateau
    settle_t = math.nan
    if n_ticks:
        target = plateaus[0]
        first_drop = drop_ticks[0] if drop_ticks else n_ticks
        window = v[:first_drop]
        outside = np.flatnonzero(np.abs(window - target) > 0.01 * abs(target))
        settle_t = (
            float(t[outside[-1] + 1])
            if outside.size and outside[-1] + 1 < window.size
            else (float(t[0]) if not outside.size else math.nan)
        )
    unit = "mm" if kinematic else "rad"
    summary: dict[str, Any] = {
        "scenario": cfg.name,
        "status": StepStatus(status).name if status in StepStatus._value2member_map_ else status,
        "finished": status == StepStatus.FINISHED,
        "ticks": n_ticks,
        "duration_s": float(t[-1]) if n_ticks else 0.0,
        "s_final": float(s[-1]) if n_ticks else 0.0,
        "budget_initial": budget0,
        "budget_left": budget,
        "budget_left_fraction": budget / budget0,
        "energy_used": float(np.sum(tr["meter_tick"])) if n_ticks else 0.0,
        "meter": cfg.budget.meter,
        "measured_per_model": ratio,
        "calibration": calibration,
        "v0": cfg.planner.v0,
        "v_final": float(v[-1]) if n_ticks else math.nan,
        "v_plateaus": plateaus,
        "v_at_s_half": float(v[int(np.argmax(s >= 0.5))]) if n_ticks and s[-1] >= 0.5 else math.nan,
        "v_settle_s": settle_t,
        "predictions": predictions,
        "last_prediction": last_pred,
        "error_unit": unit,
        "budget_unit": "J" if cfg.planner.energy_model == "dynamic" else "planner unit",
        "task_units": task_units(builtin(cfg.plant.robot).task_spec),
        "max_tracking_error": float(np.max(max_err[pos_idx])) if n_ticks else 0.0,
        "max_tracking_error_components": [float(x) for x in max_err],
        "max_tracking_error_settled": float(np.max(max_err_settled[pos_idx])) if n_ticks else 0.0,
        "max_tracking_error_settled_components": [float(x) for x in max_err_settled],
        "mechanical_work_j": totals["plant-work"],
        "current_energy": totals["currents"],
        "meter_totals": totals,
        "reported": dict(cfg.reported),
        "versions": versions(),
    }
    if not kinematic:
        summary["max_tracking_error_deg"] = [float(np.degrees(x)) for x in max_err]
        summary["max_tracking_error_settled_deg"] = [float(np.degrees(x)) for x in max_err_settled]
    return summary


def task_units(spec: TaskSpec) -> list[str]:
    """The units of the task components x1 … xm: lengths (m or mm, by the spec's scale), then the angle."""
    length = "mm" if spec.scale == 1000.0 else "m" if spec.scale == 1.0 else f"{1 / spec.scale:g} m"
    return [length] * len(spec.axes) + (["rad"] if spec.angle_joints else [])


# ---------------------------------------------------------------------------------- output
def _jsonable(x: Any) -> Any:
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    return x


def write_outputs(result: Result, out_dir: FsPath, plot: bool = False) -> list[FsPath]:
    """Writes ``trace.csv``, ``summary.json`` (and the PNGs with ``plot``); returns the paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    trace_path = out_dir / "trace.csv"
    cols = result.columns
    data = np.column_stack([result.trace[c] for c in cols]) if cols else np.zeros((0, 0))
    with trace_path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for row in data:
            w.writerow([f"{x:.10g}" for x in row])
    written.append(trace_path)
    summary_path = out_dir / "summary.json"
    summary_path.write_text(json.dumps(_jsonable(result.summary), indent=2, allow_nan=False) + "\n", encoding="utf-8")
    written.append(summary_path)
    written.append(write_run_file(result, out_dir, data))
    if plot:
        from sim.scenarios.plots import plot_result

        written.extend(plot_result(result, out_dir))
    return written


def write_run_file(result: Result, out_dir: FsPath, data: F64) -> FsPath:
    """``run.mcap``: the trace as recording channels, the scenario's effective config, versions
    (:mod:`controller.views.run_file`); the robot's end effector from the joint setpoints."""
    from controller.views.channels import REFERENCE_POINTS, TaskView
    from controller.views.run_file import RUN_MCAP, RunInfo, write_run_mcap

    cfg = result.config
    robot = builtin(cfg.plant.robot)
    n = robot.nq
    task = None
    ref = (
        np.column_stack([result.trace[f"q{i}_d"] for i in range(1, n + 1)])
        if all(f"q{i}_d" in result.trace for i in range(1, n + 1))
        else None
    )
    if ref is not None and np.all(np.isfinite(ref)) and len(ref) > 1:
        pick = np.linspace(0, len(ref) - 1, min(REFERENCE_POINTS, len(ref))).astype(int)
        task = TaskView(
            placement=lambda q: np.asarray(robot.frame_placement(np.asarray(q, dtype=np.float64))),
            reference_q=ref[pick],
        )
    info = RunInfo(
        run_id=out_dir.name,
        kind="sim",
        robot_id=cfg.plant.robot,
        config_json=cfg.model_dump_json(),
        energy_unit=str(result.summary.get("budget_unit", "planner unit")),
        extra={"scenario": cfg.name},
    )
    path = out_dir / RUN_MCAP
    write_run_mcap(path, result.columns, data, info, task, summary=_jsonable(result.summary))
    return path


def _check_writable(out_dir: FsPath) -> None:
    """``out_dir`` exists (created) and takes a file; ScenarioError naming it otherwise."""
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        probe = out_dir / ".ebplan-write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise ScenarioError(f"--out {out_dir}: not a writable directory: {exc.strerror or exc}") from None


def _progress(stream: Any) -> Callable[[float], None]:
    """``s`` as a bar redrawn in place on a terminal; a plain line every 5 s into a pipe or the journal."""
    from controller.progress import Progress, bar

    progress = Progress(stream)

    def show(s: float) -> None:
        if s >= 1.0:
            progress.done(f"{bar(1.0)} s = 1.000")
        else:
            progress.update(f"{bar(s)} s = {s:5.3f}")

    return show


def scenario_list() -> str:
    """The built-in scenarios, their variants and what they are (``ebplan sim --list``)."""
    from sim.scenarios.config import builtin_scenarios, variants_of

    lines = []
    for name in builtin_scenarios():
        cfg = load_scenario(name)
        desc = " ".join(str(cfg.description).split())
        lines.append(f"{name:16} {desc[:100]}{'…' if len(desc) > 100 else ''}")
        variants = variants_of(name)
        lines.append(f"{'':16} variants: {', '.join(variants) if variants else 'none'}")
    return "\n".join(lines) + "\n"


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """The options of ``ebplan sim`` (on the parser the CLI gives)."""
    ap.add_argument(
        "scenario",
        nargs="?",
        metavar="SCENARIO",
        help="a built-in scenario (ebplan sim --list) or a scenario .toml file",
    )
    ap.add_argument("--list", action="store_true", help="list the built-in scenarios and their variants, then exit")
    ap.add_argument("--variant", default=None, help="a [variants.NAME] table of the scenario (see --list)")
    ap.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario key, the value as TOML (repeatable; docs/config.md)",
    )
    ap.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="output directory: trace.csv, summary.json, run.mcap (default: sim-out/<scenario>)",
    )
    ap.add_argument("--plot", action="store_true", help="also write the figures (PNG; the plot extra)")
    ap.add_argument("--quiet", action="store_true", help="no progress")


def main(argv: Sequence[str] | None = None) -> int:
    """``ebplan sim SCENARIO [--variant V] [--set k=v ...] [--out DIR] [--plot]``; returns the exit code.

    ``argv`` are the arguments after ``sim``. Exit 0 on success, 2 on a bad scenario or override,
    1 when the planner ended in an error status.
    """
    ap = argparse.ArgumentParser(prog="ebplan sim", description="Run a thesis scenario in closed loop.")
    add_arguments(ap)
    try:
        args = ap.parse_args(list(sys.argv[1:] if argv is None else argv))
    except SystemExit as exc:
        return int(exc.code) if isinstance(exc.code, int) else 2
    return run(args)


def run(args: argparse.Namespace) -> int:
    """``ebplan sim`` with parsed arguments (:func:`add_arguments`)."""
    if args.list:
        sys.stdout.write(scenario_list())
        return 0
    if not args.scenario:
        sys.stderr.write("ebplan sim: error: which scenario? one of these (or a .toml file):\n" + scenario_list())
        return 2
    if args.plot:  # before the run, not after it
        from controller.extras import require

        require("matplotlib", "ebplan sim --plot")
    try:
        cfg = load_scenario(args.scenario, args.overrides, variant=args.variant)
        out_dir = FsPath(args.out) if args.out else FsPath("sim-out") / cfg.name.replace("@", "-")
        _check_writable(out_dir)  # before the run, not after it
        result = run_scenario(cfg, None if args.quiet else _progress(sys.stderr))
    except ScenarioError as exc:
        sys.stderr.write(f"ebplan sim: error: {exc}\n")
        return 2
    try:
        paths = write_outputs(result, out_dir, plot=args.plot)
    except OSError as exc:
        sys.stderr.write(f"ebplan sim: error: --out {out_dir}: cannot write the outputs: {exc}\n")
        return 1
    sm = result.summary
    opt = sm.get("optimal")
    plateaus = f"v plateaus {', '.join(f'{x:.4g}' for x in sm['v_plateaus'])}"
    timing = optimal_outcome(opt) if opt else plateaus  # the optimal timing's v is an energy price
    sys.stdout.write(
        f"{cfg.name}: {sm['status']} in {sm['duration_s']:.2f} s, {timing}, "
        f"budget left {sm['budget_left']:.4g} "
        f"({100 * sm['budget_left_fraction']:.3f} %), max error {sm['max_tracking_error']:.4g} "
        f"{sm['error_unit']}\n"
    )
    for p in paths:
        sys.stdout.write(f"  wrote {p}\n")
    if sm.get("guard"):
        sys.stderr.write(f"ebplan sim: stopped by the setpoint guard: {sm['guard']}\n")
    return 0 if sm["status"] in ("FINISHED", "OK", "PREDICTED") else 1
