"""What a run did: :class:`RunResult`, its exit code, its summary and strict-JSON output.

``summary.json`` is strict JSON (RFC 8259): a figure that does not exist (e.g. the budget left
at the path end of a run that stopped before it) is ``null``, never ``NaN``, and
``null_reasons`` says why. It is written to a temporary file and renamed: never half a file.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from enum import IntEnum
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import numpy.typing as npt

from controller.service.summary import OptimalSummary, finite

if TYPE_CHECKING:  # annotations only: a reader of results imports no kernel
    from controller.planner import Timing

F64 = npt.NDArray[np.float64]


@dataclass(frozen=True)
class TimingSummary:
    """How a run was timed, in the one schema's terms (:mod:`controller.service.summary`)."""

    timing: Literal["thesis", "optimal"]  #: ``planner.timing``
    planner_unit: str  #: the planner's energy unit (``J`` with the full-dynamics model)
    optimal: OptimalSummary | None  #: what the optimal timing planned and did (None: thesis)


def timing_summary(planner: Timing) -> TimingSummary:
    """The run record's timing entries, from what the timing says of itself
    (:meth:`controller.planner.Timing.summary`; its ``budget_unit`` is the planner's unit)."""
    own = planner.summary()
    optimal = own.get("optimal")
    return TimingSummary(
        timing=own["timing"],
        planner_unit=str(own["budget_unit"]),
        optimal=None if optimal is None else OptimalSummary.model_validate(finite(optimal)),  # NaN: null
    )


def optimal_outcome(optimal: dict[str, Any] | OptimalSummary) -> str:
    """The optimal timing's outcome in words, from a summary's ``optimal`` entry: where the
    motion came to rest and the limit that binds (its ``v`` is an energy price, not a pace)."""
    data = optimal.model_dump() if isinstance(optimal, OptimalSummary) else optimal
    rest = data.get("time_at_rest_s")
    at = f"at rest at {rest:.2f} s" if isinstance(rest, float) and rest >= 0 else "not at rest"
    return f"{at}, binding {data.get('binding') or 'none'}"


class ExitCode(IntEnum):
    """The exit codes of ``ebplan run`` (docs/service.md; deploy/ebplan.service's
    ``RestartPreventExitStatus=`` lists those a restart cannot fix)."""

    OK = 0  #: the path completed, or a stop was requested (SIGTERM/SIGINT) at any time
    FAILED = 1  #: the run failed after the robot started moving: drive fault, guard, planner, duration
    CONFIG = 2  #: configuration or usage error, or the guard's start check refused the budget: nothing started
    STARTUP = 3  #: a start-up step failed (output dir, telemetry port, bus, another master, drives): nothing moved
    INTERNAL = 4  #: a bug (traceback logged); the teardown ran


def dumps_strict(data: Any) -> str:
    """Strict JSON text of ``data`` (NaN/inf → null); raises ValueError on anything else non-JSON."""
    return json.dumps(finite(data), indent=2, allow_nan=False) + "\n"


@dataclass
class RunResult:
    """What a run did; ``trace`` holds one row per control tick (``columns``: the trace schema)."""

    completed: bool
    reason: str
    ticks: int
    overruns: int
    columns: list[str]
    trace: F64
    summary: dict[str, Any] = field(default_factory=dict)
    exit_code: ExitCode = ExitCode.OK

    def column(self, name: str) -> F64:
        """One trace column by name."""
        return self.trace[:, self.columns.index(name)]

    def write(self, out_dir: Path) -> None:
        """``trace.csv`` and ``summary.json`` (as the service's trace file writes them)."""
        from controller.trace import format_rows, header_line

        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "trace.csv").write_bytes(header_line(self.columns) + format_rows(self.trace))
        self.write_summary(out_dir)

    def write_summary(self, out_dir: Path) -> None:
        """``summary.json`` only (the service's trace file has written ``trace.csv``); atomic."""
        from controller.trace import write_atomic

        write_atomic(out_dir / "summary.json", dumps_strict(self.summary).encode("utf-8"))
