"""The service's trace on disk while the run goes (:class:`controller.trace.file.TraceFile`): the
final ``trace.csv`` has the bytes ``np.savetxt`` of the whole trace writes, rows are appended
while a producer thread records (the control loop's role), ``progress.json`` follows, and a write
error falls back to a complete rewrite at the end."""

from __future__ import annotations

import json
import math
import os
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from controller.trace import file as tracefile
from controller.trace.file import TraceFile

COLUMNS = ["t", "s", "sd", "budget", "status", "q0"]
DT = 0.001


def savetxt_bytes(tmp_path: Path, rows: np.ndarray) -> bytes:
    """What ``RunResult.write`` writes for these rows."""
    ref = tmp_path / "ref.csv"
    np.savetxt(ref, rows, delimiter=",", header=",".join(COLUMNS), comments="", fmt="%.10g")
    return ref.read_bytes()


class Producer:
    """Fills rows like ``ControllerService._record``: every column first, the row count last."""

    def __init__(self, trace: np.ndarray, n_rows: int) -> None:
        self.trace = trace
        self.n_rows = n_rows
        self.row = 0
        self.rng = np.random.default_rng(7)
        self.thread = threading.Thread(target=self._run)

    def _run(self) -> None:
        specials = [math.nan, math.inf, -math.inf, -0.0, 1e-300, 123456789012.5, -3.25e-7]
        for k in range(self.n_rows):
            row = self.trace[k]
            row[0] = k * DT
            row[1] = k / self.n_rows
            row[2] = self.rng.normal()
            row[3] = specials[k % len(specials)] if k % 13 == 0 else 4.0 - 1e-7 * k
            row[4] = float(k % 3)
            row[5] = self.rng.normal() * 1e3
            self.row = k + 1
            if k % 50 == 0:
                time.sleep(0.002)


def test_rows_are_appended_while_recording_and_the_final_file_is_savetxt_identical(tmp_path: Path) -> None:
    trace = np.full((5000, len(COLUMNS)), np.nan)
    producer = Producer(trace, 3000)
    out = tmp_path / "out"
    tf = TraceFile(out, COLUMNS, trace, lambda: producer.row, period_s=0.01)
    assert (out / "trace.csv").read_bytes() == (",".join(COLUMNS) + "\n").encode()
    assert json.loads((out / "progress.json").read_text())["ticks"] == 0
    tf.start()
    producer.thread.start()
    seen_mid_run: list[int] = []
    while producer.thread.is_alive():
        progress = json.loads((out / "progress.json").read_text())  # replaced atomically: always parses
        assert progress["state"] == "running"
        seen_mid_run.append(progress["ticks"])
        time.sleep(0.005)
    producer.thread.join()
    tf.close(True, "path completed")
    assert tf.error is None
    # flushed while recording, in several pieces, not only at close
    assert tf.flushes > 3, tf.flushes
    assert any(0 < n < producer.n_rows for n in seen_mid_run), seen_mid_run
    assert (out / "trace.csv").read_bytes() == savetxt_bytes(tmp_path, trace[: producer.n_rows])
    progress = json.loads((out / "progress.json").read_text())
    last = trace[producer.n_rows - 1]
    assert progress == {
        "state": "ended",
        "ticks": producer.n_rows,
        "t": last[0],
        "s": last[1],
        "budget": last[3],
        "completed": True,
        "reason": "path completed",
        "trace_complete": True,
    }


def test_an_empty_run_writes_the_header_only(tmp_path: Path) -> None:
    trace = np.full((10, len(COLUMNS)), np.nan)
    tf = TraceFile(tmp_path, COLUMNS, trace, lambda: 0, period_s=0.01)
    tf.start()
    tf.close(False, "no reading")
    assert (tmp_path / "trace.csv").read_bytes() == savetxt_bytes(tmp_path, trace[:0])
    progress = json.loads((tmp_path / "progress.json").read_text())
    assert progress["state"] == "ended"
    assert progress["ticks"] == 0
    assert progress["t"] is None


def test_a_non_finite_budget_is_null_in_progress(tmp_path: Path) -> None:
    trace = np.zeros((4, len(COLUMNS)))
    trace[:, 3] = math.nan
    tf = TraceFile(tmp_path, COLUMNS, trace, lambda: 4, period_s=10.0)
    assert tf.flush() == 4
    assert tf.flush() == 0  # nothing new
    progress = json.loads((tmp_path / "progress.json").read_text())
    assert progress["budget"] is None
    assert progress["ticks"] == 4
    tf.close(False, "x")


def test_a_write_error_mid_run_is_recovered_by_a_full_rewrite_at_the_end(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    trace = np.full((5000, len(COLUMNS)), np.nan)
    producer = Producer(trace, 2000)
    tf = TraceFile(tmp_path, COLUMNS, trace, lambda: producer.row, period_s=0.005)
    real_fsync = os.fsync
    calls = [0]

    def failing_fsync(fd: int) -> None:
        calls[0] += 1
        if calls[0] == 2:
            raise OSError(28, "No space left on device")
        real_fsync(fd)

    monkeypatch.setattr(os, "fsync", failing_fsync)  # the os module controller.trace.file calls
    tf.start()
    producer.thread.start()
    producer.thread.join()
    assert wait_until(lambda: tf.error is not None)
    tf.close(False, "stopped")
    assert tf.error is not None
    assert tf.error.errno == 28
    assert (tmp_path / "trace.csv").read_bytes() == savetxt_bytes(tmp_path, trace[: producer.n_rows])
    assert json.loads((tmp_path / "progress.json").read_text())["ticks"] == producer.n_rows


def test_an_unwritable_directory_raises_oserror(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    with pytest.raises(NotADirectoryError, match="Not a directory"):
        TraceFile(blocker / "out", COLUMNS, np.zeros((1, len(COLUMNS))), lambda: 0, period_s=0.5)


def wait_until(pred: object, timeout: float = 5.0) -> bool:
    assert callable(pred)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.005)
    return bool(pred())


def test_a_killed_writer_loses_no_row_of_the_raw_trace(tmp_path: Path) -> None:
    # a child process records rows into the file mapping and SIGKILLs itself: its stores are in
    # the page cache, so every row it completed is there and recover() turns them into trace.csv
    out = tmp_path / "out"
    code = (
        "import os, signal, sys\n"
        "from pathlib import Path\n"
        "from controller.trace.file import raw_trace\n"
        f"tr = raw_trace(Path({str(out)!r}), {COLUMNS!r}, 1000)\n"
        "for k in range(321):\n"
        "    tr[k, :] = [k * 0.001, k / 1000, 0.5, 4.0 - k * 1e-3, 1.0, -k]\n"
        "os.kill(os.getpid(), signal.SIGKILL)\n"
    )
    import subprocess
    import sys

    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=Path(__file__).resolve().parents[3], timeout=60, check=False
    )
    assert proc.returncode == -9  # killed, nothing flushed or closed
    assert tracefile.recover(out) == 321
    expected = np.array([[k * 0.001, k / 1000, 0.5, 4.0 - k * 1e-3, 1.0, -k] for k in range(321)])
    assert (out / "trace.csv").read_bytes() == savetxt_bytes(tmp_path, expected)


def test_a_clean_end_removes_the_raw_trace_and_a_bad_one_is_refused(tmp_path: Path) -> None:
    out = tmp_path / "out"
    trace = tracefile.raw_trace(out, COLUMNS, 50)
    trace[:10] = np.arange(60.0).reshape(10, 6)
    tf = TraceFile(out, COLUMNS, trace, lambda: 10, 0.05)
    tf.start()
    tf.close(True, "done")
    assert not (out / tracefile.RAW_NAME).exists()
    assert not (out / tracefile.RAW_META).exists()
    assert (out / "trace.csv").read_bytes() == savetxt_bytes(tmp_path, np.arange(60.0).reshape(10, 6))
    tracefile.raw_trace(out, COLUMNS, 50)
    (out / tracefile.RAW_NAME).write_bytes(b"\0" * 8)  # truncated
    with pytest.raises(ValueError, match=r"8 bytes, trace\.f64\.json describes 2400"):
        tracefile.recover(out)
