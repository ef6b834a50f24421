"""SIGTERM/SIGINT at any moment of start-up (the configuration loading, the model building, the
drives starting) stop cleanly with exit 0 and no traceback; ``monitor``/``record`` with no service
say what they wait for and give up; ``plot`` and ``sim --out`` check their files first."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.support.processes import ROOT, free_port

pytestmark = pytest.mark.integration


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
@pytest.mark.parametrize("after_s", [0.3, 1.0, 2.0, 3.5])
def test_a_signal_during_start_up_exits_0_without_a_traceback(
    tmp_path: Path, sig: signal.Signals, after_s: float
) -> None:
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "controller.cli",
            "run",
            "--out",
            str(tmp_path / "runs"),
            "--set",
            f'telemetry.listen=["tcp/127.0.0.1:{free_port()}"]',
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(after_s)
    t0 = time.monotonic()
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, out + err
    assert "Traceback" not in err
    assert "stop" in (out + err).lower()
    assert time.monotonic() - t0 < 10


def cli(*args: str, timeout: float = 30) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "controller.cli", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )


@pytest.mark.parametrize("command", ["monitor", "record"])
def test_a_subscriber_with_no_service_says_so_and_gives_up(tmp_path: Path, command: str) -> None:
    extra = ["--out", str(tmp_path / "rec.jsonl")] if command == "record" else []
    t0 = time.monotonic()
    proc = cli(command, "--wait", "1", "--connect", f"tcp/127.0.0.1:{free_port()}", *extra)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "waiting for telemetry on ebplan/tetis/**" in proc.stderr
    assert "nothing arrived" in proc.stderr.splitlines()[-1]
    assert time.monotonic() - t0 < 15
    proc = cli(command, "--duration", "1", "--wait", "0", "--connect", f"tcp/127.0.0.1:{free_port()}", *extra)
    assert proc.returncode == 1
    assert "nothing arrived" in proc.stderr
    assert "--duration 1" in proc.stderr


def test_plot_of_a_header_only_trace_or_a_missing_file_is_a_message(tmp_path: Path) -> None:
    trace = tmp_path / "trace.csv"
    trace.write_text("t,s,sd,sdd,v,budget\n")
    proc = cli("plot", str(trace))
    assert proc.returncode == 2
    assert "nothing to plot" in proc.stderr
    assert "Traceback" not in proc.stderr
    proc = cli("plot", str(tmp_path / "missing.csv"))
    assert proc.returncode == 2
    assert "no such file" in proc.stderr


def test_sim_with_an_unwritable_out_fails_before_the_run(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    t0 = time.monotonic()
    proc = cli("sim", "tetis-joint", "--quiet", "--out", str(blocker / "out"))
    assert proc.returncode == 2
    assert "not a writable directory" in proc.stderr
    assert time.monotonic() - t0 < 15  # the run (tens of seconds) never started
