"""Budget meters: what one control tick takes from the remaining budget ``J̃_B``.

Every meter returns a *raw* reading per tick; the caller divides it by the calibration ratio
(Remark 5, eq. 3.22: measured over linearized energy of a reference run) and subtracts it.

``model``
    ``planner.out.energy_tick``: the planner's own energy model of the tick it commanded (the
    thesis's chapter-4 simulations; the budget then closes exactly by construction).
``plant-linearized``
    The planner's linearized measure applied to the plant's *actual* motion in path coordinates
    ``x`` (joints for a joint-space path, the task vector for a task-space one). Over tick k the
    plant's mean velocity ``ẋ_k = (x_{k+1} − x_k)/Δt`` and mean acceleration
    ``ẍ_k = (ẋ(t_{k+1}) − ẋ(t_k))/Δt`` replace ``f'ṡ`` and ``f''ṡ² + f's̈``:

    * ``energy_sum = "integral"`` (planner counts ``ṡ |f'|ᵀ|f''ṡ²+f's̈| Δt = |q̇_d|ᵀ|q̈_d| Δt``):
      reading ``|ẋ_k|ᵀ|ẍ_k| Δt``;
    * ``energy_sum = "per-sample"`` (planner counts ``|f'|ᵀ|f''ṡ²+f's̈|`` per tick, eq. 4.2):
      since ``|f'| = |ẋ|/ṡ`` on the path, reading ``|ẋ_k|ᵀ|ẍ_k| / max(ṡ_k, sd_floor)`` with the
      planner's ``ṡ_k``. The floor (default 1e-4) bounds the reading while the path parameter is
      at rest and the plant still moves (a start off the path); it is the one place where the
      per-sample measure of a real motion is not defined.

    On a perfectly tracked path both equal the planner's model, so the budget closes.
``plant-work``
    ``∫|q̇|ᵀ|τ| dt`` over the tick [J] (the plant's mechanical work, no regeneration).
``currents``
    eq. 5.1, ``∫|i|ᵀ|q̇| dt`` with ``i = τ / (k_t G)`` per joint [A·rad] (the thesis sums samples
    in mA × mm/s; the calibration ratio absorbs any unit choice).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]

METERS = ("model", "plant-linearized", "plant-work", "currents")


@dataclass
class BudgetMeter:
    """A selected meter; ``reading(...)`` is the raw energy of one tick."""

    kind: str
    energy_sum: str
    dt_s: float
    sd_floor: float = 1e-4

    def __post_init__(self) -> None:
        if self.kind not in METERS:
            raise ValueError(f"budget.meter: one of {METERS}, got {self.kind!r}")

    def reading(
        self,
        *,
        model_tick: float,
        sd: float,
        x_prev: F64,
        x_next: F64,
        xd_prev: F64,
        xd_next: F64,
        work_j: float,
        current_energy: float,
    ) -> float:
        if self.kind == "model":
            return model_tick
        if self.kind == "plant-work":
            return work_j
        if self.kind == "currents":
            return current_energy
        vel = np.abs((x_next - x_prev) / self.dt_s)
        acc = np.abs((xd_next - xd_prev) / self.dt_s)
        lin = float(vel @ acc)
        if self.energy_sum == "integral":
            return lin * self.dt_s
        return lin / max(sd, self.sd_floor)
