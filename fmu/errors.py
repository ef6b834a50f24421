"""The FMU builder's error."""

from __future__ import annotations


class FmuBuildError(RuntimeError):
    """The FMU could not be built (no compiler, no FMI headers, compile error, bad planner)."""
