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

from controller.planner import StepStatus
from controller.service.summary import OptimalSummary, finite

if TYPE_CHECKING:
    from controller.planner import PathPlanner

F64 = npt.NDArray[np.float64]


def timing_summary(
    planner: PathPlanner, status: int, peak_torque: F64 | None = None, tau_limit: F64 | None = None
) -> tuple[Literal["thesis", "optimal"], OptimalSummary | None]:
    """How the run was timed (``planner.timing``) and, for the optimal timing, what it planned and
    did (every writer's ``timing`` and ``optimal``): the cold plan, the rest, the binding limit;
    with ``peak_torque`` (a computed-torque plant's commanded torque) its ratio to ``tau_limit``."""
    from controller.planner import OptimalPlanner

    if not isinstance(planner, OptimalPlanner):
        return "thesis", None
    cold, last = planner.cold_plan, planner.last_plan
    peak: dict[str, Any] = {}
    if peak_torque is not None and tau_limit is not None and bool(np.any(np.isfinite(tau_limit))):
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(np.isfinite(tau_limit), peak_torque / tau_limit, 0.0)
        peak = {"peak_torque_commanded_nm": peak_torque.tolist(), "peak_torque_ratio_commanded": float(np.max(ratio))}
    data = {
        "time_at_rest_s": planner.time_at_rest,
        "at_rest": planner.finished,
        "stopped_short": status == StepStatus.STOPPED,
        "s_rest": planner.state[0] if planner.finished else None,
        "binding": planner.binding,
        "cold_plan": {
            "status": cold.status.name,
            "time_s": cold.time,
            "energy": cold.energy,
            "least_energy": cold.energy_least if cold.energy_least >= 0 else None,
            "quasi_static_floor": cold.energy_floor_qs,
            "binding": cold.binding,
            "peak_tau_ratio": cold.peak_tau_ratio,
            "peak_joint_speed_rad_s": cold.peak_velocity,
            "iterations": cold.iterations,
        },
        "last_plan": {
            "status": last.status.name,
            "binding": last.binding,
            "least_energy": planner.least_energy if planner.least_energy >= 0 else None,
        },
        **peak,
    }
    optimal = OptimalSummary.model_validate(finite(data))  # NaN (not at rest): null
    return "optimal", optimal


def planner_unit(planner: PathPlanner) -> str:
    """The planner's energy unit: ``J`` with the full-dynamics energy model, else its own."""
    return "J" if planner.kernel_block().energy_unit == "J" else "planner unit"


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
