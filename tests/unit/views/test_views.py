"""The channels, their schemas, MCAP writing/checking/recovery, the run file and the layout."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from controller.trace import TraceSchema
from controller.views import channels, layout, schemas
from controller.views.mcap_file import McapWriter, check, messages, read_attachments, read_metadata, recover
from controller.views.run_file import RunInfo, trace_payloads, write_run_mcap


def test_every_schema_is_in_the_subset_foxglove_reads() -> None:
    for name, schema in schemas.all_schemas().items():
        assert schemas.foxglove_problems(schema) == [], name
        assert schema["title"] == name  # Foxglove recognises its schemas by name


def test_the_subset_check_catches_what_foxglove_refuses() -> None:
    bad = {
        "type": "object",
        "properties": {
            "a": {"type": ["number", "null"]},
            "b": {"$ref": "#/x"},
            "c": {"type": "array", "items": {"type": "array"}},
        },
    }
    assert len(schemas.foxglove_problems(bad)) == 3


def test_a_field_that_is_not_finite_is_left_out() -> None:
    t = channels.Translator("ebplan/x")
    out = dict(
        t.sample(
            "joints",
            {
                "t": 0.1,
                "q": [0.0, 1.0],
                "current": [math.nan, 1.0],
                "command": [None, 1.0],
                "tau": [0.0, math.inf],
                "unknown": 3,
            },
            5,
        )
    )
    assert out["/joints"] == {"t": 0.1, "q": [0.0, 1.0]}
    assert out["/joint_states"]["joints"] == [{"name": "q1", "position": 0.0}, {"name": "q2", "position": 1.0}]
    assert t.sample("planner", {"s": 0.5}, 5) == []  # no time: nothing to plot it against


def test_status_changes_become_log_lines() -> None:
    t = channels.Translator("ebplan/x")
    topics = [
        [topic for topic, _ in t.sample("status", {"t": k, "state": state, "message": msg}, k)]
        for k, (state, msg) in enumerate([("running", ""), ("running", ""), ("stopping", "drive fault")])
    ]
    assert topics == [["/status", "/log"], ["/status"], ["/status", "/log"]]
    log = t.sample("status", {"t": 3.0, "state": "stopping", "message": "other"}, 3)[1][1]
    assert log["level"] == channels.WARNING
    assert "other" in log["message"]


def test_quaternion_of_a_rotation() -> None:
    c, s = math.cos(0.3), math.sin(0.3)
    for rot in (
        np.eye(3),
        np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]]),
        np.diag([1.0, -1.0, -1.0]),
        np.diag([-1.0, 1.0, -1.0]),
        np.diag([-1.0, -1.0, 1.0]),
    ):
        q = channels._quaternion(rot)
        assert math.isclose(sum(v * v for v in q.values()), 1.0)
    q = channels._quaternion(np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]]))
    assert q["z"] == pytest.approx(math.sin(0.15))
    assert q["w"] == pytest.approx(math.cos(0.15))


def _write(path: Path, n: int = 50, flush_s: float = 1.0) -> McapWriter:
    w = McapWriter(path, library="test", flush_s=flush_s)
    w.metadata("ebplan.run", {"run_id": "r1", "list": [1, 2]})
    w.attach("config.json", "application/json", b'{"a": 1}')
    for k in range(n):
        w.write("/planner", "ebplan.planner/v1", {"t": k * 0.02, "v": 1.0}, 1_000_000 + k * 20_000_000)
    return w


def test_mcap_round_trip_and_check(tmp_path: Path) -> None:
    path = tmp_path / "a.mcap"
    _write(path).close()
    report = check(path)
    assert report.ok
    assert report.messages == 50
    assert report.per_topic == {"/planner": 50}
    assert report.schemas == {"/planner": "ebplan.planner/v1"}
    assert report.duration_s == pytest.approx(0.98)
    assert read_metadata(path)["ebplan.run"] == {"run_id": "r1", "list": "[1, 2]"}
    assert read_attachments(path) == {"config.json": b'{"a": 1}'}
    assert [m.data["t"] for m in messages(path)][:2] == [0.0, 0.02]


def test_check_reports_a_message_against_its_schema(tmp_path: Path) -> None:
    path = tmp_path / "bad.mcap"
    w = _write(path, 3)
    w.write("/planner", "ebplan.planner/v1", {"t": "late", "x": 1}, 9)  # a string time and an unknown key
    w.close()
    report = check(path)
    assert not report.ok
    assert report.error_count == 2
    assert any("'late' is not of type 'number'" in e for e in report.errors)


def test_recover_a_file_cut_by_a_kill(tmp_path: Path) -> None:
    path = tmp_path / "cut.mcap"
    w = _write(path, 200, flush_s=0.0)  # a chunk per message: what a 1 s flush does over 200 s
    w._fh.flush()
    data = path.read_bytes()
    cut = tmp_path / "cut-short.mcap"
    cut.write_bytes(data[: len(data) - 100])  # no footer, no summary, the last chunk incomplete
    fixed = tmp_path / "fixed.mcap"
    kept = recover(cut, fixed)
    assert 150 < kept < 200
    report = check(fixed)
    assert report.ok
    assert report.messages == kept
    assert read_attachments(fixed) == {"config.json": b'{"a": 1}'}  # written first: kept
    w.close()


def _trace(n: int = 200, joints: int = 2) -> tuple[list[str], np.ndarray]:
    columns = TraceSchema(joints).columns
    rows = np.full((n, len(columns)), np.nan)
    c = columns.index
    t = np.arange(n) * 0.01
    rows[:, c("t")] = t
    rows[:, c("s")] = t / t[-1]
    rows[:, c("v")] = 10.0
    rows[:, c("budget")] = 100.0 - t
    rows[:, c("status")] = 1
    for i in range(1, joints + 1):
        rows[:, c(f"q{i}")] = np.sin(t)
        rows[:, c(f"q{i}_d")] = np.sin(t) + 0.01
        rows[:, c(f"qd{i}")] = np.cos(t)
        rows[:, c(f"qd{i}_d")] = np.cos(t)
        rows[:, c(f"u{i}")] = np.cos(t)
        rows[:, c(f"i{i}")] = 0.5
    return columns, rows


def test_trace_payloads_follow_the_trace_schema() -> None:
    columns, rows = _trace(5)
    planner, joints = trace_payloads(columns, rows)
    assert planner[1]["t"] == 0.01
    assert planner[1]["status"] == 1
    assert isinstance(planner[1]["status"], int)
    assert joints[1]["e"] == pytest.approx([0.01, 0.01])
    assert math.isnan(joints[1]["tau"][0])  # NaN here; the translator leaves the field out


def test_run_file_of_a_trace(tmp_path: Path) -> None:
    from controller.planner import LinePath
    from controller.robot import builtin

    columns, rows = _trace()
    robot = builtin("rr-planar")
    task = channels.TaskView.of(robot, LinePath([0.0, 0.0], [1.0, 0.5]).tabulate(65))
    info = RunInfo(
        run_id="r9",
        kind="sim",
        robot_id="rr",
        config_json=json.dumps({"robot": {"model": "rr-planar"}}),
        started_at_ns=10**18,
        config_file="x.toml",
        config_text="[robot]\n",
        overrides=["a=1"],
    )
    path = tmp_path / "run.mcap"
    n = write_run_mcap(
        path,
        columns,
        rows,
        info,
        task,
        summary={"completed": True, "left": math.nan},
        log=[(0.0, channels.INFO, "start"), (9.0, channels.INFO, "end")],
    )
    report = check(path)
    assert report.ok, report.lines()
    assert report.messages == n
    assert report.per_topic["/planner"] == 200
    assert report.per_topic["/joints"] == 200
    assert report.per_topic["/log"] == 2
    assert "/status" not in report.per_topic
    meta = read_metadata(path)
    assert meta["ebplan.run"]["run_id"] == "r9"
    assert meta["ebplan.run"]["overrides"] == '["a=1"]'
    att = read_attachments(path)
    assert json.loads(att["summary.json"]) == {"completed": True, "left": None}
    assert att["x.toml"] == b"[robot]\n"
    first = next(iter(messages(path, ["/planner"])))
    assert first.log_time_ns == 10**18
    pose = next(iter(messages(path, ["/ee_pose"]))).data["pose"]["position"]
    assert pose["x"] == pytest.approx(robot.frame_placement(np.sin([0.0, 0.0]))[0, 3])


def test_the_committed_layout_is_the_built_one_and_fits_the_channels() -> None:
    assert layout.shipped() == layout.build(4)
    assert layout.check(layout.shipped()) == []
    assert layout.check(layout.build(6)) == []
    broken = layout.build(2)
    broken["configById"]["Plot!v"]["paths"][0]["value"] = "/planner.nothing"
    assert layout.check(broken) == ["Plot!v: /planner.nothing is None, not a number"]
