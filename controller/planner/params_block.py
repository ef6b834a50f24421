"""Filling the kernel's parameter block (``ebp_params``), shared by both timings.

:class:`~controller.planner.planner.Planner` (the thesis timing) and
:class:`~controller.planner.optimal.OptimalPlanner` hand the same C struct to the same kernel:
the scalar settings of the planner, the lifted system, the path table and the full-dynamics
tables with their energy options. What they share is filled here, once; each adds its own
(the horizon tables and v bounds of the thesis timing, the limits of the optimal one).
"""

from __future__ import annotations

import ctypes
import math
from typing import Protocol

import numpy as np
import numpy.typing as npt

from .errors import KernelBuildError, PlannerParameterError
from .layout import LAYOUT
from .lifted import LiftedSystem

F64 = npt.NDArray[np.float64]

SUMS = LAYOUT.group("energy_sum").labels()
RULES = LAYOUT.group("update_rule").labels()
DERIVS = LAYOUT.group("derivative").labels()
MODELS = LAYOUT.group("energy_model").labels()
DYN_ROWS = LAYOUT.constant("EBP_DYN_ROWS")


def require(cond: bool, parameter: str, message: str) -> None:
    """A parameter the kernel would refuse: :class:`PlannerParameterError` naming it."""
    if not cond:
        raise PlannerParameterError(parameter, message)


def attach(tables: dict[str, F64 | None], raw: ctypes.Structure, name: str, table: npt.ArrayLike) -> None:
    """Owns ``table`` as the kernel's ``name`` table (C-contiguous float64, kept alive in
    ``tables``) and points ``raw`` at it, after checking its shape against layout.py."""
    arr = np.ascontiguousarray(table, dtype=np.float64)
    ints = {f.name: int(getattr(raw, f.name)) for f in LAYOUT.params.fields if f.ctype == "int32_t"}
    shape = LAYOUT.table_shape(name, ints)
    if arr.shape != shape:  # a bug of the calling module, not of its caller: the layout is the contract
        raise KernelBuildError(f"ebp_params.{name}: table of shape {arr.shape}, layout.py says {shape}")
    tables[name] = arr
    setattr(raw, name, arr.ctypes.data)


class PlannerSettings(Protocol):
    """What :func:`fill_settings` reads (:class:`~controller.planner.planner.PlannerParams`)."""

    @property
    def energy_sum(self) -> str: ...
    @property
    def update(self) -> str: ...
    @property
    def derivative(self) -> str: ...
    @property
    def armijo(self) -> bool: ...
    @property
    def armijo_max_backtracks(self) -> int: ...
    @property
    def predict_every(self) -> int: ...
    @property
    def freeze_ticks(self) -> int: ...
    @property
    def mu(self) -> float: ...
    @property
    def armijo_delta(self) -> float: ...
    @property
    def armijo_sigma(self) -> float: ...


def fill_settings(raw: ctypes.Structure, p: PlannerSettings, lifted: LiftedSystem, dim: int, grid_n: int) -> None:
    """The scalar settings both timings carry: dimensions, the update rule and its Armijo
    search, the prediction rate, the control period and the lifted system's ``A_d, B_d``
    (the energy model starts linearized; the dynamic tables switch it)."""
    raw.dim = dim
    raw.grid_n = grid_n
    raw.energy_sum = SUMS[p.energy_sum]
    raw.update_rule = RULES[p.update]
    raw.derivative = DERIVS[p.derivative]
    raw.armijo = int(p.armijo)
    raw.armijo_max_backtracks = p.armijo_max_backtracks
    raw.predict_every = p.predict_every
    raw.freeze_ticks = p.freeze_ticks
    raw.energy_model = MODELS["linearized"]
    raw.dt = lifted.dt_s
    raw.mu = p.mu
    raw.armijo_delta = p.armijo_delta
    raw.armijo_sigma = p.armijo_sigma
    raw.ad[:] = [float(x) for x in lifted.ad.reshape(-1)]
    raw.bd[:] = [float(x) for x in lifted.bd]


def attach_dynamic_table(
    tables: dict[str, F64 | None], raw: ctypes.Structure, table: npt.ArrayLike, dim: int, grid_n: int
) -> None:
    """The full-dynamics torque tables ``(EBP_DYN_ROWS, grid_n, dim)``, checked and attached."""
    tab = np.asarray(table, dtype=float)
    require(
        tab.shape == (DYN_ROWS, grid_n, dim),
        "energy.dynamic",
        f"tables need shape ({DYN_ROWS}, {grid_n}, {dim}), got {tab.shape}",
    )
    require(bool(np.all(np.isfinite(tab))), "energy.dynamic", "non-finite torque table entry")
    attach(tables, raw, "dyn", tab.transpose(1, 0, 2))


def apply_energy_options(
    tables: dict[str, F64 | None],
    raw: ctypes.Structure,
    regeneration: bool,
    regen_efficiency: float,
    copper: npt.ArrayLike | None,
    dim: int,
) -> None:
    """The dynamic model's energy options: regeneration at an efficiency, copper losses."""
    require(0.0 <= regen_efficiency <= 1.0, "energy.regen_efficiency", f"in [0, 1], got {regen_efficiency}")
    raw.regeneration = int(regeneration)
    raw.regen_efficiency = regen_efficiency
    if copper is not None:
        cu = np.ascontiguousarray(copper, dtype=float)
        require(cu.shape == (dim,) and bool(np.all(cu >= 0)), "energy.copper", f"need {dim} non-negative coefficients")
        attach(tables, raw, "copper", cu)


def apply_coulomb(
    tables: dict[str, F64 | None], raw: ctypes.Structure, coulomb: npt.ArrayLike, velocity: float, dim: int
) -> None:
    """Coulomb friction smoothed by velocity, ``T_c tanh(f′ṡ / v_c)``."""
    tc = np.ascontiguousarray(coulomb, dtype=float)
    require(
        tc.shape == (dim,) and bool(np.all(np.isfinite(tc) & (tc >= 0))),
        "energy.coulomb",
        f"need {dim} finite non-negative Coulomb torques",
    )
    require(
        math.isfinite(velocity) and velocity > 0.0,
        "energy.coulomb_velocity",
        f"must be positive with coulomb set, got {velocity}",
    )
    attach(tables, raw, "coulomb", tc)
    raw.coulomb_velocity = velocity
