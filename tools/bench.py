"""``ebplan bench``: cost of one prediction (horizon energy + ∂J/∂v) of the planner kernel.

Measured on the rr-planar path of the thesis (10 turns, ``a = 3e-4``, ``Δt = 0.01``), from
rest, with ``v`` chosen so that the horizon is 1e3, 1e4 and 1e5 samples. Each mode is timed
side by side with a plain per-sample Python loop computing the same per-sample energy in the
same run, so the ratio survives a noisy machine. ``energy_rel_diff`` is the strided energy
against the exact one (for the exact mode: the exact kernel against the Python loop).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path as FsPath
from typing import Any

import numpy as np
import numpy.typing as npt

from controller.extras import MissingExtraError, require
from controller.planner import LiftedSystem, Planner, PlannerParams, Timing
from controller.planner.lifted import thesis_system
from sim.thesis import rr_planar_path

HORIZONS = (1_000, 10_000, 100_000)


@dataclass
class BenchRecord:
    mode: str
    horizon: int
    median_us: float
    p99_us: float
    naive_median_us: float
    energy_rel_diff: float
    nodes: int
    with_armijo_update_median_us: float


def naive_energy(v: float, lifted: LiftedSystem, omega: float) -> float:
    """Plain Python: propagate z sample by sample and sum eq. 4.2 on the analytic path."""
    ad = lifted.ad.tolist()
    bd = lifted.bd.tolist()
    s = sd = sdd = 0.0
    total = 0.0
    while s < 1.0:
        th = omega * s
        fp0, fp1 = omega * math.cos(th), -omega * math.sin(th)
        fpp0, fpp1 = -omega * omega * math.sin(th), -omega * omega * math.cos(th)
        total += abs(fp0) * abs(fpp0 * sd * sd + fp0 * sdd) + abs(fp1) * abs(fpp1 * sd * sd + fp1 * sdd)
        s, sd, sdd = (
            ad[0][0] * s + ad[0][1] * sd + ad[0][2] * sdd + bd[0] * v,
            ad[1][0] * s + ad[1][1] * sd + ad[1][2] * sdd + bd[1] * v,
            ad[2][0] * s + ad[2][1] * sd + ad[2][2] * sdd + bd[2] * v,
        )
    return total


def _time(fn: Callable[[], object], repeats: int) -> npt.NDArray[np.float64]:
    out = np.empty(repeats)
    for k in range(repeats):
        t0 = time.perf_counter()
        fn()
        out[k] = time.perf_counter() - t0
    return out * 1e6


def run(nodes: int = 1024, repeats: int = 300, naive_repeats: int = 3) -> list[BenchRecord]:
    a_z, b_z = thesis_system(3e-4)
    path = rr_planar_path()
    records: list[BenchRecord] = []
    for horizon in HORIZONS:
        lifted = LiftedSystem(a_z, b_z, 0.01, horizon + 16)
        v = lifted.v_for_horizon(horizon)

        def naive(v: float = v, lifted: LiftedSystem = lifted) -> None:
            naive_energy(v, lifted, 20 * math.pi)

        naive_us = _time(naive, naive_repeats)
        e_naive = naive_energy(v, lifted, 20 * math.pi)
        exact_energy = math.nan
        for mode, stride in (("exact", 0), ("strided", nodes)):
            planner = Planner(path, lifted, PlannerParams(mu=1.0, stride_nodes=stride), v0=v)
            probe = planner.prediction_probe((0.0, 0.0, 0.0), m_hint=horizon)

            def once(fn: Any = probe.predict, v: float = v) -> None:
                fn(v)

            samples = _time(once, repeats if horizon < 100_000 or stride else max(30, repeats // 10))
            energy = probe.J

            def upd(fn: Any = probe.update, v: float = v, budget: float = 0.5 * energy) -> None:
                fn(v, budget)

            upd_us = _time(upd, max(30, repeats // 5) if stride or horizon < 100_000 else 20)
            if mode == "exact":
                exact_energy = energy
                diff = abs(energy - e_naive) / abs(e_naive)
            else:
                diff = abs(energy - exact_energy) / abs(exact_energy)
            records.append(
                BenchRecord(
                    mode=mode,
                    horizon=horizon,
                    median_us=float(np.median(samples)),
                    p99_us=float(np.percentile(samples, 99)),
                    naive_median_us=float(np.median(naive_us)),
                    energy_rel_diff=float(diff),
                    nodes=stride if stride else horizon,
                    with_armijo_update_median_us=float(np.median(upd_us)),
                )
            )
    return records


def format_table(records: list[BenchRecord]) -> str:
    head = (
        f"{'mode':8} {'horizon':>8} {'nodes':>7} {'median µs':>10} {'p99 µs':>9} "
        f"{'python loop µs':>15} {'speed-up':>9} {'energy rel diff':>16} {'update µs':>10}"
    )
    rows = [head, "-" * len(head)]
    rows.extend(
        f"{r.mode:8} {r.horizon:>8} {r.nodes:>7} {r.median_us:>10.1f} {r.p99_us:>9.1f} "
        f"{r.naive_median_us:>15.0f} {r.naive_median_us / r.median_us:>8.0f}x "
        f"{r.energy_rel_diff:>16.2e} {r.with_armijo_update_median_us:>10.1f}"
        for r in records
    )
    return "\n".join(rows)


def main(
    json_path: str | None = None,
    nodes: int = 1024,
    repeats: int = 300,
    mode: str = "all",
    rounds: int = 5,
    optimal_nodes: int = 1000,
) -> int:
    """``ebplan bench``: the thesis planner's prediction cost (mode ``thesis``), the optimal
    timing's re-plan cost beside TOPP-RA and the yardstick (mode ``optimal``), or both. The JSON
    holds ``{"thesis": [...], "optimal": {...}}``."""
    out: dict[str, Any] = {}
    if mode in ("all", "thesis"):
        records = run(nodes=nodes, repeats=repeats)
        print(
            "one prediction (energy + dJ/dv) on the rr-planar path, from rest; "
            "update = prediction + Newton step + Armijo trial"
        )
        print(format_table(records))
        out["thesis"] = [asdict(r) for r in records]
    if mode in ("all", "optimal"):
        ob = run_optimal(rounds=rounds, nodes=optimal_nodes)
        print(format_optimal(ob))
        out["optimal"] = asdict(ob)
    if json_path:
        FsPath(json_path).write_text(json.dumps(out, indent=2))
    return 0


# ---------------------------------------------------------------------------- optimal timing
@dataclass
class OptimalBench:
    """The optimal timing's re-plan cost beside TOPP-RA and the yardstick, in the same run (ms)."""

    scenario: str
    nodes: int
    rounds: int
    warm: dict[str, float]  #: re-plan ticks of closed loops without a budget jump
    after_jump: dict[str, float]  #: the re-plan ticks after a 5 % budget cut until a plan is taken (per call)
    follow: dict[str, float]  #: ticks without a re-plan (the follower only)
    iterations: dict[str, float]  #: Newton iterations per finished re-plan
    cold: dict[str, float]
    toppra: dict[str, float] | None
    copp_topp2_ra: dict[str, float] | None  #: copp-py TOPP2-RA solve, torque limits, no energy
    copp_topp3_lp: dict[str, float] | None  #: copp-py TOPP3-LP (linearised at TOPP2-RA), torque + jerk
    yardstick_wall: dict[str, float] | None
    yardstick_solve: dict[str, float] | None
    notes: list[str]


def _stats(a: list[float]) -> dict[str, float]:
    x = np.asarray(a, dtype=float)
    if not x.size:
        return {"calls": 0.0}
    return {
        "calls": float(x.size),
        "median": float(np.median(x)),
        "p90": float(np.percentile(x, 90)),
        "p99": float(np.percentile(x, 99)),
        "max": float(np.max(x)),
    }


def _toppra_solver(planner: Any, robot: Any, nodes: int) -> Callable[[], object] | None:
    """A TOPP-RA solve of the planner's path under its torque limits (no energy), or None."""
    try:
        ta = require("toppra", "ebplan bench --mode optimal (TOPP-RA)")
        algo = require("toppra.algorithm", "ebplan bench --mode optimal (TOPP-RA)")
        constraint = require("toppra.constraint", "ebplan bench --mode optimal (TOPP-RA)")
    except MissingExtraError:
        return None
    ta.setup_logging("WARNING")
    s = np.linspace(0, 1, planner.path.grid_n)
    q = planner.path.values(s, order=0)[0]
    path = ta.SplineInterpolator(s, q)
    tau = np.array([float(x) for x in planner.timing.tau_max])
    lim = np.stack([-tau, tau], axis=1)
    tc = constraint.JointTorqueConstraint(
        robot.inverse_dynamics,
        lim,
        np.zeros(tau.size),
        discretization_scheme=constraint.DiscretizationType.Interpolation,
    )
    grid = np.linspace(0, 1, nodes + 1)

    def solve() -> object:
        inst = algo.TOPPRA([tc], path, gridpoints=grid, parametrizer="ParametrizeConstAccel")
        return inst.compute_parameterization(0, 0)

    return solve


#: the joint jerk limit of the copp TOPP3-LP row [rad/s³] (binding on tetis-joint: 2.17 s against 1.00)
COPP_JERK = 200.0


def _copp_problem(planner: Any, nodes: int, notes: list[str]) -> Any:
    """copp-py's TOPP2-RA / TOPP3-LP on the planner's path (tools.copp_reference), or None."""
    from controller.robot import builtin

    try:
        from tools.copp_reference import copp_problem

        return copp_problem(planner, builtin("tetis").inverse_dynamics, nodes, jerk=np.full(planner.dim, COPP_JERK))
    except MissingExtraError:
        notes.append("copp-py not installed (the bench extra): no copp TOPP2-RA / TOPP3 timing")
        return None


class _TimedStep:
    """A planner whose ``step`` is timed, one call at a time (``last_ms``: the wall time of the
    last call, ctypes included), for the open loop (``sim.openloop``)."""

    def __init__(self, planner: Timing) -> None:
        self._planner = planner
        self.out = planner.out
        self.last_ms = math.nan

    def step(self, budget: float) -> int:
        t0 = time.perf_counter()
        status = self._planner.step(budget)
        self.last_ms = (time.perf_counter() - t0) * 1e3
        return status


def run_optimal(rounds: int = 5, nodes: int = 1000) -> OptimalBench:
    """tetis-joint, dynamic model, the Tetis torque limits, ``nodes`` segments: closed loops (model
    meter, the variant's re-plan rate) at 1.1 / 1.5 / 2.5 × the floor, one of them with a 5 % cut of
    the budget at s = 0.4; one cold plan per budget; one TOPP-RA solve and one yardstick solve per
    round, interleaved (the machine's noise hits all alike). Times are wall times of the calls
    (ctypes included for the planner)."""
    from controller.planner import StepStatus
    from controller.planner.optimal import TimingFlags
    from controller.robot import builtin
    from sim.openloop import BudgetDrop, OpenLoopTick, run_open_loop
    from tools.optimum import Problem, scenario_optimal_planner, solve

    pl, cfg = scenario_optimal_planner(
        "tetis-joint", [f"planner.optimal.nodes={nodes}", 'planner.short_budget="finish"'], budget=1e12
    )
    pr = Problem.of(pl)
    floor = pr.floor()
    top = _toppra_solver(pl, builtin("tetis"), nodes)
    notes: list[str] = []
    try:
        require("cvxpy", "ebplan bench --mode optimal (the yardstick)")
        have_cvx = True
    except MissingExtraError:
        have_cvx = False
        notes.append("cvxpy not installed (the bench extra): no yardstick timing")
    if top is None:
        notes.append("toppra not installed (the bench extra): no TOPP-RA timing")
    copp = _copp_problem(pl, nodes, notes)
    warm: list[float] = []
    jump: list[float] = []
    follow: list[float] = []
    its, cold, tp, yw, ys, c2, c3 = [], [], [], [], [], [], []
    timed = _TimedStep(pl)
    for _ in range(rounds):
        for k, cut in ((1.1, False), (1.5, True), (2.5, False)):
            e0 = k * floor
            t0 = time.perf_counter()
            pl.reset(e0)
            cold.append((time.perf_counter() - t0) * 1e3)
            after = False

            def on_tick(tick: OpenLoopTick) -> None:
                nonlocal after
                flags = int(pl.out.raw.flags)
                replan = tick.status == StepStatus.PREDICTED or bool(flags & TimingFlags.IN_PROGRESS)
                (jump if replan and after else warm if replan else follow).append(timed.last_ms)
                if tick.status == StepStatus.PREDICTED:
                    its.append(float(pl.out.raw.pred.evaluations))
                    after = False
                if tick.dropped:
                    after = True

            run_open_loop(timed, e0, BudgetDrop(0.05, at_s=0.4) if cut else None, max_ticks=100_000, on_tick=on_tick)
        if top is not None:
            t0 = time.perf_counter()
            top()
            tp.append((time.perf_counter() - t0) * 1e3)
        if copp is not None:
            t2, a2 = copp.topp2_ra()
            c2.append(t2 * 1e3)
            t3, _ = copp.topp3_lp(a2)
            c3.append(t3 * 1e3)
        if have_cvx:
            t0 = time.perf_counter()
            y = solve(pr, 1.5 * floor, nodes=nodes)
            yw.append((time.perf_counter() - t0) * 1e3)
            ys.append(y.solve_s * 1e3)
    return OptimalBench(
        scenario=cfg.name,
        nodes=nodes,
        rounds=rounds,
        warm=_stats(warm),
        after_jump=_stats(jump),
        follow=_stats(follow),
        iterations=_stats(its),
        cold=_stats(cold),
        toppra=_stats(tp) if tp else None,
        copp_topp2_ra=_stats(c2) if c2 else None,
        copp_topp3_lp=_stats(c3) if c3 else None,
        yardstick_wall=_stats(yw) if yw else None,
        yardstick_solve=_stats(ys) if ys else None,
        notes=notes,
    )


def format_optimal(b: OptimalBench) -> str:
    base = b.warm.get("median", math.nan)
    lines = [
        f"optimal timing, {b.scenario}, dynamic model, Tetis torque limits, N = {b.nodes} segments, {b.rounds} rounds",
        "| call | calls | median [ms] | p90 | p99 | max | ÷ warm median |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for name, st in (
        ("re-plan tick, warm (no budget jump)", b.warm),
        ("re-plan tick after a 5 % budget cut (anytime, per call)", b.after_jump),
        ("tick without a re-plan (follower)", b.follow),
        ("cold plan (reset, before moving)", b.cold),
        ("TOPP-RA, torque limits, no energy", b.toppra),
        ("copp TOPP2-RA, torque limits, no energy (solve)", b.copp_topp2_ra),
        (f"copp TOPP3-LP, torque + jerk {COPP_JERK:g} rad/s³, no energy (solve)", b.copp_topp3_lp),
        ("yardstick, cvxpy + Clarabel (wall)", b.yardstick_wall),
        ("yardstick, Clarabel solve_time", b.yardstick_solve),
    ):
        if st is None or not st.get("calls"):
            lines.append(f"| {name} | 0 | — | — | — | — | — |")
            continue
        lines.append(
            f"| {name} | {st['calls']:.0f} | {st['median']:.3f} | {st['p90']:.3f} | {st['p99']:.3f} | "
            f"{st['max']:.3f} | {st['median'] / base:.1f} |"
        )
    if b.iterations.get("calls"):
        lines.append(
            f"Newton iterations per finished re-plan: median {b.iterations['median']:.0f}, "
            f"p99 {b.iterations['p99']:.0f}, max {b.iterations['max']:.0f}"
        )
    lines.extend(b.notes)
    return "\n".join(lines)
