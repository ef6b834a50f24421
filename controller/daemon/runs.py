"""The daemon's runs: each ``run`` command becomes one run core, its record, and its summary.

:func:`prepare_run` checks and builds everything a run needs before anything moves (refusing with a
ValueError that names why, nothing moved): the run's configuration (the command's path and budget
over the daemon's), its motion (the planner tables, built once per named path), the robot at the
path's start, the budget source, then the run core (:class:`controller.service.core.RunCore`) —
the planner's plan at the run's budget and the guard's start check of it, in a thread (the
optimal timing's cold plan takes 0.1–0.5 s, and the hold cycle that keeps the drives' consumer
heartbeat alive runs on the event loop meanwhile) — and the run record
(:class:`controller.service.record.RunRecord`: its own directory, retention ``loops.keep_runs``).
The run core's control loop (:class:`controller.service.loop.ControlLoop`) then runs the path;
:func:`run_summary` and :func:`write_record` end it (``summary.json``: a
:class:`~controller.service.summary.DaemonRunSummary`).
"""

from __future__ import annotations

import asyncio
import logging
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError

from controller.config import ServiceConfig, format_validation_error
from controller.daemon.protocol import RunRequest
from controller.sdnotify import Notifier
from controller.service.budget import BudgetSource, ReservoirBudget, budget_source
from controller.service.core import RunCore, max_rows, service_core
from controller.service.loop import ControlLoop
from controller.service.motion import Motion, MotionError, build_motion
from controller.service.record import RecordError, RunRecord, service_run_mcap, versions
from controller.service.summary import complete

logger = logging.getLogger("ebplan.daemon")


@dataclass
class DaemonRun:
    """A path in progress: its configuration, its run core (planner, budget, tick, record) and loop."""

    run_id: str
    path: str
    client: str
    cfg: ServiceConfig
    motion: Motion
    core: RunCore
    loop: ControlLoop
    stop: asyncio.Event
    request: dict[str, Any]
    started_utc: float = field(default_factory=time.time)
    stop_kind: str = ""  #: "", stop, quick, disable, lease, shutdown

    @property
    def budget(self) -> BudgetSource:
        return self.core.budget

    @property
    def record(self) -> RunRecord | None:
        return self.core.record


def run_config(
    base: ServiceConfig, path: str | None, path_config: dict[str, Any] | None, budget: float | None, source: str | None
) -> tuple[str, ServiceConfig]:
    """The configuration of one run: the base one with the command's path and budget, validated
    like the configuration file (ValueError naming the field)."""
    data = base.model_dump(mode="json")
    name = path or "default"
    if path_config is not None:
        if path is not None:
            raise ValueError("give path or path_config, not both")
        data["path"], name = path_config, "sent"
    elif name != "default":
        if name not in base.paths:
            known = ", ".join(["default", *base.paths]) or "default"
            raise ValueError(f"path {name!r}: no such path in the configuration (known: {known})")
        data["path"] = data["paths"][name]
    if source is not None:
        data["budget"]["source"] = source
    if budget is not None:
        data["budget"]["initial"] = budget
    try:
        return name, ServiceConfig.model_validate(data)
    except ValidationError as exc:
        raise ValueError(format_validation_error(exc)) from None


async def prepare_run(
    req: RunRequest,
    base: ServiceConfig,
    motions: dict[str, Motion],
    q: np.ndarray,
    reservoir: ReservoirBudget,
    out_base: Path | None,
    number: int,
    notifier: Notifier,
) -> DaemonRun:
    """Everything run number ``number`` needs, checked before it moves (ValueError: refused,
    nothing moved). ``q``: where the robot stands; ``reservoir``: the daemon's battery reading."""
    a = req.args
    name, cfg = run_config(base, a.path, a.path_config, a.budget, a.budget_source)
    if name in motions and name != "sent":
        motion = motions[name]
    else:
        try:
            motion = await asyncio.to_thread(build_motion, cfg)
        except MotionError as exc:
            raise ValueError(f"path: {exc}") from None
    gap = float(np.max(np.abs(q - motion.q_start)))
    if not gap <= cfg.control.start_tolerance_rad:
        raise ValueError(
            f"the robot is {gap:.3f} rad from the start of path {name!r} "
            f"(control.start_tolerance_rad = {cfg.control.start_tolerance_rad}): goto-start first"
        )
    budget: BudgetSource
    if cfg.budget.source == "reservoir":
        budget = reservoir
        if not math.isfinite(budget.remaining(time.monotonic())):
            raise ValueError(
                f'budget.source = "reservoir": no fresh reading on '
                f"{cfg.telemetry.key_prefix}/{cfg.budget.reservoir_key}"
            )
    else:
        budget = budget_source(cfg.budget)
    core = service_core(cfg, motion, budget, recorded=out_base is not None)
    units = core.planner_units_now(time.monotonic())
    try:
        await asyncio.to_thread(core.restart, units)
    except MotionError as exc:
        raise ValueError(f"budget: {exc}") from None
    verdict = await asyncio.to_thread(core.check_start, units)
    if verdict is not None and verdict.problem:
        raise ValueError(f"guard: budget {budget.initial:g}: {verdict.problem}")
    stop = asyncio.Event()
    run = DaemonRun(
        run_id=f"r{number}",
        path=name,
        client=req.client,
        cfg=cfg,
        motion=motion,
        core=core,
        loop=ControlLoop(cfg, core, notifier, stop, publish_status=False),
        stop=stop,
        request=req.model_dump(mode="json", by_alias=True),
    )
    if out_base is not None:
        await asyncio.to_thread(_open_record, run, out_base, number)
    return run


def _open_record(run: DaemonRun, out_base: Path, number: int) -> None:
    """The run's record: its directory (retention), run.json, trace.f64 and the trace.csv thread."""
    cfg = run.cfg
    meta = {
        "config": cfg.model_dump(mode="json"),
        "argv": list(sys.argv),
        "path": run.path,
        "client": run.client,
        "command": run.request,
        "versions": versions(),
        "daemon_run": number - 1,  # the runs started before this one
    }
    try:
        record = RunRecord.open(meta, base=out_base, keep_runs=cfg.loops.keep_runs)
    except RecordError as exc:
        raise ValueError(str(exc)) from None
    tick = run.core.tick
    try:
        trace = record.stream_trace(tick.schema.columns, max_rows(cfg), lambda: tick.rows, cfg.loops.trace_flush_s)
    except RecordError as exc:
        record.close()
        raise ValueError(str(exc)) from None
    tick.use_trace(trace)
    run.core.record = record
    run.run_id = record.run_id


def run_summary(run: DaemonRun, completed: bool, reason: str, drives: dict[str, Any]) -> dict[str, Any]:
    """The run's ``summary.json`` figures (:class:`~controller.service.summary.DaemonRunSummary`);
    the trace file's outcome is added by :func:`write_record` once it closed."""
    core = run.core
    summary = core.summary(completed, reason, run.loop.clocked, time.monotonic())
    record = core.record
    summary.update(
        {
            "kind": "daemon",
            "run_id": run.run_id,
            "path": run.path,
            "client": run.client,
            "run_dir": None if record is None else str(record.path),
            "trace_complete": None,
            "trace_error": None,
            **drives,
        }
    )
    return complete(summary)


def write_record(run: DaemonRun, summary: dict[str, Any], completed: bool, reason: str, rows: np.ndarray) -> None:
    """The trace file closed, ``summary.json`` and ``run.mcap`` written (a worker thread: the cycle
    keeps ticking meanwhile, or the drives' consumer heartbeat would fire)."""
    record = run.record
    if record is None:
        return
    record.close_trace(completed, reason)
    summary["trace_complete"] = record.trace_complete
    summary["trace_error"] = record.trace_error
    mcap = service_run_mcap(
        run.cfg,
        run.motion,
        run.core.tick.schema.columns,
        rows,
        completed=completed,
        reason=reason,
        t_path_end=run.core.path_end_t,
        started_at_ns=int(run.started_utc * 1e9),
        extra={"daemon_run_id": run.run_id, "path": run.path, "client": run.client},
    )
    record.finish(complete(summary), mcap if rows.size else None)
