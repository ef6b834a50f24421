"""Faults of the service process and of the drives, end to end: SIGKILL, SIGTERM, EMCY."""

from __future__ import annotations

import time

import pytest

from tests.faults.harness import Rig, wait_for

pytestmark = pytest.mark.integration
CONSUMER_S = 0.25  # drives.consumer_heartbeat_ms of the e2e config (the default)
PERIOD_S = 0.02  # lifted.dt_s


def test_sigkill_mid_path_the_drives_stop_through_their_consumer_heartbeat(rig: Rig) -> None:
    rig.start()
    rig.wait_s(0.2)
    assert not rig.at_rest()  # the robot is moving
    killed = time.monotonic()
    rig.kill()
    # every drive: host heartbeat lost → EMCY 0x8130 → quick stop → FAULT, at rest
    assert wait_for(lambda: all(d["state"] == "FAULT" for d in rig.drives()) and rig.at_rest(), 5.0), rig.drives()
    stopped_after = time.monotonic() - killed
    for d in rig.drives():
        assert d["error_code"] == 0x8130, d
        assert 0x8130 in d["emcy"]
        # the silence the drive saw when it fired: the consumer time plus at most a period
        # (+ slack for the 2 ms physics thread and a loaded machine)
        assert CONSUMER_S <= d["heartbeat_fault_latency_s"] <= CONSUMER_S + PERIOD_S + 0.1, d
    assert stopped_after < 3.0


def test_sigterm_mid_path_ramps_disables_exits_zero_and_writes_outputs(rig: Rig) -> None:
    rig.start()
    rig.wait_s(0.2)
    assert rig.proc is not None
    rig.proc.terminate()
    t = time.monotonic()
    code, out = rig.finish(30)
    assert code == 0, out
    assert time.monotonic() - t < 10
    summary = rig.summary()
    assert summary["reason"].startswith("stop requested")
    assert summary["axes_disabled"]
    assert rig.trace_rows() == summary["ticks"] > 0
    assert wait_for(rig.at_rest, 2.0), rig.drives()
    # disabled (CiA 402 switch-on disabled), not faulted: the consumer heartbeat was disarmed
    time.sleep(CONSUMER_S + 0.1)
    for d in rig.drives():
        assert d["state"] == "SWITCH_ON_DISABLED", d
        assert 0x8130 not in d["emcy"], d


def test_emcy_on_one_axis_mid_path_stops_every_axis_and_names_it(rig: Rig) -> None:
    rig.start()
    rig.wait_s(0.2)
    rig.inject(2, 0x7500)  # EPOS2 "communication error" on node 2 (axis 1)
    t = time.monotonic()
    code, out = rig.finish(30)
    assert code == 1, out
    assert time.monotonic() - t < 10
    assert "0x7500" in out
    assert "node 2" in out or "axis 1" in out, out
    summary = rig.summary()
    assert not summary["completed"]
    assert "drive fault" in summary["reason"]
    assert rig.trace_rows() == summary["ticks"] > 0
    assert wait_for(rig.at_rest, 2.0), rig.drives()
    states = {d["node_id"]: d["state"] for d in rig.drives()}
    assert states[2] == "FAULT"
    # the others were quick-stopped by the driver and then disabled (not re-enabled on the way)
    assert all(states[n] == "SWITCH_ON_DISABLED" for n in (1, 3, 4)), states
    assert summary["axes_disabled"]


@pytest.mark.parametrize("how", ["silence", "freeze"])
def test_one_drive_silent_or_its_feedback_frozen_stops_every_axis(rig: Rig, how: str) -> None:
    """``silence``: node 3's heartbeat and TPDOs stop; ``freeze``: only its TPDOs (the service
    would otherwise control on stale positions)."""
    rig.start()
    rig.wait_s(0.2)
    rig.command(f"{how} 3")
    t = time.monotonic()
    code, out = rig.finish(30)
    assert code == 1, out
    assert time.monotonic() - t < 10
    assert "node 3" in out, out
    summary = rig.summary()
    assert "drive fault" in summary["reason"] or "no " in summary["reason"], summary["reason"]
    assert wait_for(rig.at_rest, 3.0), rig.drives()
    states = {d["node_id"]: d["state"] for d in rig.drives()}
    assert all(s != "OPERATION_ENABLED" for s in states.values()), states
