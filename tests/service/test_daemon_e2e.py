"""End to end, the daemon (``ebplan serve``) in a subprocess, simulated EPOS2 drives in another, both
on the 127.0.0.1 socketcand hub in a third; the test is the operator (the command protocol over
Zenoh, logged in) and ``ebplan ctl`` in subprocesses; every state transition is watched on
``<prefix>/status``."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from controller.daemon.states import State, can_go
from controller.service.summary import validate as validate_summary
from controller.views.mcap_file import check, read_metadata
from tests.support.daemon import DaemonRig, Source, StatusLog
from tests.support.outputs import csv_rows, run_summary, strict_json
from tests.support.processes import ROOT, wait_for

pytestmark = pytest.mark.integration


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[DaemonRig]:
    r = DaemonRig(tmp_path)
    try:
        yield r
    finally:
        r.close()


def ctl(rig: DaemonRig, *args: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    cred = rig.tmp / "operator.cred"
    cred.write_text("operator:op-secret\n")
    return subprocess.run(
        [
            sys.executable,
            "-m",
            "controller.cli",
            "ctl",
            "--connect",
            f"tcp/127.0.0.1:{rig.zport}",
            "--prefix",
            "ebplan/e2e",
            "--credentials",
            str(cred),
            *args,
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )


def test_the_commanded_sequence_end_to_end(rig: DaemonRig) -> None:
    t_start = time.monotonic()
    rig.start_daemon()
    op = Source(rig.zport, name="e2e-operator")
    assert op.wait(30), "no daemon"
    log = StatusLog(rig.zport)
    try:
        op.wait_state("idle", 30)
        assert all(s == "SWITCH_ON_DISABLED" for s in rig.drive_states())
        assert ctl(rig, "status").stdout.strip() == "idle"
        booted = op.state()  # no position is read before the first enable: null, and why (was [null, …])
        assert booted["q"] is None
        assert booted["q_note"].startswith("no position read since start-up")
        # no lease, no command; then the lease
        assert "no lease" in op.refused("enable")["reason"]
        op.acquire()
        op.ok("enable")
        ready = op.state()
        assert ready["state"] == "ready"
        assert len(ready["q"]) == 4
        assert ready["q_note"] == ""
        assert all(s == "OPERATION_ENABLED" for s in rig.drive_states())
        op.ok("goto-start", path="short")
        op.wait_state("ready", 20)
        # run 1: a budget change mid-path, a refused command while running, then stop
        r1 = op.ok("run", path="short", budget=0.3)["data"]
        assert op.state()["state"] == "running"
        refused = op.refused("goto-start", path="short")
        assert "not accepted in state running" in refused["reason"]
        assert not op.refused("enable")["accepted"]
        at_start = op.state()["q"]
        wait_for(lambda: (op.state().get("run") or {}).get("s", 0) > 0.2, 10)
        assert op.state()["q"] != at_start  # the run's measured joints, not its start (was the start)
        op.ok("budget", budget=0.25)
        op.ok("stop")
        op.wait_state("ready", 10)
        # run 2 from the path start, through ebplan ctl run --wait (its summary on stdout)
        op.ok("goto-start", path="short")
        op.wait_state("ready", 20)
        op.ok("lease", action="release")
        op.token = None
        done = ctl(rig, "run", "--path", "short", "--budget", "0.3", "--wait")
        assert done.returncode == 0, done.stdout + done.stderr
        summary2 = json.loads(done.stdout)
        assert summary2["completed"], summary2
        # a fault: EMCY on node 2 while holding; run refused; reset; run again
        op.acquire()
        rig.inject(2, 0x7500)
        op.wait_state("fault", 10)
        refused = op.refused("run", path="short")
        assert "not accepted in state fault" in refused["reason"]
        assert wait_for(lambda: all(s in ("FAULT", "SWITCH_ON_DISABLED") for s in rig.drive_states()), 5)
        assert wait_for(rig.at_rest, 5)
        op.ok("reset")
        assert op.state()["state"] == "idle"
        op.ok("enable")
        op.ok("goto-start", path="short")
        op.wait_state("ready", 20)
        r3 = op.ok("run", path="short")["data"]
        op.wait_state("ready", 30)
        op.ok("disable")
        disabled = op.state()
        assert disabled["state"] == "idle"
        assert len(disabled["q"]) == 4
        assert disabled["q_note"].startswith("the last position read")
        assert wait_for(lambda: all(s == "SWITCH_ON_DISABLED" for s in rig.drive_states()), 5)
        assert wait_for(rig.at_rest, 5)
        time.sleep(0.3)  # the last status samples
        transitions = log.transitions()
        elapsed = time.monotonic() - t_start
    finally:
        log.close()
        op.close()
    # every transition published, in order, each one the state machine has
    seqs = [t[0] for t in transitions]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), transitions
    assert all(prev is None or can_go(State(prev), State(state)) for _, prev, state in transitions), transitions
    states = [state for _, _, state in transitions]
    expected = [
        "enabling",
        "ready",
        "moving",
        "ready",
        "running",
        "stopping",
        "ready",
        "moving",
        "ready",
        "running",
        "ready",
        "fault",
        "resetting",
        "idle",
        "enabling",
        "ready",
        "moving",
        "ready",
        "running",
        "ready",
        "disabling",
        "idle",
    ]
    assert states[-len(expected) :] == expected, states
    # each run's record: trace, summary, effective config, versions
    runs = sorted(p for p in rig.out_base.iterdir() if p.name != "latest")
    assert len(runs) == 3, runs
    ids = {r1["run_id"], summary2["run_id"], r3["run_id"]}
    assert {p.name.rsplit("-", 1)[1] for p in runs} == ids
    for run in runs:
        summary = run_summary(run / "summary.json")  # the one schema, its budget figures consistent
        meta = strict_json(run / "run.json")
        assert meta["config"]["paths"]["short"]["terms"][0]["amplitude"] == 0.5
        assert meta["versions"]["ebplan"]
        assert meta["versions"]["python"]
        assert summary["trace_complete"] is True
        assert csv_rows(run / "trace.csv") == summary["ticks"] > 50
        report = check(run / "run.mcap")  # run.mcap as ebplan run writes it: every message valid, CRCs checked
        assert report.ok, "\n".join(report.lines())
        assert report.error_count == 0
        assert report.per_topic["/planner"] == summary["ticks"]
        assert read_metadata(run / "run.mcap")["ebplan.run"]["run_id"] == run.name
        assert summary["timing"] == "thesis"  # this test's config
        assert summary["planner_unit"] == "J"  # the dynamic model (daemon_config.toml)
        # the model source's budget: the model's energy times budget.measured_per_model
        assert summary["budget_unit"] == "J × budget.measured_per_model"
        assert validate_summary(summary).kind == "daemon"
    first = strict_json(runs[0] / "summary.json")
    assert not first["completed"]
    assert first["reason"].startswith("stop")
    change = first["budget_changes"][0]
    # the budget command sets what is left (0.25 less what was used); the path's budget is that
    # plus what was used: 0.25 to the rounding of one subtraction and one addition
    assert change["budget_after"] == pytest.approx(0.25, rel=1e-15, abs=1e-16)
    assert change["left_after"] == pytest.approx(0.25 - change["used"], rel=1e-15)
    assert first["budget_initial"] == change["budget_after"]
    assert all(strict_json(r / "summary.json")["completed"] for r in runs[1:])
    rc, out = rig.daemon_output(1) if rig.daemon and rig.daemon.poll() is not None else (0, "")
    assert rc == 0, out
    print(f"daemon e2e: {elapsed:.1f} s for the sequence")  # noqa: T201 - the measured figure (-s)
