"""``docs/epos2-objects.md``: the EPOS2 objects of this project, generated from ``epos2.eds``.

One row per entry of the EDS (the eight sub-indices of a PDO mapping folded into one row): type,
access, PDO mappability, range (the EDS limits; the value set of models.toml where the EDS has
none; per model for the motor limits), default and source tag as the EDS says, *who* uses it —
derived from the driver's own start-up plan and PDO layout, so it cannot go stale — and *why*.

Run::

    python -m drivers.epos2.eds_table --write   # (re)write docs/epos2-objects.md
    python -m drivers.epos2.eds_table --check   # exit 1 if the committed file is not current
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Final

from canopen import objectdictionary as cod

from drivers import od
from drivers.epos2.config import AxisConfig, Epos2Config, HomingConfig
from drivers.epos2.eds import declared_subindices, eds_path, load_od
from drivers.epos2.models import MODEL_SUBINDEX_FIELDS, MODELS, TEMPLATE_MODEL, VALUE_SET_OBJECTS, VALUE_SETS
from drivers.epos2.setup import Check, Log, Write, homing_plan, startup_plan, velocity_mode_plan

DOC: Final = Path("docs") / "epos2-objects.md"

_TYPE: Final = {
    cod.INTEGER8: "INT8",
    cod.INTEGER16: "INT16",
    cod.INTEGER32: "INT32",
    cod.UNSIGNED8: "UINT8",
    cod.UNSIGNED16: "UINT16",
    cod.UNSIGNED32: "UINT32",
    cod.VISIBLE_STRING: "VISIBLE_STRING",
}

#: Why each object matters here (keys "0xIIII" for the whole object or "0xIIII:SS").
WHY: Final[dict[str, str]] = {
    "0x1000": "CiA 402 drive (0x0192), servo (0x0002)",
    "0x1001": "error register, byte 2 of every EMCY",
    "0x1003": "error history: the EPOS2 keeps its last error codes here (it has no 0x603F)",
    "0x1005": "SYNC COB-ID, 0x80 only; the drives answer SYNC with TxPDO1/2",
    "0x1008": "device name",
    "0x100C": "node guarding: not used (heartbeats instead); guarding and heartbeat exclude each other",
    "0x100D": "node guarding life time factor: not used",
    "0x1010": "store all parameters ('save'): the driver never stores, it writes what it needs at every start",
    "0x1011": "restore defaults ('load'); :05 restores the default PDO COB-IDs",
    "0x1014": "EMCY COB-ID; the driver listens on 0x80 + node id",
    "0x1016": "consumer heartbeat: the drive watches the host (host id << 16 | ms); a silent host triggers 0x6007",
    "0x1016:02": "a second consumer a tool may have stored; not used",
    "0x1017": "producer heartbeat period [ms]: the host declares a silent drive lost",
    "0x1018": "identity: maxon (0xFB) and the configured model's product code, refused otherwise",
    "0x1018:03": "revision = firmware << 16, logged",
    "0x1018:04": "serial number",
    "0x1200": "SDO COB-IDs",
    "0x1400": "RPDO communication: RPDO1 0x200 + id, type 255 (applied on receipt); RPDO2..4 invalid",
    "0x1600": "RPDO mapping: RPDO1 = controlword + target velocity (48 bit)",
    "0x1800": "TPDO communication: TPDO1/2 type 1 (every SYNC), TPDO3/4 invalid; no sub 5 (event timer)",
    "0x1A00": "TPDO mapping: TPDO1 = statusword + averaged velocity, TPDO2 = position + averaged current",
    "0x2000": "node id",
    "0x2003": "software / hardware version; hardware version = product code >> 16",
    "0x2008": "bit 3 changes how 0x606C is measured (not checked: 0x606C is not used)",
    "0x2027": "averaged current [mA] in TxPDO2: current feedback and the eq. 5.1 energy estimate",
    "0x2028": "averaged velocity [rpm] in TxPDO1: joint velocity feedback",
    "0x2080": "current threshold of the current-threshold homing methods (not supported here)",
    "0x2081": "home position: 0x6064 := this - home offset at the home found; written 0 before homing",
    "0x2082": "home position displacement (not used)",
    "0x2210:01": "encoder pulses: position is 4 × pulses per motor revolution; refused unless encoder_lines",
    "0x2210:02": "1/2 incremental encoder with/without index; Hall (3) or SSI (4, 5) give other units: refused",
    "0x2210:03": "absolute sensors only",
    "0x2210:04": "bit 0 inverts the encoder: the sign of every position and velocity; refused unless configured",
    "0x2230": "gear configuration of the drive; not used (the host applies the gear ratio)",
    "0x6007": "what a silent host (0x1016) does: 0 nothing, 1 fault (reaction 0x605E), 2 disable voltage, "
    "3 quick stop; written 1",
    "0x6040": "controlword in RxPDO1",
    "0x6041": "statusword in TxPDO1: the CiA 402 state",
    "0x605B": "shutdown option code; disable() ramps to standstill before shutdown, so not set",
    "0x605C": "disable operation option code; not set (as 0x605B)",
    "0x605E": "fault reaction: 0 coast, 1 ramp with 0x6084, 2 ramp with 0x6085 (quick stop); written 2",
    "0x6060": "Profile Velocity Mode (3); Homing Mode (6) while homing",
    "0x6061": "must show 3 after 0x6060 := 3 (6 after 0x6060 := 6)",
    "0x6062": "position demand (not used)",
    "0x6064": "position [qc] in TxPDO2: joint position feedback",
    "0x6065": "following error window (position modes)",
    "0x6069": "velocity sensor value (not used)",
    "0x606B": "velocity demand of the profile generator",
    "0x606C": "velocity actual (not used: 0x2028 is averaged)",
    "0x6078": "current actual (not used: 0x2027 is averaged)",
    "0x607A": "target position; in the default RPDO3 mapping",
    "0x607C": "home offset [qc]: after homing 0x6064 reads -home_offset at the home position (CiA 402)",
    "0x607D": "software position limits (position modes)",
    "0x607F": "clamps every target velocity [rpm]; the host clamps too",
    "0x6081": "profile velocity (position mode)",
    "0x6083": "PVM acceleration ramp [rpm/s]",
    "0x6084": "PVM deceleration ramp [rpm/s]; fault reaction 1",
    "0x6085": "quick-stop deceleration [rpm/s]: quick stop and fault reaction 2",
    "0x6086": "linear ramps (0)",
    "0x6089": "position notation (position modes)",
    "0x608A": "position dimension (0xAC: steps)",
    "0x608B": "velocities in rpm × 10^this: 0..-3 (1..0.001 rpm); refused unless 0",
    "0x608C": "0xA4 = rev/min; refused otherwise",
    "0x608D": "accelerations in rpm/s × 10^this; refused unless 0",
    "0x608E": "0xA4 = rev/min/s; refused otherwise",
    "0x6098": "homing method; the driver runs those of models.toml [homing] (35, 23, 27, 7, 11, 34, 33)",
    "0x6099": "homing speeds [rpm]: :01 switch search, :02 zero (edge, index) search; an ARRAY of two",
    "0x609A": "homing acceleration [rpm/s]",
    "0x60FF": "target velocity [rpm] in RxPDO1; 0 at start",
    "0x6402": "motor type (DC 1, EC sinus 10, EC block 11)",
    "0x6410:01": "continuous current limit [mA], written when configured; bounded per model",
    "0x6410:02": "output (peak) current limit [mA], written when configured; bounded per model",
    "0x6410:03": "EC motors; changed only when disabled",
    "0x6410:04": "caps every velocity of the drive [rpm]",
    "0x6410:05": "I²t thermal time constant of the winding [100 ms], written when configured",
    "0x6502": "supported modes",
}


def _key(index: int, sub: int | None) -> str:
    return f"0x{index:04X}" if sub is None else f"0x{index:04X}:{sub:02X}"


def _sources(text: str) -> dict[tuple[int, int | None], str]:
    """The tag of each ``; src: TAG - note`` line, by the section that follows it."""
    out: dict[tuple[int, int | None], str] = {}
    pending: str | None = None
    for line in text.splitlines():
        if line.startswith("; src:"):
            pending = line[len("; src:") :].split(" - ")[0].strip()
            continue
        m = re.match(r"^\[([0-9A-F]{4})(?:sub([0-9A-F]+))?\]$", line)
        if m and pending is not None:
            out[(int(m.group(1), 16), int(m.group(2), 16) if m.group(2) else None)] = pending
            pending = None
    return out


def _roles() -> dict[str, list[str]]:
    """Who uses which entry, from the driver's start-up plan (every optional write configured)."""
    axis = AxisConfig(
        node_id=1, gear_ratio=100.0, continuous_current_ma=1000, output_current_ma=2000, thermal_time_constant_100ms=40
    )
    plan = startup_plan(axis, Epos2Config(axes=(axis,)))
    roles: dict[str, list[str]] = {}

    def add(entry: od.Entry, what: str) -> None:
        keys = [_key(entry.index, entry.subindex)] + ([_key(entry.index, None)] if entry.subindex == 0 else [])
        for key in keys:  # sub-index 0: the row of a VAR or the sub0 row of a record
            got = roles.setdefault(key, [])
            if what not in got:
                got.append(what)

    optional = {od.MOTOR_CONTINUOUS_CURRENT, od.MOTOR_OUTPUT_CURRENT, od.MOTOR_THERMAL_TIME_CONSTANT}
    for step in plan:
        if isinstance(step, Write):
            add(step.entry, "D writes (if configured)" if step.entry in optional else "D writes")
        elif isinstance(step, Check):
            add(step.entry, "D checks")
        elif isinstance(step, Log):
            add(step.entry, "D logs")
    add(od.CONSUMER_HEARTBEAT_1, "D writes 0 (disable, close)")
    homed = AxisConfig(node_id=1, gear_ratio=100.0, homing=HomingConfig(method=23))
    for step in homing_plan(homed) + velocity_mode_plan():
        if isinstance(step, Write):
            add(step.entry, "D writes (homing)")
        elif isinstance(step, Check):
            add(step.entry, "D checks (homing)")
    for name, content in (("RxPDO1", od.RPDO1_CONTENT), ("TxPDO1", od.TPDO1_CONTENT), ("TxPDO2", od.TPDO2_CONTENT)):
        for e in content:
            add(e, f"D {name}")
    return roles


def _range(var: cod.ODVariable) -> str:
    sub = var.subindex if isinstance(var.parent, cod.ODRecord | cod.ODArray) else 0
    if var.index == 0x6410 and sub in MODEL_SUBINDEX_FIELDS:
        field = MODEL_SUBINDEX_FIELDS[sub]
        return "; ".join(f"{m.name}: {m.limit(field).low}..{m.limit(field).high}" for m in MODELS.values())
    allowed = VALUE_SET_OBJECTS.get((var.index, sub))
    if allowed is not None:
        fmt = "#04x" if "dimension" in allowed else "d"
        return "one of " + ", ".join(format(v, fmt) for v in sorted(VALUE_SETS[allowed]))
    if var.min is None and var.max is None:
        return ""
    fmt = "#x" if var.index < 0x2000 and var.data_type == cod.UNSIGNED32 else "d"  # COB-IDs in hex
    return f"{'' if var.min is None else format(var.min, fmt)}..{'' if var.max is None else format(var.max, fmt)}"


def _default(var: cod.ODVariable) -> str:
    raw = getattr(var, "default_raw", None)  # the EDS text ($NODEID+..., hex as written)
    return "" if raw is None else str(raw)


def _why(index: int) -> str:
    """The reason of an object; the PDOs 2..4 of a kind refer to the first."""
    if 0x1400 <= index <= 0x1BFF and index & 0x3:
        return WHY.get(f"0x{index:04X}", f"as 0x{index & ~0x3:04X}")
    return WHY.get(f"0x{index:04X}", "")


def _row(cells: Sequence[str]) -> str:
    return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"


def render() -> str:
    """The whole markdown document."""
    text = eds_path().read_text(encoding="utf-8")
    src = _sources(text)
    roles = _roles()
    d = load_od(1, TEMPLATE_MODEL)
    head = ("object", "name", "type", "access", "PDO", "range", "default", "source", "who", "why")
    lines = [
        "# EPOS2 objects: type, access, range, who uses them and why",
        "",
        "Generated from `drivers/epos2/epos2.eds` (read with canopen's `import_od`), `drivers/epos2/models.toml`",
        "and the driver's start-up plan (`drivers/epos2/setup.py`) by `python -m drivers.epos2.eds_table --write`;",
        "do not edit (a test checks it is current). The template model is the EPOS2 "
        f"{TEMPLATE_MODEL}; defaults are its values.",
        "",
        "- *access*: `rw`, `ro`, `const`; `rww` = read/write and mappable into an RPDO (EDS 4.0).",
        "- *range*: the EDS LowLimit..HighLimit, else the value set the drive takes (`models.toml`), per model",
        "  for the motor limits. The simulated drive refuses anything else with 0x06090030.",
        "- *source*: E2 maxon EDS of the EPOS2 24/5 (software 0x2126); E1 maxon EDS of the EPOS 70/10",
        "  (generation 1); E4 maxon EDS of an EPOS4; M per-model value (`models.toml`); A assumption of this",
        "  project (the EDS header says why).",
        "- *who*: D the driver (at start-up unless said; homing: in `home()`; RxPDO1/TxPDO1/TxPDO2: mapped there),",
        "  empty: nobody here (listed because the drive has it and a stored value would matter, or the simulator",
        "  uses it).",
        "",
        _row(head),
        "|" + "---|" * len(head),
    ]
    for index in sorted(d.indices):
        obj = d[index]
        obj_src = src.get((index, None), "")
        if isinstance(obj, cod.ODVariable):
            rows: list[tuple[str, cod.ODVariable, str]] = [(_key(index, None), obj, "")]
        elif 0x1600 <= index <= 0x17FF or 0x1A00 <= index <= 0x1BFF:
            subs = declared_subindices(obj)
            defaults = [_default(obj[s]) for s in subs[1:] if obj[s].default not in (0, None)]
            rows = [
                (_key(index, 0), obj[0], ""),
                (f"0x{index:04X}:01..{subs[-1]:02X}", obj[1], ", ".join(str(x) for x in defaults)),
            ]
        else:
            rows = [(_key(index, s), obj[s], "") for s in declared_subindices(obj)]
        first = True  # the object's reason goes on its first row (not on the sub-index count)
        for key, var, default in rows:
            sub = var.subindex
            own = None if isinstance(obj, cod.ODVariable) else _key(index, sub)
            who = ", ".join(roles.get(own or _key(index, None), []))
            if own is not None and sub == 0 and var.access_type in ("ro", "const"):
                why = WHY.get(own, "number of sub-indices")
            elif own is not None and own in WHY:
                why, first = WHY[own], False
            elif first:
                why, first = _why(index), False
            else:
                why = ""
            name = var.name if isinstance(obj, cod.ODVariable) else f"{obj.name}: {var.name}"
            if key.endswith("..08"):
                name = f"{obj.name}: mapped objects 1..8 (index << 16 / sub << 8 / bits)"
            dflt = default or _default(var)
            tag = src.get((index, sub), obj_src) if own else obj_src
            dtype = var.data_type or 0
            lines.append(
                _row(
                    (
                        key,
                        name,
                        _TYPE.get(dtype, hex(dtype)),
                        var.access_type,
                        "yes" if var.pdo_mappable else "",
                        _range(var),
                        dflt,
                        tag,
                        who,
                        why,
                    )
                )
            )
    lines += [
        "",
        "## Per model (`drivers/epos2/models.toml`)",
        "",
        _row(
            (
                "model",
                "status",
                "product code 0x1018:02",
                "hardware 0x2003:02",
                "0x6410:01 [mA]",
                "0x6410:02 [mA]",
                "0x6410:05 [100 ms]",
                "basis",
            )
        ),
        "|" + "---|" * 8,
    ]
    for m in MODELS.values():
        lim = [m.limit(f) for f in MODEL_SUBINDEX_FIELDS.values()]
        lines.append(
            _row(
                (
                    m.name,
                    m.status,
                    f"0x{m.product_code:08X}" if m.product_code else "unknown",
                    f"0x{m.hardware_version:04X}" if m.hardware_version else "unknown",
                    *(f"{x.low}..{x.high} (default {x.default})" for x in lim),
                    m.basis,
                )
            )
        )
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    """``--write`` the document, or ``--check`` that the committed one is current (exit 1 if not)."""
    p = argparse.ArgumentParser(description="docs/epos2-objects.md from drivers/epos2/epos2.eds")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--write", action="store_true", help="write the document")
    g.add_argument("--check", action="store_true", help="exit 1 if the document is not current")
    p.add_argument("--path", type=Path, default=DOC, help=f"the document (default {DOC})")
    a = p.parse_args(argv)
    text = render()
    if a.write:
        a.path.write_text(text, encoding="utf-8")
        return 0
    current = a.path.is_file() and a.path.read_text(encoding="utf-8") == text
    if not current:
        sys.stderr.write(f"{a.path} is not current: run python -m drivers.epos2.eds_table --write\n")
    return 0 if current else 1


if __name__ == "__main__":
    raise SystemExit(main())
