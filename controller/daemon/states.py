"""The daemon's state machine as data: its states, its commands, which command each state takes
and which transitions exist (pure: no I/O). :mod:`controller.daemon.daemon` moves along it,
docs/service.md prints it (:func:`markdown_table`; a test keeps the two the same).

The daemon never moves at boot: start-up ends in ``idle`` (drives configured, disabled). Only
``enable`` powers the drives (``ready``: holding position with the control tick and the guard),
and only ``run``, ``goto-start`` and ``jog`` move the robot, from ``ready``. Any fault goes to
``fault`` (drives quick-stopped and disabled), which only ``reset`` (and ``shutdown``) leaves.
"""

from __future__ import annotations

from enum import StrEnum


class State(StrEnum):
    """The daemon's states (the names published on ``<prefix>/status`` and in ``STATUS=``)."""

    STARTING = "starting"  #: opening the bus, configuring the drives (nothing enabled)
    IDLE = "idle"  #: drives configured and disabled (power stage off); the boot state
    RELOADING = "reloading"  #: re-reading the configuration (from idle)
    ENABLING = "enabling"  #: CiA 402 to OPERATION ENABLED
    READY = "ready"  #: enabled, holding position (the control tick and the guard run)
    RUNNING = "running"  #: running a path under the energy budget
    MOVING = "moving"  #: goto-start: a slow trapezoid to the path's first point
    JOGGING = "jogging"  #: one axis at a slow speed while jog commands keep coming (dead-man)
    STOPPING = "stopping"  #: the command ramped to zero, then holding (or disabled: quick-stop)
    DISABLING = "disabling"  #: ramp to standstill, CiA 402 to SWITCH ON DISABLED
    FAULT = "fault"  #: a fault stopped the robot: drives quick-stopped and disabled until reset
    RESETTING = "resetting"  #: fault reset of the drives (reopening the bus if it was lost)
    SHUTTING_DOWN = "shutting-down"  #: ramp, disable, close: the process ends (exit 0)


class Command(StrEnum):
    """The commands (``<prefix>/cmd/<name>``); ``status`` is the read-only ``<prefix>/state``."""

    LEASE = "lease"
    ENABLE = "enable"
    DISABLE = "disable"
    RUN = "run"
    BUDGET = "budget"
    GOTO_START = "goto-start"
    JOG = "jog"
    STOP = "stop"
    QUICK_STOP = "quick-stop"
    RESET = "reset"
    RELOAD = "reload"
    SHUTDOWN = "shutdown"
    STATUS = "status"


S = State
MOTION = frozenset({S.RUNNING, S.MOVING, S.JOGGING})
_ANY = frozenset(State) - {S.SHUTTING_DOWN}

#: the states in which each command is accepted (elsewhere it is refused, naming the state)
ACCEPTS: dict[Command, frozenset[State]] = {
    Command.LEASE: _ANY,
    Command.STATUS: frozenset(State),
    Command.ENABLE: frozenset({S.IDLE}),
    Command.DISABLE: frozenset({S.READY, S.STOPPING}) | MOTION,
    Command.RUN: frozenset({S.READY}),
    Command.BUDGET: frozenset({S.RUNNING}),
    Command.GOTO_START: frozenset({S.READY}),
    Command.JOG: frozenset({S.READY, S.JOGGING}),
    Command.STOP: frozenset({S.READY, S.STOPPING}) | MOTION,
    Command.QUICK_STOP: frozenset({S.READY, S.STOPPING}) | MOTION,
    Command.RESET: frozenset({S.FAULT}),
    Command.RELOAD: frozenset({S.IDLE}),
    Command.SHUTDOWN: _ANY - {S.STARTING},
}

#: the daemon's busy reason while a run is built: the robot holds meanwhile (the drives are watched,
#: a stop cancels the run before it starts)
PREPARING_A_RUN = "preparing a run"

#: commands any authorised peer may send without holding the lease: stopping is never refused
WITHOUT_LEASE = frozenset({Command.STATUS, Command.LEASE, Command.STOP, Command.QUICK_STOP})

#: every transition the daemon makes (to shutting-down from anywhere, not listed)
TRANSITIONS: dict[State, frozenset[State]] = {
    S.STARTING: frozenset({S.IDLE, S.FAULT}),
    S.IDLE: frozenset({S.ENABLING, S.RELOADING}),
    S.RELOADING: frozenset({S.IDLE}),
    S.ENABLING: frozenset({S.READY, S.FAULT}),
    S.READY: frozenset({S.RUNNING, S.MOVING, S.JOGGING, S.STOPPING, S.DISABLING, S.FAULT}),
    S.RUNNING: frozenset({S.READY, S.STOPPING, S.FAULT}),
    S.MOVING: frozenset({S.READY, S.STOPPING, S.FAULT}),
    S.JOGGING: frozenset({S.READY, S.STOPPING, S.FAULT}),
    S.STOPPING: frozenset({S.READY, S.DISABLING, S.FAULT}),
    S.DISABLING: frozenset({S.IDLE, S.FAULT}),
    S.FAULT: frozenset({S.RESETTING}),
    S.RESETTING: frozenset({S.IDLE, S.FAULT}),
    S.SHUTTING_DOWN: frozenset(),
}

#: what makes each transition (for the documentation)
WHY: dict[tuple[State, State], str] = {
    (S.STARTING, S.IDLE): "start-up done: drives configured, disabled; READY=1",
    (S.STARTING, S.FAULT): "a drive in FAULT at boot for another cause than this host's lost heartbeat",
    (S.IDLE, S.ENABLING): "`enable`",
    (S.IDLE, S.RELOADING): "`reload` (or SIGHUP)",
    (S.RELOADING, S.IDLE): "configuration re-read (refused: the old one is kept)",
    (S.ENABLING, S.READY): "every axis OPERATION ENABLED; holding the measured position",
    (S.READY, S.RUNNING): "`run` (the robot within control.start_tolerance_rad of the path start; the "
    "guard's start check passed)",
    (S.READY, S.MOVING): "`goto-start`",
    (S.READY, S.JOGGING): "`jog AXIS VELOCITY`",
    (S.READY, S.DISABLING): "`disable`",
    (S.READY, S.STOPPING): "`quick-stop`",
    (S.RUNNING, S.READY): "the path end, at rest after loops.hold_at_end_s",
    (S.MOVING, S.READY): "arrived at the path start",
    (S.JOGGING, S.READY): "dead-man: no jog command for commissioning.jog_timeout_s",
    (S.RUNNING, S.STOPPING): "`stop`, `quick-stop`, `disable`, the lease expired, SIGTERM",
    (S.MOVING, S.STOPPING): "`stop`, `quick-stop`, `disable`, the lease expired",
    (S.JOGGING, S.STOPPING): "`stop`, `quick-stop`, `disable`, the lease expired",
    (S.STOPPING, S.READY): "`stop`: the command ramped to zero over loops.ramp_down_s; holding",
    (S.STOPPING, S.DISABLING): "`quick-stop` or `disable`",
    (S.DISABLING, S.IDLE): "every axis SWITCH ON DISABLED, consumer heartbeat disarmed",
    (S.FAULT, S.RESETTING): "`reset`",
    (S.RESETTING, S.IDLE): "every axis out of FAULT (the bus reopened if it was lost)",
    (S.RESETTING, S.FAULT): "the fault's cause is still there",
}
for _src in (S.ENABLING, S.READY, S.RUNNING, S.MOVING, S.JOGGING, S.STOPPING, S.DISABLING):
    WHY.setdefault(
        (_src, S.FAULT), "a drive fault, the setpoint guard, a planner error, a stale budget, loops.max_duration_s"
    )


def allowed(command: Command, state: State) -> bool:
    """Whether ``state`` takes ``command``."""
    return state in ACCEPTS[command]


def can_go(src: State, dst: State) -> bool:
    """Whether the state machine has the transition ``src → dst``."""
    return dst is State.SHUTTING_DOWN or dst in TRANSITIONS[src]


def markdown_table() -> str:
    """The transitions as a Markdown table (docs/service.md holds this text)."""
    lines = ["| from | to | when |", "|---|---|---|"]
    lines.extend(
        f"| `{src}` | `{dst}` | {WHY[(src, dst)]} |"
        for src, dsts in TRANSITIONS.items()
        for dst in sorted(dsts, key=list(State).index)
    )
    lines.append("| any | `shutting-down` | `shutdown` or SIGTERM: ramp, disable, close, exit 0 |")
    return "\n".join(lines)


def commands_table() -> str:
    """Which states take each command, as a Markdown table (docs/service.md holds this text)."""
    lines = ["| command | accepted in | lease |", "|---|---|---|"]
    for cmd, states in ACCEPTS.items():
        where = "any" if states >= _ANY else ", ".join(f"`{s}`" for s in State if s in states)
        lease = "no" if cmd in WITHOUT_LEASE else "yes"
        lines.append(f"| `{cmd}` | {where} | {lease} |")
    return "\n".join(lines)
