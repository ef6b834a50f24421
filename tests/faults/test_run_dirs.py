"""Runs never overwrite runs: a restart after a SIGKILL into the same base directory keeps both
traces; ``trace-recover`` refuses a live run and a corrupted raw trace (the original intact); a
filesystem too small for the trace is an error before anything moves, and one that fills mid-run
ends the run under control with a valid summary. Every summary is parsed as strict JSON."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.support.outputs import csv_rows, strict_json
from tests.support.processes import ROOT, free_port, wait_for

pytestmark = pytest.mark.integration
BOUND_S = 20.0


def run_args(base: Path, *overrides: str) -> list[str]:
    args = [
        sys.executable,
        "-m",
        "controller.cli",
        "run",
        "--out",
        str(base),
        "--set",
        f'telemetry.listen=["tcp/127.0.0.1:{free_port()}"]',
    ]
    for o in overrides:
        args += ["--set", o]
    return args


def start(base: Path, *overrides: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        run_args(base, *overrides),
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


def recover(run_dir: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "controller.cli", "trace-recover", str(run_dir)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )


def progress_ticks(run_dir: Path) -> int:
    try:
        return int(json.loads((run_dir / "progress.json").read_text())["ticks"])
    except (OSError, ValueError, KeyError):
        return 0


def test_a_restart_after_sigkill_into_the_same_base_keeps_both_runs(tmp_path: Path) -> None:
    base = tmp_path / "runs"
    first = start(base, "loops.trace_flush_s=0.1")
    try:
        assert wait_for(lambda: (base / "latest").exists(), 30), first.stderr.read() if first.stderr else ""
        run1 = (base / "latest").resolve()
        assert wait_for(lambda: progress_ticks(run1) > 60, 40)
        # alive: trace-recover refuses and changes nothing
        before = (run1 / "trace.csv").read_bytes()
        live = recover(run1)
        assert live.returncode == 1, live.stdout + live.stderr
        assert "alive" in live.stderr
        assert str(first.pid) in live.stderr
        assert (run1 / "trace.csv").read_bytes()[: len(before)] == before
    finally:
        os.killpg(first.pid, signal.SIGKILL)
        first.communicate(timeout=10)
    # restart at once into the same base (what the unit does after a kill)
    second = subprocess.run(run_args(base), cwd=ROOT, capture_output=True, text=True, timeout=120, check=False)
    assert second.returncode == 0, second.stdout + second.stderr
    run2 = (base / "latest").resolve()
    assert run2 != run1
    assert f"run directory: {run2}" in second.stdout
    s2 = strict_json(run2 / "summary.json")
    assert s2["completed"]
    assert s2["exit_code"] == 0
    assert csv_rows(run2 / "trace.csv") == s2["ticks"]
    # the killed run is untouched by the restart and recovers every tick it recorded
    assert (run1 / "trace.f64").exists()
    assert not (run1 / "summary.json").exists()
    flushed = csv_rows(run1 / "trace.csv")
    rec = recover(run1)
    assert rec.returncode == 0, rec.stderr
    recovered = csv_rows(run1 / "trace.csv")
    assert recovered >= flushed > 60
    assert f"{recovered} rows recovered" in rec.stdout


def _killed_run(tmp_path: Path) -> Path:
    base = tmp_path / "runs"
    proc = start(base, "telemetry.enabled=false", "loops.trace_flush_s=0.1")
    try:
        assert wait_for(lambda: (base / "latest").exists(), 30)
        assert wait_for(lambda: progress_ticks((base / "latest").resolve()) > 30, 40)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate(timeout=10)
    return (base / "latest").resolve()


@pytest.mark.parametrize("damage", ["zeros", "random", "truncated", "garbled-meta", "shorter"])
def test_trace_recover_refuses_a_corrupted_raw_trace_and_keeps_the_original(tmp_path: Path, damage: str) -> None:
    run = _killed_run(tmp_path)
    original = (run / "trace.csv").read_bytes()
    assert original.count(b"\n") > 30
    raw = run / "trace.f64"
    size = raw.stat().st_size
    if damage == "zeros":
        raw.write_bytes(b"\0" * size)
    elif damage == "random":
        raw.write_bytes(os.urandom(size))
    elif damage == "truncated":
        with raw.open("r+b") as fh:
            fh.truncate(size // 2)
    elif damage == "garbled-meta":
        (run / "trace.f64.json").write_text('{"columns": 5}')
    else:  # a raw trace with fewer rows than trace.csv already has: NaN from row 5 on
        import numpy as np

        meta = json.loads((run / "trace.f64.json").read_text())
        arr = np.memmap(raw, dtype="<f8", mode="r+", shape=tuple(meta["shape"]))
        arr[5:] = np.nan
        arr.flush()
        del arr
    proc = recover(run)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "refused, nothing changed" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert (run / "trace.csv").read_bytes() == original


def test_trace_recover_without_a_raw_trace_is_a_usage_error(tmp_path: Path) -> None:
    proc = recover(tmp_path / "nope")
    assert proc.returncode == 2
    assert "no trace.f64" in proc.stderr


@contextlib.contextmanager
def tmpfs(path: Path, size: str) -> Iterator[Path]:
    path.mkdir(parents=True, exist_ok=True)
    proc = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)], capture_output=True, text=True, check=False
    )
    if proc.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {proc.stderr.strip() or proc.returncode}")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], check=False)


def test_out_on_a_filesystem_too_small_for_the_trace_fails_before_moving(tmp_path: Path) -> None:
    # loops.max_duration_s = 120 at 50 Hz: 6010 rows x 41 columns x 8 B = 1.9 MiB of trace.f64
    with tmpfs(tmp_path / "small", "1m") as small:
        t0 = time.monotonic()
        proc = subprocess.run(
            run_args(small / "runs"), cwd=ROOT, capture_output=True, text=True, timeout=60, check=False
        )
        elapsed = time.monotonic() - t0
        assert proc.returncode == 3, proc.stdout + proc.stderr
        last = proc.stderr.strip().splitlines()[-1]
        assert "no room for trace.f64" in last, last
        assert "no space left" in last, last
        assert "Traceback" not in proc.stderr
        assert "configuring drives" not in proc.stderr
        assert "READY" not in proc.stdout
        assert elapsed < BOUND_S
        run = (small / "runs" / "latest").resolve()
        assert not (run / "trace.f64").exists()  # nothing half-reserved left behind
        summary = strict_json(run / "summary.json")
        assert summary["exit_code"] == 3
        assert summary["ticks"] == 0
        assert summary["ended_in"] == "starting"


def test_a_filesystem_that_fills_mid_run_ends_the_run_under_control(tmp_path: Path) -> None:
    with tmpfs(tmp_path / "fills", "6m") as fs:
        proc = start(fs / "runs", "telemetry.enabled=false", "loops.trace_flush_s=0.1")
        filler = fs / "filler"
        try:
            assert wait_for(lambda: (fs / "runs" / "latest").exists(), 30)
            run = (fs / "runs" / "latest").resolve()
            assert wait_for(lambda: progress_ticks(run) > 25, 40)
            with filler.open("wb") as fh, contextlib.suppress(OSError):  # fill the disk while the robot moves
                while True:
                    fh.write(b"\0" * 65536)
                    fh.flush()
            stdout, stderr = proc.communicate(timeout=90)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.communicate()
        assert proc.returncode == 0, stdout + stderr  # the path completed under control
        assert "Traceback" not in stderr
        summary = strict_json(run / "summary.json")
        assert summary["completed"]
        assert summary["axes_disabled"]
        assert summary["trace_complete"] is False
        assert "no space left" in summary["trace_error"]
        assert "trace-recover" in stderr  # the clear message
        assert (run / "trace.f64").exists()  # every tick kept
        filler.unlink()
        rec = recover(run)
        assert rec.returncode == 0, rec.stderr
        assert csv_rows(run / "trace.csv") == summary["ticks"]


def test_retention_keeps_the_newest_runs_and_never_a_live_one(tmp_path: Path) -> None:
    from controller.trace import open_run_dir, run_alive

    base = tmp_path / "runs"
    for k in range(4):
        (base / f"2026010{k}T000000Z-00000{k}").mkdir(parents=True)
    held = open_run_dir(base, keep_runs=0)  # a live run (the lock held)
    old = base / "20250101T000000Z-aaaaaa"
    shutil.move(held.path, old)  # the oldest name, still locked
    try:
        newest = open_run_dir(base, keep_runs=2)
        names = sorted(p.name for p in base.iterdir() if p.is_dir() and not p.is_symlink())
        assert old.name in names  # live: kept although the oldest
        assert run_alive(old) is not None
        assert newest.path.name in names
        assert len(names) == 3, names
        assert (base / "latest").resolve() == newest.path
        newest.close()
    finally:
        held.close()
    assert run_alive(old) is None
