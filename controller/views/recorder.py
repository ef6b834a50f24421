"""``ebplan record``: the telemetry of a running service into an MCAP file, or a rosbag2 directory.

The recorder follows the service (:func:`controller.recording.follow`): it subscribes to
``<prefix>/**`` with history (started before the service it retries the connection every 100 ms,
and the service's publishers hand it what they cached since the run started, so the file begins
at the first tick whatever the start order, as long as the recorder comes within
``telemetry.history_s``), and it keeps recording across a daemon's runs, stops and faults until it
is stopped (SIGINT, SIGTERM, ``--duration``) or the service shuts down (its liveliness token goes
away). When the first sample arrives it asks the service for its effective configuration (the
``…/config`` queryable) and builds the robot from it: its forward kinematics for the task-space
channels, its URDF, joint names and link chain for ``/tf``, ``/joint_states`` and
``/robot_description``. The file is always finished (indexes, footer); with nothing seen there is
no file.

Two sinks: :class:`Recording` (the MCAP channels of :mod:`controller.views.channels`, JSON) and
:class:`BagRecording` (``--ros2``: a rosbag2 directory of the ROS 2 topics of
:mod:`controller.ros2.translate`, CDR, what ``ros2 bag play`` and Foxglove open; the topic names
are the service's ``telemetry.ros2`` ones).

Log times are the publisher's timestamps (Zenoh timestamping), so samples replayed from the
service's cache keep their own times; the receive time is the fallback.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from controller.recording import Arrivals, Followed, follow
from controller.telemetry import ZenohSettings
from controller.views.channels import INFO, TOPICS, TaskView, Translator
from controller.views.mcap_file import McapWriter, ebplan_version, versions

logger = logging.getLogger("ebplan.record")


def _service_config(config: dict[str, Any]) -> Any:
    """The :class:`controller.config.ServiceConfig` of a service's config reply, or None."""
    from pydantic import ValidationError

    from controller.config import ServiceConfig

    try:
        return ServiceConfig.model_validate(config)
    except ValidationError as exc:
        logger.warning("the service's config does not validate here (%s)", exc)
        return None


def task_view_of(config: dict[str, Any]) -> TaskView | None:
    """Forward kinematics, URDF and link chain of the robot a service config describes (None if it
    cannot be built; without a URDF the task channels stay, the chain is ``world → ee``)."""
    from controller.ros2.robot import DescriptionError, RobotDescription
    from controller.service.motion import MotionError, robot_and_joint_path

    cfg = _service_config(config)
    if cfg is None:
        return None
    try:
        robot, joint_path = robot_and_joint_path(cfg)
    except (MotionError, ValueError, OSError) as exc:
        logger.warning("no task-space channels: the service's config gives no robot (%s)", exc)
        return None
    try:
        description = RobotDescription.of(cfg.robot)
    except DescriptionError as exc:
        logger.warning("no /robot_description: %s", exc)
        description = None
    return TaskView.of(robot, joint_path, description)


class Recording:
    """The state of one MCAP recording: the writer, the translator, what was seen."""

    def __init__(self, out: Path, prefix: str) -> None:
        self.out = out
        self.writer = McapWriter(out, library=f"ebplan record {ebplan_version()}")
        self.prefix = prefix
        self.translator = Translator(prefix)
        self.lock = threading.Lock()
        self.samples = 0  #: telemetry samples received
        self.first_t: float | None = None  #: run time of the first planner sample
        #: joints samples seen before the robot's kinematics were known (their poses come later)
        self._early: list[tuple[dict[str, Any], int]] | None = []
        self.writer.metadata("ebplan.versions", versions())
        self.writer.metadata(
            "ebplan.recording", {"prefix": prefix, "tool": "ebplan record", "started_at_ns": str(time.time_ns())}
        )
        for topic, schema in self.translator.topics.items():
            self.writer.channel(topic, schema)

    def on_sample(self, stream: str, payload: dict[str, Any], ns: int | None) -> None:
        log_ns = time.time_ns() if ns is None else ns
        with self.lock:
            self.samples += 1
            if stream == "planner" and self.first_t is None:
                self.first_t = float(payload.get("t", float("nan")))
            for topic, msg in self.translator.sample(stream, payload, log_ns):
                self.writer.write(topic, TOPICS[topic], msg, log_ns)
            if stream == "joints" and self._early is not None:
                self._early.append((payload, log_ns))

    def describe_service(self, config: dict[str, Any] | None) -> None:
        """Stores the service's effective config and adds its robot's task-space channels."""
        if config is None:
            logger.warning("the service did not answer %s/config: the recording has no config", self.prefix)
            return
        self.writer.attach("config.json", "application/json", json.dumps(config).encode())
        telemetry = config.get("telemetry", {}) if isinstance(config.get("telemetry"), dict) else {}
        self.writer.metadata(
            "ebplan.run", {"robot_id": str(telemetry.get("robot_id", "")), "kind": "telemetry", "prefix": self.prefix}
        )
        task = task_view_of(config)
        with self.lock:
            early, self._early = self._early or [], None
            if task is None:
                return
            self.translator.task = task
            self.translator.name = f"ebplan/{telemetry.get('robot_id', '')}"
            for topic, schema in self.translator.topics.items():
                self.writer.channel(topic, schema)
            t0 = early[0][1] if early else time.time_ns()
            for topic, msg in self.translator.start(t0):
                self.writer.write(topic, TOPICS[topic], msg, t0)
            for payload, ns in early:  # the poses of the samples that came before the kinematics
                for topic, msg in self.translator.task_messages(payload, ns):
                    self.writer.write(topic, TOPICS[topic], msg, ns)
        now = time.time_ns()
        for topic, msg in self.translator.log(now, INFO, "recording: first sample received"):
            self.writer.write(topic, TOPICS[topic], msg, now)

    def close(self) -> None:
        """Finishes the file; removes it when no sample came."""
        with self.lock:
            now = time.time_ns()
            for topic, msg in self.translator.finish(now):
                self.writer.write(topic, TOPICS[topic], msg, now)
        self.writer.close()
        if not self.samples:
            self.out.unlink(missing_ok=True)


class BagRecording:
    """A rosbag2 recording of the ROS 2 topics (``ebplan record --ros2``): samples are kept until
    the service's config names the robot, then translated (:class:`controller.ros2.translate.Ros2Translator`)."""

    def __init__(self, out: Path, prefix: str) -> None:
        from controller.ros2.rosbag2 import Rosbag2Writer

        self.out = out
        self.prefix = prefix
        self.bag = Rosbag2Writer(
            out, library=f"ebplan record {ebplan_version()}", custom_data={"ebplan.prefix": prefix}
        )
        self.lock = threading.Lock()
        self.samples = 0
        self.first_t: float | None = None
        self._translator: Any = None
        self._names: dict[str, str] = {}
        self._early: list[tuple[str, dict[str, Any], int]] = []
        self.problem = ""  #: why nothing could be translated (no config, no robot)

    @property
    def messages(self) -> int:
        return self.bag.messages

    def on_sample(self, stream: str, payload: dict[str, Any], ns: int | None) -> None:
        log_ns = time.time_ns() if ns is None else ns
        with self.lock:
            self.samples += 1
            if stream == "planner" and self.first_t is None:
                self.first_t = float(payload.get("t", float("nan")))
            if self._translator is None:
                self._early.append((stream, payload, log_ns))
            else:
                self._write(stream, payload, log_ns)

    def _write(self, stream: str, payload: dict[str, Any], ns: int) -> None:
        for role, data in self._translator.sample(stream, payload, ns):
            self.bag.write(self._names[role], data, ns)

    def describe_service(self, config: dict[str, Any] | None) -> None:
        """The service's robot and topic names: declares the topics, writes the URDF and what
        came before."""
        from controller.ros2.node import QOS, resolved_topics
        from controller.ros2.robot import DescriptionError, RobotDescription
        from controller.ros2.translate import ROBOT_DESCRIPTION, ROLES, Ros2Translator, effort_scale

        cfg = None if config is None else _service_config(config)
        if cfg is None:
            self.problem = f"the service did not answer {self.prefix}/config with a valid configuration"
            logger.warning("%s: nothing can be named, the bag stays empty", self.problem)
            return
        try:
            translator = Ros2Translator(RobotDescription.of(cfg.robot), cfg.lifted.dt_s, effort_scale(cfg))
        except DescriptionError as exc:
            self.problem = str(exc)
            return
        names = resolved_topics(cfg.telemetry.ros2)
        self.bag.custom_data["ebplan.robot_id"] = cfg.telemetry.robot_id
        for role, name in names.items():
            self.bag.topic(name, ROLES[role], QOS[role])
        with self.lock:
            self._names = names
            self._translator = translator
            early, self._early = self._early, []
            t0 = early[0][2] if early else time.time_ns()
            self.bag.write(names[ROBOT_DESCRIPTION], translator.robot_description(), t0)
            for stream, payload, ns in early:
                self._write(stream, payload, ns)

    def close(self) -> None:
        """Finishes the bag (metadata.yaml); removes it when nothing was recorded."""
        if self.bag.messages:
            self.bag.close()
        else:
            self.bag.abort()


def record(
    settings: ZenohSettings,
    prefix: str,
    out: Path,
    duration_s: float | None = None,
    until_stopped: Callable[[], bool] | None = None,
    wait_s: float | None = None,
    on_first: Callable[[], None] | None = None,
    arrivals: Arrivals | None = None,
    ros2: bool = False,
    on_unreached: Callable[[Any], None] | None = None,
) -> tuple[Recording | BagRecording, Followed]:
    """Records ``<prefix>/**`` into ``out`` (MCAP; ``ros2``: a rosbag2 directory) while
    :func:`controller.recording.follow` goes; returns the finished recording and how it ended.
    ``arrivals`` counts the samples per stream (what ``ebplan record`` reports)."""
    rec: Recording | BagRecording = BagRecording(out, prefix) if ros2 else Recording(out, prefix)
    try:
        done = follow(
            settings,
            prefix,
            rec,
            duration_s,
            wait_s,
            until_stopped,
            on_first=on_first,
            arrivals=arrivals,
            on_unreached=on_unreached,
        )
    finally:
        rec.close()
    return rec, done


def record_mcap(
    prefix: str,
    out: Path,
    connect: list[str],
    duration_s: float | None = None,
    mode: str = "peer",
    until_stopped: Callable[[], bool] | None = None,
    wait_s: float | None = None,
    on_first: Callable[[], None] | None = None,
    arrivals: Arrivals | None = None,
) -> Recording:
    """:func:`record` into an MCAP file, without a login (tests, scripts)."""
    from controller.telemetry import tool_settings

    rec, _ = record(tool_settings(connect, mode), prefix, out, duration_s, until_stopped, wait_s, on_first, arrivals)
    assert isinstance(rec, Recording)
    return rec
