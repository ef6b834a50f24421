"""Fixtures for the EPOS2 bus tests: bus kinds, unique channels, the leak check."""

from __future__ import annotations

import re
from collections.abc import Iterator

import pytest
from can.interfaces import virtual

from drivers.bus import BusSpec
from tests.support.can_rig import VCAN_OK, VCAN_WHY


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
        return BusSpec(interface="socketcan", channel="vcan0")
    name = re.sub(r"[^A-Za-z0-9_.-]", "_", request.node.name)
    return BusSpec(interface="virtual", channel=f"vcan-{name}")


@pytest.fixture(autouse=True)
def _no_leaked_virtual_channels() -> Iterator[None]:
    """Port of python-can's leak check: every virtual bus a test opens is shut down."""
    before = set(virtual.channels)
    yield
    leaked = set(virtual.channels) - before
    assert not leaked, f"virtual channels left open: {leaked}"
