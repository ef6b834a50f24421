"""``ebplan record``: the telemetry of a running service into an MCAP file.

The recorder subscribes to ``<prefix>/**`` with history (:func:`controller.telemetry.subscribe`):
started before the service it retries the connection every 100 ms, and the service's publishers
hand it what they cached since the run started, so the file begins at the first tick whatever
the start order (as long as the recorder comes within ``telemetry.history_s``). When the first
sample arrives it asks the service for its effective configuration (the ``…/config``
queryable), stores it (attachment ``config.json``, metadata ``ebplan.run``) and builds the
robot's forward kinematics from it for the task-space channels. It stops at the service's
``stopping`` status, after ``duration_s``, after ``wait_s`` with nothing seen, or on
SIGTERM/SIGINT, and always finishes the file (indexes, footer).

Log times are the publisher's timestamps (Zenoh timestamping), so samples replayed from the
service's cache keep their own times; the receive time is the fallback.
"""

from __future__ import annotations

import contextlib
import logging
import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from controller.recording import Arrivals
from controller.telemetry import TelemetryError, query_config, subscribe, tool_settings
from controller.views.channels import INFO, TOPICS, TaskView, Translator
from controller.views.mcap_file import McapWriter, ebplan_version, versions

logger = logging.getLogger("ebplan.record")


def task_view_of(config: dict[str, Any]) -> TaskView | None:
    """Forward kinematics of the robot a service config describes (None if it cannot be built)."""
    from pydantic import ValidationError

    from controller.config import ServiceConfig

    try:
        cfg = ServiceConfig.model_validate(config)
        from controller.service.motion import MotionError, robot_and_joint_path

        robot, joint_path = robot_and_joint_path(cfg)
    except (ValidationError, MotionError, ValueError, OSError) as exc:
        logger.warning("no task-space channels: the service's config gives no robot (%s)", exc)
        return None
    return TaskView.of(robot, joint_path)


class Recording:
    """The state of one recording: the writer, the translator, what was seen."""

    def __init__(self, out: Path, prefix: str, arrivals: Arrivals | None = None) -> None:
        self.arrivals = arrivals or Arrivals()
        self.writer = McapWriter(out, library=f"ebplan record {ebplan_version()}")
        self.prefix = prefix
        self.translator = Translator(prefix)
        self.lock = threading.Lock()
        self.samples = 0  #: telemetry samples received
        self.first_t: float | None = None  #: run time of the first planner sample
        self.stopping = threading.Event()
        self.first = threading.Event()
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
            self.arrivals.add(stream)
            if stream == "planner" and self.first_t is None:
                self.first_t = float(payload.get("t", float("nan")))
            for topic, msg in self.translator.sample(stream, payload, log_ns):
                self.writer.write(topic, TOPICS[topic], msg, log_ns)
            if stream == "joints" and self._early is not None:
                self._early.append((payload, log_ns))
        self.first.set()
        if stream == "status" and payload.get("state") == "stopping":
            self.stopping.set()

    def describe_service(self, config: dict[str, Any] | None) -> None:
        """Stores the service's effective config and adds its robot's task-space channels."""
        if config is None:
            logger.warning("the service did not answer %s/config: the recording has no config", self.prefix)
            return
        import json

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

    def close(self) -> None:
        with self.lock:
            now = time.time_ns()
            for topic, msg in self.translator.finish(now):
                self.writer.write(topic, TOPICS[topic], msg, now)
        self.writer.close()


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
    """Records ``<prefix>/**`` into ``out`` (MCAP) until the service stops, ``duration_s``, ``wait_s``
    with nothing seen, ``until_stopped()`` or SIGTERM/SIGINT; returns the finished recording.
    ``arrivals`` counts the samples per stream (what ``ebplan record`` reports)."""
    rec = Recording(out, prefix, arrivals)
    stop = threading.Event()
    previous: dict[signal.Signals, Any] = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGTERM, signal.SIGINT):
            previous[sig] = signal.signal(sig, lambda *_: stop.set())
    try:
        try:
            session, sub = subscribe(tool_settings(connect, mode), prefix, lambda s, p: None, on_timed=rec.on_sample)
        except TelemetryError:
            rec.close()
            raise
        try:
            start = time.monotonic()
            deadline = None if duration_s is None else start + duration_s
            described = False
            while not (stop.is_set() or rec.stopping.is_set()):
                if deadline is not None and time.monotonic() >= deadline:
                    break
                if until_stopped is not None and until_stopped():
                    break
                if wait_s and not rec.first.is_set() and time.monotonic() - start > wait_s:
                    break
                if rec.first.is_set() and not described:
                    described = True
                    if on_first is not None:
                        on_first()
                    rec.describe_service(query_config(session, prefix))
                    for line in rec.translator.log(time.time_ns(), INFO, "recording: first sample received"):
                        rec.writer.write(line[0], TOPICS[line[0]], line[1], time.time_ns())
                stop.wait(0.05)
            time.sleep(0.2)  # the last samples in flight
        finally:
            with contextlib.suppress(Exception):  # a dead transport: nothing left to lose
                sub.undeclare()  # type: ignore[no-untyped-call]
            session.close()  # type: ignore[no-untyped-call]
            rec.close()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return rec
