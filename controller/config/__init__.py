"""Pydantic models of the whole configuration (TOML files), and their loading.

- :mod:`controller.config.loading` — the base model, ``--set`` overrides, TOML reading, errors;
- :mod:`controller.config.planner` — path, lifted system, planner (shared with ``sim`` scenarios);
- :mod:`controller.config.service` — the service: robot, control, budget, drives, loops, telemetry.

Every model is frozen, forbids unknown keys and rejects NaN/inf, so a typo or a bad value fails
before anything starts, with the field's dotted name (:class:`ConfigError`).
"""

from controller.config.daemon import CommandsConfig, CommissioningConfig
from controller.config.guard import GuardConfig
from controller.config.limits import LimitsConfig
from controller.config.loading import (
    MAX_CONFIG_BYTES,
    MAX_NESTING,
    ConfigError,
    Frozen,
    check_nesting,
    deep_merge,
    format_validation_error,
    parse_override,
    read_toml_file,
    set_dotted,
)
from controller.config.planner import LiftedConfig, PathConfig, PlannerConfig, SinusoidTermConfig
from controller.config.service import (
    BudgetSourceConfig,
    LoopsConfig,
    RobotConfig,
    ServiceConfig,
    SimConfig,
    TelemetryConfig,
    VelocityControlConfig,
    commissioning_problem,
    default_service_config_path,
    load_service_config,
)

__all__ = [
    "MAX_CONFIG_BYTES",
    "MAX_NESTING",
    "BudgetSourceConfig",
    "CommandsConfig",
    "CommissioningConfig",
    "ConfigError",
    "Frozen",
    "GuardConfig",
    "LiftedConfig",
    "LimitsConfig",
    "LoopsConfig",
    "PathConfig",
    "PlannerConfig",
    "RobotConfig",
    "ServiceConfig",
    "SimConfig",
    "SinusoidTermConfig",
    "TelemetryConfig",
    "VelocityControlConfig",
    "check_nesting",
    "commissioning_problem",
    "deep_merge",
    "default_service_config_path",
    "format_validation_error",
    "load_service_config",
    "parse_override",
    "read_toml_file",
    "set_dotted",
]
