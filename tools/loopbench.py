"""``ebplan bench-loop``: control-loop lateness of the service vs a bare sleep loop, same run.

For each control rate (50 Hz, the thesis's kinematic rate, and 200 Hz) it runs, one after the
other in the same process: a bare asyncio loop on absolute deadlines that does nothing, then
the embedded demo (service + EPOS2 driver + simulated drives + simulated Tetis) with telemetry
on. It reports tick lateness p50/p99 of both, the service's overruns, and the planner's step
time as a fraction of the period (all ticks, and the prediction ticks alone).
"""

from __future__ import annotations

import asyncio
import json
import logging
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from controller.config import load_service_config
from controller.service import ControllerService
from sim.embedded import EmbeddedDrives

RATES_HZ = (50.0, 200.0)


@dataclass
class LoopRecord:
    rate_hz: float
    bare_late_p50_ms: float
    bare_late_p99_ms: float
    bare_overruns: int
    service_late_p50_ms: float
    service_late_p99_ms: float
    service_overruns: int
    ticks: int
    planner_p50_fraction: float
    planner_p99_fraction: float
    prediction_tick_p50_fraction: float
    completed: bool


async def bare_loop(period_s: float, duration_s: float) -> np.ndarray:
    """Lateness of each wake-up of a loop that does nothing [s]."""
    loop = asyncio.get_running_loop()
    t0 = loop.time()
    late = []
    k = 0
    while k * period_s < duration_s:
        deadline = t0 + k * period_s
        now = loop.time()
        if now < deadline:
            await asyncio.sleep(deadline - now)
        late.append(loop.time() - deadline)
        k += 1
    return np.asarray(late)


def service_run(rate_hz: float, telemetry_port: int) -> tuple[ControllerService, bool]:
    dt = 1.0 / rate_hz
    per_pred = max(1, round(rate_hz / 5.0))  # predictions stay at 5 Hz
    cfg = load_service_config(
        None,
        [
            f"lifted.dt_s={dt}",
            f"lifted.horizon_max={int(400 / dt)}",
            f"planner.predict_every={per_pred}",
            f"planner.freeze_ticks={int(0.5 / dt)}",
            f'telemetry.listen=["tcp/127.0.0.1:{telemetry_port}"]',
        ],
    )
    service = ControllerService(cfg, EmbeddedDrives())
    result = asyncio.run(service.run())
    return service, result.completed


def run(rates: tuple[float, ...] = RATES_HZ, telemetry_port: int = 7449) -> list[LoopRecord]:
    logging.getLogger("canopen").setLevel(logging.WARNING)
    records = []
    for rate in rates:
        service, completed = service_run(rate, telemetry_port)
        clock = service.loop.clock
        duration = len(clock.late_s) / rate
        bare = asyncio.run(bare_loop(1.0 / rate, duration))
        late = np.asarray(clock.late_s)
        steps = np.asarray(service.core.step_s)
        per_pred = service.cfg.planner.predict_every
        pred_steps = steps[::per_pred]
        dt = 1.0 / rate
        records.append(
            LoopRecord(
                rate_hz=rate,
                bare_late_p50_ms=float(np.percentile(bare, 50) * 1e3),
                bare_late_p99_ms=float(np.percentile(bare, 99) * 1e3),
                bare_overruns=int(np.sum(bare > 1.0 / rate)),
                service_late_p50_ms=float(np.percentile(late, 50) * 1e3),
                service_late_p99_ms=float(np.percentile(late, 99) * 1e3),
                service_overruns=clock.overruns,
                ticks=len(late),
                planner_p50_fraction=float(np.percentile(steps, 50) / dt),
                planner_p99_fraction=float(np.percentile(steps, 99) / dt),
                prediction_tick_p50_fraction=float(np.percentile(pred_steps, 50) / dt),
                completed=completed,
            )
        )
    return records


def format_table(records: list[LoopRecord]) -> str:
    head = (
        "| rate | bare loop late p50 / p99 | bare overruns | service late p50 / p99 | service overruns / ticks | "
        "planner step / period p50 / p99 | prediction tick / period p50 |"
    )
    rows = [head, "|---|---|---|---|---|---|---|"]
    rows.extend(
        f"| {r.rate_hz:.0f} Hz | {r.bare_late_p50_ms:.2f} / {r.bare_late_p99_ms:.1f} ms | {r.bare_overruns} | "
        f"{r.service_late_p50_ms:.2f} / {r.service_late_p99_ms:.1f} ms | {r.service_overruns} / {r.ticks} | "
        f"{r.planner_p50_fraction * 100:.2f} % / {r.planner_p99_fraction * 100:.1f} % | "
        f"{r.prediction_tick_p50_fraction * 100:.1f} % |"
        for r in records
    )
    return "\n".join(rows)


def main(json_path: str | None = None) -> int:
    records = run()
    print(format_table(records))
    if json_path:
        Path(json_path).write_text(json.dumps([asdict(r) for r in records], indent=2))
    return 0 if all(r.completed for r in records) else 1
