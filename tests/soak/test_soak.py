"""Soak (``pytest -m soak``, not in the default suite): the embedded demo (service + EPOS2 driver
+ 4 simulated drives + simulated Tetis) at a 200 Hz control loop with telemetry on and ``--out``,
for ``EBPLAN_SOAK_S`` seconds (default 600), then a bare asyncio sleep loop of the same period in
the same process (at most 60 s).

The run must last the soak and end by completing its path, with no fault: the demo path is
repeated (30 base swings instead of 2), ``v0`` is chosen so that the lifted system takes the
soak to reach ``s = 1``, and the budget is the model's prediction of that run (``budget.source =
"model"``: the planner holds that pace, predicting all along). (A budget far below the path's
made the planner crawl, but the crawl still meters energy: after ~80 s the overspend stopped the
run, as it should.) The crawl-length horizons (up to 1.2e5 samples) use the strided prediction:
exact ones, with the secant and Armijo evaluations, outlasted the drives' 250 ms heartbeat.
"""

from __future__ import annotations

import asyncio
import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest

from controller.config import load_service_config
from controller.planner import Planner
from controller.service import ControllerService
from sim.embedded import EmbeddedDrives
from tests.support.processes import free_port
from tools.loopbench import bare_loop

pytestmark = pytest.mark.soak
RATE_HZ = 200.0
SWINGS = 15  # times the demo path's two base swings and one shoulder nod


def _overrides(soak_s: float) -> list[str]:
    dt = 1.0 / RATE_HZ
    return [
        f"lifted.dt_s={dt}",
        f"lifted.horizon_max={int(1.3 * soak_s / dt) + 1000}",
        f"planner.predict_every={round(RATE_HZ / 5)}",
        f"planner.freeze_ticks={int(0.5 / dt)}",
        "planner.stride_nodes=1024",
        f"path.terms=[{{component = 0, amplitude = 0.8, omega_pi = {4.0 * SWINGS}}}, "
        f"{{component = 1, amplitude = 0.15, omega_pi = {2.0 * SWINGS}}}]",
        "path.grid_n=32769",
        f'telemetry.listen=["tcp/127.0.0.1:{free_port()}"]',
        'budget.source="model"',
        "budget.measured_per_model=1.0",
        f"loops.max_duration_s={1.5 * soak_s + 30.0}",
        f'drives.channel="soak-{os.getpid()}"',
        'planner.timing="thesis"',  # paced by v0 to last soak_s (the shipped config's timing is "optimal")
    ]


def _pace(soak_s: float) -> tuple[float, float]:
    """(v0, budget): the v whose lifted run from rest takes ``soak_s``, and its predicted energy."""
    probe = ControllerService(
        load_service_config(None, [*_overrides(soak_s), "telemetry.enabled=false"]), EmbeddedDrives()
    )
    planner = probe.planner
    assert isinstance(planner, Planner)  # planner.timing = "thesis" (above)
    lo, hi = planner.v_min, 1e4
    for _ in range(60):  # the horizon length falls as v grows
        mid = (lo * hi) ** 0.5
        if planner.predict(mid, (0.0, 0.0, 0.0)).m * planner.lifted.dt_s > soak_s:
            lo = mid
        else:
            hi = mid
    return hi, planner.predict(hi, (0.0, 0.0, 0.0)).J


def test_soak_200hz_four_drives_telemetry_on(tmp_path: Path) -> None:
    soak_s = float(os.environ.get("EBPLAN_SOAK_S", "600"))
    dt = 1.0 / RATE_HZ
    v0, budget = _pace(soak_s)
    cfg = load_service_config(None, [*_overrides(soak_s), f"planner.v0={v0!r}", f"budget.initial={budget!r}"])
    # with --out: the trace thread appends trace.csv every loops.trace_flush_s during the soak
    service = ControllerService(cfg, EmbeddedDrives(), out_dir=tmp_path / "out")
    result = asyncio.run(service.run())
    late = np.asarray(service.loop.clock.late_s)
    bare = asyncio.run(bare_loop(dt, min(soak_s, 60.0)))
    figures = {
        "soak_s": soak_s,
        "rate_hz": RATE_HZ,
        "v0": v0,
        "budget": budget,
        "ticks": result.ticks,
        "overruns": result.overruns,
        "duration_s": result.summary["duration_s"],
        "budget_left_fraction": result.summary["budget_left_fraction"],
        "service_late_p50_ms": float(np.percentile(late, 50) * 1e3),
        "service_late_p99_ms": float(np.percentile(late, 99) * 1e3),
        "service_late_max_ms": float(np.max(late) * 1e3),
        "planner_step_p99_us": result.summary["planner_step_p99_us"],
        "bare_late_p50_ms": float(np.percentile(bare, 50) * 1e3),
        "bare_late_p99_ms": float(np.percentile(bare, 99) * 1e3),
        "bare_overruns": int(np.sum(bare > dt)),
        "bare_ticks": len(bare),
        "reason": result.reason,
        "axes_disabled": result.summary["axes_disabled"],
    }
    sys.stdout.write("soak: " + json.dumps(figures) + "\n")
    assert result.completed, result.reason  # the path, to its end: no fault, no planner error
    assert result.summary["axes_disabled"]
    trace = np.loadtxt(tmp_path / "out" / "trace.csv", delimiter=",", skiprows=1, ndmin=2)
    assert trace.shape[0] == result.ticks  # every tick of the soak on disk, appended while it ran
    assert (tmp_path / "out" / "summary.json").exists()
    assert result.ticks + result.overruns >= 0.9 * soak_s * RATE_HZ
    assert result.overruns <= 0.15 * (result.ticks + result.overruns)
    assert figures["service_late_p50_ms"] < 0.5 * dt * 1e3
