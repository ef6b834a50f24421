"""The configuration of an EPOS2 drive set: the ``[drives]`` table itself (pure: no I/O).

:class:`Epos2Config` is where the bus is (its :class:`~drivers.settings.BusSpec` fields), the
axes (:class:`AxisConfig`: model, node id, gear, encoder, PVM ramps, motor limits, mounting,
:class:`HomingConfig`), the host's node id, the heartbeats and the driver's timeouts. Each field
is declared here once, with its default, bounds and description; the service configuration
embeds the model as its ``[drives]`` table (``docs/config.md`` is generated from these
descriptions), and code builds it the same way (``Epos2Config(axes=(AxisConfig(node_id=1,
gear_ratio=100.0),))``). A value that the driver or the drives cannot take fails at construction
with pydantic's ``ValidationError`` naming the field, before any bus is opened: the motor limits
0x6410:01/:02/:05 are bounded by the ranges of the configured EPOS2 model
(:mod:`~drivers.epos2.models`; a drive aborts a value outside them with 0x06090030), the encoder
by what the driver can convert (an incremental encoder, 16..2500000 pulses per revolution as
0x2210:01 takes them).

The control (SYNC) period is not a drive setting: it is the control loop's (the service's
``lifted.dt_s``). What the drives need of it — the consumer heartbeat must outlast it, the
cyclic frames must fit the bitrate — is :func:`timing_problem`, which the service configuration
and :class:`~drivers.epos2.Epos2Axes` both call.

Defaults that are decisions:

- ``gear_ratio`` has none: it scales every command and reading of a joint, and a guess (the
  service's old 100, the driver's old 1) moves a joint 100 times too fast or too slow. Every
  shipped configuration states it.
- ``axes`` has none: the node ids are the drives' DIP switches, and the number of axes is the
  robot's (a joint path needs one per joint).
- ``master_listen_s`` is 0.3 s (the service's; the driver's old 0 listened not at all): with
  the idle host's heartbeat every ``producer_heartbeat_ms`` (100 ms), a listening host hears
  another one at least twice before it sends anything.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from pydantic import Field, ValidationInfo, field_validator, model_validator

from drivers.busload import cyclic_bus_load
from drivers.epos2.models import HOMING_METHODS, MODEL_SUBINDEX_FIELDS, MODELS
from drivers.settings import BusSpec, DriverSettings

ENCODER_PULSES_RANGE = (16, 2_500_000)  #: 0x2210:01 LowLimit/HighLimit of the EPOS2 EDS
#: 0x6098 values of models.toml [homing] (a test checks the two agree)
HomingMethodCode = Literal[35, 23, 27, 7, 11, 34, 33]
#: the EPOS2 models of models.toml (a test checks the two agree)
ModelName = Literal["24/2", "24/5", "50/5", "70/10"]
_U32 = 0xFFFF_FFFF


class HomingConfig(DriverSettings):
    """Homing with the EPOS2's Homing Mode (0x6060 = 6), for an axis whose hardware has a
    reference (a home switch, the encoder index). ``method`` is 0x6098: 35 actual position, 23 / 27
    home switch positive / negative speed, 7 / 11 the same then the index pulse, 34 / 33 index
    positive / negative speed (``drivers/epos2/models.toml [homing]``). Motor-side units, as the
    drive takes them. After homing 0x6064 reads ``-home_offset_qc`` at the home position found
    (CiA 402: the zero lies ``home_offset_qc`` past it), so the joint angle there is
    ``sign * (-home_offset_qc) / (4 N G) * 2π + zero_offset_rad`` (:mod:`~drivers.epos2.joints`)."""

    method: HomingMethodCode = Field(description="0x6098 homing method (see the table's text)")
    speed_switch_rpm: int = Field(default=100, ge=1, le=25000, description="0x6099:01 switch search [rpm]")
    speed_zero_rpm: int = Field(default=10, ge=1, le=25000, description="0x6099:02 zero (edge/index) search [rpm]")
    acceleration_rpm_s: int = Field(default=1000, ge=1, le=_U32, description="0x609A homing acceleration [rpm/s]")
    home_offset_qc: int = Field(default=0, ge=-(2**31), le=2**31 - 1, description="0x607C home offset [qc]")
    timeout_s: float = Field(
        default=60.0,
        gt=0.0,
        le=3600.0,
        description="give up (halt, HomingTimeoutError) when the home is not attained within this long [s]",
    )

    @model_validator(mode="after")
    def _speeds(self) -> HomingConfig:
        if self.speed_zero_rpm > self.speed_switch_rpm:
            raise ValueError(
                f"speed_zero_rpm: {self.speed_zero_rpm} rpm above speed_switch_rpm = {self.speed_switch_rpm} "
                "(the edge is searched slower than the switch)"
            )
        return self


class AxisConfig(DriverSettings):
    """One EPOS2 axis (motor-side units, as the EPOS2 takes them).

    ``model`` names the drive (``drivers/epos2/models.toml``): its identity is checked at start-up
    and its ranges bound the motor limits 0x6410 (a value outside them fails here, naming the
    field). The encoder fields must match what is stored on the drive (checked at start-up).
    """

    node_id: int = Field(ge=1, le=127, description="the drive's node id (its DIP switches)")
    model: ModelName = Field(
        default="70/10", description="EPOS2 model (drivers/epos2/models.toml): identity checked, 0x6410 ranges"
    )
    gear_ratio: float = Field(
        gt=0.0,
        le=1e6,
        description=(
            "motor revolutions per joint revolution (gearbox x belt); required: it scales every "
            "command and reading of the joint, so no guess is made for it"
        ),
    )
    encoder_lines: int = Field(
        default=500,
        ge=ENCODER_PULSES_RANGE[0],
        le=ENCODER_PULSES_RANGE[1],
        description="0x2210:01 encoder pulses per motor revolution (qc = 4 x lines), as stored on the drive",
    )
    sensor_type: Literal[1, 2] = Field(
        default=1, description="0x2210:02: incremental encoder with (1) / without (2) index, as stored on the drive"
    )
    sensor_polarity: int = Field(
        default=0, ge=0, le=0xFFFF, description="0x2210:04 (bit 0: encoder inverted), as stored on the drive"
    )
    max_velocity_rpm: int = Field(
        default=8000, ge=1, le=25000, description="0x607F max profile velocity: caps every command [rpm]"
    )
    acceleration_rpm_s: int = Field(default=10000, ge=1, le=_U32, description="0x6083 profile acceleration [rpm/s]")
    deceleration_rpm_s: int = Field(default=10000, ge=1, le=_U32, description="0x6084 profile deceleration [rpm/s]")
    quick_stop_deceleration_rpm_s: int = Field(
        default=10000, ge=1, le=_U32, description="0x6085: quick stop and fault reaction [rpm/s]"
    )
    continuous_current_ma: int | None = Field(
        default=None, description="0x6410:01 [mA], written when given (the model's range bounds it)"
    )
    output_current_ma: int | None = Field(
        default=None, description="0x6410:02 [mA], written when given (the model's range bounds it)"
    )
    thermal_time_constant_100ms: int | None = Field(
        default=None, description="0x6410:05 [100 ms], written when given (the model's range bounds it)"
    )
    sign: Literal[1, -1] = Field(
        default=1,
        description="+1 / -1: q_joint = sign * (encoder angle / gear_ratio) + zero_offset_rad (drivers/epos2/joints)",
    )
    zero_offset_rad: float = Field(
        default=0.0,
        ge=-100.0,
        le=100.0,
        description="the joint angle where the encoder reads 0 (power-up position, or the home position found) [rad]",
    )
    homing: HomingConfig | None = Field(default=None, description="how this axis homes; none: no reference, not homed")

    @field_validator(*MODEL_SUBINDEX_FIELDS.values())
    @classmethod
    def _within_model(cls, value: int | None, info: ValidationInfo) -> int | None:
        name = info.data.get("model")  # absent when the model itself was refused
        if value is None or name is None or info.field_name is None:
            return value
        m = MODELS[name]
        lim = m.limit(info.field_name)
        if value not in lim:
            sub = {f: k for k, f in MODEL_SUBINDEX_FIELDS.items()}[info.field_name]
            raise ValueError(
                f"{value} outside {lim.low}..{lim.high}, the range of 0x6410:{sub:02X} on an EPOS2 {m.name} "
                f"({m.status}); the drive would abort it with 0x06090030"
            )
        return value

    @model_validator(mode="after")
    def _homing(self) -> AxisConfig:
        h = self.homing
        if h is None:
            return self
        for name in ("speed_switch_rpm", "speed_zero_rpm"):
            if getattr(h, name) > self.max_velocity_rpm:
                raise ValueError(
                    f"homing.{name}: {getattr(h, name)} rpm above max_velocity_rpm = {self.max_velocity_rpm} (0x607F)"
                )
        method = HOMING_METHODS[h.method]
        if method.index and self.sensor_type != 1:
            raise ValueError(
                f"homing.method: {h.method} ({method.name}) needs the encoder's index pulse, but "
                f"sensor_type = {self.sensor_type} (0x2210:02: 1 = encoder with index)"
            )
        return self


class Epos2Config(BusSpec):
    """The CAN bus and the EPOS2 axes on it (one per joint, in joint order), the host's heartbeat
    and the driver's timeouts."""

    axes: tuple[AxisConfig, ...] = Field(
        min_length=1, description="one EPOS2 per joint, in joint order (node ids: the drives' DIP switches)"
    )
    host_node_id: int = Field(
        default=0x7F,
        ge=1,
        le=127,
        description=(
            "node id of the host's heartbeat (0x700 + id); hosts that may share a bus use the same id, "
            "so that each hears the other's heartbeat as another master"
        ),
    )
    consumer_heartbeat_ms: int = Field(
        default=250,
        ge=10,
        le=65535,
        description=(
            "0x1016 of every drive while enabled: it stops when the host is silent this long [ms]; must "
            "exceed the control period by > 5 ms"
        ),
    )
    producer_heartbeat_ms: int = Field(
        default=100,
        ge=1,
        le=65535,
        description=(
            "0x1017: the drives' heartbeat period; also the host's while the drives are disabled (so "
            "that another host hears it) [ms]"
        ),
    )
    drive_heartbeat_timeout_s: float = Field(
        default=0.35,
        gt=0.0,
        le=10.0,
        description="the host declares a drive lost after this silence [s]; must exceed producer_heartbeat_ms",
    )
    master_listen_s: float = Field(
        default=0.3,
        ge=0.0,
        le=10.0,
        description=(
            "before taking the bus, and at every enable over the time just past, listen this long for "
            "another master (NMT, SYNC, RPDO or SDO requests, a heartbeat with host_node_id) and refuse if "
            "one is there [s]; 0 = do not look"
        ),
    )
    max_bus_load: float = Field(
        default=0.5,
        gt=0.0,
        le=0.9,
        description="refuse a configuration whose cyclic frames take more than this fraction of the bitrate",
    )
    sdo_timeout_s: float = Field(
        default=0.3, gt=0.0, le=10.0, description="an SDO transfer without an answer fails after this long [s]"
    )
    bootup_timeout_s: float = Field(
        default=2.0, gt=0.0, le=60.0, description="wait this long for the boot-up after NMT reset communication [s]"
    )
    state_timeout_s: float = Field(
        default=1.0, gt=0.0, le=60.0, description="each CiA 402 sequence (enable, fault reset, disable) [s]"
    )
    disable_ramp_timeout_s: float = Field(
        default=3.0,
        gt=0.0,
        le=600.0,
        description="disable: wait this long for standstill before the power goes off [s]",
    )
    reset_on_start: bool = Field(default=True, description="NMT reset communication of every axis before configuring")
    notifier_cycle_s: float = Field(
        default=0.05, gt=0.0, le=1.0, description="python-can receive timeout: how soon the receive thread ends [s]"
    )

    @model_validator(mode="after")
    def _ids_and_heartbeats(self) -> Epos2Config:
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
        if 0 < self.master_listen_s * 1000.0 < 2 * self.producer_heartbeat_ms:
            raise ValueError(
                f"master_listen_s: {self.master_listen_s} s would hear an idle host (heartbeat every "
                f"producer_heartbeat_ms = {self.producer_heartbeat_ms} ms) less than twice; listen at least "
                f"{2 * self.producer_heartbeat_ms / 1000:g} s, or 0 not to look"
            )
        return self

    @property
    def consumer_heartbeat_value(self) -> int:
        """0x1016:01 value that watches the host: ``(host id << 16) | consumer time [ms]``."""
        return (self.host_node_id << 16) | self.consumer_heartbeat_ms


@dataclass(frozen=True, slots=True)
class ConfigProblem:
    """A rule between the drive settings and the control period that is broken."""

    field: str  #: the ``[drives]`` field to change, e.g. ``consumer_heartbeat_ms``
    text: str  #: why, with the values

    def __str__(self) -> str:
        return f"{self.field}: {self.text}"


def timing_problem(config: Epos2Config, sync_period_s: float, period: str = "the SYNC period") -> ConfigProblem | None:
    """What the drives cannot take at the control (SYNC) period ``sync_period_s``, or None:

    - the consumer heartbeat must exceed the period by more than 5 ms (the host heartbeat goes out
      once per period; [CG] 7.5.3.7);
    - the host must not declare a drive lost within one period;
    - the cyclic frames (:func:`~drivers.busload.cyclic_bus_load`) within ``max_bus_load``.

    ``period`` names the period in the text (the service: ``lifted.dt_s``).
    """
    ms = 1000.0 * sync_period_s
    if config.consumer_heartbeat_ms <= ms + 5.0:
        return ConfigProblem(
            "consumer_heartbeat_ms",
            f"{config.consumer_heartbeat_ms} ms must exceed the control period {period} = {ms:g} ms by more "
            "than 5 ms (the host heartbeat is sent once per period)",
        )
    if config.drive_heartbeat_timeout_s <= sync_period_s:
        return ConfigProblem(
            "drive_heartbeat_timeout_s",
            f"{config.drive_heartbeat_timeout_s} s must exceed the control period {period} = {sync_period_s:g} s",
        )
    n = len(config.axes)
    load = cyclic_bus_load(n, sync_period_s, config.bitrate, config.producer_heartbeat_ms / 1000.0)
    if load > config.max_bus_load:
        return ConfigProblem(
            "max_bus_load",
            f"the cyclic traffic of {n} axes at {period} = {sync_period_s:g} s takes {load:.1%} of bitrate = "
            f"{config.bitrate} bit/s, above max_bus_load = {config.max_bus_load:.0%}",
        )
    return None
