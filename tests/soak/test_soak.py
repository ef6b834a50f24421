"""Soak (``pytest -m soak``, not in the default suite): the embedded demo (service + EPOS2 driver
+ 4 simulated drives + simulated Tetis) at a 200 Hz control loop with telemetry on, for
``EBPLAN_SOAK_S`` seconds (default 600), then a bare asyncio sleep loop of the same period in
the same process (at most 60 s). The budget is far below the path's, so the planner crawls at
v_min and the run lasts the whole soak; it must end by ``loops.max_duration_s``, not a fault."""

from __future__ import annotations

import asyncio
import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest

from controller.config import load_service_config
from controller.loopbench import bare_loop
from controller.service import ControllerService
from tests.faults.harness import free_port

pytestmark = pytest.mark.soak
RATE_HZ = 200.0


def test_soak_200hz_four_drives_telemetry_on(tmp_path: Path) -> None:
    soak_s = float(os.environ.get("EBPLAN_SOAK_S", "600"))
    dt = 1.0 / RATE_HZ
    cfg = load_service_config(None, [
        f"lifted.dt_s={dt}", f"lifted.horizon_max={int(400 / dt)}", f"planner.predict_every={round(RATE_HZ / 5)}",
        f"planner.freeze_ticks={int(0.5 / dt)}", f'telemetry.listen=["tcp/127.0.0.1:{free_port()}"]',
        "budget.initial=0.3", f"loops.max_duration_s={soak_s}", f'drives.channel="soak-{os.getpid()}"',
    ])
    # with --out: the trace thread appends trace.csv every loops.trace_flush_s during the soak
    service = ControllerService(cfg, out_dir=tmp_path / "out")
    result = asyncio.run(service.run())
    late = np.asarray(service.late_s)
    bare = asyncio.run(bare_loop(dt, min(soak_s, 60.0)))
    figures = {
        "soak_s": soak_s, "rate_hz": RATE_HZ, "ticks": result.ticks, "overruns": result.overruns,
        "service_late_p50_ms": float(np.percentile(late, 50) * 1e3),
        "service_late_p99_ms": float(np.percentile(late, 99) * 1e3),
        "service_late_max_ms": float(np.max(late) * 1e3),
        "bare_late_p50_ms": float(np.percentile(bare, 50) * 1e3),
        "bare_late_p99_ms": float(np.percentile(bare, 99) * 1e3),
        "bare_overruns": int(np.sum(bare > dt)), "bare_ticks": len(bare),
        "reason": result.reason, "axes_disabled": result.summary["axes_disabled"],
    }
    sys.stdout.write("soak: " + json.dumps(figures) + "\n")
    assert "max_duration_s" in result.reason, result.reason  # no fault, no planner error in the whole soak
    assert result.summary["axes_disabled"]
    trace = np.loadtxt(tmp_path / "out" / "trace.csv", delimiter=",", skiprows=1, ndmin=2)
    assert trace.shape[0] == result.ticks  # every tick of the soak on disk, appended while it ran
    assert (tmp_path / "out" / "summary.json").exists()
    assert result.ticks + result.overruns >= 0.95 * soak_s * RATE_HZ
    assert result.overruns <= 0.15 * (result.ticks + result.overruns)
    assert figures["service_late_p50_ms"] < 0.5 * dt * 1e3
