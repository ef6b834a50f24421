"""``[limits]``: joint limits of the robot, shared by the service and the ``sim`` scenarios.

Each list has one entry per joint; any of them may be left out, and then the robot's built-in
value applies (:func:`controller.robot.limits.builtin_limits`; Tetis: its actuators' maximum
torque and speed), or no limit. Units are in the names.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from pydantic import Field, model_validator

from controller.config.loading import Frozen

if TYPE_CHECKING:
    from controller.robot.limits import JointLimits


class LimitsConfig(Frozen):
    """Per-joint limits: positions ``[min, max]`` [rad], symmetric velocity, acceleration, torque."""

    joint_position_rad: list[tuple[float, float]] | None = Field(
        default=None, description=("[min, max] per joint [rad]")
    )
    joint_velocity_rad_s: list[float] | None = Field(default=None, description="|q̇| ≤ this per joint [rad/s]")
    joint_acceleration_rad_s2: list[float] | None = Field(default=None, description=("|q̈| ≤ this per joint [rad/s²]"))
    joint_torque_nm: list[float] | None = Field(default=None, description="|τ| ≤ this per joint [N·m]")
    joint_jerk_rad_s3: list[float] | None = Field(
        default=None,
        description=(
            "|q⃛| ≤ this per joint [rad/s³] (optimal timing: planned at the follower's nodes, and the steps in q̈ "
            "within one tick at a re-plan and at rest); none by default"
        ),
    )

    @model_validator(mode="after")
    def _valid(self) -> LimitsConfig:
        for name in ("joint_velocity_rad_s", "joint_acceleration_rad_s2", "joint_torque_nm", "joint_jerk_rad_s3"):
            values = getattr(self, name)
            if values is not None and (not values or any(not v > 0.0 for v in values)):
                raise ValueError(f"{name}: need one positive value per joint, got {values}")
        if self.joint_position_rad is not None:
            for k, (lo, hi) in enumerate(self.joint_position_rad):
                if not lo < hi:
                    raise ValueError(f"joint_position_rad: joint {k + 1} needs min < max, got [{lo}, {hi}]")
        return self

    def lengths(self) -> dict[str, int]:
        """Entries of each list that is given (for the per-joint count checks of the callers)."""
        return {
            name: len(v)
            for name in (
                "joint_position_rad",
                "joint_velocity_rad_s",
                "joint_acceleration_rad_s2",
                "joint_torque_nm",
                "joint_jerk_rad_s3",
            )
            if (v := getattr(self, name)) is not None
        }

    def resolve(self, robot_name: str, n: int) -> JointLimits:
        """The robot's built-in limits with these overlaid (:class:`controller.robot.limits.JointLimits`)."""
        from controller.robot.limits import builtin_limits

        return builtin_limits(robot_name, n).replaced(
            position=self.joint_position_rad,
            velocity=self.joint_velocity_rad_s,
            acceleration=self.joint_acceleration_rad_s2,
            torque=self.joint_torque_nm,
            jerk=self.joint_jerk_rad_s3,
        )
