"""The controller daemon (``ebplan serve``): opens the drive set once, keeps the bus, takes commands.

Start-up reuses the service's structure (one :class:`contextlib.AsyncExitStack`: telemetry and its
command queryables → the drive set → drives configured → **disabled**), and ends in ``idle``: the
daemon never moves at boot. Drives that a previous instance left in FAULT because its heartbeat
stopped (EMCY 0x8130: it crashed or was killed) are reset on the way, since that fault is this
host's own absence; any other fault found at boot leaves the daemon in ``fault`` until ``reset``.

From then on one task, the *cycle*, runs at the control period for as long as the daemon lives:
with the drives disabled it only feeds the systemd watchdog; with them enabled it runs the control
tick on every period — holding position in ``ready``, a jog or a goto-start (:mod:`.moves`), or a
ramp to zero — through the same guard as a path (:class:`~controller.service.guard.SetpointGuard`).
A ``run`` hands the axes to the service's own :class:`~controller.service.loop.ControlLoop` and
:class:`~controller.service.tick.ControlTick` until the path ends; each run writes its own run
directory (:func:`controller.trace.open_run_dir`: trace, summary, effective configuration,
versions; retention ``loops.keep_runs``).

Commands arrive as Zenoh queries on ``<prefix>/cmd/<name>`` (:mod:`.protocol`), in Zenoh's
threads; each becomes a task on the daemon's event loop and is answered when it has been carried
out or refused. State changes follow :mod:`.states` and are published on ``<prefix>/status``, to
systemd (``STATUS=``) and to the log.
"""

from __future__ import annotations

import asyncio
import contextlib
import importlib.metadata
import logging
import math
import platform
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from pydantic import ValidationError

from controller.config import ServiceConfig, commissioning_problem, deep_merge, format_validation_error
from controller.daemon.lease import LeaseError, Leases
from controller.daemon.moves import Jog, Setpoint, Trapezoid
from controller.daemon.protocol import STATE_SCHEMA, LeaseInfo, Reply, RequestError, StateReply, parse_request
from controller.daemon.states import MOTION, WITHOUT_LEASE, Command, State, allowed, can_go
from controller.logs import set_context as set_log_context
from controller.sdnotify import Notifier
from controller.service.budget import BudgetSource, ReservoirBudget, budget_source
from controller.service.guard import SetpointGuard, StartVerdict, start_check
from controller.service.loop import ControlLoop
from controller.service.motion import Motion, MotionError, build_motion, restart
from controller.service.protocols import DriveSet, DriveSetFactory, Feedback, TelemetrySink
from controller.service.results import dumps_strict, jsonable, timing_summary
from controller.service.tick import ControlTick, guard_limits
from controller.trace import RunDir, RunDirError, TraceFile, TraceSchema, open_run_dir, raw_trace, write_atomic

logger = logging.getLogger("ebplan.daemon")

F64 = npt.NDArray[np.float64]
EMCY_HOST_HEARTBEAT = 0x8130  #: the drive's consumer heartbeat timed out: the host went silent


class DaemonError(RuntimeError):
    """The daemon cannot start (the message says why; :attr:`exit_code` the kind)."""

    def __init__(self, message: str, exit_code: int) -> None:
        super().__init__(message)
        self.exit_code = exit_code


class Mode(Enum):
    """Who commands the axes on the cycle's next period."""

    NONE = "none"  #: nobody: disabled, or a CiA 402 sequence of the driver owns the bus
    HOLD = "hold"
    JOG = "jog"
    GOTO = "goto"
    RAMP = "ramp"  #: the command ramped to zero over loops.ramp_down_s
    RUN = "run"  #: the service's control loop runs a path


class After(Enum):
    """What follows a ramp to zero."""

    READY = "ready"
    DISABLE = "disable"
    NOTHING = "nothing"  #: shutting down: the wind-down disables


@dataclass
class ActiveRun:
    """A path in progress: its configuration, planner, budget, tick, loop and run record."""

    run_id: str
    path: str
    client: str
    cfg: ServiceConfig
    motion: Motion
    budget: BudgetSource
    tick: ControlTick
    loop: ControlLoop
    stop: asyncio.Event
    verdict: StartVerdict | None
    request: dict[str, Any]
    run_dir: RunDir | None = None
    trace_file: TraceFile | None = None
    started_utc: float = field(default_factory=time.time)
    stop_kind: str = ""  #: "", stop, quick, disable, lease, shutdown
    budget_changes: list[dict[str, float]] = field(default_factory=list)


def versions() -> dict[str, str]:
    """The versions a run record keeps (the package and what the service runs on)."""
    out = {"python": platform.python_version()}
    for dist in ("ebplan", "numpy", "scipy", "pin", "eclipse-zenoh", "python-can", "canopen", "pydantic"):
        try:
            out[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            out[dist] = "not installed"
    return out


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
        self._reload_fn = reload
        self.notifier = Notifier(environ)
        self.dt = cfg.lifted.dt_s
        self.n = len(cfg.drives.axes)
        n = self.n
        self.state = State.STARTING
        self.previous: State | None = None
        self.message = ""
        self.seq = 0
        self._since = time.monotonic()
        self._t0 = time.monotonic()
        self.leases = Leases(cfg.commands.lease_s, cfg.commands.lease_max_s)
        self.motions: dict[str, Motion] = {}
        self.telemetry: TelemetrySink | None = None
        self.axes: DriveSet | None = None
        self._drive_stack: contextlib.AsyncExitStack | None = None
        self.mode = Mode.NONE
        self.enabled = False
        self.q = np.full(n, math.nan)  #: latest measured joints [rad]
        self.qd = np.zeros(n)
        self.cmd = np.zeros(n)  #: the command of the last tick [rad/s]
        self.meter_total = 0.0  #: the drives' eq. 5.1 meter since the drive set opened [A·rad]
        self.sp = Setpoint.zeros(n)
        self._err = np.zeros(n)
        self.trapezoid: Trapezoid | None = None
        self._goto_t = 0.0
        self._goto_end_wait = 0.0
        self.jog: Jog | None = None
        self.jog_last = 0.0  #: monotonic time of the last jog command
        self.jog_stops: list[dict[str, float]] = []  #: every dead-man stop: when, and after how long
        self._ramp_from = np.zeros(n)
        self._ramp_j = 0
        self._ramp_steps = 1
        self._after = After.READY
        self._ramp_done = asyncio.Event()
        self.active: ActiveRun | None = None
        self.last_run: dict[str, Any] | None = None
        self.runs = 0
        self.faults: list[str] = []
        self._busy = ""  #: a command or reaction in progress that others must not interleave with
        self._cancel_prep = ""  #: a stop came while a run was being prepared: it does not start
        self._reaction: asyncio.Task[Any] | None = None  #: the fault reaction in progress
        self._tasks: set[asyncio.Task[Any]] = set()
        self._shutdown = asyncio.Event()
        self.shutdown_reason = ""
        self._loop: asyncio.AbstractEventLoop | None = None
        self._ticks = 0
        self.overruns = 0
        self._last_status = 0.0
        self.reservoir = ReservoirBudget(cfg.budget)
        self._configure(cfg)

    def _configure(self, cfg: ServiceConfig) -> None:
        """Gains, limits and the guard of the daemon's own moves, from ``cfg``."""
        n = self.n
        self.k = np.array(cfg.control.k_per_s)
        self.vmax = np.array(cfg.control.max_joint_velocity_rad_s)
        self.vmin = np.array(-cfg.control.max_joint_velocity_rad_s)
        self.limits = guard_limits(cfg, n)
        self.guard = SetpointGuard(self.limits) if cfg.guard.enabled else None
        c = cfg.commissioning
        self.jog = Jog(
            self.limits.position_min, self.limits.position_max, c.jog_acceleration_rad_s2, c.limit_margin_rad, self.dt
        )

    # ------------------------------------------------------------------ the state machine
    def _set(self, state: State, message: str = "") -> None:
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
            self._since = time.monotonic()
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
        from controller.telemetry import STATUS

        now = time.monotonic()
        self._last_status = now
        lease = self.leases.held(now)
        run = self.active
        tel.offer(
            STATUS,
            (
                now - self._t0,
                str(self.state),
                list(self.faults),
                self.overruns,
                tel.dropped,
                self._ticks if run is None else run.tick.rows,
                self.message,
                None if self.previous is None else str(self.previous),
                self.seq,
                None if run is None else run.run_id,
                None if lease is None else lease.holder,
                now,
            ),
        )

    def _spawn(self, coro: Any) -> asyncio.Task[Any]:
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
    internal_error = False

    def request_shutdown(self, reason: str, internal: bool = False) -> None:
        """SIGTERM/SIGINT, the ``shutdown`` command, or a bug: wind down (ramp, disable), exit."""
        if not self._shutdown.is_set():
            self.shutdown_reason = reason
            self.internal_error = self.internal_error or internal
            self._shutdown.set()

    async def serve(self) -> None:
        """Start-up (raises DaemonError: exit 2 or 3, nothing moved), then commands until shutdown."""
        self._loop = asyncio.get_running_loop()
        async with contextlib.AsyncExitStack() as stack:
            stack.callback(self.notifier.close)
            await self._build_motions(self.cfg)
            self._start_telemetry(stack)
            self._set(State.STARTING, "opening the drives")
            self._drive_stack = contextlib.AsyncExitStack()
            stack.push_async_callback(self._close_drives)
            await self._open_drives()
            cycle = self._spawn(self._cycle())
            watch = self._spawn(self._watch())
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

    async def _build_motions(self, cfg: ServiceConfig) -> None:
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
            telemetry.start()
            # one queryable per command, each on its exact key (a wildcard query gets nothing:
            # Telemetry.serve); what a peer may query is then what the access control allows
            for command in Command:
                telemetry.serve(f"{tcfg.key_prefix}/cmd/{command}", self._on_query)
            telemetry.serve(f"{tcfg.key_prefix}/state", self._on_query)
            telemetry.subscribe_json(f"{tcfg.key_prefix}/{self.cfg.budget.reservoir_key}", self.reservoir.on_reservoir)
        except TelemetryError as exc:
            raise DaemonError(str(exc), 3) from None
        self.telemetry = telemetry

    async def _open_drives(self) -> None:
        """Bus, drives configured, faults a crashed predecessor left cleared, drives disabled → idle."""
        from drivers.cia402 import State as Cia402
        from drivers.cia402 import state_from_statusword
        from drivers.errors import DriveError
        from drivers.od import ERROR_HISTORY_NEWEST, STATUSWORD

        assert self._drive_stack is not None
        motion = self.motions["default"]
        try:
            axes = await self._drive_stack.enter_async_context(self.factory.open(self.cfg, motion))
            self.axes = axes
            self.notifier.status(f"{State.STARTING}: configuring the drives")
            await axes.start()
            found: list[tuple[int, int]] = []
            for axis in range(self.n):
                state = state_from_statusword(await axes.read_object(axis, STATUSWORD))
                if state in (Cia402.FAULT, Cia402.FAULT_REACTION_ACTIVE):
                    found.append((axis, await axes.read_object(axis, ERROR_HISTORY_NEWEST)))
            ours = [a for a, code in found if code == EMCY_HOST_HEARTBEAT]
            if found and len(ours) == len(found):
                await axes.fault_reset()
                logger.warning(
                    "cleared the host-heartbeat fault (EMCY 0x8130) a previous instance left on axes %s",
                    [a + 1 for a in ours],
                )
                found = []
            await axes.disable()  # SWITCH ON DISABLED, the consumer heartbeat disarmed: idle may not tick
        except DriveError as exc:
            raise DaemonError(f"drives: {exc}", 3) from None
        self.enabled = False
        if found:
            axes_text = ", ".join(
                f"axis {a + 1} (node {self.cfg.drives.axes[a].node_id}): error 0x{c:04X}" for a, c in found
            )
            self.faults = [axes_text]
            self._set(State.FAULT, f"drives in FAULT at start-up: {axes_text}; reset to clear")
        else:
            self._set(State.IDLE, "drives configured, disabled")

    async def _close_drives(self) -> None:
        if self._drive_stack is not None:
            stack, self._drive_stack = self._drive_stack, None
            self.axes = None
            await stack.aclose()

    async def _wind_down(self) -> None:
        """Shutdown: stop a run, ramp to zero, disable (the bus is closed by the exit stack)."""
        from drivers.errors import DriveError

        if self.state is not State.SHUTTING_DOWN:
            self._set(State.SHUTTING_DOWN, self.shutdown_reason)
        run = self.active
        if run is not None:
            run.stop_kind = "shutdown"
            run.loop.stop_reason = f"shutdown: {self.shutdown_reason}"
            run.stop.set()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._wait_mode_not(Mode.RUN), 10.0)
        if self.mode in (Mode.HOLD, Mode.JOG, Mode.GOTO):
            self._start_ramp(After.NOTHING)
        if self.mode is Mode.RAMP:
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._ramp_done.wait(), self.cfg.loops.ramp_down_s + 2.0)
        self.mode = Mode.NONE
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
        loop = asyncio.get_running_loop()
        dt = self.dt
        t0, k = loop.time(), 0
        while True:
            if self.mode is Mode.RUN:
                await self._drive_run()
                t0, k = loop.time(), 0
                continue
            deadline = t0 + k * dt
            now = loop.time()
            if now < deadline:
                await asyncio.sleep(deadline - now)
                now = loop.time()
            if now - deadline > dt:  # missed whole periods: count them and skip ahead, no burst
                missed = int((now - deadline) / dt)
                self.overruns += missed
                k += missed
            mono = time.monotonic()
            if self.notifier.watchdog_due(mono):
                self.notifier.watchdog()
            if self.mode in (Mode.HOLD, Mode.JOG, Mode.GOTO, Mode.RAMP):
                self._motion_tick(mono)
            k += 1

    def _motion_tick(self, mono: float) -> None:
        """One period of hold, jog, goto-start or ramp: setpoint → command → guard → drives."""
        from drivers.errors import DriveError

        axes = self.axes
        assert axes is not None
        sp, cmd = self.sp, self.cmd
        stopping = False
        mode = self.mode
        if mode is Mode.RAMP:
            np.multiply(self._ramp_from, self._ramp_j / self._ramp_steps, out=cmd)
        else:
            if mode is Mode.GOTO:
                self._goto_step()
            elif mode is Mode.JOG:
                stopping = self._jog_step(mono)
            np.subtract(sp.q, self.q, out=self._err)
            np.multiply(self._err, self.k, out=cmd)
            np.add(cmd, sp.qd, out=cmd)
            np.minimum(cmd, self.vmax, out=cmd)
            np.maximum(cmd, self.vmin, out=cmd)
            guard = self.guard
            if guard is not None and (
                guard.check_setpoint(sp.q, sp.qd, sp.qdd, 0.0, 0.0, stopping)
                or guard.check_command(cmd, stopping)
                or guard.check_tracking(sp.q, self.q)
            ):
                cmd.fill(0.0)
                self._fault(f"guard: {guard.message()} ({self.state})")
                return
        try:
            fb = axes.tick(cmd)
        except DriveError as exc:
            self._fault(f"drive fault: {exc}")
            return
        self._feedback(fb)
        if mode is Mode.RAMP:
            self._ramp_j -= 1
            if self._ramp_j < 0:
                self._ramp_finished()

    def _feedback(self, fb: Feedback) -> None:
        self.meter_total = fb.energy_a_rad
        np.copyto(self.q, fb.q_rad)
        np.copyto(self.qd, fb.qd_rad_s)
        self._ticks += 1
        tel = self.telemetry
        if tel is not None and self._ticks % self.cfg.telemetry.decimation == 0:
            from controller.telemetry import JOINTS

            tel.offer(
                JOINTS,
                (
                    time.monotonic() - self._t0,
                    fb.q_rad.tolist(),
                    fb.qd_rad_s.tolist(),
                    fb.current_a.tolist(),
                    self.cmd.tolist(),
                ),
            )

    def _hold_here(self, q: F64 | None = None) -> None:
        """Hold at ``q`` (default: the measured position); the guard starts afresh. A joint held
        outside its position limits may stay there and move back toward them, never further out
        (guard and jog ``allow_from``): on enable before the zero offsets are known, say."""
        self.sp.hold(self.q if q is None else q)
        if self.guard is not None:
            self.guard.reset()
            self.guard.allow_from(self.sp.q)
        if self.jog is not None:
            self.jog.allow_from(self.sp.q)
        self.mode = Mode.HOLD

    def _goto_step(self) -> None:
        trap = self.trapezoid
        assert trap is not None
        self._goto_t += self.dt
        if not trap.sample(self._goto_t, self.sp):
            return
        gap = float(np.max(np.abs(trap.end - self.q)))
        self._goto_end_wait += self.dt
        if gap <= self.cfg.commissioning.goto_tolerance_rad or self._goto_end_wait > 2.0:
            self.mode = Mode.HOLD
            self.trapezoid = None
            self._set(State.READY, f"at the path start (within {gap:.4f} rad), holding")

    def _jog_step(self, mono: float) -> bool:
        """The jog's setpoint; the dead-man stop when the commands stopped coming (True: stopping)."""
        jog = self.jog
        assert jog is not None
        silent = mono - self.jog_last
        if silent > self.cfg.commissioning.jog_timeout_s:
            axis = jog.axis
            jog.halt(self.sp)
            self.mode = Mode.HOLD
            stop = {"mono": mono, "after_last_command_s": silent, "axis": axis + 1}
            self.jog_stops.append(stop)
            self._set(
                State.READY,
                f"jog of axis {axis + 1} stopped: no jog command for {silent:.3f} s "
                f"(commissioning.jog_timeout_s = {self.cfg.commissioning.jog_timeout_s:g})",
            )
            return True
        jog.step(self.sp)
        return False

    def _start_ramp(self, after: After, source: F64 | None = None) -> None:
        """Ramp the command from ``source`` (default: the last one) to zero over loops.ramp_down_s."""
        np.copyto(self._ramp_from, self.cmd if source is None else source)
        self._ramp_steps = max(1, int(self.cfg.loops.ramp_down_s / self.dt))
        self._ramp_j = self._ramp_steps
        self._after = after
        self._ramp_done.clear()
        self.trapezoid = None
        if self.jog is not None:
            self.jog.halt(self.sp)
        self.mode = Mode.RAMP

    def _ramp_finished(self) -> None:
        self._ramp_done.set()
        after = self._after
        if after is After.READY:
            self._hold_here()
            self._set(State.READY, "stopped, holding")
        elif after is After.DISABLE:
            self.mode = Mode.NONE
            self._spawn(self._disable_sequence(quick=False))
        else:
            self.mode = Mode.NONE

    # ------------------------------------------------------------------ faults
    def _fault(self, reason: str) -> None:
        """Any fault: state ``fault`` at once; the drives are quick-stopped and disabled in a task."""
        self.mode = Mode.NONE
        self.trapezoid = None
        self.faults = [reason]
        if self.state is State.SHUTTING_DOWN:
            logger.error("%s (while shutting down)", reason)
        else:
            self._set(State.FAULT, reason)
        self._busy = "the fault reaction (quick stop, disable)"
        self._reaction = self._spawn(self._fault_reaction())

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
            self._busy = ""

    async def _disable_sequence(self, quick: bool) -> None:
        from drivers.errors import DriveError

        assert self.axes is not None
        self.mode = Mode.NONE
        self._set(State.DISABLING, "quick stop to standstill, disabling" if quick else "disabling")
        self._busy = "disabling"
        try:
            if quick:
                self.axes.quick_stop()
            await self.axes.disable()
            self.enabled = False
        except DriveError as exc:
            self._busy = ""
            self._fault(f"disable: {exc}")
            return
        self._busy = ""
        self._set(State.IDLE, "drives disabled")

    # ------------------------------------------------------------------ runs
    async def _drive_run(self) -> None:
        """The service's control loop on the active run; then ramp and hold, or fault."""
        run = self.active
        assert run is not None
        assert self.axes is not None
        tick = run.tick
        np.copyto(tick.q, self.q)
        run.budget.start_from(self.meter_total)
        try:
            completed, reason = await run.loop.run(self.axes, self.telemetry)
        finally:
            np.copyto(self.q, tick.q)
            np.copyto(self.cmd, tick.cmd)
        kind = run.stop_kind
        ended = str(self.state)
        if completed:
            out = run.motion.planner.out
            self._hold_here(np.array(out.q))
            self._finish_run(run, True, reason)
            self._set(State.READY, f"path {run.path} completed (run {run.run_id}), holding at its end")
        elif kind in ("stop", "lease", "disable", "shutdown"):
            self._start_ramp({"disable": After.DISABLE, "shutdown": After.NOTHING}.get(kind, After.READY), tick.cmd)
            self._finish_run(run, False, reason)
        elif kind == "quick":
            self.mode = Mode.NONE
            self._finish_run(run, False, reason)
            self._spawn(self._disable_sequence(quick=True))
        else:
            self._finish_run(run, False, reason)
            self._fault(reason)
        logger.info("run %s ended in %s: %s", run.run_id, ended, reason, extra={"RUN_ID": run.run_id})

    def _finish_run(self, run: ActiveRun, completed: bool, reason: str) -> None:
        """The run's summary (in memory for ``status`` at once; its files written by a worker
        thread: the cycle keeps ticking meanwhile, or the drives' consumer heartbeat would fire)."""
        self.active = None
        summary = self._summary(run, completed, reason)
        self.last_run = summary
        rows = np.array(run.tick.trace[: run.tick.rows])  # a copy: the mapped trace is closed with the record
        self._spawn(asyncio.to_thread(self._write_record, run, summary, completed, reason, rows))

    def _write_record(
        self, run: ActiveRun, summary: dict[str, Any], completed: bool, reason: str, rows: np.ndarray
    ) -> None:
        if run.trace_file is not None:
            run.trace_file.close(completed, reason)
            summary["trace_complete"] = run.trace_file.complete
            summary["trace_error"] = None if run.trace_file.complete else run.trace_file.message()
        if run.run_dir is not None:
            try:
                run.run_dir.release_reserve()
                write_atomic(run.run_dir.path / "summary.json", dumps_strict(summary).encode("utf-8"))
            except OSError as exc:
                logger.error("run %s: cannot write summary.json: %s", run.run_id, exc)
            try:
                if rows.size:  # a run refused before its first tick has nothing to record
                    self._write_run_mcap(run, summary, completed, reason, rows)
            finally:
                run.run_dir.close()

    def _write_run_mcap(
        self, run: ActiveRun, summary: dict[str, Any], completed: bool, reason: str, rows: np.ndarray
    ) -> None:
        """``run.mcap`` beside ``trace.csv``, as ``ebplan run`` writes it (a failure is logged)."""
        from controller.views.channels import TaskView
        from controller.views.run_file import RUN_MCAP, write_service_run_mcap

        assert run.run_dir is not None
        try:
            write_service_run_mcap(
                run.run_dir.path,
                run.cfg,
                run.tick.schema.columns,
                rows,
                summary,
                completed=completed,
                reason=reason,
                robot_name=run.motion.robot.name,
                task=TaskView.of(run.motion.robot, run.motion.joint_path),
                energy_unit=run.motion.planner.kernel_block().energy_unit,
                budget_initial=run.budget.initial_planner_units,
                t_path_end=run.loop.stats.t_path_end,
                started_at_ns=int(run.started_utc * 1e9),
                extra={"daemon_run_id": run.run_id, "path": run.path, "client": run.client},
            )
        except (OSError, ValueError) as exc:
            logger.error("run %s: cannot write %s: %s", run.run_id, RUN_MCAP, exc)

    def _summary(self, run: ActiveRun, completed: bool, reason: str) -> dict[str, Any]:
        tick, stats = run.tick, run.loop.stats
        rows = np.array(tick.trace[: tick.rows])
        columns = tick.schema.columns
        late = np.asarray(stats.late_s) if stats.late_s else np.zeros(1)
        steps = np.asarray(stats.step_s) if stats.step_s else np.zeros(1)
        budget0 = run.budget.initial_planner_units
        at_end = run.loop.budget_at_path_end
        summary: dict[str, Any] = jsonable(
            {
                "run_id": run.run_id,
                "path": run.path,
                "client": run.client,
                "completed": completed,
                "reason": reason,
                "duration_s": float(rows[-1, 0]) if rows.size else 0.0,
                "path_end_s": stats.t_path_end,
                "budget_source": run.budget.kind,
                "budget_initial": run.budget.initial,
                "budget_initial_planner_units": budget0,
                "budget_left": at_end,
                "budget_left_fraction": at_end / budget0 if budget0 else math.nan,
                "budget_changes": run.budget_changes,
                "meter_used": run.budget.consumed(),
                "model_energy_used": float(np.sum(rows[:, columns.index("energy_tick")])) if rows.size else 0.0,
                "v_final": float(run.motion.planner.v),
                "max_tracking_error": float(np.max(rows[:, columns.index("tracking_error")]))
                if rows.size
                else math.nan,
                "ticks": tick.rows,
                "overruns": stats.overruns,
                "lateness_p50_ms": float(np.percentile(late, 50) * 1e3),
                "lateness_p99_ms": float(np.percentile(late, 99) * 1e3),
                "planner_step_p50_us": float(np.percentile(steps, 50) * 1e6),
                "guard": None
                if tick.guard is None
                else {
                    "tripped": tick.guard.code.name if tick.guard.code else None,
                    "message": tick.guard.message() or None,
                },
                "start_check": None
                if run.verdict is None
                else {"v": run.verdict.v, "duration_s": run.verdict.duration_s},
                "run_dir": None if run.run_dir is None else str(run.run_dir.path),
                "trace_complete": None,
                "trace_error": None,
                **timing_summary(run.motion.planner),
                **self.factory.summary(),
            }
        )
        return summary

    def _new_run_dir(self, run: ActiveRun) -> None:
        """The run's record: its directory (retention), run.json, trace.f64 and the trace.csv thread."""
        if self.out_base is None:
            return
        meta = {
            "config": run.cfg.model_dump(mode="json"),
            "argv": list(sys.argv),
            "path": run.path,
            "client": run.client,
            "command": run.request,
            "versions": versions(),
            "daemon_run": self.runs,
        }
        try:
            run.run_dir = open_run_dir(self.out_base, run.cfg.loops.keep_runs, meta)
        except RunDirError as exc:
            raise ValueError(f"run directory: {exc}") from None
        out = run.run_dir.path
        run.run_id = run.run_dir.run_id
        columns = run.tick.schema.columns
        max_ticks = int(run.cfg.loops.max_duration_s / self.dt) + 10
        try:
            trace = raw_trace(out, columns, max_ticks)
            run.run_dir.reserve()
            run.tick.use_trace(trace)
            tick = run.tick
            run.trace_file = TraceFile(out, columns, trace, lambda: tick.rows, run.cfg.loops.trace_flush_s)
        except OSError as exc:
            run.run_dir.close()
            raise ValueError(f"run directory {out}: cannot write the trace: {exc.strerror or exc}") from None
        run.trace_file.start()

    async def _prepare_run(self, req: Any) -> ActiveRun:
        """Everything a run needs, checked before it moves (ValueError: refused, nothing moved)."""
        a = req.args
        name, cfg = run_config(self.cfg, a.path, a.path_config, a.budget, a.budget_source)
        if name in self.motions and name != "sent":
            motion = self.motions[name]
        else:
            try:
                motion = await asyncio.to_thread(build_motion, cfg)
            except MotionError as exc:
                raise ValueError(f"path: {exc}") from None
        gap = float(np.max(np.abs(self.q - motion.q_start)))
        if not gap <= cfg.control.start_tolerance_rad:
            raise ValueError(
                f"the robot is {gap:.3f} rad from the start of path {name!r} "
                f"(control.start_tolerance_rad = {cfg.control.start_tolerance_rad}): goto-start first"
            )
        planner = motion.planner
        budget: BudgetSource
        if cfg.budget.source == "reservoir":
            budget = self.reservoir
            if not math.isfinite(budget.remaining(time.monotonic())):
                raise ValueError(
                    f'budget.source = "reservoir": no fresh reading on '
                    f"{cfg.telemetry.key_prefix}/{cfg.budget.reservoir_key}"
                )
        else:
            budget = budget_source(cfg.budget)
        tick = ControlTick(
            cfg,
            planner,
            budget,
            np.full((int(cfg.loops.max_duration_s / self.dt) + 10, len(TraceSchema(joints=self.n).columns)), np.nan)
            if self.out_base is None
            else np.full((1, len(TraceSchema(joints=self.n).columns)), np.nan),
        )
        units = budget.planner_budget(time.monotonic())
        if tick.correction is not None:
            units = tick.correction.planner_budget(units)
        try:
            # Once, at the run's budget, in a thread: the optimal timing's cold plan takes 0.1-0.5 s,
            # and the hold loop that keeps the drives' consumer heartbeat (0x1016) alive runs on this
            # event loop. The start check then reads that plan (it re-plans only at another budget).
            await asyncio.to_thread(restart, planner, cfg, units)
        except MotionError as exc:
            raise ValueError(f"budget: {exc}") from None
        verdict = None
        if tick.guard is not None and cfg.guard.start_check:
            verdict = await asyncio.to_thread(start_check, planner, units, tick.guard.limits, motion.joint_path)
            if verdict.problem:
                raise ValueError(f"guard: budget {budget.initial:g}: {verdict.problem}")
        stop = asyncio.Event()
        loop = ControlLoop(cfg, tick, self.notifier, stop, publish_status=False)
        run = ActiveRun(
            run_id=f"r{self.runs + 1}",
            path=name,
            client=req.client,
            cfg=cfg,
            motion=motion,
            budget=budget,
            tick=tick,
            loop=loop,
            stop=stop,
            verdict=verdict,
            request=req.model_dump(mode="json", by_alias=True),
        )
        await asyncio.to_thread(self._new_run_dir, run)
        return run

    def _stop_motion(self, kind: str, why: str) -> None:
        """stop / quick / disable / lease: end the motion in progress (a run's loop, jog, goto)."""
        run = self.active
        if self.mode is Mode.RUN and run is not None:
            run.stop_kind = kind
            run.loop.stop_reason = why
            run.stop.set()
            if kind == "quick":
                assert self.axes is not None
                self.axes.quick_stop()
            self._set(State.STOPPING, why)
            return
        if self.mode in (Mode.JOG, Mode.GOTO, Mode.HOLD, Mode.RAMP):
            if kind == "quick":
                self.mode = Mode.NONE
                self._set(State.STOPPING, why)
                self._spawn(self._disable_sequence(quick=True))
                return
            self._start_ramp(After.DISABLE if kind == "disable" else After.READY)
            self._set(State.STOPPING, why)

    # ------------------------------------------------------------------ the lease watch
    async def _watch(self) -> None:
        """Every 50 ms: an expired lease stops the motion it left; a status sample every second."""
        while True:
            await asyncio.sleep(0.05)
            now = time.monotonic()
            gone = self.leases.expire(now)
            if gone is not None:
                why = f"the lease of {gone.holder!r} expired (not renewed for {gone.ttl_s:g} s)"
                logger.warning("%s", why)
                if self.state in MOTION:
                    self._stop_motion("lease", f"{why}: stopping")
            if now - self._last_status >= 1.0:
                self._publish_status()

    # ------------------------------------------------------------------ commands
    def _on_query(self, key: str, payload: str, pending: Any) -> None:
        """A Zenoh thread: hand the query to the event loop (answered when carried out)."""
        loop = self._loop
        if loop is None or loop.is_closed():
            pending.drop()
            return
        name = key.rsplit("/", 1)[-1]
        loop.call_soon_threadsafe(lambda: self._spawn(self._answer(name, payload, pending)))

    async def _answer(self, name: str, payload: str, pending: Any) -> None:
        if name == "state":
            pending.reply(self.state_reply().model_dump_json(by_alias=True), STATE_SCHEMA)
            return
        reply = await self.handle(name, payload)
        pending.reply(reply.model_dump_json(by_alias=True), reply.schema_)

    def state_reply(self) -> StateReply:
        now = time.monotonic()
        lease = self.leases.held(now)
        run = self.active
        # The positions come with the drives' feedback, read each period while the axes are ticked
        # (enabled: holding, moving, running). During a run the run's tick holds the latest (self.q
        # is its start until the run ends); before the first enable there is none (NaN), and with
        # the drives disabled self.q is the last reading.
        q_now = self.q if run is None else run.tick.q
        if not np.all(np.isfinite(q_now)):
            q, q_note = None, "no position read since start-up: the drives report positions once enabled (enable)"
        elif self.mode is Mode.NONE:
            q, q_note = [float(x) for x in q_now], "the last position read: none is read while the drives are disabled"
        else:
            q, q_note = [float(x) for x in q_now], ""
        run_info = None
        if run is not None:
            out = run.motion.planner.out.raw
            run_info = {
                "run_id": run.run_id,
                "path": run.path,
                "s": float(out.s),
                "v": float(out.v),
                "budget": run.budget.initial,
                "ticks": run.tick.rows,
                "run_dir": None if run.run_dir is None else str(run.run_dir.path),
            }
        return StateReply(
            state=str(self.state),
            previous=None if self.previous is None else str(self.previous),
            message=self.message,
            seq=self.seq,
            since_s=now - self._since,
            lease=None if lease is None else LeaseInfo(holder=lease.holder, expires_in_s=lease.remaining(now)),
            q=q,
            q_note=q_note,
            run=run_info,
            last_run=self.last_run,
            faults=list(self.faults),
        )

    async def handle(self, name: str, payload: str) -> Reply:
        """One command: parsed, its lease checked, allowed in this state, carried out → the reply."""
        try:
            req = parse_request(name, payload)
        except RequestError as exc:
            return Reply(command=name, accepted=False, reason=f"bad request: {exc}", state=str(self.state))
        cmd = Command(req.command)
        now = time.monotonic()
        lease_info: LeaseInfo | None = None

        def refuse(reason: str) -> Reply:
            logger.info("refused %s from %r: %s", cmd, req.client, reason, extra={"STATE": str(self.state)})
            return Reply(
                id=req.id, command=str(cmd), accepted=False, reason=reason, state=str(self.state), lease=lease_info
            )

        if cmd is Command.LEASE:
            return self._lease_command(req, now)
        if cmd not in WITHOUT_LEASE:
            try:
                lease = self.leases.check(req.lease, now)
            except LeaseError as exc:
                return refuse(str(exc))
            lease_info = LeaseInfo(holder=lease.holder, expires_in_s=lease.remaining(now))
        if not allowed(cmd, self.state):
            return refuse(
                f"{cmd} is not accepted in state {self.state}" + (f" ({self.message})" if self.message else "")
            )
        reaction = self._reaction
        if cmd is Command.RESET and reaction is not None and not reaction.done():  # reset once it has ended
            with contextlib.suppress(TimeoutError, asyncio.CancelledError):
                await asyncio.wait_for(asyncio.shield(reaction), 15.0)
        if self._busy and cmd not in (Command.STOP, Command.QUICK_STOP, Command.SHUTDOWN):
            return refuse(f"busy: {self._busy}")
        try:
            reason, data = await self._carry_out(cmd, req)
        except ValueError as exc:
            return refuse(str(exc))
        logger.info(
            "accepted %s from %r%s", cmd, req.client, f": {reason}" if reason else "", extra={"STATE": str(self.state)}
        )
        return Reply(
            id=req.id,
            command=str(cmd),
            accepted=True,
            reason=reason,
            state=str(self.state),
            lease=lease_info,
            data=data,
        )

    def _lease_command(self, req: Any, now: float) -> Reply:
        action = req.args.action
        try:
            if action == "acquire":
                lease = self.leases.acquire(req.client, now, req.args.ttl_s)
            elif action == "renew":
                lease = self.leases.renew(req.lease, now, req.args.ttl_s)
            else:
                lease = self.leases.release(req.lease, now)
        except LeaseError as exc:
            return Reply(id=req.id, command="lease", accepted=False, reason=str(exc), state=str(self.state))
        info = LeaseInfo(
            holder=lease.holder,
            token=lease.token if action != "release" else None,
            expires_in_s=lease.remaining(now) if action != "release" else 0.0,
        )
        return Reply(
            id=req.id,
            command="lease",
            accepted=True,
            reason=f"lease {action}d" if action != "acquire" else "lease acquired",
            state=str(self.state),
            lease=info,
        )

    async def _carry_out(self, cmd: Command, req: Any) -> tuple[str, dict[str, Any]]:
        """Does ``cmd`` (allowed in this state); ValueError refuses it, naming why."""
        if cmd is Command.ENABLE:
            return await self._enable()
        if cmd is Command.DISABLE:
            if self.mode is Mode.HOLD:
                self._busy = "disabling"
                await self._disable_sequence(quick=False)
                return "drives disabled", {}
            self._stop_motion("disable", f"disable (from {req.client or 'a client'})")
            return "ramping to zero, then disabling", {}
        if cmd in (Command.STOP, Command.QUICK_STOP) and self._busy == "preparing a run":
            self._cancel_prep = f"{cmd} (from {req.client or 'a client'}) while the run was being prepared"
        if cmd is Command.STOP:
            if self.state in MOTION:
                self._stop_motion("stop", f"stop (from {req.client or 'a client'})")
                return "ramping to zero, then holding", {}
            return "already stopping" if self.state is State.STOPPING else "nothing moving", {}
        if cmd is Command.QUICK_STOP:
            self._stop_motion("quick", f"quick stop (from {req.client or 'a client'})")
            return "quick stop, then disabled", {}
        if cmd is Command.RUN:
            return await self._run(req)
        if cmd is Command.BUDGET:
            return self._budget(req.args.budget)
        if cmd is Command.GOTO_START:
            return self._goto(req.args.path)
        if cmd is Command.JOG:
            return self._jog(req.args.axis, req.args.velocity_rad_s)
        if cmd is Command.RESET:
            return await self._reset()
        if cmd is Command.RELOAD:
            return await self._reload()
        if cmd is Command.SHUTDOWN:
            self.request_shutdown(f"shutdown (from {req.client or 'a client'})")
            return "shutting down", {}
        raise ValueError(f"{cmd}: not a command the daemon carries out")

    async def _enable(self) -> tuple[str, dict[str, Any]]:
        from drivers.errors import DriveError

        assert self.axes is not None
        self._set(State.ENABLING, "enabling the drives")
        self._busy = "enabling"
        try:
            await self.axes.enable()
            self.enabled = True
            fb = self.axes.tick(np.zeros(self.n))
            np.copyto(self.cmd, 0.0)
            self._feedback(fb)
            await asyncio.sleep(self.dt)
            self._feedback(self.axes.tick(self.cmd))  # answers the first SYNC after the enable
        except DriveError as exc:
            self._busy = ""
            self._fault(f"enable: {exc}")
            raise ValueError(f"enable failed: {exc}") from None
        self._busy = ""
        self._hold_here()
        self._set(State.READY, "enabled, holding position")
        return "enabled", {"q": self.q.tolist()}

    async def _run(self, req: Any) -> tuple[str, dict[str, Any]]:
        problem = commissioning_problem(self.cfg)  # jog, goto-start, home: allowed; a path: not yet
        if problem is not None:
            raise ValueError(problem)
        self._busy = "preparing a run"
        try:
            run = await self._prepare_run(req)
        finally:
            self._busy = ""
        cancelled, self._cancel_prep = self._cancel_prep, ""
        if cancelled or self.state is not State.READY or self.mode is not Mode.HOLD:  # a stop or fault came
            why = f"not started: {cancelled or f'the daemon is {self.state} now'}"
            self._finish_run(run, False, why)
            raise ValueError(why)
        self.runs += 1
        self.active = run
        set_log_context(run_id=run.run_id)
        self.mode = Mode.RUN
        self._set(State.RUNNING, f"path {run.path}, budget {run.budget.initial:g} ({run.budget.kind})")
        return f"running path {run.path}", {
            "run_id": run.run_id,
            "run_dir": None if run.run_dir is None else str(run.run_dir.path),
            "budget": run.budget.initial,
            "start_check_duration_s": None if run.verdict is None else jsonable(run.verdict.duration_s),
        }

    def _budget(self, budget: float) -> tuple[str, dict[str, Any]]:
        run = self.active
        if run is None:
            raise ValueError("no run in progress")
        if run.budget.kind == "reservoir":
            raise ValueError('budget.source = "reservoir": the budget comes from the battery reading')
        used = run.budget.initial - run.budget.remaining(time.monotonic())
        if not budget > used:
            raise ValueError(f"budget {budget:g}: no more than the {used:.4g} used so far")
        old = run.budget.initial
        run.budget.set_initial(budget, run.cfg.budget.overspend_tolerance)
        run.budget_changes.append({"t": run.tick.rows * self.dt, "from": old, "to": budget, "used": used})
        self._set(State.RUNNING, f"path {run.path}, budget {budget:g} (was {old:g}, {used:.4g} used)")
        return f"budget {old:g} → {budget:g}", {"used": float(used)}

    def _goto(self, path: str | None) -> tuple[str, dict[str, Any]]:
        name = path or "default"
        motion = self.motions.get(name)
        if motion is None:
            raise ValueError(f"path {name!r}: no such path (known: {', '.join(self.motions)})")
        end = motion.q_start
        c = self.cfg.commissioning
        lo, hi = self.limits.position_min + c.limit_margin_rad, self.limits.position_max - c.limit_margin_rad
        if np.any(end < lo) or np.any(end > hi):
            raise ValueError(
                f"the start of path {name!r} {end.tolist()} lies outside the position limits less "
                f"commissioning.limit_margin_rad"
            )
        trap = Trapezoid(self.sp.q.copy(), end.copy(), c.goto_velocity_rad_s, c.goto_acceleration_rad_s2)
        self.trapezoid = trap
        self._goto_t = 0.0
        self._goto_end_wait = 0.0
        if self.guard is not None:
            self.guard.reset()
        self.mode = Mode.GOTO
        self._set(State.MOVING, f"to the start of path {name} ({trap.distance:.3f} rad, {trap.duration_s:.1f} s)")
        return f"moving to the start of path {name}", {"distance_rad": trap.distance, "duration_s": trap.duration_s}

    def _jog(self, axis: int, velocity: float) -> tuple[str, dict[str, Any]]:
        c = self.cfg.commissioning
        if axis > self.n:
            raise ValueError(f"axis {axis}: the robot has axes 1..{self.n}")
        if not abs(velocity) <= c.jog_velocity_max_rad_s:
            raise ValueError(
                f"jog at {velocity:g} rad/s: beyond commissioning.jog_velocity_max_rad_s = {c.jog_velocity_max_rad_s:g}"
            )
        jog = self.jog
        assert jog is not None
        self.jog_last = time.monotonic()
        first = self.mode is not Mode.JOG
        if first and self.guard is not None:
            self.guard.reset()
        jog.start(self.sp, self.q, axis - 1, velocity)
        self.mode = Mode.JOG
        if first:
            self._set(
                State.JOGGING,
                f"axis {axis} at {velocity:g} rad/s (dead-man: {c.jog_timeout_s:g} s without a jog command stops it)",
            )
        return "jogging", {"timeout_s": c.jog_timeout_s, "at_limit": jog.at_limit}

    async def _reset(self) -> tuple[str, dict[str, Any]]:
        from drivers.errors import DriveError

        self._set(State.RESETTING, "resetting the drives' faults")
        self._busy = "resetting"
        try:
            try:
                assert self.axes is not None
                await self.axes.fault_reset()
            except (DriveError, AssertionError) as exc:
                logger.warning("fault reset: %s; reopening the drives", exc)
                await self._close_drives()
                self._drive_stack = contextlib.AsyncExitStack()
                await self._open_drives()
                if self.state is State.FAULT:
                    raise ValueError(f"reset: {self.message}") from None
                self.faults = []
                return "drives reopened, disabled", {}
        except DaemonError as exc:
            self._set(State.FAULT, f"reset failed: {exc}")
            raise ValueError(f"reset failed: {exc}") from None
        finally:
            self._busy = ""
        self.faults = []
        self._set(State.IDLE, "faults reset, drives disabled")
        return "faults reset", {}

    async def _reload(self) -> tuple[str, dict[str, Any]]:
        if self._reload_fn is None:
            raise ValueError("reload: the daemon was not started from a configuration file")
        from controller.config import ConfigError

        self._set(State.RELOADING, "re-reading the configuration")
        try:
            try:
                new = await asyncio.to_thread(self._reload_fn)
            except ConfigError as exc:
                raise ValueError(f"reload refused, the old configuration kept: {exc}") from None
            fixed = [
                k
                for k in ("drives", "telemetry", "commands", "sim", "robot", "lifted")
                if getattr(new, k) != getattr(self.cfg, k)
            ]
            if fixed:
                raise ValueError(
                    f"reload refused: {', '.join(f'[{k}]' for k in fixed)} changed, which needs a "
                    "restart (systemctl restart ebplan); the old configuration kept"
                )
            from controller.daemon.security import SecurityError, command_security

            try:  # e.g. a budget source switched to "reservoir" that nobody may publish
                await asyncio.to_thread(command_security, new)
            except SecurityError as exc:
                raise ValueError(f"reload refused, the old configuration kept: {exc}") from None
            old = self.cfg
            self.cfg = new
            try:
                await self._build_motions(new)
            except DaemonError as exc:
                self.cfg = old
                await self._build_motions(old)
                raise ValueError(f"reload refused, the old configuration kept: {exc}") from None
            self._configure(new)
            self.leases.default_ttl_s, self.leases.max_ttl_s = new.commands.lease_s, new.commands.lease_max_s
        except ValueError:
            self._set(State.IDLE, "reload refused, the old configuration kept")
            raise
        self._set(State.IDLE, "configuration reloaded")
        return "configuration reloaded", {"paths": list(self.motions)}

    def reload_signal(self) -> None:
        """SIGHUP: reload when idle (otherwise logged and ignored)."""
        if self.state is not State.IDLE or self._busy:
            logger.warning("SIGHUP: reload needs the daemon idle (it is %s)", self.state)
            return
        self._spawn(self._reload_logged())

    async def _reload_logged(self) -> None:
        try:
            reason, _ = await self._reload()
            logger.info("SIGHUP: %s", reason)
        except ValueError as exc:
            logger.warning("SIGHUP: %s", exc)
