"""The thesis's planner-level experiments, with its printed parameters (pure: no I/O, no clock).

- ``one_joint_examples``: §3.3 examples 1–3 (offline planning on ``f(s) = s·q_f``).
- ``rr_planar_planner``: §4.3.1 with the planner closed on its own energy model (the budget
  meter "model": the remaining budget is the initial one minus the per-sample energy of the
  ticks executed), the 20 % drop of the remaining budget when ``s`` reaches 0.3
  (``sim.openloop``).

Decisions on the thesis's gaps (documented in docs/thesis-decisions.md):
- one-joint: the thesis prints neither ``q_f`` nor the sampling period of chapter 3. The ratio
  J(v=1e4)/J(v=1e3) ≈ 4.95 does not depend on Δt, and with Δt = 1 ms, ``q_f = 30 rad`` gives
  J(1000) = 2.61e5, the value of the thesis's Fig. 3.1 ("starts in 2.6e5"). Example 2's first
  error is then −5595 (thesis −6068).
- Newton's ∂J/∂v in examples 1–3 is the thesis's mapping with the horizon held
  (``derivative = "fixed-horizon"``); from rest on a line it equals ``J/v`` (§3.3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controller.planner import (
    LiftedSystem,
    LinePath,
    Planner,
    PlannerParams,
    SinusoidPath,
    SinusoidTerm,
    thesis_system,
)
from controller.planner.offline import OfflinePlan, plan_offline
from sim.openloop import BudgetDrop, run_open_loop

ONE_JOINT_QF = 30.0
ONE_JOINT_DT = 1e-3


def one_joint_planner(mu: float, armijo: bool, dt_s: float = ONE_JOINT_DT, q_f: float = ONE_JOINT_QF) -> Planner:
    """The §3.3 setting: ``a = 3e-4``, line path ``s·q_f``, per-sample energy, thesis Newton."""
    a_z, b_z = thesis_system(3e-4)
    lifted = LiftedSystem(a_z, b_z, dt_s, round(60.0 / dt_s))
    params = PlannerParams(
        mu=mu, update="newton", derivative="fixed-horizon", armijo=armijo, energy_sum="per-sample", v_min=1.01
    )
    return Planner(LinePath([0.0], [q_f]), lifted, params, v0=1000.0)


def one_joint_examples() -> dict[str, OfflinePlan]:
    """Example 1 (μ = 1, J̃_B = 1.3e5, v0 = 1000), 2 (μ = 2, J̃_B = 1.3e6, v0 = 1e4), 3 (2 + Armijo)."""
    ex1 = plan_offline(one_joint_planner(1.0, armijo=False), 1.3e5, 1000.0, tol=1e-9, max_iterations=10)
    ex2 = plan_offline(one_joint_planner(2.0, armijo=False), 1.3e6, 1e4, tol=1e-9, max_iterations=10)
    ex3 = plan_offline(one_joint_planner(2.0, armijo=True), 1.3e6, 1e4, tol=1e-9, max_iterations=10)
    return {"example-1": ex1, "example-2": ex2, "example-3": ex3}


def rr_planar_path() -> SinusoidPath:
    """Ten turns of the unit circle in the (q1, q2) plane: ``[sin 20πs, cos 20πs]``."""
    w = 20.0 * math.pi
    return SinusoidPath([0.0, 0.0], [SinusoidTerm(0, 1.0, w), SinusoidTerm(1, 1.0, w, kind="cos")])


@dataclass(frozen=True)
class PlannerRun:
    """Trace of a planner-only run: one entry per control tick."""

    t: list[float]
    s: list[float]
    v: list[float]
    budget: list[float]
    status: int
    v_before_drop: float
    v_after_drop: float
    budget_left: float
    duration_s: float


def rr_planar_planner(
    v0: float,
    update: str = "fixed-gain",
    mu: float = 1e-5,
    energy_sum: str = "per-sample",
    budget0: float = 2e5,
    drop_at_s: float = 0.3,
    drop_fraction: float = 0.2,
    armijo: bool = False,
) -> PlannerRun:
    """§4.3.1 printed parameters: Δt = 0.01, predictions every tick, a = 3e-4, μ = 1e-5."""
    a_z, b_z = thesis_system(3e-4)
    lifted = LiftedSystem(a_z, b_z, 0.01, 60_000)
    params = PlannerParams(mu=mu, update=update, energy_sum=energy_sum, armijo=armijo)  # type: ignore[arg-type]
    planner = Planner(rr_planar_path(), lifted, params, v0=v0)
    run = run_open_loop(planner, budget0, BudgetDrop(drop_fraction, at_s=drop_at_s), record=True)
    t = [k * lifted.dt_s for k in range(1, run.s.size + 1)]
    v = run.v.tolist()
    return PlannerRun(
        t=t,
        s=run.s.tolist(),
        v=v,
        budget=run.budget.tolist(),
        status=run.status,
        v_before_drop=run.v_before_drop,
        v_after_drop=v[-1] if v else math.nan,
        budget_left=run.budget_left,
        duration_s=t[-1] if t else 0.0,
    )
