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

from pydantic import Field, ValidationError, ValidationInfo, field_validator, model_validator

from controller.config.checks import cyclic_bus_load, endpoint_problem, key_problem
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
from drivers.epos2.models import MODEL_SUBINDEX_FIELDS, model


class RobotConfig(Frozen):
    """The robot model used for inverse kinematics and the joint mapping of task paths."""

    model: Literal["one-joint", "rr-planar", "tetis"] = "tetis"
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

    source: Literal["currents", "reservoir", "model"] = "currents"
    initial: float = Field(default=1.0, gt=0.0, description="initial budget in the source's units")
    measured_per_model: float = Field(
        default=1.0,
        gt=0.0,
        description=("eq. 3.22: measured energy per planner unit (e.g. A·rad per J); ebplan calibrate prints it"),
    )
    reservoir_key: str = Field(default="battery", description="key under the telemetry prefix")
    reservoir_unit: Literal["joules", "percent"] = "joules"
    reservoir_capacity_j: float | None = Field(default=None, gt=0.0)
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


class HomingModel(Frozen):
    """Homing with the EPOS2's Homing Mode, for an axis whose hardware has a reference (a home
    switch, the encoder index). ``method`` is 0x6098: 35 actual position, 23 / 27 home switch
    positive / negative speed, 7 / 11 the same then the index pulse, 34 / 33 index positive /
    negative speed (``drivers/epos2/models.toml [homing]``). Motor-side units, as the drive takes
    them. After homing 0x6064 reads ``-home_offset_qc`` at the home position found."""

    method: Literal[35, 23, 27, 7, 11, 34, 33]
    speed_switch_rpm: int = Field(default=100, ge=1, le=25000, description="0x6099:01 switch search [rpm]")
    speed_zero_rpm: int = Field(default=10, ge=1, le=25000, description="0x6099:02 zero (edge/index) search [rpm]")
    acceleration_rpm_s: int = Field(default=1000, ge=1, le=0xFFFF_FFFF, description="0x609A [rpm/s]")
    home_offset_qc: int = Field(default=0, ge=-(2**31), le=2**31 - 1, description="0x607C [qc]")
    timeout_s: float = Field(
        default=60.0,
        gt=0.0,
        le=3600.0,
        description=("give up (halt, exit 1) when the home is not attained within this long [s]"),
    )


class AxisModel(Frozen):
    """One EPOS2 axis (see ``drivers.epos2.AxisConfig``).

    ``model`` names the drive (``drivers/epos2/models.toml``): its identity is checked at start-up
    and its ranges bound the motor limits 0x6410 (a value outside them fails here, naming the
    field). The encoder fields must match what is stored on the drive (checked at start-up).
    """

    node_id: int = Field(ge=1, le=127)
    model: Literal["24/2", "24/5", "50/5", "70/10"] = "70/10"
    gear_ratio: float = Field(default=100.0, gt=0.0)
    encoder_lines: int = Field(default=500, ge=16, le=2_500_000, description="0x2210:01 pulses per revolution")
    sensor_type: Literal[1, 2] = Field(default=1, description="0x2210:02: encoder with (1) / without (2) index")
    sensor_polarity: int = Field(default=0, ge=0, le=0xFFFF, description="0x2210:04 (bit 0: encoder inverted)")
    max_velocity_rpm: int = Field(default=8000, ge=1, le=25000)
    acceleration_rpm_s: int = Field(default=10000, ge=1)
    deceleration_rpm_s: int = Field(default=10000, ge=1)
    quick_stop_deceleration_rpm_s: int = Field(default=10000, ge=1)
    continuous_current_ma: int | None = Field(default=None, description="0x6410:01 [mA], written when given")
    output_current_ma: int | None = Field(default=None, description="0x6410:02 [mA], written when given")
    thermal_time_constant_100ms: int | None = Field(default=None, description="0x6410:05 [100 ms], written when given")
    sign: Literal[1, -1] = Field(
        default=1,
        description=(
            "+1 / -1: q_joint = sign * (encoder angle / gear_ratio) + zero_offset_rad (drivers/epos2/joints.py)"
        ),
    )
    zero_offset_rad: float = Field(
        default=0.0,
        ge=-100.0,
        le=100.0,
        description=("the joint angle where the encoder reads 0 (power-up position, or the home position found) [rad]"),
    )
    homing: HomingModel | None = Field(default=None, description="how this axis homes; none: no reference")

    @field_validator("continuous_current_ma", "output_current_ma", "thermal_time_constant_100ms")
    @classmethod
    def _within_model(cls, value: int | None, info: ValidationInfo) -> int | None:
        name = info.data.get("model")
        if value is None or name is None or info.field_name is None:
            return value
        m = model(name)
        lim = m.limit(info.field_name)
        if value not in lim:
            sub = {f: k for k, f in MODEL_SUBINDEX_FIELDS.items()}[info.field_name]
            raise ValueError(
                f"{value} outside {lim.low}..{lim.high}, the range of 0x6410:{sub:02X} on an "
                f"EPOS2 {m.name} ({m.status})"
            )
        return value

    @model_validator(mode="after")
    def _homing(self) -> AxisModel:
        h = self.homing
        if h is None:
            return self
        for name in ("speed_switch_rpm", "speed_zero_rpm"):
            if getattr(h, name) > self.max_velocity_rpm:
                raise ValueError(
                    f"homing.{name}: {getattr(h, name)} rpm above max_velocity_rpm = {self.max_velocity_rpm} (0x607F)"
                )
        if h.speed_zero_rpm > h.speed_switch_rpm:
            raise ValueError(
                f"homing.speed_zero_rpm: {h.speed_zero_rpm} rpm above speed_switch_rpm = "
                f"{h.speed_switch_rpm} (the edge is searched slower than the switch)"
            )
        if h.method in (7, 11, 34, 33) and self.sensor_type != 1:
            raise ValueError(
                f"homing.method: {h.method} needs the encoder's index pulse, but sensor_type = "
                f"{self.sensor_type} (0x2210:02: 1 = encoder with index)"
            )
        return self


class DrivesConfig(Frozen):
    """The CAN bus and the EPOS2 axes (one per path joint)."""

    interface: Literal["virtual", "socketcand", "socketcan"] = "virtual"
    channel: str = Field(
        default="ebplan0",
        min_length=1,
        max_length=64,
        description=("socketcan: the interface (can0); socketcand: the server's bus; virtual: a name"),
    )
    host: str = Field(default="127.0.0.1", min_length=1, description="socketcand server")
    port: int = Field(default=29536, ge=1, le=65535)
    connect_timeout_s: float = Field(
        default=2.0, gt=0.0, le=30.0, description=("socketcand: give up connecting to the server after this long [s]")
    )
    bitrate: int = Field(default=1_000_000, ge=10_000, le=1_000_000, description="bit/s")
    max_bus_load: float = Field(
        default=0.5,
        gt=0.0,
        le=0.9,
        description=("refuse a configuration whose cyclic frames take more than this fraction of the bitrate"),
    )
    axes: list[AxisModel] = Field(default_factory=lambda: [AxisModel(node_id=i) for i in (1, 2, 3, 4)])
    host_node_id: int = Field(default=0x7F, ge=1, le=127, description="node id of the host's heartbeat")
    consumer_heartbeat_ms: int = Field(
        default=250,
        ge=10,
        le=65535,
        description=(
            "0x1016 of every drive: it stops when the host is silent this long [ms]; must exceed the "
            "control period by > 5 ms"
        ),
    )
    producer_heartbeat_ms: int = Field(default=100, ge=1, le=65535, description="0x1017: drive heartbeat [ms]")
    drive_heartbeat_timeout_s: float = Field(
        default=0.35,
        gt=0.0,
        le=10.0,
        description=("the host declares a drive lost after this silence [s]; must exceed producer_heartbeat_ms"),
    )
    master_listen_s: float = Field(
        default=0.3,
        ge=0.0,
        le=10.0,
        description=(
            "before taking the bus, listen this long for another master (SYNC or NMT) and refuse if "
            "one is there [s]; 0 = do not listen"
        ),
    )

    @field_validator("channel", "host")
    @classmethod
    def _no_space(cls, v: str) -> str:
        if v.strip() != v or any(c.isspace() for c in v):
            raise ValueError(f"no whitespace allowed, got {v!r}")
        return v

    @model_validator(mode="after")
    def _ids(self) -> DrivesConfig:
        ids = [a.node_id for a in self.axes]
        dup = sorted({i for i in ids if ids.count(i) > 1})
        if dup:
            raise ValueError(f"axes: node ids must be unique, {dup} used twice ({ids})")
        if self.host_node_id in ids:
            raise ValueError(
                f"host_node_id: {self.host_node_id} is also an axis's node id ({ids}); the host "
                "heartbeat would collide with that drive's"
            )
        if self.drive_heartbeat_timeout_s * 1000.0 <= self.producer_heartbeat_ms:
            raise ValueError(
                f"drive_heartbeat_timeout_s: {self.drive_heartbeat_timeout_s} s must exceed the "
                f"drives' heartbeat period producer_heartbeat_ms = {self.producer_heartbeat_ms} ms"
            )
        return self


class SimHomeModel(Frozen):
    """The homing hardware of one simulated joint, in raw motor quadcounts (what the encoder counts
    from the simulated robot's start pose; ``sim/devices/epos2/homing.py``)."""

    joint: int = Field(ge=1, description="1-based")
    switch_qc: float | None = Field(default=None, description="the home switch's negative edge; none: no switch")
    switch_width_qc: float = Field(default=2000.0, gt=0.0)
    index_qc: float = Field(default=0.0, description="an index pulse at index_qc + k * 4 * encoder_lines")


class SimConfig(Frozen):
    """The embedded simulation: simulated EPOS2 drives on the same bus, moving a simulated robot.

    ``enabled = true`` (the demo default) starts them in this process on a ``virtual`` bus.
    Currents follow the robot's inverse dynamics: ``i = τ / (k_t G)``.
    """

    enabled: bool = False
    velocity_lag_s: float = Field(default=0.01, gt=0.0, le=10.0, description="drive velocity lag [s]")
    kt_nm_per_a: list[float] = Field(default_factory=lambda: [0.0242, 0.0242, 0.0187, 0.0187])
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


class TelemetryConfig(Frozen):
    """Zenoh telemetry: keys under ``<prefix>/<robot_id>``; session peer mode, scouting off."""

    enabled: bool = True
    prefix: str = "ebplan"
    robot_id: str = "tetis"
    mode: Literal["peer", "client", "router"] = "peer"
    listen: list[str] = Field(default_factory=lambda: ["tcp/127.0.0.1:7447"])
    connect: list[str] = Field(default_factory=list)
    capacity: int = Field(default=1024, ge=1, le=1_000_000)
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

    @property
    def key_prefix(self) -> str:
        return f"{self.prefix.strip('/')}/{self.robot_id}"


class ServiceConfig(Frozen):
    """The configuration of ``ebplan run``."""

    robot: RobotConfig = RobotConfig()
    path: PathConfig
    lifted: LiftedConfig
    planner: PlannerConfig
    control: VelocityControlConfig = VelocityControlConfig()
    limits: LimitsConfig = LimitsConfig()
    budget: BudgetSourceConfig = BudgetSourceConfig()
    drives: DrivesConfig = DrivesConfig()
    sim: SimConfig = SimConfig()
    loops: LoopsConfig = LoopsConfig()
    telemetry: TelemetryConfig = TelemetryConfig()
    guard: GuardConfig = GuardConfig()
    #: named paths the daemon can run besides ``[path]`` (``ebplan ctl run --path NAME``)
    paths: dict[str, PathConfig] = Field(default_factory=dict)
    commands: CommandsConfig = CommandsConfig()
    commissioning: CommissioningConfig = CommissioningConfig()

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
        d = self.drives
        if not 0.001 <= dt <= 1.0:
            raise ValueError(f"lifted.dt_s: the service's control (SYNC) period must be in [0.001, 1] s, got {dt}")
        if d.consumer_heartbeat_ms <= 1000.0 * dt + 5.0:
            raise ValueError(
                f"drives.consumer_heartbeat_ms: {d.consumer_heartbeat_ms} ms must exceed the control "
                f"period lifted.dt_s = {dt * 1000:g} ms by more than 5 ms (the host heartbeat is sent "
                "once per period)"
            )
        if d.drive_heartbeat_timeout_s <= dt:
            raise ValueError(
                f"drives.drive_heartbeat_timeout_s: {d.drive_heartbeat_timeout_s} s must exceed the "
                f"control period lifted.dt_s = {dt} s"
            )
        load = cyclic_bus_load(n, dt, d.bitrate, d.producer_heartbeat_ms / 1000.0)
        if load > d.max_bus_load:
            raise ValueError(
                f"drives: the cyclic traffic of {n} axes at lifted.dt_s = {dt} s takes {load:.1%} of "
                f"drives.bitrate = {d.bitrate} bit/s, above drives.max_bus_load = {d.max_bus_load:.0%}"
            )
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
