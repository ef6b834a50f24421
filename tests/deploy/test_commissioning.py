"""docs/commissioning.md walked through against the simulated robot: scripts/commission-sim (the
simulated EPOS2 drives and the socketcand hub in other processes) runs each step's command and
checks what the guide says you should see (about 80 s; CI runs the script itself, .ci/run)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def test_the_guide_names_the_commands_the_walk_through_runs() -> None:
    guide = (ROOT / "docs" / "commissioning.md").read_text()
    script = (ROOT / "scripts" / "commission-sim").read_text()
    for command in (
        "ebplan drives scan",
        "ebplan ctl jog",
        "ebplan home",
        "ebplan run",
        "ebplan calibrate --service",
        "ip -details link show can0",
        "commissioning.done",
    ):
        assert command in guide, command
    for n in range(1, 10):
        assert f"## {n}." in guide, n
        assert f"== step {n}:" in script, n


@pytest.mark.slow
def test_commissioning_walk_through_on_the_simulated_robot() -> None:
    proc = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "commission-sim")],
        capture_output=True,
        text=True,
        check=False,
        timeout=600,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-2000:]
    assert "0 failed" in proc.stdout.splitlines()[-1]
