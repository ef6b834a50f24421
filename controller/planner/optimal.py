"""The optimal timing (``planner.timing = "optimal"``): the least time to rest at ``s = 1`` that
the energy budget and the joint limits allow, re-planned in real time.

:class:`OptimalPlanner` presents the surface of :class:`~controller.planner.Planner` (``step``,
``out``, ``finished``, ``reset``, ``kernel_block``) on the C code of ``timing.c``, compiled into
the kernel's library: one call, ``ebt_step``, does a whole control tick (the setpoint, a re-plan
every ``predict_every`` ticks with a bounded number of Newton iterations, resumed at the next tick
while unfinished, and the follower's advance), so the Python planner and the FMU run the same code.
The cold plan happens in the constructor and :meth:`OptimalPlanner.reset`, before moving.

The formulation, the algorithm and the measured tables are in ``docs/optimal-timing.md``.
"""

from __future__ import annotations

import ctypes
import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum, IntFlag
from types import MappingProxyType
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from . import _binding
from . import params_block as pb
from .errors import KernelBuildError, PlannerError, PlannerParameterError
from .layout import LAYOUT, LayoutError, check_members
from .lifted import LiftedSystem
from .paths import GeometricPath, TabulatedPath
from .planner import DynamicTables, KernelBlock, ParamValue, PlannerParams, Setpoint, StepStatus
from .timing_api import RunPrediction, budget_unit_of

F64 = npt.NDArray[np.float64]

ShortBudget = Literal["refuse", "stop", "finish"]
FollowerMode = Literal["smooth", "exact", "switch-step"]

_MAX = LAYOUT.constant("EBP_MAX_DIM")
_MODELS = pb.MODELS
_POLICIES = LAYOUT.group("short_budget").labels()
_FOLLOWERS = LAYOUT.group("follower").labels()
_TIMING = LAYOUT.group("timing").labels()


class TimingStatus(IntEnum):
    """Status of a re-plan (``ebt_result.status``, the ``EBT_*`` codes of layout.py)."""

    OK = 0
    OK_LIMITED = 1
    SHORT_FINISH = 2
    SHORT_STOP = 3
    NOT_CONVERGED = 4
    IN_PROGRESS = 5
    ERR_SHORT = -1
    ERR_ARG = -2
    ERR_STATE = -3
    ERR_NUMERIC = -4
    ERR_PARAMS = -5
    ERR_WORKSPACE = -6


class TimingFlags(IntFlag):
    """Which constraint binds in the plan and how it was computed (``EBT_FLAG_*``); in the
    optimal mode these are the bits of ``Setpoint.flags`` and of the trace's ``flags`` column."""

    NONE = 0
    BIND_ENERGY = 0x001
    BIND_TORQUE = 0x002
    BIND_VELOCITY = 0x004
    BIND_ACCEL = 0x008
    WARM = 0x010
    FALLBACK = 0x020
    COLD_START = 0x040
    START_RELAXED = 0x080
    SHORT = 0x100
    IN_PROGRESS = 0x200
    PARTIAL = 0x400
    END_DEADBAND = 0x800
    BIND_JERK = 0x1000


def _check_enums() -> None:
    try:
        check_members(
            "TimingStatus", {k: int(m) for k, m in TimingStatus.__members__.items()}, LAYOUT.group("plan_status")
        )
        check_members(
            "TimingFlags",
            {k: int(m) for k, m in TimingFlags.__members__.items()},
            LAYOUT.group("plan_flags"),
            extra=("NONE",),
        )
    except LayoutError as exc:
        raise KernelBuildError(str(exc)) from exc


_check_enums()

#: The binding constraints, in words (telemetry, the status message, the summaries).
BINDING_NAMES = {
    TimingFlags.BIND_ENERGY: "energy",
    TimingFlags.BIND_TORQUE: "torque",
    TimingFlags.BIND_VELOCITY: "velocity",
    TimingFlags.BIND_ACCEL: "acceleration",
    TimingFlags.BIND_JERK: "jerk",
}


def binding_text(flags: int) -> str:
    """``"energy+torque"``: the constraints that bind in a plan with these flags (``"none"``)."""
    names = [name for bit, name in BINDING_NAMES.items() if flags & bit]
    return "+".join(names) if names else "none"


class ShortBudgetError(PlannerError):
    """The budget is below the least energy the path needs within the limits (policy refuse).

    ``least_energy`` and ``budget`` are in planner units."""

    def __init__(self, least_energy: float, budget: float) -> None:
        super().__init__(
            f"the budget {budget:.6g} is below the least energy the path needs within the "
            f"limits, {least_energy:.6g} (planner units)"
        )
        self.least_energy = least_energy
        self.budget = budget


@dataclass(frozen=True)
class TimingParams:
    """Settings of the optimal timing (``[planner.optimal]`` and ``planner.short_budget``).

    Attributes:
        nodes: planner segments over the whole path (a fixed uniform grid; ~200 per turn).
        short_budget: "refuse" (no plan before moving; mid-path a stop), "stop" (a stop at rest
            where the budget runs out) or "finish" (the slowest admissible pace, overspend reported).
        iter_budget: Newton iterations per control tick at most (the anytime re-plan's bound).
        fast_iter, cold_iter: iterations of the simultaneous Newton before the price search;
            iterations of the cold plan.
        follower: "smooth" (continuous s̈, bounded jerk), "exact", "switch-step".
        tol_energy: relative |W − E| a plan accepts. lambda_cap: the finish pace's price, times
            the last price that met its budget. end_deadband: near the end, a shortfall below this
            fraction of the initial budget keeps the pace. tau_margin: plan at (1 − margin) τ_max;
            kin_margin: at (1 − margin) of the joint speed and acceleration limits (they bind at
            the nodes and midpoints; between them the path's curvature adds O(1/N)).
        tau_max, vel_max, acc_max: per joint (inf: no limit), N·m, rad/s, rad/s².
        jerk_max: per joint (inf: no limit) [rad/s³]: the follower's joint jerk at the plan's nodes
            and its steps in s̈ within one tick (at a switch and at rest) keep it (issue 24).
        max_duration_s: a jerk limit so low that the plan to rest takes longer is refused
            (:class:`PlannerParameterError` naming ``limits.joint_jerk_rad_s3`` and the least
            feasible value; ``loops.max_duration_s``). inf: not checked.
    """

    nodes: int = 1000
    short_budget: ShortBudget = "refuse"
    iter_budget: int = 8
    fast_iter: int = 15
    cold_iter: int = 4000
    follower: FollowerMode = "smooth"
    tol_energy: float = 1e-4
    mu_rel: float = 1e-4
    eps_rel: float = 1e-3
    lambda_cap: float = 4.0
    end_deadband: float = 0.0
    tau_margin: float = 0.0
    kin_margin: float = 0.01
    tau_max: tuple[float, ...] = ()
    vel_max: tuple[float, ...] = ()
    acc_max: tuple[float, ...] = ()
    jerk_max: tuple[float, ...] = ()
    max_duration_s: float = math.inf


@dataclass(frozen=True)
class PlanResult:
    """One re-plan's summary (an allocated copy of ``ebt_result``)."""

    time: float
    energy: float
    energy_least: float
    energy_floor_qs: float
    price: float
    s_end: float
    peak_tau_ratio: float
    peak_velocity: float
    budget: float
    s_start: float
    status: TimingStatus
    flags: TimingFlags
    iterations: int
    nodes: int

    @property
    def binding(self) -> str:
        return binding_text(int(self.flags))


def _result(r: ctypes.Structure) -> PlanResult:
    return PlanResult(
        time=r.time,
        energy=r.energy,
        energy_least=r.energy_least,
        energy_floor_qs=r.energy_floor_qs,
        price=r.__getattribute__("lambda"),
        s_end=r.s_end,
        peak_tau_ratio=r.peak_tau_ratio,
        peak_velocity=r.peak_velocity,
        budget=r.budget,
        s_start=r.s_start,
        status=TimingStatus(r.status),
        flags=TimingFlags(r.flags),
        iterations=r.iterations,
        nodes=r.nodes,
    )


@dataclass
class OptimalSetpoint(Setpoint):
    """:class:`Setpoint` of the optimal mode: ``v`` is the followed plan's energy price λ,
    ``flags`` the :class:`TimingFlags`; ``prediction()`` holds the plan (J its energy, e = J −
    budget, m its predicted ticks to rest, evaluations its Newton iterations)."""

    @property
    def timing_flags(self) -> TimingFlags:
        return TimingFlags(self.raw.flags)


@dataclass(frozen=True)
class Profile:
    """A plan sampled at the control period: ``t, s, sd, sdd`` shape (m,) from its start to rest."""

    t: F64
    s: F64
    sd: F64
    sdd: F64


_require = pb.require


def _limit_vector(values: Sequence[float], dim: int, name: str) -> list[float]:
    """``values`` per joint (empty: none) as the kernel's array (0.0 = no limit)."""
    if not values:
        return [0.0] * _MAX
    _require(len(values) == dim, f"limits.{name}", f"need {dim} entries, got {len(values)}")
    out = []
    for v in values:
        x = float(v)
        _require(not math.isnan(x) and x > 0.0, f"limits.{name}", f"need positive values (inf: none), got {x}")
        out.append(x if math.isfinite(x) else 0.0)
    return out + [0.0] * (_MAX - dim)


class OptimalPlanner:
    """The optimal-timing planner on a tabulated path; the cold plan is made here, before moving.

    Args:
        path: any :class:`GeometricPath` (tabulated once).
        lifted: gives the control period ``dt_s`` (its tables are not used by this timing).
        params: the shared planner settings (``predict_every``: a re-plan every N ticks).
        timing: the optimal timing's settings and limits.
        budget: the budget of the cold plan (planner units).
        dynamic: the full-dynamics tables (energy model "dynamic"; also the torque limits).
        torque_tables: the dynamic tables for the torque limits when the energy model is the
            linearized one (else ``dynamic`` is used).
        energy_model: "linearized" or "dynamic" (``dynamic`` given: default "dynamic").

    Raises :class:`ShortBudgetError` (policy refuse) when the budget is below the least energy.
    """

    def __init__(
        self,
        path: GeometricPath,
        lifted: LiftedSystem,
        params: PlannerParams,
        timing: TimingParams,
        budget: float,
        dynamic: DynamicTables | None = None,
        grid_n: int | None = None,
        torque_tables: DynamicTables | None = None,
        energy_model: str | None = None,
    ) -> None:
        lib = _binding.library()
        self._lib = lib
        self.params = params
        self.timing = timing
        self.lifted = lifted
        self.path: TabulatedPath = path.tabulate(grid_n)
        dim = self.path.dim
        _require(1 <= dim <= _MAX, "path", f"dimension {dim} not in [1, {_MAX}]")
        t = timing
        model = energy_model or ("dynamic" if dynamic is not None else "linearized")
        _require(model in _MODELS, "planner.energy_model", f"one of {list(_MODELS)}, got {model!r}")
        _require(
            model == "linearized" or dynamic is not None,
            "planner.energy_model",
            "the dynamic model needs the dynamic tables",
        )
        _require(
            isinstance(t.nodes, int) and 8 <= t.nodes <= 200_000,
            "planner.optimal.nodes",
            f"an integer in [8, 200000], got {t.nodes}",
        )
        _require(
            t.short_budget in _POLICIES, "planner.short_budget", f"one of {list(_POLICIES)}, got {t.short_budget!r}"
        )
        _require(t.follower in _FOLLOWERS, "planner.optimal.follower", f"one of {list(_FOLLOWERS)}, got {t.follower!r}")
        for name in ("iter_budget", "fast_iter", "cold_iter"):
            value = getattr(t, name)
            _require(
                isinstance(value, int) and 1 <= value <= 1_000_000,
                f"planner.optimal.{name}",
                f"an integer >= 1, got {value}",
            )
        _require(
            isinstance(params.predict_every, int) and params.predict_every >= 1,
            "planner.predict_every",
            f"must be an integer >= 1, got {params.predict_every}",
        )
        _require(0.0 < t.tol_energy < 0.1, "planner.optimal.tol_energy", f"in (0, 0.1), got {t.tol_energy}")
        _require(0.0 <= t.end_deadband < 0.5, "planner.optimal.end_deadband", f"in [0, 0.5), got {t.end_deadband}")
        _require(0.0 <= t.tau_margin < 0.5, "planner.optimal.tau_margin", f"in [0, 0.5), got {t.tau_margin}")
        _require(0.0 <= t.kin_margin < 0.5, "planner.optimal.kin_margin", f"in [0, 0.5), got {t.kin_margin}")
        _require(
            math.isfinite(t.lambda_cap) and t.lambda_cap > 1.0,
            "planner.optimal.lambda_cap",
            f"must be > 1, got {t.lambda_cap}",
        )
        tau = _limit_vector(t.tau_max, dim, "joint_torque_nm")
        vel = _limit_vector(t.vel_max, dim, "joint_velocity_rad_s")
        acc = _limit_vector(t.acc_max, dim, "joint_acceleration_rad_s2")
        jerk = _limit_vector(t.jerk_max, dim, "joint_jerk_rad_s3")
        _require(
            t.max_duration_s > 0.0 and not math.isnan(t.max_duration_s),
            "loops.max_duration_s",
            f"must be > 0, got {t.max_duration_s}",
        )
        limit_tables = dynamic if dynamic is not None else torque_tables
        _require(
            not any(tau) or limit_tables is not None,
            "limits.joint_torque_nm",
            "torque limits need the robot's dynamic tables",
        )
        self._dynamic = dynamic
        self._torque_tables = torque_tables
        self._energy_model = model
        self._tables: dict[str, F64 | None] = {f.name: None for f, _ in LAYOUT.tables()}

        raw = _binding.Params()
        pb.fill_settings(raw, params, lifted, dim, self.path.grid_n)
        raw.energy_model = _MODELS[model]
        raw.horizon_max = 1  # the thesis's horizon tables are not used by this timing
        raw.stride_nodes = 0
        raw.v_min = 1.0
        raw.v_max = 2.0
        raw.timing = _TIMING["optimal"]
        o = raw.opt
        o.nodes = t.nodes
        o.short_budget = _POLICIES[t.short_budget]
        o.iter_budget = t.iter_budget
        o.fast_iter = t.fast_iter
        o.cold_iter = t.cold_iter
        o.follower = _FOLLOWERS[t.follower]
        o.tol_energy = t.tol_energy
        o.mu_rel = t.mu_rel
        o.eps_rel = t.eps_rel
        o.lambda_cap = t.lambda_cap
        o.end_deadband = t.end_deadband
        o.tau_margin = t.tau_margin
        o.kin_margin = t.kin_margin
        o.tau_max[:] = tau
        o.vel_max[:] = vel
        o.acc_max[:] = acc
        o.jerk_max[:] = jerk
        self._attach(raw, "path", self.path.kernel_layout())
        self._attach(raw, "phi", lifted.phi[:2].reshape(-1, 9))
        self._attach(raw, "gamma", lifted.gamma[:2])
        if limit_tables is not None:  # the torque limits use the dynamic tables with either energy model
            pb.attach_dynamic_table(self._tables, raw, limit_tables.table, dim, self.path.grid_n)
        if dynamic is not None and model == "dynamic":
            pb.apply_energy_options(
                self._tables, raw, dynamic.regeneration, dynamic.regen_efficiency, dynamic.copper, dim
            )
        if limit_tables is not None and limit_tables.coulomb is not None:
            pb.apply_coulomb(self._tables, raw, limit_tables.coulomb, limit_tables.coulomb_velocity, dim)
        rc = lib.ebp_check_params(ctypes.byref(raw))
        _require(rc == 0, "planner", "the kernel rejected the parameter block (optimal timing)")
        self._raw = raw
        self._pl = _binding.TimingPlanner()
        self._fo = _binding.TimingFollower()
        self._work = np.zeros(int(lib.ebt_work_doubles(ctypes.byref(raw))))
        self._fwork = np.zeros(int(lib.ebt_follower_doubles(ctypes.byref(raw))))
        rc = lib.ebt_init(ctypes.byref(raw), ctypes.byref(self._pl), self._work.ctypes.data, self._work.size)
        _require(rc == 0, "planner", f"ebt_init: {TimingStatus(rc).name}")
        rc = lib.ebt_follower_init(ctypes.byref(raw), ctypes.byref(self._fo), self._fwork.ctypes.data, self._fwork.size)
        _require(rc == 0, "planner", f"ebt_follower_init: {TimingStatus(rc).name}")
        self._output = _binding.Output()
        self.out = OptimalSetpoint(self._output, dim)
        self._reset_result = _binding.TimingResult()
        # step(): prebuilt ctypes arguments and a foreign function without argtypes (allocation-free)
        self._ref_p = ctypes.byref(self._raw)
        self._ref_pl = ctypes.byref(self._pl)
        self._ref_f = ctypes.byref(self._fo)
        self._ref_o = ctypes.byref(self._output)
        self._budget = ctypes.c_double(0.0)
        self._step_fn = ctypes.CFUNCTYPE(ctypes.c_int32)(("ebt_step", lib))
        self.budget0 = math.nan
        self._start_budget = math.nan  # the budget of the last successful cold plan
        self.cold_status = self.reset(budget)
        self._check_duration()

    def _check_duration(self) -> None:
        """Refuses a jerk limit under which the cold plan cannot rest within ``max_duration_s``.

        The jerk of a timing is of degree 3/2 in ``b = ṡ²``: ``b/α`` keeps ``J/α^(3/2)`` and takes
        ``√α`` times as long, so where the jerk limit sets the pace the time scales as ``J^(-1/3)``
        and the least jerk limit that rests within ``T_max`` is about ``J (T / T_max)³`` (an
        estimate where the other limits bind too, or the one-tick steps at the ends)."""
        t = self.timing
        if not t.jerk_max or not math.isfinite(t.max_duration_s):
            return
        duration = self.cold_plan.time
        if math.isfinite(duration) and duration <= t.max_duration_s:
            return
        factor = (duration / t.max_duration_s) ** 3 if math.isfinite(duration) else math.inf
        least = [round(float(j) * factor, 6) if math.isfinite(factor) else math.inf for j in t.jerk_max]
        raise PlannerParameterError(
            "limits.joint_jerk_rad_s3",
            f"the path cannot rest within loops.max_duration_s = {t.max_duration_s:g} s under "
            f"{list(t.jerk_max)} rad/s³ (the plan takes {duration:.4g} s); the least feasible jerk limit "
            f"at these proportions is about {least} rad/s³ (J (T / T_max)³: exact where the jerk alone "
            "sets the pace)",
        )

    def _attach(self, raw: ctypes.Structure, name: str, table: npt.ArrayLike) -> None:
        pb.attach(self._tables, raw, name, table)

    # ---- control ------------------------------------------------------------------------
    def reset(self, budget: float) -> TimingStatus:
        """Restarts at rest at ``s = 0`` with the cold plan for ``budget`` (planner units).

        Raises :class:`ShortBudgetError` under policy refuse when the budget is short, and
        :class:`PlannerParameterError` for a non-finite or negative budget."""
        _require(math.isfinite(budget) and budget >= 0.0, "budget", f"must be finite and >= 0, got {budget}")
        self._start_budget = math.nan
        # the output block too: its prediction part is written only at a re-plan, so the last
        # run's would show until the first one (ebt_reset clears the planner and the follower)
        ctypes.memset(ctypes.byref(self._output), 0, ctypes.sizeof(self._output))
        rc = self._lib.ebt_reset(
            ctypes.byref(self._raw),
            ctypes.byref(self._pl),
            ctypes.byref(self._fo),
            float(budget),
            ctypes.byref(self._reset_result),
        )
        self.budget0 = float(budget)
        status = TimingStatus(rc)
        if status == TimingStatus.ERR_SHORT:
            raise ShortBudgetError(float(self._reset_result.energy_least), float(budget))
        if status < 0:
            raise PlannerError(f"the cold plan failed: {status.name}")
        self.out.raw.status = int(StepStatus.OK)
        self._start_budget = float(budget)
        return status

    def restart(self, budget: float, state: Sequence[float] | None = None) -> None:
        """Back to the start of a run (:class:`~controller.planner.Timing`): the cold plan for
        ``budget`` at rest at ``s = 0`` (``state``, if given, must be that rest). A planner that
        already stands there, at that budget and not stepped since, keeps its plan: the cold plan
        is made once (0.1-0.5 s). Raises :class:`ShortBudgetError` under policy refuse."""
        if state is not None and any(float(x) != 0.0 for x in state):
            raise PlannerParameterError("state", f"the optimal timing restarts at rest at s = 0, got {list(state)}")
        if budget == self._start_budget and self.tick == 0:
            return
        self.cold_status = self.reset(budget)

    def step(self, budget: float) -> int:
        """One control tick with the remaining ``budget`` (planner units); returns a StepStatus code.

        Writes the setpoint into ``self.out``. Allocation-free; never raises for bad numbers."""
        self._budget.value = budget
        return self._step_fn(self._ref_p, self._ref_pl, self._ref_f, self._budget, self._ref_o)  # type: ignore[no-any-return]

    def set_measured_state(self, s: float, sd: float) -> None:
        """The arm's measured path state ``(s, ṡ)`` (``q, q̇`` projected on the path by the caller)
        for the next re-plan: it starts from there instead of the setpoint's state (the setpoint's
        follower then joins the new plan from its own state). Consumed by that re-plan; call it
        before the tick of every re-plan (calling it every tick is fine: the last value counts).
        A value off the path (NaN, s outside [0, 1 − 1.5/N), ṡ < 0) is ignored: that re-plan
        starts from the setpoint's state. Allocation-free (the control tick may call it)."""
        f = self._fo
        f.meas_s = s
        f.meas_sd = sd
        f.meas_set = 1

    @property
    def replanned_from_measured(self) -> bool:
        """The last re-plan started from the state given by :meth:`set_measured_state`."""
        return bool(self._fo.meas_used)

    # ---- inspection (allocating; not for the hot loop) ----------------------------------
    @property
    def finished(self) -> bool:
        """At rest at the end of the plan (``s = 1``, or the stop of policy stop)."""
        return bool(self._fo.finished)

    @property
    def v(self) -> float:
        """The energy price λ of the followed plan (the optimal mode's scalar decision) [s per unit]."""
        return float(self._fo.lam)

    @property
    def tick(self) -> int:
        return int(self._fo.tick)

    @property
    def dim(self) -> int:
        return self.path.dim

    @property
    def energy_model(self) -> str:
        return self._energy_model

    @property
    def time_at_rest(self) -> float:
        """Time since reset at which rest was reached [s] (inside a tick; NaN while moving)."""
        t = float(self._fo.t_rest)
        return t if t >= 0.0 else math.nan

    @property
    def state(self) -> tuple[float, float, float]:
        """(s, ṡ, s̈) at the start of the next tick."""
        f = self._fo
        return float(f.s_cur), float(f.sd_cur), float(f.sdd_cur)

    @property
    def last_plan(self) -> PlanResult:
        """The last finished re-plan (or the cold plan)."""
        return _result(self._pl.result)

    @property
    def cold_plan(self) -> PlanResult:
        return _result(self._reset_result)

    @property
    def predicted_time(self) -> float:
        """Predicted time to rest of the followed plan from its start [s]."""
        return float(self._fo.time_plan)

    @property
    def price(self) -> float:
        return self.v

    @property
    def least_energy(self) -> float:
        """Least energy found by the last re-plan that met a short budget (planner units; -1: none)."""
        return float(self._pl.result.energy_least)

    @property
    def plan_flags(self) -> TimingFlags:
        """Flags of the followed plan: which constraint binds."""
        return TimingFlags(self._fo.plan_flags)

    @property
    def binding(self) -> str:
        """The constraints that bind in the followed plan, in words ("energy+torque")."""
        return binding_text(int(self._fo.plan_flags))

    @property
    def peak_velocity(self) -> float:
        """Peak joint speed of the last plan [rad/s] (over all joints)."""
        return float(self._pl.result.peak_velocity)

    @property
    def peak_tau_ratio(self) -> float:
        """Peak |τ| / τ_max of the last plan (0: no torque limit)."""
        return float(self._pl.result.peak_tau_ratio)

    @property
    def model_torque(self) -> F64:
        """The model torque at the last setpoint (dynamic tables) [N·m], shape (n,)."""
        return np.array(self._fo.tau[: self.dim])

    def plan_nodes(self) -> tuple[F64, F64]:
        """The planner's current plan (or unfinished iterate): node ``s`` and ``b = ṡ²``, copies."""
        sp = ctypes.POINTER(ctypes.c_double)()
        bp = ctypes.POINTER(ctypes.c_double)()
        m = int(self._lib.ebt_plan_nodes(ctypes.byref(self._pl), ctypes.byref(sp), ctypes.byref(bp)))
        if m == 0:
            return np.zeros(0), np.zeros(0)
        return np.ctypeslib.as_array(sp, (m,)).copy(), np.ctypeslib.as_array(bp, (m,)).copy()

    def followed_nodes(self) -> tuple[F64, F64]:
        """The plan the tick follows: node ``s`` and ``b = ṡ²``, copies."""
        m = int(self._fo.count)
        cap = int(self._fo.cap)
        return self._fwork[:m].copy(), self._fwork[cap : cap + m].copy()

    def plan(self, s0: float, sd0: float, budget: float, max_iterations: int = 4000, cold: bool = False) -> PlanResult:
        """One whole re-plan from ``(s0, ṡ0)`` (analysis and benchmarks; it moves the planner's
        iterate, not the follower). ``cold``: from scratch."""
        res = _binding.TimingResult()
        self._lib.ebt_plan(
            ctypes.byref(self._raw),
            ctypes.byref(self._pl),
            float(s0),
            float(sd0),
            float(budget),
            1 if cold else 0,
            int(max_iterations),
            ctypes.byref(res),
        )
        return _result(res)

    def profile(self, nodes: tuple[F64, F64] | None = None) -> Profile:
        """The followed plan (or ``nodes``) sampled at the control period, from its start to rest."""
        s, b = self.followed_nodes() if nodes is None else nodes
        return sample_profile(s, b, self.lifted.dt_s)

    # ---- the run's check and record (Timing; allocating) -----------------------------------
    def predict_run(self, budget: float) -> RunPrediction:
        """The cold plan for ``budget`` sampled at the control period, without changing the plan
        being followed: the followed plan itself when it is that cold plan (restarted at this
        budget, not stepped since), else a twin's (:meth:`with_params`, one more cold plan).
        Raises :class:`ShortBudgetError` under policy refuse, :class:`PlannerError` otherwise."""
        _require(math.isfinite(budget) and budget >= 0.0, "budget", f"must be finite and >= 0, got {budget}")
        src = self if budget == self._start_budget and self.tick == 0 else self.with_params(budget=budget)
        prof = src.profile()
        return RunPrediction(
            budget=float(budget),
            v=src.v,
            s=np.minimum(prof.s, 1.0),
            sd=prof.sd,
            sdd=prof.sdd,
            reach_ticks=max(1, prof.t.size - 1),
            dt_s=self.lifted.dt_s,
            peak_torque_ratio=src.cold_plan.peak_tau_ratio,
        )

    def summary(self) -> dict[str, Any]:
        """The run record's timing entries: ``timing``, ``budget_unit`` and ``optimal`` (where the
        run came to rest, the binding limit, what the cold plan planned)."""
        cold = self.cold_plan
        return {
            "timing": "optimal",
            "budget_unit": budget_unit_of("J" if self._energy_model == "dynamic" else "EU"),
            "optimal": {
                "time_at_rest_s": self.time_at_rest,
                "binding": self.binding,
                "planned_time_s": cold.time,
                "planned_binding": cold.binding,
                "peak_tau_ratio_planned": cold.peak_tau_ratio,
                "peak_joint_speed_planned_rad_s": cold.peak_velocity,
            },
        }

    def status_text(self) -> str:
        """The limit that binds in the plan being followed: ``"binding: energy+torque"``."""
        return f"binding: {self.binding}"

    def path_jerk(self) -> float:
        """s⃛ at the last setpoint (the tick start): ṡ · ds̈/ds of the follower (0 where s̈ steps),
        for a plant that extends the setpoint to third order between ticks."""
        return float(self._fo.sddd)

    def with_params(self, budget: float | None = None) -> OptimalPlanner:
        """A new planner on the same path, tables and settings, its cold plan for ``budget``
        (default: this planner's cold budget): the twin a tool steps beside this one."""
        return OptimalPlanner(
            self.path,
            self.lifted,
            self.params,
            self.timing,
            budget=self.budget0 if budget is None else budget,
            dynamic=self._dynamic,
            torque_tables=self._torque_tables,
            energy_model=self._energy_model,
        )

    # ---- export ---------------------------------------------------------------------------
    def kernel_block(self) -> KernelBlock:
        """The parameter block and tables the kernel runs on, read-only, by layout name."""
        return kernel_block_of(
            self._raw,
            self._tables,
            self.v,
            str(getattr(self.path, "space", "joint")),
            self._energy_model == "dynamic",
            int(self._lib.ebp_version()),
        )


def sample_profile(s: F64, b: F64, dt: float) -> Profile:
    """Nodes ``s`` with ``b = ṡ²`` (constant s̈ per segment) sampled every ``dt`` to rest."""
    if s.size < 2:
        return Profile(np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0))
    ds = np.diff(s)
    r = np.sqrt(np.maximum(b, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        seg_t = np.where(r[1:] + r[:-1] > 0, 2 * ds / (r[1:] + r[:-1]), 0.0)
    tk = np.concatenate([[0.0], np.cumsum(seg_t)])
    a = (b[1:] - b[:-1]) / (2 * ds)
    t = np.arange(0.0, tk[-1], dt)
    k = np.clip(np.searchsorted(tk, t, side="right") - 1, 0, ds.size - 1)
    tau = t - tk[k]
    sd = np.maximum(r[k] + a[k] * tau, 0.0)
    ss = s[k] + r[k] * tau + 0.5 * a[k] * tau**2
    t = np.append(t, tk[-1])
    return Profile(t, np.append(ss, s[-1]), np.append(sd, 0.0), np.append(a[k], 0.0))


def kernel_block_of(
    raw: ctypes.Structure, tables: dict[str, F64 | None], v: float, space: str, dynamic: bool, version: int
) -> KernelBlock:
    """A :class:`KernelBlock` of a parameter block (either timing)."""
    params: dict[str, ParamValue] = {}
    for path, f in LAYOUT.key_fields():
        value: Any = raw
        for part in path.split("."):
            value = getattr(value, part)
        if f.length is not None:
            params[path] = tuple(float(x) for x in value)
        else:
            params[path] = float(value) if f.ctype == "double" else int(value)
    out: dict[str, F64 | None] = {}
    for name, arr in tables.items():
        view = None if arr is None else arr.view()
        if view is not None:
            view.setflags(write=False)
        out[name] = view
    return KernelBlock(
        params=MappingProxyType(params),
        tables=MappingProxyType(out),
        v=v,
        space=space,
        energy_unit="J" if dynamic else "EU",
        kernel_version=version,
        kernel_digest=_binding.source_digest(),
    )


__all__ = [
    "BINDING_NAMES",
    "OptimalPlanner",
    "OptimalSetpoint",
    "PlanResult",
    "Profile",
    "ShortBudgetError",
    "TimingFlags",
    "TimingParams",
    "TimingStatus",
    "binding_text",
    "sample_profile",
]
