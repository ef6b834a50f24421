"""The scenarios' budget source: the remaining budget ``J̃_B`` metered on the simulated plant.

The thesis gives a scenario's budget in planner units (``budget.initial = J̃_B``); every tick the
selected meter (:mod:`sim.plants.meters`: the model, the plant's linearized measure, its
mechanical work, the eq. 5.1 currents) reads the tick, and ``J̃_B`` drops by the reading over
``measured_per_model`` (Remark 5, eq. 3.22). This is a
:class:`controller.service.budget.BudgetSource` like the robot's: the run core hands the planner
what it says is left and settles each tick with it, and a scenario's disturbance is the same
budget change as the daemon's ``budget`` command (:meth:`MeterBudget.set_left`).

Unlike the service's sources, its budget figures are in planner units (the unit the scenarios
give ``J̃_B`` in), an overspend reads as 0 (the thesis's simulations clamp it), and the budget is
subtracted tick by tick as the scenarios always did (their figures reproduce to the bit).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from controller.planner import PathPlanner
from controller.service.budget import BudgetSource
from controller.service.protocols import Feedback
from sim.plants import BudgetMeter
from sim.scenarios.actuator import PlantFeedback

F64 = npt.NDArray[np.float64]


class MeterBudget(BudgetSource):
    """``J̃_B`` less the meter's readings / ``ratio`` (planner units).

    Args:
        meter: the selected meter.
        linearized: the plant-linearized meter (its total is reported whatever the selected one).
        initial: ``J̃_B`` [planner units].
        ratio: the meter's reading per planner unit (``budget.measured_per_model``, or calibrated).
        planner: the planner whose tick the model meter reads (its energy, its ``ṡ``).
        x0, xd0: the plant's path coordinates and velocity at the start.
    """

    def __init__(
        self,
        meter: BudgetMeter,
        linearized: BudgetMeter,
        initial: float,
        ratio: float,
        planner: PathPlanner,
        x0: F64,
        xd0: F64,
    ) -> None:
        self.kind = meter.kind
        self.initial = initial
        self.measured_per_model = ratio
        self._meter, self._linearized = meter, linearized
        self._out = planner.out
        self.left = initial  #: what is left [planner units]
        self._read = 0.0  #: the meter's readings so far [its unit]
        self._used = 0.0  #: their sum in planner units
        self._model_tick = 0.0
        self._x, self._xd = x0, xd0
        #: every meter's total over the run, each in its unit (the model's in planner units)
        self.totals = {"model": 0.0, "plant-linearized": 0.0, "plant-work": 0.0, "currents": 0.0}

    def remaining(self, now: float) -> float:
        return self.left

    def planner_budget(self, now: float) -> float:
        return max(self.left, 0.0)

    def consumed(self) -> float:
        return self._read

    def used(self) -> float:
        return self._used

    def unit(self, planner_unit: str) -> str:
        return planner_unit

    def planner_units(self, amount: float) -> float:
        return amount

    def set_left(self, left: float) -> None:
        """A disturbance: what is left drops (energy lost outside the meter); the scenario's budget
        ``J̃_B`` stays what the fractions are of."""
        self.left = left

    def on_planned(self, energy_tick: float) -> None:
        self._model_tick = energy_tick

    def meter(self, fb: Feedback) -> float:
        assert isinstance(fb, PlantFeedback)
        model_tick = self._model_tick

        def read(meter: BudgetMeter) -> float:
            return meter.reading(
                model_tick=model_tick,
                sd=self._out.sd,
                x_prev=self._x,
                x_next=fb.x,
                xd_prev=self._xd,
                xd_next=fb.xd,
                work_j=fb.work_j,
                current_energy=fb.current_energy,
            )

        reading = read(self._meter)
        t = self.totals
        t["model"] += model_tick
        t["plant-linearized"] += read(self._linearized)
        t["plant-work"] += fb.work_j
        t["currents"] += fb.current_energy
        tick = reading / self.measured_per_model
        self.left -= tick
        self._read += reading
        self._used += tick
        self._x, self._xd = fb.x, fb.xd
        return tick
