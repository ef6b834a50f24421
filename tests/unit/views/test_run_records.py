"""A run's own record as ROS tools and Foxglove read it: ``run.mcap`` carries the URDF, the whole
link chain on ``/tf``, the joint names and the columns' labels; with
``telemetry.ros2.record_runs`` the run also gets a rosbag2 directory that rosbags' ``AnyReader``
opens (topics, types, one message per tick)."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from controller.config import load_service_config
from controller.robot import builtin
from controller.trace import TraceSchema
from controller.views.channels import TaskView
from controller.views.mcap_file import check, messages, read_metadata
from controller.views.run_file import RUN_BAG, RUN_MCAP, write_service_run_mcap


def _rows(n: int) -> tuple[list[str], np.ndarray]:
    columns = TraceSchema(4).columns
    rows = np.full((n, len(columns)), np.nan)
    c = columns.index
    t = np.arange(n) * 0.02
    rows[:, c("t")] = t
    rows[:, c("s")] = t / t[-1]
    for name in ("sd", "sdd", "v", "budget", "energy_error", "status", "energy_tick", "meter_used", "tracking_error"):
        rows[:, c(name)] = 0.0
    for i in range(1, 5):
        for tpl in ("q{i}", "q{i}_d", "qd{i}", "qd{i}_d", "u{i}", "i{i}"):
            rows[:, c(tpl.format(i=i))] = 0.1 * i * np.sin(t)
    return columns, rows


def _write(out: Path, record_runs: bool) -> Any:
    cfg = load_service_config(None, [f"telemetry.ros2.record_runs={'true' if record_runs else 'false'}"])
    columns, rows = _rows(120)
    robot = builtin("tetis")

    class Path0:  # a fixed joint path for the task view's reference
        def values(self, s: Any, order: int = 0) -> Any:
            return np.tile(np.array([0.0, -0.44, 1.8, -1.37]), (len(s), 1))[None, :, :]

    out.mkdir()
    write_service_run_mcap(
        out,
        cfg,
        columns,
        rows,
        {"completed": True},
        completed=True,
        reason="path completed",
        robot_name="tetis",
        task=TaskView.of(robot, Path0()),
        energy_unit="A·rad",
        budget_initial=2.0,
        t_path_end=2.3,
        started_at_ns=time.time_ns(),
    )
    return cfg


def test_run_mcap_carries_the_urdf_the_chain_the_names_and_the_labels(tmp_path: Path) -> None:
    out = tmp_path / "run"
    _write(out, record_runs=False)
    assert not (out / RUN_BAG).exists()  # off by default
    report = check(out / RUN_MCAP)
    assert report.ok, "\n".join(report.lines())
    assert report.schemas["/robot_description"] == "std_msgs/msg/String"
    urdf = next(iter(messages(out / RUN_MCAP, ["/robot_description"]))).data["data"]
    assert '<robot name="tetis">' in urdf
    tf = next(iter(messages(out / RUN_MCAP, ["/tf"]))).data["transforms"]
    assert [t["child_frame_id"] for t in tf][-1] == "ee"
    assert len(tf) == 10
    meta = read_metadata(out / RUN_MCAP)
    assert json.loads(meta["ebplan.joints"]["names"]) == ["joint1", "joint2", "joint3", "joint4"]
    assert meta["ebplan.columns"]["q3"] == "joint3: measured joint position [rad]"
    names = [j["name"] for j in next(iter(messages(out / RUN_MCAP, ["/joint_states"]))).data["joints"]]
    assert names == ["joint1", "joint2", "joint3", "joint4"]


def test_record_runs_writes_a_rosbag2_any_reader_opens(tmp_path: Path) -> None:
    rosbags = pytest.importorskip("rosbags.highlevel")
    out = tmp_path / "run"
    _write(out, record_runs=True)
    with rosbags.AnyReader([out / RUN_BAG]) as reader:
        counts = {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}
        state = next(
            reader.deserialize(raw, conn.msgtype)
            for conn, _, raw in reader.messages()
            if conn.topic == "/ebplan/controller_state"
        )
    assert counts == {
        "/joint_states": ("sensor_msgs/msg/JointState", 120),
        "/tf": ("tf2_msgs/msg/TFMessage", 120),
        "/robot_description": ("std_msgs/msg/String", 1),
        "/ebplan/controller_state": ("control_msgs/msg/JointTrajectoryControllerState", 120),
    }
    assert math.isnan(state.speed_scaling_factor)  # the trace holds no horizon: not known, not 1
