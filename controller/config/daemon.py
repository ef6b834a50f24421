"""``[commands]`` and ``[commissioning]``: the daemon's command interface and its slow moves.

``ebplan serve`` (the daemon, :mod:`controller.daemon`) takes commands over Zenoh; these tables
say who may send them (``[commands]``: user/password authentication of the Zenoh session and the
operators the access control lets command) and how fast the commissioning moves may go
(``[commissioning]``: jog and goto-start, both slow and limited). ``ebplan run`` ignores both.
Units are in the names.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator

from controller.config.loading import Frozen


class CommandsConfig(Frozen):
    """Who may command the daemon, and the lease that makes one command source at a time.

    ``auth = "usrpwd"``: the daemon's Zenoh session accepts only peers that log in with a user
    and password from ``users_file`` (Zenoh's dictionary file: one ``user:password`` per line,
    keep it ``0640 root:ebplan``); its access control is an allow-list
    (:mod:`controller.daemon.security`): every user may watch, only ``operators`` may query
    ``<prefix>/cmd/<name>``, only ``budget_publishers`` may put the battery reading. ``auth = "none"`` is accepted only
    with the embedded simulation (``sim.enabled = true``): a real robot is never commandable
    without a login.
    """

    auth: Literal["usrpwd", "none"] = Field(
        default="usrpwd",
        description="usrpwd: only peers that log in with a user of users_file connect; none: anyone (sim.enabled only)",
    )
    users_file: str | None = Field(
        default=None, description=("Zenoh usrpwd dictionary file (user:password lines) of the peers allowed to connect")
    )
    operators: list[str] = Field(
        default_factory=list,
        description=("users allowed to command (the others of users_file may watch telemetry and query the state)"),
    )
    budget_publishers: list[str] = Field(
        default_factory=list,
        description=(
            "users allowed to publish the battery reading on <prefix>/<budget.reservoir_key> "
            '(needed with budget.source = "reservoir"; nobody else may put anything)'
        ),
    )
    lease_s: float = Field(
        default=3.0,
        ge=0.2,
        le=60.0,
        description=(
            "default lease time [s]: a command source that stops renewing for this long loses control, "
            "and a motion it started is stopped (ramp, hold)"
        ),
    )
    lease_max_s: float = Field(default=30.0, ge=0.2, le=600.0, description="longest lease a source may ask [s]")

    @field_validator("operators", "budget_publishers")
    @classmethod
    def _names(cls, v: list[str]) -> list[str]:
        for name in v:
            if not name or ":" in name or any(c.isspace() for c in name):
                raise ValueError(f"{name!r} is not a user name (no ':' and no whitespace)")
        return v


class CommissioningConfig(Frozen):
    """Commissioning (``docs/commissioning.md``): whether it is done, and the slow moves it uses —
    jog (dead-man) and goto-start (a trapezoid in joint space).

    ``done = false`` (the shipped real-robot template ``deploy/config.toml``: its measured values —
    signs, zero offsets, gear ratios, k_t, limits, the calibration — are placeholders): ``ebplan
    run`` and ``ebplan calibrate --service`` refuse the configuration (exit 2) until the checklist
    was walked (:func:`controller.config.service.commissioning_problem`); the commissioning steps
    themselves (``ebplan drives scan``, ``ebplan home``, the jog) run either way.

    Jog and goto-start keep ``[limits]`` and the setpoint guard like a path does, and stop
    ``limit_margin_rad`` short of a position limit.
    """

    done: bool = Field(
        default=True, description=("false: the path is not run (docs/commissioning.md says what to measure first)")
    )
    by: str = Field(default="", max_length=200, description="who commissioned it, and when (free text)")

    jog_velocity_max_rad_s: float = Field(
        default=0.2, gt=0.0, le=2.0, description=("a jog command faster than this is refused [rad/s]")
    )
    jog_acceleration_rad_s2: float = Field(
        default=1.0, gt=0.0, le=20.0, description=("jog setpoint acceleration to the commanded speed [rad/s²]")
    )
    jog_timeout_s: float = Field(
        default=0.3, gt=0.0, le=5.0, description=("dead-man: the jog stops when no jog command came for this long [s]")
    )
    goto_velocity_rad_s: float = Field(
        default=0.2, gt=0.0, le=2.0, description=("goto-start: peak joint speed of the move [rad/s]")
    )
    goto_acceleration_rad_s2: float = Field(
        default=0.5, gt=0.0, le=20.0, description=("goto-start: joint acceleration of the move [rad/s²]")
    )
    goto_tolerance_rad: float = Field(
        default=0.01,
        gt=0.0,
        le=0.5,
        description=("goto-start has arrived when every joint is this close to the path start [rad]"),
    )
    limit_margin_rad: float = Field(
        default=0.02, ge=0.0, le=0.5, description=("jog and goto-start stay this far inside the position limits [rad]")
    )
