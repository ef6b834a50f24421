"""Exceptions of the planner: raised at construction only, never inside ``step()``."""

from __future__ import annotations


class PlannerError(Exception):
    """Base class of the planner's errors."""


class PlannerParameterError(PlannerError, ValueError):
    """A construction parameter is invalid; ``parameter`` names it (e.g. ``"lifted.a_z"``)."""

    def __init__(self, parameter: str, message: str) -> None:
        super().__init__(f"{parameter}: {message}")
        self.parameter = parameter


class PathError(PlannerParameterError):
    """A path definition is invalid (bad coefficients, waypoints, or non-finite values)."""


class KernelBuildError(PlannerError, RuntimeError):
    """The planner's C kernel could not be found or compiled."""
