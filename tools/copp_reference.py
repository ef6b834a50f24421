"""copp-py (TOPP-THU's COPP) on the planner's own path and robot: the offline reference solvers that
``ebplan bench --mode optimal`` times beside the optimal timing (issue 24).

TOPP2-RA: the time-optimal profile under the joint torque limits (reachability analysis; no energy);
TOPP3-LP: the time-optimal profile under the torque and a joint jerk limit, its jerk rows linearised
at the TOPP2 profile (one convexification pass, Clarabel). Both on the same uniform grid as the
planner (``N`` segments) with the path's derivatives from the planner's table. The ``bench`` extra.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from controller.extras import require

F64 = npt.NDArray[np.float64]


@dataclass
class CoppProblem:
    """The copp robot of a planner's path (stations, derivatives, torque limits) and its solvers."""

    s: F64
    robot: Any
    copp: Any
    setup_s: float

    def topp2_ra(self) -> tuple[float, F64]:
        """(solve seconds, a = ṡ² at the stations) of TOPP2-RA from rest to rest."""
        c = self.copp
        problem = c.solver.topp2_ra.Problem(self.robot.constraints, idx_s_interval=(0, self.s.size - 1))
        t0 = time.perf_counter()
        a = c.solver.topp2_ra.solve(problem, c.solver.topp2_ra.Options())
        return time.perf_counter() - t0, np.asarray(a)

    def topp3_lp(self, a_lin: F64) -> tuple[float, Any]:
        """(solve seconds incl. the linearisation, Profile3rd) of TOPP3-LP linearised at ``a_lin``."""
        c = self.copp
        t0 = time.perf_counter()
        problem = c.solver.topp3_lp.Problem(self.robot.constraints, np.maximum(a_lin, 1e-9), num_stationary_max=1)
        profile = c.solver.topp3_lp.solve(problem)
        return time.perf_counter() - t0, profile

    def time_of(self, a: F64) -> float:
        """Time to traverse the stations at ``a = ṡ²`` (constant s̈ per interval)."""
        r = np.sqrt(np.maximum(a, 0.0))
        return float(np.sum(2.0 * np.diff(self.s) / np.maximum(r[1:] + r[:-1], 1e-300)))

    def time3(self, profile: Any) -> float:
        t_final, _ = self.copp.interpolation.s_to_t_topp3(self.s, profile)
        return float(t_final)


def copp_problem(
    planner: Any, inverse_dynamics: Callable[[F64, F64, F64], F64], nodes: int, jerk: F64 | None = None
) -> CoppProblem:
    """The planner's path on ``nodes`` segments with its torque limits (and ``jerk`` [rad/s³], per joint)."""
    copp = require("copp_py", "ebplan bench --mode optimal (copp TOPP2-RA, TOPP3)")
    t0 = time.perf_counter()
    s = np.linspace(0.0, 1.0, nodes + 1)
    f = planner.path.values(s, order=3)
    n = planner.dim
    robot = copp.Robot(n, capacity=s.size, inverse_dynamics=inverse_dynamics)
    robot.append_s(s)
    robot.set_q(f[0], f[1], f[2], 0, dddq=f[3])
    tau = np.array([float(x) for x in planner.timing.tau_max])
    robot.add_torque_limits(tau, -tau, start_idx_s=0, length=s.size)
    if jerk is not None:
        robot.add_jerk_limits(jerk, -jerk, start_idx_s=0, length=s.size)
    return CoppProblem(s, robot, copp, time.perf_counter() - t0)
