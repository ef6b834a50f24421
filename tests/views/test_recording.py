"""Recordings of the demo, end to end (one demo-length run): ``ebplan record`` started *before* the
service and another started 3 s *after* it both hold the run from its first tick; every message of
both, and of the run's own ``run.mcap``, is valid against its channel's schema (mcap's reader,
CRCs checked); the effective config and the software versions are inside."""

from __future__ import annotations

import csv
import json
import time
from pathlib import Path

import pytest

from controller.views.mcap_file import check, messages, read_attachments, read_metadata
from tests.support.processes import free_port, spawn, stop, wait_for

pytestmark = pytest.mark.integration


def _trace_ticks(path: Path) -> list[float]:
    with path.open() as fh:
        return [float(row["t"]) for row in csv.DictReader(fh)]


def test_the_demo_recorded_whatever_the_start_order(tmp_path: Path) -> None:
    zport = free_port()
    endpoint = f"tcp/127.0.0.1:{zport}"
    early, late, base = tmp_path / "early.mcap", tmp_path / "late.mcap", tmp_path / "runs"
    first = spawn("controller.cli", "record", "--out", str(early), "--connect", endpoint, "--duration", "90")
    time.sleep(1.0)  # the recorder is up and retrying before the service exists
    service = spawn("controller.cli", "run", "--out", str(base), "--set", f'telemetry.listen=["{endpoint}"]')
    second = None
    try:
        assert wait_for(lambda: (base / "latest" / "progress.json").exists(), 30)
        time.sleep(3.0)  # the path is under way when the second recorder starts
        second = spawn("controller.cli", "record", "--out", str(late), "--connect", endpoint, "--duration", "90")
        service_out, _ = service.communicate(timeout=120)
        assert service.returncode == 0, service_out
        for rec in (first, second):
            text, _ = rec.communicate(timeout=30)
            assert rec.returncode == 0, text
    finally:
        for proc in (first, service, second):
            if proc is not None:
                stop(proc)
    out = (base / "latest").resolve()  # the run directory BASE/<start>-<id>
    ticks = _trace_ticks(out / "trace.csv")
    assert ticks[0] == 0.0
    for path in (early, late, out / "run.mcap"):
        report = check(path)
        assert report.ok, "\n".join(report.lines())
        assert report.error_count == 0
        planner = [m.data["t"] for m in messages(path, ["/planner"])]
        assert planner[0] == 0.0, path  # the first tick is in the file
        assert planner == sorted(planner)
        meta = read_metadata(path)
        assert meta["ebplan.versions"]["ebplan"] != "not installed", meta
        assert meta["ebplan.versions"]["mcap"] != "not installed", meta
        config = json.loads(read_attachments(path)["config.json"])
        assert config["robot"]["model"] == "tetis"
        assert config["telemetry"]["listen"] == [endpoint]
        assert {"/planner", "/joints", "/joint_states", "/log", "/task_path", "/ee_pose"} <= set(report.per_topic)
        joints = next(iter(messages(path, ["/joints"]))).data
        assert {"q", "q_ref", "qd_ref", "e", "current", "command"} <= set(joints)
    # the telemetry publishes every tick of the demo (decimation 1): the recordings have them all
    for path in (early, late):
        assert [m.data["t"] for m in messages(path, ["/planner"])] == pytest.approx(ticks), path
    run_meta = read_metadata(out / "run.mcap")["ebplan.run"]
    assert run_meta["kind"] == "service"
    assert run_meta["run_id"] == out.name
    assert "summary.json" in read_attachments(out / "run.mcap")
