"""The figures of a run: one module for the service, the simulator, co-simulation and recordings.

Everything is read into the columns of the one trace schema (:mod:`controller.trace.schema`:
``t, s, v, budget, q1, q1_d, …``), whatever it came from — a ``trace.csv`` (``ebplan run``,
``ebplan sim``, ``ebplan fmu cosim``), a run's ``run.mcap``, an MCAP recording of the telemetry or a
JSON-lines recording — and drawn the same way (matplotlib, Agg):

* ``budget_v.png``: the remaining budget and the predicted energy in the budget's unit (J with
  the full-dynamics model), the pace v (thesis timing) or the path speed ṡ (optimal timing: there
  the trace's v is the plan's energy price), and s; budget drops (disturbances) marked on every panel;
* ``joints.png``: per joint, one colour: position (solid) against its setpoint (dashed), the
  tracking error, velocity (solid) against its setpoint (dashed), the command (velocity [°/s] or
  torque [N·m]) and the motor current [A]; angles in degrees, as the thesis gives them; a panel
  whose values are all unmeasured is left out;
* ``task_path.png``: only for traces with task columns: the path in the task plane against the
  reference, and the task coordinates over time, lengths and angles on separate axes.

Joints are numbered from 1, as in the trace and the thesis, and named in the legends as the robot
model names them (the run's ``ebplan.joints`` metadata, or the robot of its config: the URDF's
joint names; ``q1 …`` when neither is known). A file with nothing to draw is a
:class:`FigureError` naming it, never a traceback.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]
DEG = 180.0 / math.pi
#: one colour per joint (matplotlib's tab10; the Foxglove layout uses the same)
COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f"]


class FigureError(ValueError):
    """The file cannot be drawn (missing, unreadable, empty, not a trace or recording)."""


@dataclass
class RunData:
    """A run as trace columns, plus what the figures need to label it."""

    columns: dict[str, F64]
    title: str
    energy_unit: str = "planner unit"
    meter_unit: str = ""
    #: units of the task components x1 … xm (e.g. mm, mm, mm, rad)
    task_units: list[str] = field(default_factory=list)
    #: (t [s], label) of the budget drops
    disturbances: list[tuple[float, str]] = field(default_factory=list)
    #: planner.timing of the run: "thesis" (v is the pace) or "optimal" (v is the energy price)
    timing: str = "thesis"
    #: the robot model's joint names (empty: unknown, the legends say q1 …)
    joint_names: list[str] = field(default_factory=list)

    def joint_label(self, i: int) -> str:
        """Joint ``i`` (1-based) as the robot names it, else ``q{i}``."""
        return self.joint_names[i - 1] if len(self.joint_names) == self.joints else f"q{i}"

    @property
    def joints(self) -> int:
        return sum(1 for c in self.columns if c.startswith("q") and c[1:].isdigit())

    @property
    def task(self) -> int:
        return sum(1 for c in self.columns if c.startswith("x") and c[1:].isdigit())

    def get(self, name: str) -> F64 | None:
        """A column that exists and holds at least one measured value, else None."""
        col = self.columns.get(name)
        if col is None or not np.any(np.isfinite(col)):
            return None
        return col


def energy_label(unit: str) -> str:
    """The energy axis: ``J`` (full-dynamics model), else the linearized model's own unit."""
    if unit in ("EU", "planner unit", ""):
        return "energy [EU]\n(linearized model's unit)"
    return f"energy [{unit}]"


# ---- reading --------------------------------------------------------------------------------


def _beside(path: Path) -> dict[str, Any]:
    summary = path.with_name("summary.json")
    if not summary.is_file():
        return {}
    try:
        data = json.loads(summary.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _run_config(path: Path) -> dict[str, Any]:
    """The config a run directory's ``run.json`` records (the service and the daemon write one)."""
    try:
        data = json.loads(path.with_name("run.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    config = data.get("config") if isinstance(data, dict) else None
    return config if isinstance(config, dict) else {}


def joint_names_of(config: dict[str, Any]) -> list[str]:
    """The joint names of the robot a run's config describes (``robot.urdf`` or the built-in
    ``robot.model``: the URDF's), or [] when it names none."""
    from controller.config import RobotConfig
    from controller.ros2.robot import RobotDescription

    robot = config.get("robot") if isinstance(config.get("robot"), dict) else None
    if robot is None:
        return []
    try:
        return list(RobotDescription.of(RobotConfig.model_validate(robot)).joint_names)
    except ValueError:  # pydantic's ValidationError and DescriptionError are ValueErrors
        return []


def _timing(summary: dict[str, Any], config: dict[str, Any]) -> str:
    timing = summary.get("timing") or config.get("planner", {}).get("timing")
    if timing is None and isinstance(summary.get("optimal"), dict):  # sim summaries
        timing = "optimal"
    return str(timing or "thesis")


def _from_csv(path: Path) -> RunData:
    with path.open(newline="", encoding="utf-8") as fh:
        reader = csv.reader(fh)
        header = next(reader, None)
        if not header:
            raise FigureError(f"{path}: empty file")
        rows = [[float(x) for x in row] for row in reader if row]
    if not rows:
        raise FigureError(f"{path}: nothing to plot: a header and no rows (a run stopped before its first tick)")
    data = np.asarray(rows, dtype=np.float64)
    if data.shape[1] != len(header):
        raise FigureError(f"{path}: rows of {data.shape[1]} values under a header of {len(header)}")
    summary, config = _beside(path), _run_config(path)
    # the trace's budget column is in planner units: ``planner_unit`` (summary.json's one schema,
    # ebplan.summary/v1, whose budget_unit is the budget source's); before it, budget_unit named it
    unit = (
        summary.get("planner_unit")
        or (summary.get("budget_unit") if "schema" not in summary else None)
        or summary.get("energy_unit")
        or ("J" if config.get("planner", {}).get("energy_model") == "dynamic" else "planner unit")
    )
    # path.resolve(): a run read through BASE/latest is named by its own directory
    run = RunData(
        {c: data[:, k] for k, c in enumerate(header)},
        title=summary.get("scenario") or path.resolve().parent.name,
        energy_unit=str(unit),
        task_units=[str(u) for u in summary.get("task_units", [])],
        timing=_timing(summary, config),
        joint_names=joint_names_of(config),
    )
    run.disturbances = budget_drops(run)
    return run


def _stack(samples: list[dict[str, Any]], key: str, width: int) -> F64:
    out = np.full((len(samples), width), np.nan)
    for r, s in enumerate(samples):
        v = s.get(key)
        if isinstance(v, list):
            n = min(width, len(v))
            out[r, :n] = [x if isinstance(x, int | float) else np.nan for x in v[:n]]
    return out


def from_samples(
    planner: list[dict[str, Any]],
    joints: list[dict[str, Any]],
    title: str,
    energy_unit: str = "planner unit",
    timing: str = "thesis",
) -> RunData:
    """Telemetry samples (``ebplan.planner/v1``, ``ebplan.joints/v2``) as trace columns."""
    if not planner:
        raise FigureError(f"{title}: nothing to plot: no planner samples")
    cols: dict[str, F64] = {}

    def scalar(samples: list[dict[str, Any]], key: str) -> F64:
        return np.array([float(s[key]) if isinstance(s.get(key), int | float) else np.nan for s in samples])

    fields = (("t", "t"), ("s", "s"), ("sd", "sd"), ("v", "v"), ("budget", "budget"), ("energy_error", "error"))
    for name, key in fields:
        cols[name] = scalar(planner, key)
    if joints:
        tj = scalar(joints, "t")
        n = max((len(j["q"]) for j in joints if isinstance(j.get("q"), list)), default=0)
        stacked = {f: _stack(joints, f, n) for f in ("q", "q_ref", "qd", "qd_ref", "command", "current", "tau")}
        names = {
            "q": "q{i}",
            "q_ref": "q{i}_d",
            "qd": "qd{i}",
            "qd_ref": "qd{i}_d",
            "command": "u{i}",
            "current": "i{i}",
            "tau": "tau{i}",
        }
        for i in range(n):  # joints sampled on their own clock: put them on the planner's
            for f, tpl in names.items():
                cols[tpl.format(i=i + 1)] = (
                    np.interp(cols["t"], tj, stacked[f][:, i]) if len(tj) > 1 else (np.full(len(cols["t"]), np.nan))
                )
    run = RunData(cols, title=title, energy_unit=energy_unit, timing=timing)
    run.disturbances = budget_drops(run)
    return run


def _from_mcap(path: Path) -> RunData:
    from controller.views.mcap_file import messages, read_metadata

    try:
        meta = read_metadata(path)
        planner: list[dict[str, Any]] = []
        joints: list[dict[str, Any]] = []
        for m in messages(path, ["/planner", "/joints"]):
            (planner if m.topic == "/planner" else joints).append(m.data)
    except Exception as exc:  # mcap's reader raises its own classes for a file that is not MCAP
        raise FigureError(f"{path}: cannot read it as MCAP: {exc}") from None
    units = meta.get("ebplan.units", {})
    run_meta = meta.get("ebplan.run", {})
    title = run_meta.get("run_id") or path.stem
    config = _config_attachment(path)
    unit = "J" if config.get("planner", {}).get("energy_model") == "dynamic" else "planner unit"
    run = from_samples(
        planner,
        joints,
        f"{title} ({run_meta.get('kind', 'recording')})",
        energy_unit=units.get("budget", unit),
        timing=_timing({}, config),
    )
    try:
        names = json.loads(meta.get("ebplan.joints", {}).get("names", "[]"))
    except ValueError:
        names = []
    run.joint_names = [str(n) for n in names] if isinstance(names, list) and names else joint_names_of(config)
    return run


def _config_attachment(path: Path) -> dict[str, Any]:
    """A recording's config attachment (``config.json``), or {}."""
    from controller.views.mcap_file import read_attachments

    try:
        config = json.loads(read_attachments(path).get("config.json", b"{}"))
    except ValueError:
        return {}
    return config if isinstance(config, dict) else {}


def _from_jsonl(path: Path) -> RunData:
    planner, joints = [], []
    with path.open(encoding="utf-8") as fh:
        for line in fh:
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
            except ValueError as exc:
                raise FigureError(f"{path}: not JSON lines: {exc}") from None
            if rec.get("stream") == "planner":
                planner.append(rec.get("payload", {}))
            elif rec.get("stream") == "joints":
                joints.append(rec.get("payload", {}))
    return from_samples(planner, joints, path.stem)


def load(path: Path) -> RunData:
    """A ``trace.csv``, ``.mcap`` (run file or recording) or ``.jsonl`` recording as trace columns."""
    if not path.is_file():
        raise FigureError(f"{path}: no such file")
    try:
        if path.suffix == ".mcap":
            return _from_mcap(path)
        if path.suffix == ".jsonl":
            return _from_jsonl(path)
        return _from_csv(path)
    except (OSError, UnicodeDecodeError) as exc:
        raise FigureError(f"{path}: cannot read it: {exc}") from None
    except ValueError as exc:
        if isinstance(exc, FigureError):
            raise
        raise FigureError(f"{path}: not a trace: {exc}") from None


def budget_drops(run: RunData) -> list[tuple[float, str]]:
    """Ticks where the budget falls by more than 2 % of its start at once (a disturbance), as
    ``(t, "budget −20 %")``; the steady consumption of a tick is far below that."""
    b, t = run.get("budget"), run.get("t")
    if b is None or t is None or len(b) < 3:
        return []
    start = float(np.nanmax(b[: max(1, len(b) // 100)]))
    if not math.isfinite(start) or start <= 0:
        return []
    d = np.diff(b)
    out = []
    for k in np.flatnonzero(d < -0.02 * start):
        before = b[k]
        out.append((float(t[k + 1]), f"budget −{100 * (-d[k]) / before:.0f} %" if before > 0 else "budget drop"))
    return out


# ---- drawing --------------------------------------------------------------------------------


def _mark(axes: list[Any], run: RunData) -> None:
    for k, (t, label) in enumerate(run.disturbances):
        for j, ax in enumerate(axes):
            ax.axvline(t, color="#d62728", ls=":", lw=1.2, label=label if (j == 0 and k < 3) else None)


def plot(run: RunData, out_dir: Path) -> list[Path]:
    """Writes the figures of ``run`` into ``out_dir``; returns their paths."""
    from controller.extras import require

    require("matplotlib", "ebplan plot").use("Agg")
    plt = require("matplotlib.pyplot", "ebplan plot")
    t = run.get("t")
    if t is None:
        raise FigureError(f"{run.title}: no time column: nothing to plot")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FigureError(f"{out_dir}: cannot create it: {exc.strerror or exc}") from None
    written = [_budget_figure(plt, run, t, out_dir)]
    joints = _joints_figure(plt, run, t, out_dir)
    if joints is not None:
        written.append(joints)
    if run.task:
        written.append(_task_figure(plt, run, t, out_dir))
    return written


def _save(plt: Any, fig: Any, title: str, path: Path) -> Path:
    """Titles, lays out and writes ``fig`` to ``path`` (PNG), then closes it."""
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _budget_figure(plt: Any, run: RunData, t: F64, out_dir: Path) -> Path:
    fig, axs = plt.subplots(3, 1, sharex=True, figsize=(8, 7.5))
    budget, e = run.get("budget"), run.get("energy_error")
    if budget is not None:
        axs[0].plot(t, budget, color=COLORS[0], label="budget left (given to the planner)")
        if e is not None:
            axs[0].plot(
                t,
                budget + e,
                color=COLORS[1],
                ls="--",
                lw=1.0,
                label="predicted energy of the rest of the path (the thesis's J)",
            )
        top = float(np.nanmax(budget))
        if math.isfinite(top) and top > 0:  # the first predictions (v far off) would flatten the budget
            axs[0].set_ylim(min(0.0, float(np.nanmin(budget))) - 0.05 * top, 1.3 * top)
    axs[0].set_ylabel(energy_label(run.energy_unit))
    sd, v = run.get("sd"), run.get("v")
    if run.timing == "optimal" and sd is not None:  # v is the plan's energy price there, not a pace
        axs[1].plot(t, sd, color=COLORS[2])
        axs[1].set_ylabel("path speed ṡ [1/s]\n(optimal timing)")
        middle = "path speed"
    elif run.timing == "optimal" and v is not None:
        axs[1].semilogy(t, np.where(v > 0, v, np.nan), color=COLORS[2])
        axs[1].set_ylabel("energy price λ [s per unit]\n(optimal timing)")
        middle = "energy price"
    else:
        if v is not None:
            axs[1].plot(t, v, color=COLORS[2])
        axs[1].set_ylabel("v [1]\n(decision variable: the pace)")
        middle = "v"
    s = run.get("s")
    if s is not None:
        axs[2].plot(t, s, color=COLORS[4])
    axs[2].set_ylabel("path parameter s [1]")
    axs[2].set_xlabel("t [s]")
    _mark(list(axs), run)
    for ax in axs:
        ax.grid(True, alpha=0.4)
    axs[0].legend(loc="upper right", fontsize=8)
    return _save(plt, fig, f"{run.title}: budget, {middle} and path progress", out_dir / "budget_v.png")


def _joints_figure(plt: Any, run: RunData, t: F64, out_dir: Path) -> Path | None:
    n = run.joints
    if n == 0:
        return None
    q = [run.get(f"q{i}") for i in range(1, n + 1)]
    q_d = [run.get(f"q{i}_d") for i in range(1, n + 1)]
    panels: list[tuple[str, Any]] = [("position [°]  (solid: measured, dashed: setpoint)", "position")]
    if any(a is not None and b is not None for a, b in zip(q, q_d, strict=True)):
        panels.append(("tracking error\nsetpoint − measured [°]", "error"))
    if any(run.get(f"qd{i}") is not None for i in range(1, n + 1)):
        panels.append(("velocity [°/s]  (dashed: setpoint)", "velocity"))
    if any(run.get(f"u{i}") is not None for i in range(1, n + 1)):
        panels.append(("velocity command u [°/s]", "u"))
    if any(run.get(f"tau{i}") is not None for i in range(1, n + 1)):
        panels.append(("torque command [N·m]", "tau"))
    if any(run.get(f"i{i}") is not None for i in range(1, n + 1)):
        panels.append(("motor current [A]", "current"))
    fig, axs = plt.subplots(len(panels), 1, sharex=True, figsize=(8.5, 2.1 * len(panels) + 1.0), squeeze=False)
    axes = [a[0] for a in axs]
    for ax, (label, kind) in zip(axes, panels, strict=True):
        for i in range(1, n + 1):
            c = COLORS[(i - 1) % len(COLORS)]
            qi, qi_d = q[i - 1], q_d[i - 1]
            if kind == "position":
                if qi is not None:
                    ax.plot(t, DEG * qi, color=c, lw=1.2, label=run.joint_label(i))
                if qi_d is not None:
                    ax.plot(t, DEG * qi_d, color=c, lw=1.0, ls="--")
            elif kind == "error":
                if qi is not None and qi_d is not None:
                    ax.plot(t, DEG * (qi_d - qi), color=c, lw=1.0, label=run.joint_label(i))
            elif kind == "velocity":
                meas, ref = run.get(f"qd{i}"), run.get(f"qd{i}_d")
                if meas is not None:
                    ax.plot(t, DEG * meas, color=c, lw=1.1)
                if ref is not None:
                    ax.plot(t, DEG * ref, color=c, lw=1.0, ls="--")
            else:
                col = run.get(f"{'i' if kind == 'current' else kind}{i}")
                if col is not None:
                    ax.plot(t, DEG * col if kind == "u" else col, color=c, lw=1.0)
        ax.set_ylabel(label, fontsize=8)
        ax.grid(True, alpha=0.4)
    axes[0].legend(loc="upper right", fontsize=7, ncol=min(n, 6))
    axes[-1].set_xlabel("t [s]")
    _mark(axes, run)
    return _save(plt, fig, f"{run.title}: joints (one colour per joint)", out_dir / "joints.png")


def _task_figure(plt: Any, run: RunData, t: F64, out_dir: Path) -> Path:
    m = run.task
    units = run.task_units if len(run.task_units) == m else ["task unit"] * m
    lengths = [i for i in range(1, m + 1) if units[i - 1] in ("m", "mm")]
    angles = [i for i in range(1, m + 1) if units[i - 1] == "rad"]
    fig = plt.figure(figsize=(11, 5.5))
    ax_path = fig.add_subplot(1, 2, 1)
    plane = (lengths[0], lengths[2]) if len(lengths) >= 3 else (1, 2) if m >= 2 else (1, 1)
    names = {1: "x", 2: "y", 3: "z"}
    xa, xb = run.get(f"x{plane[0]}"), run.get(f"x{plane[1]}")
    ra, rb = run.get(f"x{plane[0]}_d"), run.get(f"x{plane[1]}_d")
    if ra is not None and rb is not None:
        ax_path.plot(ra, rb, color="#7f7f7f", lw=1.2, ls="--", label="reference")
    if xa is not None and xb is not None:
        ax_path.plot(xa, xb, color=COLORS[0], lw=1.0, label="executed")
        ax_path.plot(xa[:1], xb[:1], "ko", label="start")
    ax_path.set_xlabel(f"{names.get(plane[0], 'x1')} [{units[plane[0] - 1]}]")
    ax_path.set_ylabel(f"{names.get(plane[1], 'x2')} [{units[plane[1] - 1]}]")
    ax_path.set_aspect("equal", adjustable="datalim")
    ax_path.grid(True, alpha=0.4)
    ax_path.legend(fontsize=8)
    ax_path.set_title("task-space path")
    rows = 2 if angles else 1
    ax_len = fig.add_subplot(rows, 2, 2)
    for i in lengths or range(1, m + 1):
        c = COLORS[(i - 1) % len(COLORS)]
        meas, ref = run.get(f"x{i}"), run.get(f"x{i}_d")
        if meas is not None:
            ax_len.plot(t, meas, color=c, lw=1.1, label=names.get(i, f"x{i}") if i in lengths else f"x{i}")
        if ref is not None:
            ax_len.plot(t, ref, color=c, lw=1.0, ls="--")
    ax_len.set_ylabel(f"position [{units[(lengths or [1])[0] - 1]}]")
    ax_len.legend(fontsize=7)
    ax_len.grid(True, alpha=0.4)
    axes = [ax_len]
    if angles:
        ax_ang = fig.add_subplot(rows, 2, 4, sharex=ax_len)
        for i in angles:
            c = COLORS[(i - 1) % len(COLORS)]
            meas, ref = run.get(f"x{i}"), run.get(f"x{i}_d")
            if meas is not None:
                ax_ang.plot(t, DEG * meas, color=c, lw=1.1, label="pitch" if i == m else f"x{i}")
            if ref is not None:
                ax_ang.plot(t, DEG * ref, color=c, lw=1.0, ls="--")
        ax_ang.set_ylabel("angle [°]")
        ax_ang.legend(fontsize=7)
        ax_ang.grid(True, alpha=0.4)
        axes.append(ax_ang)
    axes[-1].set_xlabel("t [s]")
    _mark(axes, run)
    return _save(plt, fig, f"{run.title}: task space (solid: executed, dashed: reference)", out_dir / "task_path.png")


def plot_file(path: Path, out_dir: Path | None = None) -> list[Path]:
    """``ebplan plot FILE``: the figures of a trace or recording, beside it by default."""
    return plot(load(path), out_dir or path.parent)
