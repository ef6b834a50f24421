"""A hostile budget source, end to end: the reservoir (battery over Zenoh, ``<prefix>/battery``)
sending NaN, a negative value, garbage, a jump, or nothing; a budget exhausted long before the
path end. Required outcome: stopped safely (non-finite/negative/stale) or re-timed (a jump)."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable

import pytest

from tests.support.processes import PREFIX, Rig, wait_for

pytestmark = pytest.mark.integration
RESERVOIR = (
    "--set",
    'budget.source="reservoir"',
    "--set",
    "budget.measured_per_model=1.0",
    "--set",
    "budget.reservoir_timeout_s=2.0",
    "--set",
    "budget.initial=4.0",
)
TIMEOUT_S = 2.0


class Battery:
    """Publishes ``{"joules": value()}`` (or ``value()`` itself when a str) at 20 Hz."""

    def __init__(self, rig: Rig, value: Callable[[], float | str | None]) -> None:
        assert rig.watcher is not None
        self.watcher = rig.watcher
        self.value = value
        self.last_put = math.nan
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.05):
            v = self.value()
            if v is None:
                continue
            self.watcher.put(f"{PREFIX}/battery", v if isinstance(v, str) else {"joules": v})
            self.last_put = time.monotonic()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)


def assert_stopped_safely(rig: Rig, code: int, out: str, expected: int = 1) -> None:
    assert code == expected, out
    summary = rig.summary()
    assert not summary["completed"]
    assert summary["axes_disabled"], summary
    assert rig.trace_rows() == summary["ticks"]
    assert wait_for(rig.at_rest, 2.0), rig.drives()
    assert all(d["state"] == "SWITCH_ON_DISABLED" for d in rig.drives()), rig.drives()


def test_no_reading_at_all_the_robot_never_moves(rig: Rig) -> None:
    rig.start(*RESERVOIR)
    code, out = rig.finish(60)
    assert_stopped_safely(rig, code, out, expected=3)  # a start-up failure: nothing moved
    assert "no reading on ebplan/e2e/battery" in rig.summary()["reason"]
    assert rig.summary()["ticks"] == 0


@pytest.mark.parametrize("bad", [math.nan, -5.0, '{"volts": 3}'])
def test_nan_negative_or_garbage_mid_path_stops(rig: Rig, bad: float | str) -> None:
    state = {"bad": False}
    rig.start(*RESERVOIR)
    battery = Battery(rig, lambda: bad if state["bad"] else 4.0)
    try:
        rig.wait_s(0.15)
        state["bad"] = True
        t = time.monotonic()
        code, out = rig.finish(30)
    finally:
        battery.close()
    assert_stopped_safely(rig, code, out)
    assert "ERR_INVALID_BUDGET" in rig.summary()["reason"]
    assert time.monotonic() - t < 10


def test_readings_stop_mid_path_stale_source_stops(rig: Rig) -> None:
    state = {"silent": False}
    rig.start(*RESERVOIR)
    battery = Battery(rig, lambda: None if state["silent"] else 4.0)
    try:
        rig.wait_s(0.15)
        state["silent"] = True
        watcher = rig.watcher
        assert watcher is not None
        assert wait_for(lambda: any(p["state"] == "stopping" for p in watcher.stream("status")), 10)
        stopped = time.monotonic()
        code, out = rig.finish(30)
    finally:
        battery.close()
    assert_stopped_safely(rig, code, out)
    summary = rig.summary()
    # the stop came reservoir_timeout_s after the last reading (+ a loaded machine's slack)
    assert TIMEOUT_S <= stopped - battery.last_put <= TIMEOUT_S + 1.5, stopped - battery.last_put
    assert "ERR_INVALID_BUDGET" in summary["reason"]


def test_a_jump_down_re_times_the_path(rig: Rig) -> None:
    state = {"jumped": False}
    rig.start(*RESERVOIR, "--set", "budget.initial=6.0")
    battery = Battery(rig, lambda: 1.5 if state["jumped"] else 6.0)
    try:
        rig.wait_s(0.15)
        assert rig.watcher is not None
        v_before = rig.watcher.stream("planner")[-1]["v"]
        state["jumped"] = True
        time.sleep(1.0)
        v_after = rig.watcher.stream("planner")[-1]["v"]
        assert rig.proc is not None
        assert rig.proc.poll() is None  # still running: re-timed, not stopped
        rig.proc.terminate()
        code, out = rig.finish(60)
    finally:
        battery.close()
    assert code == 0, out
    summary = rig.summary()
    assert summary["axes_disabled"]
    # less budget: the planner slows the path down (v, the pace, drops)
    assert v_after < v_before
    assert wait_for(rig.at_rest, 2.0)


def test_budget_exhausted_long_before_the_path_end_stops_safely(rig: Rig) -> None:
    """A budget far below what the path needs: the planner drops to its slowest pace (v_min)
    instead of spending it, and ``loops.max_duration_s`` ends the run with a safe stop."""
    rig.start("--set", "budget.initial=0.3", "--set", "loops.max_duration_s=5")
    code, out = rig.finish(60)
    assert_stopped_safely(rig, code, out)
    summary = rig.summary()
    assert "max_duration_s" in summary["reason"]
    assert summary["v_final"] < 1.1  # the planner's floor (v_min = 1.001 / K_dc)
    assert summary["budget_left_after_stop"] > 0  # not overspent
