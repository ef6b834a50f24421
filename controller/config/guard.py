"""``[guard]``: the setpoint guard between the planner and the drives (service and ``sim``).

The joint limits it enforces are those of ``[limits]`` (:mod:`controller.config.limits`); this
table holds the guard's own bounds. Units are in the names.
"""

from __future__ import annotations

from pydantic import Field

from controller.config.loading import Frozen


class GuardConfig(Frozen):
    """Bounds of the setpoint guard (:mod:`controller.service.guard`).

    Every control tick, before the command reaches the drives: the setpoint's joint positions,
    velocities and accelerations and the joint velocity command stay within ``[limits]``, the path
    speed ``ṡ`` changes by at most ``path_speed_step_max`` per tick, and the tracking error stays
    below ``tracking_error_rad`` (joint paths) or ``tracking_error_mm`` (task paths in ``sim``);
    otherwise the run stops (ramp, disable, exit 1) naming the bound. Before anything moves, the
    planner's own prediction at the configured budget must keep the same bounds (``start_check``).
    """

    enabled: bool = Field(
        default=True, description="run the setpoint guard every control tick (false: nothing checks the setpoints)"
    )
    tracking_error_rad: float = Field(
        default=0.3,
        gt=0.0,
        le=6.3,
        description=("max |q_d − q| of any joint [rad]; the shipped demo reaches 0.14 at the path end's stop"),
    )
    tracking_error_mm: float = Field(
        default=100.0,
        gt=0.0,
        le=10_000.0,
        description=("max position error of a task-space path in sim [mm] (tetis-kinematic starts 50 mm off)"),
    )
    path_speed_step_max: float = Field(
        default=0.05,
        gt=0.0,
        le=10.0,
        description=(
            "max |ṡ_k − ṡ_(k−1)| per control tick [1/s]; the thesis scenarios stay below 0.006, the "
            "stop at the path end (ṡ → 0 at s = 1) is exempt"
        ),
    )
    start_check: bool = Field(
        default=True, description=("refuse to start when the planner's prediction at the budget breaks a bound")
    )
