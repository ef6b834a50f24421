"""``ebplan optimum``: the yardstick of the optimal timing, and its tables.

    ebplan optimum SCENARIO [--variant V] [--set k=v ...] [--nodes N] [--plot DIR]
    ebplan optimum --table [--quick] [--json F]        the closed-loop ratio / budget table
    ebplan optimum --model-error [--json F]            the unmodelled-payload closure table

The yardstick is the convex minimum-time problem along the fixed path (Verscheure et al. 2009
variables ``b = ṡ²``, ``a = s̈``) from the planner's own tables, model, limits and budget, solved
by cvxpy + Clarabel: the exact segment time ``2 Δs / (√b_k + √b_{k+1})``, the energy
``Σ Δs Σ_i cost_i(τ_i)`` (|τ| epigraphs, regeneration, copper losses as rotated cones) ≤ budget,
``|τ_i| ≤ τ_max``, ``|q̈_i| ≤ a_max`` at the segment midpoints, ``b ≤ (q̇_max / |f'|)²`` at the
nodes, ``b`` given at the start and 0 at the end (rest to rest). Viscous and smoothed Coulomb
friction are not convex in ``b``: they are linearised around the previous solution and the
problem re-solved (sequential convexification, a few iterations). It is the same discretisation
as the C planner's (docs/optimal-timing.md), on its own grid of ``--nodes`` segments.

The closed loop is the planner itself with its own model as the budget meter (``budget -=
energy_tick``), so that only the planner is judged; the time is the follower's exact time of rest.

cvxpy, clarabel and toppra are the ``bench`` extra; the service never imports this module.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from controller.extras import require
from controller.planner import OptimalPlanner, StepStatus
from controller.planner.optimal import TimingFlags
from sim.openloop import BudgetDrop, OpenLoopTick, run_open_loop

F64 = npt.NDArray[np.float64]


class OptimumError(RuntimeError):
    """The yardstick cannot run (missing extra, bad scenario, solver failure)."""


def _cvxpy() -> Any:
    """cvxpy (the bench extra): a missing one is a one-line MissingExtraError (``ebplan`` exits 2)."""
    require("clarabel", "ebplan optimum (the yardstick)")
    return require("cvxpy", "ebplan optimum (the yardstick)")


# ------------------------------------------------------------------------------------ the model
@dataclass
class Problem:
    """The planner's tables and settings, as the yardstick reads them.

    ``path`` (G, 4, n): f, f', f'', f'''; ``dyn`` (G, 8, n): m, m', c, c', g, g', b, b' or None;
    limits per joint, ``inf`` where none."""

    path: F64
    dyn: F64 | None
    energy_model: str
    regeneration: bool
    regen_efficiency: float
    copper: F64 | None
    coulomb: F64 | None
    coulomb_velocity: float
    tau_max: F64
    vel_max: F64
    acc_max: F64

    @property
    def n(self) -> int:
        return int(self.path.shape[2])

    @classmethod
    def of(cls, planner: OptimalPlanner) -> Problem:
        """The problem the planner solves (its tables, model and limits)."""
        block = planner.kernel_block()
        t = block.tables
        n = planner.dim
        path = np.array(t["path"], dtype=float)
        dyn = None if t["dyn"] is None else np.array(t["dyn"], dtype=float)

        def lim(name: str) -> F64:
            v = np.asarray(block.array_param(f"opt.{name}")[:n], dtype=float)
            out: F64 = np.where(v > 0, v, np.inf)
            return out

        dynamic = block.int_param("energy_model") == 1
        return cls(
            path=path,
            dyn=dyn,
            energy_model="dynamic" if dynamic else "linearized",
            regeneration=bool(block.int_param("regeneration")),
            regen_efficiency=block.float_param("regen_efficiency"),
            copper=None if t["copper"] is None else np.array(t["copper"]),
            coulomb=None if t["coulomb"] is None else np.array(t["coulomb"]),
            coulomb_velocity=block.float_param("coulomb_velocity"),
            tau_max=lim("tau_max"),
            vel_max=lim("vel_max"),
            acc_max=lim("acc_max"),
        )

    def _hermite(self, table: F64, k: int, s: F64) -> F64:
        """Column k (value) with column k+1 (its s-derivative): cubic Hermite, as kernel.c."""
        last = table.shape[0] - 1
        h = 1.0 / last
        s = np.clip(np.asarray(s, float), 0.0, 1.0)
        u = s * last
        g = np.minimum(u.astype(int), last - 1)
        t = (u - g)[:, None]
        t2, t3 = t * t, t * t * t
        y0, y1 = table[g, k], table[g + 1, k]
        d0, d1 = table[g, k + 1], table[g + 1, k + 1]
        out: F64 = (
            (2 * t3 - 3 * t2 + 1) * y0 + (t3 - 2 * t2 + t) * h * d0 + (-2 * t3 + 3 * t2) * y1 + (t3 - t2) * h * d1
        )
        return out

    def sample(self, s: F64) -> dict[str, F64]:
        """f', f'' and (with the dynamic tables) m, c, g, ν at ``s``, each shape (len(s), n)."""
        out = {"fp": self._hermite(self.path, 1, s), "fpp": self._hermite(self.path, 2, s)}
        if self.dyn is not None:
            out.update(
                m=self._hermite(self.dyn, 0, s),
                c=self._hermite(self.dyn, 2, s),
                g=self._hermite(self.dyn, 4, s),
                nu=self._hermite(self.dyn, 6, s),
            )
        return out

    def floor(self, s0: float = 0.0, nodes: int = 20001) -> float:
        """The quasi-static floor ``∫ Σ|f'||g| ds`` from ``s0`` (b → 0; 0 for the linearized model)."""
        if self.energy_model == "linearized" or self.dyn is None:
            return 0.0
        s = np.linspace(s0, 1.0, nodes)
        d = self.sample(s)
        return float(np.trapezoid(np.sum(np.abs(d["fp"]) * np.abs(d["g"]), axis=1), s))


@dataclass
class Grid:
    """Nodes and per-segment coefficients of the discrete problem on ``[s0, 1]``."""

    s: F64
    ds: F64
    fp_node: F64
    fp: F64
    fpp: F64
    m: F64
    c: F64
    g: F64
    nu: F64
    w_abs: F64
    w_lin: F64
    lm: F64 | None
    lc: F64 | None
    lg: F64 | None
    lnu: F64 | None


def make_grid(pr: Problem, s: F64) -> Grid:
    mid = 0.5 * (s[1:] + s[:-1])
    dn, dm = pr.sample(s), pr.sample(mid)
    fp, fpp = dm["fp"], dm["fpp"]
    zero = np.zeros_like(fp)
    if pr.energy_model == "linearized":
        m, c, g, nu, w_abs, w_lin = fp, fpp, zero, zero, np.abs(fp), zero
    else:
        m, c, g, nu = dm["m"], dm["c"], dm["g"], dm["nu"]
        eta = pr.regen_efficiency
        w_abs, w_lin = (0.5 * (1 - eta) * np.abs(fp), 0.5 * (1 + eta) * fp) if pr.regeneration else (np.abs(fp), zero)
    lim = pr.dyn is not None
    return Grid(
        s,
        np.diff(s),
        dn["fp"],
        fp,
        fpp,
        m,
        c,
        g,
        nu,
        w_abs,
        w_lin,
        dm["m"] if lim else None,
        dm["c"] if lim else None,
        dm["g"] if lim else None,
        dm["nu"] if lim else None,
    )


def profile_time(gr: Grid, b: F64) -> float:
    r = np.sqrt(np.maximum(b, 0.0))
    den = r[1:] + r[:-1]
    with np.errstate(divide="ignore"):
        return float(np.sum(np.where(den > 0, 2 * gr.ds / np.maximum(den, 1e-300), np.inf)))


def _torque(pr: Problem, gr: Grid, b: F64, limit: bool) -> F64:
    a = (b[1:] - b[:-1]) / (2 * gr.ds)
    bm = 0.5 * (b[1:] + b[:-1])
    rb = np.sqrt(np.maximum(bm, 0.0))[:, None]
    if limit:
        if gr.lm is None or gr.lc is None or gr.lg is None or gr.lnu is None:
            raise OptimumError("torque limits need the dynamic tables")
        tau: F64 = gr.lm * a[:, None] + gr.lc * bm[:, None] + gr.lnu * rb + gr.lg
    else:
        tau = gr.m * a[:, None] + gr.c * bm[:, None] + gr.nu * rb + gr.g
    if pr.coulomb is not None and (limit or pr.energy_model == "dynamic"):
        tau = tau + pr.coulomb * np.tanh(gr.fp * rb / pr.coulomb_velocity)
    return tau


def profile_energy(pr: Problem, gr: Grid, b: F64) -> float:
    """The model energy of the profile ``b`` on ``gr`` (the planner's discretisation)."""
    tau = _torque(pr, gr, b, False)
    e = np.sum(gr.w_abs * np.abs(tau) + gr.w_lin * tau, axis=1)
    if pr.energy_model == "dynamic" and pr.copper is not None:
        bm = 0.5 * (b[1:] + b[:-1])
        e = e + np.sum(pr.copper * tau**2, axis=1) / np.sqrt(np.maximum(bm, 1e-300))
    return float(np.sum(gr.ds * e))


def peak_torque_ratio(pr: Problem, gr: Grid, b: F64) -> float:
    if gr.lm is None or not np.any(np.isfinite(pr.tau_max)):
        return 0.0
    return float(np.max(np.abs(_torque(pr, gr, b, True)) / pr.tau_max))


# ------------------------------------------------------------------------------- the yardstick
@dataclass
class Yardstick:
    """The convex optimum: status, profile ``b`` on the nodes ``s``, time, energy, solve times."""

    status: str
    s: F64
    b: F64 | None
    time: float
    energy: float
    solve_s: float  #: Clarabel's own solve time, summed over the convexification passes
    wall_s: float  #: wall time, cvxpy's compilation included
    passes: int


def _friction_lin(pr: Problem, gr: Grid, bm0: F64, limit: bool) -> tuple[F64, F64]:
    nu = gr.lnu if limit else gr.nu
    assert nu is not None
    r0 = np.sqrt(np.maximum(bm0, 1e-12))[:, None]
    val, slope = nu * r0, nu / (2 * r0)
    if pr.coulomb is not None and (limit or pr.energy_model == "dynamic"):
        th = np.tanh(gr.fp * r0 / pr.coulomb_velocity)
        val = val + pr.coulomb * th
        slope = slope + pr.coulomb * (1 - th**2) * gr.fp / pr.coulomb_velocity / (2 * r0)
    return val, slope


def solve(
    pr: Problem, budget: float | None, s0: float = 0.0, sd0: float = 0.0, nodes: int = 2000, passes: int = 8
) -> Yardstick:
    """Minimum time from ``(s0, ṡ0)`` to rest at ``s = 1`` with the model energy ≤ ``budget``."""
    cp = _cvxpy()
    s = np.linspace(s0, 1.0, max(50, round(nodes * (1.0 - s0))) + 1)
    gr = make_grid(pr, s)
    N, n = gr.fp.shape
    b = cp.Variable(N + 1)
    a = (b[1:] - b[:-1]) / (2 * gr.ds)
    bm = 0.5 * (b[1:] + b[:-1])
    rt = cp.sqrt(b)
    T = cp.sum(cp.multiply(2 * gr.ds, cp.inv_pos(rt[1:] + rt[:-1])))
    fric = bool(np.any(gr.nu != 0) or (gr.lnu is not None and np.any(gr.lnu != 0)) or pr.coulomb is not None)
    bm0 = np.full(N, 1e-2)
    b0 = sd0 * sd0
    wall0 = time.perf_counter()
    solve_s, last_T, res_b, status, done = 0.0, math.inf, None, "not run", 0
    ones = np.ones((1, n))
    A = cp.reshape(a, (N, 1), order="C") @ ones
    B = cp.reshape(bm, (N, 1), order="C") @ ones
    for _ in range(passes if fric else 1):
        done += 1
        cons = [b[0] == b0, b[N] == 0, b >= 0]
        fv, fs = _friction_lin(pr, gr, bm0, False) if fric else (np.zeros((N, n)), np.zeros((N, n)))
        tau = cp.multiply(gr.m, A) + cp.multiply(gr.c + fs, B) + (gr.g + fv - fs * bm0[:, None])
        if budget is not None:
            e = cp.multiply(gr.w_abs, cp.abs(tau)) + cp.multiply(gr.w_lin, tau)
            W = cp.sum(cp.multiply(gr.ds[:, None] * ones, e))
            if pr.energy_model == "dynamic" and pr.copper is not None:
                # κ τ² / √bm ≤ p  ⇔  τ² ≤ p r with r ≤ √bm (rotated cone)
                p = cp.Variable((N, n))
                r = cp.Variable(N)
                cons.append(r <= cp.sqrt(bm))
                R = cp.reshape(r, (N, 1), order="C") @ ones
                cons.append(
                    cp.SOC(
                        cp.vec(p + R, order="C"),
                        cp.vstack([cp.vec(2 * tau, order="C"), cp.vec(p - R, order="C")]),
                        axis=0,
                    )
                )
                W = W + cp.sum(cp.multiply(gr.ds[:, None] * pr.copper[None, :], p))
            cons.append(budget >= W)
        if gr.lm is not None and np.any(np.isfinite(pr.tau_max)):
            if gr.lc is None or gr.lg is None:
                raise OptimumError("torque limits need the dynamic tables")
            lv, ls = _friction_lin(pr, gr, bm0, True) if fric else (np.zeros((N, n)), np.zeros((N, n)))
            taul = cp.multiply(gr.lm, A) + cp.multiply(gr.lc + ls, B) + (gr.lg + lv - ls * bm0[:, None])
            cons += [cp.abs(taul[:, i]) <= pr.tau_max[i] for i in range(n) if math.isfinite(pr.tau_max[i])]
        if np.any(np.isfinite(pr.acc_max)):
            qdd = cp.multiply(gr.fpp, B) + cp.multiply(gr.fp, A)
            cons += [cp.abs(qdd[:, i]) <= pr.acc_max[i] for i in range(n) if math.isfinite(pr.acc_max[i])]
        if np.any(np.isfinite(pr.vel_max)):
            with np.errstate(divide="ignore"):
                bv = np.min((pr.vel_max[None, :] / np.abs(gr.fp_node)) ** 2, axis=1)
            idx = np.nonzero(np.isfinite(bv))[0]
            idx = idx[(idx > 0) & (idx < N)]
            if idx.size:
                cons.append(b[idx] <= bv[idx])
        prob = cp.Problem(cp.Minimize(T), cons)
        try:
            with warnings.catch_warnings():  # "optimal_inaccurate" is reported in the status instead
                warnings.simplefilter("ignore")
                prob.solve(solver=cp.CLARABEL)
        except cp.SolverError as exc:
            status = f"solver error: {exc}"
            break
        status = str(prob.status)
        solve_s += float(prob.solver_stats.solve_time or 0.0)
        if b.value is None:
            break
        res_b = np.maximum(np.asarray(b.value, dtype=float), 0.0)
        res_b[0], res_b[-1] = b0, 0.0
        Tn = profile_time(gr, res_b)
        bm0 = 0.5 * (res_b[1:] + res_b[:-1])
        if abs(Tn - last_T) < 1e-6 * Tn:
            break
        last_T = Tn
    wall = time.perf_counter() - wall0
    if res_b is None or status not in ("optimal", "optimal_inaccurate"):
        return Yardstick(status, s, None, math.inf, math.nan, solve_s, wall, done)
    return Yardstick(status, s, res_b, profile_time(gr, res_b), profile_energy(pr, gr, res_b), solve_s, wall, done)


def line_problem(length: float = 2.0, inertia: float = 0.5, tau_max: float = 1.0, grid_n: int = 257) -> Problem:
    """One joint ``q = L s`` of inertia ``m``, no gravity or friction: the closed-form case."""
    path = np.zeros((grid_n, 4, 1))
    path[:, 0, 0] = length * np.linspace(0, 1, grid_n)
    path[:, 1, 0] = length
    dyn = np.zeros((grid_n, 8, 1))
    dyn[:, 0, 0] = inertia * length  # m = M f'
    inf = np.array([math.inf])
    return Problem(path, dyn, "dynamic", False, 0.0, None, None, 0.0, np.array([tau_max]), inf, inf.copy())


def closed_form_time(length: float, inertia: float, tau_max: float, energy: float) -> float:
    """Bang–coast–bang at |τ| = τ_max to the coasting speed ``v = √(E/m)`` (accelerating costs
    ``m v²/2`` and so does the paid braking): ``T = L/v + v m / τ_max``."""
    v = math.sqrt(energy / inertia)
    if inertia * v * v / tau_max > length:
        raise ValueError("budget too large: the profile never coasts (triangular, the budget is slack)")
    return length / v + v * inertia / tau_max


# -------------------------------------------------------------------------------- closed loop
@dataclass
class ClosedLoop:
    """One closed-loop run of the planner with its own model as the meter."""

    time: float
    budget0: float
    budget_left: float
    finished: bool
    final_speed: float
    peak_tau_plan: float
    peak_tau_exec: float
    drop_state: tuple[float, float, float, float] | None  #: (t, s, ṡ, budget after) at the drop
    replans: int
    in_progress_ticks: int
    statuses: dict[str, int]
    cold_ms: float

    @property
    def left_pct(self) -> float:
        return 100.0 * self.budget_left / self.budget0


def run_closed_loop(
    planner: OptimalPlanner,
    budget0: float,
    drop_at_s: float | None = None,
    drop_fraction: float = 0.3,
    max_time_s: float = 300.0,
) -> ClosedLoop:
    """Resets ``planner`` to ``budget0`` (the cold plan) and runs it to rest, ``budget -=
    energy_tick`` every tick; ``drop_at_s``: remove ``drop_fraction`` of the remaining budget there."""
    t0 = time.perf_counter()
    planner.reset(budget0)
    cold_ms = (time.perf_counter() - t0) * 1e3
    dt = planner.lifted.dt_s
    tau = np.array(Problem.of(planner).tau_max)
    torque_limited = bool(np.any(np.isfinite(tau)))
    t, replans, progress = 0.0, 0, 0
    peak_plan, peak_exec = planner.cold_plan.peak_tau_ratio, 0.0
    statuses: dict[str, int] = {}
    drop_state = None

    def on_tick(tick: OpenLoopTick) -> None:
        nonlocal t, replans, progress, peak_plan, peak_exec, drop_state
        t += dt  # summed tick by tick, as the table has always timed the run
        if tick.status == StepStatus.PREDICTED:
            replans += 1
            lp = planner.last_plan
            statuses[lp.status.name] = statuses.get(lp.status.name, 0) + 1
            peak_plan = max(peak_plan, lp.peak_tau_ratio)
        if int(planner.out.raw.flags) & TimingFlags.IN_PROGRESS:
            progress += 1
        if torque_limited:
            peak_exec = max(peak_exec, float(np.max(np.abs(planner.model_torque) / tau)))
        if tick.dropped:
            s_now, sd_now, _ = planner.state
            drop_state = (t, s_now, sd_now, tick.budget)

    drop = None if drop_at_s is None else BudgetDrop(drop_fraction, at_s=drop_at_s)
    run = run_open_loop(planner, budget0, drop, max_ticks=int(max_time_s / dt) + 1, on_tick=on_tick)
    budget, status = run.budget_left, run.status
    rest = planner.time_at_rest
    return ClosedLoop(
        time=rest if math.isfinite(rest) else t,
        budget0=budget0,
        budget_left=budget,
        finished=status == StepStatus.FINISHED,
        final_speed=planner.state[1],
        peak_tau_plan=peak_plan,
        peak_tau_exec=peak_exec,
        drop_state=drop_state,
        replans=replans,
        in_progress_ticks=progress,
        statuses=statuses,
        cold_ms=cold_ms,
    )


def scenario_optimal_planner(
    scenario: str, overrides: Sequence[str] = (), variant: str | None = "optimal", budget: float | None = None
) -> tuple[OptimalPlanner, Any]:
    """The scenario's optimal-timing planner (``planner.timing = "optimal"`` forced)."""
    from sim.scenarios.config import load_scenario
    from sim.scenarios.runner import scenario_planner

    cfg = load_scenario(scenario, [*overrides, 'planner.timing="optimal"'], variant=variant)
    pl = scenario_planner(cfg, cfg.budget.initial if budget is None else budget)
    if not isinstance(pl, OptimalPlanner):  # pragma: no cover - forced above
        raise OptimumError(f"{scenario}: not the optimal timing")
    return pl, cfg


# ------------------------------------------------------------------------------------- tables
MULTIPLES = (1.1, 1.5, 2.5, 4.0)
TABLE_SCENARIOS = ("rr-planar", "tetis-joint")


@dataclass
class TableRow:
    scenario: str
    multiple: float
    budget: float
    drop: bool
    time: float
    yardstick: float
    ratio: float
    left_pct: float
    final_speed: float
    peak_tau_plan: float
    peak_tau_exec: float
    replans: int
    in_progress_ticks: int
    statuses: dict[str, int]
    note: str


def ratio_table(
    scenarios: Sequence[str] = TABLE_SCENARIOS,
    multiples: Sequence[float] = MULTIPLES,
    nodes: int = 2000,
    progress: Callable[[str], None] | None = None,
) -> list[TableRow]:
    """Completion ÷ yardstick and the budget left at rest, model meter, with and without a 30 %
    drop of the remaining budget at s = 0.5 (the drop rows' yardstick: the time to the drop plus
    the minimum time from the state there with the budget left after it)."""
    rows: list[TableRow] = []
    for name in scenarios:
        pl, _ = scenario_optimal_planner(name, ['planner.short_budget="finish"'], budget=1e12)
        pr = Problem.of(pl)
        floor = pr.floor()
        for k in multiples:
            E = k * floor
            ys = solve(pr, E, nodes=nodes)
            for drop in (False, True):
                cl = run_closed_loop(pl, E, 0.5 if drop else None)
                ref, note = ys.time, ""
                if drop and cl.drop_state is not None:
                    td, sd_s, sd_v, bd = cl.drop_state
                    y2 = solve(pr, bd, s0=sd_s, sd0=sd_v, nodes=nodes)
                    ref = td + y2.time
                    if not math.isfinite(y2.time):
                        note = (
                            f"infeasible after the drop: {bd:.5g} left at s = {sd_s:.3f} is below the least "
                            f"energy from there (the yardstick finds no profile; finish policy: overspend reported)"
                        )
                rows.append(
                    TableRow(
                        name,
                        k,
                        E,
                        drop,
                        cl.time,
                        ref,
                        cl.time / ref if math.isfinite(ref) else math.nan,
                        cl.left_pct,
                        cl.final_speed,
                        cl.peak_tau_plan,
                        cl.peak_tau_exec,
                        cl.replans,
                        cl.in_progress_ticks,
                        cl.statuses,
                        note,
                    )
                )
                if progress is not None:
                    progress(format_row(rows[-1]))
    return rows


TABLE_HEAD = (
    "| scenario | budget × floor | drop at s = 0.5 | T [s] | yardstick [s] | ratio | left at rest [%] "
    "| final ṡ | peak τ/τ_max plan / executed | re-plans | ticks in progress | note |\n"
    "|---|---:|---|---:|---:|---:|---:|---:|---|---:|---:|---|"
)


def format_row(r: TableRow) -> str:
    peak = "—" if r.peak_tau_plan == 0.0 else f"{r.peak_tau_plan:.3f} / {r.peak_tau_exec:.3f}"
    ratio = "—" if not math.isfinite(r.ratio) else f"{r.ratio:.4f}"
    yard = "infeasible" if not math.isfinite(r.yardstick) else f"{r.yardstick:.4f}"
    return (
        f"| {r.scenario} | {r.multiple:g} | {'30 %' if r.drop else '—'} | {r.time:.4f} | {yard} | {ratio} | "
        f"{r.left_pct:+.3f} | {r.final_speed:.1e} | {peak} | {r.replans} | {r.in_progress_ticks} | {r.note} |"
    )


@dataclass
class ModelErrorRow:
    scenario: str
    correction: str
    w_ref: float
    budget: float
    finished: bool
    left_pct: float
    duration_s: float
    kappa: float | None
    work_over_model: float


def model_error_table(
    scenarios: Sequence[str] = TABLE_SCENARIOS, factor: float = 1.5, progress: Callable[[str], None] | None = None
) -> list[ModelErrorRow]:
    """The ``-optimal`` variants with their unmodelled payload, the dynamic model, the plant-work
    meter, budget ``factor`` × the default run's work (``tools/scenario_runs.py``'s reference: the
    thesis timing at its ``v0`` held), online model correction and none."""
    from sim.scenarios.config import load_scenario
    from sim.scenarios.runner import run_scenario
    from tools.scenario_runs import REFERENCE, run_figures

    out: list[ModelErrorRow] = []
    for name in scenarios:
        ref = run_figures(name, [*REFERENCE, 'controller.setpoint_extrapolation="cubic"'])
        w = float(ref["totals"]["plant-work"])
        for corr in ("none", "online"):
            ov = [
                "budget.disturbances=[]",
                'budget.meter="plant-work"',
                "budget.measured_per_model=1.0",
                f"budget.initial={factor * w!r}",
                f'planner.model_correction="{corr}"',
                f"run.max_time_s={3.0 * float(ref['duration']):.6g}",
            ]
            sm = run_scenario(load_scenario(name, ov, variant="optimal")).summary
            mc = sm.get("model_correction") or {}
            tot = sm["meter_totals"]
            out.append(
                ModelErrorRow(
                    name,
                    corr,
                    w,
                    factor * w,
                    bool(sm["finished"]),
                    100.0 * float(sm["budget_left_fraction"]),
                    float(sm["duration_s"]),
                    mc.get("kappa"),
                    float(tot["plant-work"]) / max(float(tot["model"]), 1e-300),
                )
            )
            if progress is not None:
                progress(f"{name} correction={corr}: left {out[-1].left_pct:+.3f} %")
    return out


def format_model_error(rows: Sequence[ModelErrorRow]) -> str:
    lines = [
        "| scenario | correction | W_ref [J] | budget [J] | at rest at s = 1 | left [% of initial] | "
        "duration [s] | κ at the end | plant work ÷ model |",
        "|---|---|---:|---:|---|---:|---:|---:|---:|",
    ]
    for r in rows:
        kappa = "—" if r.kappa is None else f"{r.kappa:.3f}"
        ok = " ✓" if r.finished and abs(r.left_pct) <= 0.5 else ""
        lines.append(
            f"| {r.scenario} | {r.correction} | {r.w_ref:.5g} | {r.budget:.5g} | "
            f"{'yes' if r.finished else 'no'} | {r.left_pct:+.3f}{ok} | {r.duration_s:.3f} | {kappa} | "
            f"{r.work_over_model:.3f} |"
        )
    return "\n".join(lines)


# --------------------------------------------------------------------------------------- plot
def plot(path: Path, pr: Problem, ys: Yardstick, planner_trace: tuple[F64, F64] | None, title: str) -> Path:
    """ṡ(s) of the yardstick and the planner's closed loop, with the joint-speed limit curve."""
    matplotlib = require("matplotlib", "ebplan optimum --plot")
    matplotlib.use("Agg")
    plt = require("matplotlib.pyplot", "ebplan optimum --plot")
    fig, ax = plt.subplots(figsize=(9, 4.5))
    if ys.b is not None:
        ax.plot(ys.s, np.sqrt(ys.b), label=f"yardstick (Clarabel), T = {ys.time:.4f} s")
    if planner_trace is not None:
        ax.plot(planner_trace[0], planner_trace[1], "--", label="planner, closed loop")
    s = np.linspace(0, 1, 2001)
    if np.any(np.isfinite(pr.vel_max)):
        fp = np.abs(pr.sample(s)["fp"])
        with np.errstate(divide="ignore"):
            ax.plot(s, np.min(pr.vel_max / fp, axis=1), ":", label="joint-speed limit curve")
    ax.set_xlabel("s")
    ax.set_ylabel("ṡ [1/s]")
    ax.set_title(title)
    ax.legend()
    ax.grid(True, alpha=0.3)
    top = 1.2 * float(np.max(np.sqrt(ys.b))) if ys.b is not None else None
    if top:
        ax.set_ylim(0, top)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# --------------------------------------------------------------------------------------- CLI
def _jsonable(x: Any) -> Any:
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    return x


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """The arguments of ``ebplan optimum``."""
    ap.add_argument("scenario", nargs="?", metavar="SCENARIO", help="built-in scenario name or a .toml file")
    ap.add_argument("--variant", default="optimal", help="scenario variant (default: optimal)")
    ap.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario field (the value parsed as TOML; repeatable)",
    )
    ap.add_argument("--nodes", type=int, default=2000, help="yardstick segments (default 2000)")
    ap.add_argument("--plot", metavar="DIR", help="write DIR/optimum.png: ṡ(s) of both, the limit curve")
    ap.add_argument("--table", action="store_true", help="the closed-loop ratio / budget table")
    ap.add_argument("--model-error", action="store_true", help="the unmodelled-payload closure table")
    ap.add_argument("--quick", action="store_true", help="--table: tetis-joint only, budgets 1.5 and 4")
    ap.add_argument("--json", metavar="FILE", help="write the records to this file")


def run(args: argparse.Namespace) -> int:
    """``ebplan optimum``; exit 0, or 2 on a bad scenario (a missing extra: MissingExtraError)."""
    try:
        _cvxpy()
        if args.table:
            scen = ("tetis-joint",) if args.quick else TABLE_SCENARIOS
            mult = (1.5, 4.0) if args.quick else MULTIPLES
            print(TABLE_HEAD)
            rows = ratio_table(scen, mult, nodes=args.nodes, progress=print)
            if args.json:
                Path(args.json).write_text(json.dumps(_jsonable([asdict(r) for r in rows]), indent=1))
            return 0
        if args.model_error:
            mrows = model_error_table(progress=lambda m: print(m, file=sys.stderr))
            print(format_model_error(mrows))
            if args.json:
                Path(args.json).write_text(json.dumps(_jsonable([asdict(r) for r in mrows]), indent=1))
            return 0
        if not args.scenario:
            print("ebplan optimum: error: a SCENARIO, or --table / --model-error", file=sys.stderr)
            return 2
        return _one(args)
    except OptimumError as exc:
        print(f"ebplan optimum: error: {exc}", file=sys.stderr)
        return 2


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="ebplan optimum", description=__doc__.splitlines()[0] if __doc__ else None)
    add_arguments(ap)
    return run(ap.parse_args(list(sys.argv[1:] if argv is None else argv)))


def _one(args: argparse.Namespace) -> int:
    from controller.config import ConfigError

    try:
        pl, cfg = scenario_optimal_planner(
            args.scenario, [*args.overrides, 'planner.short_budget="finish"'], variant=args.variant
        )
    except (ConfigError, OSError) as exc:
        raise OptimumError(str(exc)) from exc
    pr = Problem.of(pl)
    budget = float(cfg.budget.initial)
    ys = solve(pr, budget, nodes=args.nodes)
    floor = pr.floor()
    cl = run_closed_loop(pl, budget)
    s_tr, sd_tr = _trace_sd(pl, budget)
    print(
        f"{cfg.name}: budget {budget:.6g} ({budget / floor:.3g} × the quasi-static floor {floor:.6g})"
        if floor > 0
        else f"{cfg.name}: budget {budget:.6g}"
    )
    print(
        f"yardstick (cvxpy + Clarabel, {args.nodes} segments): {ys.status}, minimum time {ys.time:.5f} s, "
        f"energy {ys.energy:.6g}, peak |τ|/τ_max {peak_torque_ratio(pr, make_grid(pr, ys.s), ys.b):.4f}"
        if ys.b is not None
        else f"yardstick: {ys.status}"
    )
    print(f"  solve {ys.solve_s * 1e3:.0f} ms (Clarabel), {ys.wall_s * 1e3:.0f} ms wall, {ys.passes} pass(es)")
    print(
        f"planner, closed loop (its own model as the meter): {cl.time:.5f} s, ratio "
        f"{cl.time / ys.time:.4f}, budget left at rest {cl.left_pct:+.3f} %, final ṡ {cl.final_speed:.1e}, "
        f"binding: {pl.binding}"
    )
    if ys.b is not None:
        print("profile (s, ṡ) of the yardstick:")
        for k in np.linspace(0, ys.s.size - 1, 11).astype(int):
            print(f"  s = {ys.s[k]:.3f}  ṡ = {math.sqrt(max(ys.b[k], 0.0)):.5f}")
    if args.plot:
        out = plot(Path(args.plot) / "optimum.png", pr, ys, (s_tr, sd_tr), f"{cfg.name}, budget {budget:.5g}")
        print(f"  wrote {out}")
    return 0


def _trace_sd(pl: OptimalPlanner, budget: float) -> tuple[F64, F64]:
    """(s, ṡ) of a closed-loop run (model meter), the last tick's setpoint included, for the plot."""
    pl.reset(budget)
    run = run_open_loop(pl, budget, max_ticks=10**6, record=True)
    if not run.ended:
        return run.s, run.sd
    return np.append(run.s, pl.out.s), np.append(run.sd, pl.out.sd)


if __name__ == "__main__":
    raise SystemExit(main())
