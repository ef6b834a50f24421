"""Command laws: the tick's setpoint and the latest measurement → the command to the actuator.

One small interface (:class:`CommandLaw`) so the control tick does not care what it commands:

- :class:`VelocityLaw`: ``u = q̇_d + k (q_d − q)``, clamped — velocity-mode drives (the service's
  runs, the daemon's hold, jog, goto-start and ramp);
- the thesis scenarios' computed torque + PD and kinematic control (``sim.scenarios.laws``).

A law writes into the caller's ``out`` and allocates nothing.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]


class SetpointLike(Protocol):
    """A tick's setpoint in path coordinates (joints, or the task vector of a task-space path)."""

    @property
    def q(self) -> F64: ...
    @property
    def qd(self) -> F64: ...
    @property
    def qdd(self) -> F64: ...


class CommandLaw(Protocol):
    """Turns a setpoint and the measured joints into the actuator's command."""

    #: the command is a joint velocity [rad/s] (the guard then bounds it and its change per tick);
    #: False for a torque
    velocity: bool

    def command(self, sp: SetpointLike, q: F64, qd: F64, out: F64) -> None:
        """The command for setpoint ``sp`` at the measured ``q`` [rad], ``qd`` [rad/s], into ``out``."""
        ...


class VelocityLaw:
    """``u = q̇_d + k (q_d − q)``, clamped at ``±max_velocity`` (thesis eq. 5.2 in joint space).

    Args:
        k_per_s: position gain [1/s].
        max_velocity_rad_s: the command's bound [rad/s].
        joints: the number of joints.
    """

    velocity = True

    def __init__(self, k_per_s: float, max_velocity_rad_s: float, joints: int) -> None:
        self._k = np.array(k_per_s)  # 0-d arrays: a Python float operand is boxed on every call
        self._vmax = np.array(max_velocity_rad_s)
        self._vmin = np.array(-max_velocity_rad_s)
        self._err = np.zeros(joints)

    def command(self, sp: SetpointLike, q: F64, qd: F64, out: F64) -> None:
        np.subtract(sp.q, q, out=self._err)
        np.multiply(self._err, self._k, out=out)
        np.add(out, sp.qd, out=out)
        np.minimum(out, self._vmax, out=out)  # not np.clip: it allocates
        np.maximum(out, self._vmin, out=out)
