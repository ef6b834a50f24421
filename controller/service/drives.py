"""The real drive set: EPOS2 drives on the configured CAN bus (``drivers.epos2``).

``[drives]`` is the driver's own configuration (:class:`drivers.epos2.Epos2Config`), so it is
handed over as it is; the control period is the service's ``lifted.dt_s``.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator
from typing import Any

from controller.config import ServiceConfig
from controller.service.motion import Motion
from controller.service.protocols import DriveSet


@contextlib.asynccontextmanager
async def open_epos2(cfg: ServiceConfig) -> AsyncIterator[DriveSet]:
    """The EPOS2 axes on ``cfg.drives``'s bus; closed (SDO disarm, bus released) on exit."""
    from drivers.bus import open_bus
    from drivers.epos2 import Epos2Axes

    bus = await asyncio.to_thread(open_bus, cfg.drives)
    try:
        axes = Epos2Axes(cfg.drives, bus, cfg.lifted.dt_s)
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
