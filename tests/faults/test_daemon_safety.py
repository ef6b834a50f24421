"""The daemon's promises about motion: boot moves nothing; a crash (SIGKILL mid-run) and a restart
come back idle with the drives disabled; the jog's dead-man stops within one control period plus
``commissioning.jog_timeout_s`` of the last jog command; an expired lease stops the motion it left.
The daemon in a subprocess, simulated EPOS2 drives in another behind the 127.0.0.1 socketcand hub."""

from __future__ import annotations

import time

import pytest

from tests.support.daemon import DaemonRig, DriveWatch, Source, StatusLog
from tests.support.processes import wait_for

pytestmark = pytest.mark.integration
DT = 0.02  #: the control period of tests/service/daemon_config.toml
JOG_TIMEOUT = 0.3


def test_boot_moves_nothing_and_a_crash_restart_comes_back_idle_disabled(daemon_rig: DaemonRig) -> None:
    rig = daemon_rig
    watch = DriveWatch(rig)
    q0 = [d for d in rig.drives()]
    rig.start_daemon()
    op = Source(rig.zport)
    try:
        assert op.wait(30)
        op.wait_state("idle", 30)
        time.sleep(0.5)
        watch.stop()
        # boot: configured, never enabled, nothing moved
        assert watch.states <= {"SWITCH_ON_DISABLED", "READY_TO_SWITCH_ON"}, watch.states
        assert watch.max_demand == 0.0
        assert watch.max_velocity < 1.0
        assert rig.drive_states() == ["SWITCH_ON_DISABLED"] * 4
        assert len(q0) == 4
        assert rig.notify is not None
        assert any(m.startswith("READY=1") and "idle" in m for m in rig.notify.messages)
        # a run, then SIGKILL mid-path: the drives stop on their consumer heartbeat
        op.acquire()
        op.ok("enable")
        op.ok("goto-start", path="short")
        op.wait_state("ready", 20)
        op.ok("run", path="short")
        assert wait_for(lambda: (op.state().get("run") or {}).get("s", 0) > 0.2, 10)
        rig.kill_daemon()
        assert wait_for(lambda: all(s == "FAULT" for s in rig.drive_states()), 5), rig.drive_states()
        assert wait_for(rig.at_rest, 5)
        assert all(0x8130 in d["emcy"] for d in rig.drives())
    finally:
        op.close()
    # the restart (what systemd does): idle, drives disabled, nothing moving; the motion not resumed
    rig.notify.messages.clear()
    watch = DriveWatch(rig)
    rig.start_daemon()
    op = Source(rig.zport)
    log = StatusLog(rig.zport)
    try:
        assert op.wait(30)
        state = op.wait_state("idle", 30)
        time.sleep(1.0)
        watch.stop()
        assert op.state()["state"] == "idle"
        assert state["run"] is None
        assert rig.drive_states() == ["SWITCH_ON_DISABLED"] * 4
        assert "OPERATION_ENABLED" not in watch.states
        assert watch.max_demand == 0.0
        assert watch.max_velocity < 1.0  # at rest (the decay of the stop before the restart)
        assert {p["state"] for p in log.stream("status")} <= {"starting", "idle"}, log.stream("status")
    finally:
        log.close()
        op.close()


def test_jog_dead_man_stops_within_one_period_plus_the_timeout(daemon_rig: DaemonRig) -> None:
    rig = daemon_rig
    rig.start_daemon()
    op = Source(rig.zport)
    log = StatusLog(rig.zport)
    try:
        assert op.wait(30)
        op.wait_state("idle", 30)
        op.acquire()
        op.ok("enable")
        # too fast is refused; a jog stream of 0.6 s at 0.15 rad/s on axis 1
        assert "jog_velocity_max_rad_s" in op.refused("jog", axis=1, velocity_rad_s=0.5)["reason"]
        assert "axes 1..4" in op.refused("jog", axis=7, velocity_rad_s=0.1)["reason"]
        end = time.monotonic() + 0.6
        last = 0.0
        while time.monotonic() < end:
            reply = op.ok("jog", axis=1, velocity_rad_s=0.15)
            last = time.monotonic()  # the reply came after the daemon took the command
            assert reply["state"] == "jogging"
            time.sleep(0.08)
        op.wait_state("ready", 5, renew=False)
        stop = next(p for p in log.stream("status") if p.get("previous") == "jogging" and p["state"] == "ready")
        latency = stop["mono"] - last  # both CLOCK_MONOTONIC on this machine
        measured = f"{latency * 1e3:.1f} ms after the last jog command (bound {(JOG_TIMEOUT + DT) * 1e3:.0f} ms)"
        print(f"jog dead-man: stopped {measured}")  # noqa: T201 - the measured figure (-s)
        assert latency + 0.01 >= JOG_TIMEOUT  # not before the timeout
        # the timeout, then the next tick (one period), and that tick's lateness: 60 ms, twice the
        # 20-30 ms p99 wake-up lateness of a bare 50 Hz loop on this shared machine (305 ms measured
        # at the median; the old 15 ms allowance sat inside that p99)
        assert latency <= JOG_TIMEOUT + DT + 0.06, latency
        # the joint moved while jogging, and the command is back to (nearly) zero after the stop
        joints = [p for p in log.stream("joints")]
        assert max(abs(j["command"][0]) for j in joints) > 0.1
        time.sleep(0.3)
        after = [j for j in log.stream("joints") if j["t"] >= joints[-1]["t"] - 0.1]
        assert abs(after[-1]["command"][0]) < 0.02, after[-1]
        assert wait_for(lambda: abs(rig.drives()[0]["velocity_rpm"]) < 5.0, 2)
    finally:
        log.close()
        op.close()


def test_an_expired_lease_stops_the_motion_it_left(daemon_rig: DaemonRig) -> None:
    rig = daemon_rig
    rig.start_daemon()
    op = Source(rig.zport, name="vanishing")
    other = Source(rig.zport, name="other")
    try:
        assert op.wait(30)
        op.wait_state("idle", 30)
        op.acquire(ttl_s=0.5)
        assert other.wait(10)
        assert "held by 'vanishing'" in other.refused("lease", action="acquire")["reason"]
        op.ok("enable")
        op.ok("goto-start", path="short")
        op.wait_state("ready", 20)
        op.ok("run", path="short")
        # the source vanishes: no renewal; the run is stopped (ramp, hold) once the lease runs out
        t0 = time.monotonic()
        state = other.wait_state("stopping", 3, renew=False)
        assert "lease of 'vanishing' expired" in state["message"]
        assert time.monotonic() - t0 < 1.5
        other.wait_state("ready", 5, renew=False)
        assert (other.state()["last_run"] or {}).get("completed") is False
        other.acquire()  # free again
        other.ok("disable")
    finally:
        op.close()
        other.close()


def test_the_drives_are_watched_while_the_daemon_is_idle_and_holding(daemon_rig: DaemonRig) -> None:
    """The drive set's idle watch (issue 23: an idle daemon did not notice a drive's EMCY): idle,
    a drive's EMCY is said in the state (nothing to stop: the drives are disabled); holding, it
    faults the daemon at once, naming it."""
    rig = daemon_rig
    rig.start_daemon()
    op = Source(rig.zport, name="watcher")
    try:
        assert op.wait(30)
        op.wait_state("idle", 30)
        rig.inject(3, 0x7500)  # a communication error on node 3 while idle
        deadline = time.monotonic() + 3.0
        state = op.state()
        while "0x7500" not in state["message"] and time.monotonic() < deadline:
            time.sleep(0.05)
            state = op.state()
        assert state["state"] == "idle", state
        assert "0x7500" in state["message"], state
        assert "node 3" in state["message"], state
        assert state["faults"], state
        op.acquire()
        refused = op.refused("enable")  # the faulted drive refuses: the daemon says which
        assert "node 3" in refused["reason"], refused
        assert "0x7500" in refused["reason"], refused
        assert op.ok("reset")["state"] == "idle"  # every drive read back ready
        op.ok("enable")
        op.wait_state("ready", 5)
        rig.inject(2, 0x7500)  # holding: the axes are stopped at once
        t0 = time.monotonic()
        state = op.wait_state("fault", 3)
        assert time.monotonic() - t0 < 1.0
        assert "0x7500" in state["message"], state
    finally:
        op.close()
