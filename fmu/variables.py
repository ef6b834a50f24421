"""The FMUs' variables, declared once: one table per FMU, from which ``fmu/build.py`` and
``fmu/plant.py`` write both ``modelDescription.xml`` and the binary's ``fmu_variables.h`` (the
value references, the type/causality/variability/range table the FMI plumbing of
``fmu/c/fmi2_common.c`` checks every setter against).

The planner FMU's parameters and outputs are fields of the kernel ABI: their C type, meaning,
enumeration and start value come from ``controller/planner/layout.py`` and the planner's
``kernel_block()``; the table below adds only what FMI needs beyond the layout (the value
reference, causality, variability, a name, a bound). The variables of the FMU instance itself
(``v0``, ``budget``, ``v_override``, ``v_reset``, ``energy_step``) are declared here in full.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from controller.planner import Timing
from controller.planner.layout import LAYOUT, Field

#: the planner FMU's vectors: ``q_d[i] = VR_Q_D_BASE + i`` and so on (n <= 16)
PLANNER_VECTORS = {"q_d": 100, "qd_d": 200, "qdd_d": 300}


@dataclass(frozen=True)
class Var:
    """One scalar variable of the model description (and of fmu_variables.h)."""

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


def units_for(planner: Timing) -> Units:
    """Joint space: rad. Task space: left undeclared (task entries mix lengths and angles, and the
    scenario's length unit is the user's), the descriptions say so."""
    block = planner.kernel_block()
    if block.space == "task":
        return Units(q=None, qd=None, qdd=None, energy=block.energy_unit)
    return Units(q="rad", qd="rad/s", qdd="rad/s2", energy=block.energy_unit)


# ---- the planner FMU -----------------------------------------------------------------------


@dataclass(frozen=True)
class LayoutVar:
    """A variable that is a field of the kernel ABI: ``field`` a key of ``ebp_params`` (a
    parameter; its start value is the planner's), or ``<struct>.<field>`` of ``ebp_output``,
    ``ebp_prediction`` (``pred.``) or ``ebp_state`` (``state.``) for an output."""

    name: str
    vr: int
    field: str
    causality: str = "parameter"
    variability: str = "tunable"
    type: str | None = None  # None: from the C type (int32_t: Integer, double: Real)
    min: float | None = None
    max: float | None = None
    unit: str | None = None  # "energy": the planner's energy unit
    note: str = ""  # what the FMU adds to the field's meaning


#: The planner FMU's variables that are kernel fields (value references as in every earlier
#: build: a master that stored them keeps working).
PLANNER_LAYOUT_VARS = (
    LayoutVar("mu", 1, "mu", min=0.0),
    LayoutVar("update_rule", 10, "update_rule"),
    LayoutVar("energy_sum", 11, "energy_sum"),
    LayoutVar("armijo", 16, "armijo", type="Boolean"),
    LayoutVar("armijo_delta", 5, "armijo_delta", min=0.0),
    LayoutVar("armijo_sigma", 6, "armijo_sigma", min=0.0, max=1.0),
    LayoutVar("armijo_max_backtracks", 14, "armijo_max_backtracks", min=0),
    LayoutVar("derivative", 13, "derivative"),
    LayoutVar("v_min", 2, "v_min"),
    LayoutVar("v_max", 3, "v_max"),
    LayoutVar("predict_every", 12, "predict_every", min=1),
    LayoutVar("stride_nodes", 15, "stride_nodes", min=0),
    LayoutVar(
        "dt",
        20,
        "dt",
        causality="local",
        variability="constant",
        unit="s",
        note="every doStep is a whole number n >= 1 of ticks of dt (n ticks on the same inputs; the lifted "
        "system is discretized at dt)",
    ),
    LayoutVar("dim", 21, "dim", causality="local", variability="constant"),
)


def _output(name: str, vr: int, field: str, unit: str | None = None, note: str = "", **kw: str) -> LayoutVar:
    """An output: the field of the tick just stepped."""
    return LayoutVar(name, vr, field, "output", "discrete", type=kw.get("type"), unit=unit, note=note)


PLANNER_OUTPUTS = (
    _output("s", 40, "out.s"),
    _output("sd", 41, "out.sd", unit="1/s"),
    _output("sdd", 42, "out.sdd", unit="1/s2"),
    _output("v", 43, "out.v"),
    _output("error", 44, "pred.e", unit="energy", note="of the last prediction, held between predictions"),
    _output("predicted_energy", 45, "pred.J", unit="energy", note="at the last prediction"),
    _output("dJ_dv", 46, "pred.dJ", note="of the last prediction (newton only)"),
    _output("energy_tick", 47, "out.energy_tick", unit="energy", note="the model budget meter subtracts it"),
    _output("status", 50, "out.status", note="< 0: an error with a safe setpoint"),
    _output("flags", 51, "out.flags"),
    _output("horizon", 52, "pred.m"),
    _output("tick", 53, "state.tick", type="Integer"),
    _output("finished", 54, "state.finished", note="holding the end of the path", type="Boolean"),
)

_STRUCTS = {"out": "ebp_output", "pred": "ebp_prediction", "state": "ebp_state"}


def _layout_field(path: str) -> Field:
    if "." not in path:
        return LAYOUT.params.field(path)
    struct, name = path.split(".", 1)
    return LAYOUT.struct(_STRUCTS[struct]).field(name)


def _meaning(f: Field) -> str:
    """The field's meaning; an enumeration's or a code's values spelled out (``0 per-sample, 1 integral``)."""
    group = f.enum or {"status": "status", "flags": "flags"}.get(f.name)
    if group is None:
        return f.doc
    g = LAYOUT.group(group)
    if g.kind == "enum":  # each value with what it does
        values = ", ".join(f"{m.value} {m.label or m.name.lower()} ({m.doc})" for m in g.members)
        return f"{g.doc.split(' (')[0]}: {values}"
    return f"{g.doc.split(' (')[0]}: {g.describe()}"


def _from_layout(lv: LayoutVar, start: float | int | bool | None, units: Units) -> Var:
    f = _layout_field(lv.field)
    typ = lv.type or ("Real" if f.ctype == "double" else "Integer")
    lo, hi = lv.min, lv.max
    if f.enum is not None and lv.causality == "parameter":  # the enumeration's values bound it
        values = [m.value for m in LAYOUT.group(f.enum).members]
        lo, hi = min(values), max(values)
    if typ == "Boolean":
        start = None if start is None else bool(start)
    elif typ == "Integer" and start is not None:
        start = int(start)
    return Var(
        lv.name,
        lv.vr,
        typ,
        lv.causality,
        "discrete" if lv.causality == "output" else lv.variability,
        f"{_meaning(f)}; {lv.note}" if lv.note else _meaning(f),
        start=start,
        initial="calculated" if lv.causality == "output" else "exact",
        unit=units.energy if lv.unit == "energy" else lv.unit,
        min=lo if typ != "Boolean" else None,
        max=hi if typ != "Boolean" else None,
        c_name=lv.name.upper(),
    )


def planner_variables(planner: Timing, budget0: float) -> list[Var]:
    """The planner FMU's variables, in model-description order: the kernel's parameters (start:
    the planner's values), the instance's own parameters and inputs, the outputs (the setpoint of
    the tick just stepped, as ``planner.step()`` writes ``planner.out``), the setpoint vectors."""
    block = planner.kernel_block()
    units = units_for(planner)

    def start_of(lv: LayoutVar) -> float | int:
        value = block.params[lv.field]
        if isinstance(value, tuple):  # pragma: no cover - the table names scalar keys only
            raise TypeError(f"ebp_params.{lv.field} is an array: not an FMU variable")
        return value

    params = [lv for lv in PLANNER_LAYOUT_VARS if lv.causality == "parameter"]
    out = [_from_layout(lv, start_of(lv), units) for lv in params]
    out.append(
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
        )
    )
    out += [_from_layout(lv, start_of(lv), units) for lv in PLANNER_LAYOUT_VARS if lv not in params]
    out += [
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
    ]
    for lv in PLANNER_OUTPUTS:
        out.append(_from_layout(lv, None, units))
        if lv.name == "energy_tick":
            out.append(
                Var(
                    "energy_step",
                    48,
                    "Real",
                    "output",
                    "discrete",
                    "energy the ticks of the last doStep count for in the planner's model (= energy_tick when "
                    "the step is one tick; a model budget meter stepping n*dt subtracts this)",
                    initial="calculated",
                    unit=units.energy,
                    c_name="ENERGY_STEP",
                )
            )
    space = " (task space, the path's units)" if units.q is None else ""
    q = _layout_field("out.q").doc
    vectors = (
        ("q_d", f"setpoint position {q.replace('f(s)', 'f_{k}(s)')}{space}", units.q),
        ("qd_d", "setpoint velocity f'_{k}(s) sd", units.qd),
        ("qdd_d", "setpoint acceleration f''_{k}(s) sd^2 + f'_{k}(s) sdd", units.qdd),
    )
    n = planner.dim
    for name, desc, unit in vectors:
        out += vector(name, PLANNER_VECTORS[name], n, "output", "discrete", desc, unit)
    return out


def vector(
    name: str,
    base: int,
    n: int,
    causality: str,
    variability: str,
    description: str,
    unit: str | None,
    starts: Sequence[float] | None = None,
) -> list[Var]:
    """``name[1] .. name[n]`` at value references ``base .. base + n - 1`` (``{k}`` in the
    description: the joint's number)."""
    initial = {"parameter": "exact", "output": "calculated"}.get(causality)
    return [
        Var(
            f"{name}[{i + 1}]",
            base + i,
            "Real",
            causality,
            variability,
            description.format(k=i + 1),
            start=None if starts is None else float(starts[i]),
            initial=initial,
            unit=unit,
        )
        for i in range(n)
    ]


# ---- fmu_variables.h ---------------------------------------------------------------------------

_KINDS = {
    "type": {"Real": "FMU_REAL", "Integer": "FMU_INTEGER", "Boolean": "FMU_BOOLEAN"},
    "causality": {
        "parameter": "FMU_PARAMETER",
        "calculatedParameter": "FMU_CALCULATED_PARAMETER",
        "input": "FMU_INPUT",
        "output": "FMU_OUTPUT",
        "local": "FMU_LOCAL",
    },
    "variability": {
        "constant": "FMU_CONSTANT",
        "fixed": "FMU_FIXED",
        "tunable": "FMU_TUNABLE",
        "discrete": "FMU_DISCRETE",
        "continuous": "FMU_CONTINUOUS",
    },
}


def _c_double(x: float | int | None) -> str:
    if x is None:
        return "0, 0.0"
    value = float(x)
    if not math.isfinite(value):
        raise ValueError(f"a variable bound must be finite, got {x}")
    return f"1, {value!r}"


def variables_header(
    vars_: Sequence[Var], guid: str, model_name: str, vectors: dict[str, int], defines: dict[str, str]
) -> str:
    """``fmu_variables.h`` of one FMU: its GUID and model identifier, ``VR_<NAME>`` of every
    named variable and ``VR_<NAME>_BASE`` of every vector, the model's own ``defines``, and
    ``FMU_VARIABLES(X)``: the table fmi2_common.c checks setters against."""
    lines = [
        f"/* generated by fmu/variables.py for {model_name}: the variables of modelDescription.xml */",
        "#ifndef EBPLAN_FMU_VARIABLES_H",
        "#define EBPLAN_FMU_VARIABLES_H",
        f'#define FMU_GUID "{guid}"',
        f'#define FMU_MODEL_IDENTIFIER "{model_name}"',
        *(f"#define {name} {value}" for name, value in defines.items()),
        *(f"#define VR_{v.c_name} {v.vr}" for v in vars_ if v.c_name),
        *(f"#define VR_{name.upper()}_BASE {base}" for name, base in vectors.items()),
        "/* X(vr, type, causality, variability, name, has_min, min, has_max, max) */",
        "#define FMU_VARIABLES(X) \\",
    ]
    for v in vars_:
        kinds = (_KINDS["type"][v.type], _KINDS["causality"][v.causality], _KINDS["variability"][v.variability])
        lines.append(f'    X({v.vr}, {", ".join(kinds)}, "{v.name}", {_c_double(v.min)}, {_c_double(v.max)}) \\')
    lines += ["", "#endif"]
    return "\n".join(lines) + "\n"
