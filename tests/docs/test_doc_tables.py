"""The tables and figures of the docs that can drift from the program, held to it: the trace
columns (``TraceSchema``), the exit codes (``ExitCode``, the unit's restart policy, the commands'
``--help``), the telemetry streams' fields and the status states (``controller.telemetry``,
``controller/daemon/states.py``), the configuration table's keys (the pydantic models), the
unit's exposure score, and every file the docs name. (The daemon's transition and command tables
are held by tests/unit/daemon/test_daemon_pure.py.)"""

from __future__ import annotations

import ast
import fnmatch
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SERVICE = ROOT / "docs" / "service.md"
UNIT = ROOT / "deploy" / "ebplan.service"
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def table_rows(text: str, header: str) -> list[list[str]]:
    """The cells of each row of the Markdown table whose header row starts with ``header``."""
    lines = text.splitlines()
    start = next(k for k, line in enumerate(lines) if line.startswith(header))
    rows = []
    for line in lines[start + 2 :]:
        if not line.startswith("|"):
            break
        cells = re.split(r"(?<!\\)\|", line.strip())[1:-1]
        rows.append([c.strip() for c in cells])
    return rows


def section(text: str, title: str) -> str:
    """The text of the section ``title`` up to the next heading of the same or a higher level."""
    level = len(title) - len(title.lstrip("#"))
    start = text.index(title + "\n")
    rest = text[start + len(title) :]
    m = re.search(rf"^#{{1,{level}}} ", rest, re.M)
    return rest[: m.start()] if m else rest


# ---- the trace columns -----------------------------------------------------------------------


def test_the_trace_columns_are_the_schemas() -> None:
    from controller.trace.schema import CORE, JOINT, TASK, reference_table

    text = SERVICE.read_text()
    assert reference_table() in text, "docs/service.md: paste controller.trace.schema.reference_table()"
    intro = section(text, "### Trace columns")
    assert f"the first {len(CORE)}" in intro
    assert f"the {len(JOINT)} of each joint" in intro
    assert f"the {len(TASK)} of each task component" in intro


# ---- exit codes ------------------------------------------------------------------------------


def _restart_prevented() -> set[int]:
    m = re.search(r"^RestartPreventExitStatus=(.+)$", UNIT.read_text(), re.M)
    assert m
    return {int(x) for x in m.group(1).split()}


def test_the_exit_codes_are_the_programs() -> None:
    from controller.commands.service import RUN_EXIT_CODES
    from controller.daemon.entry import EXIT_CODES as SERVE_EXIT_CODES
    from controller.service.results import ExitCode

    rows = table_rows(SERVICE.read_text(), "| code | `ExitCode` |")
    assert [(int(r[0]), r[1].strip("`")) for r in rows] == [(int(e), e.name) for e in ExitCode]
    serve = {int(r[0]) for r in rows if r[3] != "—"}
    assert serve == {int(c) for c in re.findall(r"^\s+(\d)\s", SERVE_EXIT_CODES, re.M)}  # ebplan serve --help
    assert {int(c) for c in re.findall(r"^\s+(\d)\s", RUN_EXIT_CODES, re.M)} == {int(e) for e in ExitCode}
    not_restarted = {int(r[0]) for r in rows if r[4].startswith("not restarted")}
    restarted = {int(r[0]) for r in rows if r[4].startswith("restarted")}
    assert not_restarted == {0} | _restart_prevented()  # Restart=on-failure: a clean exit is not restarted
    assert restarted == serve - not_restarted
    assert re.search(r"^Restart=on-failure$", UNIT.read_text(), re.M)


# ---- telemetry: the streams' fields and the status states -------------------------------------


def _backticked_fields(cell: str) -> list[str]:
    return [f.strip() for part in re.findall(r"`([^`]*)`", cell) for f in part.split(",")]


def _run_status_states() -> set[str]:
    """The states ``ebplan run`` publishes: the string literals its ``publish_status`` calls pass."""
    states: set[str] = set()
    for path in (ROOT / "controller" / "service").glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call) and getattr(node.func, "attr", "") == "publish_status" and len(node.args) > 1:
                states |= {
                    c.value for c in ast.walk(node.args[1]) if isinstance(c, ast.Constant) and isinstance(c.value, str)
                }
    return states


def test_the_telemetry_table_has_the_streams_fields_and_states() -> None:
    from controller.daemon.states import State
    from controller.streams import FIELDS, SCHEMAS  # the streams' records

    rows = {r[0].strip("`"): r for r in table_rows(SERVICE.read_text(), "| key | schema | fields |")}
    for key, schema, fields in zip(("…/planner", "…/joints", "…/status"), SCHEMAS, FIELDS, strict=True):
        assert rows[key][1] == f"`{schema}`", key
        named = list(dict.fromkeys(_backticked_fields(rows[key][2])))  # in order, each once
        assert [f for f in named if f in fields] == list(fields), key
    status = rows["…/status"][2]
    daemon = re.search(r"`state` is the daemon's \(([^:]*):", status)
    assert daemon, status
    assert [s.strip().strip("`") for s in daemon.group(1).split(",")] == [s.value for s in State]
    run = re.search(r"from `ebplan run`, ([^|]*)$", status)
    assert run, status
    assert {s.strip().strip("`") for s in run.group(1).split(",")} == _run_status_states()


def test_the_state_reply_lists_the_models_fields() -> None:
    from controller.daemon.protocol import StateReply

    text = " ".join(SERVICE.read_text().split())
    m = re.search(r"- state \(`<prefix>/state`.*?`state.schema.json`\): (.*?)\.\s+[A-Z]", text)
    assert m
    named = re.findall(r"`([a-z_]+)`", _outside_parentheses(m.group(1)))
    assert named == [name for name in StateReply.model_fields if name != "schema_"]


# ---- the configuration table's keys -----------------------------------------------------------


def _outside_parentheses(text: str) -> str:
    out, depth = [], 0
    for ch in text:
        depth += ch == "("
        if depth == 0:
            out.append(ch)
        depth -= ch == ")" and depth > 0
    return "".join(out)


def test_the_configuration_table_names_keys_that_exist() -> None:
    """service.md's table named `budget.calibration_ratio`, a key gone since measured_per_model."""
    from controller.config import ServiceConfig

    rows = table_rows(SERVICE.read_text(), "| table | what | key fields |")
    assert len(rows) >= 10
    missing = []
    for table, _, keys in rows:
        name = table.strip("`[]")
        model = ServiceConfig.model_fields[name].annotation
        fields = set(getattr(model, "model_fields", {}))
        missing += [
            f"[{name}] {key}"
            for key in re.findall(r"`([a-z][a-z0-9_*]*)`", _outside_parentheses(keys))
            if not any(fnmatch.fnmatchcase(f, key) for f in fields)
        ]
    assert missing == []


# ---- the unit's exposure -----------------------------------------------------------------------


def test_the_exposure_figure_is_the_units() -> None:
    """The figure service.md and the unit's comment give is what systemd-analyze says of the unit
    (here: systemd 252); service.md said 1.8, the unit 1.3."""
    doc = re.search(r"exposure \*\*([0-9.]+) \(OK\)\*\*", SERVICE.read_text())
    unit = re.search(r"exposure ([0-9.]+);", UNIT.read_text())
    assert doc
    assert unit
    assert doc.group(1) == unit.group(1)
    analyze = shutil.which("systemd-analyze")
    if analyze is None:
        pytest.skip("systemd-analyze not installed: the figures agree with each other only")
    rendered = Path(os.environ.get("TMPDIR", "/tmp")) / f"ebplan-exposure-{os.getpid()}.service"
    rendered.write_text(UNIT.read_text().replace("/opt/ebplan/current/bin/python", sys.executable))
    try:
        proc = subprocess.run([analyze, "security", "--offline=yes", str(rendered)], capture_output=True, text=True)
    finally:
        rendered.unlink()
    measured = re.search(r"Overall exposure level for \S+: ([0-9.]+)", proc.stdout + proc.stderr)
    assert measured, proc.stdout + proc.stderr
    assert measured.group(1) == doc.group(1), "re-measure and update docs/service.md and the unit's comment"


# ---- files the docs name -----------------------------------------------------------------------

#: a repository path as the docs write it (a folder, a file, a glob), and the roots it starts at
PATH = re.compile(r"\b((?:controller|drivers|sim|fmu|tools|tests|deploy|scripts|docs|requirements)/[A-Za-z0-9_./*-]+)")


def _exists(ref: str) -> bool:
    ref = ref.rstrip(".,:;)").split("::", 1)[0]
    if any(ch in ref for ch in "*?"):
        return bool(list(ROOT.glob(ref)))
    p = ROOT / ref
    return p.exists() or p.with_suffix(".py").exists()  # a module named by its dotted place


def test_the_files_the_docs_name_exist() -> None:
    """docs named controller/tracefile.py (now controller/trace/file.py), sim/scenarios/energy_table.py
    (tools/) and a test by its function name only."""
    missing = []
    for doc in DOCS:
        for n, line in enumerate(doc.read_text(encoding="utf-8").splitlines(), 1):
            for m in PATH.finditer(line):
                if m.start() > 0 and line[m.start() - 1] in "/.~":  # /opt/ebplan/…, .venv/…, ~/…
                    continue
                if not _exists(m.group(1)):
                    missing.append(f"{doc.name}:{n}: {m.group(1)}")
    assert missing == []
