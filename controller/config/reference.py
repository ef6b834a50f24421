"""The configuration reference, generated from the pydantic models: ``docs/config.md`` and JSON Schemas.

Every key of a TOML file is a field of a model here; :func:`rows` walks a model class and gives,
for each dotted key, its type, unit, default and bounds and the field's description (the model's
docstring heads its table). The unit is the field's, written either in its name (``dt_s``,
``consumer_heartbeat_ms``, ``max_joint_velocity_rad_s``: the style guide's rule) or in brackets at
the end of its description (``"position gain [1/s]"``).

``python -m tools.config_reference --write`` regenerates ``docs/config.md`` and
``docs/config.schema.json`` / ``docs/scenario.schema.json`` (the service and scenario files:
point an editor's TOML schema setting at them, e.g. Even Better TOML's ``#:schema`` comment or
taplo's ``[[rule]]``); ``--check`` fails when they are stale (``scripts/test`` runs it).
"""

from __future__ import annotations

import json
import re
import types
import typing
from dataclasses import dataclass
from typing import Any

from annotated_types import Ge, Gt, Le, Lt, MaxLen, MinLen
from pydantic import BaseModel
from pydantic.fields import FieldInfo
from pydantic_core import PydanticUndefined

#: name suffix → unit (longest first)
SUFFIX_UNITS: tuple[tuple[str, str], ...] = (
    ("_nm_per_a", "N·m/A"),
    ("_rad_s", "rad/s"),
    ("_rpm_s", "rpm/s"),
    ("_per_s", "1/s"),
    ("_rpm", "rpm"),
    ("_rad", "rad"),
    ("_deg", "°"),
    ("_ms", "ms"),
    ("_hz", "Hz"),
    ("_kg", "kg"),
    ("_s", "s"),
    ("_j", "J"),
    ("_a", "A"),
    ("_m", "m"),
    ("_mm", "mm"),
)
_BRACKET = re.compile(r"\[([^\[\]]+)\]\s*$")


@dataclass(frozen=True)
class Row:
    """One key of a configuration file."""

    key: str  #: dotted, e.g. ``telemetry.history_s``
    type: str
    unit: str
    default: str
    bounds: str
    description: str


def unit_of(name: str, description: str) -> str:
    """The unit of a field: ``[unit]`` at the end of its description, else its name's suffix."""
    m = _BRACKET.search(description)
    if m:
        return m.group(1)
    for suffix, unit in SUFFIX_UNITS:
        if name.endswith(suffix):
            return unit
    return ""


def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin is typing.Literal:
        return " \\| ".join(json.dumps(a) for a in args)
    if origin in (typing.Union, types.UnionType):
        return " \\| ".join(_type_name(a) for a in args)
    if origin is typing.Annotated:
        return _type_name(args[0])
    if origin in (list, tuple, set):
        inner = ", ".join(_type_name(a) for a in args if a is not Ellipsis) or "any"
        return f"list of {inner}" if origin is not tuple or Ellipsis in args else f"[{inner}]"
    if origin is dict:
        return "table"
    if tp is type(None):
        return "none"
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return "table"
    return getattr(tp, "__name__", str(tp)).replace("NoneType", "none")


def _default(info: FieldInfo) -> str:
    if info.default is PydanticUndefined and info.default_factory is None:
        return "required"
    value = info.get_default(call_default_factory=True, validated_data={})
    if isinstance(value, BaseModel):
        return "(table)"
    if isinstance(value, list) and value and isinstance(value[0], BaseModel):
        return f"{len(value)} tables"
    if value is None:
        return "unset"
    return f"`{json.dumps(value, ensure_ascii=False, default=str)}`"


def _bounds(info: FieldInfo) -> str:
    parts = []
    for m in info.metadata:
        if isinstance(m, Ge):
            parts.append(f"≥ {m.ge}")
        elif isinstance(m, Gt):
            parts.append(f"> {m.gt}")
        elif isinstance(m, Le):
            parts.append(f"≤ {m.le}")
        elif isinstance(m, Lt):
            parts.append(f"< {m.lt}")
        elif isinstance(m, MinLen):
            parts.append(f"length ≥ {m.min_length}")
        elif isinstance(m, MaxLen):
            parts.append(f"length ≤ {m.max_length}")
    return ", ".join(parts)


def _models_in(tp: Any) -> list[type[BaseModel]]:
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return [tp]
    out: list[type[BaseModel]] = []
    for a in typing.get_args(tp):
        out += _models_in(a)
    return out


def _is_list_of_models(tp: Any) -> bool:
    return typing.get_origin(tp) in (list, tuple) and bool(_models_in(tp))


def tables(model: type[BaseModel], prefix: str = "") -> list[tuple[str, type[BaseModel], list[Row]]]:
    """``(dotted table name, model, rows)`` for ``model`` and every table nested in it, in order."""
    rows: list[Row] = []
    nested: list[tuple[str, type[BaseModel], list[Row]]] = []
    for name, info in model.model_fields.items():
        key = f"{prefix}{name}"
        desc = " ".join((info.description or "").split())
        rows.append(
            Row(
                key=key,
                type=_type_name(info.annotation),
                unit=unit_of(name, desc),
                default=_default(info),
                bounds=_bounds(info),
                description=desc,
            )
        )
        for sub in _models_in(info.annotation):
            suffix = "[]" if _is_list_of_models(info.annotation) else ""
            nested += tables(sub, f"{key}{suffix}.")
    return [(prefix.rstrip("."), model, rows), *nested]


def _doc(model: type[BaseModel]) -> str:
    text = (model.__doc__ or "").strip()
    return " ".join(text.split("\n\n")[0].split())


def markdown(model: type[BaseModel], title: str, intro: str) -> str:
    """One file's reference: a section per table, a row per key."""
    out = [f"## {title}", "", intro, ""]
    seen: set[str] = set()
    for name, sub, rows in tables(model):
        if name in seen:
            continue
        seen.add(name)
        out += [f"### `[{name}]`" if name else "### top level", ""]
        doc = _doc(sub)
        if doc:
            out += [doc, ""]
        out += ["| key | type | unit | default | bounds | meaning |", "|---|---|---|---|---|---|"]
        for r in rows:
            leaf = r.key.rsplit(".", 1)[-1]
            meaning = r.description.replace("|", "\\|")  # |q̇| ≤ … would end the cell
            out.append(f"| `{leaf}` | {r.type} | {r.unit} | {r.default} | {r.bounds} | {meaning} |")
        out.append("")
    return "\n".join(out)


def json_schema(model: type[BaseModel], title: str) -> str:
    """The JSON Schema of a file (what editors validate TOML against), stable text."""
    schema = model.model_json_schema()
    schema = {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": title, **schema}
    return json.dumps(schema, indent=2, sort_keys=True, ensure_ascii=False) + "\n"


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)  # a TOML basic string is a JSON string
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"no TOML for {type(v).__name__}")


def _toml_key(k: str) -> str:
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else json.dumps(k)


def to_toml(data: dict[str, Any], table: str = "") -> str:
    """``data`` (a model's ``model_dump()``) as TOML: scalars and arrays first, then sub-tables
    (``[a.b]``), arrays of tables (``[[a.c]]``); unset (None) keys are left out."""
    lines: list[str] = []
    subs: list[tuple[str, Any]] = []
    for k, v in data.items():
        if v is None:
            continue
        table_like = (isinstance(v, dict) and bool(v)) or (
            isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)
        )
        if table_like:
            subs.append((k, v))
        else:
            lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
    out = []
    if table and lines:
        out.append(f"[{table}]")
    out += lines
    for k, v in subs:
        name = f"{table}.{_toml_key(k)}" if table else _toml_key(k)
        if isinstance(v, dict):
            text = to_toml(v, name)
            out += ["", text] if text else []
        else:
            for item in v:
                out += ["", f"[[{name}]]", *to_toml(item, "").splitlines()]
    return "\n".join(out).strip("\n")
