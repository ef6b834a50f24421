"""``python -m tools.plan_bounds``: the plan bounds' estimates against measurements, on this machine.

Three tables (``docs/plan-bounds.md`` quotes them):

1. the preparation's cost by grid size (``path.grid_n``) on the demo: the tabulated path, the energy
   tables (Pinocchio, 9 RNEA calls per node), a task path's IK; seconds per node measured;
2. the largest configuration each bound accepts, found by bisection on the estimate alone (the
   demo with each timing; its grid, its run duration), then prepared for real: ``build_motion`` and
   the guard's start check, timed, with the tracemalloc peak and the process's RSS growth;
3. the estimate against the measurement for every shipped configuration.

``--quick`` skips the largest configurations (minutes on 2 shared cores). Load changes the
seconds by a factor up to ~2 here: the table says the load average at its start.
"""

from __future__ import annotations

import argparse
import gc
import os
import resource
import time
import tracemalloc
from collections.abc import Callable, Sequence

from controller.config import ConfigError, ServiceConfig, load_service_config
from controller.config.bounds import PlanShape, service_shape
from controller.robot import builtin, dynamic_tables, joint_path_from_task
from controller.service.guard import start_check
from controller.service.motion import build_motion
from controller.service.tick import guard_limits

NO_TELEMETRY = "telemetry.enabled=false"
TASK_PATH = (
    'path.space="task"',
    "path.offset=[500.0, 57.0, -67.0, 0.0]",
    'path.terms=[{component=0, amplitude=50.0, omega_pi=4.0}, {component=2, amplitude=50.0, omega_pi=4.0, kind="cos"}]',
    "robot.q_seed=[0.1073, -0.4427, 1.806, -1.361]",
)


def shape_of(cfg: ServiceConfig) -> PlanShape:
    return service_shape(cfg, cfg.path, cfg.limits.resolve(cfg.robot.model, len(cfg.drives.axes)))


def grid_costs(grids: Sequence[int]) -> list[str]:
    """Table 1: seconds per node of each piece of the preparation."""
    cfg = load_service_config(None, [NO_TELEMETRY])
    robot = builtin("tetis")
    path = cfg.path.build()
    task_cfg = load_service_config(None, [NO_TELEMETRY, *TASK_PATH])
    task = task_cfg.path.build()
    q0, _ = robot.inverse_kinematics(task.values([0.0], order=0)[0, 0], task_cfg.robot.q_seed or [0.0] * 4)
    rows = ["| grid_n | tabulate | energy tables | per node | IK (task path) | per node |", "|---|---|---|---|---|---|"]
    options = cfg.planner.energy.table_options()
    for g in grids:
        t0 = time.perf_counter()
        table = path.tabulate(g)
        t1 = time.perf_counter()
        dynamic_tables(robot, table, **options)
        t2 = time.perf_counter()
        ik_nodes = min(g, 4097)  # IK beyond: linear in the nodes (measured up to 4097)
        joint_path_from_task(robot, task, q0, grid_n=ik_nodes)
        t3 = time.perf_counter()
        tab_s, dyn_s, ik_s = t1 - t0, t2 - t1, t3 - t2
        rows.append(
            f"| {g} | {tab_s * 1e3:.1f} ms | {dyn_s:.2f} s | {dyn_s / g * 1e6:.0f} µs | "
            f"{ik_s:.2f} s ({ik_nodes} nodes) | {ik_s / ik_nodes * 1e6:.0f} µs |"
        )
    return rows


def refusal(overrides: Sequence[str]) -> str:
    """Why the configuration is refused ("" when accepted)."""
    try:
        load_service_config(None, [NO_TELEMETRY, *overrides])
    except ConfigError as exc:
        return str(exc)
    return ""


def largest(lo: int, hi: int, overrides: Callable[[int], list[str]]) -> tuple[int, str]:
    """The largest integer in [lo, hi] whose configuration the bounds accept (within 0.5 %; lo is
    accepted), and the key that refuses the next one."""
    why = refusal(overrides(hi))
    if not why:
        return hi, "none up to the schema's limit"
    while hi - lo > max(1, lo // 200):
        mid = (lo + hi) // 2
        problem = refusal(overrides(mid))
        lo, hi = (mid, hi) if not problem else (lo, mid)
        why = problem or why
    keys = sorted({k for k in ("loops.max_plan_mib", "loops.max_prepare_s", "loops.max_trace_mib") if k in why})
    return lo, ", ".join(keys) or why[:60]


def prepare(overrides: Sequence[str]) -> tuple[float, float, float, float]:
    """(estimated s, measured s, tracemalloc peak MiB, RSS growth MiB) of build_motion + start check."""
    cfg = load_service_config(None, [NO_TELEMETRY, *overrides])
    estimate = shape_of(cfg)
    gc.collect()
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    tracemalloc.start()
    t = time.perf_counter()
    motion = build_motion(cfg)
    if cfg.guard.start_check:
        units = cfg.budget.initial / cfg.budget.measured_per_model
        start_check(motion.planner, units, guard_limits(cfg, motion.joints), motion.joint_path)
    took = time.perf_counter() - t
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    rss = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss0) / 1024
    del motion
    return estimate.prepare_s, took, peak / 2**20, rss


def largest_accepted(quick: bool) -> list[str]:
    """Table 2: the largest grid and duration each timing is accepted with, prepared for real."""
    rows = [
        "| largest accepted | refused beyond by | estimate: memory, time "
        "| measured: time, tracemalloc peak, RSS growth |",
        "|---|---|---|---|",
    ]
    thesis, linear = 'planner.timing="thesis"', 'planner.energy_model="linearized"'
    cases: list[tuple[str, Callable[[int], list[str]], int, int]] = [
        ("optimal, dynamic model: path.grid_n", lambda g: [f"path.grid_n={g}"], 4097, 1_000_000),
        ("thesis, dynamic model: path.grid_n", lambda g: [thesis, f"path.grid_n={g}"], 4097, 1_000_000),
        ("thesis, linearized: path.grid_n", lambda g: [thesis, linear, f"path.grid_n={g}"], 4097, 1_000_000),
        ("optimal: loops.max_duration_s", lambda d: [f"loops.max_duration_s={d}"], 120, 86_400),
        (
            "thesis: lifted.horizon_max (loops.max_duration_s = 86400)",
            lambda h: [thesis, f"lifted.horizon_max={h}", "loops.max_duration_s=86400", "loops.max_trace_mib=65536"],
            20000,
            5_000_000,
        ),
    ]
    for name, overrides, lo, hi in cases:
        top, nxt = largest(lo, hi, overrides)
        shape = shape_of(load_service_config(None, [NO_TELEMETRY, *overrides(top)]))
        if quick:
            measured = "(--quick)"
        else:
            _, took, peak, rss = prepare(overrides(top))
            measured = f"{took:.2f} s, {peak:.0f} MiB, {rss:.0f} MiB"
        rows.append(f"| {name} = {top} | {nxt} | {shape.memory_mib:.0f} MiB, {shape.prepare_s:.1f} s | {measured} |")
    return rows


def shipped() -> list[str]:
    """Table 3: the estimate against the measurement for the shipped configurations."""
    rows = ["| configuration | estimate: memory, time | measured: time, tracemalloc peak |", "|---|---|---|"]
    for name, overrides in (
        ("demo, optimal", []),
        ("demo, thesis", ['planner.timing="thesis"']),
        (
            "task path (thesis, linearized)",
            [*TASK_PATH, 'planner.timing="thesis"', 'planner.energy_model="linearized"'],
        ),
    ):
        cfg = load_service_config(None, [NO_TELEMETRY, *overrides])
        shape = shape_of(cfg)
        _, took, peak, _ = prepare(overrides)
        rows.append(f"| {name} | {shape.memory_mib:.1f} MiB, {shape.prepare_s:.2f} s | {took:.2f} s, {peak:.1f} MiB |")
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="skip preparing the largest configurations")
    args = parser.parse_args(argv)
    load = os.getloadavg()[0]
    print(f"load average {load:.1f} on {os.cpu_count()} cores\n")
    prepare(["path.grid_n=65", "planner.optimal.nodes=8"])  # imports and caches, once
    grids = (4097, 16385) if args.quick else (4097, 16385, 65537)
    for table in (grid_costs(grids), shipped(), largest_accepted(args.quick)):
        print("\n".join(table), end="\n\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
