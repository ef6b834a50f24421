"""Bounds on a plan, estimated from the configuration before anything is built (issue 22).

A configuration can be valid field by field and still ask for a plan this machine cannot make:
a path a million radians long (the start check sampled its 7-million-second plan: 2.7 GiB), a
speed cap of 1e-12 rad/s (23 GB before the OOM killer), a grid of a million nodes (the robot
model evaluated 9 million times: minutes). :func:`plan_problems` says why, naming the key and the
bound, from cheap estimates only: the path sampled at a few thousand of its grid nodes, the lifted
system's 3×3 matrices, and per-unit costs measured here. Its callers refuse in milliseconds:

- the configuration models' validation (``load_service_config``, ``ebplan sim``'s
  ``load_scenario``, the daemon's ``reload`` and its ``run`` with a sent path), and
- :func:`controller.service.motion.build_motion` (and ``ebplan sim``'s planner) before it
  tabulates anything, with the robot's own limits, and again on the joint path of a task-space
  path once its IK is done (the one estimate the configuration alone cannot give).

What is estimated (the measurements and the choice of the defaults: ``docs/plan-bounds.md``):

- **length**: the least time any run of the path needs, ``max_j max(L_j / v_j, √(2 L_j / a_j))``
  with ``L_j`` the travel of joint ``j`` (the total variation of ``f_j``, from the grid nodes
  sampled: never more than the path's, so the bound never refuses a path that could finish),
  ``v_j`` the least of its speed caps (``[limits]``, the robot's own, the command clamp
  ``control.max_joint_velocity_rad_s``) and ``a_j`` its acceleration limit (each joint starts
  every stretch between reversals at rest). Above ``loops.max_duration_s``: refused. The thesis
  timing's lifted system must also bring ``s`` to 1 within that time at ``planner.v_max``. (Not in
  ``ebplan sim``: its ``run.max_time_s`` ends a scenario whether or not it finished.)
- **memory**: bytes per grid node, horizon tick and plan sample of each table the preparation
  builds (path, energy tables, IK, ``Φ_j, Γ_j``, the optimal timing's workspace, the start
  check's sampled prediction), checked against tracemalloc by ``tests/unit/config/test_bounds.py``.
  Above ``loops.max_plan_mib``: refused.
- **time**: seconds per unit of the same work, measured on the reference machine (2 shared cores;
  ``python -m tools.plan_bounds`` prints estimate against measurement). Above
  ``loops.max_prepare_s``: refused. The optimal timing's cold plan is counted at its worst,
  ``planner.optimal.cold_iter`` iterations.

Pure: numbers in, problems out; no file, no clock.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from controller.planner.paths import GeometricPath

if TYPE_CHECKING:
    from controller.config.planner import LiftedConfig, PathConfig, PlannerConfig
    from controller.config.service import ServiceConfig
    from controller.robot.limits import JointLimits

F64 = npt.NDArray[np.float64]

#: grid nodes sampled for a path's length (all of them on a smaller grid)
LENGTH_SAMPLES = 4097
#: a path whose joints (or task components) travel less than this is not a motion [rad or task units]
MIN_TRAVEL = 1e-6
#: the largest magnitude of a path's value or derivative: beyond it the planner's products
#: (f'^2 sd^4, the torques' M f'' + C f' f') overflow a double
MAX_MAGNITUDE = 1e100
#: iterations of the thesis timing's offline plan in the start check (``Planner.predict_run``)
START_CHECK_ITERATIONS = 40
#: a table's size as a float beyond which nothing is computed from it (and refused)
_HUGE = 2.0**62


@dataclass(frozen=True)
class UnitCosts:
    """What one unit of preparation costs: bytes held at the peak and seconds of work, measured on
    the reference machine (``python -m tools.plan_bounds``: 2 shared cores at load 3-9; the
    seconds are the slower end of what was measured there, so a faster robot PC is estimated
    long, never short).

    Memory is per grid node and per component (``d``: path components, ``n``: joints), per
    horizon tick, per sample of the start check's prediction and per optimal-timing node.
    """

    path_node_component_b: float = 80.0  #: the table, the kernel's copy, evaluation temporaries (67 measured)
    path_node_b: float = 32.0
    model_node_joint_b: float = 312.0  #: the energy tables' rows, derivatives and kernel copy
    model_node_b: float = 48.0
    ik_node_joint_b: float = 128.0  #: the IK solutions, their three derivatives, the table
    ik_node_component_b: float = 16.0
    horizon_tick_b: float = 96.0  #: Φ_j (3×3) and Γ_j (3) per tick
    sample_b: float = 140.0  #: the sampled prediction: t, s, ṡ, s̈, indices, temporaries
    sample_joint_b: float = 90.0  #: q̇, q̈ per joint, the path evaluated there (500 B a sample at 4 joints measured)
    check_node_b: float = 48.0  #: the start check's path over its grid (position limits)
    check_node_joint_b: float = 80.0  #: (337 B a node at 4 joints measured)
    optimal_node_joint_b: float = 320.0  #: 37 doubles per node and joint (timing.c's workspace)
    optimal_node_b: float = 240.0  #: 17 doubles per node and the follower's 8
    path_node_component_s: float = 0.5e-6  #: tabulating the four rows (0.12-0.43 µs measured)
    model_node_s: float = 350e-6  #: 9 Pinocchio RNEA calls per node (58-380 µs measured)
    ik_node_s: float = 700e-6  #: damped least squares per node (360-700 µs measured)
    horizon_tick_s: float = 2e-6  #: Φ_j, Γ_j (0.5-1.4 µs measured)
    prediction_sample_s: float = 0.3e-6  #: one horizon sample of the thesis prediction (70-160 ns)
    optimal_node_iteration_s: float = 1.5e-6  #: one Newton iteration per node, 4 joints (0.9-1.1 µs)


COSTS = UnitCosts()


@dataclass(frozen=True)
class PlanLimits:
    """The bounds a plan is held to, with the keys that set them (named in every refusal)."""

    max_duration_s: float
    max_plan_mib: float
    max_prepare_s: float
    duration_key: str = "loops.max_duration_s"
    memory_key: str = "loops.max_plan_mib"
    prepare_key: str = "loops.max_prepare_s"
    #: a run must reach s = 1 within ``max_duration_s`` (the service: past it a run fails); False for
    #: ``ebplan sim``, whose ``run.max_time_s`` may end a scenario early on purpose (the tools' short runs)
    must_finish: bool = True


@dataclass(frozen=True)
class JointCaps:
    """Per-joint bounds on the motion (inf: none), with the key that sets each."""

    velocity: tuple[float, ...]
    acceleration: tuple[float, ...]
    velocity_keys: tuple[str, ...]
    acceleration_key: str = "limits.joint_acceleration_rad_s2"

    @classmethod
    def of(cls, limits: JointLimits, *, command_velocity: float = math.inf, accelerations: bool = True) -> JointCaps:
        """From the robot's limits, speeds capped at ``command_velocity`` (the service's command
        clamp); ``accelerations`` False: not enforced (the thesis timing without the guard)."""
        velocity = [float(v) for v in limits.velocity]
        keys = tuple(
            "control.max_joint_velocity_rad_s" if command_velocity < v else "limits.joint_velocity_rad_s"
            for v in velocity
        )
        acc = tuple(float(a) for a in limits.acceleration) if accelerations else (math.inf,) * len(velocity)
        return cls(tuple(min(v, command_velocity) for v in velocity), acc, keys)


@dataclass(frozen=True)
class PlanShape:
    """What a preparation builds, in counts (floats: a count may be beyond any array, ``inf``).

    Attributes:
        grid_n: nodes of the path table. dim: path components; joints: robot joints.
        model_nodes: nodes the robot's dynamics are evaluated on (the energy tables; 0: none).
        ik_nodes: nodes of a task path's IK (0: a joint path).
        horizon: ticks of the lifted system's Φ_j, Γ_j tables (``lifted.horizon_max``).
        samples: samples of the start check's sampled prediction.
        optimal_nodes, cold_iterations: the optimal timing's grid and its cold plan's iterations at
            most (0: the thesis timing).
    """

    grid_n: float
    dim: int
    joints: int
    model_nodes: float = 0.0
    ik_nodes: float = 0.0
    horizon: float = 1.0
    samples: float = 0.0
    optimal_nodes: float = 0.0
    cold_iterations: float = 0.0
    costs: UnitCosts = field(default=COSTS, repr=False)

    def memory_bytes(self) -> dict[str, float]:
        """Bytes held at the preparation's peak, by table."""
        c, g, d, n = self.costs, self.grid_n, self.dim, self.joints
        return {
            "path table": g * (d * c.path_node_component_b + c.path_node_b),
            "energy tables": self.model_nodes * (n * c.model_node_joint_b + c.model_node_b),
            "task-path IK": self.ik_nodes * (n * c.ik_node_joint_b + d * c.ik_node_component_b),
            "lifted horizon": (self.horizon + 1) * c.horizon_tick_b,
            "optimal workspace": self.optimal_nodes * (n * c.optimal_node_joint_b + c.optimal_node_b),
            "start check": self.samples * (c.sample_b + n * c.sample_joint_b)
            + g * (c.check_node_b + n * c.check_node_joint_b),
        }

    def prepare_seconds(self) -> dict[str, float]:
        """Seconds of work, by step (the cold plan at its iteration bound)."""
        c = self.costs
        thesis = self.optimal_nodes == 0
        return {
            "path table": self.grid_n * self.dim * c.path_node_component_s,
            "energy tables": self.model_nodes * c.model_node_s,
            "task-path IK": self.ik_nodes * c.ik_node_s,
            "lifted horizon": self.horizon * c.horizon_tick_s,
            "cold plan": self.optimal_nodes
            * self.cold_iterations
            * c.optimal_node_iteration_s
            * max(1.0, self.joints / 4),
            "start check": (START_CHECK_ITERATIONS * self.samples * c.prediction_sample_s if thesis else 0.0),
        }

    @property
    def memory_mib(self) -> float:
        return sum(self.memory_bytes().values()) / 2**20

    @property
    def prepare_s(self) -> float:
        return sum(self.prepare_seconds().values())


def grid_sample(grid_n: float) -> F64:
    """``s`` of at most :data:`LENGTH_SAMPLES` nodes of a grid of ``grid_n`` nodes (all of them when
    there are fewer), the first and the last among them."""
    count = int(min(grid_n, LENGTH_SAMPLES))
    last = grid_n - 1.0
    idx = np.unique(np.round(np.linspace(0.0, last, count)))
    return np.asarray(idx / last)


@dataclass(frozen=True)
class PathSample:
    """A path at a sample of its grid nodes: the travel per component and whether it is usable."""

    travel: F64  #: total variation of each component over the samples (≤ the path's)
    slope: F64  #: max |f'| of each component over the samples
    problem: str  #: "" or why the path cannot be tabulated (a value or derivative beyond any table)

    @property
    def moves(self) -> bool:
        """Some component travels, or leaves a node with a slope (a tabulated path is constant
        exactly when its node values are equal and its slopes 0)."""
        if not self.travel.size:
            return False
        return float(max(np.max(self.travel), np.max(self.slope))) > MIN_TRAVEL


def sample_path(path: GeometricPath, grid_n: float, where: str = "path") -> PathSample:
    """``path`` at :func:`grid_sample` nodes: the value and the three derivatives the table holds."""
    s = grid_sample(grid_n)
    with np.errstate(all="ignore"):  # an overflow is reported below, not warned about
        values = path.values(s, order=3)
        travel = np.sum(np.abs(np.diff(values[0], axis=0)), axis=0)
        bad = ~(np.abs(values) <= MAX_MAGNITUDE)  # NaN and inf too
        slope = np.max(np.abs(values[1]), axis=0)
    if np.any(bad):
        row, k, comp = (int(x[0]) for x in np.nonzero(bad))
        what = "f" + "'" * row
        return PathSample(
            travel,
            slope,
            f"{where}: {what}(s) of component {comp + 1} is {values[row, k, comp]:.4g} at s = {s[k]:.6g}, beyond "
            f"±{MAX_MAGNITUDE:g} (the offsets, amplitudes or frequencies: the planner's products would overflow)",
        )
    return PathSample(travel, slope, "")


def least_duration(travel: Sequence[float], caps: JointCaps) -> tuple[float, str]:
    """The least time any run along a path with these joint travels needs [s], and why (the joint
    and the key of the cap that sets it)."""
    best, why = 0.0, ""
    for j, length in enumerate(travel):
        v, a = caps.velocity[j], caps.acceleration[j]
        if v > 0 and math.isfinite(v):
            t = length / v
            if t > best:
                best = t
                why = f"joint {j + 1} travels {length:.4g} rad, at most {v:.4g} rad/s ({caps.velocity_keys[j]})"
        if a > 0 and math.isfinite(a):
            t = math.sqrt(2.0 * length / a)
            if t > best:
                best = t
                why = (
                    f"joint {j + 1} travels {length:.4g} rad, from rest at each reversal at most "
                    f"{a:.4g} rad/s² ({caps.acceleration_key})"
                )
    return best, why


def lifted_reach(a_z: F64, b_z: F64, v: float, seconds: float, points: int = 256) -> float:
    """The largest ``s`` the lifted system reaches from rest with ``v`` held, over ``[0, seconds]``
    (sampled at ``points`` instants: three 3×3 exponentials and a few hundred products)."""
    from scipy.linalg import expm

    aug = np.zeros((4, 4))
    aug[:3, :3] = a_z
    aug[:3, 3] = b_z
    step = expm(aug * (seconds / points))  # [[Ad, Bd], [0, 1]] over one sample
    z = np.array([0.0, 0.0, 0.0, v])
    peak = 0.0
    with np.errstate(all="ignore"):
        for _ in range(points):
            z = step @ z
            peak = max(peak, float(z[0]))
    return peak if math.isfinite(peak) else math.inf


def lifted_problem(a: float | None, poles: Sequence[float] | None, dc_gain: float = 1.0) -> str:
    """Why the lifted system of ``lifted.a`` / ``lifted.poles`` cannot be built, or "" (the planner
    refuses it later with the matrix's eigenvalues; here the key is named)."""
    from controller.planner.lifted import system_from_poles, thesis_system

    if a is not None and not 0.0 < a < 2.0:  # s³ + 2s² + s + a: Routh-Hurwitz asks 2·1 > a
        return f"`a` = {a:g}: the thesis family is stable only for 0 < a < 2 (s³ + 2s² + s + a, Routh-Hurwitz)"
    if poles is not None and not all(p < 0.0 for p in poles):
        return f"`poles` = {list(poles)}: a stable lifted system needs three negative poles [1/s]"
    which = f"`a` = {a:g}" if a is not None else f"`poles` = {list(poles or ())}"
    if a is not None:
        a_z, b_z = thesis_system(a)
    else:
        a_z, b_z = system_from_poles(tuple(poles or ()), dc_gain)  # type: ignore[arg-type]
    # what LiftedSystem asks of the matrices, in doubles: a pole or a gain of 1e-300 rounds to 0
    with np.errstate(all="ignore"):
        eig = np.linalg.eigvals(a_z)
        ctrb = np.column_stack([b_z, a_z @ b_z, a_z @ a_z @ b_z])
        stable = bool(np.all(eig.real < 0.0))
        controllable = bool(np.all(np.isfinite(ctrb))) and int(np.linalg.matrix_rank(ctrb)) == 3
    if not stable:
        return f"{which}: the lifted system's poles {eig.real.tolist()} are not all negative in doubles"
    if not controllable:
        return f"{which}: the lifted system is not controllable in doubles (a pole or the gain rounds to 0)"
    return ""


def plan_problems(
    shape: PlanShape,
    limits: PlanLimits,
    *,
    where: str = "path",
    sample: PathSample | None = None,
    caps: JointCaps | None = None,
    reach: float = math.inf,
    reach_text: str = "",
) -> list[str]:
    """Every bound ``shape`` breaks, in words naming the key: the path (``sample``: finite, moving,
    finishing within the duration at ``caps``), the thesis timing's reach (``reach``: the most ``s``
    its fastest pace gets to within the duration, described by ``reach_text``), memory and time."""
    problems: list[str] = []
    if sample is not None:
        if sample.problem:
            return [sample.problem]
        if not sample.moves:
            moved = float(np.max(sample.travel)) if sample.travel.size else 0.0
            unit = "rad" if caps is not None else "units"
            return [
                f"{where}: the path does not move (its largest travel is {moved:.3g} {unit}, below {MIN_TRAVEL:g}): "
                "nothing to plan"
            ]
        if caps is not None and limits.must_finish:
            least, why = least_duration(sample.travel.tolist(), caps)
            if least > limits.max_duration_s:
                problems.append(
                    f"{where}: cannot be run within {limits.duration_key} = {limits.max_duration_s:g} s: {why}, "
                    f"which takes at least {least:.4g} s"
                )
    if reach < 1.0 and limits.must_finish:
        problems.append(
            f"lifted: {reach_text} brings s to only {reach:.3g} (of 1) within {limits.duration_key} = "
            f"{limits.max_duration_s:g} s"
        )
    if not shape.grid_n < _HUGE:
        problems.append(f"{where}.grid_n: the adaptive grid of this path is beyond any table (a frequency overflows)")
        return problems
    for what, unit, scale, parts, bound, key in (
        ("needs about", "MiB", 2.0**-20, shape.memory_bytes(), limits.max_plan_mib, limits.memory_key),
        ("takes about", "s here", 1.0, shape.prepare_seconds(), limits.max_prepare_s, limits.prepare_key),
    ):
        total = sum(parts.values()) * scale
        if not total <= bound:  # NaN too
            biggest = ", ".join(
                f"{name} {x * scale:.4g} {unit.split()[0]}"
                for name, x in sorted(parts.items(), key=lambda kv: -kv[1])[:2]
            )
            problems.append(
                f"{where}: preparing this plan {what} {total:.4g} {unit} ({biggest}; {_counts(shape)}), above "
                f"{key} = {bound:g}"
            )
    return problems


def _counts(shape: PlanShape) -> str:
    """The counts behind an estimate, by the keys that set them."""
    parts = [f"{shape.grid_n:.0f} grid nodes (path.grid_n)"]
    if shape.horizon > 1:
        parts.append(f"{shape.horizon:.0f} horizon ticks (lifted.horizon_max)")
    if shape.optimal_nodes:
        parts.append(
            f"{shape.optimal_nodes:.0f} × {shape.cold_iterations:.0f} cold-plan node iterations "
            "(planner.optimal.nodes, cold_iter)"
        )
    if shape.samples:
        parts.append(f"{shape.samples:.0f} samples of the start check")
    return ", ".join(parts)


def plan_time_problem(plan_time_s: float, binding: str, limits: PlanLimits) -> str:
    """Why a plan of ``plan_time_s`` (the optimal timing's cold plan) cannot run, or ""."""
    if plan_time_s <= limits.max_duration_s:
        return ""
    return (
        f"the optimal timing's plan takes {plan_time_s:.4g} s to rest at s = 1 ({binding} binding), beyond "
        f"{limits.duration_key} = {limits.max_duration_s:g} s"
    )


def plan_samples_problem(plan_time_s: float, dt_s: float, joints: int, limits: PlanLimits) -> str:
    """Why the start check cannot sample a plan of ``plan_time_s`` at the control period within the
    memory bound, or "" (``ebplan sim``, where a plan may outlast ``run.max_time_s``)."""
    samples = plan_time_s / dt_s + 1.0
    need = samples * (COSTS.sample_b + joints * COSTS.sample_joint_b) / 2**20
    if need <= limits.max_plan_mib:
        return ""
    return (
        f"the optimal timing's plan takes {plan_time_s:.4g} s: its start check would sample {samples:.4g} ticks "
        f"(about {need:.4g} MiB), above {limits.memory_key} = {limits.max_plan_mib:g}"
    )


def joint_travel_problem(joint_path: GeometricPath, caps: JointCaps, limits: PlanLimits) -> str:
    """The length check on a tabulated joint path (its grid nodes sampled), or "": what the
    configuration alone cannot say of a task-space path before its IK."""
    grid = joint_path.grid_nodes()
    sample = sample_path(joint_path, grid, "path")
    shape = PlanShape(grid_n=grid, dim=joint_path.dim, joints=joint_path.dim)
    relaxed = PlanLimits(limits.max_duration_s, math.inf, math.inf, duration_key=limits.duration_key)
    problems = plan_problems(shape, relaxed, sample=sample, caps=caps)
    return "; ".join(problems)


# ------------------------------------------------------------------ from the configuration models
def config_shape(
    geometric: GeometricPath,
    path: PathConfig,
    lifted: LiftedConfig,
    planner: PlannerConfig,
    limits: PlanLimits,
    *,
    joints: int,
    dynamic: bool,
    ik_grid: int | None = None,
) -> PlanShape:
    """What the preparation of ``geometric`` (``path`` built) with this lifted system and planner
    builds: the counts :class:`PlanShape` estimates from (see :func:`config_problems`)."""
    grid = float(ik_grid) if ik_grid is not None else geometric.grid_nodes(path.grid_n)
    optimal = planner.timing == "optimal"
    ticks = limits.max_duration_s / lifted.dt_s + 1.0
    return PlanShape(
        grid_n=grid,
        dim=geometric.dim,
        joints=joints,
        model_nodes=grid if dynamic else 0.0,
        ik_nodes=grid if ik_grid is not None else 0.0,
        horizon=float(lifted.horizon_max),  # built for either timing (the optimal one reads two rows)
        samples=ticks if optimal else float(lifted.horizon_max + 1),
        optimal_nodes=float(planner.optimal.nodes) if optimal else 0.0,
        cold_iterations=float(planner.optimal.cold_iter) if optimal else 0.0,
    )


def config_problems(
    path: PathConfig,
    lifted: LiftedConfig,
    planner: PlannerConfig,
    limits: PlanLimits,
    *,
    joints: int,
    caps: JointCaps | None,
    dynamic: bool,
    ik_grid: int | None = None,
    where: str = "path",
) -> list[str]:
    """:func:`plan_problems` of a path, lifted system and planner as configured: ``joints`` of the
    robot, ``caps`` on them (None: the path's length is not checked: a task path before its IK),
    ``dynamic``: the energy tables are built, ``ik_grid``: a task path mapped to joints on this many
    nodes. Raises the planner's PathError (a ValueError naming the key) for a path it refuses."""
    from controller.planner.lifted import system_from_poles, thesis_system

    geometric = path.build()
    shape = config_shape(geometric, path, lifted, planner, limits, joints=joints, dynamic=dynamic, ik_grid=ik_grid)
    grid = shape.grid_n
    optimal = planner.timing == "optimal"
    sample = sample_path(geometric, grid, where) if grid < _HUGE else None
    reach, reach_text = math.inf, ""
    if not optimal and not lifted_problem(lifted.a, lifted.poles, lifted.dc_gain):
        if lifted.a is not None:
            a_z, b_z = thesis_system(lifted.a)
            system = f"lifted.a = {lifted.a:g}"
        else:
            a_z, b_z = system_from_poles(lifted.poles, lifted.dc_gain)  # type: ignore[arg-type]
            system = f"lifted.poles = {list(lifted.poles or ())}"
        reach = lifted_reach(a_z, b_z, planner.v_max, limits.max_duration_s)
        reach_text = f"the thesis timing's fastest pace (planner.v_max = {planner.v_max:g}) on {system}"
    return plan_problems(
        shape,
        limits,
        where=where,
        sample=sample,
        caps=caps if path.space == "joint" else None,
        reach=reach,
        reach_text=reach_text,
    )


def service_limits(cfg: ServiceConfig) -> PlanLimits:
    """The bounds of a service configuration (``[loops]``)."""
    loops = cfg.loops
    return PlanLimits(loops.max_duration_s, loops.max_plan_mib, loops.max_prepare_s)


def service_caps(cfg: ServiceConfig, limits: JointLimits) -> JointCaps:
    """The service's joint caps: ``limits`` (the robot's, ``[limits]`` over them), speeds at most the
    command clamp; accelerations where the optimal timing plans within them or the guard checks them."""
    enforced = cfg.planner.timing == "optimal" or cfg.guard.enabled
    return JointCaps.of(limits, command_velocity=cfg.control.max_joint_velocity_rad_s, accelerations=enforced)


def _service_kwargs(cfg: ServiceConfig, path: PathConfig, limits: JointLimits) -> dict[str, Any]:
    """What the service builds for ``path``: the energy tables (the dynamic model, or the optimal
    timing's torque limits) and a task path's IK grid (``path.grid_n``, default 2049)."""
    torque = cfg.planner.timing == "optimal" and bool(np.any(np.isfinite(limits.torque)))
    return {
        "joints": limits.joints,
        "dynamic": cfg.planner.energy_model == "dynamic" or torque,
        "ik_grid": (path.grid_n or 2049) if path.space == "task" else None,
    }


def service_shape(cfg: ServiceConfig, path: PathConfig, limits: JointLimits) -> PlanShape:
    """The counts of the service's preparation of ``path`` (for the estimate's report and tests)."""
    kw = _service_kwargs(cfg, path, limits)
    return config_shape(path.build(), path, cfg.lifted, cfg.planner, service_limits(cfg), **kw)


def service_problems(cfg: ServiceConfig, path: PathConfig, where: str, limits: JointLimits) -> list[str]:
    """:func:`config_problems` of one path of a service configuration, with the robot's ``limits``."""
    return config_problems(
        path,
        cfg.lifted,
        cfg.planner,
        service_limits(cfg),
        caps=service_caps(cfg, limits),
        where=where,
        **_service_kwargs(cfg, path, limits),
    )


#: the planner's parameter names that are not configuration keys, and the keys they come from
_PLANNER_KEYS = {
    "energy.dynamic": 'path (the robot\'s torques along it: planner.energy_model = "dynamic" or the torque limits)',
    "path.table": "path",
    "grid_n": "path.grid_n",
    "horizon_max": "lifted.horizon_max",
    "dt_s": "lifted.dt_s",
    "lifted.a_z": "lifted",
    "lifted.b_z": "lifted",
    "budget": "budget.initial / budget.measured_per_model",
    "state": "planner",
    "energy.motors": "planner.energy.copper",
    "energy.regen_efficiency": "planner.energy.regen_efficiency",
}


def planner_refusal(exc: Exception) -> str:
    """The planner's refusal ``exc`` in words naming the configuration key it comes from (the
    planner names its own parameters: ``energy.dynamic: non-finite torque table entry``)."""
    from controller.planner.errors import PlannerError, PlannerParameterError

    if not isinstance(exc, PlannerError):
        return str(exc)
    if isinstance(exc, PlannerParameterError):
        key = _PLANNER_KEYS.get(exc.parameter)
        if key is not None:
            text = str(exc).removeprefix(f"{exc.parameter}: ")
            return f"{key}: {text}"
        return str(exc)
    text = str(exc)
    if "cold plan failed" in text:
        return (
            f'planner.timing = "optimal": {text}: no finite plan of this path within its limits (the [path], '
            "[limits] and planner.optimal settings)"
        )
    return f"planner: {text}"


class PlanRefusedError(ValueError):
    """A plan refused by its bounds (the message names the key and the bound)."""


@dataclass(frozen=True)
class ServicePlanBounds:
    """The bounds of a service configuration's plans, as refusals (:class:`PlanRefusedError`): what
    :func:`controller.service.motion.build_motion` checks before, during and after it builds."""

    cfg: ServiceConfig
    limits: JointLimits  #: the robot's built-in limits with ``[limits]`` over them

    @classmethod
    def of(cls, cfg: ServiceConfig) -> ServicePlanBounds:
        robot = cfg.robot.model if cfg.robot.urdf is None else "urdf"
        return cls(cfg, cfg.limits.resolve(robot, len(cfg.drives.axes)))

    def refuse(self, path: PathConfig, where: str) -> None:
        """Before anything is built: ``path`` within the bounds (:func:`service_problems`)."""
        problems = service_problems(self.cfg, path, where, self.limits)
        if problems:
            raise PlanRefusedError("; ".join(problems))

    def refuse_joint_path(self, joint_path: GeometricPath) -> None:
        """Once the joint path is tabulated (a task path's after its IK): its length."""
        problem = joint_travel_problem(joint_path, service_caps(self.cfg, self.limits), service_limits(self.cfg))
        if problem:
            raise PlanRefusedError(problem)

    def refuse_plan_time(self, plan_time_s: float, binding: str) -> None:
        """Once the optimal timing planned: its time to rest within ``loops.max_duration_s``."""
        problem = plan_time_problem(plan_time_s, binding, service_limits(self.cfg))
        if problem:
            raise PlanRefusedError(problem)
