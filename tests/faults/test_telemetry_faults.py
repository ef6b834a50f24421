"""Telemetry under abuse, end to end: a flood on a key the service subscribes, a stalled
subscriber, a Zenoh peer that goes away. The control loop must keep its period."""

from __future__ import annotations

import json
import threading
import time
from typing import Any

import pytest

from controller.telemetry import ZenohSettings, subscribe
from tests.faults.harness import PREFIX, Rig, wait_for

pytestmark = pytest.mark.integration
PERIOD_MS = 20.0  # lifted.dt_s of the e2e config
# An unthrottled flood (~10^4 readings/s from a Python peer) costs the service one Python
# callback per reading and, on this 2-core machine, ~17 % of the periods (docs/faults.md).
FLOOD_HZ = 1250.0


def test_flood_stalled_subscriber_and_peer_gone_keep_the_period(rig: Rig) -> None:
    rig.start("--set", 'budget.source="reservoir"', "--set", "budget.calibration_ratio=1.0",
              "--set", "budget.initial=4.0", "--set", "telemetry.decimation=1", "--set", "telemetry.capacity=64")
    assert rig.watcher is not None
    # a flood of valid battery readings (the service's callback runs for every one)
    flood_stop = threading.Event()
    sent = [0]
    payload = json.dumps({"joules": 4.0, "pad": "x" * 512}).encode()

    def flood() -> None:  # FLOOD_HZ readings per second (25 x the control rate), in bursts of 10
        assert rig.watcher is not None
        while not flood_stop.wait(10.0 / FLOOD_HZ):
            for _ in range(10):
                rig.watcher.session.put(f"{PREFIX}/battery", payload)
            sent[0] += 10

    # a subscriber that stalls in its callback (2 s per sample, until released at the end)
    release = threading.Event()

    def stalled(stream: str, sample: dict[str, Any]) -> None:
        release.wait(2.0)

    assert rig.proc is not None
    settings = ZenohSettings(listen=(), connect=(f"tcp/127.0.0.1:{rig.zport}",))
    stall_session, stall_sub = subscribe(settings, PREFIX, stalled)
    thread = threading.Thread(target=flood, daemon=True)
    thread.start()
    try:
        rig.wait_s(0.05)
        t_flood = time.monotonic()
        time.sleep(2.0)
        # the stalled peer goes away mid-run
        stall_sub.undeclare()  # type: ignore[no-untyped-call]
        stall_session.close()  # type: ignore[no-untyped-call]
        time.sleep(1.0)
        assert rig.proc.poll() is None, "the service stopped under the flood"
        rate = sent[0] / (time.monotonic() - t_flood)
        rig.proc.terminate()
        code, out = rig.finish(30)
    finally:
        flood_stop.set()
        release.set()
        thread.join(5)
    assert code == 0, out
    summary = rig.summary()
    assert summary["reason"].startswith("stop requested")
    assert summary["axes_disabled"]
    assert rate > 0.5 * FLOOD_HZ, rate  # it was a flood (readings per second)
    ticks = summary["ticks"]
    # the loop kept its period: median lateness a fraction of the period, few overruns
    assert summary["lateness_p50_ms"] < 0.25 * PERIOD_MS, summary
    assert summary["overruns"] <= max(3, 0.1 * ticks), summary
    assert wait_for(rig.at_rest, 2.0)
    # telemetry kept flowing to the healthy watcher after the stalled peer left
    assert len(rig.watcher.stream("planner")) > 50
