"""Task-space paths mapped to joint space on the path grid (damped-least-squares IK).

The planner and its energy tables work on a joint path; a task-space path (end-effector
position along ``s``) is turned into one once, at start-up, by inverse kinematics at every grid
node, each node continuing from the previous solution.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from controller.planner import PathError, TabulatedPath
from controller.planner.paths import GeometricPath
from controller.robot.model import RobotModel


def joint_path_from_task(
    robot: RobotModel, task_path: GeometricPath, q_start: npt.ArrayLike, grid_n: int = 2049, tol: float = 1e-6
) -> tuple[TabulatedPath, float]:
    """Maps a task-space path to a tabulated joint path by IK on a grid.

    Damped least squares from ``q_start``, each node starting from the previous solution
    (continuity). Joint-space ``f', f'', f'''`` follow from ``J q' = p'`` and its derivatives,
    obtained here by differentiating the joint samples with a fourth-order scheme.

    Returns:
        (path, worst task residual).

    Raises:
        PathError: a node cannot be reached to ``tol`` (the path leaves the workspace).
    """
    s = np.linspace(0.0, 1.0, grid_n)
    targets = task_path.values(s, order=0)[0]
    q = np.asarray(q_start, dtype=float).copy()
    qs = np.empty((grid_n, robot.nq))
    worst = 0.0
    for i, p in enumerate(targets):
        q, residual = robot.inverse_kinematics(p, q)
        err = float(np.max(np.abs(residual)))
        worst = max(worst, err)
        if err > tol:
            raise PathError("path", f"task path leaves the workspace at s = {s[i]:.4f}: IK residual {err:.3g}")
        qs[i] = q
    h = s[1] - s[0]
    d1 = np.gradient(qs, h, axis=0, edge_order=2)
    d2 = np.gradient(d1, h, axis=0, edge_order=2)
    d3 = np.gradient(d2, h, axis=0, edge_order=2)
    return TabulatedPath(np.stack([qs, d1, d2, d3]), space="joint"), worst
