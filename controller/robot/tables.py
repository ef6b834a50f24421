"""Full-dynamics energy tables along a path, for the planner's ``dynamic`` energy model.

Along a fixed joint path ``q = f(s)`` the joint torque is affine in ``(s̈, ṡ², ṡ)``::

    τ(s) = m(s) s̈ + c(s) ṡ² + b(s) ṡ + g(s)
    m = M(q) f',   c = M(q) f'' + C(q, f') f',   b = B f',   g = G(q) + Tc σ(f')

(``M`` includes the rotor inertia Jm·G² as Pinocchio armature; ``B`` viscous and ``Tc``
Coulomb friction; ``σ`` the sign for ṡ > 0, smoothed as ``tanh(f'/ε)``). A robot whose friction
is smoothed by velocity (``coulomb_velocity = v_c > 0``: ``Tc tanh(q̇/v_c)``) keeps Coulomb out of
``g`` and hands ``Tc, v_c`` to the kernel, which adds ``Tc tanh(f' ṡ / v_c)`` per sample: at low
joint speeds (a joint reversing, a slow path) the smoothed friction is well below ``Tc``, and a
``sign`` model overstates the work the path needs. The three Pinocchio
RNEA calls per node are ``g = rnea(q, 0, 0)``, ``m = rnea(q, 0, f') − g`` and
``c = rnea(q, f', f'') − g`` (``C(q, q̇)q̇`` is quadratic in q̇). The s-derivatives the
kernel's Hermite interpolation and Newton's ∂J/∂v need come from central differences of the
same calls on the exact path.

Task-space paths are first mapped to joint space on the grid (:mod:`controller.robot.task_path`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from controller.planner import DynamicTables, PathError, TabulatedPath
from controller.planner.paths import GeometricPath
from controller.robot.model import RobotModel

F64 = npt.NDArray[np.float64]


@dataclass(frozen=True)
class MotorConstants:
    """Per-joint motor data for copper losses ``R (τ / (k_t G))²`` [W]."""

    resistance_ohm: tuple[float, ...]
    torque_constant_nm_per_a: tuple[float, ...]
    gear_ratio: tuple[float, ...]

    def copper_coefficients(self) -> F64:
        r = np.asarray(self.resistance_ohm, dtype=float)
        kt = np.asarray(self.torque_constant_nm_per_a, dtype=float)
        g = np.asarray(self.gear_ratio, dtype=float)
        if np.any(kt <= 0) or np.any(g <= 0) or np.any(r < 0):
            raise PathError("energy.motors", "need R >= 0, k_t > 0 and G > 0 per joint")
        return np.asarray(r / (kt * g) ** 2)


def _torque_terms(robot: RobotModel, q: F64, fp: F64, fpp: F64, coulomb_eps: F64 | None) -> F64:
    """Rows m, c, g, b at one node, shape (4, n); Coulomb in g unless ``coulomb_eps`` is None."""
    zero = np.zeros_like(q)
    g = robot.rnea(q, zero, zero)
    m = robot.rnea(q, zero, fp) - g
    c = robot.rnea(q, fp, fpp) - g
    b = robot.viscous * fp
    if coulomb_eps is not None:
        g = g + robot.coulomb * np.tanh(fp / coulomb_eps)
    return np.stack([m, c, g, b])


def dynamic_tables(
    robot: RobotModel,
    path: TabulatedPath,
    source: GeometricPath | None = None,
    copper: MotorConstants | None = None,
    regeneration: bool = False,
    regen_efficiency: float = 0.0,
    delta_s: float = 1e-6,
) -> DynamicTables:
    """Tables of ``m, m', c, c', g, g', b, b'`` on ``path``'s grid (joint-space path, n = nq).

    Args:
        path: the tabulated joint path the planner will use (its grid sets the table's).
        source: the exact path the table was made from (default: ``path``), for derivatives.
        copper, regeneration, regen_efficiency: options of the energy model.
        delta_s: half step of the central differences in s.
    """
    if path.space != "joint" or path.dim != robot.nq:
        raise PathError(
            "path", f"need a joint-space path of {robot.nq} components (map task paths with joint_path_from_task first)"
        )
    src = source or path
    grid = np.linspace(0.0, 1.0, path.grid_n)
    vals = src.values(np.clip(np.concatenate([grid - delta_s, grid, grid + delta_s]), 0.0, 1.0), order=2)
    scale = np.max(np.abs(vals[1]), axis=0) + 1e-12
    smoothed = robot.coulomb_velocity > 0.0 and bool(np.any(robot.coulomb > 0.0))
    eps = None if smoothed else 1e-3 * scale
    n, gn = robot.nq, path.grid_n
    terms = np.empty((3, gn, 4, n))
    for k in range(3):
        for i in range(gn):
            j = k * gn + i
            terms[k, i] = _torque_terms(robot, vals[0, j], vals[1, j], vals[2, j], eps)
    lo, mid, hi = terms
    # one-sided steps at the ends, where s ± δ was clipped to [0, 1]
    step = np.full(gn, 2 * delta_s)
    step[0] = step[-1] = delta_s
    deriv = (hi - lo) / step[:, None, None]
    table = np.empty((8, gn, n))
    for r in range(4):
        table[2 * r] = mid[:, r]
        table[2 * r + 1] = deriv[:, r]
    # table order m, m', c, c', g, g', b, b'
    return DynamicTables(
        table=table,
        copper=None if copper is None else copper.copper_coefficients(),
        regeneration=regeneration,
        regen_efficiency=regen_efficiency,
        coulomb=robot.coulomb if smoothed else None,
        coulomb_velocity=robot.coulomb_velocity if smoothed else 0.0,
    )


def path_torque(robot: RobotModel, path: GeometricPath, s: float, sd: float, sdd: float) -> F64:
    """Reference: the joint torque along ``path`` at ``(s, ṡ, s̈)`` by one inverse-dynamics call."""
    f = path.values([s], order=2)[:, 0, :]
    return robot.inverse_dynamics(f[0], f[1] * sd, f[2] * sd * sd + f[1] * sdd)
