"""Plants for the closed-loop simulations: joint-space (computed torque) and kinematic (velocity).

* :class:`JointPlant` + :class:`ComputedTorquePD` (``sim.plants.joint``)
* :class:`KinematicPlant` + :class:`KinematicController` (``sim.plants.kinematic``)
* budget meters (``sim.plants.meters``)
* the actuators' torque limits, which every plant saturates at (``sim.plants.actuators``)
"""

from sim.plants.joint import ComputedTorquePD, JointPlant, TickResult
from sim.plants.kinematic import KinematicController, KinematicPlant
from sim.plants.meters import METERS, BudgetMeter

__all__ = [
    "METERS",
    "BudgetMeter",
    "ComputedTorquePD",
    "JointPlant",
    "KinematicController",
    "KinematicPlant",
    "TickResult",
]
