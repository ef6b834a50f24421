"""What a simulated joint's actuator can give: its torque limit, and the motion under it.

A real joint saturates: its drive limits the motor current (the EPOS2's output current limit
0x6410:02), so the joint torque is at most ``i_max · k_t · G``; a gearbox or actuator rating
bounds it too (``[limits] joint_torque_nm``). The plants apply the saturated torque and integrate
the motion it gives:

* a **torque-driven** joint (computed torque, :mod:`sim.plants.joint`): the law's torque clipped,
  ``τ = clip(τ_cmd, −τ_max, τ_max)``, and the forward dynamics under it;
* **velocity-mode drives** (:mod:`sim.plants.kinematic`, :mod:`sim.plants.velocity_robot`): each
  joint's velocity loop asks for the acceleration its lag gives, ``a_j``; the torque the arm needs
  for all of them is ``τ = M a + h``. Where that is beyond a joint's limit, the joint gets its limit
  torque (its loop saturated) and the joints whose drives are not saturated still produce their
  accelerations: with S the saturated joints and U the others, ``M_SS a_S = τ_S − h_S − M_SU a_U``,
  ``τ_U = (M a + h)_U`` (:func:`velocity_loop_motion`). A joint whose loop is saturated stays so
  for the step unless the coupling would accelerate it beyond its own demand.

``inf`` (or no limit at all) means the actuator never saturates: the plants' motion is then
bit for bit what it was before they could saturate.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from controller.robot import RobotModel

F64 = npt.NDArray[np.float64]

__all__ = ["torque_limit", "velocity_loop_motion"]


def torque_limit(limit: Sequence[float] | F64 | None, n: int, what: str = "torque_limit_nm") -> F64 | None:
    """``limit`` as a (n,) array of positive limits [N·m] (``inf``: none), or None when no joint has one.

    Raises ValueError naming ``what`` for a wrong length, NaN, zero or a negative entry.
    """
    if limit is None:
        return None
    lim = np.array(limit, dtype=float).reshape(-1)
    if lim.shape != (n,):
        raise ValueError(f"{what}: need {n} entries (one per joint), got {lim.size}")
    if not all(x > 0.0 for x in lim.tolist()):  # NaN fails this too
        raise ValueError(f"{what}: each entry must be > 0 (inf for no limit), got {lim.tolist()}")
    return lim if bool(np.any(np.isfinite(lim))) else None


def velocity_loop_motion(model: RobotModel, q: F64, qd: F64, a_demand: F64, limit: F64 | None) -> tuple[F64, F64, bool]:
    """Joint accelerations and torques of velocity-mode drives asking for ``a_demand`` [rad/s²].

    Returns ``(a, τ, saturated)``: ``a = a_demand`` and ``τ = ID(q, q̇, a)`` when every ``|τ_j|`` is
    within ``limit``; otherwise the saturated joints at ``±limit`` and the others' demand kept (module
    doc). ``limit`` None: no saturation.
    """
    tau = model.inverse_dynamics(q, qd, a_demand)
    if limit is None or bool(np.all(np.abs(tau) <= limit)):
        return np.array(a_demand, dtype=float), tau, False
    n = model.nq
    m = model.mass_matrix(q)
    h = model.inverse_dynamics(q, qd, np.zeros(n))  # C q̇ + g + friction
    a = np.array(a_demand, dtype=float)
    sat = np.abs(tau) > limit
    sign = np.sign(tau)
    for _ in range(2 * n):  # each pass adds or drops a joint; a few at most
        s, u = np.flatnonzero(sat), np.flatnonzero(~sat)
        a[u] = a_demand[u]
        rhs = sign[s] * limit[s] - h[s] - m[np.ix_(s, u)] @ a[u]
        a[s] = np.linalg.solve(m[np.ix_(s, s)], rhs)
        tau = m @ a + h
        tau[s] = sign[s] * limit[s]  # exactly at the limit (no round-off beyond it)
        over = ~sat & (np.abs(tau) > limit)
        # a saturated loop whose joint the coupling drives beyond its own demand is not saturated
        beyond = sat & (sign * (a - a_demand) > 0.0)
        if not bool(np.any(over)) and not bool(np.any(beyond)):
            break
        sign[over] = np.sign(tau[over])
        sat = (sat | over) & ~beyond
        if not bool(np.any(sat)):  # every loop back within its limit
            a = np.array(a_demand, dtype=float)
            return a, model.inverse_dynamics(q, qd, a), False
    if not all(math.isfinite(x) for x in a.tolist()):  # pragma: no cover - M is positive definite
        raise FloatingPointError("velocity_loop_motion: the saturated solve gave a non-finite acceleration")
    return a, tau, True
