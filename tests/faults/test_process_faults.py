"""Faults of the service process and of the drives, end to end: SIGKILL (the drives stop, the
trace on disk survives, no tick lost), SIGTERM, EMCY."""

from __future__ import annotations

import io
import subprocess
import sys
import time

import numpy as np
import pytest

from controller.trace import TraceSchema
from tests.support.processes import Rig, wait_for

pytestmark = pytest.mark.integration
CONSUMER_S = 0.25  # drives.consumer_heartbeat_ms of the e2e config (the default)
PERIOD_S = 0.02  # lifted.dt_s
TRACE_FLUSH_S = 0.5  # loops.trace_flush_s (the default)
N_AXES = 4
COLUMNS = TraceSchema(joints=N_AXES).columns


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
        # the reaction the driver configured at start-up (the simulated drive's factory 0x6007 is
        # 0, "no action": without that write the robot would keep moving, see test_heartbeat_reaction)
        assert (d["abort_connection_option"], d["fault_reaction_option"]) == (1, 2), d
        assert d["error_code"] == 0x8130, d
        assert 0x8130 in d["emcy"]
        # the silence the drive saw when it fired: the consumer time plus at most a period
        # (+ slack for the 2 ms physics thread and a loaded machine)
        assert CONSUMER_S <= d["heartbeat_fault_latency_s"] <= CONSUMER_S + PERIOD_S + 0.1, d
    assert stopped_after < 3.0
    assert_trace_survived_the_kill(rig)


def assert_trace_survived_the_kill(rig: Rig) -> None:
    """``trace.csv`` was appended while the run went: it parses, has one row per control tick up
    to at most a flush period (+ a period + slack) before the kill, and ``progress.json`` agrees."""
    assert rig.watcher is not None
    assert not (rig.out_dir / "summary.json").exists()  # the run never ended
    header, rows = rig.trace()
    assert header == COLUMNS
    assert len(rows) > 0
    t = rows[:, 0]
    # strictly increasing, on the tick grid t = k·dt
    assert np.all(np.diff(t) > 0), t
    k = t / PERIOD_S
    assert np.allclose(k, np.round(k), atol=1e-6)
    # one row per tick, none lost before the last flush: the service's own status samples say
    # how many rows it had recorded (ticks) and how many periods it had skipped (overruns) at
    # that tick; that row is in the file at index ticks - 1 with t = (ticks - 1 + overruns)·dt
    statuses = [p for p in rig.watcher.stream("status") if 0 < p["ticks"] <= len(rows)]
    assert statuses, "no status sample covered by the trace"
    for p in statuses:
        assert t[p["ticks"] - 1] == pytest.approx((p["ticks"] - 1 + p["overruns"]) * PERIOD_S, abs=1e-9), p
    # and every tick published on …/planner (every tick: decimation 1) since the watcher
    # connected, up to the last row, is a row
    planner_t = np.array([p["t"] for p in rig.watcher.stream("planner")])
    covered = planner_t[planner_t <= t[-1] + 1e-9]
    assert covered.size >= max(10, 0.9 * np.count_nonzero(t >= covered.min() - 1e-9)), (covered.size, len(rows))
    assert np.all(np.isin(np.round(covered / PERIOD_S), np.round(k))), "a published tick is missing from the trace"
    # data lost: at most the last flush period (+ the period in progress + slack on this machine);
    # the last tick the watcher saw is a lower bound of the loop's time at the kill
    lost_s = float(planner_t.max()) - float(t[-1])
    assert lost_s <= TRACE_FLUSH_S + PERIOD_S + 0.3, lost_s
    progress = rig.progress()
    assert progress["state"] == "running"
    assert 0 < progress["ticks"] <= len(rows)
    assert progress["t"] == pytest.approx(t[progress["ticks"] - 1], abs=1e-9)
    assert progress["s"] == pytest.approx(rows[progress["ticks"] - 1, 1], rel=1e-9)
    assert progress["s"] > 0.0
    assert_raw_trace_lost_no_tick(rig, rows, planner_t)


def assert_raw_trace_lost_no_tick(rig: Rig, flushed: np.ndarray, published_t: np.ndarray) -> None:
    """``ebplan trace-recover`` rebuilds trace.csv from the loop's file mapping (trace.f64): the
    flushed rows are its prefix, and every tick the service published (it records a tick before
    it publishes it) is in it — no tick lost to the kill."""
    proc = subprocess.run(
        [sys.executable, "-m", "controller.cli", "trace-recover", str(rig.out_dir)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    header, rows = rig.trace()
    assert header == COLUMNS
    assert len(rows) >= len(flushed)
    np.testing.assert_array_equal(rows[: len(flushed)], flushed)  # same bytes of the same ticks
    t = rows[:, 0]
    assert np.all(np.diff(t) > 0)
    assert float(published_t.max()) <= float(t[-1]) + 1e-9, (float(published_t.max()), float(t[-1]))
    assert np.all(np.isin(np.round(published_t / PERIOD_S), np.round(t / PERIOD_S)))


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
    # appended while running, the file has the bytes np.savetxt writes (RunResult.write's format;
    # %.10g text parsed and formatted again is the same text)
    header, rows = rig.trace()
    assert header == COLUMNS
    buf = io.StringIO()
    np.savetxt(buf, rows, delimiter=",", header=",".join(COLUMNS), comments="", fmt="%.10g")
    assert (rig.out_dir / "trace.csv").read_text() == buf.getvalue()
    progress = rig.progress()
    assert progress["state"] == "ended"
    assert progress["ticks"] == summary["ticks"]
    assert progress["completed"] is False
    assert progress["reason"] == summary["reason"]
    assert [progress["t"], progress["s"], progress["budget"]] == pytest.approx(rows[-1, [0, 1, 5]], rel=1e-9)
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
