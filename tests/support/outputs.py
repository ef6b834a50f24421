"""Reading a run's outputs strictly: JSON without NaN/Infinity, run directories by their link."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any


def _no_constant(name: str) -> Any:
    raise ValueError(f"not strict JSON: {name}")


def strict_json(path: Path) -> dict[str, Any]:
    """``path`` parsed as RFC 8259 JSON (``NaN``, ``Infinity`` refused); an object."""
    data = json.loads(path.read_text(encoding="utf-8"), parse_constant=_no_constant)
    assert isinstance(data, dict), path
    return data


def csv_rows(path: Path) -> int:
    """Data rows of a trace.csv (every line newline-terminated)."""
    text = path.read_text()
    assert text.endswith("\n"), f"{path} ends in a partial line"
    return text.count("\n") - 1


def run_summary(path: Path) -> dict[str, Any]:
    """A run record's ``summary.json``: strict JSON, valid against the one generated schema
    (``docs/summary.schema.json``), its budget figures consistent with each other."""
    import math

    import jsonschema

    from controller.service.summary import SCHEMA_FILE

    summary = strict_json(path)
    jsonschema.validate(summary, json.loads(SCHEMA_FILE.read_text(encoding="utf-8")))
    initial, left, fraction = summary["budget_initial"], summary["budget_left"], summary["budget_left_fraction"]
    if left is None:
        assert fraction is None, summary
    else:
        assert math.isclose(left / initial, fraction, rel_tol=1e-12, abs_tol=1e-15), summary
        # the same figures in planner units: the source's over measured_per_model
        per = 1.0 if summary["kind"] == "sim" else summary["measured_per_model"]
        assert math.isclose(summary["budget_left_planner_units"] * per, left, rel_tol=1e-12, abs_tol=1e-12)
    return summary
