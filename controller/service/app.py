"""The controller service (``ebplan run``): the composition root of one run.

Construction builds everything that can fail without side effects — robot model, joint path,
planner tables (:mod:`.motion`), the budget source (:mod:`.budget`), the control tick and its
guard (:mod:`.tick`, :mod:`.guard`) — and runs the guard's start check (the planner's own
prediction at the budget must keep the joint limits), so a bad configuration fails before
anything starts (:class:`ConfigRefusedError`, exit 2). :meth:`ControllerService.run` then
starts, inside one :class:`contextlib.AsyncExitStack` that tears down whatever it started in
reverse order: the run directory and its trace files → telemetry → the drive set (a
:class:`~.protocols.DriveSetFactory`: the EPOS2 drives, or the embedded simulation plugged in
from ``sim/``) → drives configured and enabled → the robot checked at the path start →
``READY=1`` → the loop (:mod:`.loop`) → ramp to zero, disable, close. A failure at any start-up
step ends the run with the step named and nothing moved (exit 3); SIGTERM/SIGINT at any point:
ramp the axes to zero (if they were enabled), disable, close the bus, exit 0. The exit codes are
:class:`~.results.ExitCode`.

With an output directory the loop records into a shared file mapping (``trace.f64``, its space
reserved up front: a SIGKILL loses no tick, a full disk is an error at start) and a
:class:`controller.trace.TraceFile` thread appends the rows to ``trace.csv`` every
``loops.trace_flush_s`` (the loop never waits on the disk).

A negative planner status, a guard trip, a drive fault or a stale budget source stops the axes
(ramp or quick stop, then disable) and ends the run as failed (exit 1).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from controller.config import ServiceConfig
from controller.logs import set_context as set_log_context
from controller.sdnotify import Notifier
from controller.service.budget import ReservoirBudget, budget_source
from controller.service.guard import StartVerdict, start_check
from controller.service.loop import ControlLoop
from controller.service.motion import Motion, MotionError, build_motion
from controller.service.protocols import DriveSet, DriveSetFactory, TelemetrySink
from controller.service.results import ExitCode, RunResult, timing_summary
from controller.service.tick import ControlTick
from controller.trace import RunDir, RunDirError, TraceFile, TraceSchema, claim_dir, open_run_dir, raw_trace

logger = logging.getLogger("ebplan.service")


class ServiceError(RuntimeError):
    """The service cannot start or had to stop the robot (the message says why)."""


class ConfigRefusedError(ServiceError):
    """Refused before anything started (exit 2): the configuration cannot be planned, or the
    planner's prediction at its budget breaks the guard's bounds."""


class StartupError(ServiceError):
    """A start-up step failed (exit 3): output directory, telemetry, bus, drives, start position;
    nothing moved."""


def _oserror_text(exc: OSError) -> str:
    return exc.strerror if exc.strerror and exc.filename is None and str(exc).startswith("[Errno") else str(exc)


class _StopError(Exception):
    """A stop was requested during start-up (the steps check between them)."""


class ControllerService:
    """Builds everything from a :class:`ServiceConfig` and runs the path once on ``drives``.

    Outputs (``trace.csv`` appended while the run goes, ``progress.json``, ``summary.json`` at
    the end, ``run.json``): ``out_base`` makes a new run directory inside it at start
    (:func:`controller.trace.open_run_dir`, ``latest`` link, retention ``loops.keep_runs``);
    ``out_dir`` uses that exact directory (refused if it holds another run's data). Either is
    created by :meth:`run`, as its first start-up step.

    Raises:
        ConfigRefusedError: the configuration cannot be planned, or the guard's start check
            refuses the budget.
    """

    def __init__(
        self,
        cfg: ServiceConfig,
        drives: DriveSetFactory,
        environ: dict[str, str] | None = None,
        out_dir: Path | None = None,
        out_base: Path | None = None,
        config_file: str | None = None,
        overrides: Sequence[str] = (),
    ) -> None:
        if out_dir is not None and out_base is not None:
            raise ValueError("give out_dir or out_base, not both")
        self.cfg = cfg
        self.config_file = config_file  #: recorded in run.mcap, with its text
        self.overrides = tuple(overrides)
        self.started_at_ns = time.time_ns()
        self.drives = drives
        self.out_dir = out_dir  #: the run directory (set by run() when opened in out_base)
        self.out_base = out_base
        self.run_dir: RunDir | None = None
        self.notifier = Notifier(environ)
        self.dt = cfg.lifted.dt_s
        self._stop_requested = asyncio.Event()
        self.axes_disabled = False  #: the shutdown ramp and disable completed
        self.phase = "built"  #: built → starting → running (the loop ticks) → stopping → ended
        self.output_error = ""  #: why an output could not be written (the run itself went on)
        try:
            self.motion: Motion = build_motion(cfg)
        except MotionError as exc:
            raise ConfigRefusedError(str(exc)) from None
        self.planner = self.motion.planner
        self.budget = budget_source(cfg.budget)
        schema = TraceSchema(joints=self.motion.joints)
        self.columns = schema.columns
        self.max_ticks = int(cfg.loops.max_duration_s / self.dt) + 10
        self.trace_file: TraceFile | None = None
        # with an output directory the run's file mapping replaces this at start (use_trace)
        rows = 1 if (out_dir is not None or out_base is not None) else self.max_ticks
        self.tick = ControlTick(cfg, self.planner, self.budget, np.full((rows, len(self.columns)), np.nan))
        self.loop = ControlLoop(cfg, self.tick, self.notifier, self._stop_requested)
        self.start_verdict: StartVerdict | None = None
        if not isinstance(self.budget, ReservoirBudget):
            problem = self._start_check(self.budget.initial_planner_units)
            if problem:
                raise ConfigRefusedError(
                    f"guard: budget.initial = {cfg.budget.initial:g} ({self._budget_unit()}): {problem}"
                )

    def _budget_unit(self) -> str:
        return {
            "currents": "A·rad",
            "model": "planner units × budget.measured_per_model",
            "reservoir": self.cfg.budget.reservoir_unit,
        }[self.cfg.budget.source]

    def _start_check(self, planner_units: float) -> str:
        """The guard's start check at a budget in planner units; the problem, or ""."""
        guard = self.tick.guard
        if guard is None or not self.cfg.guard.start_check:
            return ""
        budget = planner_units
        if self.tick.correction is not None:
            budget = self.tick.correction.planner_budget(budget)
        self.start_verdict = start_check(self.planner, budget, guard.limits, self.motion.joint_path)
        if self.start_verdict.ok:  # the check is pure: the run is restarted at the budget it accepted
            self.planner.restart(budget)
        return self.start_verdict.problem

    @property
    def phase(self) -> str:
        """Where the run is: built → starting → running → stopping → ended; every log record
        carries it (``EBPLAN_STATE`` in the journal, :mod:`controller.logs`)."""
        return self._phase

    @phase.setter
    def phase(self, value: str) -> None:
        self._phase = value
        set_log_context(state=value)

    # -- lifecycle ---------------------------------------------------------------------------
    def request_stop(self) -> None:
        """SIGTERM/SIGINT: ramp down, disable, exit 0."""
        self._stop_requested.set()

    @property
    def stop_requested(self) -> bool:
        return self._stop_requested.is_set()

    async def run(self) -> RunResult:
        """Starts everything, runs the path, stops and tears down; never leaves a thread behind.

        Every failure, expected or not, ends in a :class:`RunResult` whose ``exit_code`` says
        which kind (an unexpected exception is logged with its traceback: exit 4).
        """
        from drivers.errors import DriveError

        reason = "stopped"
        completed = False
        internal = False
        telemetry: TelemetrySink | None = None
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGTERM, signal.SIGINT):
            with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
                loop.add_signal_handler(sig, self.request_stop)
        ran = False
        set_log_context(run_id=None)  # until the run directory names it
        self.phase = "starting"
        try:
            async with contextlib.AsyncExitStack() as stack:
                try:
                    self._open_outputs(stack)
                    stack.callback(self.notifier.close)
                    telemetry = self._start_telemetry(stack)
                    if self.stop_requested:
                        raise _StopError
                    self.notifier.status("opening the drives")
                    axes = await stack.enter_async_context(self.drives.open(self.cfg, self.motion))
                    stack.push_async_callback(self._shutdown, axes)
                    completed, reason = await self._run_path(axes, telemetry)
                except _StopError:
                    reason = "stop requested (signal) during start-up"
                except DriveError as exc:
                    reason = f"drive fault: {exc}" if self.phase == "running" else f"drives: {exc}"
                    logger.error("%s", reason)
                except ServiceError as exc:
                    reason = str(exc)
                    logger.error("%s", reason)
                except Exception as exc:  # a bug: teardown still runs (the stack unwinds)
                    internal = True
                    reason = f"internal error: {type(exc).__name__}: {exc}"
                    logger.exception("internal error during %s", self.phase)
                finally:  # before the stack unwinds: the ramp, disable and close come next
                    ran = self.phase == "running"
                    if ran:
                        self.phase = "stopping"
                    self._completed_so_far, self._reason_so_far = completed, reason
                    self.notifier.stopping()
                    self.loop.publish_status(telemetry, "stopping", reason)
        finally:
            for sig in (signal.SIGTERM, signal.SIGINT):
                with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
                    loop.remove_signal_handler(sig)
            phase = "running" if ran else self.phase
            self.phase = "ended"
        if completed or reason.startswith("stop requested"):
            code = ExitCode.OK
        elif internal:
            code = ExitCode.INTERNAL
        elif phase == "starting":
            code = ExitCode.STARTUP
        else:
            code = ExitCode.FAILED
        try:
            result = self._result(completed, reason, code, phase)
        finally:
            self._write_outputs_and_release(locals().get("result"))
        logger.log(
            logging.INFO if code == ExitCode.OK else logging.ERROR,
            "run ended (exit %d): %s",
            int(code),
            reason,
            extra={"EBPLAN_EXIT_CODE": int(code), "EBPLAN_COMPLETED": int(completed)},
        )
        return result

    def _write_outputs_and_release(self, result: RunResult | None) -> None:
        """``summary.json`` (the reserved space given back first), then the run lock released."""
        run = self.run_dir
        if run is None:
            return
        try:
            run.release_reserve()
            if result is not None:
                try:
                    result.write_summary(run.path)
                except OSError as exc:
                    self.output_error = f"cannot write {run.path / 'summary.json'}: {exc.strerror or exc}"
                    logger.error("%s", self.output_error)
                self._write_run_mcap(result, run.path)
        finally:
            run.close()

    def _write_run_mcap(self, result: RunResult, out: Path) -> None:
        """``run.mcap`` beside ``trace.csv`` (:func:`controller.views.run_file.write_service_run_mcap`).
        A failure is logged: the CSV is the record."""
        from controller.views.channels import TaskView
        from controller.views.run_file import RUN_MCAP, write_service_run_mcap

        try:
            write_service_run_mcap(
                out,
                self.cfg,
                result.columns,
                result.trace,
                result.summary,
                completed=result.completed,
                reason=result.reason,
                robot_name=self.motion.robot.name,
                task=TaskView.of(self.motion.robot, self.motion.joint_path),
                energy_unit=self.planner.kernel_block().energy_unit,
                budget_initial=self.budget.initial_planner_units,
                t_path_end=self.loop.stats.t_path_end,
                started_at_ns=self.started_at_ns,
                config_file=self.config_file,
                overrides=self.overrides,
            )
        except (OSError, ValueError) as exc:
            logger.error("%s: cannot write %s: %s", out, RUN_MCAP, exc)

    def _open_outputs(self, stack: contextlib.AsyncExitStack) -> None:
        """The run directory (locked), ``trace.f64`` reserved and mapped, the ``trace.csv`` thread."""
        if self.out_dir is None and self.out_base is None:
            return
        meta = {"config": self.cfg.model_dump(mode="json"), "argv": list(sys.argv)}
        self.notifier.status("opening the run directory")
        try:
            if self.out_base is not None:
                self.run_dir = open_run_dir(self.out_base, self.cfg.loops.keep_runs, meta)
            else:
                assert self.out_dir is not None
                self.run_dir = claim_dir(self.out_dir, meta)
        except RunDirError as exc:
            raise StartupError(f"output directory: {exc}") from None
        out = self.out_dir = self.run_dir.path
        set_log_context(run_id=self.run_dir.run_id or out.name)
        logger.info("run directory %s", out)
        try:
            trace = raw_trace(out, self.columns, self.max_ticks)
            self.run_dir.reserve()  # given back for summary.json at the end (a disk that filled mid-run)
            self.tick.use_trace(trace)
            self.trace_file = TraceFile(out, self.columns, trace, lambda: self.tick.rows, self.cfg.loops.trace_flush_s)
        except OSError as exc:
            raise StartupError(f"output directory {out}: cannot write the trace: {_oserror_text(exc)}") from None
        self.trace_file.start()
        trace_file = self.trace_file
        stack.callback(lambda: trace_file.close(self._completed_so_far, self._reason_so_far))

    _completed_so_far = False
    _reason_so_far = ""

    async def _run_path(self, axes: DriveSet, telemetry: TelemetrySink | None) -> tuple[bool, str]:
        cfg = self.cfg
        tick = self.tick
        self.notifier.status("configuring drives")
        await axes.start()
        if self.stop_requested:
            raise _StopError
        await axes.enable()
        if self.stop_requested:
            raise _StopError
        fb = axes.tick(tick.cmd)  # first feedback (answers the enable's last SYNC)
        await asyncio.sleep(self.dt)
        fb = axes.tick(tick.cmd)
        np.copyto(tick.q, fb.q_rad)
        gap = float(np.max(np.abs(tick.q - self.motion.q_start)))
        if gap > cfg.control.start_tolerance_rad:
            raise StartupError(
                f"the robot is {gap:.3f} rad from the path start {self.motion.q_start.tolist()} "
                f"(control.start_tolerance_rad = {cfg.control.start_tolerance_rad})"
            )
        if isinstance(self.budget, ReservoirBudget):
            await self._await_reservoir(axes, self.budget)
        if self.stop_requested:
            raise _StopError
        self.notifier.ready(f"running path, budget {self.budget.remaining(time.monotonic()):.4g}")
        self.loop.publish_status(telemetry, "running", "")
        self.phase = "running"
        logger.info("running the path (budget %.4g)", self.budget.remaining(time.monotonic()))
        return await self.loop.run(axes, telemetry)

    async def _await_reservoir(self, axes: DriveSet, source: ReservoirBudget) -> None:
        """A first battery reading, within ``reservoir_timeout_s`` (axes held at zero meanwhile:
        the ticks keep the host heartbeat alive); none → :class:`ServiceError`."""
        b = self.cfg.budget
        deadline = time.monotonic() + b.reservoir_timeout_s
        while not source.has_reading:
            if time.monotonic() > deadline:
                raise StartupError(
                    f'budget.source = "reservoir": no reading on '
                    f"{self.cfg.telemetry.key_prefix}/{b.reservoir_key} within "
                    f"budget.reservoir_timeout_s = {b.reservoir_timeout_s} s"
                )
            if self.stop_requested:
                raise _StopError
            axes.tick(self.tick.cmd)
            await asyncio.sleep(self.dt)
        # the guard's start check on the first reading, in a thread: the axes keep ticking at 0
        # (the host heartbeat) while the planner predicts
        budget = source.planner_budget(time.monotonic())
        check = asyncio.ensure_future(asyncio.to_thread(self._start_check, budget))
        while not check.done():
            axes.tick(self.tick.cmd)
            await asyncio.wait({check}, timeout=self.dt)
        problem = check.result()
        if problem:
            raise StartupError(
                f"guard: the first reading of {self.cfg.telemetry.key_prefix}/{b.reservoir_key} "
                f"({source.remaining(time.monotonic()):g} {b.reservoir_unit}): {problem}"
            )

    async def _shutdown(self, axes: DriveSet) -> None:
        """Ramp to zero over ``loops.ramp_down_s``, disable; never raises (the bus is closed by
        the drive set's context)."""
        from drivers.errors import DriveError

        cmd = self.tick.cmd
        steps = max(1, int(self.cfg.loops.ramp_down_s / self.dt))
        start = cmd.copy()
        try:
            if not axes.faulted_axes and not axes.stopping:
                for j in range(steps, -1, -1):
                    np.multiply(start, j / steps, out=cmd)
                    axes.tick(cmd)
                    if self.notifier.watchdog_due(time.monotonic()):
                        self.notifier.watchdog()
                    await asyncio.sleep(self.dt)
            await axes.disable()
            self.axes_disabled = True
        except (DriveError, RuntimeError) as exc:
            logger.warning("disable after stop: %s", exc)

    def _start_telemetry(self, stack: contextlib.AsyncExitStack) -> TelemetrySink | None:
        """The Zenoh session (its port bound), publishers and subscriptions; :class:`StartupError`
        naming the endpoints if Zenoh refuses (a port in use, an unreachable router)."""
        tcfg = self.cfg.telemetry
        if not tcfg.enabled:
            return None
        from controller.ros2.node import ros2_node
        from controller.telemetry import Telemetry, TelemetryError, ZenohSettings, history_samples

        self.notifier.status("starting telemetry")
        settings = ZenohSettings(
            mode=tcfg.mode, listen=tuple(tcfg.listen), connect=tuple(tcfg.connect), extra=tcfg.zenoh
        )
        telemetry = Telemetry(
            settings,
            tcfg.key_prefix,
            self.cfg.model_dump_json(),
            capacity=tcfg.capacity,
            history=history_samples(tcfg.history_s, self.dt, tcfg.decimation),
            ros2=ros2_node(self.cfg),
        )
        stack.callback(telemetry.stop)  # stop() also undoes a start() that failed halfway
        try:
            telemetry.start()
            if isinstance(self.budget, ReservoirBudget):
                telemetry.subscribe_json(f"{tcfg.key_prefix}/{self.cfg.budget.reservoir_key}", self.budget.on_reservoir)
        except TelemetryError as exc:
            raise StartupError(str(exc)) from None
        return telemetry

    def _result(self, completed: bool, reason: str, code: ExitCode = ExitCode.OK, phase: str = "running") -> RunResult:
        tick, stats = self.tick, self.loop.stats
        rows = np.array(tick.trace[: tick.rows])
        late = np.asarray(stats.late_s) if stats.late_s else np.zeros(1)
        steps = np.asarray(stats.step_s) if stats.step_s else np.zeros(1)
        budget0 = self.budget.initial_planner_units
        at_end = self.loop.budget_at_path_end
        err = float(np.max(rows[:, self.columns.index("tracking_error")])) if rows.size else math.nan
        model_used = float(np.sum(rows[:, self.columns.index("energy_tick")])) if rows.size else 0.0
        guard = tick.guard
        verdict = self.start_verdict
        trace_file = self.trace_file
        summary: dict[str, Any] = {
            "completed": completed,
            "reason": reason,
            "exit_code": int(code),
            "exit": code.name.lower(),
            "ended_in": phase,  #: starting (nothing moved) or running
            "duration_s": float(rows[-1, 0]) if rows.size else 0.0,
            "path_end_s": stats.t_path_end,
            "budget_source": self.budget.kind,
            "budget_initial": budget0,
            "budget_left": at_end,
            "budget_left_fraction": at_end / budget0 if budget0 else math.nan,
            "budget_left_after_stop": self.budget.remaining_planner_units(time.monotonic()),
            "measured_per_model": self.budget.measured_per_model,
            "reservoir_readings": getattr(self.budget, "readings", 0),
            "energy_used": budget0 - at_end,
            "model_energy_used": model_used,
            "meter_used": self.budget.consumed(),
            "v_final": float(self.planner.v),
            "predictions": int(np.ceil(tick.rows / self.cfg.planner.predict_every)),
            "max_tracking_error": err,
            "model_correction": None if tick.correction is None else tick.correction.summary(),
            "ticks": tick.rows,
            "axes_disabled": self.axes_disabled,
            "overruns": stats.overruns,
            "lateness_p50_ms": float(np.percentile(late, 50) * 1e3),
            "lateness_p99_ms": float(np.percentile(late, 99) * 1e3),
            "planner_step_p50_us": float(np.percentile(steps, 50) * 1e6),
            "planner_step_p99_us": float(np.percentile(steps, 99) * 1e6),
            "planner_fraction_of_period_p50": float(np.percentile(steps, 50) / self.dt),
            "guard": None
            if guard is None
            else {
                "tripped": guard.code.name if guard.code else None,
                "message": guard.message() or None,
                "start_check": None
                if verdict is None
                else {
                    "v": verdict.v,
                    "duration_s": verdict.duration_s,
                    "peak_joint_velocity_rad_s": verdict.peak_velocity.tolist(),
                    "peak_joint_acceleration_rad_s2": verdict.peak_acceleration.tolist(),
                    "peak_path_speed_step": verdict.peak_path_speed_step,
                    "joint_velocity_limit_rad_s": guard.limits.velocity.tolist(),
                },
            },
            "run_dir": None if self.out_dir is None else str(self.out_dir),
            "trace_complete": None if trace_file is None else trace_file.complete,
            "trace_error": None if trace_file is None or trace_file.complete else trace_file.message(),
        }
        summary.update(timing_summary(self.planner))
        summary.update(self.drives.summary())
        from controller.views.mcap_file import versions

        summary["versions"] = versions()  # the software that ran (run.mcap carries them too)
        summary["null_reasons"] = _null_reasons(summary, reached_end=stats.t_path_end is not None, ticks=tick.rows)
        return RunResult(completed, reason, tick.rows, stats.overruns, self.columns, rows, summary, exit_code=code)


def _null_reasons(summary: dict[str, Any], *, reached_end: bool, ticks: int) -> dict[str, str]:
    """Why each figure of ``summary`` that is not a finite number is ``null`` in summary.json."""
    reasons: dict[str, str] = {}
    for key, value in summary.items():
        if value is None or (isinstance(value, float) and not math.isfinite(value)):
            if key in ("path_end_s", "budget_left", "budget_left_fraction", "energy_used"):
                reasons[key] = "the path end was not reached"
            elif not ticks and key in ("max_tracking_error", "budget_left_after_stop"):
                reasons[key] = "no control tick ran"
            elif key in ("meter_used",):
                reasons[key] = "this budget source meters nothing"
            elif key in ("run_dir", "trace_complete", "trace_error", "model_correction", "guard"):
                continue  # null by design: not configured, or nothing to say
            else:
                reasons[key] = "not measured in this run"
    if not reached_end:
        reasons.setdefault("budget_left", "the path end was not reached")
    return reasons


def run_service(cfg: ServiceConfig, drives: DriveSetFactory, out_dir: Path | None = None) -> RunResult:
    """Runs the service to the end of the path (or a stop); writes outputs into ``out_dir``."""
    return asyncio.run(ControllerService(cfg, drives, out_dir=out_dir).run())
