"""Run directories: every run writes its own, and no run overwrites another's.

``ebplan run --out BASE`` opens ``BASE/<UTC start time>-<id>/`` (:func:`open_run_dir`), points
``BASE/latest`` at it and removes the oldest run directories beyond ``loops.keep_runs`` (never
one whose run is alive). A run holds an exclusive ``flock`` on ``run.lock`` in its directory for
as long as it runs; the kernel drops it when the process ends, however it ends, so
:func:`run_alive` tells a live run from a killed one (``ebplan trace-recover`` refuses a live
one). :func:`claim_dir` takes an exact directory for one run instead (refusing one that holds
another run's data). ``run.json`` says who started the run and when.

A run also reserves a little space (:meth:`RunDir.reserve`) that it gives back just before it
writes its summary, so a disk that filled up during the run still takes ``summary.json``.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import errno
import fcntl
import json
import logging
import os
import re
import secrets
import shutil
import socket
from pathlib import Path
from types import TracebackType
from typing import Any

logger = logging.getLogger("ebplan.rundir")

LOCK_NAME = "run.lock"
META_NAME = "run.json"
LATEST = "latest"
RESERVE_NAME = ".reserve"
#: files that mark a directory as holding a run's data
RUN_FILES = (LOCK_NAME, META_NAME, "trace.f64", "trace.csv", "summary.json", "progress.json")
#: ``20261216T035849Z-1a2b3c``
RUN_NAME = re.compile(r"^\d{8}T\d{6}Z-[0-9a-f]{6}$")


class RunDirError(Exception):
    """The run directory cannot be had: unwritable, in use, or holding another run's data."""


def holds_run_data(path: Path) -> str | None:
    """The first run file in ``path`` (a directory of a run, live or not), or None."""
    for name in RUN_FILES:
        if (path / name).exists():
            return name
    return None


def _lock(path: Path) -> int:
    """An exclusive flock on ``path/run.lock`` (the pid written into it); RunDirError if held."""
    lock_path = path / LOCK_NAME
    try:
        fd = os.open(lock_path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
    except OSError as exc:
        raise RunDirError(f"{path}: cannot create {LOCK_NAME}: {exc.strerror or exc}") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        pid = _read_pid(fd)
        os.close(fd)
        raise RunDirError(f"{path}: in use by a live run (pid {pid} holds {LOCK_NAME})") from None
    except OSError as exc:
        os.close(fd)
        raise RunDirError(f"{path}: cannot lock {LOCK_NAME}: {exc.strerror or exc}") from None
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
    except OSError as exc:
        os.close(fd)
        raise RunDirError(f"{path}: cannot write {LOCK_NAME}: {exc.strerror or exc}") from None
    return fd


def _read_pid(fd: int) -> str:
    try:
        return os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
    except OSError:
        return "?"


def run_alive(path: Path) -> str | None:
    """The pid (as text) of the live run holding ``path/run.lock``, or None when no run holds it."""
    lock_path = path / LOCK_NAME
    try:
        fd = os.open(lock_path, os.O_RDONLY | os.O_CLOEXEC)
    except FileNotFoundError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return _read_pid(fd)
    else:
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


class RunDir:
    """One run's directory, locked for the run (:func:`open_run_dir`, :func:`claim_dir`)."""

    def __init__(self, path: Path, lock_fd: int, base: Path | None = None, run_id: str = "") -> None:
        self.path = path  #: the run's own directory
        self.base = base  #: the base directory it was opened in (None: claimed exactly)
        self.run_id = run_id
        self._fd: int | None = lock_fd
        self.removed: list[Path] = []  #: old run directories removed by the retention

    def reserve(self, size: int = 1 << 20) -> None:
        """Reserve ``size`` bytes of the filesystem (released by :meth:`release_reserve`)."""
        fd = os.open(self.path / RESERVE_NAME, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC, 0o600)
        try:
            os.posix_fallocate(fd, 0, size)
        finally:
            os.close(fd)

    def release_reserve(self) -> None:
        """Give the reserved space back (before the last writes of the run)."""
        with contextlib.suppress(OSError):
            (self.path / RESERVE_NAME).unlink(missing_ok=True)

    def close(self) -> None:
        """Release the lock (the directory and its files stay)."""
        self.release_reserve()
        if self._fd is not None:
            with contextlib.suppress(OSError):
                os.close(self._fd)
            self._fd = None

    def __enter__(self) -> RunDir:
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None) -> None:
        self.close()


def _write_meta(path: Path, meta: dict[str, Any]) -> None:
    data = {
        "pid": os.getpid(),
        "host": socket.gethostname(),
        "started_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="milliseconds"),
        **meta,
    }
    (path / META_NAME).write_text(json.dumps(data, indent=2, allow_nan=False) + "\n", encoding="utf-8")


def _why(exc: OSError) -> str:
    if exc.errno == errno.ENOSPC:
        return "no space left on the device"
    return exc.strerror or str(exc)


def claim_dir(path: Path, meta: dict[str, Any] | None = None) -> RunDir:
    """``path`` itself as one run's directory: created if missing, locked; refused (RunDirError)
    if it holds another run's data."""
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RunDirError(f"{path}: cannot create the run directory: {_why(exc)}") from None
    found = holds_run_data(path)
    if found is not None:
        alive = run_alive(path)
        state = f"a live run (pid {alive})" if alive else "an earlier run"
        raise RunDirError(f"{path}: holds the data of {state} ({found}); a run never writes into another's")
    fd = _lock(path)
    try:
        _write_meta(path, meta or {})
    except OSError as exc:
        os.close(fd)
        raise RunDirError(f"{path}: cannot write {META_NAME}: {_why(exc)}") from None
    return RunDir(path, fd)


def open_run_dir(
    base: Path, keep_runs: int = 0, meta: dict[str, Any] | None = None, now: _dt.datetime | None = None
) -> RunDir:
    """A new ``base/<UTC start time>-<id>/`` for one run, locked; ``base/latest`` points at it; the
    oldest run directories beyond ``keep_runs`` (0 = keep all) are removed, never a live one.

    Raises RunDirError: ``base`` cannot be created or written, or is itself a run's directory.
    """
    try:
        base.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RunDirError(f"--out {base}: cannot create the directory: {_why(exc)}") from None
    found = holds_run_data(base)
    if found is not None:
        raise RunDirError(
            f"--out {base}: holds a run's data ({found}); --out takes a base directory, and "
            "each run writes its own directory inside it"
        )
    stamp = (now or _dt.datetime.now(_dt.UTC)).strftime("%Y%m%dT%H%M%SZ")
    path = base
    run_id = ""
    for _ in range(8):
        run_id = secrets.token_hex(3)
        path = base / f"{stamp}-{run_id}"
        try:
            path.mkdir()
            break
        except FileExistsError:
            continue
        except OSError as exc:
            raise RunDirError(f"--out {base}: cannot create a run directory: {_why(exc)}") from None
    else:  # pragma: no cover - 8 collisions of 24 random bits within one second
        raise RunDirError(f"--out {base}: no free run directory name")
    fd = _lock(path)
    run = RunDir(path, fd, base=base, run_id=run_id)
    try:
        _write_meta(path, {"run_id": run_id, **(meta or {})})
        _point_latest(base, path.name)
    except OSError as exc:
        run.close()
        raise RunDirError(f"--out {base}: cannot set up the run directory {path.name}: {_why(exc)}") from None
    run.removed = prune_runs(base, keep_runs, protect=path)
    return run


def _point_latest(base: Path, name: str) -> None:
    tmp = base / f".{LATEST}.{os.getpid()}.{secrets.token_hex(2)}"
    os.symlink(name, tmp)
    try:
        os.replace(tmp, base / LATEST)
    except OSError:
        tmp.unlink(missing_ok=True)
        raise


def run_dirs(base: Path) -> list[Path]:
    """The run directories in ``base``, oldest first (by name: the UTC start time)."""
    try:
        return sorted(p for p in base.iterdir() if RUN_NAME.match(p.name) and p.is_dir() and not p.is_symlink())
    except OSError:
        return []


def prune_runs(base: Path, keep: int, protect: Path | None = None) -> list[Path]:
    """Removes the oldest run directories of ``base`` beyond the newest ``keep`` (0: none removed);
    a live run's directory and ``protect`` are never removed. Returns what was removed."""
    if keep <= 0:
        return []
    runs = run_dirs(base)
    removed: list[Path] = []
    for path in runs[: max(0, len(runs) - keep)]:
        if protect is not None and path == protect:
            continue
        if run_alive(path) is not None:
            continue
        try:
            shutil.rmtree(path)
            removed.append(path)
        except OSError as exc:
            logger.warning("retention: cannot remove %s: %s", path, exc)
    if removed:
        logger.info("retention (keep_runs = %d): removed %d old run directories", keep, len(removed))
    return removed
