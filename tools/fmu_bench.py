"""doStep cost of the planner FMU called from FMPy, beside the Python planner's ``step()``,
measured interleaved in the same run (the machine is noisy: compare medians side by side).

Each tick of the rr-planar run (thesis §4.3.1, a prediction every tick over the remaining path)
is timed three ways: ``FMU2Slave.doStep`` alone, the whole master tick (setReal budget + doStep
+ getReal of the outputs + getInteger status), and ``Planner.step()`` through ctypes.
"""

from __future__ import annotations

import json
import statistics
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from controller.planner import Planner
from fmu.build import build_fmu, meter_for, planner_for
from fmu.cosim import PlannerFmu
from sim.openloop import BudgetDrop, run_open_loop


@dataclass(frozen=True)
class BenchResult:
    scenario: str
    v0: float
    update: str
    predict_every: int
    ticks: int
    fmu_dostep_median_us: float
    fmu_tick_median_us: float
    python_step_median_us: float
    fmu_dostep_p90_us: float
    python_step_p90_us: float
    ratio_dostep_over_python: float
    max_abs_diff_v: float


def _us(ns: list[int], q: float = 0.5) -> float:
    xs = sorted(ns)
    return xs[min(len(xs) - 1, int(q * len(xs)))] / 1e3


#: the two implementations disagreed on a tick's status: the open loop stops there
DISAGREE = -100


class _Lockstep:
    """One tick of both implementations, each timed (``time.perf_counter_ns``), for the open
    loop (``sim.openloop``): the FMU's whole master tick (setReal budget, doStep timed on its own
    inside it, getReal outputs, getInteger status), then ``planner.step()``. The loop meters the
    Python planner's ``out``; a status the two disagree on is returned as :data:`DISAGREE`."""

    def __init__(self, fmu: PlannerFmu, planner: Planner) -> None:
        self.fmu, self.planner, self.out = fmu, planner, planner.out
        self._slave = fmu.raw
        self._bvr = [fmu.vr("budget")]
        self._out_vrs = [fmu.vr(n) for n in fmu.out_names]
        self._int_vrs = [fmu.vr("status"), fmu.vr("flags")]
        self._v_idx = fmu.out_names.index("v")
        self.t_do: list[int] = []
        self.t_tick: list[int] = []
        self.t_py: list[int] = []
        self.max_dv = 0.0

    def step(self, budget: float) -> int:
        clock, fmu, slave = time.perf_counter_ns, self.fmu, self._slave
        t0 = clock()
        slave.setReal(self._bvr, [budget])
        t1 = clock()
        slave.doStep(currentCommunicationPoint=fmu.t, communicationStepSize=fmu.dt)
        t2 = clock()
        out = slave.getReal(self._out_vrs)
        st_f = slave.getInteger(self._int_vrs)[0]
        t3 = clock()
        fmu.ticks += 1
        fmu.t = fmu.ticks * fmu.dt
        t4 = clock()
        st = self.planner.step(budget)
        t5 = clock()
        self.t_do.append(t2 - t1)
        self.t_tick.append(t3 - t0)
        self.t_py.append(t5 - t4)
        self.max_dv = max(self.max_dv, abs(out[self._v_idx] - self.planner.out.v))
        return st if st_f == st else DISAGREE


def run(
    v0: float = 10.0,
    max_ticks: int | None = None,
    update: str | None = None,
    predict_every: int = 1,
    workdir: str | Path | None = None,
) -> BenchResult:
    """Builds the rr-planar FMU and times both implementations tick by tick in one run."""
    meter = meter_for("rr-planar")
    with tempfile.TemporaryDirectory(prefix="ebplan-bench-") as tmp:
        fmu_path = build_fmu(
            planner_for("rr-planar", update=update),
            Path(workdir or tmp) / "bench.fmu",
            model_name="RRPlanarBench",
            budget0=meter.budget0,
        )
        planner = planner_for("rr-planar", v0=v0, update=update)
        start: dict[str, float | int | bool] = {"v0": v0}
        if update == "newton":
            start.update({"update_rule": 1, "mu": 1.0})
        if predict_every != 1:
            start["predict_every"] = predict_every
            planner = planner.with_params(predict_every=predict_every)  # the same tunable, on the Python side
        with PlannerFmu(fmu_path, start_values=start) as fmu:
            pair = _Lockstep(fmu, planner)
            drop = None if meter.drop_at_s is None else BudgetDrop(meter.drop_fraction, at_s=meter.drop_at_s)
            run = run_open_loop(pair, meter.budget0, drop, max_ticks=10**9 if max_ticks is None else max_ticks)
    t_do, t_tick, t_py, ticks = pair.t_do, pair.t_tick, pair.t_py, run.ticks
    max_dv = pair.max_dv
    do_med, py_med = statistics.median(t_do) / 1e3, statistics.median(t_py) / 1e3
    return BenchResult(
        scenario="rr-planar",
        v0=v0,
        update=update or "fixed-gain",
        predict_every=predict_every,
        ticks=ticks,
        fmu_dostep_median_us=do_med,
        fmu_tick_median_us=statistics.median(t_tick) / 1e3,
        python_step_median_us=py_med,
        fmu_dostep_p90_us=_us(t_do, 0.9),
        python_step_p90_us=_us(t_py, 0.9),
        ratio_dostep_over_python=do_med / py_med,
        max_abs_diff_v=max_dv,
    )


def c_host(v0: float = 10.0) -> dict[str, float]:
    """The same fixed-gain run driven by the tiny C host (fmu/c/host.c): doStep timed in C."""
    import shutil
    import subprocess
    import zipfile

    from fmu.build import CFLAGS, HERE, fmi_headers_dir

    meter = meter_for("rr-planar")
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise RuntimeError("no C compiler for the C host")
    with tempfile.TemporaryDirectory(prefix="ebplan-host-") as tmp:
        d = Path(tmp)
        fmu_path = build_fmu(planner_for("rr-planar"), d / "host.fmu", model_name="RRPlanarHost", budget0=meter.budget0)
        with zipfile.ZipFile(fmu_path) as zf:
            zf.extractall(d / "unz")
            guid = zf.read("modelDescription.xml").decode().split('guid="', 1)[1].split('"', 1)[0]
        exe = d / "host"
        cmd = [
            cc,
            *[f for f in CFLAGS if f not in ("-shared", "-fPIC")],
            f"-I{fmi_headers_dir()}",
            str(HERE / "c" / "host.c"),
            "-o",
            str(exe),
            "-ldl",
        ]
        subprocess.run(cmd, check=True, capture_output=True, text=True)
        proc = subprocess.run(
            [
                str(exe),
                str(d / "unz"),
                "RRPlanarHost",
                guid,
                repr(v0),
                repr(meter.budget0),
                repr(meter.drop_at_s),
                repr(meter.drop_fraction),
            ],
            check=True,
            capture_output=True,
            text=True,
        )
        result: dict[str, float] = json.loads(proc.stdout)
        return result


def main(json_path: str | None = None, v0: float = 10.0, max_ticks: int | None = None) -> int:
    """Prints the doStep and planner.step() medians (µs) of interleaved runs, and the C host's."""
    rows = [
        run(v0=v0, max_ticks=max_ticks),
        run(v0=v0, max_ticks=max_ticks, update="newton"),
        run(v0=v0, max_ticks=max_ticks, predict_every=100),
    ]
    host = c_host(v0)
    w = sys.stdout.write
    w("planner FMU doStep (FMPy FMU2Slave) vs Python Planner.step(), interleaved per tick, rr-planar\n")
    w(
        f"{'update':>10} {'pred/N':>6} {'ticks':>6} {'doStep med':>11} {'p90':>8} {'FMU tick med':>13} "
        f"{'step() med':>11} {'p90':>8} {'doStep/step':>12} {'max|dv|':>8}\n"
    )
    for r in rows:
        w(
            f"{r.update:>10} {r.predict_every:>6} {r.ticks:>6} {r.fmu_dostep_median_us:>9.2f}us "
            f"{r.fmu_dostep_p90_us:>6.1f}us {r.fmu_tick_median_us:>11.2f}us {r.python_step_median_us:>9.2f}us "
            f"{r.python_step_p90_us:>6.1f}us {r.ratio_dostep_over_python:>12.3f} {r.max_abs_diff_v:>8.1e}\n"
        )
    w(
        f"C host (fmu/c/host.c), fixed-gain, 1 prediction/tick: {int(host['ticks'])} ticks, doStep median "
        f"{host['dostep_median_ns'] / 1e3:.2f}us, p90 {host['dostep_p90_ns'] / 1e3:.1f}us, "
        f"v_final {host['v_final']:.6f}\n"
    )
    if json_path:
        Path(json_path).write_text(json.dumps({"fmpy": [asdict(r) for r in rows], "c_host": host}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    from controller.extras import MissingExtraError

    try:
        raise SystemExit(main(sys.argv[1] if len(sys.argv) > 1 else None))
    except MissingExtraError as exc:  # FMPy is the fmu extra
        sys.stderr.write(f"tools.fmu_bench: {exc}\n")
        raise SystemExit(2) from None
