"""``ebplan run`` from arguments to exit code: the one top-level handler of a run.

Whatever goes wrong ends in one line on stderr naming the cause and a documented exit code
(:class:`~controller.service.results.ExitCode`), within a bounded time, with whatever was started
torn down: configuration errors and the guard's start check (2) before anything starts,
start-up failures (3) from inside the service's start-up structure, run failures (1), and an
unexpected exception (4, its traceback logged: a bug). SIGTERM/SIGINT at any moment — while the
configuration loads, while the robot model is built, during start-up or the run — stop cleanly
with exit 0 (:func:`stop_signals`).
"""

from __future__ import annotations

import asyncio
import logging
import signal
import sys
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TextIO

from controller.config import ConfigError, ServiceConfig, commissioning_problem, load_service_config
from controller.logs import setup_logging
from controller.progress import Progress, bar
from controller.service.app import ControllerService, ServiceError
from controller.service.protocols import DriveSetFactory
from controller.service.results import ExitCode, RunResult, optimal_outcome
from controller.stopping import StopRequested, stop_signals

logger = logging.getLogger("ebplan.run")


def _ignore_signals() -> None:
    """After the run, on the way out: a late signal changes nothing (the outputs are written)."""
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, signal.SIG_IGN)


def run_command(
    config: str | None,
    overrides: Sequence[str],
    out: str | None,
    factory: Callable[[ServiceConfig], DriveSetFactory],
    stderr: TextIO | None = None,
    stdout: TextIO | None = None,
    log_level: str = "info",
) -> int:
    """Loads the configuration, builds and runs the service; returns the exit code.

    ``out`` is the base directory of the run directories (``--out``); ``factory`` chooses the
    drive set (the CLI's: embedded simulation or EPOS2); ``log_level`` one of
    :data:`controller.logs.LEVELS` (journald-native under systemd, :func:`controller.logs.setup_logging`).
    """
    err = stderr or sys.stderr
    std = stdout or sys.stdout
    with stop_signals():
        try:
            return _run(config, overrides, out, factory, err, std, log_level)
        except StopRequested as stop:
            err.write(f"ebplan run: stopped on request ({stop}) before the drives were started\n")
            return int(ExitCode.OK)


def _run(
    config: str | None,
    overrides: Sequence[str],
    out: str | None,
    factory: Callable[[ServiceConfig], DriveSetFactory],
    err: TextIO,
    std: TextIO,
    log_level: str,
) -> int:
    try:
        cfg = load_service_config(config, overrides)
    except ConfigError as exc:
        err.write(f"ebplan: configuration error: {exc}\n")
        return int(ExitCode.CONFIG)
    problem = commissioning_problem(cfg)
    if problem is not None:
        err.write(f"ebplan run: {problem}\n")
        return int(ExitCode.CONFIG)
    setup_logging(log_level)
    try:
        # the model, the planner tables and the guard's start check: nothing starts yet
        service = ControllerService(
            cfg, factory(cfg), out_base=Path(out) if out else None, config_file=config, overrides=overrides
        )
    except (ServiceError, ValueError) as exc:
        err.write(f"ebplan run: {exc}\n")
        return int(ExitCode.CONFIG)
    except Exception as exc:  # a bug: nothing was started, say it with the traceback
        traceback.print_exc(file=err)
        err.write(f"ebplan run: internal error while building the run: {type(exc).__name__}: {exc}\n")
        return int(ExitCode.INTERNAL)
    err.write(banner(cfg, config, overrides, out))
    err.flush()
    result = asyncio.run(_with_progress(service, Progress(err)))
    _ignore_signals()
    _report(result, service, err, std)
    return int(result.exit_code)


def banner(cfg: ServiceConfig, config: str | None, overrides: Sequence[str], out: str | None) -> str:
    """What this run is, said before it starts: the config file, the bus, where the telemetry is,
    where the outputs go."""
    d, t = cfg.drives, cfg.telemetry
    source = config or "the embedded demo (controller/config/demo.toml)"
    sets = f" with {len(overrides)} --set override{'s' if len(overrides) != 1 else ''}" if overrides else ""
    if cfg.sim.enabled:
        bus = (
            f"{d.interface} bus {d.channel!r}, {len(d.axes)} simulated EPOS2 drives moving a simulated "
            f"{cfg.robot.model}"
        )
    elif d.interface == "socketcand":
        bus = f"socketcand {d.host}:{d.port} bus {d.channel!r}, {len(d.axes)} EPOS2 axes"
    else:
        bus = f"{d.interface} {d.channel}, {len(d.axes)} EPOS2 axes at {d.bitrate // 1000} kbit/s"
    if t.enabled:
        where = ", ".join(t.listen) or ", ".join(t.connect) or "no endpoint"
        tele = (
            f"{t.key_prefix}/** on {where} "
            f"(watch: ebplan monitor|record|view --connect {(t.listen or t.connect or ['?'])[0]})"
        )
    else:
        tele = "off (telemetry.enabled = false)"
    outputs = (
        f"{out}/<UTC start>-<id>/ (and {out}/latest): trace.csv, run.mcap, summary.json" if out else "none (no --out)"
    )
    return f"ebplan run: config {source}{sets}\n  drives:    {bus}\n  telemetry: {tele}\n  outputs:   {outputs}\n"


def progress_line(service: ControllerService) -> str:
    """Where the run is (read from the trace rows the loop completed; the loop is not touched)."""
    tick = service.tick
    k = tick.rows
    if k == 0:
        return f"ebplan run: {service.phase}"
    row = tick.trace[k - 1]
    col = service.columns.index
    t, s, sd, budget, v = (float(row[col(c)]) for c in ("t", "s", "sd", "budget", "v"))
    unit = "J" if service.planner.kernel_block().energy_unit == "J" else "EU"
    # the optimal timing's v is the plan's energy price: its path speed says more
    pace = f"ṡ = {sd:.4g} 1/s" if service.cfg.planner.timing == "optimal" else f"v = {v:.4g}"
    return f"{bar(s, 20)} s = {s:5.3f}  t = {t:6.2f} s  budget {budget:.4g} {unit}  {pace}"


async def _with_progress(service: ControllerService, progress: Progress) -> RunResult:
    """The run, with a progress line every 0.5 s: redrawn on a terminal, a plain line every 5 s into
    a pipe or the journal (:mod:`controller.progress`)."""
    task = asyncio.ensure_future(service.run())
    try:
        while not task.done():
            await asyncio.wait({task}, timeout=0.5)
            if not task.done():
                progress.update(progress_line(service))
    finally:
        progress.done()
    return task.result()


def _fig(x: float | None, spec: str) -> str:
    """A summary's figure as text (``null`` in the summary: n/a)."""
    return "n/a" if x is None else format(x, spec)


def _timing_text(summary: dict[str, Any]) -> str:
    """The thesis timing's final v, or the optimal timing's rest time and binding limit."""
    opt = summary.get("optimal")
    return optimal_outcome(opt) if isinstance(opt, dict) else f"v = {_fig(summary['v_final'], '.4g')}"


def _report(result: RunResult, service: ControllerService, err: TextIO, std: TextIO) -> None:
    s = result.summary
    code = result.exit_code
    if code == ExitCode.STARTUP:
        err.write(f"ebplan run: start-up failed, nothing moved: {result.reason}\n")
    elif code == ExitCode.INTERNAL:
        err.write(f"ebplan run: {result.reason} (a bug; the traceback is above; the axes were stopped)\n")
    else:
        left = s["budget_left_fraction"]
        left_text = "n/a (the path end was not reached)" if left is None else f"{left * 100:.3f} %"
        std.write(
            f"{'completed' if result.completed else 'NOT completed'}: {result.reason}; "
            f"{s['duration_s']:.2f} s, budget left {left_text} at the path end, "
            f"{_timing_text(s)}, max tracking error {_fig(s['max_tracking_error'], '.4f')} rad, "
            f"{s['overruns']} overruns, lateness p50/p99 {_fig(s['lateness_p50_ms'], '.2f')}/"
            f"{_fig(s['lateness_p99_ms'], '.1f')} ms\n"
        )
        if code == ExitCode.FAILED:
            err.write(f"ebplan run: the run failed: {result.reason}\n")
    if s.get("trace_error"):
        err.write(f"ebplan run: {s['trace_error']}\n")
    if service.output_error:
        err.write(f"ebplan run: {service.output_error}\n")
    if service.out_dir is not None:
        std.write(f"run directory: {service.out_dir}\n")
        made = [name for name in ("trace.csv", "run.mcap", "summary.json") if (service.out_dir / name).exists()]
        std.write(f"  files: {', '.join(made) or 'none'} (figures: ebplan plot {service.out_dir / 'run.mcap'})\n")
    std.flush()
