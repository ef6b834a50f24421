"""The EPOS2 models this project supports and what differs between them (pure data, no I/O).

Read once from ``models.toml`` next to this module (package data): per model the identity
(0x1018:02 product code, 0x2003:02 hardware version), the ranges and defaults of the motor
limits 0x6410:01/:02/:05, how sure each row is and why; and, common to all, the vendor id, the
EPOS2 family bits of the product code and the value sets of objects whose EDS entry has no
limits. The driver bounds its configuration with it (:class:`~drivers.epos2.config.AxisConfig`)
and checks the identity a drive reports (:func:`~drivers.epos2.setup.startup_plan`); the
simulated drive and ``epos2.eds`` loading (:mod:`drivers.epos2.eds`) apply it.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from importlib import resources
from typing import Any, Final


@dataclass(frozen=True, slots=True)
class Limit:
    """Range and default of one value, as the drive enforces it."""

    low: int
    high: int
    default: int

    def __contains__(self, value: object) -> bool:
        return isinstance(value, int) and self.low <= value <= self.high


@dataclass(frozen=True, slots=True)
class Model:
    """One EPOS2 model: identity and motor-limit ranges."""

    name: str  #: e.g. "70/10"
    status: str  #: verified / inferred / unverified (see models.toml)
    basis: str  #: where the row comes from
    hardware_version: int | None  #: 0x2003:02, None when not known
    product_code: int | None  #: 0x1018:02, None when not known
    continuous_current_ma: Limit  #: 0x6410:01 [mA]
    output_current_ma: Limit  #: 0x6410:02 [mA]
    thermal_time_constant_100ms: Limit  #: 0x6410:05 [100 ms]

    def limit(self, field: str) -> Limit:
        """The :class:`Limit` of a motor-data field by name (``continuous_current_ma`` ...)."""
        value = getattr(self, field)
        if not isinstance(value, Limit):
            raise KeyError(field)
        return value


def _load() -> dict[str, Any]:
    text = resources.files("drivers.epos2").joinpath("models.toml").read_text(encoding="utf-8")
    return tomllib.loads(text)


def _limit(row: dict[str, int]) -> Limit:
    return Limit(low=row["low"], high=row["high"], default=row["default"])


_DATA: Final = _load()
_COMMON: Final[dict[str, Any]] = _DATA["common"]

TEMPLATE_MODEL: Final[str] = _COMMON["template"]  #: the model epos2.eds is written for
VENDOR_ID: Final[int] = _COMMON["vendor_id"]  #: 0x1018:01 of every maxon drive
FAMILY_MASK: Final[int] = _COMMON["family_mask"]  #: product-code bits that name the family
FAMILY_VALUE: Final[int] = _COMMON["family_value"]  #: ... and their value on an EPOS2
#: Allowed values of objects without EDS limits (name → values), see models.toml.
VALUE_SETS: Final[dict[str, frozenset[int]]] = {k: frozenset(v) for k, v in _DATA["value_sets"].items()}
#: The supported models by name.
MODELS: Final[dict[str, Model]] = {
    name: Model(
        name=name,
        status=row["status"],
        basis=row["basis"],
        hardware_version=row["hardware_version"] or None,
        product_code=row["product_code"] or None,
        continuous_current_ma=_limit(row["continuous_current_ma"]),
        output_current_ma=_limit(row["output_current_ma"]),
        thermal_time_constant_100ms=_limit(row["thermal_time_constant_100ms"]),
    )
    for name, row in _DATA["model"].items()
}
#: (index, sub-index) → the value set that bounds it, for objects whose EDS entry has no limits.
VALUE_SET_OBJECTS: Final[dict[tuple[int, int], str]] = {
    (0x6060, 0): "modes_of_operation",
    (0x608B, 0): "velocity_notation",
    (0x608C, 0): "velocity_dimension",
    (0x608D, 0): "acceleration_notation",
    (0x608E, 0): "acceleration_dimension",
    (0x6402, 0): "motor_type",
    (0x2210, 2): "position_sensor_type",
    (0x6086, 0): "motion_profile_type",
    (0x6098, 0): "homing_method",
    (0x6007, 0): "abort_connection_option",
    (0x605E, 0): "fault_reaction_option",
    **{(0x1400 + k, 2): "rpdo_transmission_type" for k in range(4)},
    **{(0x1800 + k, 2): "tpdo_transmission_type" for k in range(4)},
}
#: 0x6410 sub-index → the motor-data field of :class:`Model` (and of the axis configuration).
MODEL_SUBINDEX_FIELDS: Final[dict[int, str]] = {
    1: "continuous_current_ma",
    2: "output_current_ma",
    5: "thermal_time_constant_100ms",
}


@dataclass(frozen=True, slots=True)
class HomingMethod:
    """One homing method (0x6098) the driver runs and the simulated drive models (``models.toml [homing]``)."""

    code: int  #: the 0x6098 value
    name: str  #: maxon's HM_* name
    direction: int  #: +1 / -1: sign of the first move in motor counts; 0: no move
    switch: bool  #: the home switch is the reference
    index: bool  #: the encoder index pulse is the reference (needs an encoder with index)


#: The homing methods supported here, by 0x6098 value.
HOMING_METHODS: Final[dict[int, HomingMethod]] = {
    int(code): HomingMethod(
        code=int(code), name=row["name"], direction=row["direction"], switch=row["switch"], index=row["index"]
    )
    for code, row in _DATA["homing"]["methods"].items()
}


def model(name: str) -> Model:
    """The model ``name``; :class:`KeyError` naming the supported ones otherwise."""
    try:
        return MODELS[name]
    except KeyError:
        raise KeyError(f"EPOS2 model {name!r} not supported (supported: {', '.join(MODELS)})") from None


def is_epos2(product_code: int) -> bool:
    """Whether a 0x1018:02 product code names an EPOS2 (any model)."""
    return product_code & FAMILY_MASK == FAMILY_VALUE
