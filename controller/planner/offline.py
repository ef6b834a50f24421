"""Offline planning (thesis chapter 3): iterate the update of ``v`` on the whole path before moving.

Every iteration predicts the energy of the whole path from rest with the current ``v`` and
applies one update (fixed-gain or Newton, with or without Armijo), until ``|e|`` falls below a
tolerance. Examples 1–3 of §3.3 run through this function (see ``sim/thesis.py``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from .planner import Planner, Prediction


@dataclass(frozen=True)
class OfflinePlan:
    """History of an offline planning run; ``errors[k]`` and ``v[k]`` are before update k."""

    v: list[float]
    errors: list[float]
    energies: list[float]
    converged: bool
    v_final: float
    predictions: list[Prediction]


def plan_offline(
    planner: Planner,
    budget: float,
    v0: float,
    tol: float = 1e-6,
    max_iterations: int = 50,
    z0: Sequence[float] = (0.0, 0.0, 0.0),
) -> OfflinePlan:
    """Iterates ``v`` at the fixed start state ``z0`` until ``|e| <= tol·budget``."""
    v = float(v0)
    vs: list[float] = []
    errors: list[float] = []
    energies: list[float] = []
    preds: list[Prediction] = []
    converged = False
    for _ in range(max_iterations):
        v_new, pred = planner.update(budget, v, z0)
        vs.append(v)
        errors.append(pred.e)
        energies.append(pred.J)
        preds.append(pred)
        if abs(pred.e) <= tol * max(budget, 1e-300):
            converged = True
            break
        v = v_new
    return OfflinePlan(v=vs, errors=errors, energies=energies, converged=converged, v_final=v, predictions=preds)
