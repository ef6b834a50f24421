"""The one schema of ``summary.json``: every run record, ``ebplan run``'s, the daemon's, ``ebplan sim``'s.

The record of a run ends in a ``summary.json`` (:mod:`controller.service.record` writes it), one
model per writer over one common base (:class:`RunSummary`), told apart by ``kind``:
:class:`ServiceRunSummary` (``"run"``), :class:`DaemonRunSummary` (``"daemon"``),
:class:`SimRunSummary` (``"sim"``). The JSON Schema of the union is generated into
``docs/summary.schema.json`` (``python -m tools.summary_schema --write``; ``--check`` fails when
it is stale, ``scripts/test`` runs it), so a reader in another language can validate a record.

One unit convention: every ``budget_*`` and ``energy_used`` figure is in the budget source's
unit, named by ``budget_unit`` (``"A·rad"`` for the drive currents, ``"J"`` for a battery or the
full-dynamics model, the planner's unit for the model source); the same figures in the planner's
unit (``planner_unit``) are the ``*_planner_units`` ones, and ``budget_left / budget_initial ==
budget_left_fraction`` in every record. The trace's ``budget`` column is in planner units.

Strict JSON (RFC 8259): a figure that does not exist (the budget left at the path end of a run that
stopped before it) is ``null``, never ``NaN``, and ``null_reasons`` says why.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, TypeAdapter

SUMMARY_SCHEMA: Literal["ebplan.summary/v1"] = "ebplan.summary/v1"
SCHEMA_FILE = Path(__file__).resolve().parents[2] / "docs" / "summary.schema.json"


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class BudgetChange(_Model):
    """A change of the budget while the path ran: the daemon's ``budget`` command, a scenario's
    disturbance (the same operation: what is left from then on)."""

    t: float = Field(description="run time of the change [s]")
    left_before: float = Field(description="budget left before the change [budget_unit]")
    left_after: float = Field(description="budget left after it [budget_unit]")
    budget_after: float = Field(description="the path's budget after it: used so far + left_after [budget_unit]")
    used: float = Field(description="what the source had metered by then [budget_unit]")
    why: str = Field(description="who or what changed it (the client, the disturbance)")


class StartCheckSummary(_Model):
    """The guard's start check: the planner's own prediction at the run's budget."""

    v: float | None = Field(description="the decision variable the budget leads to (the optimal timing: its price)")
    duration_s: float | None = Field(description="time the prediction takes to reach s = 1 (null: not in the horizon)")
    peak_joint_velocity_rad_s: list[float | None] = Field(description="per joint, max |q̇_d| [rad/s]")
    peak_joint_acceleration_rad_s2: list[float | None] = Field(description="per joint, max |q̈_d| [rad/s²]")
    peak_path_speed_step: float | None = Field(description="max |Δṡ| per tick [1/s]")
    joint_velocity_limit_rad_s: list[float | None] = Field(
        description="the bounds it was checked against [rad/s] (null: none)"
    )


class GuardSummary(_Model):
    """The setpoint guard of the run."""

    tripped: str | None = Field(description="the GuardCode name of a trip (null: it did not trip)")
    message: str | None = Field(description="what tripped, in words")
    start_check: StartCheckSummary | None = Field(description="null: guard.start_check = false")


class CorrectionSummary(_Model):
    """The online model correction (``planner.model_correction = "online"``)."""

    kappa: float = Field(description="κ: measured over model energy of the executed ticks (bounded)")
    model_energy: float = Field(description="the model energy of the observed ticks [planner_unit]")
    measured_energy: float = Field(description="the metered energy of those ticks [planner_unit]")


class OptimalSummary(_Model):
    """What the optimal timing (``planner.timing = "optimal"``) planned and did (its own summary,
    :meth:`controller.planner.Timing.summary`)."""

    time_at_rest_s: float | None = Field(description="run time at rest at the end (null: not at rest)")
    binding: str = Field(description="the limits that bind in the plan followed last, e.g. energy+torque")
    planned_time_s: float | None = Field(description="the cold plan's time to rest [s]")
    planned_binding: str = Field(description="the limits that bind in the cold plan")
    peak_tau_ratio_planned: float | None = Field(description="the cold plan's peak |τ| / τ_max (0: no torque limit)")
    peak_joint_speed_planned_rad_s: float | None = Field(description="the cold plan's peak joint speed [rad/s]")


class RunSummary(_Model):
    """What every run record says (``ebplan run``, the daemon, ``ebplan sim``)."""

    schema_: Literal["ebplan.summary/v1"] = Field(default=SUMMARY_SCHEMA, alias="schema")
    completed: bool = Field(description="the path was followed to its end and came to rest as planned")
    reason: str = Field(description="why the run ended")
    timing: Literal["thesis", "optimal"] = Field(description="planner.timing")
    optimal: OptimalSummary | None = Field(description="the optimal timing's plan and outcome (null: thesis)")
    duration_s: float = Field(description="run time of the last tick [s]")
    path_end_s: float | None = Field(description="run time at which s reached 1 [s]")
    ticks: int = Field(description="control ticks recorded (trace rows)")
    predictions: int = Field(description="the planner's predictions")
    budget_source: str = Field(description="what the budget came from: model, currents, reservoir, or sim's meter")
    budget_unit: str = Field(description="the unit of every budget_* and energy_used figure: the source's")
    planner_unit: str = Field(description="the planner's energy unit (J with the full-dynamics model)")
    measured_per_model: float = Field(description="eq. 3.22: budget_unit per planner_unit")
    budget_initial: float = Field(description="the path's budget [budget_unit] (after any budget change)")
    budget_left: float | None = Field(description="left at the path end [budget_unit]")
    budget_left_fraction: float | None = Field(description="budget_left / budget_initial")
    energy_used: float | None = Field(description="metered by the path end [budget_unit]")
    budget_initial_planner_units: float
    budget_left_planner_units: float | None
    energy_used_planner_units: float | None
    budget_left_after_stop: float | None = Field(description="left when the run ended [budget_unit]")
    budget_changes: list[BudgetChange] = Field(description="the daemon's budget commands, a scenario's disturbances")
    meter_used: float | None = Field(description="the meter's reading at the end, in its own unit (null: no meter)")
    model_energy_used: float = Field(description="the planner's model energy of the executed ticks [planner_unit]")
    v_final: float | None = Field(description="the planner's decision variable at the end (the optimal: its price)")
    max_tracking_error: float | None = Field(description="max |reference − measured| [tracking_error_unit]")
    tracking_error_unit: Literal["rad", "mm"]
    model_correction: CorrectionSummary | None
    guard: GuardSummary | None = Field(description="null: guard.enabled = false")
    overruns: int = Field(description="control periods missed (0 in simulated time)")
    lateness_p50_ms: float | None = Field(description="tick lateness vs its deadline (null: simulated time)")
    lateness_p99_ms: float | None
    planner_step_p50_us: float | None = Field(description="planner.step() wall time (null: not timed, sim)")
    planner_step_p99_us: float | None
    mechanical_work_j: float | None = Field(default=None, description="the simulated robot's Σ|q̇|ᵀ|τ|Δt [J]")
    versions: dict[str, str] = Field(description="the software that ran")
    null_reasons: dict[str, str] = Field(description="why each null figure is null")


class _LiveRunSummary(RunSummary):
    """A run on drives (``ebplan run``, the daemon): wall-clock loop, run directory, trace file."""

    reservoir_readings: int = Field(description="battery readings taken (budget.source = reservoir)")
    planner_fraction_of_period_p50: float | None
    run_dir: str | None
    trace_complete: bool | None = Field(description="trace.csv holds every row (null: no run directory)")
    trace_error: str | None


class ServiceRunSummary(_LiveRunSummary):
    """``ebplan run``: one path, then exit."""

    kind: Literal["run"] = "run"
    exit_code: int
    exit: str = Field(description="the ExitCode name: ok, failed, config, startup, internal")
    ended_in: Literal["starting", "running"] = Field(description="starting: nothing moved")
    axes_disabled: bool = Field(description="the shutdown ramp and disable completed")


class DaemonRunSummary(_LiveRunSummary):
    """A run of the daemon (``ebplan ctl run``)."""

    kind: Literal["daemon"] = "daemon"
    run_id: str
    path: str = Field(description="the path's name (default, [paths.NAME], or sent)")
    client: str = Field(description="who asked for the run")


class Calibration(_Model):
    """``budget.calibrate``: the reference run that set ``measured_per_model``."""

    reference_model_energy: float
    reference_meter_energy: float
    ratio: float


class LastPrediction(_Model):
    J: float
    e: float
    dJ: float  # noqa: N815
    m: float


class SimRunSummary(RunSummary):
    """``ebplan sim``: a thesis scenario in closed loop on a simulated plant."""

    kind: Literal["sim"] = "sim"
    scenario: str
    status: str = Field(description="the planner's last StepStatus name, or GUARD_<code>")
    finished: bool = Field(description="the planner reported FINISHED (and the guard did not trip)")
    s_final: float
    meter: str = Field(description="budget.meter")
    calibration: Calibration | None
    v0: float | None
    v_plateaus: list[float | None] = Field(description="v just before each disturbance, and at the end")
    v_at_s_half: float | None
    v_settle_s: float | None = Field(description="time for v to come within 1 % of its first plateau [s]")
    last_prediction: LastPrediction | None
    task_units: list[str]
    max_tracking_error_components: list[float]
    max_tracking_error_settled: float
    max_tracking_error_settled_components: list[float]
    max_tracking_error_deg: list[float] | None = None
    max_tracking_error_settled_deg: list[float] | None = None
    current_energy: float = Field(description="the currents meter's total (eq. 5.1) [A·rad]")
    peak_torque_commanded_nm: list[float] | None = Field(
        default=None, description="per joint, the peak |τ| a computed-torque plant was commanded (torque limits set)"
    )
    peak_torque_ratio_commanded: float | None = Field(default=None, description="its peak ratio to the torque limits")
    meter_totals: dict[str, float] = Field(description="every meter's total over the run, each in its unit")
    reported: dict[str, Any] = Field(description="what the thesis reports for the scenario")


AnySummary = ServiceRunSummary | DaemonRunSummary | SimRunSummary
_SUMMARY: TypeAdapter[AnySummary] = TypeAdapter(Annotated[AnySummary, Field(discriminator="kind")])


def finite(x: Any) -> Any:
    """``x`` with every non-finite float replaced by None and numpy scalars made plain."""
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {str(k): finite(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [finite(v) for v in x]
    return x


#: why a figure is null, by key (a figure not listed: "not measured in this run")
_NULL_BECAUSE = {
    "path_end_s": "the path end was not reached",
    "budget_left": "the path end was not reached",
    "budget_left_fraction": "the path end was not reached",
    "budget_left_planner_units": "the path end was not reached",
    "energy_used": "the path end was not reached",
    "energy_used_planner_units": "the path end was not reached",
    "meter_used": "this budget source meters nothing",
    "lateness_p50_ms": "simulated time: no deadlines",
    "lateness_p99_ms": "simulated time: no deadlines",
    "planner_step_p50_us": "planner.step() is not timed in simulation",
    "planner_step_p99_us": "planner.step() is not timed in simulation",
    "planner_fraction_of_period_p50": "planner.step() is not timed in simulation",
}
#: null by design (not configured, or nothing to say): no reason given
_NULL_BY_DESIGN = frozenset(
    {
        "optimal",
        "run_dir",
        "trace_complete",
        "trace_error",
        "model_correction",
        "guard",
        "calibration",
        "mechanical_work_j",
        "v0",
        "last_prediction",
        "max_tracking_error_deg",
        "max_tracking_error_settled_deg",
    }
)


def null_reasons(summary: dict[str, Any], ticks: int) -> dict[str, str]:
    """Why each top-level figure of ``summary`` (already :func:`finite`) is null."""
    reasons: dict[str, str] = {}
    for key, value in summary.items():
        if value is not None or key in _NULL_BY_DESIGN:
            continue
        if not ticks and key in ("max_tracking_error", "budget_left_after_stop", "v_final"):
            reasons[key] = "no control tick ran"
        else:
            reasons[key] = _NULL_BECAUSE.get(key, "not measured in this run")
    return reasons


def complete(summary: dict[str, Any]) -> dict[str, Any]:
    """A writer's figures made strict (:func:`finite`) with their ``null_reasons``."""
    out: dict[str, Any] = finite(summary)
    out["null_reasons"] = null_reasons(out, int(out.get("ticks") or 0))
    return out


def validate(summary: dict[str, Any]) -> AnySummary:
    """The record's model (pydantic ValidationError naming the field that does not fit)."""
    return _SUMMARY.validate_python(summary)


def dump(summary: AnySummary) -> dict[str, Any]:
    """The record as ``summary.json`` holds it (JSON types, ``schema`` by its name)."""
    out: dict[str, Any] = summary.model_dump(mode="json", by_alias=True)
    return out


def json_schema() -> dict[str, Any]:
    """The JSON Schema of ``summary.json`` (the three writers' models, discriminated on ``kind``)."""
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": SUMMARY_SCHEMA,
        "title": SUMMARY_SCHEMA,
        "description": (__doc__ or "").split("\n\n")[0].strip(),
        **_SUMMARY.json_schema(by_alias=True),
    }


def schema_text() -> str:
    return json.dumps(json_schema(), indent=2, sort_keys=True, ensure_ascii=False) + "\n"
