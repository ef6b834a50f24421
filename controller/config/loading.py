"""Reading configuration files and ``--set`` overrides; shared by the service and ``sim`` scenarios.

``--set dotted.key=value`` overrides are parsed as TOML values (numbers, strings, arrays, inline
tables); a bare word that is not valid TOML is taken as a string. Every failure is a
:class:`ConfigError` whose message names the file or the dotted field.

Input is bounded before it is parsed: a file or an override longer than :data:`MAX_CONFIG_BYTES`,
or nested deeper than :data:`MAX_NESTING` (arrays, inline tables, dotted keys), is refused naming
the limit. ``tomllib`` recurses once per ``[``/``{`` (a few hundred levels end in RecursionError,
in whichever thread reads the file: the daemon's ``reload``), and so do ``copy.deepcopy`` and the
validation on the parsed tables.
"""

from __future__ import annotations

import copy
import re
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, ValidationError

#: the longest configuration file, and the longest ``--set`` override, read [bytes]: the shipped
#: configs are 3-5 KiB; a path of 10 000 spline waypoints written out is about 0.5 MiB
MAX_CONFIG_BYTES = 1 << 20
#: the deepest nesting of tables and arrays in a configuration: the shipped configs reach 4
#: (``paths.NAME.terms[k].amplitude``); tomllib fails near 500
MAX_NESTING = 32


class ConfigError(ValueError):
    """A configuration that cannot be loaded or does not validate (the message names the field)."""


class Frozen(BaseModel):
    """Base of every configuration model: frozen, unknown keys refused, NaN/inf refused."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)


def _excerpt(text: str, limit: int = 60) -> str:
    """``text`` for an error message: at most ``limit`` characters of it."""
    return repr(text) if len(text) <= limit else f"{text[:limit]!r}… ({len(text)} characters)"


_BARE = r"[A-Za-z0-9_-]+"
_BASIC = r'"(?:\\.|[^"\\\n])*"'
_LITERAL = r"'[^'\n]*'"
_KEY_PART = f"(?:{_BARE}|{_BASIC}|{_LITERAL})"
#: the TOML tokens that matter for nesting: comments and strings (skipped whole), dotted keys
#: (``a."b".c``: each part a table level) and brackets
_TOML_TOKENS = re.compile(
    "|".join(
        [
            r"#[^\n]*",  # a comment
            r"'{3}.*?'{3}",  # a multi-line literal string
            r'"{3}(?:\\.|[^\\])*?"{3}',  # a multi-line basic string (escapes)
            f"(?P<dotted>{_KEY_PART}(?:[ \t]*\\.[ \t]*{_KEY_PART})+)",  # a dotted key (or a float: 2 parts)
            _BASIC,
            _LITERAL,
            r"[\[\]{}]",
        ]
    ),
    re.S,
)
_DOTTED_PART = re.compile(f"{_KEY_PART}")


def toml_nesting(text: str) -> int:
    """The deepest nesting of TOML ``text``: ``[``/``{`` levels outside strings and comments, and
    the parts of a dotted key; one pass of a regular expression, no recursion (a table header
    ``[a]`` counts 1, ``[[a]]`` 2, a float 2; an unclosed string is scanned as code, which can only
    count deeper). tomllib takes time quadratic in a dotted key's parts (20 000: 35 s here)."""
    depth = deepest = 0
    for m in _TOML_TOKENS.finditer(text):
        c = m.group()
        if m.group("dotted") is not None:
            deepest = max(deepest, depth + len(_DOTTED_PART.findall(c)))
        elif c in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif c in "]}":
            depth = max(depth - 1, 0)
    return deepest


def data_nesting(data: Any) -> int:
    """The depth of nested dicts and lists in ``data`` (iterative: any depth is measured)."""
    deepest = 0
    stack: list[tuple[Any, int]] = [(data, 0)]
    while stack:
        node, depth = stack.pop()
        deepest = max(deepest, depth)
        if isinstance(node, dict):
            stack.extend((v, depth + 1) for v in node.values())
        elif isinstance(node, list):
            stack.extend((v, depth + 1) for v in node)
    return deepest


def check_nesting(data: Any, where: str) -> None:
    """ConfigError naming ``where`` when ``data`` is nested deeper than :data:`MAX_NESTING`."""
    depth = data_nesting(data)
    if depth > MAX_NESTING:
        raise ConfigError(f"{where}: tables and arrays nested {depth} deep, beyond the limit of {MAX_NESTING}")


def loads_toml(text: str, where: str) -> dict[str, Any]:
    """The TOML table of ``text``, bounded: ConfigError naming ``where`` when the text is longer than
    :data:`MAX_CONFIG_BYTES`, nested deeper than :data:`MAX_NESTING`, or not TOML."""
    size = len(text.encode("utf-8", errors="surrogatepass"))
    if size > MAX_CONFIG_BYTES:
        raise ConfigError(f"{where}: {size} bytes, beyond the limit of {MAX_CONFIG_BYTES} bytes")
    depth = toml_nesting(text)
    if depth > MAX_NESTING:
        raise ConfigError(f"{where}: tables and arrays nested {depth} deep, beyond the limit of {MAX_NESTING}")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{where}: invalid TOML: {exc}") from None
    except RecursionError:  # the scan above should have refused it first
        raise ConfigError(f"{where}: nested too deep for the TOML parser (limit {MAX_NESTING})") from None
    check_nesting(data, where)  # dotted keys nest without brackets: a.b.c… = 1
    return data


def parse_override(text: str) -> tuple[list[str], Any]:
    """``dotted.key=value`` → (key path, value): the value parsed as TOML, else a bare string."""
    if len(text.encode("utf-8", errors="surrogatepass")) > MAX_CONFIG_BYTES:
        raise ConfigError(f"override {_excerpt(text)}: longer than the limit of {MAX_CONFIG_BYTES} bytes")
    if "=" not in text:
        raise ConfigError(f"override {_excerpt(text)}: expected dotted.key=value")
    key, raw = text.split("=", 1)
    key = key.strip()
    parts = key.split(".")
    if not key or any(not p for p in parts):
        raise ConfigError(f"override {_excerpt(text)}: bad key {_excerpt(key)}")
    if len(parts) > MAX_NESTING:
        raise ConfigError(
            f"override {_excerpt(text)}: a key {len(parts)} tables deep, beyond the limit of {MAX_NESTING}"
        )
    depth = toml_nesting(raw)
    if depth > MAX_NESTING:
        raise ConfigError(
            f"override {_excerpt(text)}: tables and arrays nested {depth} deep, beyond the limit of {MAX_NESTING}"
        )
    try:
        value = tomllib.loads(f"x = {raw.strip()}")["x"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    except RecursionError:  # the scan above should have refused it first
        raise ConfigError(f"override {_excerpt(text)}: nested too deep (limit {MAX_NESTING})") from None
    check_nesting(value, f"override {_excerpt(text)}")
    return parts, value


def deep_merge(base: dict[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """``over`` merged into a copy of ``base`` (tables merge, everything else replaces)."""
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), dict):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def set_dotted(data: dict[str, Any], parts: Sequence[str], value: Any) -> None:
    """Sets ``data[a][b]… = value`` for ``parts = [a, b, …]``, creating tables on the way."""
    node = data
    for i, p in enumerate(parts[:-1]):
        nxt = node.get(p)
        if nxt is None:
            nxt = {}
            node[p] = nxt
        if not isinstance(nxt, dict):
            raise ConfigError(f"--set {'.'.join(parts)}: {'.'.join(parts[: i + 1])} is not a table")
        node = nxt
    node[parts[-1]] = value


def format_validation_error(err: ValidationError, prefix: str = "") -> str:
    """One line per problem: ``dotted.field: message (got value)``."""
    lines = []
    for e in err.errors():
        loc = ".".join(str(x) for x in e["loc"])
        msg = str(e["msg"]).removeprefix("Value error, ")
        got = f" (got {e['input']!r})" if "input" in e and not isinstance(e["input"], dict) else ""
        lines.append(f"{prefix}{loc}: {msg}{got}" if loc else f"{prefix}{msg}")
    return "; ".join(lines)


def read_toml_file(p: Path) -> dict[str, Any]:
    """The TOML table of file ``p``; every way it can fail is a ConfigError naming the file
    (longer than :data:`MAX_CONFIG_BYTES` or nested deeper than :data:`MAX_NESTING` included)."""
    try:
        with p.open("rb") as fh:
            raw = fh.read(MAX_CONFIG_BYTES + 1)  # never more: a huge file or a device is not read whole
        if len(raw) > MAX_CONFIG_BYTES:
            raise ConfigError(f"{p}: longer than the limit of {MAX_CONFIG_BYTES} bytes for a configuration file")
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{p}: not UTF-8 text: {exc}") from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read: {exc}") from None
    return loads_toml(text, str(p))
