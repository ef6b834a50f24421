"""Fixtures for the EPOS2 bus tests: bus kinds, unique channels, a driver + simulated drive rig."""

from __future__ import annotations

import asyncio
import contextlib
import re
from collections.abc import AsyncIterator, Coroutine, Iterator
from dataclasses import dataclass
from typing import Any

import can
import pytest
from can.interfaces import virtual

from drivers.bus import BusSpec, open_bus, socketcan_available
from drivers.epos2 import AxisConfig, Epos2Axes, Epos2Config
from sim.devices.epos2 import SimAxisConfig, SimEpos2Set

NODE_IDS = (1, 2, 3, 4)
GEAR = 100.0
VCAN_OK, VCAN_WHY = socketcan_available("vcan0")


@pytest.fixture(params=["virtual", "vcan0"])
def bus_kind(request: pytest.FixtureRequest) -> str:
    """Every bus test runs on python-can ``virtual`` and, where the kernel has it, on vcan0."""
    kind: str = request.param
    if kind == "vcan0" and not VCAN_OK:
        pytest.skip(f"no SocketCAN here: {VCAN_WHY}")
    return kind


@pytest.fixture
def spec(bus_kind: str, request: pytest.FixtureRequest) -> BusSpec:
    """Bus spec with a channel name unique to the test (virtual) or vcan0."""
    if bus_kind == "vcan0":
        return BusSpec("socketcan", "vcan0")
    name = re.sub(r"[^A-Za-z0-9_.-]", "_", request.node.name)
    return BusSpec("virtual", f"vcan-{name}")


@pytest.fixture(autouse=True)
def _no_leaked_virtual_channels() -> Iterator[None]:
    """Port of python-can's leak check: every virtual bus a test opens is shut down."""
    before = set(virtual.channels)
    yield
    leaked = set(virtual.channels) - before
    assert not leaked, f"virtual channels left open: {leaked}"


def run(coro: Coroutine[Any, Any, None], timeout_s: float = 20.0) -> None:
    """Run an async test body under a hard timeout."""

    async def guarded() -> None:
        async with asyncio.timeout(timeout_s):
            await coro

    asyncio.run(guarded())


def axes_config(**overrides: Any) -> Epos2Config:
    """Four axes, gear 100, consumer heartbeat 200 ms, SYNC 20 ms."""
    axis_kw = {k[5:]: overrides.pop(k) for k in list(overrides) if k.startswith("axis_")}
    axes = tuple(AxisConfig(node_id=n, gear_ratio=GEAR, **axis_kw) for n in NODE_IDS)
    kw: dict[str, Any] = {
        "axes": axes,
        "consumer_heartbeat_ms": 200,
        "producer_heartbeat_ms": 50,
        "drive_heartbeat_timeout_s": 0.3,
    }
    kw.update(overrides)
    return Epos2Config(**kw)


@dataclass
class Rig:
    """A simulated drive set and a driver on the same bus."""

    sim: SimEpos2Set
    axes: Epos2Axes


@contextlib.asynccontextmanager
async def rig(spec: BusSpec, config: Epos2Config | None = None) -> AsyncIterator[Rig]:
    """Simulated EPOS2 set plus driver; both released on exit."""
    config = config or axes_config()
    sim = SimEpos2Set(open_bus(spec), [SimAxisConfig(a.node_id, a.gear_ratio) for a in config.axes])
    sim.start()
    axes = Epos2Axes(config, open_bus(spec))
    try:
        yield Rig(sim, axes)
    finally:
        await axes.close()
        sim.stop()
    assert not sim.errors, sim.errors


class Sniffer(can.Listener):
    """Records every frame on the bus: (arbitration id, data hex)."""

    def __init__(self) -> None:
        self.frames: list[tuple[int, str]] = []

    def on_message_received(self, msg: can.Message) -> None:
        self.frames.append((msg.arbitration_id, bytes(msg.data).hex()))
