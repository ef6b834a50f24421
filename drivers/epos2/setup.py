"""The start-up SDO plan of one EPOS2 axis, as data (pure: no I/O).

:func:`startup_plan` lists, in bus order, every SDO transfer the driver makes to configure one
drive in PRE-OPERATIONAL: :class:`Write` (download a value), :class:`Check` (upload a value and
refuse the drive unless it is the expected one) and :class:`Log` (upload and log). It is the
single place that says which stored settings of a drive the driver sets and which it checks.
:class:`~drivers.epos2.Epos2Axes` runs the plan; tests read it without a bus. In order:

1. Profile Velocity Mode: 0x6060 := 3, checked on 0x6061;
2. identity (0x1018): maxon's vendor id, the configured model's product code (for a model whose
   code is not known, the EPOS2 family bits), the revision (firmware) logged;
3. the stored settings that decide what every value means, refused when they differ from the
   configuration: encoder pulses, sensor type and polarity (0x2210:01/:02/:04), velocity and
   acceleration notation and dimension (0x608B..0x608E: rpm and rpm/s, factor 10^0). They
   survive an NMT reset communication (which restores only 0x1000..0x1FFF);
4. PVM ramps and limits 0x607F, 0x6083..0x6086, the motor data 0x6410:01/:02/:05 when configured
   (bounded per model by :class:`~drivers.epos2.config.AxisConfig`), 0x60FF := 0;
5. the PDO maps, written at every start (the drive's stored mapping is never trusted,
   ``docs/epos2-canopen.md`` §5): all eight PDOs invalidated, then RxPDO1, TxPDO1 and TxPDO2
   mapped (sub0 = 0, entries, sub0 = n, transmission type, valid COB-ID);
6. the reaction to a silent host, set and read back: 0x6007 := 1 (a lost heartbeat is a fault)
   and 0x605E := 2 (its reaction ramps down with the quick-stop deceleration 0x6085, then
   FAULT). Whatever was stored before would otherwise decide it: "no action" (0) keeps the motor
   running on the last target velocity when the host dies, "quick stop" (3) ends in QUICK STOP
   ACTIVE instead of FAULT;
7. the heartbeats: the drive watches the host (0x1016:01), the drive's own (0x1017).
"""

from __future__ import annotations

from dataclasses import dataclass

from drivers import od
from drivers.epos2.config import AxisConfig, Epos2Config
from drivers.epos2.models import FAMILY_MASK, FAMILY_VALUE, VENDOR_ID, model


@dataclass(frozen=True, slots=True)
class Write:
    """SDO download of ``value`` to ``entry``."""

    entry: od.Entry
    value: int


@dataclass(frozen=True, slots=True)
class Check:
    """SDO upload of ``entry``; the drive is refused unless it reads ``expected``.

    ``why`` says what the expected value means (it ends the error message); with ``mask`` only
    those bits are compared; ``fmt`` formats both values in the message (e.g. ``"#010x"``).
    """

    entry: od.Entry
    expected: int
    why: str
    mask: int | None = None
    fmt: str = "d"

    def accepts(self, value: int) -> bool:
        """Whether the drive's ``value`` is the expected one."""
        return (value if self.mask is None else value & self.mask) == self.expected

    def refusal(self, value: int) -> str:
        """``<entry> reads <value>, expected <expected> (<why>)``: names the object and both values."""
        f = self.fmt
        if self.mask is None:
            return f"{self.entry} reads {value:{f}}, expected {self.expected:{f}} ({self.why})"
        return f"{self.entry} reads {value:{f}}, expected {self.expected:{f}} in the bits {self.mask:{f}} ({self.why})"


@dataclass(frozen=True, slots=True)
class Log:
    """SDO upload of ``entry``, logged (e.g. the firmware revision)."""

    entry: od.Entry
    fmt: str = "#010x"


Step = Write | Check | Log


def _pdo_entry(index: int, sub: int) -> od.Entry:
    return od.Entry(index, sub, "I" if sub else "B", "PDO parameter")


def _pdo_cob(index: int) -> od.Entry:
    return od.Entry(index, 1, "I", "PDO COB-ID")


def pdo_plan(node_id: int) -> list[Step]:
    """Invalidate all 8 PDOs, then map RxPDO1, TxPDO1, TxPDO2 (sub0 = 0, entries, sub0 = n)."""
    steps: list[Step] = []
    for comm, base in zip(od.RPDO_COMM, od.RPDO_BASE, strict=True):
        steps.append(Write(_pdo_cob(comm), od.PDO_INVALID | (base + node_id)))
    for comm, base in zip(od.TPDO_COMM, od.TPDO_BASE, strict=True):
        steps.append(Write(_pdo_cob(comm), od.PDO_INVALID | (base + node_id)))
    layout = (
        (od.RPDO_COMM[0], od.RPDO_MAP[0], od.RPDO_BASE[0], od.TRANS_ASYNC, od.RPDO1_CONTENT),
        (od.TPDO_COMM[0], od.TPDO_MAP[0], od.TPDO_BASE[0], od.TRANS_SYNC, od.TPDO1_CONTENT),
        (od.TPDO_COMM[1], od.TPDO_MAP[1], od.TPDO_BASE[1], od.TRANS_SYNC, od.TPDO2_CONTENT),
    )
    for comm, mapping, base, trans, content in layout:
        steps.append(Write(_pdo_entry(mapping, 0), 0))
        for k, obj in enumerate(content, start=1):
            steps.append(Write(_pdo_entry(mapping, k), obj.mapping()))
        steps.append(Write(_pdo_entry(mapping, 0), len(content)))
        steps.append(Write(od.Entry(comm, 2, "B", "PDO transmission type"), trans))
        no_rtr = od.PDO_NO_RTR if base in od.TPDO_BASE else 0
        steps.append(Write(_pdo_cob(comm), no_rtr | (base + node_id)))
    return steps


def identity_plan(axis: AxisConfig) -> list[Step]:
    """Vendor and product code of the configured model (its EPOS2 family bits if the code is not known)."""
    m = model(axis.model)
    product: Check
    if m.product_code is not None:
        product = Check(od.PRODUCT_CODE, m.product_code, f"EPOS2 {m.name}", fmt="#010x")
    else:
        product = Check(
            od.PRODUCT_CODE,
            FAMILY_VALUE,
            f"an EPOS2; the product code of the {m.name} is not known",
            mask=FAMILY_MASK,
            fmt="#010x",
        )
    return [Check(od.VENDOR_ID, VENDOR_ID, "maxon motor ag", fmt="#010x"), product, Log(od.REVISION_NUMBER)]


def units_plan(axis: AxisConfig) -> list[Step]:
    """The stored settings that decide what positions, velocities and accelerations mean."""
    return [
        Check(od.ENCODER_PULSES, axis.encoder_lines, "encoder_lines of the configuration"),
        Check(od.SENSOR_TYPE, axis.sensor_type, "sensor_type of the configuration"),
        Check(od.SENSOR_POLARITY, axis.sensor_polarity, "sensor_polarity of the configuration", fmt="#06x"),
        Check(od.VELOCITY_NOTATION, od.NOTATION_STANDARD, "velocities in rpm × 10^0"),
        Check(od.VELOCITY_DIMENSION, od.DIMENSION_RPM, "0xA4: rev/min", fmt="#04x"),
        Check(od.ACCELERATION_NOTATION, od.NOTATION_STANDARD, "accelerations in rpm/s × 10^0"),
        Check(od.ACCELERATION_DIMENSION, od.DIMENSION_RPM, "0xA4: rev/min/s", fmt="#04x"),
    ]


def safety_plan() -> list[Step]:
    """The reaction to a silent host: a fault, ramped down with the quick-stop deceleration."""
    return [
        Write(od.ABORT_CONNECTION_OPTION, od.ABORT_CONNECTION_FAULT),
        Check(od.ABORT_CONNECTION_OPTION, od.ABORT_CONNECTION_FAULT, "1: a lost heartbeat is a fault"),
        Write(od.FAULT_REACTION_OPTION, od.FAULT_REACTION_QUICK_STOP_RAMP),
        Check(od.FAULT_REACTION_OPTION, od.FAULT_REACTION_QUICK_STOP_RAMP, "2: ramp down with 0x6085, then FAULT"),
    ]


def homing_plan(axis: AxisConfig) -> list[Step]:
    """The SDO transfers that prepare ``axis`` for homing (it must have ``axis.homing``): the homing
    parameters, the home position 0x2081 := 0 (so that the position at the home point is
    ``-home_offset_qc`` whatever a tool stored), then Homing Mode, checked on 0x6061."""
    h = axis.homing
    if h is None:
        raise ValueError(f"node {axis.node_id}: no homing configured")
    return [
        Write(od.HOMING_METHOD, h.method),
        Write(od.HOMING_SPEED_SWITCH, h.speed_switch_rpm),
        Write(od.HOMING_SPEED_ZERO, h.speed_zero_rpm),
        Write(od.HOMING_ACCELERATION, h.acceleration_rpm_s),
        Write(od.HOME_OFFSET, h.home_offset_qc),
        Write(od.HOME_POSITION, 0),
        Write(od.MODES_OF_OPERATION, od.MODE_HOMING),
        Check(od.MODES_OF_OPERATION_DISPLAY, od.MODE_HOMING, "Homing Mode"),
    ]


def velocity_mode_plan() -> list[Step]:
    """Back to Profile Velocity Mode after homing, with target velocity 0, checked on 0x6061."""
    return [
        Write(od.TARGET_VELOCITY, 0),
        Write(od.MODES_OF_OPERATION, od.MODE_PROFILE_VELOCITY),
        Check(od.MODES_OF_OPERATION_DISPLAY, od.MODE_PROFILE_VELOCITY, "Profile Velocity Mode"),
    ]


def startup_plan(axis: AxisConfig, config: Epos2Config, *, arm_consumer: bool = True) -> list[Step]:
    """Every SDO transfer that configures ``axis`` at start-up, in bus order (module docstring).

    ``arm_consumer`` False leaves the consumer heartbeat 0x1016 at 0 (a drive configured again
    while the set is disabled, when no control loop beats for it)."""
    steps: list[Step] = [
        Write(od.MODES_OF_OPERATION, od.MODE_PROFILE_VELOCITY),
        Check(od.MODES_OF_OPERATION_DISPLAY, od.MODE_PROFILE_VELOCITY, "Profile Velocity Mode"),
        *identity_plan(axis),
        *units_plan(axis),
        Write(od.MAX_PROFILE_VELOCITY, axis.max_velocity_rpm),
        Write(od.PROFILE_ACCELERATION, axis.acceleration_rpm_s),
        Write(od.PROFILE_DECELERATION, axis.deceleration_rpm_s),
        Write(od.QUICK_STOP_DECELERATION, axis.quick_stop_deceleration_rpm_s),
        Write(od.MOTION_PROFILE_TYPE, 0),  # linear ramps
    ]
    if axis.continuous_current_ma is not None:
        steps.append(Write(od.MOTOR_CONTINUOUS_CURRENT, axis.continuous_current_ma))
    if axis.output_current_ma is not None:
        steps.append(Write(od.MOTOR_OUTPUT_CURRENT, axis.output_current_ma))
    if axis.thermal_time_constant_100ms is not None:
        steps.append(Write(od.MOTOR_THERMAL_TIME_CONSTANT, axis.thermal_time_constant_100ms))
    steps.append(Write(od.TARGET_VELOCITY, 0))
    steps += pdo_plan(axis.node_id)
    steps += safety_plan()
    steps.append(Write(od.CONSUMER_HEARTBEAT_1, config.consumer_heartbeat_value if arm_consumer else 0))
    steps.append(Write(od.PRODUCER_HEARTBEAT, config.producer_heartbeat_ms))
    return steps
