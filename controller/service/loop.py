"""The fixed-rate control loop: absolute deadlines, overruns, watchdog and the reasons a run ends.

The loop runs on absolute deadlines ``t0 + k·Δt`` (no drift; a late tick is counted as an
overrun and the schedule skips ahead instead of bursting). Each tick it calls the
:class:`~controller.service.tick.ControlTick`, sends the command to the drives (never blocks),
records the row, offers telemetry to its bounded buffer and sends ``WATCHDOG=1`` when due — from
this loop, so a stalled loop trips the systemd watchdog and, through the drives' consumer
heartbeat, stops the axes.
"""

from __future__ import annotations

import asyncio
import time
from dataclasses import dataclass, field

from controller.config import ServiceConfig
from controller.planner import StepStatus
from controller.sdnotify import Notifier
from controller.service.protocols import DriveSet, Feedback, TelemetrySink
from controller.service.tick import GUARD_TRIPPED, ControlTick
from controller.streams import JointsSample, PlannerSample, StatusSample


@dataclass
class LoopStats:
    """Timing of the ticks of a run."""

    overruns: int = 0  #: control periods missed entirely
    late_s: list[float] = field(default_factory=list)  #: lateness of each tick vs its deadline [s]
    step_s: list[float] = field(default_factory=list)  #: planner.step() wall time per tick [s]
    t_path_end: float | None = None  #: run time at which s reached 1 [s]


class ControlLoop:
    """Runs the path to its end (plus ``loops.hold_at_end_s`` at rest) or until a stop."""

    def __init__(
        self,
        cfg: ServiceConfig,
        tick: ControlTick,
        notifier: Notifier,
        stop: asyncio.Event,
        publish_status: bool = True,
    ) -> None:
        self.cfg = cfg
        self.tick = tick
        self.notifier = notifier
        self.stop = stop
        self.dt = cfg.lifted.dt_s
        self.stats = LoopStats()
        self.budget_at_path_end = float("nan")  #: planner-unit budget left when s reached 1
        self.stop_reason = "stop requested (signal)"  #: the reason run() returns when ``stop`` is set
        self.publish_status_every_s = publish_status  #: a status sample every second (the daemon sends its own)

    async def run(self, axes: DriveSet, telemetry: TelemetrySink | None) -> tuple[bool, str]:
        """Returns ``(completed, reason)``; drive faults end the run, they do not raise."""
        from drivers.errors import DriveError

        loop = asyncio.get_running_loop()
        dt, tick, stats = self.dt, self.tick, self.stats
        t0 = loop.time()
        k = 0
        decimation = self.cfg.telemetry.decimation
        status_every = max(1, round(1.0 / dt))  # a status sample every second
        deadline_end = t0 + self.cfg.loops.max_duration_s
        while True:
            deadline = t0 + k * dt
            now = loop.time()
            if now < deadline:
                await asyncio.sleep(deadline - now)
                now = loop.time()
            late = now - deadline
            if late > dt:  # missed whole periods: count them and skip ahead, no burst
                missed = int(late / dt)
                stats.overruns += missed
                k += missed
                deadline = t0 + k * dt
                late = now - deadline
            stats.late_s.append(late)
            if self.stop.is_set():
                return False, self.stop_reason
            if now > deadline_end:
                return False, f"loops.max_duration_s = {self.cfg.loops.max_duration_s} exceeded"
            mono = time.monotonic()
            status = tick.plan_and_command(mono)
            stats.step_s.append(tick.last_step_s)
            if status == GUARD_TRIPPED:
                message = tick.guard.message() if tick.guard is not None else "tripped"
                return False, f"guard: {message} at t = {k * dt:.2f} s; the axes were stopped"
            if status < 0:
                return False, f"planner error {StepStatus(status).name}: the axes were stopped"
            try:
                fb = axes.tick(tick.cmd)
            except DriveError as exc:
                return False, f"drive fault: {exc}"
            tick.on_feedback(fb)
            t = k * dt
            tick.record(t, status, fb)
            if telemetry is not None and k % decimation == 0:
                self._offer(telemetry, t, status, fb)
            if telemetry is not None and self.publish_status_every_s and k % status_every == 0:
                self.publish_status(
                    telemetry, "finished" if stats.t_path_end is not None else "running", tick.status_message()
                )
            if self.notifier.watchdog_due(mono):
                self.notifier.watchdog()
            if status in (StepStatus.FINISHED, StepStatus.STOPPED):
                if stats.t_path_end is None:
                    stats.t_path_end = t
                    self.budget_at_path_end = tick.budget.remaining_planner_units(mono)
                    self.notifier.status("path finished" if status == StepStatus.FINISHED else "stopped short")
                elif t - stats.t_path_end >= self.cfg.loops.hold_at_end_s:
                    if status == StepStatus.STOPPED:
                        return False, (
                            f"stopped at rest at s = {tick.planner.out.s:.4f}: the budget ran out "
                            '(planner.short_budget = "stop")'
                        )
                    return True, "path completed"
            k += 1

    def _offer(self, telemetry: TelemetrySink, t: float, status: int, fb: Feedback) -> None:
        tick = self.tick
        out = tick.planner.out.raw
        telemetry.offer(
            PlannerSample(
                t,
                out.s,
                out.sd,
                out.sdd,
                out.v,
                out.pred.e,
                tick.last_budget,
                out.pred.J,
                tick.last_step_s * 1e6,
                out.pred.m,
                status,
            ),
        )
        q, q_ref = fb.q_rad.tolist(), tick.planner.out.q.tolist()
        telemetry.offer(
            JointsSample(
                t,
                q,
                fb.qd_rad_s.tolist(),
                fb.current_a.tolist(),
                tick.cmd.tolist(),
                q_ref,
                tick.planner.out.qd.tolist(),
                [r - m for r, m in zip(q_ref, q, strict=True)],
            ),
        )

    def publish_status(self, telemetry: TelemetrySink | None, state: str, message: str) -> None:
        """A status sample (state name, overruns, drops, ticks, message)."""
        if telemetry is None:
            return
        rows = self.tick.rows
        telemetry.offer(StatusSample(rows * self.dt, state, [], self.stats.overruns, telemetry.dropped, rows, message))
