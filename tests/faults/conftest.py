"""Fixtures of the fault-injection suite (the rig itself is in :mod:`tests.support.processes`)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.support.daemon import DaemonRig
from tests.support.processes import Rig


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[Rig]:
    r = Rig(tmp_path)
    try:
        yield r
    finally:
        r.close()


@pytest.fixture
def daemon_rig(tmp_path: Path) -> Iterator[DaemonRig]:
    """Hub + simulated drives in another process + (once started) the daemon."""
    r = DaemonRig(tmp_path)
    try:
        yield r
    finally:
        r.close()
