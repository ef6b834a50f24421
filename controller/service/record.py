"""The run record: one writer of a run's directory and files for ``ebplan run``, the daemon and ``ebplan sim``.

A record is a directory no other run writes into (:mod:`controller.trace.rundir`: a new
``BASE/<UTC start>-<id>/`` with ``latest`` and retention, or an exact directory claimed, refused if
it holds another run's data), locked while the run goes, with ``run.json`` (who, when, the effective
configuration). Then, as the run needs:

- **streamed** (the service and the daemon): ``trace.f64``, a shared file mapping the loop records
  into (its space reserved up front: a SIGKILL loses no tick, a full disk is an error at start),
  and a :class:`controller.trace.TraceFile` thread appending the rows to ``trace.csv`` every
  ``loops.trace_flush_s`` (the loop never waits on the disk);
- **whole** (the simulator, whose trace is in memory): ``trace.csv`` written at the end;

and at the end :meth:`RunRecord.finish`: ``summary.json`` (validated against the one schema,
:mod:`controller.service.summary`; the reserved space given back first so a disk that filled
during the run still takes it; written atomically) and ``run.mcap`` (the trace as recording
channels, :mod:`controller.views.run_file`), then the lock released.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from controller.service.summary import SUMMARY_SCHEMA, dump, finite, validate
from controller.trace import (
    RunDir,
    RunDirError,
    TraceFile,
    claim_dir,
    format_rows,
    header_line,
    open_run_dir,
    raw_trace,
    write_atomic,
)

if TYPE_CHECKING:
    from controller.config import ServiceConfig
    from controller.service.motion import Motion

logger = logging.getLogger("ebplan.record")

F64 = npt.NDArray[np.float64]


def versions() -> dict[str, str]:
    """The software a run record names (``summary.json``, the daemon's ``run.json``): what
    ``run.mcap`` names (:func:`controller.views.mcap_file.versions`: ebplan, the kernel, numpy,
    scipy, Pinocchio, Zenoh, pydantic, …) and the CAN stack a run on the drives goes through."""
    import importlib.metadata

    from controller.views.mcap_file import versions as file_versions

    out = file_versions()
    for dist in ("python-can", "canopen"):
        try:
            out[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            out[dist] = "not installed"
    return out


class RecordError(Exception):
    """The run record cannot be had: the directory, its lock, or the trace's space (nothing ran)."""


def _oserror_text(exc: OSError) -> str:
    return exc.strerror if exc.strerror and exc.filename is None and str(exc).startswith("[Errno") else str(exc)


class RunRecord:
    """One run's directory and files (see the module's documentation).

    Open one with :meth:`open`; :meth:`finish` ends it (and never raises: a file that cannot be
    written is logged and said in :attr:`error`).
    """

    def __init__(self, run_dir: RunDir) -> None:
        self.run_dir = run_dir
        self.path = run_dir.path  #: the run's own directory
        self.run_id = run_dir.run_id or run_dir.path.name
        self.trace_file: TraceFile | None = None
        self.error = ""  #: why summary.json could not be written (the run itself went on)

    @classmethod
    def open(
        cls, meta: dict[str, Any], *, base: Path | None = None, path: Path | None = None, keep_runs: int = 0
    ) -> RunRecord:
        """A new run directory in ``base`` (retention ``keep_runs``), or ``path`` itself; RecordError."""
        try:
            if base is not None and path is None:
                run_dir = open_run_dir(base, keep_runs, meta)
            elif path is not None and base is None:
                run_dir = claim_dir(path, meta)
            else:
                raise ValueError("give base or path, not both")
        except RunDirError as exc:
            raise RecordError(f"output directory: {exc}") from None
        return cls(run_dir)

    # -- streamed: the loop records into the mapping, a thread appends trace.csv ---------------
    def stream_trace(self, columns: Sequence[str], max_rows: int, row_count: Callable[[], int], flush_s: float) -> F64:
        """``trace.f64`` mapped for ``max_rows`` rows (the space reserved) and the ``trace.csv``
        thread started; returns the mapping to record into. RecordError (the record stays open:
        :meth:`finish` still writes the summary of a run that could not start, :meth:`close` not)."""
        try:
            trace = raw_trace(self.path, columns, max_rows)
            self.run_dir.reserve()  # given back for summary.json at the end (a disk that filled mid-run)
            self.trace_file = TraceFile(self.path, columns, trace, row_count, flush_s)
        except OSError as exc:
            raise RecordError(f"output directory {self.path}: cannot write the trace: {_oserror_text(exc)}") from None
        self.trace_file.start()
        return trace

    def close_trace(self, completed: bool, reason: str) -> None:
        """The ``trace.csv`` thread's last flush (``progress.json``: ended); idempotent."""
        tf = self.trace_file
        if tf is not None and not tf.closed:
            tf.close(completed, reason)

    @property
    def trace_complete(self) -> bool | None:
        """``trace.csv`` holds every row (None: not streamed, or not closed yet)."""
        tf = self.trace_file
        return None if tf is None or not tf.closed else tf.complete

    @property
    def trace_error(self) -> str | None:
        tf = self.trace_file
        return None if tf is None or not tf.closed or tf.complete else tf.message()

    # -- whole: the simulator's trace, written at the end ---------------------------------------
    def write_trace(self, columns: Sequence[str], rows: F64) -> Path:
        """``trace.csv`` of a trace held in memory (the same bytes the streamed file has)."""
        path = self.path / "trace.csv"
        write_atomic(path, header_line(columns) + format_rows(rows))
        return path

    # -- the end --------------------------------------------------------------------------------
    def close(self) -> None:
        """The lock released, nothing more written (a run refused before it started)."""
        self.close_trace(False, "not started")
        self.run_dir.close()

    def finish(self, summary: dict[str, Any], mcap: Callable[[Path, dict[str, Any]], object] | None = None) -> None:
        """``summary.json``, then ``run.mcap`` (``mcap(directory, summary)`` writes it; None: a run
        with nothing to show), then the lock released. Never raises: a file that cannot be written
        is logged (:attr:`error` says why for ``summary.json``; the CSV is the record)."""
        run = self.run_dir
        try:
            run.release_reserve()
            try:
                write_atomic(self.path / "summary.json", _summary_text(summary))
            except OSError as exc:
                self.error = f"cannot write {self.path / 'summary.json'}: {exc.strerror or exc}"
                logger.error("%s", self.error)
            if mcap is not None:
                try:
                    mcap(self.path, summary)
                except (OSError, ValueError) as exc:
                    logger.error("%s: cannot write run.mcap: %s", self.path, exc)
        finally:
            run.close()


def service_run_mcap(
    cfg: ServiceConfig,
    motion: Motion,
    columns: Sequence[str],
    rows: F64,
    *,
    completed: bool,
    reason: str,
    t_path_end: float | None,
    started_at_ns: int,
    config_file: str | None = None,
    overrides: Sequence[str] = (),
    extra: dict[str, str] | None = None,
) -> Callable[[Path, dict[str, Any]], object]:
    """What writes ``run.mcap`` of a run on the drives (``ebplan run``'s, the daemon's) for
    :meth:`RunRecord.finish`: the trace as recording channels, the robot's end effector, the
    effective configuration, the run's start, path end and outcome on ``/log``."""

    def write(out: Path, summary: dict[str, Any]) -> object:
        from controller.views.channels import TaskView
        from controller.views.run_file import write_service_run_mcap

        planner = motion.planner
        return write_service_run_mcap(
            out,
            cfg,
            columns,
            rows,
            summary,
            completed=completed,
            reason=reason,
            robot_name=motion.robot.name,
            task=TaskView.of(motion.robot, motion.joint_path),
            energy_unit=planner.kernel_block().energy_unit,
            budget_initial=float(summary["budget_initial_planner_units"]),
            t_path_end=t_path_end,
            started_at_ns=started_at_ns,
            config_file=config_file,
            overrides=overrides,
            extra=extra,
        )

    return write


def _summary_text(summary: dict[str, Any]) -> bytes:
    """``summary.json``'s bytes, the record checked against its model first (a record that does
    not fit is a writer's bug: logged, and written as it is rather than lost; the tests validate
    every writer's record)."""
    try:
        data = dump(validate(summary))
    except ValueError as exc:
        logger.error("summary.json does not follow %s (a bug): %s", SUMMARY_SCHEMA, exc)
        data = finite(summary)
    return (json.dumps(data, indent=2, allow_nan=False) + "\n").encode("utf-8")
