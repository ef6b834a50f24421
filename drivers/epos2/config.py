"""Plain configuration of an EPOS2 drive set and its checks (pure: no I/O).

:class:`AxisConfig` is one drive (model, node id, gear, encoder, PVM ramps, motor limits),
:class:`Epos2Config` the drive set on one bus (SYNC period, heartbeats, timeouts). Both are frozen
dataclasses of plain values, mapped from the service configuration, and refuse values that the
driver or the drives cannot take with :class:`~drivers.errors.DriveConfigError` at construction,
before any bus is opened: the motor limits 0x6410:01/:02/:05 are bounded by the ranges of the
configured EPOS2 model (:mod:`~drivers.epos2.models`; a drive aborts a value outside them with
0x06090030), the encoder by what the driver can convert (an incremental encoder, 16..2500000
pulses per revolution as 0x2210:01 takes them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from drivers import od
from drivers.epos2.models import HOMING_METHODS, MODEL_SUBINDEX_FIELDS, MODELS
from drivers.errors import DriveConfigError

ENCODER_PULSES_RANGE = (16, 2_500_000)  #: 0x2210:01 LowLimit/HighLimit of the EPOS2 EDS


@dataclass(frozen=True, slots=True)
class HomingConfig:
    """Homing with the EPOS2's homing mode (0x6060 = 6) on an axis whose hardware has a reference.

    Units are the drive's (motor side). After homing the drive's position 0x6064 reads
    ``-home_offset_qc`` at the home position it found (CiA 402: the zero lies ``home_offset_qc``
    past the home position), so the joint angle there is ``sign * (-home_offset_qc) / (4 N G) * 2π
    + zero_offset_rad`` (:mod:`~drivers.epos2.joints`).
    """

    method: int  #: 0x6098, one of :data:`~drivers.epos2.models.HOMING_METHODS`
    speed_switch_rpm: int = 100  #: 0x6099:01 speed for switch search [rpm]
    speed_zero_rpm: int = 10  #: 0x6099:02 speed for zero search [rpm]
    acceleration_rpm_s: int = 1000  #: 0x609A homing acceleration [rpm/s]
    home_offset_qc: int = 0  #: 0x607C home offset [qc]
    timeout_s: float = 60.0  #: the host gives up (halt, :class:`~drivers.errors.HomingError`) after this long

    def check(self, node_id: int, axis: AxisConfig) -> None:
        """Refuse what the driver cannot run on ``axis``: :class:`DriveConfigError` naming the field."""
        what = f"node {node_id}: homing"
        m = HOMING_METHODS.get(self.method)
        if m is None:
            supported = ", ".join(f"{c} ({h.name})" for c, h in HOMING_METHODS.items())
            raise DriveConfigError(f"{what}.method = {self.method} not supported (supported: {supported})")
        for name in ("speed_switch_rpm", "speed_zero_rpm"):
            value = getattr(self, name)
            if not 1 <= value <= axis.max_velocity_rpm:
                raise DriveConfigError(
                    f"{what}.{name} = {value} outside 1..{axis.max_velocity_rpm} (max_velocity_rpm, 0x607F)"
                )
        if self.speed_zero_rpm > self.speed_switch_rpm:
            raise DriveConfigError(
                f"{what}.speed_zero_rpm = {self.speed_zero_rpm} above speed_switch_rpm = "
                f"{self.speed_switch_rpm}: the edge is searched slower than the switch"
            )
        if not 1 <= self.acceleration_rpm_s <= 0xFFFF_FFFF:
            raise DriveConfigError(f"{what}.acceleration_rpm_s = {self.acceleration_rpm_s} must be >= 1")
        if not -(2**31) <= self.home_offset_qc < 2**31:
            raise DriveConfigError(f"{what}.home_offset_qc = {self.home_offset_qc} outside INT32")
        if not (math.isfinite(self.timeout_s) and 0 < self.timeout_s <= 3600):
            raise DriveConfigError(f"{what}.timeout_s = {self.timeout_s} outside (0, 3600] s")
        if m.index and axis.sensor_type != 1:
            raise DriveConfigError(
                f"{what}.method = {self.method} ({m.name}) needs the encoder's index pulse, "
                f"but sensor_type = {axis.sensor_type} (0x2210:02: 1 = encoder with index)"
            )


@dataclass(frozen=True, slots=True)
class AxisConfig:
    """One EPOS2 axis (plain values; motor-side units as the EPOS2 takes them)."""

    node_id: int
    gear_ratio: float = 1.0  #: motor revolutions per joint revolution
    encoder_lines: int = 500  #: encoder pulses per motor revolution (qc = 4 × lines); 0x2210:01
    max_velocity_rpm: int = 8000  #: 0x607F max profile velocity [rpm], 1..25000
    acceleration_rpm_s: int = 10000  #: 0x6083 profile acceleration [rpm/s]
    deceleration_rpm_s: int = 10000  #: 0x6084 profile deceleration [rpm/s]
    quick_stop_deceleration_rpm_s: int = 10000  #: 0x6085 [rpm/s]
    continuous_current_ma: int | None = None  #: 0x6410:01, written when given
    output_current_ma: int | None = None  #: 0x6410:02, written when given
    thermal_time_constant_100ms: int | None = None  #: 0x6410:05 [100 ms], written when given
    model: str = "70/10"  #: EPOS2 model (models.toml): its identity is checked, its limits bound 0x6410
    sensor_type: int = 1  #: 0x2210:02: 1 incremental encoder with index, 2 without (checked)
    sensor_polarity: int = 0  #: 0x2210:04 (bit 0: encoder 1 inverted), checked
    sign: int = 1  #: +1 / -1: the joint's direction relative to the motor's (drivers.epos2.joints)
    zero_offset_rad: float = 0.0  #: joint angle at encoder zero [rad] (drivers.epos2.joints)
    homing: HomingConfig | None = None  #: how this axis homes; None: no reference, not homed

    def __post_init__(self) -> None:
        if not 1 <= self.node_id <= 127:
            raise DriveConfigError(f"node id {self.node_id} outside 1..127")
        nid = self.node_id
        if not (math.isfinite(self.gear_ratio) and self.gear_ratio > 0):
            raise DriveConfigError(f"node {nid}: gear ratio must be finite and > 0")
        if self.sign not in (1, -1):
            raise DriveConfigError(f"node {nid}: sign must be +1 or -1, got {self.sign}")
        if not math.isfinite(self.zero_offset_rad):
            raise DriveConfigError(f"node {nid}: zero_offset_rad must be finite")
        if self.homing is not None:
            self.homing.check(nid, self)
        lo, hi = ENCODER_PULSES_RANGE
        if not lo <= self.encoder_lines <= hi:
            raise DriveConfigError(
                f"node {nid}: encoder lines {self.encoder_lines} outside {lo}..{hi} ({od.ENCODER_PULSES})"
            )
        if self.model not in MODELS:
            raise DriveConfigError(
                f"node {nid}: EPOS2 model {self.model!r} not supported (supported: {', '.join(MODELS)})"
            )
        if self.sensor_type not in od.QUADRATURE_SENSOR_TYPES:
            raise DriveConfigError(
                f"node {nid}: sensor type {self.sensor_type} ({od.SENSOR_TYPE}) not supported: "
                f"the driver converts quadcounts of an incremental encoder "
                f"(types {sorted(od.QUADRATURE_SENSOR_TYPES)})"
            )
        if not 0 <= self.sensor_polarity <= 0xFFFF:
            raise DriveConfigError(
                f"node {nid}: sensor polarity {self.sensor_polarity} outside 0..65535 ({od.SENSOR_POLARITY})"
            )
        m = MODELS[self.model]
        for sub, field in MODEL_SUBINDEX_FIELDS.items():
            value = getattr(self, field)
            lim = m.limit(field)
            if value is not None and value not in lim:
                raise DriveConfigError(
                    f"node {nid}: {field} = {value} (0x6410:{sub:02X}) outside {lim.low}..{lim.high} "
                    f"of the EPOS2 {m.name} ({m.status} range); the drive would abort it with 0x06090030"
                )


@dataclass(frozen=True, slots=True)
class Epos2Config:
    """The drive set: axes, timing and heartbeats (plain values)."""

    axes: tuple[AxisConfig, ...]
    sync_period_s: float = 0.02  #: control/SYNC period
    host_node_id: int = 0x7F  #: node id of the host's heartbeat (0x700 + id)
    consumer_heartbeat_ms: int = 250  #: 0x1016: a drive faults when the host is silent this long
    producer_heartbeat_ms: int = 100  #: 0x1017: drive heartbeat period
    drive_heartbeat_timeout_s: float = 0.35  #: host declares a drive lost after this silence
    sdo_timeout_s: float = 0.3  #: canopen SdoClient.RESPONSE_TIMEOUT per node
    bootup_timeout_s: float = 2.0  #: wait for the boot-up after NMT reset communication
    state_timeout_s: float = 1.0  #: per CiA 402 sequence (enable, fault reset, disable)
    disable_ramp_timeout_s: float = 3.0  #: disable(): wait this long for standstill
    reset_on_start: bool = True  #: NMT reset communication before configuring
    bitrate: int = 1_000_000  #: bit/s, for the bus-load check
    max_bus_load: float = 0.5  #: refuse configurations above this fraction of the bitrate
    notifier_cycle_s: float = 0.05  #: python-can Notifier receive timeout (shutdown latency)
    master_listen_s: float = 0.0  #: before taking the bus, listen this long for another master

    def __post_init__(self) -> None:
        if not self.axes:
            raise DriveConfigError("at least one axis is needed")
        ids = [a.node_id for a in self.axes]
        if len(set(ids)) != len(ids):
            raise DriveConfigError(f"duplicate node ids {ids}")
        if self.host_node_id in ids or not 1 <= self.host_node_id <= 127:
            raise DriveConfigError(f"host node id {self.host_node_id} invalid or taken")
        if not (math.isfinite(self.sync_period_s) and self.sync_period_s > 0):
            raise DriveConfigError("sync_period_s must be finite and > 0")
        if self.consumer_heartbeat_ms <= 1000 * self.sync_period_s + 5:
            raise DriveConfigError("consumer_heartbeat_ms must exceed the SYNC period (host heartbeat) by > 5 ms")
        if not 0 < self.producer_heartbeat_ms <= 0xFFFF:
            raise DriveConfigError("producer_heartbeat_ms must be in 1..65535")
        if self.drive_heartbeat_timeout_s * 1000 <= self.producer_heartbeat_ms:
            raise DriveConfigError("drive_heartbeat_timeout_s must exceed the producer period")

    @property
    def consumer_heartbeat_value(self) -> int:
        """0x1016:01 value that watches the host: ``(host id << 16) | consumer time [ms]``."""
        return (self.host_node_id << 16) | self.consumer_heartbeat_ms
