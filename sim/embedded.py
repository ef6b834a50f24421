"""The embedded simulation: simulated EPOS2 drives moving a simulated robot, in the service's process.

``ebplan run`` with ``sim.enabled = true`` (the demo) plugs :class:`EmbeddedDrives` into the
service as its drive-set factory: it starts simulated EPOS2 drives (:mod:`sim.devices.epos2`) on a
python-can ``virtual`` bus, moving the *true* robot (the configured model plus the unmodelled
``sim.payload_kg``) behind velocity-mode drives (:mod:`sim.plants.velocity_robot`), mounted with
each axis's ``sign`` and ``zero_offset_rad`` (:class:`sim.devices.plant.MountedPlant`: the drives
report motor coordinates, the driver maps them back), with the homing hardware of ``sim.home``,
and then opens
the service's real EPOS2 driver on the same bus. The service never imports this module; the CLI
chooses the factory.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import AsyncIterator
from typing import Any

from controller.config import ServiceConfig
from controller.service.drives import open_epos2
from controller.service.motion import Motion
from controller.service.protocols import DriveSet, DriveSetFactory
from sim.plants.velocity_robot import VelocityDrivenRobot


class EmbeddedDrives:
    """:class:`controller.service.protocols.DriveSetFactory` of the embedded demo."""

    def __init__(self) -> None:
        self.plant: VelocityDrivenRobot | None = None  #: the simulated robot of the last run

    def open(self, cfg: ServiceConfig, motion: Motion) -> contextlib.AbstractAsyncContextManager[DriveSet]:
        return self._open(cfg, motion)

    @contextlib.asynccontextmanager
    async def _open(self, cfg: ServiceConfig, motion: Motion) -> AsyncIterator[DriveSet]:
        from drivers.bus import BusSpec, open_bus
        from sim.devices.epos2 import HomeReference, SimAxisConfig, SimEpos2Set
        from sim.devices.plant import MountedPlant

        axes = cfg.drives.axes
        robot = motion.robot
        true_robot = robot.with_payload(cfg.sim.payload_kg, (0.0, 0.0, 0.0)) if cfg.sim.payload_kg else robot
        self.plant = VelocityDrivenRobot(
            true_robot,
            [a.gear_ratio for a in axes],
            cfg.sim.kt_nm_per_a,
            cfg.sim.velocity_lag_s,
            motion.q_start,
            stuck=[j - 1 for j in cfg.sim.stuck_joints],
        )
        # the drives stay in motor coordinates: the robot is mounted as the configuration says
        plant = MountedPlant(self.plant, [a.sign for a in axes], [a.zero_offset_rad for a in axes])
        homes = {
            h.joint - 1: HomeReference(switch_qc=h.switch_qc, switch_width_qc=h.switch_width_qc, index_qc=h.index_qc)
            for h in cfg.sim.home
        }
        bus = open_bus(BusSpec(interface="virtual", channel=cfg.drives.channel))
        try:
            sim = SimEpos2Set(
                bus,
                [
                    SimAxisConfig(
                        a.node_id,
                        a.gear_ratio,
                        a.encoder_lines,
                        model=a.model,
                        sensor_type=a.sensor_type,
                        sensor_polarity=a.sensor_polarity,
                        home=homes.get(k, HomeReference(has_index=a.sensor_type == 1)),
                    )
                    for k, a in enumerate(axes)
                ],
                step_s=cfg.sim.step_s,
                plant=plant,
            )
        except BaseException:
            bus.shutdown()
            raise
        try:
            sim.start()
            async with open_epos2(cfg) as drive_set:
                yield drive_set
        finally:
            with contextlib.suppress(Exception):
                sim.stop()

    def summary(self) -> dict[str, Any]:
        """The simulated robot's mechanical work ``Σ|q̇|ᵀ|τ|Δt`` [J]."""
        return {"mechanical_work_j": self.plant.work_j if self.plant is not None else math.nan}


def drive_factory(cfg: ServiceConfig) -> DriveSetFactory:
    """The drive-set factory a configuration asks for: the embedded simulation or the EPOS2 drives."""
    if cfg.sim.enabled:
        return EmbeddedDrives()
    from controller.service.drives import Epos2Drives

    return Epos2Drives()
