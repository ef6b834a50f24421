"""A run's own MCAP file (``run.mcap``), written from its trace: ``ebplan run``, ``sim``, ``cosim``.

The trace (:mod:`controller.trace.schema`: one row per control tick) becomes the channels of a
recording (:mod:`controller.views.channels`) at the full control rate, so one Foxglove layout and
one figures module read the service's files, the simulator's and the telemetry recordings alike.
The file carries the run's identity and software versions as metadata (``ebplan.run``,
``ebplan.versions``, ``ebplan.units``) and the effective configuration as an attachment
(``config.json``; the config file as given too, when there is one), and the run's
``summary.json`` at the end.

Log times are the run's wall clock: ``started_at_ns`` + ``t``.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from controller.trace.schema import TraceSchema
from controller.views.channels import TOPICS, TaskView, Translator
from controller.views.mcap_file import McapWriter, ebplan_version, versions

F64 = npt.NDArray[np.float64]
logger = logging.getLogger("ebplan.run_file")

RUN_MCAP = "run.mcap"
#: the run's rosbag2 directory (``telemetry.ros2.record_runs``)
RUN_BAG = "rosbag2"
RUN_SCENE_PERIOD_S = 5.0
RUN_DERIVED_PERIOD_S = 0.02

#: planner fields ← trace columns
PLANNER_COLUMNS = {
    "t": "t",
    "s": "s",
    "sd": "sd",
    "sdd": "sdd",
    "v": "v",
    "error": "energy_error",
    "budget": "budget",
    "status": "status",
    "energy_tick": "energy_tick",
    "meter_used": "meter_used",
    "tracking_error": "tracking_error",
}
#: joints fields ← per-joint trace column templates
JOINT_COLUMNS = {
    "q": "q{i}",
    "qd": "qd{i}",
    "current": "i{i}",
    "command": "u{i}",
    "q_ref": "q{i}_d",
    "qd_ref": "qd{i}_d",
    "tau": "tau{i}",
}
INT_FIELDS = ("status",)


@dataclass
class RunInfo:
    """Who wrote the run and with what: the file's metadata and attachments."""

    run_id: str
    kind: str  #: service, sim or cosim
    robot_id: str
    config_json: str  #: the effective configuration (every key, defaults included)
    started_at_ns: int = field(default_factory=time.time_ns)
    config_file: str | None = None  #: the config file as given (path), if any
    config_text: str | None = None  #: its text
    overrides: Sequence[str] = ()
    energy_unit: str = "planner unit"
    extra: dict[str, str] = field(default_factory=dict)


def trace_payloads(columns: Sequence[str], rows: F64) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """The planner and joints payloads (telemetry field names) of each trace row; NaN stays NaN
    here (the translator leaves such a field out)."""
    schema = TraceSchema.of(columns)
    index = {c: k for k, c in enumerate(columns)}
    cols = {c: rows[:, k].tolist() for c, k in index.items()}
    n = rows.shape[0]
    planner = [{f: cols[c][r] for f, c in PLANNER_COLUMNS.items()} for r in range(n)]
    for p in planner:
        if p["status"] == p["status"]:
            p["status"] = int(p["status"])
    per_joint = {f: [cols[tpl.format(i=i)] for i in range(1, schema.joints + 1)] for f, tpl in JOINT_COLUMNS.items()}
    joints = []
    for r in range(n):
        j: dict[str, Any] = {"t": cols["t"][r]}
        for f, series in per_joint.items():
            j[f] = [s[r] for s in series]
        j["e"] = [a - b for a, b in zip(j["q_ref"], j["q"], strict=True)]
        joints.append(j)
    return planner, joints


def write_run_mcap(
    path: Path,
    columns: Sequence[str],
    rows: F64,
    info: RunInfo,
    task: TaskView | None = None,
    summary: dict[str, Any] | None = None,
    log: Sequence[tuple[float, int, str]] = (),
) -> int:
    """Writes ``path`` from the trace ``rows``; returns the messages written.

    ``log``: ``(t, foxglove level, text)`` lines for ``/log`` (e.g. start and end of the run).
    """
    # a file is read whole: the path travelled every RUN_SCENE_PERIOD_S is enough (and keeps it small)
    # and Foxglove's standard joint and pose messages at 50 Hz (the data itself is in /joints, every tick)
    translator = Translator(
        f"ebplan/{info.robot_id}", task, scene_period_s=RUN_SCENE_PERIOD_S, derived_period_s=RUN_DERIVED_PERIOD_S
    )
    t0 = info.started_at_ns
    with McapWriter(path, library=f"ebplan {info.kind} {ebplan_version()}", flush_s=3600.0) as w:
        w.metadata(
            "ebplan.run",
            {
                "run_id": info.run_id,
                "kind": info.kind,
                "robot_id": info.robot_id,
                "started_at_ns": str(t0),
                "config_file": info.config_file or "",
                "overrides": list(info.overrides),
                **info.extra,
            },
        )
        w.metadata("ebplan.versions", versions())
        names = None if task is None else task.joint_names
        schema = TraceSchema.of(columns)
        if names is not None:
            w.metadata("ebplan.joints", {"names": names})
        w.metadata("ebplan.columns", schema.labels(names))
        w.metadata(
            "ebplan.units",
            {
                "budget": info.energy_unit,
                "energy_error": info.energy_unit,
                "q": "rad",
                "qd": "rad/s",
                "current": "A",
                "command": "rad/s",
                "t": "s",
            },
        )
        w.attach("config.json", "application/json", info.config_json.encode(), t0)
        try:
            from controller.config.reference import to_toml

            w.attach("effective.toml", "application/toml", (to_toml(json.loads(info.config_json)) + "\n").encode(), t0)
        except (TypeError, ValueError):  # a config that is not a table: the JSON says it all
            pass
        if info.config_text is not None:
            name = Path(info.config_file).name if info.config_file else "config.toml"
            w.attach(name, "application/toml", info.config_text.encode(), t0)
        for topic, schema_name in translator.topics.items():
            if topic in ("/status",):
                continue  # a run file has no service status stream: its story is in /log
            w.channel(topic, schema_name)
        for topic, msg in translator.start(t0):
            w.write(topic, TOPICS[topic], msg, t0)
        lines = sorted(log)
        li = 0
        planner, joints = trace_payloads(columns, rows)
        for p, j in zip(planner, joints, strict=True):
            ns = t0 + round(p["t"] * 1e9) if p["t"] == p["t"] else t0
            while li < len(lines) and lines[li][0] <= p["t"]:
                for topic, msg in translator.log(ns, lines[li][1], lines[li][2]):
                    w.write(topic, TOPICS[topic], msg, ns)
                li += 1
            for stream, payload in (("planner", p), ("joints", j)):
                for topic, msg in translator.sample(stream, payload, ns):
                    w.write(topic, TOPICS[topic], msg, ns)
        end = t0 + (round(float(rows[-1, 0]) * 1e9) if rows.size and rows[-1, 0] == rows[-1, 0] else 0)
        for _, level, text in lines[li:]:
            for topic, msg in translator.log(end, level, text):
                w.write(topic, TOPICS[topic], msg, end)
        for topic, msg in translator.finish(end):
            w.write(topic, TOPICS[topic], msg, end)
        if summary is not None:
            w.attach("summary.json", "application/json", summary_json(summary).encode(), end)
        return w.messages


def _description(cfg: Any) -> Any:
    """The robot's :class:`controller.ros2.robot.RobotDescription`, or None (logged)."""
    from controller.ros2.robot import DescriptionError, RobotDescription

    try:
        return RobotDescription.of(cfg.robot)
    except DescriptionError as exc:
        logger.warning("run record without the URDF: %s", exc)
        return None


def write_run_bag(
    directory: Path,
    cfg: Any,
    columns: Sequence[str],
    rows: F64,
    started_at_ns: int,
    run_id: str = "",
) -> int:
    """A rosbag2 directory of a run from its trace (``telemetry.ros2.record_runs``; the run record
    writer calls it): the ROS 2 topics of :mod:`controller.ros2.translate`, named as
    ``telemetry.ros2`` names them, at the control rate, stamped ``started_at_ns + t``. The trace
    has no planner horizon, so ``speed_scaling_factor`` is NaN there. Returns the messages written;
    raises OSError or DescriptionError (a ValueError)."""
    from controller.ros2.node import QOS, resolved_topics
    from controller.ros2.robot import RobotDescription
    from controller.ros2.rosbag2 import Rosbag2Writer
    from controller.ros2.translate import ROBOT_DESCRIPTION, ROLES, Ros2Translator, effort_scale

    translator = Ros2Translator(RobotDescription.of(cfg.robot), cfg.lifted.dt_s, effort_scale(cfg))
    names = resolved_topics(cfg.telemetry.ros2)
    custom = {"ebplan.run_id": run_id, "ebplan.robot_id": cfg.telemetry.robot_id}
    with Rosbag2Writer(directory, library=f"ebplan {ebplan_version()}", custom_data=custom) as bag:
        for role, name in names.items():
            bag.topic(name, ROLES[role], QOS[role])
        bag.write(names[ROBOT_DESCRIPTION], translator.robot_description(), started_at_ns)
        planner, joints = trace_payloads(columns, rows)
        for p, j in zip(planner, joints, strict=True):
            ns = started_at_ns + round(p["t"] * 1e9) if p["t"] == p["t"] else started_at_ns
            for stream, payload in (("planner", p), ("joints", j)):
                for role, data in translator.sample(stream, payload, ns):
                    bag.write(names[role], data, ns)
        return bag.messages


def config_text(path: str | None) -> str | None:
    """The text of a config file, or None (no file, or unreadable: the effective config is there)."""
    if not path:
        return None
    try:
        return Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return None


def summary_json(summary: dict[str, Any]) -> str:
    """Strict JSON of a summary (NaN → null)."""

    def fix(x: Any) -> Any:
        if isinstance(x, float):
            return x if x == x and abs(x) != float("inf") else None
        if isinstance(x, dict):
            return {str(k): fix(v) for k, v in x.items()}
        if isinstance(x, list | tuple):
            return [fix(v) for v in x]
        return x

    return json.dumps(fix(summary), allow_nan=False)


def write_service_run_mcap(
    out: Path,
    cfg: Any,
    columns: Sequence[str],
    trace: F64,
    summary: dict[str, Any],
    *,
    completed: bool,
    reason: str,
    robot_name: str,
    task: TaskView | None,
    energy_unit: str,
    budget_initial: float,
    t_path_end: float | None,
    started_at_ns: int,
    config_file: str | None = None,
    overrides: Sequence[str] = (),
    extra: dict[str, str] | None = None,
) -> int:
    """``out/run.mcap`` of a service run (``ebplan run`` or a run of the daemon): the trace as
    recording channels, the effective config (``cfg``, a ServiceConfig), versions, the run id and
    the summary inside, with the run's start, path end and outcome on ``/log``, the robot's URDF
    and link chain; with ``telemetry.ros2.record_runs`` also ``out/rosbag2/`` (:func:`write_run_bag`).
    Raises OSError or ValueError (the caller logs it: ``trace.csv`` is the record)."""
    from controller.views.channels import INFO, WARNING

    description = _description(cfg)
    if task is not None and task.description is None:
        task.description = description  # the URDF and the link chain: /robot_description, /tf
    info = RunInfo(
        run_id=out.name,
        kind="service",
        robot_id=cfg.telemetry.robot_id,
        config_json=cfg.model_dump_json(),
        started_at_ns=started_at_ns,
        config_file=config_file,
        config_text=config_text(config_file),
        overrides=overrides,
        energy_unit=energy_unit,
        extra=extra or {},
    )
    end_t = float(trace[-1, 0]) if trace.size else 0.0
    log = [(0.0, INFO, f"run started: {robot_name}, budget {budget_initial:.4g} {energy_unit}")]
    if t_path_end is not None:
        log.append((t_path_end, INFO, "path finished"))
    log.append((end_t, INFO if completed else WARNING, f"{'completed' if completed else 'NOT completed'}: {reason}"))
    written = write_run_mcap(out / RUN_MCAP, columns, trace, info, task, summary=summary, log=log)
    if cfg.telemetry.ros2.record_runs:  # after run.mcap: a bag that fails costs nothing else
        write_run_bag(out / RUN_BAG, cfg, columns, trace, started_at_ns, out.name)
    return written
