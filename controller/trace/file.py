"""The run's trace on disk while the run goes (``ebplan run --out DIR``).

The control loop records each tick into a preallocated array and never touches the disk. A
:class:`TraceFile` thread wakes every ``loops.trace_flush_s`` and appends the rows recorded since
its last flush to ``DIR/trace.csv`` (one ``write`` of the formatted rows, then an ``fsync``: at
most one per flush period), then replaces ``DIR/progress.json`` (ticks written, ``t``, ``s``,
budget, state ``running``; written to a temporary file and renamed, so a reader never sees half
of it). A SIGKILL then loses at most the rows of the last flush period.

At the end of the run :meth:`TraceFile.close` appends the remaining rows: ``trace.csv`` has the
same bytes ``np.savetxt(..., delimiter=",", header=..., comments="", fmt="%.10g")`` of the whole
trace writes (what :meth:`controller.service.results.RunResult.write` writes), and ``progress.json`` says
``ended``.

The preallocated array itself lives in a shared file mapping, ``DIR/trace.f64`` (raw
little-endian float64 rows, NaN until recorded; ``DIR/trace.f64.json`` names the columns), made
by :func:`raw_trace`: the loop's stores go to the page cache, which outlives a killed process,
so a SIGKILL loses no tick. Its blocks are reserved up front (``posix_fallocate``): a disk too
small for it is an error at start, never a SIGBUS mid-run. ``ebplan trace-recover DIR``
(:func:`recover`) rebuilds ``trace.csv`` from it; a run that ends with ``trace.csv`` complete
removes the two files (a disk that filled mid-run keeps them: every tick is still there).
"""

from __future__ import annotations

import contextlib
import errno
import json
import logging
import math
import os
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

logger = logging.getLogger("ebplan.tracefile")

F64 = npt.NDArray[np.float64]
FMT = "%.10g"
FORMAT_CHUNK_ROWS = 32  #: rows formatted between two GIL releases (~0.2 ms for 25 columns)


def format_rows(rows: F64, chunk: int = 0) -> bytes:
    """Rows as ``np.savetxt(fh, rows, delimiter=",", fmt="%.10g")`` writes them (the same
    ``fmt % tuple(row)`` per line, so the same bytes).

    ``chunk > 0``: ``chunk`` rows at a time, yielding the GIL in between (a thread formatting a
    long flush then delays the control loop by one chunk, not by the whole flush).
    """
    if rows.ndim != 2:
        raise ValueError(f"rows: expected a 2-D array, got shape {rows.shape}")
    line = ",".join([FMT] * rows.shape[1]) + "\n"
    step = chunk if chunk > 0 else max(1, len(rows))
    parts: list[str] = []
    for i in range(0, len(rows), step):
        if i:
            time.sleep(0)  # releases the GIL: the control loop runs if it is waiting for it
        parts.extend(line % tuple(r) for r in rows[i : i + step].tolist())
    return "".join(parts).encode("ascii")


def header_line(columns: Sequence[str]) -> bytes:
    """The header line ``np.savetxt(header=",".join(columns), comments="")`` writes."""
    return (",".join(columns) + "\n").encode("ascii")


def write_atomic(path: Path, data: bytes) -> None:
    """``path`` replaced by ``data`` at once (temporary file in the same directory, then rename);
    on failure (a full disk) ``path`` is as it was and the temporary file is gone."""
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    except OSError:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
        raise


def dumps_json(data: Any) -> bytes:
    """Strict JSON (RFC 8259: no NaN/inf; ValueError if there is one)."""
    return json.dumps(data, allow_nan=False).encode()


RAW_NAME = "trace.f64"
RAW_META = "trace.f64.json"


def raw_trace(out_dir: Path, columns: Sequence[str], rows: int) -> F64:
    """A ``(rows, len(columns))`` float64 array backed by ``out_dir/trace.f64`` (shared mapping,
    NaN-filled) and its description ``trace.f64.json``. The file's blocks are allocated first
    (``posix_fallocate``), so the mapping can never meet a full disk (SIGBUS).

    Raises OSError (``ENOSPC`` with the size that did not fit).
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    size = rows * len(columns) * 8
    meta = {
        "columns": list(columns),
        "dtype": "<f8",
        "shape": [rows, len(columns)],
        "order": "C",
        "valid": "rows before the first NaN in column t",
    }
    path = out_dir / RAW_NAME
    fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC, 0o644)
    try:
        os.posix_fallocate(fd, 0, size)
    except OSError as exc:
        os.close(fd)
        path.unlink(missing_ok=True)
        if exc.errno == errno.ENOSPC:
            raise OSError(
                errno.ENOSPC,
                f"no room for {RAW_NAME} ({size / 2**20:.1f} MiB for {rows} rows of "
                f"loops.max_duration_s / lifted.dt_s): no space left on the device",
            ) from None
        raise
    os.close(fd)
    write_atomic(out_dir / RAW_META, dumps_json(meta))
    arr = np.memmap(path, dtype="<f8", mode="r+", shape=(rows, len(columns)))
    arr[:] = np.nan
    return arr  # an ndarray subclass: the loop's scalar stores are plain memory writes


class RecoverError(ValueError):
    """``trace-recover`` refused: the run is alive, or what it would read is not a valid trace, or
    it would replace a longer ``trace.csv`` (the message says which; nothing was changed)."""


def _raw_meta(out_dir: Path) -> tuple[list[str], tuple[int, int]]:
    """The columns and shape of ``trace.f64.json``, validated against ``trace.f64``."""
    try:
        meta = json.loads((out_dir / RAW_META).read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise RecoverError(f"{out_dir / RAW_META}: not JSON: {exc}") from None
    if not isinstance(meta, dict):
        raise RecoverError(f"{out_dir / RAW_META}: not a JSON object")
    columns, shape = meta.get("columns"), meta.get("shape")
    if (
        not isinstance(columns, list)
        or not columns
        or not all(isinstance(c, str) for c in columns)
        or len(set(columns)) != len(columns)
        or "t" not in columns
    ):
        raise RecoverError(f"{out_dir / RAW_META}: `columns` must be distinct names including t")
    if (
        not isinstance(shape, list)
        or len(shape) != 2
        or not all(isinstance(x, int) and x > 0 for x in shape)
        or shape[1] != len(columns)
    ):
        raise RecoverError(f"{out_dir / RAW_META}: `shape` must be [rows, {len(columns)}]")
    if meta.get("dtype") != "<f8" or meta.get("order", "C") != "C":
        raise RecoverError(f"{out_dir / RAW_META}: only little-endian float64 rows (dtype <f8, order C)")
    size = (out_dir / RAW_NAME).stat().st_size
    if size != shape[0] * shape[1] * 8:
        raise RecoverError(f"{out_dir / RAW_NAME}: {size} bytes, {RAW_META} describes {shape[0] * shape[1] * 8}")
    return [str(c) for c in columns], (int(shape[0]), int(shape[1]))


def _valid_rows(raw: F64, columns: list[str]) -> int:
    """Rows a run recorded: those before the first NaN ``t``; RecoverError if they or the rest do
    not look like a run's (t finite, ≥ 0, strictly increasing; each column NaN in every row or in
    none; only NaN after the last row)."""
    t = np.asarray(raw[:, columns.index("t")])
    nan = np.flatnonzero(np.isnan(t))
    n = int(nan[0]) if nan.size else t.shape[0]
    if n < t.shape[0] and not bool(np.all(np.isnan(t[n:]))):
        raise RecoverError(f"column t has values after its first NaN (row {n + 1}): trace.f64 is corrupted")
    if n == 0:
        return 0
    rows = np.asarray(raw[:n])
    bad_t = np.flatnonzero(~np.isfinite(t[:n]) | (t[:n] < 0))
    if bad_t.size:
        raise RecoverError(f"row {int(bad_t[0]) + 1}: t = {t[int(bad_t[0])]!r}: trace.f64 is corrupted")
    if n > 1:
        back = np.flatnonzero(np.diff(t[:n]) <= 0)
        if back.size:
            k = int(back[0])
            raise RecoverError(f"row {k + 2}: t = {t[k + 1]!r} after {t[k]!r} (not increasing): trace.f64 is corrupted")
    isnan = np.isnan(rows)
    mixed = np.flatnonzero(np.any(isnan, axis=0) & ~np.all(isnan, axis=0))
    if mixed.size:
        raise RecoverError(
            f"column {columns[int(mixed[0])]!r} is NaN in some recorded rows only: trace.f64 is corrupted"
        )
    return n


def recover(out_dir: Path) -> int:
    """Rebuilds ``out_dir/trace.csv`` from ``trace.f64`` (after a killed run); returns the rows.

    Refuses (:class:`RecoverError`, nothing changed) a directory whose run is alive (it holds
    ``run.lock``), a raw trace that does not validate, and a result that would not keep the
    present ``trace.csv``: fewer rows, or rows that differ from its complete lines.

    Raises:
        OSError: the raw trace is missing or unreadable.
    """
    from controller.trace.rundir import LOCK_NAME, run_alive

    pid = run_alive(out_dir)
    if pid is not None:
        raise RecoverError(f"{out_dir}: the run is alive (pid {pid} holds {LOCK_NAME}); it writes trace.csv itself")
    columns, shape = _raw_meta(out_dir)
    raw = np.memmap(out_dir / RAW_NAME, dtype="<f8", mode="r", shape=shape)
    n = _valid_rows(raw, columns)
    data = header_line(columns) + format_rows(np.asarray(raw[:n]))
    csv_path = out_dir / "trace.csv"
    if csv_path.exists():
        old = csv_path.read_bytes()
        whole = old[: old.rfind(b"\n") + 1]  # a killed flush may have left a partial last line
        old_rows = max(0, whole.count(b"\n") - 1)
        if old_rows > n:
            raise RecoverError(f"{csv_path} has {old_rows} rows, trace.f64 only {n}: not replaced")
        if not data.startswith(whole):
            first = next(
                (k for k, (a, b) in enumerate(zip(whole.split(b"\n"), data.split(b"\n"), strict=False)) if a != b), 0
            )
            raise RecoverError(f"{csv_path} and trace.f64 disagree at line {first + 1}: not replaced")
    write_atomic(csv_path, data)
    return n


def _number(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


class TraceFile:
    """Appends the trace rows ``[flushed, row_count())`` to ``out_dir/trace.csv`` from a thread.

    Args:
        out_dir: created if missing; ``trace.csv`` is truncated and gets the header at once.
        columns: the trace's column names (``t``, ``s`` and ``budget`` among them).
        trace: the preallocated trace array the control loop fills (never reallocated).
        row_count: the number of complete rows (the loop writes a row, then advances the count).
        period_s: flush period (``loops.trace_flush_s``).
        fsync: ``os.fsync`` after each flush (survives a power cut, not only a killed process).

    Raises:
        OSError: ``out_dir`` cannot be created or ``trace.csv`` cannot be written.
    """

    def __init__(
        self,
        out_dir: Path,
        columns: Sequence[str],
        trace: F64,
        row_count: Callable[[], int],
        period_s: float,
        fsync: bool = True,
    ) -> None:
        self.out_dir = out_dir
        self.trace_path = out_dir / "trace.csv"
        self.progress_path = out_dir / "progress.json"
        self.columns = list(columns)
        self._trace = trace
        self._row_count = row_count
        self.period_s = period_s
        self._fsync = fsync
        self._col = {name: i for i, name in enumerate(self.columns)}
        self.flushed = 0  #: rows in trace.csv
        self.flushes = 0  #: flushes that wrote rows
        self.flush_s: list[float] = []  #: wall time of each flush that wrote rows [s]
        self.error: OSError | None = None  #: the first write error (the thread then stops)
        self.complete = False  #: close() left trace.csv with every row
        self.kept_raw = False  #: close() kept trace.f64 (trace.csv incomplete: recover from it)
        self.closed = False  #: close() ran
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()  # the thread's flush vs close()'s final flush
        out_dir.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.trace_path, "wb", buffering=0)  # noqa: SIM115 - closed in close()
        self._write(header_line(self.columns))
        self._progress("running")

    # -- lifecycle ---------------------------------------------------------------------------
    def start(self) -> None:
        """Starts the flush thread."""
        self._thread = threading.Thread(target=self._run, name="ebplan-trace", daemon=True)
        self._thread.start()

    def close(self, completed: bool, reason: str) -> None:
        """Stops the thread, appends the remaining rows, ``progress.json`` state ``ended``.

        Never raises: after a write error the whole trace is rewritten (temporary file, rename)
        so ``trace.csv`` is complete whenever the disk allows it; when it does not (a full disk),
        ``trace.csv`` keeps what it has, the raw ``trace.f64`` (every tick) is kept for
        ``ebplan trace-recover`` and :attr:`error` says why.
        """
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        n = self._row_count()
        try:
            if self.error is None:
                try:
                    self.flush()
                except OSError as exc:
                    self.error = exc
            if self.error is not None:  # a failed append may have left a partial line
                write_atomic(self.trace_path, header_line(self.columns) + format_rows(self._trace[:n]))
                self.flushed = n
            self.complete = True
        except OSError as exc:
            self.error = self.error or exc
            logger.error("--out %s: cannot write the trace: %s", self.out_dir, exc)
        finally:
            self._fh.close()
        self.kept_raw = isinstance(self._trace, np.memmap) and not self.complete
        if isinstance(self._trace, np.memmap) and self.complete:  # trace.csv has every row: the raw copy goes
            for name in (RAW_NAME, RAW_META):
                with contextlib.suppress(OSError):
                    (self.out_dir / name).unlink(missing_ok=True)
        extra: dict[str, Any] = {"completed": completed, "reason": reason, "trace_complete": self.complete}
        if not self.complete:
            extra["trace_error"] = self.message()
        try:
            self._progress("ended", **extra)
        except OSError as exc:
            logger.error("--out %s: cannot write progress.json: %s", self.out_dir, exc)
        self.closed = True

    def message(self) -> str:
        """Why ``trace.csv`` is incomplete (empty when it is not)."""
        if self.complete or self.error is None:
            return ""
        why = (
            "no space left on the device"
            if self.error.errno == errno.ENOSPC
            else (self.error.strerror or str(self.error))
        )
        return (
            f"trace.csv has {self.flushed} of {self._row_count()} rows ({why}); every tick is in "
            f"{self.out_dir / RAW_NAME}: ebplan trace-recover {self.out_dir} once there is room"
        )

    # -- the thread --------------------------------------------------------------------------
    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            try:
                self.flush()
            except OSError as exc:
                self.error = exc
                logger.error(
                    "--out %s: trace flush failed (%s); trace.f64 keeps recording, the trace is "
                    "written at the end if there is room",
                    self.out_dir,
                    exc,
                )
                return

    def flush(self) -> int:
        """Appends the rows recorded since the last flush; returns how many. Not the loop's."""
        with self._lock:
            # The control loop fills row k completely and only then sets its row count to k + 1
            # (ControllerService._record writes the row index last), and rows below the count
            # are never written again: every row in [flushed, n) is complete and final.
            n = self._row_count()
            if n <= self.flushed:
                return 0
            t0 = time.perf_counter()
            self._write(format_rows(self._trace[self.flushed : n], chunk=FORMAT_CHUNK_ROWS))
            if self._fsync:
                os.fsync(self._fh.fileno())
            written = n - self.flushed
            self.flushed = n
            self._progress("running")
            self.flushes += 1
            self.flush_s.append(time.perf_counter() - t0)
            return written

    def _write(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            n = self._fh.write(view)
            if n is None or n <= 0:  # pragma: no cover - a regular file never reports EAGAIN
                raise OSError(f"short write to {self.trace_path}")
            view = view[n:]

    def _progress(self, state: str, **extra: Any) -> None:
        n = self.flushed
        last = self._trace[n - 1] if n else None
        data: dict[str, Any] = {
            "state": state,
            "ticks": n,
            "t": _number(last[self._col["t"]]) if last is not None else None,
            "s": _number(last[self._col["s"]]) if last is not None else None,
            "budget": _number(last[self._col["budget"]]) if last is not None else None,
        }
        data.update(extra)
        write_atomic(self.progress_path, dumps_json(data))
