"""The thesis scenarios of ``ebplan sim``: set-up, the run core on a simulated plant, the report.

``run_scenario(cfg)`` builds one :class:`ScenarioConfig`'s planner, plant, command law, meter and
guard around the run core (:class:`controller.service.core.RunCore`, the tick ``ebplan run`` and
the daemon drive the robot with), runs the closed loop in simulated time (:mod:`.loop`) and
returns a :class:`Result` (per-tick trace columns and the summary, a
:class:`~controller.service.summary.SimRunSummary`). ``main(argv)`` is the ``ebplan sim`` command:

    ebplan sim SCENARIO [--variant NAME] [--set dotted.key=value ...] [--out DIR] [--plot]

and writes the run's record through the one writer of every run's files
(:class:`controller.service.record.RunRecord`): ``--out DIR`` is the run's directory (refused if
it holds another run's data), without it a new directory in ``sim-out/<scenario>/``.
"""

from __future__ import annotations

import argparse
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
    PathPlanner,
    ShortBudgetError,
    StepStatus,
)
from controller.robot import RobotModel, TaskSpec, builtin, rr_planar_payload, tetis_friction, tetis_payload
from controller.robot.limits import JointLimits
from controller.service.core import RunCore
from controller.service.guard import GuardCode, GuardLimits, SetpointGuard
from controller.service.record import RecordError, RunRecord
from controller.service.results import optimal_outcome
from controller.service.summary import complete
from controller.service.tick import GUARD_TRIPPED
from controller.trace import TraceSchema
from sim.plants import BudgetMeter, ComputedTorquePD, JointPlant, KinematicController, KinematicPlant
from sim.scenarios.actuator import ComputedTorqueLaw, KinematicLaw, PlantActuator
from sim.scenarios.config import (
    ROBOT_JOINTS,
    ScenarioConfig,
    ScenarioError,
    load_scenario,
    scenario_bounds,
    scenario_problems,
)
from sim.scenarios.loop import SimRun, SimTick, simulate
from sim.scenarios.meter import MeterBudget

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
    n = nominal.nq
    dim = path.dim
    kinematic = cfg.plant.kind == "kinematic"
    if kinematic and dim != nominal.task_dim:
        raise ScenarioError(
            f"path: task-space path has {dim} entries, the {cfg.plant.robot} task vector has {nominal.task_dim}"
        )
    if not kinematic and dim != n:
        raise ScenarioError(f"path: joint path has {dim} entries, {cfg.plant.robot} has {n} joints")
    planner = _planner(cfg, path, cfg.budget.initial)
    planned = planner.summary().get("optimal")  # a plan made before moving (the optimal's)
    if planned is not None:  # before the start check samples it
        big = plan_samples_problem(planned["planned_time_s"], cfg.lifted.dt_s, n, scenario_bounds(cfg))
        if big:
            raise ScenarioError(big)
    core, actuator = _closed_loop(cfg, planner, nominal, ratio)
    if core.tick.guard is not None and cfg.guard.start_check:
        verdict = core.check_start(cfg.budget.initial)
        if verdict is not None and not verdict.ok:
            raise ScenarioError(f"guard: budget.initial = {cfg.budget.initial:g}: {verdict.problem}")
    run = simulate(
        core,
        actuator,
        list(cfg.budget.disturbances),
        max_time_s=cfg.run.max_time_s,
        max_s=cfg.run.max_s,
        progress=progress,
    )
    cols = core.tick.schema.columns
    data = np.array(core.rows)
    trace: dict[str, F64] = {c: data[:, j] for j, c in enumerate(cols)}
    summary = _summary(cfg, core, actuator, run, trace, ratio, calibration, kinematic)
    return Result(config=cfg, trace=trace, summary=summary, columns=cols)


def _closed_loop(
    cfg: ScenarioConfig, planner: PathPlanner, nominal: RobotModel, ratio: float
) -> tuple[RunCore, PlantActuator]:
    """The scenario's run core (its tick on the meter, the command law, the guard, the correction)
    and the plant behind it."""
    n = nominal.nq
    kinematic = cfg.plant.kind == "kinematic"
    continuous = not kinematic and cfg.controller.torque_update == "continuous"
    true_model = build_plant_model(cfg)
    dt = cfg.lifted.dt_s
    scale = _current_scale(cfg, n)
    q0 = _start(cfg, nominal, planner.path, kinematic)
    plant: JointPlant | KinematicPlant
    law: ComputedTorqueLaw | KinematicLaw
    ctl_j: ComputedTorquePD | None = None
    if kinematic:
        law = KinematicLaw(KinematicController(nominal, cfg.controller.k, cfg.controller.jacobian_inverse))
        plant = KinematicPlant(true_model, q0, cfg.plant.velocity_lag_s, current_scale=scale)
    else:
        ctl_j = ComputedTorquePD(nominal, cfg.controller.kp, cfg.controller.kd)
        law = ComputedTorqueLaw(ctl_j)
        plant = JointPlant(true_model, q0, current_scale=scale, rtol=cfg.plant.rtol, atol=cfg.plant.atol)

    def path_coords(q: F64, qd: F64) -> tuple[F64, F64]:
        if kinematic:
            return nominal.task(q), nominal.task_jacobian(q) @ qd
        return q.copy(), qd.copy()

    actuator = PlantActuator(
        plant,
        path_coords,
        dt,
        continuous=ctl_j if continuous else None,
        planner=planner,
        jerk=continuous and cfg.controller.setpoint_extrapolation == "cubic",
        # the torque commanded against the torque limits, where the scenario sets them
        peak_torque=not kinematic and bool(np.any(np.isfinite(scenario_limits(cfg).torque))),
    )
    x0, xd0 = path_coords(plant.q, plant.qd)
    budget = MeterBudget(
        BudgetMeter(cfg.budget.meter, cfg.planner.energy_sum, dt, cfg.budget.sd_floor),
        BudgetMeter("plant-linearized", cfg.planner.energy_sum, dt, cfg.budget.sd_floor),
        cfg.budget.initial,
        ratio,
        planner,
        x0,
        xd0,
    )
    tick = SimTick(
        planner,
        budget,
        law,
        guard=_guard(cfg, n, kinematic),
        correction=cfg.planner.correction(cfg.budget.initial),
        schema=TraceSchema(joints=n, task=nominal.task_dim),
        nominal=nominal,
        task_path=kinematic,
        position=list(range(min(3, planner.dim))) if kinematic else list(range(planner.dim)),
    )
    core = RunCore(
        tick, joint_path=None if kinematic else planner.path, tracking_error_unit="mm" if kinematic else "rad"
    )
    return core, actuator


def _start(cfg: ScenarioConfig, nominal: RobotModel, path: GeometricPath, kinematic: bool) -> F64:
    """The plant's initial joint configuration: ``plant.q0``, or the path's start (IK for a task path)."""
    n = nominal.nq
    f0 = path.values([0.0], order=0)[0, 0]
    if cfg.plant.q0 is not None:
        if len(cfg.plant.q0) != n:
            raise ScenarioError(f"plant.q0: need {n} entries")
        return np.asarray(cfg.plant.q0, dtype=float)
    if kinematic:
        guess = np.asarray(cfg.plant.q0_guess if cfg.plant.q0_guess else np.zeros(n), dtype=float)
        target = f0 + (np.asarray(cfg.plant.start_offset) if cfg.plant.start_offset else 0.0)
        q0, res = nominal.inverse_kinematics(target, guess)
        if float(np.max(np.abs(res))) > 1e-6:
            raise ScenarioError(f"plant.q0_guess: IK of the start {target} did not converge")
        return np.asarray(q0, dtype=float)
    return np.array(f0)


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


def _status_name(run: SimRun, guard: SetpointGuard | None) -> str:
    if run.status == GUARD_TRIPPED and guard is not None:
        return f"GUARD_{GuardCode(guard.code).name}"
    return StepStatus(run.status).name if run.status in StepStatus._value2member_map_ else str(run.status)


def _summary(
    cfg: ScenarioConfig,
    core: RunCore,
    actuator: PlantActuator,
    run: SimRun,
    tr: dict[str, F64],
    ratio: float,
    calibration: dict[str, float] | None,
    kinematic: bool,
) -> dict[str, Any]:
    """The scenario's ``summary.json`` figures (:class:`~controller.service.summary.SimRunSummary`)."""
    guard = core.tick.guard
    budget = core.budget
    assert isinstance(budget, MeterBudget)
    t, v, s = tr["t"], tr["v"], tr["s"]
    n_ticks = int(t.size)
    robot = builtin(cfg.plant.robot)
    # reference − measured per path component: the task columns of a task path, else the joints'
    dim = core.planner.dim
    names = [f"x{i}" for i in range(1, dim + 1)] if kinematic else [f"q{i}" for i in range(1, dim + 1)]
    err = np.column_stack([tr[f"{c}_d"] - tr[c] for c in names]) if n_ticks else np.zeros((0, dim))
    pos_idx = core.tick.position if isinstance(core.tick, SimTick) else list(range(dim))
    settled = s >= 0.05
    max_err = np.max(np.abs(err), axis=0) if n_ticks else np.zeros(dim)
    max_err_settled = np.max(np.abs(err[settled]), axis=0) if np.any(settled) else max_err
    # v plateaus: the value held just before each disturbance, and the final value.
    plateaus = [*run.v_at_drop, float(v[-1]) if n_ticks else math.nan]
    # time for v to come within 1 % of its first plateau
    settle_t = math.nan
    if n_ticks:
        target = plateaus[0]
        first_drop = run.drop_rows[0] if run.drop_rows else n_ticks
        window = v[:first_drop]
        outside = np.flatnonzero(np.abs(window - target) > 0.01 * abs(target))
        settle_t = (
            float(t[outside[-1] + 1])
            if outside.size and outside[-1] + 1 < window.size
            else (float(t[0]) if not outside.size else math.nan)
        )
    status = _status_name(run, guard)
    finished = run.status == StepStatus.FINISHED
    summary = core.summary(finished, run.reason, None, 0.0)
    peak = actuator.peak_torque
    if peak is not None:
        tau_limit = scenario_limits(cfg).torque
        with np.errstate(divide="ignore", invalid="ignore"):
            to_limit = np.where(np.isfinite(tau_limit), peak / tau_limit, 0.0)
        summary["peak_torque_commanded_nm"] = peak.tolist()
        summary["peak_torque_ratio_commanded"] = float(np.max(to_limit))
    totals = dict(budget.totals)
    summary.update(
        {
            "kind": "sim",
            "scenario": cfg.name,
            "status": status,
            "finished": finished,
            "s_final": float(s[-1]) if n_ticks else 0.0,
            "meter": cfg.budget.meter,
            "calibration": calibration,
            "v0": cfg.planner.v0,
            "v_plateaus": plateaus,
            "v_at_s_half": float(v[int(np.argmax(s >= 0.5))]) if n_ticks and s[-1] >= 0.5 else math.nan,
            "v_settle_s": settle_t,
            "last_prediction": run.last_prediction or None,
            "task_units": task_units(robot.task_spec),
            "max_tracking_error": float(np.max(max_err[pos_idx])) if n_ticks else 0.0,
            "max_tracking_error_components": [float(x) for x in max_err],
            "max_tracking_error_settled": float(np.max(max_err_settled[pos_idx])) if n_ticks else 0.0,
            "max_tracking_error_settled_components": [float(x) for x in max_err_settled],
            "mechanical_work_j": totals["plant-work"],
            "current_energy": totals["currents"],
            "meter_totals": totals,
            "reported": dict(cfg.reported),
        }
    )
    if not kinematic:
        summary["max_tracking_error_deg"] = [float(np.degrees(x)) for x in max_err]
        summary["max_tracking_error_settled_deg"] = [float(np.degrees(x)) for x in max_err_settled]
    return complete(summary)


def task_units(spec: TaskSpec) -> list[str]:
    """The units of the task components x1 … xm: lengths (m or mm, by the spec's scale), then the angle."""
    length = "mm" if spec.scale == 1000.0 else "m" if spec.scale == 1.0 else f"{1 / spec.scale:g} m"
    return [length] * len(spec.axes) + (["rad"] if spec.angle_joints else [])


# ---------------------------------------------------------------------------------- output
#: run directories ``ebplan sim`` keeps in ``sim-out/<scenario>/`` (without --out)
KEEP_RUNS = 20


def open_record(cfg: ScenarioConfig, out: FsPath | None) -> RunRecord:
    """The run's record: ``out`` itself (refused if it holds another run's data), or a new run
    directory in ``sim-out/<scenario>/`` (``latest`` points at it); ScenarioError naming why."""
    meta = {"scenario": cfg.name, "config": cfg.model_dump(mode="json"), "argv": list(sys.argv)}
    base = FsPath("sim-out") / cfg.name.replace("@", "-")
    try:
        if out is not None:
            return RunRecord.open(meta, path=out)
        return RunRecord.open(meta, base=base, keep_runs=KEEP_RUNS)
    except RecordError as exc:
        where = f"--out {out}" if out is not None else str(base)
        raise ScenarioError(f"{where}: not a writable directory for a new run ({exc})") from None


def write_outputs(result: Result, record: RunRecord, plot: bool = False) -> list[FsPath]:
    """Writes ``trace.csv``, ``summary.json``, ``run.mcap`` (and the PNGs with ``plot``) into the
    run's record, the one writer of every run's files; returns the paths. OSError: the trace."""
    cols = result.columns
    data = np.column_stack([result.trace[c] for c in cols]) if cols else np.zeros((0, 0))
    written: list[FsPath] = []
    try:
        written.append(record.write_trace(cols, data))
        if plot:
            from sim.scenarios.plots import plot_result

            written.extend(plot_result(result, record.path))
    finally:
        record.finish(result.summary, lambda out, summary: write_run_file(result, out, data, summary))
    written.extend(p for p in (record.path / "summary.json", record.path / "run.mcap") if p.exists())
    return written


def write_run_file(result: Result, out_dir: FsPath, data: F64, summary: dict[str, Any]) -> FsPath:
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
        energy_unit=str(summary.get("planner_unit", "planner unit")),
        extra={"scenario": cfg.name},
    )
    path = out_dir / RUN_MCAP
    write_run_mcap(path, result.columns, data, info, task, summary=summary)
    return path


def _fig(x: float | None, spec: str) -> str:
    return "n/a" if x is None else format(x, spec)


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
    record: RunRecord | None = None
    try:
        cfg = load_scenario(args.scenario, args.overrides, variant=args.variant)
        record = open_record(cfg, FsPath(args.out) if args.out else None)  # before the run, not after it
        result = run_scenario(cfg, None if args.quiet else _progress(sys.stderr))
    except ScenarioError as exc:
        if record is not None:
            record.close()
        sys.stderr.write(f"ebplan sim: error: {exc}\n")
        return 2
    try:
        paths = write_outputs(result, record, plot=args.plot)
    except OSError as exc:
        sys.stderr.write(f"ebplan sim: error: --out {record.path}: cannot write the outputs: {exc}\n")
        return 1
    sm = result.summary
    opt = sm.get("optimal")
    plateaus = f"v plateaus {', '.join(_fig(x, '.4g') for x in sm['v_plateaus'])}"
    timing = optimal_outcome(opt) if opt else plateaus  # the optimal timing's v is an energy price
    left, fraction = sm["budget_left"], sm["budget_left_fraction"]
    left_text = "n/a (the path end was not reached)" if left is None else f"{left:.4g} ({100 * fraction:.3f} %)"
    sys.stdout.write(
        f"{cfg.name}: {sm['status']} in {sm['duration_s']:.2f} s, {timing}, budget left {left_text}, "
        f"max error {_fig(sm['max_tracking_error'], '.4g')} {sm['tracking_error_unit']}\n"
    )
    for p in paths:
        sys.stdout.write(f"  wrote {p}\n")
    tripped = (sm.get("guard") or {}).get("message")
    if tripped:
        sys.stderr.write(f"ebplan sim: stopped by the setpoint guard: {tripped}\n")
    return 0 if sm["status"] in ("FINISHED", "OK", "PREDICTED") else 1
