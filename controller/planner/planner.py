"""The RHPC-Newton planner (thesis Algorithm 1 / 2, Remark 7): setpoints every control tick, a
prediction and an update of ``v`` every ``predict_every`` ticks, the remaining budget given by
the caller.

``Planner.__init__`` validates everything and allocates every buffer; ``Planner.step()`` calls
the C kernel on those buffers, allocates nothing, never raises and never emits NaN or inf: bad
input returns a negative :class:`StepStatus` with a safe setpoint (last good position, at rest).
"""

from __future__ import annotations

import ctypes
import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from enum import IntEnum, IntFlag
from types import MappingProxyType
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from . import _binding
from . import params_block as pb
from .errors import KernelBuildError, PlannerParameterError
from .layout import LAYOUT, LayoutError, check_members
from .lifted import LiftedSystem
from .paths import GeometricPath, TabulatedPath
from .timing_api import RunPrediction, budget_unit_of

F64 = npt.NDArray[np.float64]

UpdateRule = Literal["fixed-gain", "newton"]
EnergySum = Literal["per-sample", "integral"]
Derivative = Literal["total", "fixed-horizon"]


class StepStatus(IntEnum):
    """Return codes of ``step()``: ≥ 0 a valid setpoint, < 0 an error with a safe setpoint.

    The ``EBP_*`` status codes of layout.py (checked at import)."""

    OK = 0
    PREDICTED = 1
    FINISHED = 2
    STOPPED = 3
    ERR_INVALID_BUDGET = -1
    ERR_INVALID_STATE = -2
    ERR_NUMERIC = -3
    ERR_INVALID_PARAMS = -4
    ERR_SHORT_BUDGET = -5


class StepFlags(IntFlag):
    """Conditions reported beside the status (``Setpoint.flags``): the ``EBP_FLAG_*`` bits of
    layout.py (checked at import), and ``NONE``."""

    NONE = 0
    HORIZON_TRUNCATED = 0x01
    ARMIJO_REJECTED = 0x02
    V_AT_MIN = 0x04
    V_AT_MAX = 0x08
    BAD_DERIVATIVE = 0x10
    FROZEN = 0x20
    SECANT = 0x40


def _check_enums() -> None:
    try:
        check_members("StepStatus", {k: int(m) for k, m in StepStatus.__members__.items()}, LAYOUT.group("status"))
        check_members(
            "StepFlags", {k: int(m) for k, m in StepFlags.__members__.items()}, LAYOUT.group("flags"), extra=("NONE",)
        )
    except LayoutError as exc:
        raise KernelBuildError(str(exc)) from exc


_check_enums()

_SUMS = pb.SUMS
_RULES = pb.RULES
_DERIVS = pb.DERIVS
_MODELS = pb.MODELS


@dataclass(frozen=True)
class PlannerParams:
    """Plain settings of the planner (the pydantic config maps onto this).

    Attributes:
        mu: step gain; fixed-gain: [v per energy unit] (thesis 1e-8 … 1), newton: dimensionless
            (1 = a full Newton step, scale-free).
        update: "newton" (eq. 3.3 / 3.25) or "fixed-gain" (eq. 4.5 / 3.29).
        derivative: newton's ∂J/∂v: "total" (the horizon end moves with v) or "fixed-horizon"
            (m held: the mapping of thesis §3.3, which is J/v from rest on a line path).
        energy_sum: "per-sample" (eq. 4.2 as printed) or "integral" (Σ ṡ E Δt, eq. 3.21).
        armijo: backtracking on the predicted error (eq. 3.27-3.28) with ``armijo_delta``,
            ``armijo_sigma`` and at most ``armijo_max_backtracks`` halvings.
        v_min, v_max: bounds on v; v_min defaults to 1.001/K_dc (s still tends past 1).
        predict_every: a prediction every N control ticks (thesis: 1 at 100 Hz, 10 at 50/5 Hz).
        stride_nodes: 0 = exact prediction over every sample; P > 0 = about P quadrature nodes
            over the horizon (the strided mode; see ``ebplan bench`` for its accuracy).
        freeze_ticks: hold v once the predicted horizon is shorter than this many ticks (the
            terminal phase, where e/(∂J/∂v) is ill-conditioned and a measured budget lags the
            motion); 0 = never (the thesis).
    """

    mu: float
    update: UpdateRule = "newton"
    derivative: Derivative = "total"
    energy_sum: EnergySum = "per-sample"
    armijo: bool = True
    armijo_delta: float = 1e-4
    armijo_sigma: float = 0.5
    armijo_max_backtracks: int = 12
    v_min: float | None = None
    v_max: float = 1e9
    predict_every: int = 1
    stride_nodes: int = 0
    freeze_ticks: int = 0


@dataclass(frozen=True)
class DynamicTables:
    """Full-dynamics energy tables along the path (``τ = m s̈ + c ṡ² + b ṡ + g``), shape (8, G, n)
    (8: ``EBP_DYN_ROWS`` of layout.py).

    Rows: m, m', c, c', g, g', b, b' (primes are d/ds) on the same grid as the path table;
    ``b`` is viscous friction along the path, ``g`` gravity plus Coulomb friction (for ṡ > 0).
    ``copper``: per-joint R/(k_t G)² [W/(N·m)²] or None; ``regeneration``: recover
    ``regen_efficiency`` of negative power instead of paying |P|. ``coulomb``: per-joint Coulomb
    torque Tc [N·m] added as ``Tc tanh(f' ṡ / coulomb_velocity)`` (the plant's smoothed friction,
    which matters at low joint speeds); the ``g`` rows then hold no Coulomb term.
    """

    table: F64
    copper: F64 | None = None
    regeneration: bool = False
    regen_efficiency: float = 0.0
    coulomb: F64 | None = None
    coulomb_velocity: float = 0.0


@dataclass(frozen=True)
class Prediction:
    """One horizon evaluation (an allocated copy, for analysis and tests)."""

    J: float
    dJ: float
    e: float
    mu: float
    m: int
    flags: StepFlags
    evaluations: int


@dataclass
class Setpoint:
    """The planner's output buffers (views on the kernel's output, rewritten by every step).

    ``q, qd, qdd`` have shape (dim,): f(s), f'(s)ṡ, f''(s)ṡ² + f'(s)s̈ (joint or task space).
    """

    raw: ctypes.Structure  # _binding.Output
    dim: int
    q: F64 = field(init=False)
    qd: F64 = field(init=False)
    qdd: F64 = field(init=False)

    def __post_init__(self) -> None:
        self.q = np.ctypeslib.as_array(self.raw.q)[: self.dim]
        self.qd = np.ctypeslib.as_array(self.raw.qd)[: self.dim]
        self.qdd = np.ctypeslib.as_array(self.raw.qdd)[: self.dim]

    @property
    def s(self) -> float:
        return float(self.raw.s)

    @property
    def sd(self) -> float:
        return float(self.raw.sd)

    @property
    def sdd(self) -> float:
        return float(self.raw.sdd)

    @property
    def v(self) -> float:
        return float(self.raw.v)

    @property
    def energy_tick(self) -> float:
        """Energy this tick counts for in the planner's own model (the "model" budget meter)."""
        return float(self.raw.energy_tick)

    @property
    def status(self) -> StepStatus:
        return StepStatus(self.raw.status)

    @property
    def flags(self) -> StepFlags:
        return StepFlags(self.raw.flags)

    def prediction(self) -> Prediction:
        return _prediction(self.raw.pred)


ParamValue = int | float | tuple[float, ...]


@dataclass(frozen=True, eq=False)
class KernelBlock:
    """What the C kernel runs on, exported (``Planner.kernel_block()``) for the FMU builder and
    benchmarks: a read-only snapshot, by the names of layout.py / docs/kernel-abi.md.

    Attributes:
        params: every ``key`` field of ``ebp_params`` (the FMU's params.txt keys), by its dotted
            path (``mu``; ``topt.v_max`` in a struct of keys): ``int`` for ``int32_t``, ``float``
            for ``double``, a tuple of floats for arrays (``ad``, ``bd``).
        tables: every table field of ``ebp_params`` (``path``, ``phi``, ``gamma``, ``dyn``,
            ``copper``, ``coulomb``): a read-only C-contiguous float64 array of the shape its rule
            in layout.py gives, or None where the kernel sees NULL.
        v: the planner's current decision variable (the FMU's ``v0``).
        space: "joint" or "task": the space of the path (q_d are joint angles in rad, or task
            entries in the path's own units).
        energy_unit: "J" (dynamic model: joules) or "EU" (the linearized model's energy unit).
        kernel_version: the kernel's ``EBP_KERNEL_VERSION`` (checked against the loaded library).
        kernel_digest: digest of the kernel sources and compiler flags (``kernel_sources()``).
    """

    params: Mapping[str, ParamValue]
    tables: Mapping[str, F64 | None]
    v: float
    space: str
    energy_unit: str
    kernel_version: int
    kernel_digest: str

    def int_param(self, name: str) -> int:
        value = self.params[name]
        if not isinstance(value, int):
            raise TypeError(f"ebp_params.{name} is not an integer field")
        return value

    def float_param(self, name: str) -> float:
        value = self.params[name]
        if not isinstance(value, float):
            raise TypeError(f"ebp_params.{name} is not a double field")
        return value

    def array_param(self, name: str) -> tuple[float, ...]:
        value = self.params[name]
        if not isinstance(value, tuple):
            raise TypeError(f"ebp_params.{name} is not an array field")
        return value


def kernel_sources() -> dict[str, bytes]:
    """The kernel's C sources by file name (``kernel.c``, ``kernel.h``, ``kernel_abi.h``): what
    an exporter compiles with ``layout.KERNEL_CFLAGS`` to run the same numerics."""
    return {p.name: p.read_bytes() for p in _binding.SOURCES}


class PredictionProbe:
    """Raw kernel calls at a fixed lifted state, for benchmarks (``Planner.prediction_probe()``).

    ``predict(v)`` and ``update(v, budget)`` call ``ebp_predict`` / ``ebp_update`` directly on
    preallocated buffers (no Python copy of the result); read ``J``, ``dJ``, ``m`` or
    ``result()`` afterwards. ``m_hint``: the expected horizon length (0: none).
    """

    def __init__(self, planner: Planner, z: Sequence[float], m_hint: int) -> None:
        self._planner = planner  # keeps the parameter block and its tables alive
        self._z = (ctypes.c_double * 3)(*[float(x) for x in z])
        self._out = _binding.Prediction()
        self._v = ctypes.c_double(0.0)
        self._vref = ctypes.byref(self._v)
        self._pp, self._pz, self._po = planner._pp, ctypes.addressof(self._z), ctypes.addressof(self._out)
        self._hint = int(m_hint)
        self._predict = planner._lib.ebp_predict
        self._update = planner._lib.ebp_update

    def predict(self, v: float) -> None:
        """Energy of the remaining path and dJ/dv with ``v`` held (into ``J``, ``dJ``, ``m``)."""
        self._predict(self._pp, self._pz, v, self._hint, self._po)

    def update(self, v: float, budget: float) -> float:
        """One update of ``v`` (prediction, rule, Armijo, bounds); returns the new ``v``."""
        self._v.value = v
        self._update(self._pp, self._pz, self._vref, budget, self._hint, self._po)
        return float(self._v.value)

    @property
    def J(self) -> float:  # noqa: N802 - the thesis notation, as Prediction.J
        return float(self._out.J)

    @property
    def dJ(self) -> float:  # noqa: N802
        return float(self._out.dJ)

    @property
    def m(self) -> int:
        return int(self._out.m)

    def result(self) -> Prediction:
        """The last call's prediction (an allocated copy)."""
        return _prediction(self._out)


def _prediction(p: ctypes.Structure) -> Prediction:
    return Prediction(J=p.J, dJ=p.dJ, e=p.e, mu=p.mu, m=p.m, flags=StepFlags(p.flags), evaluations=p.evaluations)


_require = pb.require


class Planner:
    """The receding-horizon planner on a tabulated path.

    Args:
        path: any :class:`GeometricPath`; it is tabulated once (``grid_n`` nodes, default adaptive).
        lifted: the discretized lifted system; its ``dt_s`` is the control period.
        params: update rule, gains, bounds, rates.
        v0: initial decision variable.
        dynamic: full-dynamics tables (energy_model "dynamic"); None = linearized model.
    """

    def __init__(
        self,
        path: GeometricPath,
        lifted: LiftedSystem,
        params: PlannerParams,
        v0: float,
        dynamic: DynamicTables | None = None,
        grid_n: int | None = None,
    ) -> None:
        lib = _binding.library()
        self._lib = lib
        self.params = params
        self.lifted = lifted
        self.path: TabulatedPath = path.tabulate(grid_n)
        dim = self.path.dim
        _require(1 <= dim <= _binding.MAX_DIM, "path", f"dimension {dim} not in [1, {_binding.MAX_DIM}]")
        p = params
        _require(math.isfinite(p.mu) and p.mu > 0, "planner.mu", f"must be positive, got {p.mu}")
        _require(p.update in _RULES, "planner.update", f"one of {list(_RULES)}, got {p.update!r}")
        _require(p.energy_sum in _SUMS, "planner.energy_sum", f"one of {list(_SUMS)}, got {p.energy_sum!r}")
        _require(p.derivative in _DERIVS, "planner.derivative", f"one of {list(_DERIVS)}, got {p.derivative!r}")
        _require(0.0 < p.armijo_sigma < 1.0, "planner.armijo_sigma", f"in (0, 1), got {p.armijo_sigma}")
        _require(
            p.armijo_delta >= 0.0 and math.isfinite(p.armijo_delta),
            "planner.armijo_delta",
            f"must be >= 0, got {p.armijo_delta}",
        )
        _require(
            isinstance(p.armijo_max_backtracks, int) and 0 <= p.armijo_max_backtracks <= 60,
            "planner.armijo_max_backtracks",
            f"in [0, 60], got {p.armijo_max_backtracks}",
        )
        _require(
            isinstance(p.predict_every, int) and p.predict_every >= 1,
            "planner.predict_every",
            f"must be an integer >= 1, got {p.predict_every}",
        )
        _require(
            isinstance(p.stride_nodes, int) and p.stride_nodes >= 0,
            "planner.stride_nodes",
            f"must be an integer >= 0, got {p.stride_nodes}",
        )
        _require(
            isinstance(p.freeze_ticks, int) and p.freeze_ticks >= 0,
            "planner.freeze_ticks",
            f"must be an integer >= 0, got {p.freeze_ticks}",
        )
        v_min = 1.001 * lifted.v_reach if p.v_min is None else p.v_min
        _require(
            math.isfinite(v_min) and v_min * lifted.dc_gain > 1.0,
            "planner.v_min",
            f"must exceed 1/K_dc = {lifted.v_reach:.6g} so that s reaches 1, got {v_min}",
        )
        _require(
            math.isfinite(p.v_max) and p.v_max > v_min,
            "planner.v_max",
            f"must be finite and above v_min = {v_min:.6g}, got {p.v_max}",
        )
        self.v_min, self.v_max = float(v_min), float(p.v_max)

        self._dynamic = dynamic
        # Owned, C-contiguous tables the kernel reads through raw pointers, by layout name
        # (None: NULL); _attach checks each against its shape rule in layout.py.
        self._tables: dict[str, F64 | None] = {f.name: None for f, _ in LAYOUT.tables()}

        raw = _binding.Params()
        pb.fill_settings(raw, p, lifted, dim, self.path.grid_n)
        raw.horizon_max = lifted.horizon_max
        raw.stride_nodes = p.stride_nodes
        raw.v_min = self.v_min
        raw.v_max = self.v_max
        self._attach(raw, "path", self.path.kernel_layout())
        self._attach(raw, "phi", lifted.phi.reshape(-1, 9))
        self._attach(raw, "gamma", lifted.gamma)
        if dynamic is not None:
            _require(
                p.energy_sum == "integral",
                "planner.energy_sum",
                'the dynamic model predicts joules: use energy_sum = "integral"',
            )
            pb.attach_dynamic_table(self._tables, raw, dynamic.table, dim, self.path.grid_n)
            raw.energy_model = _MODELS["dynamic"]
            pb.apply_energy_options(
                self._tables, raw, dynamic.regeneration, dynamic.regen_efficiency, dynamic.copper, dim
            )
            if dynamic.coulomb is not None:
                pb.apply_coulomb(self._tables, raw, dynamic.coulomb, dynamic.coulomb_velocity, dim)
        rc = lib.ebp_check_params(ctypes.byref(raw))
        _require(rc == 0, "planner", "the kernel rejected the parameter block")
        self._raw = raw
        self._state = _binding.State()
        self._output = _binding.Output()
        self.out = Setpoint(self._output, dim)
        # Raw addresses for the inspection calls (argtypes declared) ...
        self._pp = ctypes.addressof(self._raw)
        self._sp = ctypes.addressof(self._state)
        self._op = ctypes.addressof(self._output)
        # ... and, for step(), prebuilt ctypes arguments and a foreign function without argtypes:
        # with argtypes, ctypes builds a converted argument object per int/float on every call
        # (~300 B of transient allocations); with ready ctypes objects it converts nothing.
        self._ref_p = ctypes.byref(self._raw)
        self._ref_s = ctypes.byref(self._state)
        self._ref_o = ctypes.byref(self._output)
        self._budget = ctypes.c_double(0.0)
        self._step_fn = ctypes.CFUNCTYPE(ctypes.c_int32)(("ebp_step", lib))
        self._z0 = (ctypes.c_double * 3)()
        self.v0 = float(v0)  #: where restart() starts v
        self.reset(v0)

    def _attach(self, raw: ctypes.Structure, name: str, table: npt.ArrayLike) -> None:
        """Owns ``table`` as the kernel's ``name`` table and points ``raw`` at it (params_block.attach)."""
        pb.attach(self._tables, raw, name, table)

    # ---- control ------------------------------------------------------------------------
    def reset(self, v0: float, z0: Sequence[float] = (0.0, 0.0, 0.0)) -> StepStatus:
        """Restarts the run at ``z0`` with ``v0`` (v clamped to its bounds).

        A non-finite ``v0`` or ``z0`` leaves the planner as it was and returns ERR_INVALID_STATE.
        """
        v = min(max(float(v0), self.v_min), self.v_max) if math.isfinite(v0) else math.nan
        self._z0[:] = [float(x) for x in z0]
        rc = self._lib.ebp_reset(self._pp, self._sp, self._z0, v)
        return StepStatus(rc)

    def step(self, budget: float) -> int:
        """One control tick with the remaining ``budget`` (planner units). Returns a StepStatus code.

        Writes the setpoint into ``self.out``. Allocation-free; never raises for bad numbers.
        """
        self._budget.value = budget
        return self._step_fn(self._ref_p, self._ref_s, self._budget, self._ref_o)  # type: ignore[no-any-return]

    def restart(self, budget: float, state: Sequence[float] | None = None) -> None:
        """Back to the start of a run (:class:`~controller.planner.Timing`): ``v`` at ``v0`` (the
        constructor's), the lifted state at ``state`` (default rest at ``s = 0``). The thesis timing
        starts the same at any budget (the budget enters at the first step); ``budget`` is checked
        only. Raises :class:`PlannerParameterError` for a non-finite budget or state."""
        _require(math.isfinite(budget) and budget >= 0.0, "budget", f"must be finite and >= 0, got {budget}")
        z0 = (0.0, 0.0, 0.0) if state is None else state
        if self.reset(self.v0, z0) < 0:
            raise PlannerParameterError("state", f"cannot restart from {list(z0)} (not finite)")

    # ---- inspection (allocating; not for the hot loop) ----------------------------------
    @property
    def v(self) -> float:
        return float(self._state.v)

    @property
    def z(self) -> F64:
        return np.array(self._state.z[:])

    @property
    def tick(self) -> int:
        return int(self._state.tick)

    @property
    def finished(self) -> bool:
        return bool(self._state.finished)

    @property
    def dim(self) -> int:
        return self.path.dim

    def predict(self, v: float | None = None, z: Sequence[float] | None = None) -> Prediction:
        """Energy of the remaining path from ``z`` (default: current) with ``v`` held."""
        zz = (ctypes.c_double * 3)(*(self._state.z[:] if z is None else [float(x) for x in z]))
        out = _binding.Prediction()
        self._lib.ebp_predict(self._pp, zz, self.v if v is None else float(v), 0, ctypes.byref(out))
        return _prediction(out)

    def update(self, budget: float, v: float, z: Sequence[float] = (0.0, 0.0, 0.0)) -> tuple[float, Prediction]:
        """One update of ``v`` at a fixed state (offline planning, chapter 3). Returns (v_new, prediction)."""
        zz = (ctypes.c_double * 3)(*[float(x) for x in z])
        vv = ctypes.c_double(float(v))
        out = _binding.Prediction()
        rc = self._lib.ebp_update(self._pp, zz, ctypes.byref(vv), float(budget), 0, ctypes.byref(out))
        if rc < 0:
            raise PlannerParameterError("budget" if rc == -1 else "state", StepStatus(rc).name)
        return float(vv.value), _prediction(out)

    def tick_energy(self, z: Sequence[float]) -> float:
        """Energy one tick at lifted state ``z`` counts for (the planner's model)."""
        zz = (ctypes.c_double * 3)(*[float(x) for x in z])
        return float(self._lib.ebp_tick_energy(self._pp, zz))

    # ---- the run's check and record (Timing; allocating) -----------------------------------
    def predict_run(self, budget: float, max_iterations: int = 40) -> RunPrediction:
        """The run from rest at ``budget`` (thesis chapter 3): ``v`` iterated offline from the
        current ``v`` until the predicted energy meets the budget (or ``max_iterations``), then the
        lifted trajectory with that ``v`` held, ``z_j = Γ_j v``, up to ``s = 1``. Pure: the
        offline updates run on their own buffers. Raises :class:`PlannerParameterError`."""
        from .offline import plan_offline  # offline.py is built on this module

        _require(math.isfinite(budget) and budget >= 0.0, "budget", f"must be finite and >= 0, got {budget}")
        v = float(plan_offline(self, budget, self.v, tol=1e-4, max_iterations=max_iterations).v_final)
        lifted = self.lifted
        reach = lifted.time_to_reach(v)
        m = lifted.horizon_max if reach is None else max(1, reach)
        z = lifted.gamma[: m + 1] * v  # (m + 1, 3) from rest
        return RunPrediction(
            budget=float(budget),
            v=v,
            s=np.minimum(z[:, 0], 1.0),
            sd=z[:, 1],
            sdd=z[:, 2],
            reach_ticks=reach,
            dt_s=lifted.dt_s,
        )

    def summary(self) -> dict[str, Any]:
        """The run record's timing entries: ``timing`` and ``budget_unit`` (``J`` with the
        full-dynamics model, else the planner's own unit)."""
        return {"timing": "thesis", "budget_unit": budget_unit_of(self._energy_unit())}

    def status_text(self) -> str:
        """Nothing beyond the trace's ``v`` to say: ""."""
        return ""

    def path_jerk(self) -> float:
        """s⃛ at the last setpoint: ``(A_z z + B_z v)[2]`` with ``z = (s, ṡ, s̈)`` of ``out`` (allocates)."""
        out = self.out
        lifted = self.lifted
        return float(lifted.a_z[2] @ np.array([out.s, out.sd, out.sdd])) + float(lifted.b_z[2]) * out.v

    def _energy_unit(self) -> str:
        return "J" if int(self._raw.energy_model) == _MODELS["dynamic"] else "EU"

    # ---- export (for the FMU builder and benchmarks; not for the hot loop) ------------------
    def kernel_block(self) -> KernelBlock:
        """The parameter block and tables the kernel runs on, read-only, by layout name."""
        raw = self._raw
        params: dict[str, ParamValue] = {}
        for path, f in LAYOUT.key_fields():
            value: Any = raw
            for part in path.split("."):  # "topt.v_max": a key of a struct held by the block
                value = getattr(value, part)
            if f.length is not None:
                params[path] = tuple(float(x) for x in value)
            else:
                params[path] = float(value) if f.ctype == "double" else int(value)
        tables: dict[str, F64 | None] = {}
        for name, arr in self._tables.items():
            view = None if arr is None else arr.view()
            if view is not None:
                view.setflags(write=False)
            tables[name] = view
        return KernelBlock(
            params=MappingProxyType(params),
            tables=MappingProxyType(tables),
            v=self.v,
            space=str(getattr(self.path, "space", "joint")),
            energy_unit=self._energy_unit(),
            kernel_version=int(self._lib.ebp_version()),
            kernel_digest=_binding.source_digest(),
        )

    def prediction_probe(self, z: Sequence[float] = (0.0, 0.0, 0.0), m_hint: int = 0) -> PredictionProbe:
        """Raw, allocation-free prediction/update calls at state ``z``, for benchmarks."""
        return PredictionProbe(self, z, m_hint)

    def with_params(self, v0: float | None = None, **changes: Any) -> Planner:
        """A new planner on the same path, lifted system and dynamic tables, with ``changes``
        applied to its :class:`PlannerParams`, starting at ``v0`` (default: this planner's v)."""
        return Planner(
            self.path,
            self.lifted,
            dataclasses.replace(self.params, **changes),
            v0=self.v if v0 is None else v0,
            dynamic=self._dynamic,
        )
