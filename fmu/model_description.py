"""modelDescription.xml of a Co-Simulation FMU of scalar variables (``fmu/variables.py``), and
the planner FMU's default experiment: the whole path."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

from controller.planner import Timing

from .variables import Var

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


def default_experiment(planner: Timing, budget0: float, max_ticks: int = 2_000_000) -> DefaultExperiment:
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
