"""The fixed-rate control loop of a run on the drives: the clock, the watchdog, why a run ends.

The loop ticks on a :class:`~controller.service.clock.LoopClock` (absolute deadlines ``t0 + k·Δt``;
a late tick is counted as an overrun and the schedule skips ahead instead of bursting). Each tick
it runs the run core's :class:`~controller.service.tick.ControlTick`, sends the command to the
drives (never blocks), settles the tick with their answer (meter, guard, trace row), offers
telemetry to its bounded buffer and sends ``WATCHDOG=1`` when due — from this loop, so a stalled
loop trips the systemd watchdog and, through the drives' consumer heartbeat, stops the axes.
"""

from __future__ import annotations

import asyncio

from controller.config import ServiceConfig
from controller.planner import StepStatus
from controller.sdnotify import Notifier
from controller.service.clock import LoopClock
from controller.service.core import Clocked, RunCore
from controller.service.protocols import DriveSet, Feedback, TelemetrySink
from controller.service.tick import GUARD_TRIPPED
from controller.streams import JointsSample, PlannerSample, StatusSample


class ControlLoop:
    """Runs the core's path to its end (plus ``loops.hold_at_end_s`` at rest) or until a stop."""

    def __init__(
        self,
        cfg: ServiceConfig,
        core: RunCore,
        notifier: Notifier,
        stop: asyncio.Event,
        publish_status: bool = True,
    ) -> None:
        self.cfg = cfg
        self.core = core
        self.tick = core.tick
        self.notifier = notifier
        self.stop = stop
        self.dt = cfg.lifted.dt_s
        self.clock = LoopClock(self.dt)
        self.stop_reason = "stop requested (signal)"  #: the reason run() returns when ``stop`` is set
        self.publish_status_every_s = publish_status  #: a status sample every second (the daemon sends its own)

    @property
    def clocked(self) -> Clocked:
        """The clock's figures for the run's summary."""
        return Clocked(self.clock.overruns, self.clock.late_s)

    async def run(self, axes: DriveSet, telemetry: TelemetrySink | None) -> tuple[bool, str]:
        """Returns ``(completed, reason)``; drive faults end the run, they do not raise."""
        from drivers.errors import DriveError

        core, tick, clock = self.core, self.tick, self.clock
        decimation = self.cfg.telemetry.decimation
        status_every = max(1, round(1.0 / self.dt))  # a status sample every second
        clock.restart()
        deadline_end = clock.t0 + self.cfg.loops.max_duration_s
        while True:
            now = await clock.wait(asyncio.sleep)
            if self.stop.is_set():
                return False, self.stop_reason
            if now > deadline_end:
                return False, f"loops.max_duration_s = {self.cfg.loops.max_duration_s} exceeded"
            k, t = clock.k, clock.t
            status = tick.plan_and_command(now)
            core.step_s.append(tick.last_step_s)
            if status == GUARD_TRIPPED:
                return False, self._guard_stop(t)
            if status < 0:
                return False, f"planner error {StepStatus(status).name}: the axes were stopped"
            try:
                fb = axes.tick(tick.cmd)
            except DriveError as exc:
                return False, f"drive fault: {exc}"
            if tick.settle(t, status, fb) == GUARD_TRIPPED:  # the measured joints, the tracking error
                return False, self._guard_stop(t)
            if telemetry is not None and k % decimation == 0:
                self._offer(telemetry, t, status, fb)
            if telemetry is not None and self.publish_status_every_s and k % status_every == 0:
                self.publish_status(
                    telemetry, "finished" if core.path_end_t is not None else "running", tick.status_message()
                )
            if self.notifier.watchdog_due(now):
                self.notifier.watchdog()
            if status in (StepStatus.FINISHED, StepStatus.STOPPED):
                if core.path_end_t is None:
                    core.path_ended(t, now)
                    self.notifier.status("path finished" if status == StepStatus.FINISHED else "stopped short")
                elif t - core.path_end_t >= self.cfg.loops.hold_at_end_s:
                    if status == StepStatus.STOPPED:
                        return False, (
                            f"stopped at rest at s = {tick.planner.out.s:.4f}: the budget ran out "
                            '(planner.short_budget = "stop")'
                        )
                    return True, "path completed"
            clock.advance()

    def _guard_stop(self, t: float) -> str:
        guard = self.tick.guard
        message = guard.message() if guard is not None else "tripped"
        return f"guard: {message} at t = {t:.2f} s; the axes were stopped"

    def _offer(self, telemetry: TelemetrySink, t: float, status: int, fb: Feedback) -> None:
        tick = self.tick
        out = tick.planner.out
        raw = out.raw
        telemetry.offer(
            PlannerSample(
                t,
                raw.s,
                raw.sd,
                raw.sdd,
                raw.v,
                raw.pred.e,
                tick.last_budget,
                raw.pred.J,
                tick.last_step_s * 1e6,
                raw.pred.m,
                status,
            )
        )
        telemetry.offer(JointsSample.of(t, fb.q_rad, fb.qd_rad_s, fb.current_a, tick.cmd, out.q, out.qd))

    def publish_status(self, telemetry: TelemetrySink | None, state: str, message: str) -> None:
        """A status sample (state name, overruns, drops, ticks, message)."""
        if telemetry is None:
            return
        rows = self.tick.rows
        telemetry.offer(StatusSample(rows * self.dt, state, [], self.clock.overruns, telemetry.dropped, rows, message))
