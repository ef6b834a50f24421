"""The typed boundaries of the service: the drive set, its factory and the telemetry sink.

The service is composed from parts that only meet here. A :class:`DriveSetFactory` opens the
drives (the EPOS2 drives on a CAN bus, :mod:`controller.service.drives`; or the embedded
simulation, ``sim.embedded``, which starts simulated drives first and then the same driver), so
the service never imports the simulator.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from contextlib import AbstractAsyncContextManager
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    from controller.config import ServiceConfig
    from controller.service.motion import Motion
    from controller.streams import Sample
    from drivers.cia402 import State
    from drivers.od import Entry
    from drivers.status import DriveStatus, ForeignTraffic, ResetReport, WatchReport

F64 = npt.NDArray[np.float64]


class Feedback(Protocol):
    """The latest drive feedback (``drivers.epos2.Feedback``), arrays indexed by axis."""

    @property
    def q_rad(self) -> F64: ...
    @property
    def qd_rad_s(self) -> F64: ...
    @property
    def current_a(self) -> F64: ...
    @property
    def energy_a_rad(self) -> float: ...


class DriveSet(Protocol):
    """The axes of the robot as the control loop drives them (``drivers.epos2.Epos2Axes``).

    What the drives are is the drive set's to tell (``drivers.status``): a caller never decodes a
    statusword or an EMCY frame itself.
    """

    @property
    def faulted_axes(self) -> tuple[int, ...]: ...
    @property
    def stopping(self) -> bool: ...
    @property
    def boot_faults(self) -> tuple[DriveStatus, ...]:
        """The drives ``start`` found in FAULT, with their error codes."""
        ...

    async def start(self) -> None: ...
    async def enable(self) -> None: ...
    async def disable(self) -> None: ...
    async def close(self) -> None: ...
    async def fault_reset(self) -> None: ...
    async def reset(self) -> ResetReport:
        """Reset the faults, configure again what lost its configuration, disable, read every drive back."""
        ...

    async def read_object(self, axis: int, entry: Entry) -> int: ...
    async def read_statuses(self) -> tuple[DriveStatus, ...]:
        """Every drive's statusword read from the drive (SDO)."""
        ...

    def statuses(self) -> tuple[DriveStatus, ...]:
        """Every drive as last heard (cheap, sends nothing)."""
        ...

    def watch(self) -> WatchReport:
        """What changed since the previous call (EMCY, heartbeat lost/back, reboot, another master)."""
        ...

    def other_master(self) -> tuple[ForeignTraffic, ...]:
        """Another master's frames heard within ``master_listen_s``."""
        ...

    def quick_stop(self) -> None:
        """Quick stop every axis from the next tick on (until ``enable``)."""
        ...

    def states(self) -> tuple[State, ...]:
        """The CiA 402 state of every axis from the latest statusword."""
        ...

    def tick(self, velocities_rad_s: Sequence[float] | F64) -> Feedback:
        """Commands joint velocities and returns the latest feedback; never blocks."""
        ...


class DriveSetFactory(Protocol):
    """Opens the drive set of a run; ``summary()`` adds its figures to the run's summary."""

    def open(self, cfg: ServiceConfig, motion: Motion) -> AbstractAsyncContextManager[DriveSet]:
        """An async context: entering opens the bus (and whatever backs it), leaving closes it."""
        ...

    def summary(self) -> dict[str, Any]:
        """Figures of the run known only to the drive side (e.g. a simulated plant's work)."""
        ...


class TelemetrySink(Protocol):
    """The service's telemetry (``controller.telemetry.Telemetry``); ``offer`` never blocks."""

    @property
    def dropped(self) -> int: ...

    def offer(self, sample: Sample) -> bool: ...
    def start(self) -> None: ...
    def stop(self) -> None: ...
    def subscribe_json(self, key: str, on_value: Callable[[dict[str, Any]], None]) -> None: ...
