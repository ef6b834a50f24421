"""Generates the configuration reference: ``docs/config.md`` and the JSON Schemas of the files.

    python -m tools.config_reference --write    # regenerate
    python -m tools.config_reference --check    # exit 1 naming a stale file or a key without a description

Both the service configuration (``ebplan run --config``) and the scenario files (``ebplan sim``)
come from their pydantic models (:mod:`controller.config.reference`).
"""

from __future__ import annotations

import argparse
import difflib
import sys
from pathlib import Path

from pydantic import BaseModel

from controller.config import ServiceConfig
from controller.config.reference import json_schema, markdown, tables
from sim.scenarios.config import ScenarioConfig

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "config.md"
SERVICE_SCHEMA = ROOT / "docs" / "config.schema.json"
SCENARIO_SCHEMA = ROOT / "docs" / "scenario.schema.json"

HEADER = """# Configuration reference

Generated from the pydantic models by `python -m tools.config_reference --write`; `scripts/test`
fails when this file is stale or a key has no meaning (its field no `description=`). Every model
is strict: an unknown key, a wrong type, NaN/inf or a value out of its bounds is refused before
anything starts, naming the dotted key. Units are the field's (in its name, `dt_s`, or in brackets
at the end of its meaning).

- `ebplan run --config FILE` (and `ebplan calibrate --config FILE`) reads a **service
  configuration**; the embedded demo is `controller/config/demo.toml`.
  `ebplan config show [--config FILE] [--set key=value ...]` prints the effective configuration,
  every default filled in; `ebplan config schema` prints its JSON Schema
  ([config.schema.json](config.schema.json): point your editor's TOML schema setting at it, e.g. a
  first line `#:schema ./docs/config.schema.json` for Even Better TOML / taplo).
- `ebplan sim SCENARIO` (and `ebplan fmu build|plant|cosim SCENARIO`) reads a **scenario file**
  (`sim/scenarios/*.toml`); its schema is [scenario.schema.json](scenario.schema.json).
- `--set dotted.key=value` overrides one key (the value is TOML: `--set planner.v0=30`,
  `--set 'telemetry.listen=["tcp/127.0.0.1:7448"]'`).
"""

SERVICE_INTRO = "The file `ebplan run --config` reads (TOML). Tables may be left out where every key has a default."
SCENARIO_INTRO = (
    "A closed-loop thesis scenario of `ebplan sim` (TOML in `sim/scenarios/`); "
    "`[variants.NAME]` tables hold partial overrides selected with `--variant NAME`."
)


def generated() -> dict[Path, str]:
    """Every generated file and its text."""
    doc = "\n".join(
        [
            HEADER,
            markdown(ServiceConfig, "Service configuration (`ebplan run --config`)", SERVICE_INTRO),
            markdown(ScenarioConfig, "Scenario files (`ebplan sim SCENARIO`)", SCENARIO_INTRO),
        ]
    )
    return {
        DOC: doc.rstrip() + "\n",
        SERVICE_SCHEMA: json_schema(ServiceConfig, "ebplan service configuration (ebplan run --config)"),
        SCENARIO_SCHEMA: json_schema(ScenarioConfig, "ebplan scenario (ebplan sim)"),
    }


def stale() -> list[str]:
    """The generated files whose committed text differs (with the first differing lines)."""
    out = []
    for path, text in generated().items():
        old = path.read_text(encoding="utf-8") if path.exists() else ""
        if old != text:
            diff = list(difflib.unified_diff(old.splitlines(), text.splitlines(), lineterm="", n=0))[2:8]
            out.append(
                f"{path.relative_to(ROOT)} is stale: run python -m tools.config_reference --write\n  "
                + "\n  ".join(diff)
            )
    return out


#: keys allowed without a description (none: [drives], the last, got theirs with the driver's own models)
UNDESCRIBED_ALLOWED: tuple[str, ...] = ()


FILES: tuple[tuple[type[BaseModel], str], ...] = (
    (ServiceConfig, "service configuration"),
    (ScenarioConfig, "scenario file"),
)


def undescribed(files: tuple[tuple[type[BaseModel], str], ...] = FILES) -> list[str]:
    """The keys whose field has no ``description=`` (docs/config.md: no meaning), but
    :data:`UNDESCRIBED_ALLOWED`'s."""
    out = []
    for model, what in files:
        seen = set()
        for _, _, rows in tables(model):
            for r in rows:
                allowed = any(r.key == k or r.key.startswith((f"{k}.", f"{k}[")) for k in UNDESCRIBED_ALLOWED)
                if not r.description and not allowed and r.key not in seen:
                    seen.add(r.key)
                    out.append(f"{what}: {r.key} has no description (give its Field a description=)")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tools.config_reference", description=__doc__)
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--write", action="store_true", help="regenerate the files")
    mode.add_argument(
        "--check", action="store_true", help="fail if a committed file is stale or a key has no description"
    )
    args = ap.parse_args(argv)
    if args.write:
        for path, text in generated().items():
            path.write_text(text, encoding="utf-8")
            print(f"wrote {path.relative_to(ROOT)}")
        return 0
    problems = undescribed() + stale()
    for p in problems:
        print(p, file=sys.stderr)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
