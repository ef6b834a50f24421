"""The daemon's own motion between runs: hold, jog, goto-start and the ramp to zero.

With the drives enabled and no run in progress, the daemon commands the axes itself, one control
period at a time on the run core's loop clock (:class:`controller.service.clock.LoopClock`):
a setpoint from :mod:`.moves` (hold where it stands, a jog, the goto-start trapezoid), the run
core's command law (:class:`~controller.service.laws.VelocityLaw`, the same ``u = q̇_d + k (q_d − q)``
a path gets), the setpoint guard — or the last command ramped to zero over ``loops.ramp_down_s``.
:meth:`Moves.period` runs one such period and says what happened (:class:`Outcome`); the daemon
turns that into its state changes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np
import numpy.typing as npt

from controller.config import ServiceConfig
from controller.daemon.moves import Jog, Setpoint, Trapezoid
from controller.service.guard import GuardLimits, SetpointGuard
from controller.service.protocols import DriveSet, Feedback
from controller.service.tick import guard_limits, velocity_law

F64 = npt.NDArray[np.float64]


class Mode(Enum):
    """Who commands the axes on the cycle's next period."""

    NONE = "none"  #: nobody: disabled, or a CiA 402 sequence of the driver owns the bus
    HOLD = "hold"
    JOG = "jog"
    GOTO = "goto"
    RAMP = "ramp"  #: the command ramped to zero over loops.ramp_down_s
    RUN = "run"  #: the run core's control loop runs a path


#: the modes in which the cycle itself commands the axes
COMMANDED = frozenset({Mode.HOLD, Mode.JOG, Mode.GOTO, Mode.RAMP})


class After(Enum):
    """What follows a ramp to zero."""

    READY = "ready"
    DISABLE = "disable"
    NOTHING = "nothing"  #: shutting down: the wind-down disables


@dataclass(frozen=True)
class Outcome:
    """What one period of the cycle did that the daemon must act on."""

    #: "guard" (tripped) or "drive" (a drive fault): the axes must stop; "arrived" (goto-start),
    #: "jog-stopped" (the dead-man), "ramped" (the ramp to zero ended)
    kind: str
    text: str = ""
    after: After = After.READY  #: a ramp's


class Moves:
    """The setpoint, command and measurement of the daemon's own moves (allocation-free periods).

    Args:
        cfg: the configuration (gains, limits, ``[commissioning]``, ``loops.ramp_down_s``).
        joints: the number of axes.
    """

    def __init__(self, cfg: ServiceConfig, joints: int) -> None:
        n = joints
        self.n = n
        self.dt = cfg.lifted.dt_s
        self.mode = Mode.NONE
        self.q = np.full(n, math.nan)  #: latest measured joints [rad]
        self.qd = np.zeros(n)
        self.current = np.zeros(n)  #: latest motor currents [A]
        self.cmd = np.zeros(n)  #: the command of the last period [rad/s]
        self.meter_total = 0.0  #: the drives' eq. 5.1 meter since the drive set opened [A·rad]
        self.sp = Setpoint.zeros(n)
        self.trapezoid: Trapezoid | None = None
        self._goto_t = 0.0
        self._goto_end_wait = 0.0
        self.jog_last = 0.0  #: monotonic time of the last jog command
        self.jog_stops: list[dict[str, float]] = []  #: every dead-man stop: when, and after how long
        self._ramp_from = np.zeros(n)
        self._ramp_j = 0
        self._ramp_steps = 1
        self._after = After.READY
        self.configure(cfg)

    def configure(self, cfg: ServiceConfig) -> None:
        """Gains, limits, the guard and the jog of the daemon's moves, from ``cfg`` (a reload)."""
        self.cfg = cfg
        self.law = velocity_law(cfg, self.n)
        self.limits: GuardLimits = guard_limits(cfg, self.n)
        self.guard = SetpointGuard(self.limits) if cfg.guard.enabled else None
        c = cfg.commissioning
        self.jog = Jog(
            self.limits.position_min, self.limits.position_max, c.jog_acceleration_rad_s2, c.limit_margin_rad, self.dt
        )

    # -- what the daemon asks for --------------------------------------------------------------
    def hold_here(self, q: F64 | None = None) -> None:
        """Hold at ``q`` (default: the measured position); the guard starts afresh. A joint held
        outside its position limits may stay there and move back toward them, never further out
        (guard and jog ``allow_from``): on enable before the zero offsets are known, say."""
        self.sp.hold(self.q if q is None else q)
        if self.guard is not None:
            self.guard.reset()
            self.guard.allow_from(self.sp.q)
        self.jog.allow_from(self.sp.q)
        self.mode = Mode.HOLD

    def goto(self, end: F64) -> Trapezoid:
        """A goto-start trapezoid from the setpoint to ``end`` (``commissioning.goto_*``)."""
        c = self.cfg.commissioning
        trap = Trapezoid(self.sp.q.copy(), end.copy(), c.goto_velocity_rad_s, c.goto_acceleration_rad_s2)
        self.trapezoid = trap
        self._goto_t = 0.0
        self._goto_end_wait = 0.0
        if self.guard is not None:
            self.guard.reset()
        self.mode = Mode.GOTO
        return trap

    def jog_axis(self, axis: int, velocity: float, now: float) -> bool:
        """Jog ``axis`` (0-based) at ``velocity`` [rad/s]; True when this starts a jog."""
        self.jog_last = now
        first = self.mode is not Mode.JOG
        if first and self.guard is not None:
            self.guard.reset()
        self.jog.start(self.sp, self.q, axis, velocity)
        self.mode = Mode.JOG
        return first

    def start_ramp(self, after: After, source: F64 | None = None) -> None:
        """Ramp the command from ``source`` (default: the last one) to zero over loops.ramp_down_s."""
        np.copyto(self._ramp_from, self.cmd if source is None else source)
        self._ramp_steps = max(1, int(self.cfg.loops.ramp_down_s / self.dt))
        self._ramp_j = self._ramp_steps
        self._after = after
        self.trapezoid = None
        self.jog.halt(self.sp)
        self.mode = Mode.RAMP

    def feedback(self, fb: Feedback) -> None:
        """The drives' answer: the measured joints and the meter."""
        self.meter_total = fb.energy_a_rad
        np.copyto(self.q, fb.q_rad)
        np.copyto(self.qd, fb.qd_rad_s)
        np.copyto(self.current, fb.current_a)

    # -- one period ----------------------------------------------------------------------------
    def period(self, now: float, axes: DriveSet) -> tuple[Feedback | None, Outcome | None]:
        """One period of hold, jog, goto-start or ramp: setpoint → command law → guard → drives.
        Returns the drives' feedback (None: nothing was sent) and what the daemon must act on."""
        from drivers.errors import DriveError

        sp, cmd = self.sp, self.cmd
        mode = self.mode
        outcome: Outcome | None = None
        if mode is Mode.RAMP:
            np.multiply(self._ramp_from, self._ramp_j / self._ramp_steps, out=cmd)
        else:
            stopping = False
            if mode is Mode.GOTO:
                outcome = self._goto_step()
            elif mode is Mode.JOG:
                outcome = self._jog_step(now)
                stopping = outcome is not None
            self.law.command(sp, self.q, self.qd, cmd)
            guard = self.guard
            if guard is not None and (
                guard.check_setpoint(sp.q, sp.qd, sp.qdd, 0.0, 0.0, stopping)
                or guard.check_command(cmd, stopping)
                or guard.check_tracking(sp.q, self.q)
            ):
                cmd.fill(0.0)
                self.mode = Mode.NONE
                self.trapezoid = None
                return None, Outcome("guard", f"guard: {guard.message()}")
        try:
            fb = axes.tick(cmd)
        except DriveError as exc:
            self.mode = Mode.NONE
            self.trapezoid = None
            return None, Outcome("drive", f"drive fault: {exc}")
        self.feedback(fb)
        if mode is Mode.RAMP:
            self._ramp_j -= 1
            if self._ramp_j < 0:
                return fb, self._ramp_finished()
        return fb, outcome

    def _goto_step(self) -> Outcome | None:
        trap = self.trapezoid
        assert trap is not None
        self._goto_t += self.dt
        if not trap.sample(self._goto_t, self.sp):
            return None
        gap = float(np.max(np.abs(trap.end - self.q)))
        self._goto_end_wait += self.dt
        if gap <= self.cfg.commissioning.goto_tolerance_rad or self._goto_end_wait > 2.0:
            self.mode = Mode.HOLD
            self.trapezoid = None
            return Outcome("arrived", f"at the path start (within {gap:.4f} rad), holding")
        return None

    def _jog_step(self, now: float) -> Outcome | None:
        """The jog's setpoint; the dead-man stop when the commands stopped coming."""
        jog = self.jog
        silent = now - self.jog_last
        timeout = self.cfg.commissioning.jog_timeout_s
        if silent > timeout:
            axis = jog.axis
            jog.halt(self.sp)
            self.mode = Mode.HOLD
            self.jog_stops.append({"mono": now, "after_last_command_s": silent, "axis": axis + 1})
            return Outcome(
                "jog-stopped",
                f"jog of axis {axis + 1} stopped: no jog command for {silent:.3f} s "
                f"(commissioning.jog_timeout_s = {timeout:g})",
            )
        jog.step(self.sp)
        return None

    def _ramp_finished(self) -> Outcome:
        after = self._after
        if after is After.READY:
            self.hold_here()
        else:
            self.mode = Mode.NONE
        return Outcome("ramped", after=after)
