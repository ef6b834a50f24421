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
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from controller.config import ServiceConfig
from controller.logs import set_context as set_log_context
from controller.sdnotify import Notifier
from controller.service.budget import ReservoirBudget, budget_source
from controller.service.core import max_rows, service_core
from controller.service.guard import StartVerdict
from controller.service.loop import ControlLoop
from controller.service.motion import Motion, MotionError, build_motion
from controller.service.protocols import DriveSet, DriveSetFactory, TelemetrySink
from controller.service.record import RecordError, RunRecord, service_run_mcap
from controller.service.results import ExitCode, RunResult
from controller.service.summary import complete
from controller.trace import TraceSchema

logger = logging.getLogger("ebplan.service")


class ServiceError(RuntimeError):
    """The service cannot start or had to stop the robot (the message says why)."""


class ConfigRefusedError(ServiceError):
    """Refused before anything started (exit 2): the configuration cannot be planned, or the
    planner's prediction at its budget breaks the guard's bounds."""


class StartupError(ServiceError):
    """A start-up step failed (exit 3): output directory, telemetry, bus, drives, start position;
    nothing moved."""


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
        self.record: RunRecord | None = None  #: the run's directory and files (opened by run())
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
        self.columns = TraceSchema(joints=self.motion.joints).columns
        self.max_ticks = max_rows(cfg)
        self.core = service_core(cfg, self.motion, self.budget, recorded=out_dir is not None or out_base is not None)
        self.tick = self.core.tick
        self.loop = ControlLoop(cfg, self.core, self.notifier, self._stop_requested)
        # the planner's plan at the configured budget was made with the motion (build_motion); a
        # battery's budget is known once its first reading comes (_await_reservoir checks it then)
        if not isinstance(self.budget, ReservoirBudget):
            verdict = self.core.check_start(self.core.planner_units_now(time.monotonic()))
            if verdict is not None and verdict.problem:
                unit = self.budget.unit(self.core.planner_unit)
                raise ConfigRefusedError(f"guard: budget.initial = {cfg.budget.initial:g} ({unit}): {verdict.problem}")

    @property
    def start_verdict(self) -> StartVerdict | None:
        """The guard's start check of the run's budget (None: not checked yet, or off)."""
        return self.core.verdict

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
        """``summary.json`` and ``run.mcap`` (:meth:`RunRecord.finish`), then the run lock released."""
        record = self.record
        if record is None:
            return
        if result is None:
            record.close()
            return
        mcap = service_run_mcap(
            self.cfg,
            self.motion,
            result.columns,
            result.trace,
            completed=result.completed,
            reason=result.reason,
            t_path_end=self.core.path_end_t,
            started_at_ns=self.started_at_ns,
            config_file=self.config_file,
            overrides=self.overrides,
        )
        record.finish(result.summary, mcap if result.ticks else None)
        self.output_error = record.error

    def _open_outputs(self, stack: contextlib.AsyncExitStack) -> None:
        """The run directory (locked), ``trace.f64`` reserved and mapped, the ``trace.csv`` thread."""
        if self.out_dir is None and self.out_base is None:
            return
        meta = {"config": self.cfg.model_dump(mode="json"), "argv": list(sys.argv)}
        self.notifier.status("opening the run directory")
        try:
            if self.out_base is not None:
                self.record = RunRecord.open(meta, base=self.out_base, keep_runs=self.cfg.loops.keep_runs)
            else:
                self.record = RunRecord.open(meta, path=self.out_dir)
        except RecordError as exc:
            raise StartupError(str(exc)) from None
        record = self.core.record = self.record
        self.out_dir = record.path
        set_log_context(run_id=record.run_id)
        logger.info("run directory %s", record.path)
        try:
            flush_s = self.cfg.loops.trace_flush_s
            trace = record.stream_trace(self.columns, self.max_ticks, lambda: self.tick.rows, flush_s)
        except RecordError as exc:
            raise StartupError(str(exc)) from None
        self.tick.use_trace(trace)
        stack.callback(lambda: record.close_trace(self._completed_so_far, self._reason_so_far))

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
        # the plan at the first reading and the guard's start check of it, in a thread: the axes keep
        # ticking at 0 (the host heartbeat) while the planner plans
        budget = self.core.planner_units_now(time.monotonic())
        check = asyncio.ensure_future(asyncio.to_thread(self._plan_and_check, budget))
        while not check.done():
            axes.tick(self.tick.cmd)
            await asyncio.wait({check}, timeout=self.dt)
        problem = check.result()
        if problem:
            raise StartupError(
                f"guard: the first reading of {self.cfg.telemetry.key_prefix}/{b.reservoir_key} "
                f"({source.remaining(time.monotonic()):g} {b.reservoir_unit}): {problem}"
            )

    def _plan_and_check(self, budget: float) -> str:
        """The planner's plan at ``budget`` (planner units) and the guard's start check of it; the
        problem, or ""."""
        try:
            self.core.restart(budget)
        except MotionError as exc:
            return str(exc)
        verdict = self.core.check_start(budget)
        return "" if verdict is None else verdict.problem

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
        """The run's result and its ``summary.json`` figures (:class:`~.summary.ServiceRunSummary`)."""
        tick, record = self.tick, self.record
        rows = np.array(self.core.rows)
        summary = self.core.summary(completed, reason, self.loop.clocked, time.monotonic())
        summary.update(
            {
                "kind": "run",
                "exit_code": int(code),
                "exit": code.name.lower(),
                "ended_in": phase,  #: starting (nothing moved) or running
                "axes_disabled": self.axes_disabled,
                "run_dir": None if self.out_dir is None else str(self.out_dir),
                "trace_complete": None if record is None else record.trace_complete,
                "trace_error": None if record is None else record.trace_error,
            }
        )
        summary.update(self.drives.summary())
        overruns = self.loop.clock.overruns
        return RunResult(completed, reason, tick.rows, overruns, self.columns, rows, complete(summary), exit_code=code)


def run_service(cfg: ServiceConfig, drives: DriveSetFactory, out_dir: Path | None = None) -> RunResult:
    """Runs the service to the end of the path (or a stop); writes outputs into ``out_dir``."""
    return asyncio.run(ControllerService(cfg, drives, out_dir=out_dir).run())
