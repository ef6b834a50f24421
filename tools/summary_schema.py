"""Generates the JSON Schema of ``summary.json`` (every run record): ``docs/summary.schema.json``.

    python -m tools.summary_schema --write    # regenerate
    python -m tools.summary_schema --check    # exit 1 naming the stale file (scripts/test runs it)

The schema comes from the pydantic models of :mod:`controller.service.summary`.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from controller.service.summary import SCHEMA_FILE, schema_text


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tools.summary_schema", description="docs/summary.schema.json")
    group = ap.add_mutually_exclusive_group(required=True)
    group.add_argument("--write", action="store_true", help=f"regenerate {SCHEMA_FILE.name}")
    group.add_argument("--check", action="store_true", help="exit 1 when the file is stale")
    args = ap.parse_args(argv)
    text = schema_text()
    if args.write:
        SCHEMA_FILE.write_text(text, encoding="utf-8")
        return 0
    if not SCHEMA_FILE.is_file() or SCHEMA_FILE.read_text(encoding="utf-8") != text:
        sys.stderr.write(f"{SCHEMA_FILE} is stale: python -m tools.summary_schema --write\n")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
