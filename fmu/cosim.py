"""A fixed-step co-simulation master on FMPy's low-level ``FMU2Slave`` API (FMPy: the ``fmu`` extra).

For now the planner FMU runs against the scenario's "model" budget meter, the planner's own
energy model: each step the master sets ``budget``, calls ``doStep(t, dt)``, reads the outputs
and subtracts the ``energy_tick`` output from the budget (with the thesis's one-time drop of the
remainder, 20 % at s = 0.3 for rr-planar) — the loop of ``sim.thesis.rr_planar_planner``.

Every run is bounded twice: by ``max_ticks`` (``ebplan fmu cosim``: the scenario's
``run.max_time_s`` of simulated time, as ``ebplan sim``) and by ``max_wall_s`` of wall time, so a
planner that never reaches the path end (a budget it crawls on, an FMU of another scenario) ends
with its trace and says which bound ended it (``CosimSummary.ended_by``).

Writes ``trace.csv`` (one row per control tick) and ``summary.json``.
"""

from __future__ import annotations

import csv
import json
import math
import shutil
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, Self

import numpy as np

from controller.planner import StepStatus
from controller.progress import Progress
from controller.trace import TraceSchema
from sim.openloop import BudgetDrop, OpenLoopTick, is_end, run_open_loop

from .build import MeterSpec

FINISHED = 2


class FmuError(RuntimeError):
    """An FMI call failed or the FMU does not look like an ebplan planner FMU."""


LogSink = Callable[[int, str, str], None]


class Fmu2:
    """One instance of an FMI 2.0 CS FMU (extracted to a temporary directory), initialized.

    Args:
        fmu_path: the ``.fmu`` file.
        start_values: parameter/input values set before initialization, by name.
        log: optional callable ``(status, category, message)`` receiving the FMU's log messages;
            None prints nothing.
        logging_on: debug logging (info messages).
    """

    def __init__(
        self,
        fmu_path: str | Path,
        start_values: dict[str, float | int | bool] | None = None,
        log: LogSink | None = None,
        logging_on: bool = False,
        instance_name: str = "fmu",
    ) -> None:
        from controller.extras import require

        require("fmpy.fmi2", "ebplan cosim")  # one clear line without the fmu extra
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave, defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

        self._tmp = tempfile.mkdtemp(prefix="ebplan-cosim-")
        self._slave: Any = None
        try:
            self.md = read_model_description(str(fmu_path))
            if self.md.coSimulation is None:
                raise FmuError(f"{fmu_path} is not a co-simulation FMU")
            unzip = extract(str(fmu_path), unzipdir=self._tmp)
            self.vars: dict[str, Any] = {v.name: v for v in self.md.modelVariables}
            self.dt = float(self.md.defaultExperiment.stepSize)
            self.dim = sum(1 for n in self.vars if n.startswith("q_d["))
            self._log = log

            def _logger(env: object, name: bytes, status: int, category: bytes, message: bytes) -> None:
                if self._log is not None:
                    self._log(int(status), category.decode(errors="replace"), message.decode(errors="replace"))

            cb = fmi2CallbackFunctions()
            cb.logger = fmi2CallbackLoggerTYPE(_logger)
            cb.allocateMemory = defaultCallbacks.allocateMemory
            cb.freeMemory = defaultCallbacks.freeMemory
            try:
                from ctypes import byref

                from fmpy.logging import addLoggerProxy

                addLoggerProxy(byref(cb))
            except Exception:  # pragma: no cover - the proxy only formats variadic messages
                pass
            self._callbacks = cb  # keep the ctypes objects alive as long as the instance
            self._logger_ref = _logger
            slave = FMU2Slave(
                guid=self.md.guid,
                unzipDirectory=unzip,
                modelIdentifier=self.md.coSimulation.modelIdentifier,
                instanceName=instance_name,
            )
            slave.instantiate(callbacks=cb, loggingOn=logging_on)
            self._slave = slave
            slave.setupExperiment(startTime=0.0)
            slave.enterInitializationMode()
            for name, value in (start_values or {}).items():
                self.set(name, value)
            slave.exitInitializationMode()
        except BaseException:
            self.close()
            raise
        self.t = 0.0
        self.ticks = 0

    # ---- plumbing ----------------------------------------------------------------------
    def vr(self, name: str) -> int:
        try:
            return int(self.vars[name].valueReference)
        except KeyError:
            raise FmuError(f"the FMU has no variable {name!r}") from None

    def set(self, name: str, value: float | int | bool) -> None:
        var = self.vars.get(name)
        if var is None:
            raise FmuError(f"the FMU has no variable {name!r}")
        vr = [int(var.valueReference)]
        if var.type == "Real":
            self._slave.setReal(vr, [float(value)])
        elif var.type == "Integer":
            self._slave.setInteger(vr, [int(value)])
        elif var.type == "Boolean":
            self._slave.setBoolean(vr, [bool(value)])
        else:
            raise FmuError(f"{name}: unsupported type {var.type}")

    def get(self, name: str) -> float | int | bool:
        var = self.vars[name]
        vr = [int(var.valueReference)]
        if var.type == "Real":
            return float(self._slave.getReal(vr)[0])
        if var.type == "Integer":
            return int(self._slave.getInteger(vr)[0])
        return bool(self._slave.getBoolean(vr)[0])

    def do_step(self) -> None:
        """One communication step of the default step size (dt)."""
        self._slave.doStep(currentCommunicationPoint=self.t, communicationStepSize=self.dt)
        self.ticks += 1
        self.t = self.ticks * self.dt

    @property
    def raw(self) -> Any:
        """The underlying ``fmpy.fmi2.FMU2Slave``."""
        return self._slave

    def close(self) -> None:
        if self._slave is not None:
            slave, self._slave = self._slave, None
            try:
                slave.terminate()
            finally:
                slave.freeInstance()
        shutil.rmtree(self._tmp, ignore_errors=True)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None) -> None:
        self.close()


class PlannerFmu(Fmu2):
    """One instance of the planner FMU, ready to step (see :class:`Fmu2` for the arguments)."""

    def __init__(
        self,
        fmu_path: str | Path,
        start_values: dict[str, float | int | bool] | None = None,
        log: LogSink | None = None,
        logging_on: bool = False,
        instance_name: str = "planner",
    ) -> None:
        super().__init__(fmu_path, start_values, log, logging_on, instance_name)
        self._budget_vr = [self.vr("budget")]
        self.out_names = [
            "s",
            "sd",
            "sdd",
            "v",
            "error",
            "predicted_energy",
            "energy_tick",
            *[f"q_d[{i + 1}]" for i in range(self.dim)],
            *[f"qd_d[{i + 1}]" for i in range(self.dim)],
            *[f"qdd_d[{i + 1}]" for i in range(self.dim)],
        ]
        self._out_vrs = [self.vr(n) for n in self.out_names]
        self._int_vrs = [self.vr("status"), self.vr("flags")]

    # ---- stepping ----------------------------------------------------------------------
    def set_budget(self, budget: float) -> None:
        self._slave.setReal(self._budget_vr, [budget])

    def step(self, budget: float) -> int:
        """Sets the budget, steps one tick and returns the status output."""
        self.set_budget(budget)
        self.do_step()
        return int(self._slave.getInteger(self._int_vrs[:1])[0])

    def outputs(self) -> list[float]:
        """The Real outputs in the order of ``out_names``."""
        return [float(x) for x in self._slave.getReal(self._out_vrs)]

    def status_flags(self) -> tuple[int, int]:
        st, fl = self._slave.getInteger(self._int_vrs)
        return int(st), int(fl)


class _FmuStepper:
    """The planner FMU as the open loop steps it (``sim.openloop``): ``step`` sets the budget,
    steps one tick and reads the Real outputs into ``values``; ``out`` reads ``s``, ``sd``, ``v``
    and ``energy_tick`` from them."""

    def __init__(self, fmu: PlannerFmu) -> None:
        self._fmu = fmu
        self.values: list[float] = []
        self.s_idx, self.sd_idx, self.sdd_idx, self.v_idx, self.err_idx, self.e_idx = (
            fmu.out_names.index(nm) for nm in ("s", "sd", "sdd", "v", "error", "energy_tick")
        )
        self.out = self

    def step(self, budget: float) -> int:
        status = self._fmu.step(budget)
        self.values = self._fmu.outputs()
        return status

    @property
    def s(self) -> float:
        return self.values[self.s_idx]

    @property
    def sd(self) -> float:
        return self.values[self.sd_idx]

    @property
    def v(self) -> float:
        return self.values[self.v_idx]

    @property
    def energy_tick(self) -> float:
        return self.values[self.e_idx]


@dataclass(frozen=True)
class CosimSummary:
    """What ``summary.json`` holds."""

    fmu: str
    meter: str
    ticks: int  # control ticks executed (setpoints produced), as ``ebplan sim`` counts them
    dt_s: float
    duration_s: float
    status: str  # StepStatus name of the last step
    status_code: int
    finished: bool
    v0: float
    v_before_drop: float | None
    v_final: float
    budget_initial: float
    budget_left: float
    energy_used: float
    #: what ended the run: "planner" (FINISHED, STOPPED or an error status), "max_ticks" (the
    #: simulated-time bound) or "wall_time" (the wall-time bound)
    ended_by: str = "planner"
    wall_s: float = 0.0  #: wall time of the stepping [s]


class _WallTimeError(Exception):
    """Raised from the tick callback to end the open loop at the wall-time bound."""


#: ticks between two looks at the wall clock (and the progress line)
_CLOCK_EVERY = 64


def run_cosim(
    fmu_path: str | Path,
    meter: MeterSpec,
    out_dir: str | Path | None = None,
    start_values: dict[str, float | int | bool] | None = None,
    max_ticks: int | None = None,
    log: LogSink | None = None,
    plant_path: str | Path | None = None,
    max_wall_s: float | None = None,
    progress: Progress | None = None,
) -> CosimSummary:
    """Runs the planner FMU against a budget meter until it finishes or fails, or a bound ends it.

    The trace has the columns of :mod:`controller.trace.schema` (the FMU's ``error`` output is
    ``energy_error``; what the co-simulation does not know, e.g. currents, is NaN).

    Meter "model" (no ``plant_path``): the open loop of ``sim.openloop`` (``sim.thesis``'s): step
    with ``max(budget, 0)``; stop on an error status, FINISHED or STOPPED; else ``budget -=
    energy_tick`` and, once, ``budget *= 1 - drop_fraction`` when ``s >= drop_at_s``.

    Meter "plant" (``plant_path``: a plant FMU with inputs q_d/qd_d/qdd_d and an ``energy``
    output, e.g. :func:`fmu.plant.build_plant_fmu`): Gauss-Seidel, planner first; the planner's
    setpoint goes to the plant, the plant steps dt, and the budget loses the plant's energy
    increment over that step (same drop rule). Build the planner with ``energy_sum = integral``
    so that the prediction and the meter count the same quantity (joules of the unit-mass model).

    Bounds: ``max_ticks`` control ticks (None: 10 million) and ``max_wall_s`` seconds of wall
    time (None: none); the summary's ``ended_by`` says which ended the run. ``progress`` (e.g.
    ``controller.progress.Progress()`` on stderr) gets a line with t, s, v and the budget.

    Writes ``trace.csv`` and ``summary.json`` into ``out_dir`` if given.
    """
    rows: list[Sequence[float]] = []
    wall0 = time.monotonic()
    wall_limit = math.inf if max_wall_s is None else wall0 + max_wall_s
    last: list[OpenLoopTick] = []  # the latest tick (a wall-time stop reads its budget)
    v_at_drop: list[float] = []
    plant: Fmu2 | None = None
    with PlannerFmu(fmu_path, start_values=start_values, log=log, instance_name="planner") as fmu:
        try:
            v0 = float(fmu.get("v"))
            n = fmu.dim
            set_names = [
                *(f"q_d[{i + 1}]" for i in range(n)),
                *(f"qd_d[{i + 1}]" for i in range(n)),
                *(f"qdd_d[{i + 1}]" for i in range(n)),
            ]
            plant_names = [*(f"q[{i + 1}]" for i in range(n)), "energy"]
            sp_idx = [fmu.out_names.index(nm) for nm in set_names]
            stepper = _FmuStepper(fmu)
            plant_out: list[float] = []
            plant_energy = 0.0
            meter_fn: Callable[[], float] | None = None
            if plant_path is not None:
                plant = Fmu2(plant_path, log=log, instance_name="plant")
                if plant.dim != n:
                    raise FmuError(f"the plant has {plant.dim} joints, the planner {n}")
                the_plant = plant
                in_vrs = [plant.vr(nm) for nm in set_names]
                out_vrs = [plant.vr(nm) for nm in plant_names]

                def plant_meter() -> float:
                    """The plant steps dt under the tick's setpoint; the tick used its energy increment."""
                    nonlocal plant_out, plant_energy
                    the_plant.raw.setReal(in_vrs, [stepper.values[i] for i in sp_idx])
                    the_plant.raw.doStep(currentCommunicationPoint=fmu.t - fmu.dt, communicationStepSize=fmu.dt)
                    plant_out = [float(x) for x in the_plant.raw.getReal(out_vrs)]
                    used = plant_out[-1] - plant_energy
                    plant_energy = plant_out[-1]
                    return used

                meter_fn = plant_meter

            def on_tick(tick: OpenLoopTick) -> None:
                out = stepper.values
                st, fl = fmu.status_flags()
                q_meas = plant_out[:n] if plant is not None else [math.nan] * n
                q_set = [out[i] for i in sp_idx]
                tracking = max(abs(a - b) for a, b in zip(q_set[:n], q_meas, strict=True)) if plant else math.nan
                row: list[float] = [
                    fmu.t,
                    out[stepper.s_idx],
                    out[stepper.sd_idx],
                    out[stepper.sdd_idx],
                    out[stepper.v_idx],
                    tick.budget,
                    out[stepper.err_idx],
                    float(st),
                    float(fl),
                    out[stepper.e_idx],
                    tick.used,
                    tick.energy_used,
                    tracking,
                ]
                for i in range(n):
                    row += [q_meas[i], q_set[i], math.nan, q_set[n + i], math.nan, math.nan, math.nan]
                rows.append(row)
                if tick.dropped:
                    v_at_drop.append(out[stepper.v_idx])
                last[:] = [tick]
                if tick.k % _CLOCK_EVERY == 0:
                    now = time.monotonic()
                    if progress is not None:
                        progress.update(_progress_text(fmu.t, stepper, tick.budget, now - wall0, max_wall_s))
                    if now > wall_limit:
                        raise _WallTimeError

            drop = None if meter.drop_at_s is None else BudgetDrop(meter.drop_fraction, at_s=meter.drop_at_s)
            limit = max_ticks if max_ticks is not None else 10_000_000
            try:
                run = run_open_loop(stepper, meter.budget0, drop, max_ticks=limit, meter=meter_fn, on_tick=on_tick)
            except _WallTimeError:
                tick = last[0]
                status, budget, energy, ended_by = tick.status, tick.budget, tick.energy_used, "wall_time"
                v_before = v_at_drop[0] if v_at_drop else None
            else:
                status, budget, energy = run.status, run.budget_left, run.energy_used
                ended_by = "planner" if is_end(status) else "max_ticks"
                v_before = run.v_before_drop if run.drop_tick else None
            wall_s = time.monotonic() - wall0
            if progress is not None:
                progress.done(_progress_text(fmu.t, stepper, budget, wall_s, max_wall_s))
            header = TraceSchema(joints=n).columns
            summary = CosimSummary(
                fmu=str(fmu_path),
                meter="model" if plant is None else f"plant:{plant_path}",
                ticks=len(rows),
                dt_s=fmu.dt,
                duration_s=float(rows[-1][0]) if rows else 0.0,
                status=StepStatus(status).name,
                status_code=int(status),
                finished=status == FINISHED,
                v0=v0,
                v_before_drop=v_before,
                v_final=float(rows[-1][header.index("v")]) if rows else v0,
                budget_initial=meter.budget0,
                budget_left=budget,
                energy_used=energy,
                ended_by=ended_by,
                wall_s=wall_s,
            )
        finally:
            if plant is not None:
                plant.close()
    if out_dir is not None:
        d = Path(out_dir)
        d.mkdir(parents=True, exist_ok=True)
        with (d / "trace.csv").open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(header)
            for r in rows:
                w.writerow([repr(float(x)) if isinstance(x, float) else x for x in r])
        (d / "summary.json").write_text(json.dumps(_jsonable(asdict(summary)), indent=2) + "\n")
        from controller.views.run_file import RUN_MCAP, RunInfo, write_run_mcap

        info = RunInfo(
            run_id=d.name,
            kind="cosim",
            robot_id=Path(fmu_path).stem,
            config_json=json.dumps(
                {"fmu": str(fmu_path), "meter": asdict(meter), "plant": None if plant_path is None else str(plant_path)}
            ),
        )
        write_run_mcap(
            d / RUN_MCAP,
            header,
            np.asarray(rows, dtype=np.float64).reshape(len(rows), len(header)),
            info,
            summary=_jsonable(asdict(summary)),
        )
    return summary


def _progress_text(t: float, stepper: _FmuStepper, budget: float, wall_s: float, max_wall_s: float | None) -> str:
    bound = "" if max_wall_s is None else f" of {max_wall_s:g}"
    if not stepper.values:
        return f"fmu cosim: t = {t:.2f} s ({wall_s:.1f} s wall{bound})"
    return (
        f"fmu cosim: t = {t:.2f} s, s = {stepper.s:.4f}, v = {stepper.v:.5g}, budget {budget:.6g} "
        f"({wall_s:.1f} s wall{bound})"
    )


def _jsonable(d: dict[str, Any]) -> dict[str, Any]:
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}
