"""What a run did: :class:`RunResult`, its exit code, its summary and strict-JSON output.

``summary.json`` is strict JSON (RFC 8259): a figure that does not exist (e.g. the budget left
at the path end of a run that stopped before it) is ``null``, never ``NaN``, and
``null_reasons`` says why. It is written to a temporary file and renamed: never half a file.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from enum import IntEnum
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:  # the summary module stays light: no kernel import for a reader of results
    from controller.planner import Timing

F64 = npt.NDArray[np.float64]


def timing_summary(planner: Timing) -> dict[str, Any]:
    """The summary entries that say how the run was timed and in which unit its budget columns are
    (``ebplan run`` and the daemon's runs alike; the figures read them): ``timing``, ``budget_unit``
    (the planner's: ``J`` with the full-dynamics model) and, for the optimal timing, ``optimal``
    (:meth:`controller.planner.Timing.summary`)."""
    return planner.summary()


def optimal_outcome(optimal: dict[str, Any]) -> str:
    """The optimal timing's outcome in words, from a summary's ``optimal`` entry: where the
    motion came to rest and the limit that binds (its ``v`` is an energy price, not a pace)."""
    rest = optimal.get("time_at_rest_s")
    at = f"at rest at {rest:.2f} s" if isinstance(rest, float) and rest >= 0 else "not at rest"
    return f"{at}, binding {optimal.get('binding') or 'none'}"


class ExitCode(IntEnum):
    """The exit codes of ``ebplan run`` (docs/service.md; deploy/ebplan.service's
    ``RestartPreventExitStatus=`` lists those a restart cannot fix)."""

    OK = 0  #: the path completed, or a stop was requested (SIGTERM/SIGINT) at any time
    FAILED = 1  #: the run failed after the robot started moving: drive fault, guard, planner, duration
    CONFIG = 2  #: configuration or usage error, or the guard's start check refused the budget: nothing started
    STARTUP = 3  #: a start-up step failed (output dir, telemetry port, bus, another master, drives): nothing moved
    INTERNAL = 4  #: a bug (traceback logged); the teardown ran


def jsonable(x: Any) -> Any:
    """``x`` with every non-finite float replaced by None and numpy scalars made plain."""
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [jsonable(v) for v in x]
    return x


def dumps_strict(data: Any) -> str:
    """Strict JSON text of ``data`` (NaN/inf → null); raises ValueError on anything else non-JSON."""
    return json.dumps(jsonable(data), indent=2, allow_nan=False) + "\n"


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
