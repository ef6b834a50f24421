"""The simulated plant behind the run core's actuator interface, and the thesis scenarios' command laws.

The run core's tick hands its command to an actuator and settles the tick with the feedback it
returns; on the robot that is the drive set (``DriveSet.tick(cmd) -> Feedback``), here a
:class:`PlantActuator`: the plant (:mod:`sim.plants`) advanced one control period under the
command, its feedback the plant's state plus what the scenario's budget meters read
(:class:`PlantFeedback`: the path coordinates, the tick's mechanical work and eq. 5.1 integral).

The command laws (:class:`controller.service.laws.CommandLaw`) of the thesis scenarios:

- :class:`ComputedTorqueLaw` — computed torque + PD on the nominal model (eq. 2.8, 4.11), a
  torque held over the tick (ZOH);
- :class:`KinematicLaw` — kinematic control ``u = J(q)⁻¹(ṗ_d + K(p_d − p))`` (eq. 4.12, 5.2), a
  joint velocity.

With ``controller.torque_update = "continuous"`` the computed-torque law is evaluated inside the
plant's integrator instead (as the thesis's ode45 simulations do), on the tick's setpoint
extrapolated along the path: the actuator then takes the setpoint from the planner itself, and
the tick's command is the torque at the tick's start.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from controller.planner import Timing
from controller.service.laws import SetpointLike
from sim.plants import ComputedTorquePD, JointPlant, KinematicController, KinematicPlant

F64 = npt.NDArray[np.float64]


class ComputedTorqueLaw:
    """``τ = M̂(q)(q̈_d + Kp (q_d − q) + Kd (q̇_d − q̇)) + Ĉ q̇ + ĝ`` (:class:`ComputedTorquePD`)."""

    velocity = False

    def __init__(self, ctl: ComputedTorquePD) -> None:
        self.ctl = ctl

    def command(self, sp: SetpointLike, q: F64, qd: F64, out: F64) -> None:
        np.copyto(out, self.ctl.torque(q, qd, sp.q, sp.qd, sp.qdd))


class KinematicLaw:
    """``u = J(q)⁻¹(ṗ_d + K(p_d − p))`` on a task-space setpoint (:class:`KinematicController`)."""

    velocity = True

    def __init__(self, ctl: KinematicController) -> None:
        self.ctl = ctl

    def command(self, sp: SetpointLike, q: F64, qd: F64, out: F64) -> None:
        u, _p = self.ctl.command(q, sp.q, sp.qd)
        np.copyto(out, u)


@dataclass(frozen=True)
class PlantFeedback:
    """The plant's state after a tick and what the scenario's meters read of it."""

    q_rad: F64
    qd_rad_s: F64
    current_a: F64  #: not simulated per joint: NaN
    energy_a_rad: float  #: eq. 5.1 integral since the start [A·rad]
    x: F64  #: path coordinates (the joints, or the task vector of a task-space path)
    xd: F64  #: their velocity
    work_j: float  #: the tick's mechanical work ∫|q̇|ᵀ|τ| dt [J]
    current_energy: float  #: the tick's eq. 5.1 integral [A·rad]
    command: F64  #: the torque or velocity the plant was driven with


class PlantActuator:
    """A plant advanced one control period per :meth:`tick`.

    Args:
        plant: the true robot (joint or kinematic plant).
        path_coords: the plant's ``(q, q̇)`` → the path coordinates and their velocity.
        dt_s: the control period [s].
        continuous: the computed-torque law ``ctl`` inside the integrator (see the module).
        planner: the planner whose setpoint a continuous law follows.
        jerk: with a continuous law, extend the setpoint with the planned jerk (cubic).
        peak_torque: keep the peak |τ| per joint (:attr:`peak_torque`).
    """

    def __init__(
        self,
        plant: JointPlant | KinematicPlant,
        path_coords: Callable[[F64, F64], tuple[F64, F64]],
        dt_s: float,
        *,
        continuous: ComputedTorquePD | None = None,
        planner: Timing | None = None,
        jerk: bool = False,
        peak_torque: bool = False,
    ) -> None:
        self.plant = plant
        self.path_coords = path_coords
        self.dt = dt_s
        self._ctl = continuous
        self._planner = planner
        self._jerk = jerk and continuous is not None
        n = plant.n
        self._nan = np.full(n, math.nan)
        self.energy_a_rad = 0.0
        self.peak_torque: F64 | None = np.zeros(n) if peak_torque else None

    def tick(self, cmd: F64) -> PlantFeedback:
        """Advances the plant one period under ``cmd`` (held), or under the continuous law."""
        plant, dt = self.plant, self.dt
        if self._ctl is not None:
            assert isinstance(plant, JointPlant)
            assert self._planner is not None
            out = self._planner.out
            q_d, qd_d, qdd_d = out.q.copy(), out.qd.copy(), out.qdd.copy()
            result = plant.advance_continuous(self._ctl, q_d, qd_d, qdd_d, dt, self._planned_jerk())
        else:
            result = plant.advance(cmd, dt)
        if self.peak_torque is not None:
            np.maximum(self.peak_torque, np.abs(result.command), out=self.peak_torque)
        self.energy_a_rad += result.current_energy
        x, xd = self.path_coords(plant.q, plant.qd)
        return PlantFeedback(
            q_rad=plant.q,
            qd_rad_s=plant.qd,
            current_a=self._nan,
            energy_a_rad=self.energy_a_rad,
            x=x,
            xd=xd,
            work_j=result.work_j,
            current_energy=result.current_energy,
            command=result.command,
        )

    def _planned_jerk(self) -> F64 | None:
        """The planned jerk ``f‴ ṡ³ + 3 f″ ṡ s̈ + f′ s⃛`` at the tick start (f′…f‴ the path's
        derivatives in s, s⃛ the timing's own, ``Timing.path_jerk``); None without the cubic extension."""
        planner = self._planner
        if not self._jerk or planner is None:
            return None
        out = planner.out
        f = planner.path.values([min(out.s, 1.0)], order=3)[:, 0]
        s3 = planner.path_jerk()
        jerk: F64 = f[3] * out.sd**3 + 3.0 * f[2] * out.sd * out.sdd + f[1] * s3
        return jerk
