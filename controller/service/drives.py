"""The real drive set: EPOS2 drives on the configured CAN bus (``drivers.epos2``)."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator
from typing import Any

from controller.config import AxisModel, DrivesConfig, ServiceConfig
from controller.service.motion import Motion
from controller.service.protocols import DriveSet


def epos2_config(d: DrivesConfig, sync_period_s: float) -> Any:
    """The driver's plain configuration from the ``[drives]`` table."""
    from drivers.epos2 import AxisConfig, Epos2Config, HomingConfig

    def homing(a: AxisModel) -> HomingConfig | None:
        h = a.homing
        return (
            None
            if h is None
            else HomingConfig(
                method=h.method,
                speed_switch_rpm=h.speed_switch_rpm,
                speed_zero_rpm=h.speed_zero_rpm,
                acceleration_rpm_s=h.acceleration_rpm_s,
                home_offset_qc=h.home_offset_qc,
                timeout_s=h.timeout_s,
            )
        )

    return Epos2Config(
        axes=tuple(
            AxisConfig(
                node_id=a.node_id,
                gear_ratio=a.gear_ratio,
                encoder_lines=a.encoder_lines,
                max_velocity_rpm=a.max_velocity_rpm,
                acceleration_rpm_s=a.acceleration_rpm_s,
                deceleration_rpm_s=a.deceleration_rpm_s,
                quick_stop_deceleration_rpm_s=a.quick_stop_deceleration_rpm_s,
                continuous_current_ma=a.continuous_current_ma,
                output_current_ma=a.output_current_ma,
                thermal_time_constant_100ms=a.thermal_time_constant_100ms,
                model=a.model,
                sensor_type=a.sensor_type,
                sensor_polarity=a.sensor_polarity,
                sign=a.sign,
                zero_offset_rad=a.zero_offset_rad,
                homing=homing(a),
            )
            for a in d.axes
        ),
        sync_period_s=sync_period_s,
        host_node_id=d.host_node_id,
        consumer_heartbeat_ms=d.consumer_heartbeat_ms,
        producer_heartbeat_ms=d.producer_heartbeat_ms,
        drive_heartbeat_timeout_s=d.drive_heartbeat_timeout_s,
        bitrate=d.bitrate,
        max_bus_load=d.max_bus_load,
        master_listen_s=d.master_listen_s,
    )


@contextlib.asynccontextmanager
async def open_epos2(cfg: ServiceConfig) -> AsyncIterator[DriveSet]:
    """The EPOS2 axes on ``cfg.drives``'s bus; closed (SDO disarm, bus released) on exit."""
    from drivers.bus import BusSpec, open_bus
    from drivers.epos2 import Epos2Axes

    d = cfg.drives
    axes_cfg = epos2_config(d, cfg.lifted.dt_s)  # the driver's own checks, before the bus opens
    spec = BusSpec(
        d.interface, d.channel, bitrate=d.bitrate, host=d.host, port=d.port, connect_timeout_s=d.connect_timeout_s
    )
    bus = await asyncio.to_thread(open_bus, spec)
    try:
        axes = Epos2Axes(axes_cfg, bus)
    except BaseException:
        bus.shutdown()
        raise
    try:
        yield axes
    finally:
        with contextlib.suppress(Exception):
            await axes.close()


class Epos2Drives:
    """:class:`~controller.service.protocols.DriveSetFactory` of the real robot's drives."""

    def open(self, cfg: ServiceConfig, motion: Motion) -> contextlib.AbstractAsyncContextManager[DriveSet]:
        return open_epos2(cfg)

    def summary(self) -> dict[str, Any]:
        return {}
