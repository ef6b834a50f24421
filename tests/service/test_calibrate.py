"""``ebplan calibrate``: the reference run is the thesis timing at ``v0`` held, whatever timing the
configuration runs (issue 23: on the demo, timing = "optimal", it ran the optimal timing at a
budget of 1e12, the fastest motion the limits allow, and reported "v = 20 held")."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from controller.commands.service import held_pace
from controller.config import load_service_config

ROOT = Path(__file__).resolve().parents[2]


def test_the_reference_planner_is_the_thesis_timing_at_v0_held() -> None:
    demo = load_service_config(None).planner
    assert demo.timing == "optimal"
    ref = held_pace(demo)
    assert (ref.timing, ref.update, ref.mu, ref.armijo, ref.v0) == ("thesis", "fixed-gain", 1e-300, False, demo.v0)
    with pytest.raises(ValueError, match=r"planner\.v0 is not set"):
        held_pace(demo.model_copy(update={"v0": None}))


@pytest.mark.integration
def test_calibrate_service_runs_the_held_pace_it_reports() -> None:
    """The embedded demo (about 25 s): the thesis timing at v = 20 takes ~19 s and ends with v
    still 20; the optimal timing at that budget would end at rest in ~8.7 s (or trip the guard)."""
    proc = subprocess.run(
        [sys.executable, "-m", "controller.cli", "calibrate", "--service", "--set", "telemetry.enabled=false"],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    first, ratio, note = proc.stdout.strip().splitlines()
    m = re.fullmatch(
        r"reference run: the thesis timing at v = 20 held \(v at the end 20\): ([0-9.]+) s, "
        r"model energy ([0-9.]+) J, eq\. 5\.1 estimate ([0-9.]+) A·rad",
        first,
    )
    assert m, first
    assert 15.0 < float(m.group(1)) < 25.0
    measured, model = float(m.group(3)), float(m.group(2))
    r = re.match(r"budget\.measured_per_model = ([0-9.]+)  \(A·rad per J, eq\. 3\.22", ratio)
    assert r, ratio
    assert float(r.group(1)) == pytest.approx(measured / model, rel=1e-5)
    assert note.startswith('note: the configuration runs planner.timing = "optimal", another motion')
