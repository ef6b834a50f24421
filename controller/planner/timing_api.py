"""The one surface both timings present (``planner.timing``): :class:`Timing`.

The thesis timing (:class:`~controller.planner.Planner`) and the optimal timing
(:class:`~controller.planner.OptimalPlanner`) differ in what they decide (a pace ``v`` against
the least time under the limits) but not in what a caller does with them: restart at a budget,
step once per control tick, read the setpoint, check the run before it starts, write what it did
into the run record. Code outside the planner holds a :class:`Timing` and never asks which one
it is; mypy checks that both classes satisfy the Protocol (``controller/planner/__init__.py``).

:class:`RunPrediction` is what the guard's start check reads (``controller.service.guard``): the
run from rest at a budget, sampled at the control period, computed without touching the plan
the planner follows.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:  # annotations only: planner.py imports this module
    from .lifted import LiftedSystem
    from .paths import TabulatedPath
    from .planner import KernelBlock, Setpoint

F64 = npt.NDArray[np.float64]


@dataclass(frozen=True)
class RunPrediction:
    """A timing's own prediction of a run from rest at ``budget`` (planner units), one sample per
    control tick from ``s = 0`` (allocated; start-up only).

    Attributes:
        budget: the budget predicted for (planner units).
        v: the thesis timing: the ``v`` the budget leads to (offline planning, thesis chapter 3);
            the optimal timing: the plan's energy price λ.
        s, sd, sdd: path parameter (clipped at 1), ṡ and s̈ per tick, shape (m + 1,).
        reach_ticks: ticks to ``s = 1`` (None: not within the thesis's horizon table).
        dt_s: the control period.
        peak_torque_ratio: peak |τ| / τ_max of the plan (0: no torque limit; NaN: the timing
            predicts no torque, as the thesis timing).
    """

    budget: float
    v: float
    s: F64
    sd: F64
    sdd: F64
    reach_ticks: int | None
    dt_s: float
    peak_torque_ratio: float = math.nan

    @property
    def duration_s(self) -> float:
        """Predicted time to ``s = 1`` [s] (inf: beyond the horizon)."""
        return math.inf if self.reach_ticks is None else self.reach_ticks * self.dt_s

    @property
    def peak_path_speed_step(self) -> float:
        """The largest change of ṡ from one tick to the next [1/s]."""
        steps = np.abs(np.diff(self.sd))
        return float(np.max(steps)) if steps.size else 0.0

    def joint_peaks(self, joint_path: TabulatedPath) -> tuple[F64, F64]:
        """Peak ``|f'(s) ṡ|`` and ``|f''(s) ṡ² + f'(s) s̈|`` per joint along ``joint_path``
        [rad/s, rad/s²]."""
        f = joint_path.values(self.s, order=2)
        qd = f[1] * self.sd[:, None]
        qdd = f[2] * (self.sd**2)[:, None] + f[1] * self.sdd[:, None]
        return np.max(np.abs(qd), axis=0), np.max(np.abs(qdd), axis=0)


@runtime_checkable
class Timing(Protocol):
    """What the service, ``ebplan sim``, the tools and the FMU builder use of a planner.

    ``step`` and ``out`` are the hot loop (allocation-free, never raise); everything else
    allocates and belongs to start-up, the run record or analysis.
    """

    @property
    def out(self) -> Setpoint:
        """The setpoint buffers ``step`` rewrites (q, q̇, q̈ of the tick, s, ṡ, s̈, v, status)."""
        ...

    @property
    def finished(self) -> bool:
        """At rest at the end of the run (s = 1, or the optimal timing's planned stop)."""
        ...

    @property
    def dim(self) -> int: ...

    @property
    def tick(self) -> int:
        """Control ticks stepped since the last restart."""
        ...

    @property
    def v(self) -> float:
        """The scalar decision: the thesis's pace ``v``, the optimal timing's energy price λ."""
        ...

    @property
    def path(self) -> TabulatedPath: ...

    @property
    def lifted(self) -> LiftedSystem:
        """The lifted system; its ``dt_s`` is the control period."""
        ...

    def restart(self, budget: float, state: Sequence[float] | None = None) -> None:
        """Back to the start of the run at ``budget`` (planner units): the thesis timing at its
        ``v0`` from ``state`` (``(s, ṡ, s̈)``, default rest at 0), the optimal timing with its
        cold plan (from rest at ``s = 0`` only). Raises :class:`PlannerError` when it cannot
        (a short budget under policy refuse: :class:`ShortBudgetError`)."""
        ...

    def step(self, budget: float) -> int:
        """One control tick with the remaining ``budget``; a :class:`StepStatus` code."""
        ...

    def predict_run(self, budget: float) -> RunPrediction:
        """The run from rest at ``budget``, without changing the plan being followed. Raises
        :class:`PlannerError` when no run can be predicted at this budget."""
        ...

    def summary(self) -> dict[str, Any]:
        """The run record's entries of the timing: ``timing``, ``budget_unit`` and the timing's
        own (the optimal timing: ``optimal``); strict-JSON-able after ``jsonable``."""
        ...

    def status_text(self) -> str:
        """The planner's state in words for the status telemetry ("" when there is nothing to say)."""
        ...

    def path_jerk(self) -> float:
        """s⃛ at the last setpoint, for a plant that extends the setpoint to third order."""
        ...

    def kernel_block(self) -> KernelBlock:
        """The parameter block and tables the C kernel runs on (the FMU builder exports it)."""
        ...

    def with_params(self) -> Timing:
        """A fresh twin at the run's start: same path, tables and settings."""
        ...


def budget_unit_of(energy_unit: str) -> str:
    """The run record's ``budget_unit`` for a kernel block's ``energy_unit``."""
    return "J" if energy_unit == "J" else "planner unit"


__all__ = ["RunPrediction", "Timing", "budget_unit_of"]
