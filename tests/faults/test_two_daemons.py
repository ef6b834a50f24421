"""Two daemons on one CAN bus (issue 22: "a second daemon takes the bus while the first is idle").

Before, the second daemon's start-up listened 0.3 s for SYNC or NMT, heard nothing from the idle
first, reset and configured the drives, and enabled and jogged a joint while the first said
idle. Now the idle first beats (its drives disabled) and the second exits 3 at start-up naming
that heartbeat, having sent nothing; and a second that does not look (``drives.master_listen_s =
0``) takes the bus anyway, after which the first refuses to enable, naming the second's frames.
``ebplan serve`` in subprocesses, simulated EPOS2 drives in another behind the socketcand hub.
"""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import pytest

from tests.support.daemon import DAEMON_CONFIG, DaemonRig, DriveWatch, Source, serve_args
from tests.support.processes import free_port, spawn, stop

pytestmark = pytest.mark.integration


def _second(rig: DaemonRig, tmp: Path, *extra: str) -> tuple[subprocess.Popen[str], int]:
    """Another daemon on the same bus (its own telemetry port and run records)."""
    zport = free_port()
    args = serve_args(
        DAEMON_CONFIG, zport, rig.users, tmp / "second-out", "--set", f"drives.port={rig.hub_port}", *extra
    )
    return spawn(*args), zport


def test_a_second_daemon_beside_an_idle_one_exits_3_and_moves_nothing(daemon_rig: DaemonRig, tmp_path: Path) -> None:
    rig = daemon_rig
    rig.start_daemon()
    op = Source(rig.zport)
    try:
        assert op.wait(30)
        op.wait_state("idle", 30)
        watch = DriveWatch(rig)
        emcy_before = [list(d["emcy"]) for d in rig.drives()]
        second, _ = _second(rig, tmp_path)
        t0 = time.monotonic()
        out, _ = second.communicate(timeout=60)
        took = time.monotonic() - t0
        watch.stop()
        assert second.returncode == 3, out
        last = [line for line in out.splitlines() if line.strip()][-1]
        assert "another CANopen master is on the bus: 0x77F heartbeat of node 127" in last, out
        assert took < 30
        # nothing reached the drives: not reset (no boot-up), never enabled, no demand
        assert watch.states == {"SWITCH_ON_DISABLED"}, watch.states
        assert watch.max_demand == 0.0
        assert [list(d["emcy"]) for d in rig.drives()] == emcy_before
        assert op.state()["state"] == "idle"
    finally:
        op.close()


def test_an_idle_daemon_refuses_to_enable_once_another_master_took_the_bus(
    daemon_rig: DaemonRig, tmp_path: Path
) -> None:
    rig = daemon_rig
    rig.start_daemon()
    op = Source(rig.zport)
    second: subprocess.Popen[str] | None = None
    try:
        assert op.wait(30)
        op.wait_state("idle", 30)
        second, zport = _second(rig, tmp_path, "--set", "drives.master_listen_s=0")  # it does not look
        other = Source(zport)
        try:
            assert other.wait(30)
            other.wait_state("idle", 30)
        finally:
            other.close()
        watch = DriveWatch(rig)
        op.acquire()
        reply = op.send("enable")
        watch.stop()
        assert reply is not None
        assert not reply["accepted"], reply
        assert "another CANopen master is on the bus" in reply["reason"], reply
        assert "0x77F" in reply["reason"], reply
        assert "refusing to enable" in reply["reason"], reply
        assert watch.states <= {"SWITCH_ON_DISABLED", "READY_TO_SWITCH_ON"}, watch.states
        assert watch.max_demand == 0.0
    finally:
        op.close()
        if second is not None:
            stop(second)
