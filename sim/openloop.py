"""The planner on its own meter: the open loop of the thesis experiments, the tools and the FMU's
co-simulation, written once (pure: no I/O, no clock).

Every control tick: ``status = planner.step(max(budget, 0))``; an error, FINISHED or STOPPED
ends the run (that tick's setpoint stays in ``planner.out``); else the meter's energy of the
tick leaves the budget (the "model" meter: the planner's own ``energy_tick``), then a due
:class:`BudgetDrop` takes its fraction of what is left, then ``on_tick`` sees the tick. This is
the order of the thesis's §4.3.1 experiment (``sim/thesis.py``) and of ``ebplan sim``'s model
meter; the closed loop with a plant and the drives is ``sim/scenarios/runner.py``'s.

The planner may be anything with ``step(budget) -> int`` and an ``out`` carrying ``s``, ``sd``,
``v`` and ``energy_tick``: either timing, or a stepper that wraps the planner FMU (``fmu/cosim.py``) or
steps two implementations side by side (``tools/fmu_bench.py``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import numpy.typing as npt

from controller.planner import StepStatus

F64 = npt.NDArray[np.float64]


class OpenLoopOutput(Protocol):
    """What the loop reads of a tick's setpoint."""

    @property
    def s(self) -> float: ...

    @property
    def sd(self) -> float: ...

    @property
    def v(self) -> float: ...

    @property
    def energy_tick(self) -> float: ...


class Steppable(Protocol):
    """What the loop steps: a planner (``controller.planner.Timing``) or a stand-in for one."""

    def step(self, budget: float) -> int: ...

    @property
    def out(self) -> OpenLoopOutput: ...


@dataclass(frozen=True)
class BudgetDrop:
    """Once, when ``s`` reaches ``at_s`` (or the run's time reaches ``at_t_s``), the budget
    loses ``fraction`` of what is left (the thesis's §4.3.1: 20 % at ``s = 0.3``)."""

    fraction: float
    at_s: float | None = None
    at_t_s: float | None = None

    def __post_init__(self) -> None:
        if (self.at_s is None) == (self.at_t_s is None):
            raise ValueError("BudgetDrop: give exactly one of at_s and at_t_s")
        if not 0.0 <= self.fraction <= 1.0:
            raise ValueError(f"BudgetDrop.fraction: in [0, 1], got {self.fraction}")

    def due(self, s: float, t: float) -> bool:
        return s >= self.at_s if self.at_s is not None else t >= float(self.at_t_s or 0.0)


@dataclass(frozen=True)
class OpenLoopTick:
    """One tick as ``on_tick`` sees it, after the meter and the drop.

    ``k`` counts the ticks stepped (1 for the first), ``t_s = k · dt_s``; ``used`` is the meter's
    energy of the tick and ``energy_used`` of all ticks so far, ``budget`` what is left after it
    (and after a drop), ``dropped`` whether the drop happened at this tick."""

    k: int
    t_s: float
    status: int
    used: float
    energy_used: float
    budget: float
    dropped: bool


@dataclass
class OpenLoopRun:
    """How the run ended, and the recorded ticks (``record=True``; the ticks before the end).

    ``ticks`` counts every step, the last (ending) one included; ``status`` is that step's;
    ``budget_left`` the budget after the last metered tick; ``energy_used`` the meter's sum;
    ``drop_tick`` the tick of the drop (0: none) and ``v_before_drop`` the setpoint's ``v`` then."""

    status: int
    ticks: int
    budget_left: float
    energy_used: float
    drop_tick: int = 0
    v_before_drop: float = math.nan
    s: F64 = field(default_factory=lambda: np.zeros(0))
    sd: F64 = field(default_factory=lambda: np.zeros(0))
    v: F64 = field(default_factory=lambda: np.zeros(0))
    budget: F64 = field(default_factory=lambda: np.zeros(0))

    @property
    def ended(self) -> bool:
        """The planner stopped the run (error, FINISHED or STOPPED), not the tick limit."""
        return is_end(self.status)


def is_end(status: int) -> bool:
    """An error, FINISHED or STOPPED: the open loop steps no further."""
    return status < 0 or status in (StepStatus.FINISHED, StepStatus.STOPPED)


def run_open_loop(
    planner: Steppable,
    budget0: float,
    drop: BudgetDrop | None = None,
    *,
    dt_s: float = math.nan,
    max_ticks: int = 10_000_000,
    meter: Callable[[], float] | None = None,
    on_tick: Callable[[OpenLoopTick], None] | None = None,
    record: bool = False,
) -> OpenLoopRun:
    """Steps ``planner`` from its current state with ``budget0`` until it ends or ``max_ticks``.

    Args:
        planner: restarted by the caller (the loop steps it as it is).
        budget0: the budget at the first tick (the planner's units).
        drop: the one budget drop, if any (at ``t``: needs ``dt_s``).
        dt_s: the control period (the drop at ``t`` and ``OpenLoopTick.t_s``).
        max_ticks: steps at most.
        meter: the energy a tick used, called after each step that did not end the run; None:
            the planner's own ``out.energy_tick`` (the "model" meter).
        on_tick: called after each metered tick.
        record: keep ``s``, ``ṡ``, ``v`` and the budget of every metered tick in the result.
    """
    if drop is not None and drop.at_t_s is not None and not math.isfinite(dt_s):
        raise ValueError("run_open_loop: a budget drop at t needs dt_s")
    out = planner.out
    budget, used_total = float(budget0), 0.0
    pending = drop
    run = OpenLoopRun(status=int(StepStatus.OK), ticks=0, budget_left=budget, energy_used=0.0)
    s_rec: list[float] = []
    sd_rec: list[float] = []
    v_rec: list[float] = []
    b_rec: list[float] = []
    k = 0
    status = int(StepStatus.OK)
    while k < max_ticks:
        status = planner.step(max(budget, 0.0))
        k += 1
        if is_end(status):
            break
        used = out.energy_tick if meter is None else meter()
        budget -= used
        used_total += used
        t = k * dt_s
        dropped = False
        if pending is not None and pending.due(out.s, t):
            run.v_before_drop = out.v
            run.drop_tick = k
            budget *= 1.0 - pending.fraction
            pending, dropped = None, True
        if record:
            s_rec.append(out.s)
            sd_rec.append(out.sd)
            v_rec.append(out.v)
            b_rec.append(budget)
        if on_tick is not None:
            on_tick(OpenLoopTick(k, t, status, used, used_total, budget, dropped))
    run.status, run.ticks, run.budget_left, run.energy_used = status, k, budget, used_total
    if record:
        run.s, run.sd, run.v, run.budget = np.array(s_rec), np.array(sd_rec), np.array(v_rec), np.array(b_rec)
    return run


__all__ = ["BudgetDrop", "OpenLoopRun", "OpenLoopTick", "Steppable", "is_end", "run_open_loop"]
