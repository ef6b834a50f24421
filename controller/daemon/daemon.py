"""The controller daemon (``ebplan serve``): its lifecycle. Opens the drive set once, keeps the bus.

Start-up reuses the service's structure (one :class:`contextlib.AsyncExitStack`: telemetry and its
command queryables → the drive set → drives configured → **disabled**), and ends in ``idle``: the
daemon never moves at boot. Drives that a previous instance left in FAULT because its heartbeat
stopped (EMCY 0x8130: it crashed or was killed) are reset on the way, since that fault is this
host's own absence; any other fault found at boot leaves the daemon in ``fault`` until ``reset``.

From then on one task, the *cycle*, runs at the control period on the run core's loop clock for as
long as the daemon lives: with the drives disabled it only feeds the systemd watchdog; with them
enabled it commands them on every period — holding position in ``ready``, a jog or a goto-start,
or a ramp to zero (:mod:`.cycle`: the run core's command law and the setpoint guard) — and a
``run`` hands the axes to the run core's control loop until the path ends (:mod:`.runs`: one run
core and one run record per run).

Commands arrive as Zenoh queries (:mod:`.commands`); state changes follow :mod:`.states` and are
published on ``<prefix>/status``, to systemd (``STATUS=``) and to the log.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Callable, Coroutine
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from controller.config import ServiceConfig, deep_merge
from controller.daemon.commands import Commands
from controller.daemon.cycle import COMMANDED, After, Mode, Moves, Outcome
from controller.daemon.errors import DaemonError
from controller.daemon.lease import Leases
from controller.daemon.runs import DaemonRun, run_summary, write_record
from controller.daemon.states import MOTION, PREPARING_A_RUN, Command, State, can_go
from controller.logs import set_context as set_log_context
from controller.sdnotify import Notifier
from controller.service.budget import ReservoirBudget
from controller.service.clock import LoopClock
from controller.service.motion import Motion, MotionError, build_motion
from controller.service.protocols import DriveSet, DriveSetFactory, Feedback, TelemetrySink
from controller.streams import JointsSample, StatusSample

logger = logging.getLogger("ebplan.daemon")

F64 = npt.NDArray[np.float64]
EMCY_HOST_HEARTBEAT = 0x8130  #: the drive's consumer heartbeat timed out: the host went silent


class Daemon:
    """The long-lived controller: see the module's documentation.

    Args:
        cfg: the validated configuration.
        factory: the drive-set factory of ``cfg`` (the CLI's: embedded simulation or EPOS2).
        out_base: base directory of the run records (None: runs are not recorded).
        security: the Zenoh login and access-control fragment (:mod:`.security`).
        reload: re-reads the configuration file (the ``reload`` command, SIGHUP).
    """

    def __init__(
        self,
        cfg: ServiceConfig,
        factory: DriveSetFactory,
        out_base: Path | None,
        security: dict[str, Any],
        reload: Callable[[], ServiceConfig] | None = None,
        environ: dict[str, str] | None = None,
    ) -> None:
        self.cfg = cfg
        self.factory = factory
        self.out_base = out_base
        self.security = security
        self.reload_config = reload
        self.notifier = Notifier(environ)
        self.dt = cfg.lifted.dt_s
        self.n = len(cfg.drives.axes)
        self.state = State.STARTING
        self.previous: State | None = None
        self.message = ""
        self.seq = 0
        self.since = time.monotonic()
        self._t0 = time.monotonic()
        self.leases = Leases(cfg.commands.lease_s, cfg.commands.lease_max_s)
        self.motions: dict[str, Motion] = {}
        self.telemetry: TelemetrySink | None = None
        self.axes: DriveSet | None = None
        self._drive_stack: contextlib.AsyncExitStack | None = None
        self.enabled = False
        self.moves = Moves(cfg, self.n)  #: hold, jog, goto-start, ramp (the cycle's own motion)
        self.clock = LoopClock(self.dt, keep_lateness=False)  #: the cycle's
        self.ramp_done = asyncio.Event()
        self.active: DaemonRun | None = None
        self.last_run: dict[str, Any] | None = None
        self.runs = 0
        self.faults: list[str] = []
        self.busy = ""  #: a command or reaction in progress that others must not interleave with
        self.cancel_prep = ""  #: a stop came while a run was being prepared: it does not start
        self.reaction: asyncio.Task[Any] | None = None  #: the fault reaction in progress
        self._tasks: set[asyncio.Task[Any]] = set()
        self._shutdown = asyncio.Event()
        self.shutdown_reason = ""
        self.internal_error = False
        self._ticks = 0
        self._last_status = 0.0
        self.reservoir = ReservoirBudget(cfg.budget)
        self.commands = Commands(self)

    @property
    def mode(self) -> Mode:
        return self.moves.mode

    @property
    def q(self) -> F64:
        """Latest measured joints [rad]."""
        return self.moves.q

    # ------------------------------------------------------------------ the state machine
    def set_state(self, state: State, message: str = "") -> None:
        """Moves to ``state``: published on ``<prefix>/status`` (every transition), ``STATUS=``, the log."""
        if self.state is State.SHUTTING_DOWN and state is not State.SHUTTING_DOWN:
            logger.info("(shutting down) %s%s", state, f": {message}" if message else "")
            return
        if state is not self.state and not can_go(self.state, state):
            raise RuntimeError(f"state machine: no transition {self.state} → {state} ({message})")
        if state is self.state and message == self.message:
            return
        if state is not self.state:
            self.previous, self.state = self.state, state
            self.seq += 1
            self.since = time.monotonic()
            set_log_context(state=str(state))  # EBPLAN_STATE of every record (controller/logs.py)
        self.message = message
        run_id = self.active.run_id if self.active is not None else ""
        logger.info(
            "%s%s",
            state,
            f": {message}" if message else "",
            extra={"STATE": str(state), "RUN_ID": run_id, "SEQ": self.seq},
        )
        self.notifier.status(f"{state}{': ' + message if message else ''}")
        self._publish_status()

    def _publish_status(self) -> None:
        tel = self.telemetry
        if tel is None:
            return
        now = time.monotonic()
        self._last_status = now
        lease = self.leases.held(now)
        run = self.active
        tel.offer(
            StatusSample(
                now - self._t0,
                str(self.state),
                list(self.faults),
                self.clock.overruns,
                tel.dropped,
                self._ticks if run is None else run.core.tick.rows,
                self.message,
                None if self.previous is None else str(self.previous),
                self.seq,
                None if run is None else run.run_id,
                None if lease is None else lease.holder,
                now,
            )
        )

    def spawn(self, coro: Coroutine[Any, Any, Any]) -> asyncio.Task[Any]:
        """A task of the daemon's (an exception in it is a bug: logged, then a shutdown)."""
        task: asyncio.Task[Any] = asyncio.ensure_future(coro)
        self._tasks.add(task)
        task.add_done_callback(self._task_done)
        return task

    def _task_done(self, task: asyncio.Task[Any]) -> None:
        self._tasks.discard(task)
        if not task.cancelled() and task.exception() is not None:
            exc = task.exception()
            logger.error("internal error in a daemon task: %r", exc, exc_info=exc)
            self.request_shutdown(f"internal error: {type(exc).__name__}: {exc}", internal=True)

    # ------------------------------------------------------------------ lifecycle
    def request_shutdown(self, reason: str, internal: bool = False) -> None:
        """SIGTERM/SIGINT, the ``shutdown`` command, or a bug: wind down (ramp, disable), exit."""
        if not self._shutdown.is_set():
            self.shutdown_reason = reason
            self.internal_error = self.internal_error or internal
            self._shutdown.set()

    async def serve(self) -> None:
        """Start-up (raises DaemonError: exit 2 or 3, nothing moved), then commands until shutdown."""
        self.commands.loop = asyncio.get_running_loop()
        async with contextlib.AsyncExitStack() as stack:
            stack.callback(self.notifier.close)
            await self.build_motions(self.cfg)
            self._start_telemetry(stack)
            self.set_state(State.STARTING, "opening the drives")
            self._drive_stack = contextlib.AsyncExitStack()
            stack.push_async_callback(self.close_drives)
            await self.open_drives()
            cycle = self.spawn(self._cycle())
            watch = self.spawn(self._watch())
            self.notifier.ready(f"{self.state}: {self.message}")
            await self._shutdown.wait()
            try:
                await self._wind_down()
            finally:
                for task in (cycle, watch):
                    task.cancel()
                for task in list(self._tasks):
                    task.cancel()
                await asyncio.gather(*self._tasks, cycle, watch, return_exceptions=True)
                self.notifier.stopping()

    async def build_motions(self, cfg: ServiceConfig) -> None:
        """The planner tables of ``[path]`` and every ``[paths.NAME]`` (in a thread; the config
        is refused, exit 2, if one cannot be planned)."""
        motions: dict[str, Motion] = {}
        for name, path in [("default", cfg.path), *cfg.paths.items()]:
            try:
                one = cfg if name == "default" else cfg.model_copy(update={"path": path})
                motions[name] = await asyncio.to_thread(build_motion, one)
            except MotionError as exc:
                where = "path" if name == "default" else f"paths.{name}"
                raise DaemonError(f"{where}: {exc}", 2) from None
        self.motions = motions

    def configure(self, cfg: ServiceConfig) -> None:
        """A reloaded configuration: the moves' gains, limits and guard, the lease times."""
        self.cfg = cfg
        self.moves.configure(cfg)
        self.leases.default_ttl_s, self.leases.max_ttl_s = cfg.commands.lease_s, cfg.commands.lease_max_s

    def _start_telemetry(self, stack: contextlib.AsyncExitStack) -> None:
        from controller.ros2.node import ros2_node
        from controller.telemetry import Telemetry, TelemetryError, ZenohSettings, history_samples

        tcfg = self.cfg.telemetry
        extra = deep_merge(dict(tcfg.zenoh), self.security)
        settings = ZenohSettings(mode=tcfg.mode, listen=tuple(tcfg.listen), connect=tuple(tcfg.connect), extra=extra)
        telemetry = Telemetry(
            settings,
            tcfg.key_prefix,
            self.cfg.model_dump_json(),
            capacity=tcfg.capacity,
            history=history_samples(tcfg.history_s, self.cfg.lifted.dt_s, tcfg.decimation),
            ros2=ros2_node(self.cfg),
        )
        stack.callback(telemetry.stop)
        try:
            telemetry.start(announce=False)
            # one queryable per command, each on its exact key (a wildcard query gets nothing:
            # Telemetry.serve); what a peer may query is then what the access control allows
            for command in Command:
                telemetry.serve(f"{tcfg.key_prefix}/cmd/{command}", self.commands.on_query)
            telemetry.serve(f"{tcfg.key_prefix}/state", self.commands.on_query)
            telemetry.subscribe_json(f"{tcfg.key_prefix}/{self.cfg.budget.reservoir_key}", self.reservoir.on_reservoir)
            telemetry.announce()  # <prefix>/alive once every command is served
        except TelemetryError as exc:
            raise DaemonError(str(exc), 3) from None
        self.telemetry = telemetry

    async def open_drives(self) -> None:
        """Bus, drives configured, faults a crashed predecessor left cleared, drives disabled → idle."""
        from drivers.errors import DriveError

        assert self._drive_stack is not None
        try:
            axes = await self._drive_stack.enter_async_context(self.factory.open(self.cfg, self.motions["default"]))
            self.axes = axes
            self.notifier.status(f"{State.STARTING}: configuring the drives")
            await axes.start()
            found = [(d.axis, d.fault_code) for d in axes.boot_faults]  # the drive set reads them
            ours = [a for a, code in found if code == EMCY_HOST_HEARTBEAT]
            if found and len(ours) == len(found):
                await axes.fault_reset()
                logger.warning(
                    "cleared the host-heartbeat fault (EMCY 0x8130) a previous instance left on axes %s",
                    [a + 1 for a in ours],
                )
                found = []
            await axes.disable()  # SWITCH ON DISABLED, the consumer heartbeat disarmed: idle may not tick
            axes.watch()  # what start-up itself caused (the boot-ups, the reset's EMCY 0x0000) is not news
        except DriveError as exc:
            raise DaemonError(f"drives: {exc}", 3) from None
        self.enabled = False
        if found:
            axes_text = ", ".join(
                f"axis {a + 1} (node {self.cfg.drives.axes[a].node_id}): error 0x{c:04X}" for a, c in found
            )
            self.faults = [axes_text]
            self.set_state(State.FAULT, f"drives in FAULT at start-up: {axes_text}; reset to clear")
        else:
            self.set_state(State.IDLE, "drives configured, disabled")

    async def close_drives(self) -> None:
        if self._drive_stack is not None:
            stack, self._drive_stack = self._drive_stack, None
            self.axes = None
            await stack.aclose()

    async def reopen_drives(self) -> None:
        """The bus closed and opened again (a reset that could not reach the drives)."""
        await self.close_drives()
        self._drive_stack = contextlib.AsyncExitStack()
        await self.open_drives()

    async def _wind_down(self) -> None:
        """Shutdown: stop a run, ramp to zero, disable (the bus is closed by the exit stack)."""
        from drivers.errors import DriveError

        if self.state is not State.SHUTTING_DOWN:
            self.set_state(State.SHUTTING_DOWN, self.shutdown_reason)
        run = self.active
        if run is not None:
            run.stop_kind = "shutdown"
            run.loop.stop_reason = f"shutdown: {self.shutdown_reason}"
            run.stop.set()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._wait_mode_not(Mode.RUN), 10.0)
        if self.mode in (Mode.HOLD, Mode.JOG, Mode.GOTO):
            self.start_ramp(After.NOTHING)
        if self.mode is Mode.RAMP:
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self.ramp_done.wait(), self.cfg.loops.ramp_down_s + 2.0)
        self.moves.mode = Mode.NONE
        if self.enabled and self.axes is not None:
            try:
                await self.axes.disable()
            except (DriveError, RuntimeError) as exc:
                logger.warning("disable at shutdown: %s", exc)
            self.enabled = False

    async def _wait_mode_not(self, mode: Mode) -> None:
        while self.mode is mode:  # noqa: ASYNC110 - the cycle changes the mode; polled once a period
            await asyncio.sleep(self.dt)

    # ------------------------------------------------------------------ the cycle
    async def _cycle(self) -> None:
        """The control period for the daemon's lifetime (see the module's documentation)."""
        clock = self.clock
        clock.restart()
        while True:
            if self.mode is Mode.RUN:
                await self._drive_run()
                clock.restart()
                continue
            now = await clock.wait(asyncio.sleep)
            if self.notifier.watchdog_due(now):
                self.notifier.watchdog()
            if self.mode in COMMANDED:
                assert self.axes is not None
                fb, outcome = self.moves.period(now, self.axes)
                if fb is not None:
                    self._fed()
                if outcome is not None:
                    self._on_outcome(outcome)
            clock.advance()

    def _fed(self) -> None:
        """A period's feedback arrived: counted, and every ``telemetry.decimation``-th published."""
        self._ticks += 1
        tel = self.telemetry
        if tel is not None and self._ticks % self.cfg.telemetry.decimation == 0:
            m = self.moves
            fb_t = time.monotonic() - self._t0
            tel.offer(JointsSample.of(fb_t, m.q, m.qd, m.current, m.cmd, m.sp.q, m.sp.qd))

    def _on_outcome(self, outcome: Outcome) -> None:
        kind = outcome.kind
        if kind == "guard":
            self.fault(f"{outcome.text} ({self.state})")
        elif kind == "drive":
            self.fault(outcome.text)
        elif kind in ("arrived", "jog-stopped"):
            self.set_state(State.READY, outcome.text)
        elif kind == "ramped":
            self.ramp_done.set()
            if outcome.after is After.READY:
                self.set_state(State.READY, "stopped, holding")
            elif outcome.after is After.DISABLE:
                self.spawn(self.disable_sequence(quick=False))

    def hold_here(self, q: F64 | None = None) -> None:
        self.moves.hold_here(q)

    def start_ramp(self, after: After, source: F64 | None = None) -> None:
        self.ramp_done.clear()
        self.moves.start_ramp(after, source)

    def feedback(self, fb: Feedback) -> None:
        """Feedback outside the cycle (the enable's first SYNCs)."""
        self.moves.feedback(fb)
        self._fed()

    # ------------------------------------------------------------------ faults
    def fault(self, reason: str) -> None:
        """Any fault: state ``fault`` at once; the drives are quick-stopped and disabled in a task."""
        self.moves.mode = Mode.NONE
        self.moves.trapezoid = None
        self.faults = [reason]
        if self.state is State.SHUTTING_DOWN:
            logger.error("%s (while shutting down)", reason)
        else:
            self.set_state(State.FAULT, reason)
        self.busy = "the fault reaction (quick stop, disable)"
        self.reaction = self.spawn(self._fault_reaction())

    async def _fault_reaction(self) -> None:
        from drivers.errors import DriveError

        try:
            if self.axes is not None and self.enabled:
                self.axes.quick_stop()
                try:
                    await self.axes.disable()
                except (DriveError, RuntimeError) as exc:
                    logger.warning("disable after the fault: %s", exc)
                self.enabled = False
        finally:
            self.busy = ""

    async def disable_sequence(self, quick: bool) -> None:
        from drivers.errors import DriveError

        assert self.axes is not None
        self.moves.mode = Mode.NONE
        self.set_state(State.DISABLING, "quick stop to standstill, disabling" if quick else "disabling")
        self.busy = "disabling"
        try:
            if quick:
                self.axes.quick_stop()
            await self.axes.disable()
            self.enabled = False
        except DriveError as exc:
            self.busy = ""
            self.fault(f"disable: {exc}")
            return
        self.busy = ""
        self.set_state(State.IDLE, "drives disabled")

    def stop_motion(self, kind: str, why: str) -> None:
        """stop / quick / disable / lease: end the motion in progress (a run's loop, jog, goto)."""
        run = self.active
        if self.mode is Mode.RUN and run is not None:
            run.stop_kind = kind
            run.loop.stop_reason = why
            run.stop.set()
            if kind == "quick":
                assert self.axes is not None
                self.axes.quick_stop()
            self.set_state(State.STOPPING, why)
            return
        if self.mode in COMMANDED:
            if kind == "quick":
                self.moves.mode = Mode.NONE
                self.set_state(State.STOPPING, why)
                self.spawn(self.disable_sequence(quick=True))
                return
            self.start_ramp(After.DISABLE if kind == "disable" else After.READY)
            self.set_state(State.STOPPING, why)

    # ------------------------------------------------------------------ runs
    def start_run(self, run: DaemonRun) -> None:
        """The prepared run takes the axes on the cycle's next period."""
        self.runs += 1
        self.active = run
        set_log_context(run_id=run.run_id)
        self.moves.mode = Mode.RUN
        self.set_state(State.RUNNING, f"path {run.path}, budget {run.budget.initial:g} ({run.budget.kind})")

    async def _drive_run(self) -> None:
        """The run core's control loop on the active run; then ramp and hold, or fault."""
        run = self.active
        assert run is not None
        assert self.axes is not None
        tick, moves = run.core.tick, self.moves
        np.copyto(tick.q, moves.q)
        np.copyto(tick.qd, moves.qd)
        run.budget.start_from(moves.meter_total)
        try:
            completed, reason = await run.loop.run(self.axes, self.telemetry)
        finally:
            np.copyto(moves.q, tick.q)
            np.copyto(moves.cmd, tick.cmd)
        kind = run.stop_kind
        ended = str(self.state)
        if completed:
            self.hold_here(np.array(run.motion.planner.out.q))
            self.finish_run(run, True, reason)
            self.set_state(State.READY, f"path {run.path} completed (run {run.run_id}), holding at its end")
        elif kind in ("stop", "lease", "disable", "shutdown"):
            self.start_ramp({"disable": After.DISABLE, "shutdown": After.NOTHING}.get(kind, After.READY), tick.cmd)
            self.finish_run(run, False, reason)
        elif kind == "quick":
            self.moves.mode = Mode.NONE
            self.finish_run(run, False, reason)
            self.spawn(self.disable_sequence(quick=True))
        else:
            self.finish_run(run, False, reason)
            self.fault(reason)
        logger.info("run %s ended in %s: %s", run.run_id, ended, reason, extra={"RUN_ID": run.run_id})

    def finish_run(self, run: DaemonRun, completed: bool, reason: str) -> None:
        """The run's summary (in memory for ``status`` at once; its files written by a worker
        thread: the cycle keeps ticking meanwhile, or the drives' consumer heartbeat would fire)."""
        self.active = None
        summary = run_summary(run, completed, reason, self.factory.summary())
        self.last_run = summary
        rows = np.array(run.core.rows)  # a copy: the mapped trace is closed with the record
        self.spawn(asyncio.to_thread(write_record, run, summary, completed, reason, rows))

    # ------------------------------------------------------------------ the lease watch
    async def _watch(self) -> None:
        """Every 50 ms: what the drives did (an EMCY, a lost heartbeat, a reboot, another master:
        the drive set's idle watch) faults the daemon outside a run (a run's loop meets them in its
        ticks); an expired lease stops the motion it left; a status sample every second."""
        while True:
            await asyncio.sleep(0.05)
            self._watch_drives()
            now = time.monotonic()
            gone = self.leases.expire(now)
            if gone is not None:
                why = f"the lease of {gone.holder!r} expired (not renewed for {gone.ttl_s:g} s)"
                logger.warning("%s", why)
                if self.state in MOTION:
                    self.stop_motion("lease", f"{why}: stopping")
            if now - self._last_status >= 1.0:
                self._publish_status()

    def _watch_drives(self) -> None:
        axes = self.axes
        if axes is None:
            return
        faults = axes.watch().faults
        # during a CiA 402 sequence of the driver's own (enable, disable, reset, the fault reaction)
        # what the drives report is that sequence's doing; a run's loop meets a fault in its ticks
        sequence = self.busy and self.busy != PREPARING_A_RUN
        if not faults or sequence or self.mode is Mode.RUN:
            return
        text = "; ".join(e.text for e in faults)
        if can_go(self.state, State.FAULT):  # enabled (holding, moving): stop the axes
            self.fault(text)
        elif self.state is State.IDLE:  # disabled: nothing to stop; said, and enable checks the drives
            logger.warning("idle: the drives report %s", text)
            self.faults = [text]
            self.set_state(State.IDLE, f"the drives report: {text}")

    def reload_signal(self) -> None:
        """SIGHUP: reload when idle (otherwise logged and ignored)."""
        if self.state is not State.IDLE or self.busy:
            logger.warning("SIGHUP: reload needs the daemon idle (it is %s)", self.state)
            return
        self.spawn(self.commands.reload_logged())
