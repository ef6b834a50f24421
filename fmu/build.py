"""Export a :class:`~controller.planner.Planner` as a native FMI 2.0 Co-Simulation FMU.

The FMU runs the planner's own C kernel (``controller/planner/kernel.c``, compiled into the FMU's
binary beside the FMI wrapper ``fmu/c/ebplan_fmu.c``) on the tables the Python planner built:

- ``resources/path.f64``  the path table, C order (G, 4, n): f, f', f'', f''' per node
- ``resources/phi.f64``   Φ_j, (M + 1, 9) row-major; ``resources/gamma.f64`` Γ_j, (M + 1, 3)
- ``resources/dyn.f64``, ``resources/copper.f64``, ``resources/coulomb.f64``  full-dynamics
  tables (energy model "dynamic")
- ``resources/params.txt`` the kernel's parameter block, ``key value`` lines, doubles as C99
  hexadecimal floats (exact round trip through ``strtod``)

The keys and tables are those of ``controller/planner/layout.py`` (docs/kernel-abi.md): the
builder writes them from ``Planner.kernel_block()``, and the FMU's loader iterates the same list
(``fmu/c/ebp_params_keys.h``, generated), rejecting an unknown or missing key.

All ``.f64`` files are raw little-endian IEEE float64. The FMI 2.0 headers are the project's own
(``fmu/c/fmi2*.h``, package data, ABI-identical to the standard's): building needs no FMPy.
"""

from __future__ import annotations

import ctypes
import hashlib
import math
import os
import shutil
import subprocess
import sys
import tempfile
import uuid
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from controller.planner import LiftedSystem, PathPlanner, Planner, PlannerParams, kernel_sources, thesis_system
from controller.planner.layout import KERNEL_CFLAGS, LAYOUT, SHARED_LIBRARY_FLAGS

HERE = Path(__file__).resolve().parent
WRAPPER = HERE / "c" / "ebplan_fmu.c"
KEYS_HEADER = HERE / "c" / "ebp_params_keys.h"  # generated from layout.py
CFLAGS = (*KERNEL_CFLAGS, *SHARED_LIBRARY_FLAGS)  # the kernel's flags, as setup.py and _binding use them
EXTRA_CFLAGS = ("-fvisibility=hidden",)  # export only the fmi2* functions (FMI2_Export), not ebp_*

# Base value references of the setpoint vectors: q_d[i] = Q_BASE + i, and so on (n <= 16).
Q_BASE, QD_BASE, QDD_BASE = 100, 200, 300


class FmuBuildError(RuntimeError):
    """The FMU could not be built (no compiler, no FMI headers, compile error, bad planner)."""


@dataclass(frozen=True)
class Var:
    """One scalar variable of the model description."""

    name: str
    vr: int
    type: str  # Real | Integer | Boolean
    causality: str
    variability: str
    description: str
    start: float | int | bool | None = None
    initial: str | None = None
    unit: str | None = None
    min: float | int | None = None
    max: float | int | None = None
    c_name: str | None = None  # the C define VR_<c_name>; None for the vector entries


@dataclass(frozen=True)
class Units:
    """Units of the setpoints and of the energy (depend on the planner)."""

    q: str | None
    qd: str | None
    qdd: str | None
    energy: str


UNIT_DEFS: dict[str, dict[str, int]] = {
    "s": {"s": 1},
    "1/s": {"s": -1},
    "1/s2": {"s": -2},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "rad/s2": {"rad": 1, "s": -2},
    "m": {"m": 1},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "J": {"kg": 1, "m": 2, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "kg.m2": {"kg": 1, "m": 2},
    "W": {"kg": 1, "m": 2, "s": -3},
    "EU": {},  # the planner's energy unit of the linearized (unit-mass) model
}


def _fmt(x: float | int | bool) -> str:
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, int):
        return str(x)
    return repr(float(x))


def variables(planner: PathPlanner, budget0: float, units: Units) -> list[Var]:
    """The variables of the FMU, in model-description order."""
    b = planner.kernel_block()
    n = planner.dim
    rule = "fixed-gain: [v per energy unit]; newton: dimensionless (1 = full Newton step)"
    out: list[Var] = [
        # parameters users tune (tunable: may change between steps; checked by ebp_check_params)
        Var(
            "mu",
            1,
            "Real",
            "parameter",
            "tunable",
            f"step gain of the update of v ({rule})",
            start=b.float_param("mu"),
            initial="exact",
            min=0.0,
            c_name="MU",
        ),
        Var(
            "update_rule",
            10,
            "Integer",
            "parameter",
            "tunable",
            "update of v: 0 fixed-gain v <- v - mu e (eq. 4.5), 1 newton v <- v - mu e/(dJ/dv) (eq. 3.25)",
            start=b.int_param("update_rule"),
            initial="exact",
            min=0,
            max=_enum_max("update_rule"),
            c_name="UPDATE_RULE",
        ),
        Var(
            "energy_sum",
            11,
            "Integer",
            "parameter",
            "tunable",
            "energy sum: 0 per-sample J = sum E_j (eq. 4.2), 1 integral J = sum sd_j E_j dt (eq. 3.21)",
            start=b.int_param("energy_sum"),
            initial="exact",
            min=0,
            max=_enum_max("energy_sum"),
            c_name="ENERGY_SUM",
        ),
        Var(
            "armijo",
            16,
            "Boolean",
            "parameter",
            "tunable",
            "Armijo backtracking on the predicted error (eq. 3.27-3.28)",
            start=bool(b.int_param("armijo")),
            initial="exact",
            c_name="ARMIJO",
        ),
        Var(
            "armijo_delta",
            5,
            "Real",
            "parameter",
            "tunable",
            "Armijo delta (eq. 3.27)",
            start=b.float_param("armijo_delta"),
            initial="exact",
            min=0.0,
            c_name="ARMIJO_DELTA",
        ),
        Var(
            "armijo_sigma",
            6,
            "Real",
            "parameter",
            "tunable",
            "Armijo step reduction sigma in (0, 1) (eq. 3.28)",
            start=b.float_param("armijo_sigma"),
            initial="exact",
            min=0.0,
            max=1.0,
            c_name="ARMIJO_SIGMA",
        ),
        Var(
            "armijo_max_backtracks",
            14,
            "Integer",
            "parameter",
            "tunable",
            "at most this many Armijo halvings",
            start=b.int_param("armijo_max_backtracks"),
            initial="exact",
            min=0,
            c_name="ARMIJO_MAX_BACKTRACKS",
        ),
        Var(
            "derivative",
            13,
            "Integer",
            "parameter",
            "tunable",
            "newton dJ/dv: 0 total (horizon end moves with v), 1 fixed-horizon (thesis ex. 1-3)",
            start=b.int_param("derivative"),
            initial="exact",
            min=0,
            max=_enum_max("derivative"),
            c_name="DERIVATIVE",
        ),
        Var(
            "v_min",
            2,
            "Real",
            "parameter",
            "tunable",
            "lower bound of v (above 1/K_dc so that s reaches 1)",
            start=b.float_param("v_min"),
            initial="exact",
            c_name="V_MIN",
        ),
        Var(
            "v_max",
            3,
            "Real",
            "parameter",
            "tunable",
            "upper bound of v",
            start=b.float_param("v_max"),
            initial="exact",
            c_name="V_MAX",
        ),
        Var(
            "predict_every",
            12,
            "Integer",
            "parameter",
            "tunable",
            "a prediction and update of v every N control ticks (Remark 7)",
            start=b.int_param("predict_every"),
            initial="exact",
            min=1,
            c_name="PREDICT_EVERY",
        ),
        Var(
            "stride_nodes",
            15,
            "Integer",
            "parameter",
            "tunable",
            "0: exact prediction over every sample; P > 0: about P quadrature nodes over the horizon",
            start=b.int_param("stride_nodes"),
            initial="exact",
            min=0,
            c_name="STRIDE_NODES",
        ),
        Var(
            "v0",
            4,
            "Real",
            "parameter",
            "fixed",
            "initial decision variable v (clamped to [v_min, v_max])",
            start=float(planner.v),
            initial="exact",
            c_name="V0",
        ),
        # fixed by the exported tables
        Var(
            "dt",
            20,
            "Real",
            "local",
            "constant",
            "control period: every doStep is a whole number n >= 1 of ticks of dt (n ticks on the same "
            "inputs; the lifted system is discretized at dt)",
            start=b.float_param("dt"),
            initial="exact",
            unit="s",
            c_name="DT",
        ),
        Var(
            "dim",
            21,
            "Integer",
            "local",
            "constant",
            "path dimension n (entries of q_d, qd_d, qdd_d)",
            start=n,
            initial="exact",
            c_name="DIM",
        ),
        # inputs
        Var(
            "budget",
            30,
            "Real",
            "input",
            "continuous",
            "remaining energy budget (planner units); NaN, inf or negative -> status -1, safe setpoint",
            start=float(budget0),
            unit=units.energy,
            c_name="BUDGET",
        ),
        Var(
            "v_override",
            31,
            "Real",
            "input",
            "discrete",
            "value v is reset to (clamped to [v_min, v_max]) at every step where v_reset is true",
            start=float(planner.v),
            c_name="V_OVERRIDE",
        ),
        Var(
            "v_reset",
            32,
            "Boolean",
            "input",
            "discrete",
            "when true at a doStep, v starts that tick from v_override (the tick's update then applies)",
            start=False,
            c_name="V_RESET",
        ),
        # outputs (the setpoint of the tick just stepped, as Planner.step() writes planner.out)
        Var("s", 40, "Real", "output", "discrete", "path parameter s in [0, 1] of this tick's setpoint", c_name="S"),
        Var("sd", 41, "Real", "output", "discrete", "ds/dt", unit="1/s", c_name="SD"),
        Var("sdd", 42, "Real", "output", "discrete", "d2s/dt2", unit="1/s2", c_name="SDD"),
        Var("v", 43, "Real", "output", "discrete", "decision variable v after this tick's update", c_name="V"),
        Var(
            "error",
            44,
            "Real",
            "output",
            "discrete",
            "e = J - budget of the last prediction (held between predictions)",
            unit=units.energy,
            c_name="ERROR",
        ),
        Var(
            "predicted_energy",
            45,
            "Real",
            "output",
            "discrete",
            "J: predicted energy of the remaining path at the last prediction",
            unit=units.energy,
            c_name="PREDICTED_ENERGY",
        ),
        Var("dJ_dv", 46, "Real", "output", "discrete", "dJ/dv of the last prediction (newton only)", c_name="DJ_DV"),
        Var(
            "energy_tick",
            47,
            "Real",
            "output",
            "discrete",
            "energy this tick counts for in the planner's model (the model budget meter subtracts it)",
            unit=units.energy,
            c_name="ENERGY_TICK",
        ),
        Var(
            "energy_step",
            48,
            "Real",
            "output",
            "discrete",
            "energy the ticks of the last doStep count for in the planner's model (= energy_tick when the "
            "step is one tick; a model budget meter stepping n*dt subtracts this)",
            unit=units.energy,
            c_name="ENERGY_STEP",
        ),
        Var(
            "status",
            50,
            "Integer",
            "output",
            "discrete",
            f"< 0: error with a safe setpoint; {LAYOUT.group('status').describe()}",
            c_name="STATUS",
        ),
        Var("flags", 51, "Integer", "output", "discrete", f"bits: {LAYOUT.group('flags').describe()}", c_name="FLAGS"),
        Var(
            "horizon",
            52,
            "Integer",
            "output",
            "discrete",
            "horizon length m (samples) of the last prediction",
            c_name="HORIZON",
        ),
        Var("tick", 53, "Integer", "output", "discrete", "control ticks done", c_name="TICK"),
        Var(
            "finished",
            54,
            "Boolean",
            "output",
            "discrete",
            "s reached 1: holding the end of the path",
            c_name="FINISHED",
        ),
    ]
    space = " (task space, the path's units)" if units.q is None else ""
    vectors = (
        ("q_d", Q_BASE, "setpoint position f_{k}(s)" + space, units.q),
        ("qd_d", QD_BASE, "setpoint velocity f'_{k}(s) sd", units.qd),
        ("qdd_d", QDD_BASE, "setpoint acceleration f''_{k}(s) sd^2 + f'_{k}(s) sdd", units.qdd),
    )
    for name, base, desc, unit in vectors:
        out.extend(
            Var(f"{name}[{i + 1}]", base + i, "Real", "output", "discrete", desc.format(k=i + 1), unit=unit)
            for i in range(n)
        )
    for v in out:
        if v.causality == "output":
            object.__setattr__(v, "initial", "calculated")
    return out


def _enum_max(name: str) -> int:
    return max(m.value for m in LAYOUT.group(name).members)


def units_for(planner: PathPlanner) -> Units:
    """Joint space: rad. Task space: left undeclared (task entries mix lengths and angles, and the
    scenario's length unit is the user's), the descriptions say so."""
    block = planner.kernel_block()
    energy = block.energy_unit
    if block.space == "task":
        return Units(q=None, qd=None, qdd=None, energy=energy)
    return Units(q="rad", qd="rad/s", qdd="rad/s2", energy=energy)


#: FMPy's default experiment samples at most this many output intervals (it doubles the
#: ``stepSize`` until ``(stop - start) / interval <= 1000``, ``fmpy.simulation.simulate_fmu``)
FMPY_MAX_INTERVALS = 1000
#: ticks held at rest after the path end in the default experiment
HOLD_TICKS = 10


@dataclass(frozen=True)
class DefaultExperiment:
    """The FMU's default experiment: ``stepSize`` = dt, ``stopTime`` = a whole path."""

    step_size: float
    stop_time: float | None
    path_ticks: int | None  #: ticks to s = 1 with the budget input held at its start value


def default_experiment(planner: PathPlanner, budget0: float, max_ticks: int = 2_000_000) -> DefaultExperiment:
    """The experiment ``fmpy simulate planner.fmu`` runs with no options: the whole path.

    The FMU is stepped with its inputs at their start values (the budget held at ``budget0``: no
    meter), which is what a tool does with no input file. The path end comes from a twin of the
    planner (same kernel, tables and parameters: the FMU agrees with it bit for bit) stepped
    that way. The stop time is the path end plus :data:`HOLD_TICKS`, rounded up to a whole number
    of the output intervals FMPy derives from ``stepSize`` (dt doubled until at most
    :data:`FMPY_MAX_INTERVALS` intervals), so that every step FMPy takes is a whole number of ticks
    and the last one ends at the stop time. A planner that does not reach s = 1 within
    ``max_ticks`` (e.g. a zero budget: status -1) gets no stop time.
    """
    dt = float(planner.kernel_block().float_param("dt"))
    twin = planner.with_params()
    ticks = None
    for k in range(max_ticks):
        rc = twin.step(budget0)
        if rc < 0:
            break
        if twin.finished:
            ticks = k + 1
            break
    if ticks is None:
        return DefaultExperiment(dt, None, None)
    total = ticks + HOLD_TICKS
    factor = 1
    while math.ceil(total / factor) > FMPY_MAX_INTERVALS:
        factor *= 2
    total = math.ceil(total / factor) * factor
    return DefaultExperiment(dt, total * dt, ticks)


def model_description(planner: PathPlanner, model_name: str, guid: str, budget0: float, description: str) -> bytes:
    """The modelDescription.xml of the planner FMU."""
    block = planner.kernel_block()
    exp = default_experiment(planner, budget0)
    return model_xml(
        model_name,
        guid,
        description,
        variables(planner, budget0, units_for(planner)),
        step_size=block.float_param("dt"),
        variable_step=False,
        source_files=("kernel.c", "timing.c", "ebplan_fmu.c"),
        tool=f"ebplan fmu build (kernel {block.kernel_digest})",
        stop_time=exp.stop_time,
    )


def model_xml(
    model_name: str,
    guid: str,
    description: str,
    vars_: list[Var],
    step_size: float,
    variable_step: bool,
    source_files: tuple[str, ...],
    tool: str,
    stop_time: float | None = None,
) -> bytes:
    """A Co-Simulation modelDescription.xml of scalar variables (outputs are initial unknowns)."""
    root = ET.Element(
        "fmiModelDescription",
        {
            "fmiVersion": "2.0",
            "modelName": model_name,
            "guid": guid,
            "description": description,
            "generationTool": tool,
            "variableNamingConvention": "structured",
            "numberOfEventIndicators": "0",
        },
    )
    cs = ET.SubElement(
        root,
        "CoSimulation",
        {
            "modelIdentifier": model_name,
            "needsExecutionTool": "false",
            "canHandleVariableCommunicationStepSize": "true" if variable_step else "false",
            "canInterpolateInputs": "false",
            "maxOutputDerivativeOrder": "0",
            "canRunAsynchronuously": "false",
            "canBeInstantiatedOnlyOncePerProcess": "false",
            "canNotUseMemoryManagementFunctions": "false",
            "canGetAndSetFMUstate": "false",
            "canSerializeFMUstate": "false",
            "providesDirectionalDerivative": "false",
        },
    )
    files = ET.SubElement(cs, "SourceFiles")
    for f in source_files:
        ET.SubElement(files, "File", {"name": f})
    used = sorted({v.unit for v in vars_ if v.unit})
    ud = ET.SubElement(root, "UnitDefinitions")
    for u in used:
        ue = ET.SubElement(ud, "Unit", {"name": u})
        exps = UNIT_DEFS[u]
        if exps:
            ET.SubElement(ue, "BaseUnit", {k: str(e) for k, e in exps.items()})
    cats = ET.SubElement(root, "LogCategories")
    for name, desc in (
        ("logStatusError", "errors"),
        ("logStatusWarning", "warnings (e.g. planner error status)"),
        ("logInfo", "information (only with debug logging on)"),
    ):
        ET.SubElement(cats, "Category", {"name": name, "description": desc})
    experiment = {"startTime": "0.0", "stepSize": repr(float(step_size))}
    if stop_time is not None:
        experiment["stopTime"] = repr(float(stop_time))
    ET.SubElement(root, "DefaultExperiment", experiment)
    mv = ET.SubElement(root, "ModelVariables")
    for v in vars_:
        attrs = {
            "name": v.name,
            "valueReference": str(v.vr),
            "description": v.description,
            "causality": v.causality,
            "variability": v.variability,
        }
        if v.initial:
            attrs["initial"] = v.initial
        sv = ET.SubElement(mv, "ScalarVariable", attrs)
        tattrs: dict[str, str] = {}
        if v.unit:
            tattrs["unit"] = v.unit
        if v.min is not None:
            tattrs["min"] = _fmt(v.min)
        if v.max is not None:
            tattrs["max"] = _fmt(v.max)
        if v.start is not None:
            tattrs["start"] = _fmt(v.start)
        ET.SubElement(sv, v.type, tattrs)
    ms = ET.SubElement(root, "ModelStructure")
    outs = ET.SubElement(ms, "Outputs")
    init = ET.SubElement(ms, "InitialUnknowns")
    for idx, v in enumerate(vars_, start=1):
        if v.causality == "output":
            ET.SubElement(outs, "Unknown", {"index": str(idx)})
            ET.SubElement(init, "Unknown", {"index": str(idx)})
    ET.indent(root)
    body: bytes = ET.tostring(root, encoding="utf-8")
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + body + b"\n"


def config_header(planner: PathPlanner, guid: str, model_name: str) -> str:
    """``ebplan_fmu_config.h``: GUID, dimension and value references shared with the XML."""
    lines = [
        "/* generated by fmu/build.py: GUID and value references of this FMU */",
        "#ifndef EBPLAN_FMU_CONFIG_H",
        "#define EBPLAN_FMU_CONFIG_H",
        f'#define EBP_FMU_GUID "{guid}"',
        f'#define EBP_FMU_MODEL "{model_name}"',
        f"#define EBP_FMU_DIM {planner.dim}",
        f"#define VR_Q_BASE {Q_BASE}",
        f"#define VR_QD_BASE {QD_BASE}",
        f"#define VR_QDD_BASE {QDD_BASE}",
    ]
    lines.extend(f"#define VR_{v.c_name} {v.vr}" for v in variables(planner, 0.0, units_for(planner)) if v.c_name)
    lines.append("#endif")
    return "\n".join(lines) + "\n"


def _key_value(ctype: str, value: float) -> str:
    return str(int(value)) if ctype == "int32_t" else float(value).hex()


def params_text(planner: PathPlanner, budget0: float) -> str:
    """``resources/params.txt``: every key of layout.py (docs/kernel-abi.md), doubles as exact hex floats."""
    block = planner.kernel_block()
    lines = ["# ebplan planner parameter block (ebp_params, docs/kernel-abi.md); doubles are C99 hex floats"]
    for pk in LAYOUT.param_keys():
        value = block.params[pk.path]
        if isinstance(value, tuple):  # one key per element: ad0 ... ad8
            value = value[pk.index or 0]
        lines.append(f"{pk.key} {_key_value(pk.field.ctype, value)}")
    meta: dict[str, float] = {
        "kernel_version": block.kernel_version,
        "little_endian": 1,
        "v0": block.v,
        "budget": budget0,
    }
    meta.update({f"has_{name}": int(arr is not None) for name, arr in block.tables.items()})
    for mk in LAYOUT.meta_keys():
        if mk.name not in meta:
            raise FmuBuildError(f"params.txt key {mk.name!r} of layout.py has no value in fmu/build.py")
        lines.append(f"{mk.name} {_key_value(mk.ctype, meta[mk.name])}")
    return "\n".join(lines) + "\n"


def _f64(a: npt.NDArray[np.float64]) -> bytes:
    return np.ascontiguousarray(a, dtype="<f8").tobytes()


def resources(planner: PathPlanner, budget0: float) -> dict[str, bytes]:
    """The resource files, by name: params.txt and one ``.f64`` per table of layout.py present."""
    block = planner.kernel_block()
    ints = {k: v for k, v in block.params.items() if isinstance(v, int)}
    res = {"params.txt": params_text(planner, budget0).encode()}
    for f, table in LAYOUT.tables():
        arr = block.tables[f.name]
        if arr is None:
            if not table.optional:
                raise FmuBuildError(f"the planner has no {f.name} table")
            continue
        shape = LAYOUT.table_shape(f.name, ints)
        if arr.shape != shape:
            raise FmuBuildError(f"table {f.name} has shape {arr.shape}, the FMU loads {shape}")
        res[table.resource] = _f64(arr)
    return res


def fmi_headers_dir() -> Path:
    """The directory of the FMI 2.0 headers ``fmi2Functions.h``, ``fmi2FunctionTypes.h`` and
    ``fmi2TypesPlatform.h``: the project's own, shipped as package data beside the FMU's sources."""
    cand = HERE / "c"
    missing = [h for h in ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h") if not (cand / h).is_file()]
    if missing:
        raise FmuBuildError(f"FMI 2.0 headers missing under {cand}: {', '.join(missing)} (a broken install?)")
    return cand


def platform_dir() -> str:
    if sys.platform.startswith("linux") and ctypes.sizeof(ctypes.c_void_p) == 8:
        return "linux64"
    raise FmuBuildError(f"building the binary is supported on linux64 only (this is {sys.platform})")


def compile_binary(sources_dir: Path, files: tuple[str, ...], out: Path) -> None:
    """Compiles ``files`` of ``sources_dir`` into the shared library ``out`` (fmu/c's FMI headers)."""
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise FmuBuildError("no C compiler found (set CC or install gcc)")
    cmd = [
        cc,
        *CFLAGS,
        *EXTRA_CFLAGS,
        f"-I{fmi_headers_dir()}",
        f"-I{sources_dir}",
        *(str(sources_dir / f) for f in files),
        "-o",
        str(out),
        "-lm",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise FmuBuildError(f"compiling the FMU failed ({' '.join(cmd)}):\n{proc.stderr}")


def guid_of(parts: Iterator[bytes]) -> str:
    h = hashlib.sha256()
    for p in parts:
        h.update(hashlib.sha256(p).digest())
    return "{" + str(uuid.UUID(bytes=h.digest()[:16], version=4)) + "}"


def build_fmu(
    planner: PathPlanner,
    out_path: str | os.PathLike[str],
    model_name: str = "EbplanPlanner",
    budget0: float = 0.0,
    description: str = "ebplan energy-budget trajectory planner (RHPC-Newton)",
) -> Path:
    """Writes the planner FMU to ``out_path`` and returns its path.

    Args:
        planner: a constructed planner; its tables, parameter block and current ``v`` (as ``v0``)
            are exported. Build it fresh (not mid-run).
        out_path: the ``.fmu`` file to write.
        model_name: modelName and modelIdentifier (binary name): a C identifier.
        budget0: start value of the ``budget`` input.
    """
    if not model_name.isidentifier() or not model_name.isascii():
        raise FmuBuildError(f"model_name must be an ASCII C identifier, got {model_name!r}")
    if not math.isfinite(budget0):
        raise FmuBuildError(f"budget0 must be finite, got {budget0}")
    plat = platform_dir()
    res = resources(planner, budget0)
    sources = {**kernel_sources(), "ebplan_fmu.c": WRAPPER.read_bytes(), KEYS_HEADER.name: KEYS_HEADER.read_bytes()}
    guid = guid_of(iter([model_name.encode(), *(sources[k] for k in sorted(sources)), *(res[k] for k in sorted(res))]))
    xml = model_description(planner, model_name, guid, budget0, description)
    sources["ebplan_fmu_config.h"] = config_header(planner, guid, model_name).encode()
    out = Path(out_path)
    with tempfile.TemporaryDirectory(prefix="ebplan-fmu-") as tmp:
        src = Path(tmp) / "sources"
        src.mkdir()
        for name, data in sources.items():
            (src / name).write_bytes(data)
        so = Path(tmp) / f"{model_name}.so"
        compile_binary(src, ("kernel.c", "timing.c", "ebplan_fmu.c"), so)
        out.parent.mkdir(parents=True, exist_ok=True)
        part = out.with_name(out.name + f".{os.getpid()}.part")
        with zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as zf:
            zf.writestr("modelDescription.xml", xml)
            for name in sorted(sources):
                zf.write(src / name, f"sources/{name}")
            zf.write(so, f"binaries/{plat}/{model_name}.so")
            for name in sorted(res):
                zf.writestr(f"resources/{name}", res[name])
        part.replace(out)
    return out


# ---- scenarios ----------------------------------------------------------------------------


@dataclass(frozen=True)
class MeterSpec:
    """The "model" budget meter of a scenario: budget -= energy_tick, one drop of the remainder."""

    budget0: float
    drop_at_s: float | None = None
    drop_fraction: float = 0.0


SCENARIOS: dict[str, tuple[str, MeterSpec]] = {
    "rr-planar": (
        "thesis §4.3.1 RR planar circle, fixed-gain mu = 1e-5, per-sample energy, dt = 10 ms",
        MeterSpec(2e5, drop_at_s=0.3, drop_fraction=0.2),
    ),
    "one-joint": ("thesis §3.3 one joint, line path s*q_f, newton (fixed horizon), dt = 1 ms", MeterSpec(1.3e5)),
}


def planner_for(
    name: str,
    v0: float | None = None,
    update: str | None = None,
    mu: float | None = None,
    energy_sum: str | None = None,
    armijo: bool | None = None,
) -> Planner:
    """The planner of a named scenario (thesis objects of ``sim.thesis``), with optional overrides."""
    from sim import thesis

    if name == "rr-planar":
        # exactly sim.thesis.rr_planar_planner's construction (§4.3.1 printed parameters)
        a_z, b_z = thesis_system(3e-4)
        lifted = LiftedSystem(a_z, b_z, 0.01, 60_000)
        upd = update or "fixed-gain"
        params = PlannerParams(
            mu=mu if mu is not None else (1e-5 if upd == "fixed-gain" else 1.0),
            update=upd,  # type: ignore[arg-type]
            energy_sum=energy_sum or "per-sample",  # type: ignore[arg-type]
            armijo=bool(armijo) if armijo is not None else False,
        )
        return Planner(thesis.rr_planar_path(), lifted, params, v0=200.0 if v0 is None else v0)
    if name == "one-joint":
        if update not in (None, "newton") or energy_sum not in (None, "per-sample"):
            raise FmuBuildError("one-joint is the thesis's newton / per-sample setting")
        p = thesis.one_joint_planner(mu=1.0 if mu is None else mu, armijo=bool(armijo))
        if v0 is not None:
            p.reset(v0)
        return p
    raise FmuBuildError(f"unknown scenario {name!r}; known: {', '.join(sorted(SCENARIOS))}")


def meter_for(name: str) -> MeterSpec:
    if name not in SCENARIOS:
        raise FmuBuildError(f"unknown scenario {name!r}; known: {', '.join(sorted(SCENARIOS))}")
    return SCENARIOS[name][1]


def from_scenario_file(
    scenario: str, variant: str | None = None, overrides: tuple[str, ...] = ()
) -> tuple[PathPlanner, MeterSpec, str]:
    """Planner, model budget meter and description of a TOML scenario (``sim/scenarios``: a
    built-in name or a ``.toml`` file), as ``ebplan sim`` configures it."""
    from controller.config import ConfigError
    from sim.scenarios.config import load_scenario

    try:
        cfg = load_scenario(scenario, overrides, variant=variant)
    except (ConfigError, OSError) as exc:
        raise FmuBuildError(str(exc)) from exc
    if cfg.planner.timing == "optimal":
        from sim.scenarios.runner import scenario_planner

        planner: PathPlanner = scenario_planner(cfg, cfg.budget.initial)
    else:
        from controller.config.planner import build_planner

        planner = build_planner(cfg.planner, cfg.path.build(), cfg.lifted.build(), grid_n=cfg.path.grid_n)
    dist = list(cfg.budget.disturbances)
    if len(dist) > 1:
        raise FmuBuildError(f"{scenario}: the co-simulation meter supports one budget drop, got {len(dist)}")
    drop = dist[0] if dist else None
    if drop is not None and drop.at_s is None:
        raise FmuBuildError(f"{scenario}: the co-simulation meter supports a budget drop at s, not at t")
    at_s = None if drop is None or drop.at_s is None else float(drop.at_s)  # at_t was refused above
    meter = MeterSpec(
        float(cfg.budget.initial), drop_at_s=at_s, drop_fraction=0.0 if drop is None else float(drop.drop_fraction)
    )
    return planner, meter, str(cfg.description)
