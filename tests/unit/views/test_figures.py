"""The one figures module: a trace.csv, a run.mcap, MCAP and JSON-lines recordings all drawn from the
trace schema's columns; nothing to draw is a FigureError naming the file."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from controller.trace import TraceSchema, format_rows, header_line
from controller.views import channels
from controller.views.figures import FigureError, RunData, budget_drops, from_samples, load, plot, plot_file
from controller.views.run_file import RunInfo, write_run_mcap


def _trace(n: int = 300) -> tuple[list[str], np.ndarray]:
    columns = TraceSchema(2).columns
    rows = np.full((n, len(columns)), np.nan)
    c = columns.index
    t = np.arange(n) * 0.01
    rows[:, c("t")] = t
    rows[:, c("s")] = t / t[-1]
    rows[:, c("v")] = 10.0
    budget = 100.0 - 0.1 * np.arange(n)
    budget[150:] -= 0.2 * budget[150]  # a 20 % drop at t = 1.5 s
    rows[:, c("budget")] = budget
    rows[:, c("energy_error")] = 0.0
    for i in (1, 2):
        rows[:, c(f"q{i}")] = np.sin(t)
        rows[:, c(f"q{i}_d")] = np.sin(t) + 0.01
        rows[:, c(f"qd{i}")] = np.cos(t)
        rows[:, c(f"u{i}")] = np.cos(t)
        rows[:, c(f"i{i}")] = 0.5
    return columns, rows


def _csv(tmp_path: Path, columns: list[str], rows: np.ndarray, unit: str = "J") -> Path:
    path = tmp_path / "trace.csv"
    path.write_bytes(header_line(columns) + format_rows(rows))
    (tmp_path / "summary.json").write_text(json.dumps({"budget_unit": unit}))
    return path


def test_a_trace_csv_is_drawn_with_units_and_the_drop_marked(tmp_path: Path) -> None:
    columns, rows = _trace()
    run = load(_csv(tmp_path, columns, rows))
    assert run.energy_unit == "J"
    assert run.joints == 2
    assert len(run.disturbances) == 1
    t, label = run.disturbances[0]
    assert t == pytest.approx(1.5)
    assert label == "budget −20 %"
    paths = plot(run, tmp_path / "fig")
    assert [p.name for p in paths] == ["budget_v.png", "joints.png"]
    assert all(p.stat().st_size > 10_000 for p in paths)


def test_the_budget_column_is_labelled_in_the_planner_unit_not_the_sources(tmp_path: Path) -> None:
    """summary.json's one schema names the budget source's unit budget_unit (A·rad for the drive
    currents) and the planner's planner_unit: the trace's budget column is the planner's."""
    columns, rows = _trace()
    path = _csv(tmp_path, columns, rows)
    summary = {"schema": "ebplan.summary/v1", "budget_unit": "A·rad", "planner_unit": "J"}
    (tmp_path / "summary.json").write_text(json.dumps(summary))
    assert load(path).energy_unit == "J"


def test_a_daemon_run_read_through_latest_is_named_timed_and_unit_labelled(tmp_path: Path) -> None:
    """A daemon's run directory: no budget_unit in an old summary, the config in run.json says the
    optimal timing with the dynamic model; read through BASE/latest it keeps its own name."""
    columns, rows = _trace()
    rows[:, columns.index("sd")] = 0.1
    rows[:, columns.index("v")] = 1e-3  # the energy price, not a pace
    run_dir = tmp_path / "20261216T065200Z-95a4f5"
    run_dir.mkdir()
    (run_dir / "trace.csv").write_bytes(header_line(columns) + format_rows(rows))
    (run_dir / "summary.json").write_text(json.dumps({"run_id": "95a4f5"}))
    (run_dir / "run.json").write_text(
        json.dumps({"config": {"planner": {"timing": "optimal", "energy_model": "dynamic"}}})
    )
    (tmp_path / "latest").symlink_to(run_dir.name)
    run = load(tmp_path / "latest" / "trace.csv")
    assert (run.title, run.timing, run.energy_unit) == ("20261216T065200Z-95a4f5", "optimal", "J")
    assert [p.name for p in plot(run, tmp_path / "fig")] == ["budget_v.png", "joints.png"]
    (run_dir / "run.json").unlink()
    assert load(run_dir / "trace.csv").timing == "thesis"  # nothing says otherwise: the thesis's v


def test_steady_consumption_is_no_disturbance() -> None:
    t = np.arange(1000, dtype=np.float64) * 0.01
    run = RunData({"t": t, "budget": 100.0 - 9.0 * t}, "x")
    assert budget_drops(run) == []


def test_a_run_file_and_a_recording_are_drawn_like_the_trace(tmp_path: Path) -> None:
    columns, rows = _trace()
    path = tmp_path / "run.mcap"
    write_run_mcap(path, columns, rows, RunInfo("r", "sim", "rr", "{}", energy_unit="J"))
    run = load(path)
    assert run.energy_unit == "J"
    assert run.title == "r (sim)"
    np.testing.assert_allclose(run.columns["q2_d"], rows[:, columns.index("q2_d")])
    assert len(run.disturbances) == 1
    assert len(plot_file(path, tmp_path / "f")) == 2


def test_an_old_json_lines_recording(tmp_path: Path) -> None:
    path = tmp_path / "rec.jsonl"
    lines = [
        {"stream": "planner", "payload": {"t": k * 0.1, "s": k / 9, "v": 1.0, "budget": 9.0 - k}} for k in range(10)
    ]
    lines += [{"stream": "joints", "payload": {"t": k * 0.1, "q": [0.1 * k], "qd": [0.1]}} for k in range(10)]
    path.write_text("\n".join(json.dumps(x) for x in lines) + "\n")
    run = load(path)
    assert run.joints == 1
    assert math.isnan(run.columns["q1_d"][0])  # no setpoints in the former format: left out
    assert len(plot(run, tmp_path)) == 2


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (None, "no such file"),
        ("", "empty file"),
        ("t,s,v,budget\n", "a header and no rows"),
        ("t,s\n1,2,3\n", "rows of 3 values under a header of 2"),
        ("t,s\nx,y\n", "not a trace"),
    ],
)
def test_nothing_to_draw_is_a_figure_error_naming_the_file(tmp_path: Path, content: str | None, message: str) -> None:
    path = tmp_path / "trace.csv"
    if content is not None:
        path.write_text(content)
    with pytest.raises(FigureError, match=message) as err:
        plot_file(path)
    assert str(path) in str(err.value)


def test_an_empty_recording_is_a_figure_error(tmp_path: Path) -> None:
    with pytest.raises(FigureError, match="no planner samples"):
        from_samples([], [], "rec.mcap")
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"not mcap")
    with pytest.raises(FigureError, match="cannot read it as MCAP"):
        load(bad)


def test_the_figures_joint_colours_are_the_layouts() -> None:
    from controller.views import figures, layout

    assert figures.COLORS == layout.COLORS
    assert channels.TOPICS["/joints"] == "ebplan.joints/v2"


def test_the_figures_name_the_joints_as_the_robot_model_does(tmp_path: Path) -> None:
    """A trace beside a run.json whose config names the robot: the legends say the URDF's joint
    names; a run.mcap carries them as metadata; without a robot, q1 …"""
    columns, rows = _trace()
    path = _csv(tmp_path, columns, rows)
    (tmp_path / "run.json").write_text(json.dumps({"config": {"robot": {"model": "rr-planar"}}}))
    run = load(path)
    assert run.joint_names == ["joint1", "joint2"]
    assert [run.joint_label(i) for i in (1, 2)] == ["joint1", "joint2"]
    (tmp_path / "run.json").unlink()
    assert load(path).joint_label(2) == "q2"
    mcap = tmp_path / "run.mcap"
    write_run_mcap(mcap, columns, rows, RunInfo("r1", "sim", "x", json.dumps({"robot": {"model": "rr-planar"}})))
    assert load(mcap).joint_names == ["joint1", "joint2"]  # from its config attachment


def test_the_trace_labels_name_the_joints_and_keep_the_column_names() -> None:
    labels = TraceSchema(2).labels(["shoulder", "elbow"])
    assert list(labels) == TraceSchema(2).columns  # the names stay q1 …
    assert labels["q1"] == "shoulder: measured joint position [rad]"
    assert labels["i2"] == "elbow: motor current [A]"
    assert TraceSchema(2).labels()["q2_d"] == "joint 2: joint position setpoint [rad]"
