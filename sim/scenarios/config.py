"""Scenario configuration: pydantic models of the TOML scenario files, loading and ``--set``.

A scenario file (``sim/scenarios/<name>.toml``) holds one :class:`ScenarioConfig`; it may carry
``[variants.<name>]`` tables, each a partial configuration deep-merged over the base when the
variant is selected (``load_scenario(name, variant=...)`` or ``--set variant=<name>``... see
:func:`load_scenario`). ``--set dotted.key=value`` overrides are parsed as TOML values (numbers,
strings, arrays, inline tables); a bare word that is not valid TOML is taken as a string. Every
model is frozen, forbids unknown keys and rejects NaN/inf, so a typo or a bad value fails with the
field's dotted name (:class:`ScenarioError`).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path as FsPath
from typing import Any, Literal

import numpy as np
from pydantic import Field, ValidationError, field_validator, model_validator

from controller.config import (
    ConfigError,
    Frozen,
    GuardConfig,
    LiftedConfig,
    LimitsConfig,
    PathConfig,
    PlannerConfig,
    SinusoidTermConfig,
    check_nesting,
    deep_merge,
    format_validation_error,
    read_toml_file,
    set_dotted,
)
from controller.config import parse_override as _parse_override
from controller.config.bounds import JointCaps, PlanLimits, config_problems
from controller.robot.limits import JointLimits

__all__ = [
    "BudgetMeterConfig",
    "ControlLawConfig",
    "Disturbance",
    "LiftedConfig",
    "MotorConstantsConfig",
    "PathConfig",
    "PlannerConfig",
    "PlantConfig",
    "RunConfig",
    "ScenarioConfig",
    "ScenarioError",
    "SinusoidTermConfig",
    "builtin_scenarios",
    "load_scenario",
    "parse_override",
    "scenario_dir",
]


#: the most control ticks one scenario may run (run.max_time_s / lifted.dt_s)
MAX_TICKS = 10_000_000

#: joints of the built-in robots (checked against controller.robot by a test)
ROBOT_JOINTS = {"one-joint": 1, "rr-planar": 2, "tetis": 4}


class ScenarioError(ConfigError):
    """A scenario that cannot be loaded or an override that does not validate (names the field)."""


_Model = Frozen


class Disturbance(_Model):
    """Remove ``drop_fraction`` of the *remaining* budget when ``s`` first reaches ``at_s`` or at
    time ``at_t`` [s] (exactly one of the two)."""

    at_s: float | None = Field(default=None, ge=0.0, le=1.0, description="drop when s first reaches this")
    at_t: float | None = Field(default=None, ge=0.0, description="drop at this time [s]")
    drop_fraction: float = Field(ge=0.0, le=1.0, description="fraction of the remaining budget removed")

    @model_validator(mode="after")
    def _one(self) -> Disturbance:
        if (self.at_s is None) == (self.at_t is None):
            raise ValueError("give exactly one of `at_s`, `at_t`")
        return self


Meter = Literal["model", "plant-linearized", "plant-work", "currents"]


class BudgetMeterConfig(_Model):
    """The remaining budget ``J̃_B``: initial value, meter, calibration and disturbances.

    meter:
        ``model`` — the planner's own model of the executed ticks (``out.energy_tick``);
        ``plant-linearized`` — the linearized measure of the plant's actual motion in path
        coordinates (per-sample: ``|ẋ|ᵀ|ẍ| / max(ṡ, sd_floor)``; integral: ``|ẋ|ᵀ|ẍ| Δt``);
        ``plant-work`` — ``Σ|q̇|ᵀ|τ|Δt`` [J]; ``currents`` — eq. 5.1 ``Σ|i|ᵀ|q̇|Δt`` [A·rad].
        Every meter's tick reading is divided by ``measured_per_model`` (eq. 3.22: measured over
        model energy of a reference run; the same key and meaning as in the service config)
        before it is taken from the budget.
    calibrate: ``true`` runs the scenario once first with the ``model`` meter and no
        disturbances (the reference trajectory of §5.1) and sets the ratio to meter/model of
        that run (``measured_per_model`` is then ignored).
    """

    initial: float = Field(
        gt=0.0, description="the initial budget J̃_B, in planner units (J with the dynamic energy model)"
    )
    meter: Meter = Field(
        default="model",
        description=(
            "what the budget pays: the model, the plant's linearized motion, the plant's work (J) or "
            "eq. 5.1 currents (A·rad)"
        ),
    )
    measured_per_model: float = Field(default=1.0, gt=0.0, description="eq. 3.22: meter reading per planner unit")
    calibrate: bool = Field(
        default=False,
        description=(
            "run once first with the model meter and no disturbances and take meter/model of that run as the ratio"
        ),
    )
    sd_floor: float = Field(
        default=1e-4, gt=0.0, description="plant-linearized per-sample meter: ṡ floor of its division by ṡ [1/s]"
    )
    disturbances: list[Disturbance] = Field(default_factory=list, description="budget drops during the run")

    @model_validator(mode="before")
    @classmethod
    def _old_ratio(cls, data: Any) -> Any:
        if isinstance(data, dict) and "calibration_ratio" in data:
            raise ValueError(
                "calibration_ratio was renamed measured_per_model (same value in scenario files: "
                "meter / model, eq. 3.22)"
            )
        return data


class MotorConstantsConfig(_Model):
    """Drive constants for the ``currents`` meter: ``i = τ / (k_t G)`` per joint [A]."""

    kt: list[float] = Field(default_factory=list, description="motor torque constants [N·m/A]")
    gear: list[float] = Field(default_factory=list, description="gear ratios")

    @field_validator("kt", "gear")
    @classmethod
    def _positive(cls, v: list[float]) -> list[float]:
        if any(x <= 0 for x in v):
            raise ValueError("entries must be positive")
        return v


class PlantConfig(_Model):
    """The simulated robot: a nominal built-in model plus unmodelled effects.

    kind ``joint``: torque-driven forward dynamics (solve_ivp) under computed torque + PD.
    kind ``kinematic``: velocity-controlled joints with a first-order lag ``velocity_lag_s``.
    """

    kind: Literal["joint", "kinematic"] = Field(
        description="joint: torque-driven dynamics under computed torque + PD; kinematic: velocity-controlled joints"
    )
    robot: Literal["one-joint", "rr-planar", "tetis"] = Field(
        description="the built-in robot simulated (and the nominal model the controller uses)"
    )
    payload_kg: float = Field(
        default=0.0,
        ge=0.0,
        description="a point mass at the end effector that the planner's and the controller's models do not know [kg]",
    )
    payload_inertia_zz: float = Field(default=0.0, ge=0.0, description="rr-planar only [kg·m²]")
    coulomb_fraction: float = Field(default=0.0, ge=0.0, description="× rated torque (Tetis)")
    coulomb_velocity: float = Field(default=0.02, gt=0.0, description="tanh smoothing [rad/s]")
    velocity_lag_s: float = Field(
        default=0.02, gt=0.0, description="kinematic plant: first-order lag of each joint's velocity behind its command"
    )
    rtol: float = Field(default=1e-8, gt=0.0, description="joint plant: relative tolerance of the ODE solver")
    atol: float = Field(default=1e-10, gt=0.0, description="joint plant: absolute tolerance of the ODE solver")
    q0: list[float] | None = Field(
        default=None,
        description="the start joint angles (default: f(0) for a joint path, IK of f(0) for a task path) [rad]",
    )
    q0_guess: list[float] | None = Field(
        default=None, description="kinematic plant: the IK seed of the start (default zeros) [rad]"
    )
    start_offset: list[float] | None = Field(
        default=None,
        description="kinematic plant: start this far off f(0) in task space (a start error to converge from)",
    )


class ControlLawConfig(_Model):
    """Joint: ``τ = M̂(u) + n̂`` with ``u = q̈_d + Kp e + Kd ė``; kinematic: ``J⁻¹(ṗ_d + K e)``."""

    kp: float = Field(default=0.0, ge=0.0, description="joint plant: position gain Kp of the computed-torque PD [1/s²]")
    kd: float = Field(default=0.0, ge=0.0, description="joint plant: velocity gain Kd of the computed-torque PD [1/s]")
    k: float = Field(default=0.0, ge=0.0, description="kinematic plant: task-space gain K of u = J⁻¹(ṗ_d + K e) [1/s]")
    jacobian_inverse: Literal["auto", "solve", "lstsq"] = Field(
        default="auto",
        description=(
            "kinematic plant: solve the square J, lstsq (pseudo-inverse), or auto (solve when J is well conditioned)"
        ),
    )
    torque_update: Literal["zoh", "continuous"] = Field(
        default="zoh", description="joint plant: torque held per tick, or the law inside the ODE"
    )
    setpoint_extrapolation: Literal["quadratic", "cubic"] = Field(
        default="quadratic",
        description=(
            "continuous law: the tick's setpoint extended over the tick to second order (q_d, q̇_d, q̈_d), "
            "or to third order with the planned jerk q⃛_d (follows the lifted trajectory between ticks)"
        ),
    )


class RunConfig(_Model):
    """Stopping: the run ends when the planner reports FINISHED, an error, or at ``max_time_s``."""

    max_time_s: float = Field(default=600.0, gt=0.0, le=86_400.0, description="simulated time limit [s]")
    max_s: float = Field(default=1.0, gt=0.0, le=1.0, description="stop early at this s")
    max_plan_mib: int = Field(
        default=512,
        ge=1,
        le=65_536,
        description=(
            "refuse a scenario whose preparation is estimated to need more memory [MiB] (as loops.max_plan_mib)"
        ),
    )
    max_prepare_s: float = Field(
        default=30.0,
        gt=0.0,
        le=3600.0,
        description=("refuse a scenario whose preparation is estimated to take longer [s] (as loops.max_prepare_s)"),
    )


class ScenarioConfig(_Model):
    """A whole scenario (see the module docstring)."""

    name: str = Field(description="the scenario's name (ebplan sim --list)")
    description: str = Field(default="", description="what the scenario is, in a line")
    thesis: str = Field(default="", description="the thesis section it reproduces (§4.3.1 …)")
    lifted: LiftedConfig = Field(description="the lifted system; its dt_s is the control period")
    planner: PlannerConfig = Field(description="the planner (the same table as a service configuration's)")
    path: PathConfig = Field(description="the path, f(s) for s from 0 to 1")
    plant: PlantConfig = Field(description="the simulated robot and its unmodelled effects")
    controller: ControlLawConfig = Field(
        default=ControlLawConfig(), description="the control law between the planner's setpoint and the plant"
    )
    budget: BudgetMeterConfig = Field(description="the budget, its meter and its disturbances")
    drive: MotorConstantsConfig = Field(
        default=MotorConstantsConfig(), description="motor constants of the currents meter"
    )
    run: RunConfig = Field(default=RunConfig(), description="when the run stops")
    limits: LimitsConfig = Field(default=LimitsConfig(), description="joint limits over the robot's built-in ones")
    guard: GuardConfig = Field(default=GuardConfig(), description="the setpoint guard (as in a service configuration)")
    energy_tables_friction: bool = Field(
        default=False,
        description=('planner.energy_model = "dynamic": tabulate the plant\'s Coulomb friction too (modelled)'),
    )
    energy_tables_payload: bool = Field(
        default=False,
        description=(
            'planner.energy_model = "dynamic": tabulate the plant\'s payload too (the energy model knows '
            "it; the controller's computed torque still uses the nominal robot)"
        ),
    )
    reported: dict[str, str | float | list[float]] = Field(
        default_factory=dict, description="the thesis's reported figures, printed beside the run's"
    )

    @model_validator(mode="after")
    def _consistent(self) -> ScenarioConfig:
        if self.plant.kind == "joint" and self.path.space != "joint":
            raise ValueError('a joint plant needs a joint-space path (path.space = "joint")')
        if self.plant.kind == "kinematic" and self.path.space != "task":
            raise ValueError('a kinematic plant needs a task-space path (path.space = "task")')
        joints = ROBOT_JOINTS[self.plant.robot]
        for name, count in self.limits.lengths().items():
            if count != joints:
                raise ValueError(
                    f"limits.{name}: need {joints} entries (one per joint of {self.plant.robot}), got {count}"
                )
        ticks = self.run.max_time_s / self.lifted.dt_s
        if ticks > MAX_TICKS:
            raise ValueError(
                f"run.max_time_s: {self.run.max_time_s} s at lifted.dt_s = {self.lifted.dt_s} s is "
                f"{ticks:.3g} ticks, above {MAX_TICKS:.0e} (a run must end)"
            )
        problems = scenario_problems(self, self.limits.resolve(self.plant.robot, joints))
        if problems:
            raise ValueError("; ".join(problems))
        return self


def scenario_bounds(cfg: ScenarioConfig) -> PlanLimits:
    """The bounds of a scenario's plan (``[run]``)."""
    r = cfg.run
    return PlanLimits(
        r.max_time_s,
        r.max_plan_mib,
        r.max_prepare_s,
        duration_key="run.max_time_s",
        memory_key="run.max_plan_mib",
        prepare_key="run.max_prepare_s",
        must_finish=False,  # run.max_time_s ends a scenario, finished or not (short runs are a tool)
    )


def scenario_problems(cfg: ScenarioConfig, limits: JointLimits) -> list[str]:
    """What the planner would refuse, or could not make within ``[run]``'s bounds, estimated from
    the numbers before any table is built (:mod:`controller.config.bounds`), with the robot's
    joint ``limits``."""
    optimal = cfg.planner.timing == "optimal"
    torque = optimal and bool(np.any(np.isfinite(limits.torque)))
    return config_problems(
        cfg.path,
        cfg.lifted,
        cfg.planner,
        scenario_bounds(cfg),
        joints=limits.joints,
        caps=JointCaps.of(limits, accelerations=optimal or cfg.guard.enabled),
        dynamic=cfg.planner.energy_model == "dynamic" or torque,
    )


# ---------------------------------------------------------------------------------- loading
def scenario_dir() -> FsPath:
    """Directory of the built-in scenario files."""
    return FsPath(__file__).resolve().parent


def builtin_scenarios() -> list[str]:
    """Names of the built-in scenarios."""
    return sorted(p.stem for p in scenario_dir().glob("*.toml"))


def parse_override(text: str) -> tuple[list[str], Any]:
    """``dotted.key=value`` → (key path, value): the value parsed as TOML, else a bare string."""
    try:
        return _parse_override(text)
    except ConfigError as exc:
        raise ScenarioError(str(exc)) from None


def _set_path(data: dict[str, Any], parts: Sequence[str], value: Any) -> None:
    try:
        set_dotted(data, parts, value)
    except ConfigError as exc:
        raise ScenarioError(str(exc)) from None


def load_scenario(scenario: str | FsPath, overrides: Sequence[str] = (), variant: str | None = None) -> ScenarioConfig:
    """Loads a built-in scenario by name or a TOML file, applies a variant and ``--set`` overrides.

    ``overrides`` are ``dotted.key=value`` strings applied in order after the variant; the special
    key ``variant=<name>`` selects a variant too. Raises :class:`ScenarioError` naming the field.
    """
    path = FsPath(scenario)
    if path.suffix != ".toml":
        path = scenario_dir() / f"{scenario}.toml"
        if not path.is_file():
            raise ScenarioError(
                f"unknown scenario {str(scenario)!r}; built-ins: "
                f"{', '.join(builtin_scenarios())}, or a path to a .toml file"
            )
    if not path.is_file():
        raise ScenarioError(f"scenario file {str(path)!r} not found")
    try:
        data = read_toml_file(path)
    except ConfigError as exc:
        raise ScenarioError(str(exc)) from None
    variants = data.pop("variants", {})
    if not isinstance(variants, dict):
        raise ScenarioError(f"{path}: `variants` must be a table of tables")
    parsed = [parse_override(o) for o in overrides]
    for parts, value in parsed:
        if parts == ["variant"]:
            variant = str(value)
    if variant is not None:
        if variant not in variants:
            raise ScenarioError(
                f"variant: unknown variant {variant!r} of {data.get('name', path.stem)}; "
                f"available: {', '.join(sorted(variants)) or 'none'}"
            )
        data = deep_merge(data, variants[variant])
        data["name"] = f"{data.get('name', path.stem)}@{variant}"
    for parts, value in parsed:
        if parts != ["variant"]:
            _set_path(data, parts, value)
    if overrides:
        try:
            check_nesting(data, f"{path} with its --set overrides")
        except ConfigError as exc:
            raise ScenarioError(str(exc)) from None
    try:
        return ScenarioConfig.model_validate(data)
    except ValidationError as exc:
        raise ScenarioError(format_validation_error(exc)) from None


def variants_of(scenario: str | FsPath) -> list[str]:
    """Variant names of a scenario file."""
    path = FsPath(scenario)
    if path.suffix != ".toml":
        path = scenario_dir() / f"{scenario}.toml"
    try:
        data = read_toml_file(path)
    except ConfigError as exc:
        raise ScenarioError(str(exc)) from None
    v = data.get("variants", {})
    return sorted(v) if isinstance(v, dict) else []
