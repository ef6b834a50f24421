"""The planner kernel's ABI, declared once: structs, status codes, flags, enumerations, flags of
the compiler.

Everything else is generated from or checked against this table:

- ``kernel_abi.h`` (the structs and ``EBP_*`` defines, included by ``kernel.h``) and
  ``fmu/c/ebp_params_keys.h`` (the FMU's ``params.txt`` keys and resource tables) and
  ``docs/kernel-abi.md``: written by ``python -m controller.planner.abigen --write``; a test
  fails when a committed file differs from what this table generates;
- the ctypes structures of ``_binding.py``: built from this table at import;
- the compiled library: ``_binding`` compares its version, every struct size, every field's name,
  offset and size, and every constant with this table when it loads it.

To add a field: add one :class:`Field` to its struct below (``role`` says what the FMU does with
it), run the generator, write the C code that uses it (and, for a new layout, bump
``KERNEL_VERSION``). A new struct is one more :class:`Struct` in ``STRUCTS`` (declared before the
structs that hold it); held by ``ebp_params`` as a ``key`` field, its own key fields become
params.txt keys ``<field>.<name>`` (a group of settings, e.g. per-joint limit arrays).

This module imports nothing but the standard library: ``setup.py`` loads it by path (from an
isolated build environment, before numpy exists) for ``KERNEL_CFLAGS``.
"""

from __future__ import annotations

import dataclasses
import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

#: Version of the parameter block and of the other structs; the FMU's params.txt carries it.
KERNEL_VERSION = 4

#: The kernel's compiler flags, the one place they live: setup.py, the on-demand build of
#: ``_binding`` and the FMU builder compile ``kernel.c`` with exactly these (the numbers depend
#: on them: no fast-math, so that Python and the FMU agree bit for bit).
KERNEL_CFLAGS: tuple[str, ...] = ("-O3", "-std=c99", "-fno-fast-math")
#: Added to ``KERNEL_CFLAGS`` when linking a shared library with the compiler directly.
SHARED_LIBRARY_FLAGS: tuple[str, ...] = ("-fPIC", "-shared")

#: The kernel's source files (in ``controller/planner``): what a build compiles and what its
#: digest covers (with ``KERNEL_CFLAGS``).
KERNEL_SOURCES: tuple[str, ...] = ("kernel.c", "timing.c", "kernel.h", "timing.h", "kernel_abi.h")


def source_digest(directory: Path) -> str:
    """SHA-256 (short) of the kernel sources in ``directory`` and of ``KERNEL_CFLAGS``: names a
    build. setup.py writes it beside the library it builds (``<library>.src-digest``), because an
    installer does not keep file times; the binding accepts a library whose digest matches."""
    h = hashlib.sha256()
    for name in KERNEL_SOURCES:
        h.update((directory / name).read_bytes())
    h.update(" ".join(KERNEL_CFLAGS).encode())
    return h.hexdigest()[:16]


#: The scalar C types a field may have (or the name of a struct declared before it).
ScalarType = Literal["int32_t", "int64_t", "double", "const double *", "double *", "const void *"]
#: ``double *`` and ``const void *`` are for the run-time structs only (workspace views, the
#: parameter block a planner was set up with); a parameter-block pointer is a ``Table``.
SCALAR_TYPES: dict[str, int] = {
    "int32_t": 4,
    "int64_t": 8,
    "double": 8,
    "const double *": 8,
    "double *": 8,
    "const void *": 8,
}


class LayoutError(ValueError):
    """The layout table is inconsistent (a duplicate name, an unknown type or reference...)."""


# ---- building blocks ------------------------------------------------------------------------


@dataclass(frozen=True)
class Dim:
    """A shape term read from an ``int32_t`` field of ``ebp_params``, plus a constant."""

    field: str
    plus: int = 0


#: A shape term: a number, the name of a :class:`Constant`, or a :class:`Dim`.
ShapeTerm = int | str | Dim


@dataclass(frozen=True)
class Table:
    """Role of a ``const double *`` field of ``ebp_params``: a table the FMU loads from
    ``resources/<resource>`` (raw little-endian float64, C order, of ``shape``).

    ``optional``: may be NULL; params.txt then says ``has_<field> 0`` and the FMU leaves it NULL.
    """

    resource: str
    shape: tuple[ShapeTerm, ...]
    optional: bool = False


#: Role of a field: ``"key"`` a scalar (or array of scalars) the FMU reads from params.txt,
#: ``"padding"`` explicit alignment (always 0), ``"internal"`` set by the code only, ``"plain"``
#: (structs the FMU does not load), or a :class:`Table`.
Role = Literal["key", "padding", "internal", "plain"] | Table


@dataclass(frozen=True)
class Field:
    """One member of a struct, in declaration order.

    Attributes:
        name: the C member name (and the ctypes field, the params.txt key, the docs row).
        ctype: one of ``SCALAR_TYPES`` or the name of a struct declared earlier.
        doc: one line: meaning and unit.
        length: array length (a number or a :class:`Constant` name); None for a scalar.
        role: see :data:`Role`.
        enum: the :class:`Group` (kind ``"enum"``) its values come from.
    """

    name: str
    ctype: str
    doc: str
    length: int | str | None = None
    role: Role = "plain"
    enum: str | None = None


@dataclass(frozen=True)
class Struct:
    """A C struct of the kernel ABI (``typedef struct {...} name;``)."""

    name: str
    doc: str
    fields: tuple[Field, ...]

    def field(self, name: str) -> Field:
        for f in self.fields:
            if f.name == name:
                return f
        raise KeyError(f"{self.name} has no field {name!r}")


@dataclass(frozen=True)
class Constant:
    """A ``#define NAME value`` of the ABI."""

    name: str
    value: int
    doc: str


@dataclass(frozen=True)
class Member:
    """One value of a :class:`Group`: C name ``prefix + name``; ``label`` is its spelling in the
    configuration (enumerations only)."""

    name: str
    value: int
    doc: str
    label: str | None = None


@dataclass(frozen=True)
class Group:
    """Status codes, flag bits or an enumeration of a parameter field (``kind``)."""

    name: str
    prefix: str
    kind: Literal["codes", "flags", "enum"]
    doc: str
    members: tuple[Member, ...]

    def c_name(self, m: Member) -> str:
        return self.prefix + m.name

    def labels(self) -> dict[str, int]:
        """Configuration spelling → value (enumerations)."""
        return {m.label or m.name.lower(): m.value for m in self.members}

    def describe(self) -> str:
        """``0 per-sample, 1 integral`` (for variable descriptions)."""
        return ", ".join(f"{m.value} {(m.label or m.name.lower()).replace('_', ' ')}" for m in self.members)


@dataclass(frozen=True)
class FmuKey:
    """A params.txt key that sets the FMU instance, not a field of the parameter block."""

    name: str
    ctype: Literal["int32_t", "double"]
    doc: str


@dataclass(frozen=True)
class ParamKey:
    """One params.txt key: ``key`` (``mu``, ``ad3``, ``topt.v_max``), the dotted ``path`` of its
    field below the parameter block (``mu``, ``ad``, ``topt.v_max``), its C member expression
    (``mu``, ``ad[3]``, ``topt.v_max``), the field and the array ``index`` (None for a scalar)."""

    key: str
    path: str
    member: str
    field: Field
    index: int | None


@dataclass(frozen=True)
class Layout:
    """The whole ABI: what the generators and the checks read (tests perturb copies of it)."""

    version: int
    constants: tuple[Constant, ...]
    groups: tuple[Group, ...]
    structs: tuple[Struct, ...]
    fmu_keys: tuple[FmuKey, ...]
    params_struct: str = "ebp_params"
    _index: dict[str, Struct] = dataclasses.field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        self._index.update({s.name: s for s in self.structs})
        _validate(self)

    def struct(self, name: str) -> Struct:
        try:
            return self._index[name]
        except KeyError:
            raise KeyError(f"the layout has no struct {name!r}") from None

    def group(self, name: str) -> Group:
        for g in self.groups:
            if g.name == name:
                return g
        raise KeyError(f"the layout has no group {name!r}")

    @property
    def params(self) -> Struct:
        return self.struct(self.params_struct)

    def all_constants(self) -> list[tuple[str, int]]:
        """Every ``#define`` of the header with its value, in header order."""
        out = [("EBP_KERNEL_VERSION", self.version)]
        out += [(c.name, c.value) for c in self.constants]
        for g in self.groups:
            out += [(g.c_name(m), m.value) for m in g.members]
        return out

    def constant(self, name: str) -> int:
        for c_name, value in self.all_constants():
            if c_name == name:
                return value
        raise KeyError(f"the layout has no constant {name!r}")

    def length(self, f: Field) -> int:
        """Array length of ``f`` (1 for a scalar)."""
        if f.length is None:
            return 1
        return f.length if isinstance(f.length, int) else self.constant(f.length)

    def sizeof(self, ctype: str) -> int:
        """Size of a C type of the layout (natural alignment, as on every supported target)."""
        return SCALAR_TYPES[ctype] if ctype in SCALAR_TYPES else self.struct_size(self.struct(ctype))

    def alignof(self, ctype: str) -> int:
        if ctype in SCALAR_TYPES:
            return SCALAR_TYPES[ctype]
        return max(self.alignof(f.ctype) for f in self.struct(ctype).fields)

    def offsets(self, s: Struct) -> list[int]:
        """Byte offset of each field of ``s`` (C rules; checked against ctypes and the library)."""
        out, pos = [], 0
        for f in s.fields:
            a = self.alignof(f.ctype)
            pos = -(-pos // a) * a
            out.append(pos)
            pos += self.sizeof(f.ctype) * self.length(f)
        return out

    def struct_size(self, s: Struct) -> int:
        last = s.fields[-1]
        end = self.offsets(s)[-1] + self.sizeof(last.ctype) * self.length(last)
        a = self.alignof(s.name)
        return -(-end // a) * a

    def param_keys(self) -> list[ParamKey]:
        """The params.txt keys of the block, in field order.

        Array fields give one key per element, ``<name><k>`` (``ad0`` … ``ad8``); a ``key`` field
        of struct type gives the keys of that struct, ``<name>.<field>`` (``topt.v_max``)."""
        out: list[ParamKey] = []
        self._keys_of(self.params, "", out)
        return out

    def _keys_of(self, s: Struct, prefix: str, out: list[ParamKey]) -> None:
        for f in s.fields:
            if f.role != "key":
                continue
            path = prefix + f.name
            if f.ctype not in SCALAR_TYPES:
                self._keys_of(self.struct(f.ctype), path + ".", out)
            elif f.length is None:
                out.append(ParamKey(path, path, path, f, None))
            else:
                out.extend(ParamKey(f"{path}{k}", path, f"{path}[{k}]", f, k) for k in range(self.length(f)))

    def key_fields(self) -> list[tuple[str, Field]]:
        """(dotted path, field) of every scalar or array key of the block, nested structs flattened."""
        out: dict[str, Field] = {}
        for k in self.param_keys():
            out.setdefault(k.path, k.field)
        return list(out.items())

    def tables(self) -> list[tuple[Field, Table]]:
        """The table fields of the parameter block with their role, in field order."""
        return [(f, f.role) for f in self.params.fields if isinstance(f.role, Table)]

    def table_shape(self, name: str, values: dict[str, int]) -> tuple[int, ...]:
        """Shape of table ``name`` for the integer field ``values`` of a parameter block."""
        role = self.params.field(name).role
        if not isinstance(role, Table):
            raise KeyError(f"{self.params_struct}.{name} is not a table")
        return tuple(self._term(t, values) for t in role.shape)

    def _term(self, t: ShapeTerm, values: dict[str, int]) -> int:
        if isinstance(t, Dim):
            return int(values[t.field]) + t.plus
        return t if isinstance(t, int) else self.constant(t)

    def meta_keys(self) -> list[FmuKey]:
        """The instance keys of params.txt: ``fmu_keys`` then ``has_<table>`` per optional table."""
        return [
            *self.fmu_keys,
            *(
                FmuKey(f"has_{f.name}", "int32_t", f"1: resources/{t.resource} is present")
                for f, t in self.tables()
                if t.optional
            ),
        ]


def _validate(lay: Layout) -> None:
    seen_structs: set[str] = set()
    nested = _key_structs(lay)
    names = {c.name for c in lay.constants}
    group_names = {g.name for g in lay.groups}
    for g in lay.groups:
        for m in g.members:
            if g.kind == "flags" and (m.value <= 0 or m.value & (m.value - 1)):
                raise LayoutError(f"flag {g.c_name(m)} = {m.value:#x} is not a single bit")
        values = [m.value for m in g.members]
        if len(set(values)) != len(values):
            raise LayoutError(f"group {g.name}: duplicate values {values}")
    all_names = [n for n, _ in lay.all_constants()]
    dup = {n for n in all_names if all_names.count(n) > 1}
    if dup:
        raise LayoutError(f"duplicate constants: {sorted(dup)}")
    for s in lay.structs:
        fnames = [f.name for f in s.fields]
        if len(set(fnames)) != len(fnames):
            raise LayoutError(f"{s.name}: duplicate field names")
        if not s.fields:
            raise LayoutError(f"{s.name}: no fields")
        for f in s.fields:
            where = f"{s.name}.{f.name}"
            if not f.name.isidentifier():
                raise LayoutError(f"{where}: not a C identifier")
            if f.ctype not in SCALAR_TYPES and f.ctype not in seen_structs:
                raise LayoutError(f"{where}: type {f.ctype!r} is neither a scalar type nor a struct declared before")
            if isinstance(f.length, str) and f.length not in names:
                raise LayoutError(f"{where}: length {f.length!r} is not a constant")
            if f.enum is not None and f.enum not in group_names:
                raise LayoutError(f"{where}: enum {f.enum!r} is not a group")
            if f.role == "padding" and not f.name.startswith("_"):
                raise LayoutError(f"{where}: padding fields start with '_'")
            if s.name == lay.params_struct or s.name in nested:
                _validate_param(lay, s, f, where, top=s.name == lay.params_struct)
            elif f.role != "plain":
                raise LayoutError(f"{where}: roles are for {lay.params_struct} (and the structs it holds as keys)")
        seen_structs.add(s.name)
    if lay.params_struct not in seen_structs:
        raise LayoutError(f"no struct {lay.params_struct}")
    keys = [k.key for k in lay.param_keys()] + [k.name for k in lay.meta_keys()]
    dup = {k for k in keys if keys.count(k) > 1}
    if dup:
        raise LayoutError(f"duplicate params.txt keys: {sorted(dup)}")


def _key_structs(lay: Layout) -> set[str]:
    """The structs held (directly or not) as ``key`` fields of the parameter block."""
    out: set[str] = set()
    todo = [lay.params_struct]
    while todo:
        s = lay._index.get(todo.pop())
        for f in () if s is None else s.fields:
            if f.role == "key" and f.ctype not in SCALAR_TYPES and f.ctype not in out:
                out.add(f.ctype)
                todo.append(f.ctype)
    return out


def _validate_param(lay: Layout, s: Struct, f: Field, where: str, top: bool) -> None:
    if f.role == "plain":
        raise LayoutError(f"{where}: a parameter field needs a role (key, table, padding or internal)")
    if isinstance(f.role, Table) and not top:
        raise LayoutError(f"{where}: tables belong to {lay.params_struct} itself")
    if isinstance(f.role, Table):
        if f.ctype != "const double *" or f.length is not None:
            raise LayoutError(f"{where}: a table is a scalar 'const double *'")
        for t in f.role.shape:
            if isinstance(t, Dim):
                d = next((g for g in s.fields if g.name == t.field), None)
                if d is None or d.ctype != "int32_t" or d.role != "key" or d.length is not None:
                    raise LayoutError(f"{where}: shape term {t.field!r} is not an int32_t key of {s.name}")
            elif isinstance(t, str):
                lay.constant(t)
        return
    if f.role == "key" and f.ctype in SCALAR_TYPES and f.ctype not in ("int32_t", "double"):
        raise LayoutError(f"{where}: params.txt keys are int32_t or double (or a struct of them)")
    if f.role == "key" and f.ctype not in SCALAR_TYPES and f.length is not None:
        raise LayoutError(f"{where}: a struct of keys cannot be an array")
    if f.ctype.endswith("*"):
        raise LayoutError(f"{where}: a pointer must be a Table")


# ---- the ABI --------------------------------------------------------------------------------


def _key(name: str, ctype: str, doc: str, length: int | str | None = None, enum: str | None = None) -> Field:
    return Field(name, ctype, doc, length=length, role="key", enum=enum)


CONSTANTS = (
    Constant("EBP_MAX_DIM", 16, "largest path dimension n (the setpoint arrays of ebp_output hold this many)"),
    Constant("EBP_PATH_COLUMNS", 4, "columns of the path table per node: f, f', f'', f'''"),
    Constant("EBP_DYN_ROWS", 8, "rows of the dynamic table per node: m, m', c, c', g, g', b, b'"),
    Constant("EBT_PLAN_COLD", 1, "ebt_plan option: ignore the previous plan (a cold start)"),
)

GROUPS = (
    Group(
        "status",
        "EBP_",
        "codes",
        "status codes (>= 0: a valid setpoint was produced; < 0: error, safe setpoint)",
        (
            Member("OK", 0, "setpoint produced, no prediction this tick"),
            Member("PREDICTED", 1, "setpoint produced and v updated by a prediction"),
            Member("FINISHED", 2, "s reached 1: holding the end of the path at rest"),
            Member("ERR_INVALID_BUDGET", -1, "remaining budget NaN, inf or negative"),
            Member("ERR_INVALID_STATE", -2, "z or v non-finite (e.g. a bad reset)"),
            Member("ERR_NUMERIC", -3, "a computed setpoint was not finite"),
            Member("STOPPED", 3, "optimal timing, short budget, policy stop: at rest short of s = 1"),
            Member("ERR_INVALID_PARAMS", -4, "parameter block inconsistent (caught at init)"),
            Member(
                "ERR_SHORT_BUDGET",
                -5,
                "optimal timing, policy refuse: the budget is below the least energy the path needs (no plan)",
            ),
        ),
    ),
    Group(
        "flags",
        "EBP_FLAG_",
        "flags",
        "flag bits reported beside the status",
        (
            Member("HORIZON_TRUNCATED", 0x01, "s did not reach 1 within horizon_max samples"),
            Member("ARMIJO_REJECTED", 0x02, "no step passed the Armijo test: v kept"),
            Member("V_AT_MIN", 0x04, "v clamped at v_min"),
            Member("V_AT_MAX", 0x08, "v clamped at v_max"),
            Member("BAD_DERIVATIVE", 0x10, "dJ/dv not positive/finite: v kept (newton)"),
            Member("FROZEN", 0x20, "horizon shorter than freeze_ticks: v kept"),
            Member("SECANT", 0x40, "newton used the secant: the pointwise dJ/dv was unusable"),
        ),
    ),
    Group(
        "energy_sum",
        "EBP_SUM_",
        "enum",
        "how the predicted energy is summed (ebp_params.energy_sum)",
        (
            Member("PER_SAMPLE", 0, "J = sum_j E_j (eq. 4.2 as printed; reproduces the thesis)", "per-sample"),
            Member("INTEGRAL", 1, "J = sum_j sd_j E_j dt (work of the linearized system, eq. 3.21)", "integral"),
        ),
    ),
    Group(
        "update_rule",
        "EBP_UPDATE_",
        "enum",
        "update of v (ebp_params.update_rule)",
        (
            Member("FIXED_GAIN", 0, "v <- v - mu e (eq. 4.5, 3.29)", "fixed-gain"),
            Member("NEWTON", 1, "v <- v - mu e / (dJ/dv) (eq. 3.3, 3.25)", "newton"),
        ),
    ),
    Group(
        "derivative",
        "EBP_DERIV_",
        "enum",
        "newton's dJ/dv (ebp_params.derivative)",
        (
            Member("TOTAL", 0, "dJ/dv including the motion of the horizon end", "total"),
            Member("FIXED_HORIZON", 1, "dJ/dv with the horizon length m held (thesis ex. 1-3)", "fixed-horizon"),
        ),
    ),
    Group(
        "energy_model",
        "EBP_ENERGY_",
        "enum",
        "energy of one sample (ebp_params.energy_model)",
        (
            Member("LINEARIZED", 0, "E = |f'|^T |f'' sd^2 + f' sdd| (unit-mass model, eq. 3.19)", "linearized"),
            Member("DYNAMIC", 1, "E = sum_i cost(f'_i sd tau_i) dt, tau = m sdd + c sd^2 + b sd + g", "dynamic"),
        ),
    ),
    Group(
        "timing",
        "EBP_TIMING_",
        "enum",
        "how the path is timed (ebp_params.timing)",
        (
            Member("THESIS", 0, "the thesis's lifted system driven by one v, RHPC-Newton (ebp_step)", "thesis"),
            Member(
                "OPTIMAL",
                1,
                "least time to rest under the budget and the joint limits, re-planned (ebt_step)",
                "optimal",
            ),
        ),
    ),
    Group(
        "short_budget",
        "EBT_POLICY_",
        "enum",
        "optimal timing: what a budget below the least energy does (ebp_optimal.short_budget)",
        (
            Member("REFUSE", 0, "no plan before moving (ebt_reset fails); mid-path: as stop", "refuse"),
            Member("STOP", 1, "plan a stop at rest where the budget runs out", "stop"),
            Member("FINISH", 2, "finish at the slowest admissible pace and report the overspend", "finish"),
        ),
    ),
    Group(
        "follower",
        "EBT_FOLLOW_",
        "enum",
        "optimal timing: how the tick follows a plan (ebp_optimal.follower)",
        (
            Member("SMOOTH", 0, "C1 b(s): sdd piecewise linear in s, continuous across plan switches", "smooth"),
            Member("EXACT", 1, "the plan's own piecewise-constant sdd (steps at the nodes)", "exact"),
            Member(
                "SWITCH_STEP", 2, "C1 inside a plan, sdd steps to the new plan's first value at a switch", "switch-step"
            ),
        ),
    ),
    Group(
        "plan_status",
        "EBT_",
        "codes",
        "optimal timing: status of a re-plan (ebt_result.status; >= 0: a plan)",
        (
            Member("OK", 0, "budget binding: energy = budget within tol_energy"),
            Member("OK_LIMITED", 1, "budget slack: the limits bind, the fastest admissible plan uses less"),
            Member("SHORT_FINISH", 2, "budget below the least energy, policy finish: the slowest admissible pace"),
            Member("SHORT_STOP", 3, "budget below the least energy, policy stop: at rest at s_end < 1"),
            Member("NOT_CONVERGED", 4, "iteration limit: the last iterate (strictly within the limits)"),
            Member("IN_PROGRESS", 5, "anytime re-plan unfinished after this tick's iterations: resumes next tick"),
            Member("ERR_SHORT", -1, "policy refuse: budget below the least energy (energy_least reported)"),
            Member("ERR_ARG", -2, "NaN or out-of-range argument, or s in the last 1.5 segments"),
            Member("ERR_STATE", -3, "the state cannot be brought to rest within the limits"),
            Member("ERR_NUMERIC", -4, "non-finite value in the iteration"),
            Member("ERR_PARAMS", -5, "parameter block inconsistent"),
            Member("ERR_WORKSPACE", -6, "workspace too small"),
        ),
    ),
    Group(
        "plan_flags",
        "EBT_FLAG_",
        "flags",
        "optimal timing: which constraint binds in the plan, and how it was computed (ebt_result.flags; "
        "ebp_output.flags in the optimal mode)",
        (
            Member("BIND_ENERGY", 0x001, "the budget binds"),
            Member("BIND_TORQUE", 0x002, "some |tau| within 1 % of its limit"),
            Member("BIND_VELOCITY", 0x004, "a joint speed limit binds (within 1 %)"),
            Member("BIND_ACCEL", 0x008, "a joint acceleration limit binds (within 1 %)"),
            Member("WARM", 0x010, "started from the previous plan"),
            Member("FALLBACK", 0x020, "the simultaneous Newton did not converge: nested price search"),
            Member("COLD_START", 0x040, "cold start (reset)"),
            Member("START_RELAXED", 0x080, "the first segment's limits were widened to the measured state"),
            Member("SHORT", 0x100, "the budget is below the least energy from this state"),
            Member("IN_PROGRESS", 0x200, "a re-plan is unfinished: the tick follows the previous plan"),
            Member("PARTIAL", 0x400, "an unfinished re-plan's iterate was taken: closer to the budget"),
            Member("END_DEADBAND", 0x800, "a shortfall within end_deadband near the end: no finish pace"),
            Member("BIND_JERK", 0x1000, "a jerk limit binds (the follower's jerk at the nodes)"),
        ),
    ),
)

EBP_OPTIMAL = Struct(
    "ebp_optimal",
    "settings of the optimal timing (ebp_params.opt; params.txt keys opt.*)",
    (
        _key("nodes", "int32_t", "N >= 8: planner segments over s in [0, 1] (a fixed uniform grid)"),
        _key("short_budget", "int32_t", "EBT_POLICY_*", enum="short_budget"),
        _key("iter_budget", "int32_t", "Newton iterations per control tick at most (anytime re-plan; 0: 8)"),
        _key(
            "fast_iter", "int32_t", "iterations of the simultaneous (b, lambda) Newton before the price search (0: 15)"
        ),
        _key("cold_iter", "int32_t", "iterations allowed to the cold plan at reset (0: 4000)"),
        _key("follower", "int32_t", "EBT_FOLLOW_*", enum="follower"),
        _key("tol_energy", "double", "relative |W - E| a plan accepts (0: 1e-4)"),
        _key("mu_rel", "double", "final barrier weight relative to T / N (0: 1e-4)"),
        _key("eps_rel", "double", "|tau| smoothing relative to the torque scale (0: 1e-3)"),
        _key("lambda_cap", "double", "finish-policy price, times the last price that met its budget (0: 4)"),
        _key(
            "end_deadband",
            "double",
            "near the end (the last 5 % of s), a shortfall below this fraction of the initial budget keeps the "
            "pace instead of the finish price (0: none)",
        ),
        _key("tau_margin", "double", "the plan keeps |tau| <= (1 - tau_margin) tau_max (0: none)"),
        _key(
            "kin_margin",
            "double",
            "the plan keeps |q'| and |q''| within (1 - kin_margin) of vel_max, acc_max (the limits bind at the "
            "nodes and segment midpoints; between them the path's curvature adds O(1/N)) (0: none)",
        ),
        _key(
            "tau_max",
            "double",
            "|tau_i| <= tau_max_i [N m] (<= 0 or inf: none; needs the dyn table)",
            length="EBP_MAX_DIM",
        ),
        _key("vel_max", "double", "|f'_i sd| <= vel_max_i [rad/s] (<= 0 or inf: none)", length="EBP_MAX_DIM"),
        _key(
            "acc_max",
            "double",
            "|f''_i sd^2 + f'_i sdd| <= acc_max_i [rad/s^2] (<= 0 or inf: none)",
            length="EBP_MAX_DIM",
        ),
        _key(
            "jerk_max",
            "double",
            "|f3_i sd^3 + 3 f''_i sd sdd + f'_i sddd| <= jerk_max_i [rad/s^3] at the follower's nodes, "
            "f3 = f''' (<= 0 or inf: none)",
            length="EBP_MAX_DIM",
        ),
    ),
)

EBP_PARAMS = Struct(
    "ebp_params",
    "the parameter block: settings and the caller-owned tables the kernel reads",
    (
        _key("dim", "int32_t", "n: path dimension"),
        _key("grid_n", "int32_t", "G >= 2: path table nodes on s in [0, 1]"),
        _key("horizon_max", "int32_t", "M: Phi_j, Gamma_j are stored for j = 0..M"),
        _key("stride_nodes", "int32_t", "0: exact (every sample); P > 0: about P quadrature nodes"),
        _key("energy_sum", "int32_t", "EBP_SUM_*", enum="energy_sum"),
        _key("update_rule", "int32_t", "EBP_UPDATE_*", enum="update_rule"),
        _key("derivative", "int32_t", "EBP_DERIV_* (newton only)", enum="derivative"),
        _key("armijo", "int32_t", "0 off, 1 on (eq. 3.27-3.28)"),
        _key("armijo_max_backtracks", "int32_t", "at most this many Armijo halvings"),
        _key("predict_every", "int32_t", "a prediction every N control ticks (Remark 7)"),
        _key("energy_model", "int32_t", "EBP_ENERGY_*", enum="energy_model"),
        _key("regeneration", "int32_t", "dynamic model: 0 cost |P| (thesis), 1 cost P+ - eta P-"),
        _key("dt", "double", "control period [s]"),
        _key("mu", "double", "step gain: fixed-gain in [v/J], newton dimensionless"),
        _key("armijo_delta", "double", "delta of eq. 3.27"),
        _key("armijo_sigma", "double", "sigma of eq. 3.28"),
        _key("v_min", "double", "lower bound on v; v_min > 1/K_dc keeps s reaching 1"),
        _key("v_max", "double", "upper bound on v"),
        _key("regen_efficiency", "double", "dynamic model: fraction of negative power recovered, in [0, 1]"),
        _key("ad", "double", "ZOH state matrix, row-major", length=9),
        _key("bd", "double", "ZOH input vector", length=3),
        Field(
            "path",
            "const double *",
            "[G][4][n]: f, f', f'', f''' at node g",
            role=Table("path.f64", (Dim("grid_n"), "EBP_PATH_COLUMNS", Dim("dim"))),
        ),
        Field("phi", "const double *", "[M+1][9] row-major Phi_j", role=Table("phi.f64", (Dim("horizon_max", 1), 9))),
        Field("gamma", "const double *", "[M+1][3] Gamma_j", role=Table("gamma.f64", (Dim("horizon_max", 1), 3))),
        Field(
            "dyn",
            "const double *",
            "dynamic model: [G][8][n]: m, m', c, c', g, g', b, b' at node g",
            role=Table("dyn.f64", (Dim("grid_n"), "EBP_DYN_ROWS", Dim("dim")), optional=True),
        ),
        Field(
            "copper",
            "const double *",
            "dynamic model: [n] R/(kt G)^2 per joint [W/(N m)^2], or NULL",
            role=Table("copper.f64", (Dim("dim"),), optional=True),
        ),
        _key("freeze_ticks", "int32_t", "hold v once the predicted horizon is shorter (0: never, thesis)"),
        Field("_pad3", "int32_t", "alignment of the next pointer", role="padding"),
        Field(
            "coulomb",
            "const double *",
            "dynamic model: [n] Tc per joint [N m] of the smoothed Coulomb friction Tc_i tanh(f'_i sd / "
            "coulomb_velocity) added to tau (then not in the g rows), or NULL (Coulomb, if any, is in g as "
            "Tc sign(f'))",
            role=Table("coulomb.f64", (Dim("dim"),), optional=True),
        ),
        _key("coulomb_velocity", "double", "[rad/s] > 0 when coulomb is set"),
        _key("timing", "int32_t", "EBP_TIMING_*", enum="timing"),
        Field("_pad4", "int32_t", "alignment of the next struct", role="padding"),
        _key("opt", "ebp_optimal", "optimal timing settings (timing = EBP_TIMING_OPTIMAL)"),
    ),
)

EBP_STATE = Struct(
    "ebp_state",
    "the run state (written by ebp_reset and ebp_step)",
    (
        Field("z", "double", "lifted state at the current tick", length=3),
        Field("v", "double", "decision variable"),
        Field("tick", "int64_t", "control ticks done"),
        Field("finished", "int32_t", "1 once s >= 1"),
        Field("m_prev", "int32_t", "horizon length of the last prediction (strided mode)"),
        Field("q_safe", "double", "last good setpoint position", length="EBP_MAX_DIM"),
        Field("have_safe", "int32_t", "1 once q_safe holds a setpoint"),
        Field("_pad1", "int32_t", "alignment"),
    ),
)

EBP_PREDICTION = Struct(
    "ebp_prediction",
    "one horizon evaluation",
    (
        Field("J", "double", "predicted energy of the remaining path (planner units)"),
        Field("dJ", "double", "dJ/dv used by the update"),
        Field("e", "double", "J - budget"),
        Field("mu", "double", "step gain accepted (after Armijo)"),
        Field("m", "int32_t", "horizon length in samples (first j with s_j >= 1)"),
        Field("flags", "int32_t", "EBP_FLAG_*"),
        Field("evaluations", "int32_t", "horizon evaluations spent (1 + Armijo trials)"),
        Field("_pad2", "int32_t", "alignment"),
    ),
)

EBP_OUTPUT = Struct(
    "ebp_output",
    "the setpoint of one control tick",
    (
        Field("s", "double", "path parameter the setpoint was computed from"),
        Field("sd", "double", "ds/dt the setpoint was computed from"),
        Field("sdd", "double", "d2s/dt2 the setpoint was computed from"),
        Field("v", "double", "decision variable after this tick's update"),
        Field("q", "double", "f(s)", length="EBP_MAX_DIM"),
        Field("qd", "double", "f'(s) sd", length="EBP_MAX_DIM"),
        Field("qdd", "double", "f''(s) sd^2 + f'(s) sdd", length="EBP_MAX_DIM"),
        Field("energy_tick", "double", "predicted energy of this tick (planner units)"),
        Field("pred", "ebp_prediction", "last prediction (valid when status == EBP_PREDICTED)"),
        Field("status", "int32_t", "EBP_OK, EBP_PREDICTED, EBP_FINISHED or EBP_ERR_*"),
        Field("flags", "int32_t", "EBP_FLAG_*"),
    ),
)


def _plain(name: str, ctype: str, doc: str, length: int | str | None = None) -> Field:
    return Field(name, ctype, doc, length=length)


def _views(doc: str, *names: str) -> tuple[Field, ...]:
    return tuple(_plain(n, "double *", doc) for n in names)


EBT_RESULT = Struct(
    "ebt_result",
    "optimal timing: summary of one re-plan (the plan itself: ebt_plan_nodes)",
    (
        _plain("time", "double", "predicted time to rest [s]"),
        _plain("energy", "double", "predicted energy of the plan (planner units)"),
        _plain(
            "energy_least",
            "double",
            "least energy from this state: the plan energy at the search-cap price, when the budget is short (else -1)",
        ),
        _plain("energy_floor_qs", "double", "quasi-static floor int_s0^1 sum |f'||g| ds (b -> 0), always"),
        _plain("lambda", "double", "energy price -dT/dE of the plan [s per planner unit]"),
        _plain("s_end", "double", "where the plan comes to rest (1, or the stop under policy stop)"),
        _plain("peak_tau_ratio", "double", "max |tau_i| / tau_max_i of the plan (0: no torque limit)"),
        _plain("peak_velocity", "double", "max_i,k |f'_i| sd of the plan [rad/s] (joint speed)"),
        _plain("budget", "double", "the budget planned for (planner units)"),
        _plain("s_start", "double", "where the plan starts"),
        _plain("status", "int32_t", "EBT_* plan status"),
        _plain("flags", "int32_t", "EBT_FLAG_*"),
        _plain("iterations", "int32_t", "Newton iterations of this re-plan (all ticks of an anytime re-plan)"),
        _plain("nodes", "int32_t", "plan nodes (segments + 1)"),
    ),
)

EBT_NEWTON = Struct(
    "ebt_newton",
    "optimal timing: the Newton iteration's state (kept across ticks)",
    (
        _plain("E", "double", "budget of the solve"),
        _plain("lam", "double", "energy price"),
        _plain("mu", "double", "barrier weight"),
        _plain("dec", "double", "last Newton decrement"),
        _plain("Wt", "double", "true energy of the iterate"),
        _plain("We", "double", "smoothed energy of the iterate"),
        _plain("T", "double", "time of the iterate"),
        _plain("step", "double", "last step length"),
        _plain("m_T", "double", "merit parts of the last accepted point: time"),
        _plain("m_phi", "double", "barrier sum"),
        _plain("m_We", "double", "smoothed energy"),
        _plain("m_mu", "double", "barrier weight they were computed at"),
        _plain("last_full", "int32_t", "1: the last step was a full Newton step"),
        _plain("mode", "int32_t", "0: simultaneous (b, lambda), 1: lambda fixed"),
        _plain("m_valid", "int32_t", "1: the merit parts are current"),
        _plain("_pad", "int32_t", "alignment"),
        _plain("dlam", "double", "the KKT Newton step on the price at the last iteration (W(lam) = E)"),
    ),
)

_SEGMENT_VIEWS = ("al", "be", "ga", "nu", "fp", "fpp", "wa", "wl", "lal", "lbe", "lga", "lnu")
_FIRST = tuple(_plain("f_" + n, "double", f"the partial first segment's {n}", "EBP_MAX_DIM") for n in _SEGMENT_VIEWS)

EBT_PLANNER = Struct(
    "ebt_planner",
    "optimal timing: the re-planner; its arrays are views on the caller's workspace (ebt_init)",
    (
        _plain("params", "const void *", "the ebp_params block of the last call (set by every entry point)"),
        _plain("n", "int32_t", "joints"),
        _plain("N", "int32_t", "segments of the grid"),
        _plain("ks", "int32_t", "first node of the current plan"),
        _plain("ke", "int32_t", "last node of the current plan (N, or the stop node)"),
        _plain("have_plan", "int32_t", "1: b holds a plan"),
        _plain("start_relaxed", "int32_t", "1: the first segment's limits are widened"),
        _plain("lim_same", "int32_t", "1: the limit torque is the model torque (dynamic model)"),
        _plain("has_tlim", "int32_t", "a torque limit is set"),
        _plain("has_alim", "int32_t", "an acceleration limit is set"),
        _plain("has_vlim", "int32_t", "a velocity limit is set"),
        _plain("ke_target", "int32_t", "the node plans end at (N; the stop node once a stop is planned)"),
        _plain("phase", "int32_t", "anytime re-plan phase (0: none running)"),
        _plain("job_fast", "int32_t", "iterations of the simultaneous Newton in this re-plan"),
        _plain("job_inner", "int32_t", "iterations of the current fixed-price solve"),
        _plain("job_k", "int32_t", "price-search steps"),
        _plain("job_tries", "int32_t", "stop-point retries"),
        _plain("job_flags", "int32_t", "EBT_FLAG_* of the re-plan so far"),
        _plain("job_its", "int32_t", "Newton iterations of the re-plan so far"),
        _plain("h", "double", "grid spacing 1/N"),
        _plain("s_start", "double", "start of the current plan"),
        _plain("lam", "double", "price of the current plan"),
        _plain("lam_ok", "double", "price of the last plan that met its budget"),
        _plain("lam_fin", "double", "frozen price of a short budget (0: none)"),
        _plain("budget0", "double", "budget at the cold plan"),
        _plain("job_cap", "double", "price-search cap"),
        _plain("job_lam_cap", "double", "finish-pace price"),
        _plain("job_lo", "double", "price bracket, low"),
        _plain("job_hi", "double", "price bracket, high"),
        _plain("job_l1", "double", "secant point 1: price"),
        _plain("job_w1", "double", "secant point 1: energy"),
        _plain("job_l2", "double", "secant point 2: price"),
        _plain("job_w2", "double", "secant point 2: energy"),
        _plain("job_least", "double", "least energy found by the search"),
        _plain("eps", "double", "|tau| smoothing per joint", "EBP_MAX_DIM"),
        _plain("tm", "double", "torque limits the plan keeps: (1 - tau_margin) tau_max", "EBP_MAX_DIM"),
        _plain("am", "double", "acceleration limits the plan keeps: (1 - kin_margin) acc_max", "EBP_MAX_DIM"),
        _plain("jm", "double", "jerk limits the plan keeps: (1 - kin_margin) jerk_max", "EBP_MAX_DIM"),
        _plain("has_jlim", "int32_t", "a jerk limit is set"),
        _plain("has_nrows", "int32_t", "node rows (the follower's profile at the nodes: torque, jerk) are planned"),
        _plain("fn_tm", "double", "torque limits of the first free node's row (widened like f_tm)", "EBP_MAX_DIM"),
        _plain("fn_jm", "double", "jerk limits of the first free node's row (widened)", "EBP_MAX_DIM"),
        _plain("fs_jm", "double", "the start row's limits (jm dt: the sdd step at a switch; widened)", "EBP_MAX_DIM"),
        _plain("sdd0", "double", "sdd of the follower where the plan starts (its start row; 0: at rest)"),
        *_FIRST,
        _plain("f_tm", "double", "torque limits of the first segment", "EBP_MAX_DIM"),
        _plain("f_am", "double", "acceleration limits of the first segment", "EBP_MAX_DIM"),
        *_views(
            "per segment [N][n]: model torque tau = al b_k + be b_k+1 + ga (+ friction nu), weights, limit torque",
            *_SEGMENT_VIEWS,
        ),
        *_views("per node [N+1]: velocity bound on b, cumulative quasi-static floor, node s", "bv", "cfloor", "s"),
        *_views("the iterate and its duals", "b", "y", "zt0", "zt1", "za0", "za1", "zv"),
        *_views("Newton work", "dg", "od", "r1", "gw", "ge", "u", "v", "db", "bt", "tau", "hh", "dtl", "dta"),
        *_views(
            "node rows [N+1][n]: path and dynamics at the nodes, the duals and values of the torque and jerk rows",
            "nfp",
            "nfpp",
            "nfppp",
            "nm",
            "nc",
            "ng",
            "nnu",
            "zn0",
            "zn1",
            "zj0",
            "zj1",
            "ntl",
            "njl",
            "zk0",
            "zk1",
            "nkl",
        ),
        *_views("node rows [N+1]: the second off-diagonal, banded factor", "od2", "l1", "l2"),
        _plain("ns", "ebt_newton", "the Newton state"),
        _plain("result", "ebt_result", "the last finished re-plan"),
    ),
)

EBT_FOLLOWER = Struct(
    "ebt_follower",
    "optimal timing: the tick follower's copy of the plan and the path state",
    (
        *_views(
            "plan copy [N+2]: nodes, b, knots (segment midpoints), knot sdd, b at the knots, step intervals, "
            "energy from each node to the end, sdd at each interval's middle",
            "s",
            "b",
            "sm",
            "am",
            "bk",
            "step",
            "cum",
            "kc",
        ),
        _plain("tick", "int64_t", "control ticks done since reset"),
        _plain("cap", "int32_t", "capacity of the plan copy (N + 2)"),
        _plain("count", "int32_t", "nodes of the plan copy"),
        _plain("seg", "int32_t", "current knot interval"),
        _plain("finished", "int32_t", "1 once at rest at s_end"),
        _plain("loaded", "int32_t", "1 once a plan is loaded"),
        _plain("mode", "int32_t", "EBT_FOLLOW_*"),
        _plain("have_safe", "int32_t", "1 once q_safe holds a setpoint"),
        _plain("plan_flags", "int32_t", "EBT_FLAG_* of the loaded plan"),
        _plain("dt", "double", "control period [s]"),
        _plain("lam", "double", "price of the loaded plan"),
        _plain("energy_plan", "double", "predicted energy of the loaded plan from its start"),
        _plain("time_plan", "double", "predicted time to rest of the loaded plan from its start [s]"),
        _plain("s_end", "double", "where the loaded plan rests"),
        _plain("s_cur", "double", "path state at the start of the next tick: s"),
        _plain("sd_cur", "double", "sd"),
        _plain("sdd_cur", "double", "sdd"),
        _plain("t_rest", "double", "time since reset at which rest was reached [s] (-1: moving)"),
        _plain("sddd", "double", "path jerk sd dsdd/ds at the last setpoint [1/s^3] (0 where sdd steps)"),
        _plain("q_safe", "double", "last good setpoint position", "EBP_MAX_DIM"),
        _plain("tau", "double", "model torque at the last setpoint (dynamic tables)", "EBP_MAX_DIM"),
        _plain("meas_s", "double", "the arm's measured s, projected on the path (used by the next re-plan)"),
        _plain("meas_sd", "double", "the arm's measured sd (used by the next re-plan)"),
        _plain("meas_set", "int32_t", "1: meas_s, meas_sd are given for the next re-plan start (consumed there)"),
        _plain("meas_used", "int32_t", "1: the last re-plan started from the measured state"),
    ),
)

STRUCTS = (
    EBP_OPTIMAL,
    EBP_PARAMS,
    EBP_STATE,
    EBP_PREDICTION,
    EBP_OUTPUT,
    EBT_RESULT,
    EBT_NEWTON,
    EBT_PLANNER,
    EBT_FOLLOWER,
)

FMU_KEYS = (
    FmuKey("kernel_version", "int32_t", "must equal the compiled kernel's EBP_KERNEL_VERSION"),
    FmuKey("little_endian", "int32_t", "1: the .f64 resources are little-endian (the only supported order)"),
    FmuKey("v0", "double", "start value of the parameter v0"),
    FmuKey("budget", "double", "start value of the input budget"),
)

#: The ABI of this source tree.
LAYOUT = Layout(KERNEL_VERSION, CONSTANTS, GROUPS, STRUCTS, FMU_KEYS)

MAX_DIM = LAYOUT.constant("EBP_MAX_DIM")
STATUS = LAYOUT.group("status")
FLAGS = LAYOUT.group("flags")


def check_members(cls_name: str, members: dict[str, int], group: Group, extra: tuple[str, ...] = ()) -> None:
    """Raises :class:`LayoutError` naming the first member of a Python enum (``members``: name →
    value, e.g. ``StepStatus``) that differs from ``group``; names in ``extra`` are Python-only."""
    want = {m.name: m.value for m in group.members}
    for name, value in want.items():
        if name not in members:
            raise LayoutError(f"{cls_name}.{name} is missing (layout.py {group.prefix}{name} = {value})")
        if members[name] != value:
            raise LayoutError(f"{cls_name}.{name} = {members[name]} but layout.py {group.prefix}{name} = {value}")
    for name in members:
        if name not in want and name not in extra:
            raise LayoutError(f"{cls_name}.{name} is not in layout.py's {group.name}")
