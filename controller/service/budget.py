"""Budget sources: where the remaining budget comes from (thesis Remark 5, §5.1), one interface.

Every source reports the remaining budget in its own unit (:func:`budget_unit`: A·rad for the
drive currents, J for a battery, the planner's unit for the model), meters each tick and says what
it has metered so far; the control tick hands the planner ``remaining / measured_per_model``
(eq. 3.22: ``budget.measured_per_model`` is the measured energy per planner unit, found with
``ebplan calibrate``). A budget change while the path runs (the daemon's ``budget`` command, a
scenario's disturbance) is one operation, :meth:`BudgetSource.set_left`. No method ever blocks.

- :class:`ModelBudget` — the planner's own model of the executed ticks (simulation-style meter);
- :class:`CurrentsBudget` — eq. 5.1 ``Σ|i|ᵀ|q̇|Δt`` from the drives' feedback [A·rad];
- :class:`ReservoirBudget` — a battery reading published on Zenoh (``{"joules": x}`` or
  ``{"percent": p}``), stale after ``reservoir_timeout_s`` (then NaN: the planner refuses it and
  the service stops the axes).
"""

from __future__ import annotations

import math
import time
from typing import Any

from controller.config import BudgetSourceConfig
from controller.service.protocols import Feedback


class BudgetSource:
    """Base of the sources: the conversion to planner units and the overspend tolerance."""

    kind = ""

    def __init__(self, cfg: BudgetSourceConfig) -> None:
        self.initial = cfg.initial  #: the path's budget in the source's unit
        self.measured_per_model = cfg.measured_per_model
        self._tolerance = cfg.overspend_tolerance
        self._floor = -cfg.overspend_tolerance * cfg.initial

    # -- what each source says ------------------------------------------------------------------
    def remaining(self, now: float) -> float:
        """Remaining budget in the source's own unit (NaN when the source is stale)."""
        raise NotImplementedError

    def consumed(self) -> float:
        """What the source's meter has read so far, in the meter's own unit (NaN if it meters
        nothing); the service's meters read in the budget's unit."""
        return math.nan

    def used(self) -> float:
        """What the path has used so far, in the budget's unit (NaN if the source meters nothing)."""
        return self.consumed()

    def unit(self, planner_unit: str) -> str:
        """The unit of this source's budget figures (:func:`budget_unit`)."""
        return budget_unit(self.kind, self.measured_per_model, planner_unit)

    def planner_units(self, amount: float) -> float:
        """An amount of this source's unit in planner units (eq. 3.22)."""
        return amount / self.measured_per_model

    def on_planned(self, energy_tick: float) -> None:
        """The planner's model energy of the tick just planned (planner units)."""

    def meter(self, fb: Feedback) -> float:
        """The drives' feedback of the tick just commanded → the energy that tick took, in planner
        units (what the online model correction compares with the model; NaN: meters nothing)."""
        return math.nan

    def start_from(self, meter_total: float) -> None:
        """The drives' meter reads ``meter_total`` when the path starts (the daemon keeps the drive
        set open across runs: what holding and earlier runs metered is not this path's)."""

    # -- shared --------------------------------------------------------------------------------
    def set_left(self, left: float) -> None:
        """From now on the path has ``left`` (the source's unit) to spend: the path's budget becomes
        what was metered so far plus ``left`` (the daemon's ``budget`` command, a disturbance)."""
        used = self.used()
        if not math.isfinite(used):
            raise ValueError(f"budget.source = {self.kind!r}: its budget is what it reads, it cannot be changed")
        self.initial = left + used
        self._floor = -self._tolerance * self.initial

    @property
    def initial_planner_units(self) -> float:
        return self.initial / self.measured_per_model

    def planner_budget(self, now: float) -> float:
        """``remaining / measured_per_model``; a small overspend (``overspend_tolerance``) reads as
        0, a larger one stays negative (the planner then returns an error and the service stops);
        NaN stays NaN."""
        remaining = self.remaining(now)
        if self._floor <= remaining < 0.0:
            return 0.0
        return remaining / self.measured_per_model

    def remaining_planner_units(self, now: float) -> float:
        """``remaining / measured_per_model`` as it is, an overspend negative (for reports)."""
        return self.planner_units(self.remaining(now))


class ModelBudget(BudgetSource):
    """The planner's own model of the executed ticks, scaled by ``measured_per_model``."""

    kind = "model"

    def __init__(self, cfg: BudgetSourceConfig) -> None:
        super().__init__(cfg)
        self.model_used = 0.0  #: planner-unit energy of the executed ticks
        self._tick = 0.0

    def on_planned(self, energy_tick: float) -> None:
        self.model_used += energy_tick
        self._tick = energy_tick

    def meter(self, fb: Feedback) -> float:
        return self._tick

    def consumed(self) -> float:
        return self.model_used * self.measured_per_model

    def remaining(self, now: float) -> float:
        return self.initial - self.model_used * self.measured_per_model


class CurrentsBudget(BudgetSource):
    """Eq. 5.1 from the drive feedback: ``initial − Σ|i|ᵀ|q̇|Δt`` [A·rad]."""

    kind = "currents"

    def __init__(self, cfg: BudgetSourceConfig) -> None:
        super().__init__(cfg)
        self.measured_used = 0.0  #: eq. 5.1 estimate [A·rad]
        self._base = 0.0  #: the drives' meter when the path started

    def start_from(self, meter_total: float) -> None:
        self._base = meter_total

    def meter(self, fb: Feedback) -> float:
        used = fb.energy_a_rad - self._base
        tick = used - self.measured_used
        self.measured_used = used
        return tick / self.measured_per_model

    def consumed(self) -> float:
        return self.measured_used

    def remaining(self, now: float) -> float:
        return self.initial - self.measured_used


class ReservoirBudget(BudgetSource):
    """The newest battery reading from the telemetry subscription thread."""

    kind = "reservoir"

    def __init__(self, cfg: BudgetSourceConfig) -> None:
        super().__init__(cfg)
        self._value = math.nan
        self._t = -math.inf
        self.readings = 0  #: readings taken (valid or not)
        self._timeout = cfg.reservoir_timeout_s
        self._unit = cfg.reservoir_unit
        self._capacity = cfg.reservoir_capacity_j or 1.0

    def on_reservoir(self, payload: dict[str, Any]) -> None:
        """Telemetry subscription thread: the newest reading, taken at most every 10 ms (older ones
        are dropped in Zenoh); the staleness timeout counts from here."""
        try:
            raw = payload["percent" if self._unit == "percent" else "joules"]
            if isinstance(raw, bool) or not isinstance(raw, int | float):
                raise TypeError("not a JSON number")  # e.g. the string "0": malformed, not zero
            value = float(raw) * self._capacity / 100.0 if self._unit == "percent" else float(raw)
        except (KeyError, TypeError, ValueError):
            value = math.nan  # malformed reading: the planner rejects it and the robot stops
        self._value = value
        self._t = time.monotonic()
        self.readings += 1

    @property
    def has_reading(self) -> bool:
        """The reservoir sent at least one reading (valid or not)."""
        return self._t > -math.inf

    def remaining(self, now: float) -> float:
        if now - self._t > self._timeout:
            return math.nan
        return self._value


def budget_unit(source: str, measured_per_model: float, planner_unit: str) -> str:
    """The unit of a budget source's figures (``budget.initial``, a summary's ``budget_*``):
    ``planner_unit`` is the planner's (``J`` with the full-dynamics energy model)."""
    if source == "currents":
        return "A·rad"
    if source == "reservoir":
        return "J"
    return planner_unit if measured_per_model == 1.0 else f"{planner_unit} × budget.measured_per_model"


def budget_source(cfg: BudgetSourceConfig) -> BudgetSource:
    """The source ``cfg.source`` names."""
    kinds: dict[str, type[BudgetSource]] = {
        "model": ModelBudget,
        "currents": CurrentsBudget,
        "reservoir": ReservoirBudget,
    }
    return kinds[cfg.source](cfg)
