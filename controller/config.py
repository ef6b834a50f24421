"""Pydantic models of the whole configuration (TOML files); reads no file itself but for ``load``.

Every model is frozen, forbids unknown keys and rejects NaN/inf, so a typo or a bad value fails
before anything starts, with the field's dotted name (:class:`ConfigError`). The planner-side
models (path, lifted system, planner) are shared with the scenario files of ``sim/scenarios``.

``--set dotted.key=value`` overrides are parsed as TOML values (numbers, strings, arrays, inline
tables); a bare word that is not valid TOML is taken as a string.

The service configuration (:class:`ServiceConfig`): robot, path, lifted system (its ``dt_s``
is the control period), planner (``predict_every`` sets the prediction rate), control law,
budget source, drives, simulated plant, loops and telemetry. The shipped default is
``deploy/config.toml``: the embedded demo (simulated EPOS2 drives and a simulated Tetis).
"""

from __future__ import annotations

import copy
import math
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path as FsPath
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from controller.planner import (
    FourierPath,
    LiftedSystem,
    LinePath,
    Path,
    PlannerParams,
    SinusoidPath,
    SinusoidTerm,
    SplinePath,
    thesis_system,
)
from controller.planner.correction import ModelCorrection
from controller.planner.lifted import system_from_poles


class ConfigError(ValueError):
    """A configuration that cannot be loaded or does not validate (the message names the field)."""


class Frozen(BaseModel):
    """Base of every configuration model."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)


# ------------------------------------------------------------------------------ planner side
class SinusoidTermConfig(Frozen):
    """``amplitude · sin(omega_pi·π·s + phase)`` (``kind = "cos"``: cosine) on ``component``."""

    component: int = Field(ge=0)
    amplitude: float
    omega_pi: float = Field(description="angular frequency in s, in multiples of π")
    phase: float = 0.0
    kind: Literal["sin", "cos"] = "sin"


class PathConfig(Frozen):
    """The path ``f(s)``: ``sinusoid`` (offset + terms), ``fourier`` (Table 4.1 form), ``line``
    (``start`` → ``end``) or ``spline`` (C² cubic through ``waypoints``, optional ``knots``)."""

    kind: Literal["sinusoid", "fourier", "line", "spline"]
    space: Literal["joint", "task"] = "joint"
    offset: list[float] = Field(default_factory=list)
    terms: list[SinusoidTermConfig] = Field(default_factory=list)
    a0: list[float] = Field(default_factory=list)
    a: list[list[float]] = Field(default_factory=list)
    b: list[list[float]] = Field(default_factory=list)
    omega_pi: float = 0.0
    start: list[float] = Field(default_factory=list)
    end: list[float] = Field(default_factory=list)
    waypoints: list[list[float]] = Field(default_factory=list)
    knots: list[float] | None = None
    grid_n: int | None = Field(default=None, ge=2, le=1_000_000, description="tabulation nodes (default adaptive)")

    @model_validator(mode="after")
    def _check(self) -> PathConfig:
        if self.kind == "sinusoid" and not self.offset:
            raise ValueError("a sinusoid path needs `offset`")
        if self.kind == "fourier" and (not self.a0 or self.omega_pi <= 0):
            raise ValueError("a fourier path needs `a0`, `a`, `b` and `omega_pi` > 0")
        if self.kind == "line" and (not self.start or len(self.start) != len(self.end)):
            raise ValueError("a line path needs `start` and `end` of equal length")
        if self.kind == "spline" and len(self.waypoints) < 2:
            raise ValueError("a spline path needs at least two `waypoints`")
        return self

    @property
    def dim(self) -> int:
        if self.kind == "spline":
            return len(self.waypoints[0])
        return len({"sinusoid": self.offset, "fourier": self.a0, "line": self.start}[self.kind])

    def build(self) -> Path:
        """The planner path (raises the planner's PathError on inconsistent coefficients)."""
        if self.kind == "sinusoid":
            terms = [SinusoidTerm(t.component, t.amplitude, t.omega_pi * math.pi, t.phase, t.kind)
                     for t in self.terms]
            return SinusoidPath(self.offset, terms, space=self.space)
        if self.kind == "fourier":
            return FourierPath(self.a0, self.a, self.b, self.omega_pi * math.pi, space=self.space)
        if self.kind == "spline":
            return SplinePath(self.waypoints, self.knots, space=self.space)
        return LinePath(self.start, self.end, space=self.space)


class LiftedConfig(Frozen):
    """The lifted system, sampled at the control period ``dt_s``.

    Either the thesis family (``a``: ``A_z = [[0,1,0],[0,0,1],[-a,-1,-2]]``, ``B_z = [0,0,a]``)
    or three real negative ``poles`` [1/s] with a ``dc_gain``.
    """

    a: float | None = Field(default=None, gt=0.0)
    poles: tuple[float, float, float] | None = None
    dc_gain: float = Field(default=1.0, gt=0.0)
    dt_s: float = Field(gt=0.0, le=10.0, description="control period [s]")
    horizon_max: int = Field(ge=1, le=5_000_000, description="longest horizon tabulated [ticks]")

    @model_validator(mode="after")
    def _one(self) -> LiftedConfig:
        if (self.a is None) == (self.poles is None):
            raise ValueError("give exactly one of `a` (thesis family) and `poles`")
        return self

    def build(self) -> LiftedSystem:
        a_z, b_z = thesis_system(self.a) if self.a is not None else system_from_poles(self.poles, self.dc_gain)  # type: ignore[arg-type]
        return LiftedSystem(a_z, b_z, self.dt_s, self.horizon_max)


class PlannerConfig(Frozen):
    """Maps onto :class:`controller.planner.PlannerParams` (same names) plus ``v0``."""

    v0: float = Field(gt=0.0)
    mu: float = Field(gt=0.0)
    update: Literal["fixed-gain", "newton"] = "fixed-gain"
    energy_sum: Literal["per-sample", "integral"] = "per-sample"
    derivative: Literal["total", "fixed-horizon"] = "total"
    armijo: bool = False
    predict_every: int = Field(default=1, ge=1)
    v_min: float | None = None
    v_max: float = Field(default=1e9, gt=0.0)
    stride_nodes: int = Field(default=0, ge=0)
    freeze_ticks: int = Field(default=0, ge=0, description="hold v when fewer ticks remain (0: never)")
    energy_model: Literal["linearized", "dynamic"] = "linearized"
    model_correction: Literal["none", "online"] = Field(default="none", description=(
        "online: scale the prediction by the measured/model energy ratio of the executed ticks "
        "(controller.planner.correction); none: the thesis"))
    correction_prior: float = Field(default=0.02, gt=0.0, description=(
        "weight of the prior κ = 1, as a fraction of the initial budget"))
    correction_limits: tuple[float, float] = Field(default=(0.5, 2.0), description="[κ_min, κ_max]")

    @model_validator(mode="after")
    def _correction_limits(self) -> PlannerConfig:
        lo, hi = self.correction_limits
        if not 0.0 < lo <= 1.0 <= hi:
            raise ValueError(f"correction_limits: need 0 < min <= 1 <= max, got {list(self.correction_limits)}")
        return self

    def correction(self, initial_budget: float) -> ModelCorrection | None:
        """The online model correction of a run with this initial budget (planner units), or None."""
        if self.model_correction == "none":
            return None
        return ModelCorrection(initial_budget, self.correction_prior, self.correction_limits)

    def to_params(self) -> PlannerParams:
        return PlannerParams(mu=self.mu, update=self.update, energy_sum=self.energy_sum,
                             derivative=self.derivative, armijo=self.armijo,
                             predict_every=self.predict_every, v_min=self.v_min, v_max=self.v_max,
                             stride_nodes=self.stride_nodes, freeze_ticks=self.freeze_ticks)


# ------------------------------------------------------------------------------ service side
class RobotConfig(Frozen):
    """The robot model used for inverse kinematics and the joint mapping of task paths."""

    model: Literal["one-joint", "rr-planar", "tetis"] = "tetis"
    urdf: str | None = Field(default=None, description="a URDF file instead of the built-in")
    q_seed: list[float] | None = Field(default=None, description="IK seed for the path start [rad]")


class ControlConfig(Frozen):
    """Joint velocity command ``u = q̇_d + k (q_d − q)`` sent to velocity-mode drives.

    Task-space paths are mapped to joint space at start-up (IK on the path grid), so the loop
    needs no Jacobian (eq. 4.12 becomes its joint-space form, which keeps the tick free of numpy
    allocations).
    """

    k_per_s: float = Field(default=4.0, ge=0.0, description="position gain [1/s]")
    max_joint_velocity_rad_s: float = Field(default=3.0, gt=0.0)
    start_tolerance_rad: float = Field(default=0.05, gt=0.0,
                                       description="refuse to start farther than this from f(0)")


class BudgetSourceConfig(Frozen):
    """Where the remaining budget comes from (Remark 5, §5.1).

    source:
        ``currents`` — eq. 5.1 ``J_est = Σ|i|ᵀ|q̇|Δt`` from the drives [A·rad]; remaining =
        ``initial − J_est``;
        ``reservoir`` — the battery state published on ``<telemetry prefix>/<reservoir_key>``
        (JSON ``{"joules": x}`` or ``{"percent": p}``, percent of ``reservoir_capacity_j``);
        ``model`` — ``initial`` minus the planner's own model of the executed ticks.
    The planner gets ``calibration_ratio × remaining`` (eq. 3.22: planner units per measured
    unit, found with ``ebplan calibrate``).
    """

    source: Literal["currents", "reservoir", "model"] = "currents"
    initial: float = Field(default=1.0, gt=0.0, description="initial budget in the source's units")
    calibration_ratio: float = Field(default=1.0, gt=0.0)
    reservoir_key: str = "battery"
    reservoir_unit: Literal["joules", "percent"] = "joules"
    reservoir_capacity_j: float | None = Field(default=None, gt=0.0)
    reservoir_timeout_s: float = Field(default=2.0, gt=0.0, description="stale reservoir → stop")
    overspend_tolerance: float = Field(default=0.02, ge=0.0, le=1.0, description=(
        "fraction of the initial budget a meter may run below zero (measurement lag at the path "
        "end) and still be read as 0 (exhausted); beyond it the planner sees the overspend and stops"))

    @model_validator(mode="after")
    def _capacity(self) -> BudgetSourceConfig:
        if self.source == "reservoir" and self.reservoir_unit == "percent" and self.reservoir_capacity_j is None:
            raise ValueError("a reservoir in percent needs `reservoir_capacity_j`")
        return self


class AxisModel(Frozen):
    """One EPOS2 axis (see ``drivers.epos2.AxisConfig``)."""

    node_id: int = Field(ge=1, le=127)
    gear_ratio: float = Field(default=100.0, gt=0.0)
    encoder_lines: int = Field(default=500, gt=0)
    max_velocity_rpm: int = Field(default=8000, ge=1, le=25000)
    acceleration_rpm_s: int = Field(default=10000, ge=1)
    deceleration_rpm_s: int = Field(default=10000, ge=1)
    quick_stop_deceleration_rpm_s: int = Field(default=10000, ge=1)


class DrivesConfig(Frozen):
    """The CAN bus and the EPOS2 axes (one per path joint)."""

    interface: Literal["virtual", "socketcand", "socketcan"] = "virtual"
    channel: str = "ebplan0"
    host: str = "127.0.0.1"
    port: int = Field(default=29536, ge=1, le=65535)
    bitrate: int = Field(default=1_000_000, ge=10_000, le=1_000_000)
    axes: list[AxisModel] = Field(default_factory=lambda: [AxisModel(node_id=i) for i in (1, 2, 3, 4)])
    host_node_id: int = Field(default=0x7F, ge=1, le=127)
    consumer_heartbeat_ms: int = Field(default=250, ge=10, le=65535)
    producer_heartbeat_ms: int = Field(default=100, ge=1, le=65535)
    drive_heartbeat_timeout_s: float = Field(default=0.35, gt=0.0)


class SimConfig(Frozen):
    """The embedded simulation: simulated EPOS2 drives on the same bus, moving a simulated robot.

    ``enabled = true`` (the demo default) starts them in this process on a ``virtual`` bus.
    Currents follow the robot's inverse dynamics: ``i = τ / (k_t G)``.
    """

    enabled: bool = False
    velocity_lag_s: float = Field(default=0.01, gt=0.0)
    kt_nm_per_a: list[float] = Field(default_factory=lambda: [0.0242, 0.0242, 0.0187, 0.0187])
    payload_kg: float = Field(default=0.2, ge=0.0, description="unmodelled end-effector payload")
    step_s: float = Field(default=0.002, gt=0.0)


class LoopsConfig(Frozen):
    """Run limits; the control period is ``lifted.dt_s``, predictions every ``planner.predict_every``."""

    ramp_down_s: float = Field(default=0.3, ge=0.0, description="velocity ramp to 0 on stop")
    max_duration_s: float = Field(default=300.0, gt=0.0)
    hold_at_end_s: float = Field(default=0.2, ge=0.0)
    trace_flush_s: float = Field(default=0.5, gt=0.0, le=3600.0, description=(
        "with --out: append the new trace rows to trace.csv every this many seconds (a thread, "
        "not the control loop); a killed service loses at most this much of its trace"))


class TelemetryConfig(Frozen):
    """Zenoh telemetry: keys under ``<prefix>/<robot_id>``; session peer mode, scouting off."""

    enabled: bool = True
    prefix: str = "ebplan"
    robot_id: str = "tetis"
    mode: Literal["peer", "client", "router"] = "peer"
    listen: list[str] = Field(default_factory=lambda: ["tcp/127.0.0.1:7447"])
    connect: list[str] = Field(default_factory=list)
    capacity: int = Field(default=1024, ge=1)
    decimation: int = Field(default=1, ge=1, description="publish every N-th control tick")
    zenoh: dict[str, Any] = Field(default_factory=dict,
                                  description="Zenoh config fragment merged last (TLS, usrpwd, ACL)")

    @property
    def key_prefix(self) -> str:
        return f"{self.prefix.strip('/')}/{self.robot_id}"


class ServiceConfig(Frozen):
    """The configuration of ``ebplan run``."""

    robot: RobotConfig = RobotConfig()
    path: PathConfig
    lifted: LiftedConfig
    planner: PlannerConfig
    control: ControlConfig = ControlConfig()
    budget: BudgetSourceConfig = BudgetSourceConfig()
    drives: DrivesConfig = DrivesConfig()
    sim: SimConfig = SimConfig()
    loops: LoopsConfig = LoopsConfig()
    telemetry: TelemetryConfig = TelemetryConfig()

    @model_validator(mode="after")
    def _consistent(self) -> ServiceConfig:
        n = len(self.drives.axes)
        if self.path.space == "joint" and self.path.dim != n:
            raise ValueError(f"path: a joint path needs one component per drive axis ({n}), got {self.path.dim}")
        if self.sim.enabled and self.drives.interface != "virtual":
            raise ValueError("sim.enabled: the embedded simulation runs on drives.interface = \"virtual\"")
        if self.sim.enabled and len(self.sim.kt_nm_per_a) != n:
            raise ValueError(f"sim.kt_nm_per_a: need {n} entries (one per axis)")
        if self.planner.energy_model == "dynamic" and self.planner.energy_sum != "integral":
            raise ValueError('planner.energy_sum: the dynamic model needs "integral"')
        if self.planner.model_correction == "online" and self.budget.source == "reservoir":
            raise ValueError('planner.model_correction: "online" needs a metered consumption '
                             '(budget.source = "currents"); a reservoir reading mixes consumption '
                             'with budget changes')
        return self


# ------------------------------------------------------------------------------ loading
def parse_override(text: str) -> tuple[list[str], Any]:
    """``dotted.key=value`` → (key path, value): the value parsed as TOML, else a bare string."""
    if "=" not in text:
        raise ConfigError(f"override {text!r}: expected dotted.key=value")
    key, raw = text.split("=", 1)
    key = key.strip()
    parts = key.split(".")
    if not key or any(not p for p in parts):
        raise ConfigError(f"override {text!r}: bad key {key!r}")
    try:
        value = tomllib.loads(f"x = {raw.strip()}")["x"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return parts, value


def deep_merge(base: dict[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """``over`` merged into a copy of ``base`` (tables merge, everything else replaces)."""
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), dict):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def set_dotted(data: dict[str, Any], parts: Sequence[str], value: Any) -> None:
    """Sets ``data[a][b]… = value`` for ``parts = [a, b, …]``, creating tables on the way."""
    node = data
    for i, p in enumerate(parts[:-1]):
        nxt = node.get(p)
        if nxt is None:
            nxt = {}
            node[p] = nxt
        if not isinstance(nxt, dict):
            raise ConfigError(f"--set {'.'.join(parts)}: {'.'.join(parts[: i + 1])} is not a table")
        node = nxt
    node[parts[-1]] = value


def format_validation_error(err: ValidationError, prefix: str = "") -> str:
    """One line per problem: ``dotted.field: message (got value)``."""
    lines = []
    for e in err.errors():
        loc = ".".join(str(x) for x in e["loc"])
        got = f" (got {e['input']!r})" if "input" in e and not isinstance(e["input"], dict) else ""
        lines.append(f"{prefix}{loc}: {e['msg']}{got}")
    return "; ".join(lines)


def default_service_config_path() -> FsPath:
    """``deploy/config.toml`` of this checkout or installation."""
    return FsPath(__file__).resolve().parent.parent / "deploy" / "config.toml"


def read_toml_file(p: FsPath) -> dict[str, Any]:
    """The TOML table of file ``p``; every way it can fail is a ConfigError naming the file."""
    try:
        return tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: invalid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{p}: not UTF-8 text: {exc}") from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read: {exc}") from None


def load_service_config(path: str | FsPath | None = None, overrides: Sequence[str] = ()) -> ServiceConfig:
    """Reads a TOML file (default: the shipped demo), applies ``--set`` overrides, validates."""
    p = FsPath(path) if path is not None else default_service_config_path()
    if not p.is_file():
        raise ConfigError(f"configuration file {str(p)!r} not found")
    data = read_toml_file(p)
    for text in overrides:
        parts, value = parse_override(text)
        set_dotted(data, parts, value)
    try:
        return ServiceConfig.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc)) from None
