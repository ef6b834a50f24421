"""The daemon's command dispatch: each Zenoh query parsed, its lease checked, allowed or refused in
the daemon's state, carried out, answered.

Commands arrive as Zenoh queries on ``<prefix>/cmd/<name>`` (:mod:`.protocol`), in Zenoh's
threads; each becomes a task on the daemon's event loop and is answered when it has been carried
out or refused (the reply names why). The state query ``<prefix>/state`` is answered at once.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from controller.config import commissioning_problem
from controller.daemon.cycle import Mode
from controller.daemon.errors import DaemonError
from controller.daemon.lease import LeaseError
from controller.daemon.protocol import (
    STATE_SCHEMA,
    AnyRequest,
    BudgetRequest,
    GotoRequest,
    JogRequest,
    LeaseInfo,
    LeaseRequest,
    Reply,
    RequestError,
    RunRequest,
    StateReply,
    parse_request,
)
from controller.daemon.runs import prepare_run
from controller.daemon.states import MOTION, PREPARING_A_RUN, WITHOUT_LEASE, Command, State, allowed
from controller.service.summary import finite

if TYPE_CHECKING:
    from controller.daemon.daemon import Daemon
    from controller.telemetry import PendingQuery

logger = logging.getLogger("ebplan.daemon")


class Commands:
    """The commands of one :class:`~controller.daemon.daemon.Daemon` (see the module's documentation)."""

    def __init__(self, daemon: Daemon) -> None:
        self.d = daemon
        self.loop: asyncio.AbstractEventLoop | None = None  #: the daemon's event loop (set by serve())

    # ------------------------------------------------------------------ the queries
    def on_query(self, key: str, payload: str, pending: PendingQuery) -> None:
        """A Zenoh thread: hand the query to the event loop (answered when carried out)."""
        loop = self.loop
        if loop is None or loop.is_closed():
            pending.drop()
            return
        name = key.rsplit("/", 1)[-1]
        loop.call_soon_threadsafe(lambda: self.d.spawn(self._answer(name, payload, pending)))

    async def _answer(self, name: str, payload: str, pending: PendingQuery) -> None:
        if name == "state":
            pending.reply(self.state_reply().model_dump_json(by_alias=True), STATE_SCHEMA)
            return
        reply = await self.handle(name, payload)
        pending.reply(reply.model_dump_json(by_alias=True), reply.schema_)

    def state_reply(self) -> StateReply:
        d = self.d
        now = time.monotonic()
        lease = d.leases.held(now)
        run = d.active
        # The positions come with the drives' feedback, read each period while the axes are ticked
        # (enabled: holding, moving, running). During a run the run's tick holds the latest (the
        # moves' q is its start until the run ends); before the first enable there is none (NaN),
        # and with the drives disabled it is the last reading.
        q_now = d.q if run is None else run.core.tick.q
        q: list[float] | None
        if not np.all(np.isfinite(q_now)):
            q, q_note = None, "no position read since start-up: the drives report positions once enabled (enable)"
        elif d.mode is Mode.NONE:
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
                "ticks": run.core.tick.rows,
                "run_dir": None if run.record is None else str(run.record.path),
            }
        return StateReply(
            state=str(d.state),
            previous=None if d.previous is None else str(d.previous),
            message=d.message,
            seq=d.seq,
            since_s=now - d.since,
            lease=None if lease is None else LeaseInfo(holder=lease.holder, expires_in_s=lease.remaining(now)),
            q=q,
            q_note=q_note,
            run=run_info,
            last_run=d.last_run,
            faults=list(d.faults),
        )

    async def handle(self, name: str, payload: str) -> Reply:
        """One command: parsed, its lease checked, allowed in this state, carried out → the reply."""
        d = self.d
        try:
            req = parse_request(name, payload)
        except RequestError as exc:
            return Reply(command=name, accepted=False, reason=f"bad request: {exc}", state=str(d.state))
        cmd = Command(req.command)
        now = time.monotonic()
        lease_info: LeaseInfo | None = None

        def refuse(reason: str) -> Reply:
            logger.info("refused %s from %r: %s", cmd, req.client, reason, extra={"STATE": str(d.state)})
            return Reply(
                id=req.id, command=str(cmd), accepted=False, reason=reason, state=str(d.state), lease=lease_info
            )

        if isinstance(req, LeaseRequest):
            return self._lease(req, now)
        if cmd not in WITHOUT_LEASE:
            try:
                lease = d.leases.check(req.lease, now)
            except LeaseError as exc:
                return refuse(str(exc))
            lease_info = LeaseInfo(holder=lease.holder, expires_in_s=lease.remaining(now))
        if not allowed(cmd, d.state):
            return refuse(f"{cmd} is not accepted in state {d.state}" + (f" ({d.message})" if d.message else ""))
        reaction = d.reaction
        if cmd is Command.RESET and reaction is not None and not reaction.done():  # reset once it has ended
            with contextlib.suppress(TimeoutError, asyncio.CancelledError):
                await asyncio.wait_for(asyncio.shield(reaction), 15.0)
        if d.busy and cmd not in (Command.STOP, Command.QUICK_STOP, Command.SHUTDOWN):
            return refuse(f"busy: {d.busy}")
        try:
            reason, data = await self._carry_out(cmd, req)
        except ValueError as exc:
            return refuse(str(exc))
        logger.info(
            "accepted %s from %r%s", cmd, req.client, f": {reason}" if reason else "", extra={"STATE": str(d.state)}
        )
        return Reply(
            id=req.id, command=str(cmd), accepted=True, reason=reason, state=str(d.state), lease=lease_info, data=data
        )

    def _lease(self, req: LeaseRequest, now: float) -> Reply:
        d = self.d
        action = req.args.action
        try:
            if action == "acquire":
                lease = d.leases.acquire(req.client, now, req.args.ttl_s)
            elif action == "renew":
                lease = d.leases.renew(req.lease, now, req.args.ttl_s)
            else:
                lease = d.leases.release(req.lease, now)
        except LeaseError as exc:
            return Reply(id=req.id, command="lease", accepted=False, reason=str(exc), state=str(d.state))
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
            state=str(d.state),
            lease=info,
        )

    # ------------------------------------------------------------------ carrying them out
    async def _carry_out(self, cmd: Command, req: AnyRequest) -> tuple[str, dict[str, Any]]:
        """Does ``cmd`` (allowed in this state); ValueError refuses it, naming why."""
        d = self.d
        who = req.client or "a client"
        if cmd is Command.ENABLE:
            return await self._enable()
        if cmd is Command.DISABLE:
            if d.mode is Mode.HOLD:
                d.busy = "disabling"
                await d.disable_sequence(quick=False)
                return "drives disabled", {}
            d.stop_motion("disable", f"disable (from {who})")
            return "ramping to zero, then disabling", {}
        if cmd in (Command.STOP, Command.QUICK_STOP) and d.busy == PREPARING_A_RUN:
            d.cancel_prep = f"{cmd} (from {who}) while the run was being prepared"
        if cmd is Command.STOP:
            if d.state in MOTION:
                d.stop_motion("stop", f"stop (from {who})")
                return "ramping to zero, then holding", {}
            return "already stopping" if d.state is State.STOPPING else "nothing moving", {}
        if cmd is Command.QUICK_STOP:
            d.stop_motion("quick", f"quick stop (from {who})")
            return "quick stop, then disabled", {}
        if isinstance(req, RunRequest):
            return await self._run(req)
        if isinstance(req, BudgetRequest):
            return self._budget(req.args.budget, who)
        if isinstance(req, GotoRequest):
            return self._goto(req.args.path)
        if isinstance(req, JogRequest):
            return self._jog(req.args.axis, req.args.velocity_rad_s)
        if cmd is Command.RESET:
            return await self._reset()
        if cmd is Command.RELOAD:
            return await self._reload()
        if cmd is Command.SHUTDOWN:
            d.request_shutdown(f"shutdown (from {who})")
            return "shutting down", {}
        raise ValueError(f"{cmd}: not a command the daemon carries out")

    async def _enable(self) -> tuple[str, dict[str, Any]]:
        from drivers.errors import DriveError

        d = self.d
        assert d.axes is not None
        d.set_state(State.ENABLING, "enabling the drives")
        d.busy = "enabling"
        try:
            await d.axes.enable()
            d.enabled = True
            d.moves.cmd.fill(0.0)
            d.feedback(d.axes.tick(d.moves.cmd))
            await asyncio.sleep(d.dt)
            d.feedback(d.axes.tick(d.moves.cmd))  # answers the first SYNC after the enable
        except DriveError as exc:
            d.busy = ""
            d.fault(f"enable: {exc}")
            raise ValueError(f"enable failed: {exc}") from None
        d.busy = ""
        d.faults = []  # what the idle watch reported is behind: the drives enabled
        d.hold_here()
        d.set_state(State.READY, "enabled, holding position")
        return "enabled", {"q": d.q.tolist()}

    async def _run(self, req: RunRequest) -> tuple[str, dict[str, Any]]:
        d = self.d
        problem = commissioning_problem(d.cfg)  # jog, goto-start, home: allowed; a path: not yet
        if problem is not None:
            raise ValueError(problem)
        d.busy = PREPARING_A_RUN
        try:
            run = await prepare_run(req, d.cfg, d.motions, d.q, d.reservoir, d.out_base, d.runs + 1, d.notifier)
        finally:
            d.busy = ""
        cancelled, d.cancel_prep = d.cancel_prep, ""
        if cancelled or d.state is not State.READY or d.mode is not Mode.HOLD:  # a stop or fault came
            why = f"not started: {cancelled or f'the daemon is {d.state} now'}"
            d.finish_run(run, False, why)
            raise ValueError(why)
        d.start_run(run)
        verdict = run.core.verdict
        return f"running path {run.path}", {
            "run_id": run.run_id,
            "run_dir": None if run.record is None else str(run.record.path),
            "budget": run.budget.initial,
            "start_check_duration_s": None if verdict is None else finite(verdict.duration_s),
        }

    def _budget(self, budget: float, who: str) -> tuple[str, dict[str, Any]]:
        """The run's new budget: from now on it has ``budget`` less what it used so far to spend."""
        d = self.d
        run = d.active
        if run is None:
            raise ValueError("no run in progress")
        if run.budget.kind == "reservoir":
            raise ValueError('budget.source = "reservoir": the budget comes from the battery reading')
        used = run.budget.used()
        if not budget > used:
            raise ValueError(f"budget {budget:g}: no more than the {used:.4g} used so far")
        old = run.budget.initial
        run.core.change_budget(budget - used, run.core.tick.rows * d.dt, time.monotonic(), f"budget command ({who})")
        d.set_state(State.RUNNING, f"path {run.path}, budget {budget:g} (was {old:g}, {used:.4g} used)")
        return f"budget {old:g} → {budget:g}", {"used": float(used)}

    def _goto(self, path: str | None) -> tuple[str, dict[str, Any]]:
        d = self.d
        name = path or "default"
        motion = d.motions.get(name)
        if motion is None:
            raise ValueError(f"path {name!r}: no such path (known: {', '.join(d.motions)})")
        end = motion.q_start
        c = d.cfg.commissioning
        limits = d.moves.limits
        lo, hi = limits.position_min + c.limit_margin_rad, limits.position_max - c.limit_margin_rad
        if np.any(end < lo) or np.any(end > hi):
            raise ValueError(
                f"the start of path {name!r} {end.tolist()} lies outside the position limits less "
                f"commissioning.limit_margin_rad"
            )
        trap = d.moves.goto(end)
        d.set_state(State.MOVING, f"to the start of path {name} ({trap.distance:.3f} rad, {trap.duration_s:.1f} s)")
        return f"moving to the start of path {name}", {"distance_rad": trap.distance, "duration_s": trap.duration_s}

    def _jog(self, axis: int, velocity: float) -> tuple[str, dict[str, Any]]:
        d = self.d
        c = d.cfg.commissioning
        if axis > d.n:
            raise ValueError(f"axis {axis}: the robot has axes 1..{d.n}")
        if not abs(velocity) <= c.jog_velocity_max_rad_s:
            raise ValueError(
                f"jog at {velocity:g} rad/s: beyond commissioning.jog_velocity_max_rad_s = {c.jog_velocity_max_rad_s:g}"
            )
        if d.moves.jog_axis(axis - 1, velocity, time.monotonic()):
            d.set_state(
                State.JOGGING,
                f"axis {axis} at {velocity:g} rad/s (dead-man: {c.jog_timeout_s:g} s without a jog command stops it)",
            )
        return "jogging", {"timeout_s": c.jog_timeout_s, "at_limit": d.moves.jog.at_limit}

    async def _reset(self) -> tuple[str, dict[str, Any]]:
        """The drives' faults reset and every drive read back (the drive set's reset: what lost its
        configuration configured again); idle only when every drive can be enabled. A bus that is
        gone is opened again."""
        from drivers.errors import DriveError

        d = self.d
        d.set_state(State.RESETTING, "resetting the drives' faults")
        d.busy = "resetting"
        try:
            try:
                assert d.axes is not None
                report = await d.axes.reset()
            except (DriveError, AssertionError) as exc:
                logger.warning("fault reset: %s; reopening the drives", exc)
                await d.reopen_drives()
                if d.state is State.FAULT:
                    raise ValueError(f"reset: {d.message}") from None
                d.faults = []
                return "drives reopened, disabled", {}
        except DaemonError as exc:
            d.set_state(State.FAULT, f"reset failed: {exc}")
            raise ValueError(f"reset failed: {exc}") from None
        finally:
            d.busy = ""
        d.axes.watch()  # what the reset itself did (EMCY 0x0000, the re-configuration) is not news
        if not report.ok:  # a drive still in FAULT, unreachable or unconfigured: not idle
            why = report.summary()
            d.faults = [why]
            d.set_state(State.FAULT, f"reset: not every drive is ready: {why}")
            raise ValueError(f"reset: not every drive is ready: {why}")
        d.faults = []
        d.set_state(State.IDLE, f"faults reset, drives disabled ({report.summary()})")
        return "faults reset", {"drives": [s.line() for s in report.statuses]}

    async def _reload(self) -> tuple[str, dict[str, Any]]:
        d = self.d
        if d.reload_config is None:
            raise ValueError("reload: the daemon was not started from a configuration file")
        from controller.config import ConfigError

        d.set_state(State.RELOADING, "re-reading the configuration")
        try:
            try:
                new = await asyncio.to_thread(d.reload_config)
            except ConfigError as exc:
                raise ValueError(f"reload refused, the old configuration kept: {exc}") from None
            fixed = [
                k
                for k in ("drives", "telemetry", "commands", "sim", "robot", "lifted")
                if getattr(new, k) != getattr(d.cfg, k)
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
            old = d.cfg
            d.cfg = new
            try:
                await d.build_motions(new)
            except DaemonError as exc:
                d.cfg = old
                await d.build_motions(old)
                raise ValueError(f"reload refused, the old configuration kept: {exc}") from None
            d.configure(new)
        except ValueError:
            d.set_state(State.IDLE, "reload refused, the old configuration kept")
            raise
        d.set_state(State.IDLE, "configuration reloaded")
        return "configuration reloaded", {"paths": list(d.motions)}

    async def reload_logged(self) -> None:
        """SIGHUP's reload (the outcome logged: there is no one to reply to)."""
        try:
            reason, _ = await self._reload()
            logger.info("SIGHUP: %s", reason)
        except ValueError as exc:
            logger.warning("SIGHUP: %s", exc)
