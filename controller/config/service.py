"""Pydantic models of the whole configuration (TOML files); reads no file itself but for ``load``.

Every model is frozen, forbids unknown keys and rejects NaN/inf, so a typo or a bad value fails
before anything starts, with the field's dotted name (:class:`ConfigError`). The planner-side
models (path, lifted system, planner) are shared with the scenario files of ``sim/scenarios``.

``--set dotted.key=value`` overrides are parsed as TOML values (numbers, strings, arrays, inline
tables); a bare word that is not valid TOML is taken as a string.

The service configuration (:class:`ServiceConfig`): robot, path, lifted system (its ``dt_s``
is the control period), planner (``predict_every`` sets the prediction rate), control law,
budget source, drives, simulated plant, loops and telemetry. The shipped default is
``controller/config/demo.toml``: the embedded demo (simulated EPOS2 drives and a simulated Tetis).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, ValidationError, field_validator, model_validator

from controller.config.checks import endpoint_problem, key_problem
from controller.config.daemon import CommandsConfig, CommissioningConfig
from controller.config.guard import GuardConfig
from controller.config.limits import LimitsConfig
from controller.config.loading import (
    ConfigError,
    Frozen,
    check_nesting,
    format_validation_error,
    parse_override,
    read_toml_file,
    set_dotted,
)
from controller.config.planner import LiftedConfig, PathConfig, PlannerConfig
from drivers.epos2.config import Epos2Config, timing_problem


class RobotConfig(Frozen):
    """The robot model used for inverse kinematics and the joint mapping of task paths."""

    model: Literal["one-joint", "rr-planar", "tetis"] = Field(
        default="tetis", description="a built-in robot model (controller/robot/builtin.py)"
    )
    urdf: str | None = Field(default=None, description="a URDF file instead of the built-in")
    q_seed: list[float] | None = Field(default=None, description="IK seed for the path start [rad]")


class VelocityControlConfig(Frozen):
    """Joint velocity command ``u = q̇_d + k (q_d − q)`` sent to velocity-mode drives.

    Task-space paths are mapped to joint space at start-up (IK on the path grid), so the loop
    needs no Jacobian (eq. 4.12 becomes its joint-space form, which keeps the tick free of numpy
    allocations).
    """

    k_per_s: float = Field(default=4.0, ge=0.0, le=1000.0, description="position gain [1/s]")
    max_joint_velocity_rad_s: float = Field(
        default=3.0, gt=0.0, le=100.0, description=("the command u is clamped to ± this [rad/s]")
    )
    start_tolerance_rad: float = Field(
        default=0.05, gt=0.0, le=3.2, description="refuse to start farther than this from f(0) [rad]"
    )


class BudgetSourceConfig(Frozen):
    """Where the remaining budget comes from (Remark 5, §5.1).

    source:
        ``currents`` — eq. 5.1 ``J_est = Σ|i|ᵀ|q̇|Δt`` from the drives [A·rad]; remaining =
        ``initial − J_est``;
        ``reservoir`` — the battery state published on ``<telemetry prefix>/<reservoir_key>``
        (JSON ``{"joules": x}`` or ``{"percent": p}``, percent of ``reservoir_capacity_j``);
        ``model`` — ``initial`` minus the planner's own model of the executed ticks.
    The planner gets ``remaining / measured_per_model`` (eq. 3.22: the measured energy per planner
    unit of a reference run, found with ``ebplan calibrate``; the same convention as the ``sim``
    scenarios).
    """

    source: Literal["currents", "reservoir", "model"] = Field(
        default="currents",
        description=(
            "currents: eq. 5.1 from the drives (A·rad); reservoir: a battery reading on Zenoh; model: the "
            "planner's own model"
        ),
    )
    initial: float = Field(default=1.0, gt=0.0, description="initial budget in the source's units")
    measured_per_model: float = Field(
        default=1.0,
        gt=0.0,
        description=("eq. 3.22: measured energy per planner unit (e.g. A·rad per J); ebplan calibrate prints it"),
    )
    reservoir_key: str = Field(default="battery", description="key under the telemetry prefix")
    reservoir_unit: Literal["joules", "percent"] = Field(
        default="joules",
        description='the battery reading\'s key: {"joules": x} or {"percent": p} (of reservoir_capacity_j)',
    )
    reservoir_capacity_j: float | None = Field(
        default=None, gt=0.0, description="the battery's capacity, for readings in percent [J]"
    )
    reservoir_timeout_s: float = Field(
        default=2.0,
        gt=0.0,
        le=600.0,
        description=("stale reservoir → stop; also the longest wait for the first reading [s]"),
    )
    overspend_tolerance: float = Field(
        default=0.02,
        ge=0.0,
        le=1.0,
        description=(
            "fraction of the initial budget a meter may run below zero (measurement lag at the path "
            "end) and still be read as 0 (exhausted); beyond it the planner sees the overspend and stops"
        ),
    )

    @model_validator(mode="before")
    @classmethod
    def _old_ratio(cls, data: Any) -> Any:
        if isinstance(data, dict) and "calibration_ratio" in data:
            old = data["calibration_ratio"]
            hint = (
                f" = {1.0 / old:.6g} (1 / {old!r})"
                if isinstance(old, int | float) and old > 0 and not isinstance(old, bool)
                else ""
            )
            raise ValueError(
                "calibration_ratio is gone: in service configs it meant planner units per measured unit "
                f"(model/meter), the reciprocal of eq. 3.22; write measured_per_model{hint}"
            )
        return data

    @field_validator("reservoir_key")
    @classmethod
    def _key(cls, v: str) -> str:
        problem = key_problem(v)
        if problem is not None:
            raise ValueError(f"not a Zenoh key: {problem}")
        return v

    @model_validator(mode="after")
    def _capacity(self) -> BudgetSourceConfig:
        if self.source == "reservoir" and self.reservoir_unit == "percent" and self.reservoir_capacity_j is None:
            raise ValueError("a reservoir in percent needs `reservoir_capacity_j`")
        return self


class SimHomeModel(Frozen):
    """The homing hardware of one simulated joint, in raw motor quadcounts (what the encoder counts
    from the simulated robot's start pose; ``sim/devices/epos2/homing.py``)."""

    joint: int = Field(ge=1, description="1-based")
    switch_qc: float | None = Field(default=None, description="the home switch's negative edge; none: no switch")
    switch_width_qc: float = Field(
        default=2000.0, gt=0.0, description="width of the home switch, from its negative edge [qc]"
    )
    index_qc: float = Field(default=0.0, description="an index pulse at index_qc + k * 4 * encoder_lines")


class SimConfig(Frozen):
    """The embedded simulation: simulated EPOS2 drives on the same bus, moving a simulated robot.

    ``enabled = true`` (the demo default) starts them in this process on a ``virtual`` bus.
    Currents follow the robot's inverse dynamics: ``i = τ / (k_t G)``.
    """

    enabled: bool = Field(
        default=False,
        description="start simulated EPOS2 drives and a simulated robot in this process on a virtual bus (the demo)",
    )
    velocity_lag_s: float = Field(default=0.01, gt=0.0, le=10.0, description="drive velocity lag [s]")
    kt_nm_per_a: list[float] = Field(
        default_factory=lambda: [0.0242, 0.0242, 0.0187, 0.0187],
        description="torque constant k_t of each simulated motor: its current is τ / (k_t G) [N·m/A]",
    )
    payload_kg: float = Field(default=0.2, ge=0.0, le=100.0, description="unmodelled end-effector payload [kg]")
    step_s: float = Field(default=0.002, ge=1e-4, le=0.1, description="physics step of the simulated drives [s]")
    home: list[SimHomeModel] = Field(
        default_factory=list,
        description=("homing hardware of the simulated joints: a home switch / index pulses on the motor"),
    )
    stuck_joints: list[int] = Field(
        default_factory=list,
        description=(
            "fault injection: these joints (1-based) do not move whatever they are commanded (a seized "
            "gear, a brake left on)"
        ),
    )

    @field_validator("kt_nm_per_a")
    @classmethod
    def _positive(cls, v: list[float]) -> list[float]:
        if any(not x > 0 for x in v):
            raise ValueError(f"entries must be positive, got {v}")
        return v


class LoopsConfig(Frozen):
    """Run limits; the control period is ``lifted.dt_s``, predictions every ``planner.predict_every``."""

    ramp_down_s: float = Field(default=0.3, ge=0.0, le=10.0, description="velocity ramp to 0 on stop [s]")
    max_duration_s: float = Field(
        default=300.0,
        gt=0.0,
        le=86_400.0,
        description=("a run ends (failed) after this long [s]; it also sizes the preallocated trace"),
    )
    hold_at_end_s: float = Field(default=0.2, ge=0.0, le=60.0, description="at rest at f(1) before the end [s]")
    trace_flush_s: float = Field(
        default=0.5,
        gt=0.0,
        le=3600.0,
        description=(
            "with --out: append the new trace rows to trace.csv every this many seconds (a thread, "
            "not the control loop); a killed service loses at most this much of its trace"
        ),
    )
    max_trace_mib: int = Field(
        default=1024,
        ge=1,
        le=65_536,
        description=(
            "refuse a configuration whose preallocated trace (max_duration_s / lifted.dt_s rows) is larger [MiB]"
        ),
    )
    max_plan_mib: int = Field(
        default=512,
        ge=1,
        le=65_536,
        description=(
            "refuse a configuration whose preparation (path and energy tables, IK, Φ/Γ horizon tables, the optimal "
            "timing's workspace, the start check's sampled plan) is estimated to need more memory [MiB]"
        ),
    )
    max_prepare_s: float = Field(
        default=30.0,
        gt=0.0,
        le=3600.0,
        description=(
            "refuse a configuration whose preparation (tables, IK, the optimal timing's cold plan at its "
            "cold_iter bound, the start check) is estimated to take longer on the reference machine [s]"
        ),
    )
    keep_runs: int = Field(
        default=20,
        ge=0,
        le=100_000,
        description=(
            "with --out BASE: keep the newest this many run directories, remove older ones at start "
            "(never a live run's); 0 = keep all"
        ),
    )


class Ros2TopicsConfig(Frozen):
    """The ROS 2 topic names (ROS's rules: ``/x`` absolute, ``x`` under ``namespace``, ``~/x`` under
    the node)."""

    joint_states: str = Field(default="joint_states", description="sensor_msgs/msg/JointState: the joints")
    tf: str = Field(default="/tf", description="tf2_msgs/msg/TFMessage: the URDF's link chain")
    robot_description: str = Field(
        default="robot_description", description="std_msgs/msg/String: the URDF (transient local)"
    )
    controller_state: str = Field(
        default="~/controller_state",
        description="control_msgs/msg/JointTrajectoryControllerState: setpoints, errors, speed scaling",
    )


class Ros2Config(Frozen):
    """ROS 2 over Zenoh (rmw_zenoh's format, Jazzy): the telemetry also as ROS topics."""

    enabled: bool = Field(
        default=False,
        description="also publish the joints, TF, the URDF and the controller state as ROS 2 topics "
        "(rmw_zenoh; ros2 topic list shows them)",
    )
    domain_id: int = Field(
        default=0,
        ge=0,
        le=232,
        description="ROS_DOMAIN_ID: 0..232 (ROS 2's range; 0..101 keeps DDS peers off Linux's ephemeral ports)",
    )
    namespace: str = Field(default="/", description="the node's namespace ('/' for none, or /a/b)")
    node: str = Field(default="ebplan", description="the node's name")
    topics: Ros2TopicsConfig = Field(default=Ros2TopicsConfig(), description="the ROS 2 topic names")
    record_runs: bool = Field(
        default=False,
        description="every run's record also holds a rosbag2 directory (rosbag2/: ros2 bag play, Foxglove)",
    )

    @field_validator("namespace")
    @classmethod
    def _namespace(cls, v: str) -> str:
        from controller.ros2.graph import check_namespace

        return check_namespace(v)

    @field_validator("node")
    @classmethod
    def _node(cls, v: str) -> str:
        from controller.ros2.graph import check_node_name

        return check_node_name(v)

    @model_validator(mode="after")
    def _topics(self) -> Ros2Config:
        from controller.ros2.graph import RosNameError, resolve_topic

        seen: dict[str, str] = {}
        for role in Ros2TopicsConfig.model_fields:
            try:
                full = resolve_topic(getattr(self.topics, role), self.namespace, self.node)
            except RosNameError as exc:
                raise ValueError(f"topics.{role}: {exc}") from None
            if full in seen:
                raise ValueError(f"topics.{role} and topics.{seen[full]} are both {full}: one topic per stream")
            seen[full] = role
        return self


class TelemetryConfig(Frozen):
    """Zenoh telemetry: keys under ``<prefix>/<robot_id>``; session peer mode, scouting off."""

    enabled: bool = Field(
        default=True, description="publish telemetry and serve the configuration (the daemon's commands need it)"
    )
    prefix: str = Field(default="ebplan", description="the first part of every key: <prefix>/<robot_id>/…")
    robot_id: str = Field(default="tetis", description="this robot's key chunk: <prefix>/<robot_id>/…")
    mode: Literal["peer", "client", "router"] = Field(
        default="peer", description="the Zenoh session's mode (scouting off in every mode: explicit endpoints only)"
    )
    listen: list[str] = Field(
        default_factory=lambda: ["tcp/127.0.0.1:7447"],
        description="Zenoh endpoints the session listens on (default loopback only)",
    )
    connect: list[str] = Field(
        default_factory=list, description="Zenoh endpoints the session connects to (a router, a cell controller)"
    )
    capacity: int = Field(
        default=1024,
        ge=1,
        le=1_000_000,
        description="samples buffered between the control loop and the publisher thread (a full buffer drops, counted)",
    )
    decimation: int = Field(default=1, ge=1, le=100_000, description="publish every N-th control tick")
    history_s: float = Field(
        default=10.0,
        ge=0.0,
        le=600.0,
        description="seconds of samples each stream keeps for subscribers that arrive late "
        "(ebplan record/view started after the service get the run from its "
        "first tick); 0: no cache [s]",
    )
    zenoh: dict[str, Any] = Field(
        default_factory=dict, description="Zenoh config fragment merged last (TLS, usrpwd, ACL)"
    )
    ros2: Ros2Config = Field(default=Ros2Config(), description="the telemetry also as ROS 2 topics (rmw_zenoh, Jazzy)")

    @field_validator("prefix")
    @classmethod
    def _prefix(cls, v: str) -> str:
        problem = key_problem(v.strip("/"))
        if problem is not None:
            raise ValueError(f"not a Zenoh key: {problem}")
        return v

    @field_validator("robot_id")
    @classmethod
    def _robot_id(cls, v: str) -> str:
        problem = key_problem(v, single_chunk=True)
        if problem is not None:
            raise ValueError(f"not a Zenoh key chunk: {problem}")
        return v

    @field_validator("listen", "connect")
    @classmethod
    def _endpoints(cls, v: list[str]) -> list[str]:
        for k, endpoint in enumerate(v):
            problem = endpoint_problem(endpoint)
            if problem is not None:
                raise ValueError(f"entry {k}: {problem}")
        if len(set(v)) != len(v):
            raise ValueError(f"an endpoint is listed twice: {v}")
        return v

    @model_validator(mode="after")
    def _ros2(self) -> TelemetryConfig:
        if self.ros2.enabled and not self.enabled:
            raise ValueError("ros2.enabled: the ROS 2 topics go out on the telemetry's Zenoh session (enabled = true)")
        return self

    @property
    def key_prefix(self) -> str:
        return f"{self.prefix.strip('/')}/{self.robot_id}"


class ServiceConfig(Frozen):
    """The configuration of ``ebplan run``."""

    robot: RobotConfig = Field(
        default=RobotConfig(),
        description="the robot model: inverse kinematics of task paths, the dynamic energy tables, the built-in limits",
    )
    path: PathConfig = Field(
        description="the path the robot follows, f(s) for s from 0 to 1 (the daemon's default path)"
    )
    lifted: LiftedConfig = Field(
        description="the lifted system that times the path (thesis timing); its dt_s is the control period"
    )
    planner: PlannerConfig = Field(
        description="the planner: its timing (thesis or optimal), update rule, energy model and prediction rate"
    )
    control: VelocityControlConfig = Field(
        default=VelocityControlConfig(),
        description="the joint velocity command sent to the drives: u = q̇_d + k (q_d − q), clamped",
    )
    limits: LimitsConfig = Field(
        default=LimitsConfig(),
        description="joint limits over the robot's built-in ones: the planner, the guard and the jog keep them",
    )
    budget: BudgetSourceConfig = Field(
        default=BudgetSourceConfig(),
        description="where the remaining budget comes from (drive currents, a battery reading, the model)",
    )
    drives: Epos2Config = Field(
        description="the CAN bus and the EPOS2 axes on it: the driver's own model (drivers/epos2/config.py)"
    )
    sim: SimConfig = Field(
        default=SimConfig(),
        description="the embedded simulation: simulated EPOS2 drives moving a simulated robot in this process",
    )
    loops: LoopsConfig = Field(default=LoopsConfig(), description="run limits and the trace's persistence")
    telemetry: TelemetryConfig = Field(
        default=TelemetryConfig(), description="Zenoh telemetry and the daemon's command session"
    )
    guard: GuardConfig = Field(
        default=GuardConfig(), description="the setpoint guard between the planner and the drives, and its start check"
    )
    #: named paths the daemon can run besides ``[path]`` (``ebplan ctl run --path NAME``)
    paths: dict[str, PathConfig] = Field(
        default_factory=dict,
        description="named paths besides [path] the daemon runs (ebplan ctl run --path NAME), each a [path] table",
    )
    commands: CommandsConfig = Field(
        default=CommandsConfig(),
        description="who may connect to the daemon and who may command it (Zenoh usrpwd login, ACL, lease)",
    )
    commissioning: CommissioningConfig = Field(
        default=CommissioningConfig(),
        description="whether the robot was commissioned (docs/commissioning.md), and the jog and goto-start moves",
    )

    @field_validator("paths")
    @classmethod
    def _path_names(cls, v: dict[str, PathConfig]) -> dict[str, PathConfig]:
        for name in v:
            problem = key_problem(name, single_chunk=True)
            if problem is not None or name == "default":
                raise ValueError(f"{name!r}: a path name is one key chunk and not 'default' ([path] is)")
        return v

    @model_validator(mode="after")
    def _consistent(self) -> ServiceConfig:
        n = len(self.drives.axes)
        self._timing(n)
        if self.path.space == "joint" and self.path.dim != n:
            raise ValueError(f"path: a joint path needs one component per drive axis ({n}), got {self.path.dim}")
        for name, named in self.paths.items():
            if named.space == "joint" and named.dim != n:
                raise ValueError(
                    f"paths.{name}: a joint path needs one component per drive axis ({n}), got {named.dim}"
                )
        if self.sim.enabled and self.drives.interface != "virtual":
            raise ValueError('sim.enabled: the embedded simulation runs on drives.interface = "virtual"')
        if self.sim.enabled and len(self.sim.kt_nm_per_a) != n:
            raise ValueError(f"sim.kt_nm_per_a: need {n} entries (one per axis)")
        for name, count in self.limits.lengths().items():
            if count != n:
                raise ValueError(f"limits.{name}: need {n} entries (one per axis), got {count}")
        copper = self.planner.energy.copper
        if copper is not None and len(copper.resistance_ohm) != n:
            raise ValueError(
                f"planner.energy.copper: need {n} entries per list (one per axis), got {len(copper.resistance_ohm)}"
            )
        if self.planner.energy_model == "dynamic" and self.planner.energy_sum != "integral":
            raise ValueError('planner.energy_sum: the dynamic model needs "integral"')
        if self.planner.model_correction == "online" and self.budget.source == "reservoir":
            raise ValueError(
                'planner.model_correction: "online" needs a metered consumption '
                '(budget.source = "currents"); a reservoir reading mixes consumption '
                "with budget changes"
            )
        if self.budget.source == "reservoir" and not self.telemetry.enabled:
            raise ValueError('budget.source: "reservoir" needs telemetry.enabled (the Zenoh session)')
        bad = [j for j in self.sim.stuck_joints if not 1 <= j <= n]
        if bad:
            raise ValueError(f"sim.stuck_joints: joints are numbered 1..{n}, got {bad}")
        bad = [h.joint for h in self.sim.home if not 1 <= h.joint <= n]
        if bad:
            raise ValueError(f"sim.home: joints are numbered 1..{n}, got {bad}")
        self._plannable(n)
        return self

    def _plannable(self, n: int) -> None:
        """What the planner would refuse, or could not make within ``[loops]``'s bounds, checked from
        the numbers before any table is built (:mod:`controller.config.bounds`)."""
        from controller.config.bounds import service_problems

        units = self.budget.initial / self.budget.measured_per_model
        if not math.isfinite(units):
            raise ValueError(
                f"budget.initial / budget.measured_per_model = {self.budget.initial:g} / "
                f"{self.budget.measured_per_model:g} is not a finite number of planner units"
            )
        robot = self.robot.model if self.robot.urdf is None else "urdf"
        limits = self.limits.resolve(robot, n)
        for where, path in [("path", self.path), *((f"paths.{k}", v) for k, v in self.paths.items())]:
            problems = service_problems(self, path, where, limits)
            if problems:
                raise ValueError("; ".join(problems))

    def _timing(self, n: int) -> None:
        """What the driver, the bus and the trace would reject later: SYNC period vs heartbeats,
        bus load, trace size."""
        from controller.trace.schema import TraceSchema

        dt = self.lifted.dt_s
        if not 0.001 <= dt <= 1.0:
            raise ValueError(f"lifted.dt_s: the service's control (SYNC) period must be in [0.001, 1] s, got {dt}")
        problem = timing_problem(self.drives, dt, period="lifted.dt_s")
        if problem is not None:
            raise ValueError(f"drives.{problem}")
        if self.sim.enabled and self.sim.step_s > dt:
            raise ValueError(f"sim.step_s: {self.sim.step_s} s must not exceed the control period {dt} s")
        rows = int(self.loops.max_duration_s / dt) + 10
        mib = rows * len(TraceSchema(joints=n).columns) * 8 / 2**20
        if mib > self.loops.max_trace_mib:
            raise ValueError(
                f"loops.max_duration_s: {self.loops.max_duration_s} s at lifted.dt_s = {dt} s is "
                f"{rows} trace rows ({mib:.0f} MiB), above loops.max_trace_mib = "
                f"{self.loops.max_trace_mib}"
            )


def commissioning_problem(cfg: ServiceConfig) -> str | None:
    """Why ``cfg`` must not run a path (not commissioned), or None."""
    if cfg.commissioning.done:
        return None
    return (
        "refused: this configuration is not commissioned (commissioning.done = false): measure and "
        "enter the axis signs, zero offsets or homing, gear ratios, k_t and limits, walk "
        "docs/commissioning.md (ebplan drives scan, jog, home, a first run at a low budget), then set "
        "commissioning.done = true"
    )


# ------------------------------------------------------------------------------ loading
def default_service_config_path() -> Path:
    """The embedded demo's configuration, shipped inside the package (``controller/config/demo.toml``)."""
    return Path(__file__).resolve().parent / "demo.toml"


def load_service_config(path: str | Path | None = None, overrides: Sequence[str] = ()) -> ServiceConfig:
    """Reads a TOML file (default: the shipped demo), applies ``--set`` overrides, validates."""
    p = Path(path) if path is not None else default_service_config_path()
    if not p.is_file():
        raise ConfigError(f"configuration file {str(p)!r} not found")
    data = read_toml_file(p)
    for text in overrides:
        parts, value = parse_override(text)
        set_dotted(data, parts, value)
    if overrides:
        check_nesting(data, f"{p} with its --set overrides")
    try:
        return ServiceConfig.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc)) from None
