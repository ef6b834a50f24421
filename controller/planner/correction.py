"""Online model correction: the ratio of measured to predicted energy of the executed ticks.

Any energy model misses something: the full-dynamics tables do not see the tracking
controller's own work (a PD reacting to a per-tick setpoint pays ``|τ q̇|`` on its corrections,
and without regeneration those never cancel), unmodelled friction or payload; the linearized
model misses everything that is not ``|ẋ|ᵀ|ẍ|``. The receding horizon re-plans from the measured
remaining budget, but a model that is short by a few per cent on a gravity-dominated path cannot
be caught up at the end: the work left there does not shrink with ``v`` (the thesis's flat
``J(v)``), and the budget is overspent by roughly the model error times the energy of the path's
last part.

The correction keeps, over the run, the energy the model predicted for the ticks actually
executed (``Setpoint.energy_tick``) and the energy the meter measured for them, and hands the
planner ``remaining / κ`` with

    κ = (E_measured + w₀) / (E_model + w₀),   clamped to [κ_min, κ_max],

so the planner solves ``κ·J(v) = remaining``. ``w₀ = prior_fraction × initial budget`` is a
prior at κ = 1: the first ticks (where both sums are tiny and their ratio noisy) barely move
it, and κ drifts to the measured ratio as energy is spent. It is not a calibration run: nothing
is measured before the task; it is the model error of *this* run, re-estimated every tick.

The consumption must come from the meter itself (currents, plant work), not from the
difference of two remaining-budget readings: a budget that drops mid-task is not consumption.

Every method is plain float arithmetic (no allocation beyond Python floats), safe in the hot loop.
A non-finite or negative tick is ignored (the budget source itself reports bad readings), and
so is one that would overflow the sums.
"""

from __future__ import annotations

import math

from .errors import PlannerParameterError

__all__ = ["ModelCorrection"]


class ModelCorrection:
    """Measured-over-model energy ratio κ of the executed ticks (see the module docstring).

    Args:
        initial_budget: the run's initial budget in planner units (sets the prior's weight).
        prior_fraction: ``w₀`` as a fraction of ``initial_budget`` (> 0).
        limits: ``(κ_min, κ_max)``, ``0 < κ_min ≤ 1 ≤ κ_max``.
    """

    def __init__(
        self,
        initial_budget: float,
        prior_fraction: float = 0.02,
        limits: tuple[float, float] = (0.5, 2.0),
        memory_fraction: float = math.inf,
    ) -> None:
        if not (math.isfinite(initial_budget) and initial_budget > 0.0):
            raise PlannerParameterError("budget.initial", f"must be finite and positive, got {initial_budget}")
        if not (math.isfinite(prior_fraction) and prior_fraction > 0.0):
            raise PlannerParameterError("planner.correction_prior", f"must be positive, got {prior_fraction}")
        lo, hi = float(limits[0]), float(limits[1])
        if not (0.0 < lo <= 1.0 <= hi and math.isfinite(hi)):
            raise PlannerParameterError(
                "planner.correction_limits", f"need 0 < min <= 1 <= max < inf, got {list(limits)}"
            )
        self.prior = prior_fraction * initial_budget
        self.memory = memory_fraction * initial_budget
        self.kappa_min, self.kappa_max = lo, hi
        self.model_energy = 0.0  #: model energy of the executed ticks (planner units)
        self.measured_energy = 0.0  #: measured energy of the same ticks (planner units)
        self.kappa = 1.0

    def observe(self, model_tick: float, measured_tick: float) -> None:
        """One executed tick: the model's energy for it and the meter's (both planner units)."""
        if not (model_tick >= 0.0 and measured_tick >= 0.0 and model_tick < math.inf and measured_tick < math.inf):
            return  # NaN, inf or negative: not evidence about the model
        if self.memory < math.inf:
            decay = math.exp(-model_tick / self.memory)
            self.model_energy *= decay
            self.measured_energy *= decay
        model_energy = self.model_energy + model_tick
        measured_energy = self.measured_energy + measured_tick
        if not (model_energy < math.inf and measured_energy < math.inf):
            return  # the sums would overflow (inf / inf is NaN): a reading that large is not evidence either
        self.model_energy, self.measured_energy = model_energy, measured_energy
        k = (measured_energy + self.prior) / (model_energy + self.prior)  # prior > 0: finite or +inf
        self.kappa = min(max(k, self.kappa_min), self.kappa_max)

    def summary(self) -> dict[str, float]:
        """κ and the two energies it comes from (for a run's summary.json)."""
        return {"kappa": self.kappa, "model_energy": self.model_energy, "measured_energy": self.measured_energy}

    def planner_budget(self, remaining: float) -> float:
        """The budget the planner is given for a measured ``remaining`` (NaN and negatives pass
        through unchanged in sign: the planner rejects them)."""
        return remaining / self.kappa
