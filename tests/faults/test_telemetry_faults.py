"""Telemetry under abuse, end to end: a flood on a key the service subscribes, a stalled
subscriber, a Zenoh peer that goes away. The control loop must keep its period."""

from __future__ import annotations

import itertools
import json
import threading
import time
from typing import Any

import pytest
import zenoh

from controller.telemetry import open_session, subscribe, tool_settings
from tests.support.processes import PREFIX, Rig, wait_for

pytestmark = pytest.mark.integration
PERIOD_MS = 20.0  # lifted.dt_s of the e2e config
FLOOD_HZ = 1250.0  # the paced flood; the unthrottled one publishes as fast as a Python peer can
POLL_S = 0.01  # the service's latest-value subscription is drained every 10 ms


def test_flood_stalled_subscriber_and_peer_gone_keep_the_period(rig: Rig) -> None:
    rig.start(
        "--set",
        'budget.source="reservoir"',
        "--set",
        "budget.measured_per_model=1.0",
        "--set",
        "budget.initial=4.0",
        "--set",
        "telemetry.decimation=1",
        "--set",
        "telemetry.capacity=64",
    )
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
    settings = tool_settings([f"tcp/127.0.0.1:{rig.zport}"])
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


def test_unthrottled_battery_flood_keeps_the_period_and_the_latest_reading_is_used(rig: Rig) -> None:
    """A Python peer publishes battery readings on the subscribed key as fast as it can (each
    reading a new value) for 3 s mid-path, then one last reading (blocking put: not dropped on
    the way). The loop keeps its period, the budget follows the readings while they come, and
    the last reading sent is the budget the planner gets."""
    t_start = time.monotonic()
    rig.start(
        "--set",
        'budget.source="reservoir"',
        "--set",
        "budget.measured_per_model=1.0",
        "--set",
        "budget.initial=4.0",
        "--set",
        "budget.reservoir_timeout_s=2.0",
    )
    watcher = rig.watcher
    assert watcher is not None
    assert rig.proc is not None
    key = f"{PREFIX}/battery"
    flooder = open_session(tool_settings([f"tcp/127.0.0.1:{rig.zport}"]))
    flood_stop = threading.Event()
    sent = [0]
    pad = "x" * 512

    def flood() -> None:  # unthrottled: every reading a new, decreasing value
        i = 0
        while not flood_stop.is_set():
            flooder.put(key, f'{{"joules": {4.0 - 1e-7 * i!r}, "pad": "{pad}"}}'.encode())
            i += 1
            sent[0] = i

    thread = threading.Thread(target=flood, daemon=True)
    thread.start()
    try:
        rig.wait_s(0.05)
        n0, t_flood = sent[0], time.monotonic()
        time.sleep(3.0)
        rate = (sent[0] - n0) / (time.monotonic() - t_flood)
        n_flood = len(watcher.stream("planner"))
        flood_stop.set()
        thread.join(5)
        last = 3.5  # the last reading: a value the flood never sent
        flooder.put(key, json.dumps({"joules": last}).encode(), congestion_control=zenoh.CongestionControl.BLOCK)
        t_last = time.monotonic()
        assert wait_for(lambda: len(watcher.stream("planner")) > n_flood + 10, 2.0)
        time.sleep(0.3)
        assert rig.proc.poll() is None, "the service stopped under the flood"
        rig.proc.terminate()
        code, out = rig.finish(30)
    finally:
        flood_stop.set()
        thread.join(5)
        flooder.close()  # type: ignore[no-untyped-call]
    wall_s = time.monotonic() - t_start
    assert code == 0, out
    assert time.monotonic() - t_last < 30
    assert rate > 5000, rate  # it was a flood (readings per second offered to the session)
    summary = rig.summary()
    # latest value only: the service took at most one reading per 10 ms poll (the flood's other
    # readings were dropped in Zenoh; a callback per reading took ~10^5 per second here)
    assert 50 < summary["reservoir_readings"] <= wall_s / POLL_S + 10, (summary["reservoir_readings"], wall_s)
    assert summary["reason"].startswith("stop requested"), summary["reason"]
    assert summary["axes_disabled"]
    ticks = summary["ticks"]
    # the loop kept its period: median lateness a fraction of the period, few overruns
    assert summary["lateness_p50_ms"] < 0.25 * PERIOD_MS, summary
    assert summary["overruns"] <= max(3, 0.1 * ticks), summary
    # the budget followed the flood (a new reading almost every tick, never one from the past)
    planner = watcher.stream("planner")
    during = [p["budget"] for p in planner[:n_flood] if p["budget"] != 4.0]
    assert len(during) > 50, len(during)
    assert len(set(during)) > 0.5 * len(during), "the budget did not follow the readings"
    assert all(b <= a for a, b in itertools.pairwise(during)), "an older reading was used"
    # the last reading sent is the budget the planner got, up to the stop
    after = [p["budget"] for p in planner[n_flood:]]
    assert after[-1] == last, after[-20:]
    assert wait_for(rig.at_rest, 2.0)
