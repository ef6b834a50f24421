"""A driver + simulated EPOS2 rig on one bus, and the bus-test constants (shared by test folders)."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator, Coroutine
from dataclasses import dataclass
from typing import Any

import can

from drivers.bus import BusSpec, open_bus, socketcan_available
from drivers.epos2 import AxisConfig, Epos2Axes, Epos2Config
from sim.devices.epos2 import SimAxisConfig, SimEpos2Set

NODE_IDS = (1, 2, 3, 4)
GEAR = 100.0
SYNC_S = 0.02  #: the control (SYNC) period of the bus tests [s]
VCAN_OK, VCAN_WHY = socketcan_available("vcan0")


def run(coro: Coroutine[Any, Any, None], timeout_s: float = 20.0) -> None:
    """Run an async test body under a hard timeout."""

    async def guarded() -> None:
        async with asyncio.timeout(timeout_s):
            await coro

    asyncio.run(guarded())


def axes_config(**overrides: Any) -> Epos2Config:
    """Four axes, gear 100, consumer heartbeat 200 ms, no listen for another master (the tests of
    that set ``master_listen_s``)."""
    axis_kw = {k[5:]: overrides.pop(k) for k in list(overrides) if k.startswith("axis_")}
    axes = tuple(AxisConfig(node_id=n, gear_ratio=GEAR, **axis_kw) for n in NODE_IDS)
    kw: dict[str, Any] = {
        "axes": axes,
        "consumer_heartbeat_ms": 200,
        "producer_heartbeat_ms": 50,
        "drive_heartbeat_timeout_s": 0.3,
        "master_listen_s": 0.0,
    }
    kw.update(overrides)
    return Epos2Config(**kw)


@dataclass
class Rig:
    """A simulated drive set and a driver on the same bus."""

    sim: SimEpos2Set
    axes: Epos2Axes


def sim_axes(config: Epos2Config) -> list[SimAxisConfig]:
    """Simulated drives set up as ``config`` expects them (model, gear, encoder)."""
    return [
        SimAxisConfig(
            a.node_id,
            a.gear_ratio,
            a.encoder_lines,
            model=a.model,
            sensor_type=a.sensor_type,
            sensor_polarity=a.sensor_polarity,
        )
        for a in config.axes
    ]


@contextlib.asynccontextmanager
async def rig(
    spec: BusSpec, config: Epos2Config | None = None, drives: list[SimAxisConfig] | None = None
) -> AsyncIterator[Rig]:
    """Simulated EPOS2 set (``drives``, default :func:`sim_axes` of ``config``) plus driver; both
    released on exit."""
    config = config or axes_config()
    sim = SimEpos2Set(open_bus(spec), drives or sim_axes(config))
    sim.start()
    axes = Epos2Axes(config, open_bus(spec), SYNC_S)
    try:
        yield Rig(sim, axes)
    finally:
        await axes.close()
        sim.stop()
    assert not sim.errors, sim.errors


class Sniffer(can.Listener):
    """Records every frame on the bus: (arbitration id, data hex), and with its timestamp."""

    def __init__(self) -> None:
        self.frames: list[tuple[int, str]] = []
        self.timed: list[tuple[int, str, float]] = []  #: (arbitration id, data hex, timestamp [s])

    def on_message_received(self, msg: can.Message) -> None:
        self.frames.append((msg.arbitration_id, bytes(msg.data).hex()))
        self.timed.append((msg.arbitration_id, bytes(msg.data).hex(), msg.timestamp))
