"""``ebplan fmu cosim``: the FMU is checked against the scenario before anything is simulated, and
every co-simulation is bounded in simulated and in wall time."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from controller.cli import main
from fmu.build import planner_for
from fmu.check import FmuCheckError, check_planner_fmu

pytestmark = pytest.mark.fmu
ROOT = Path(__file__).resolve().parents[2]


def rewritten(
    src: Path, dst: Path, name: str, edit: bytes | None = None, text_edit: tuple[str, str] | None = None
) -> Path:
    """A copy of the FMU ``src`` with member ``name`` replaced by ``edit`` or one text substitution."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item)
            if item.filename == name:
                if edit is not None:
                    data = edit
                elif text_edit is not None:
                    old, new = text_edit
                    assert old.encode() in data
                    data = data.replace(old.encode(), new.encode(), 1)
            zout.writestr(item, data)
    return dst


def test_an_fmu_of_another_scenario_is_refused_naming_what_differs(rr_fmu: Path, tmp_path: Path) -> None:
    """An rr-planar FMU against tetis-joint ran > 9 min at 100 % CPU with no output (issue 23).
    Now: exit 2 before any step, one line naming the differences, nothing written. The bound
    here is a hang guard; the < 5 s figure is measured on the command line (the report)."""
    out = tmp_path / "out"
    t0 = time.monotonic()
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "controller.cli",
            "fmu",
            "cosim",
            "tetis-joint",
            "--fmu",
            str(rr_fmu),
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
        check=False,
    )
    elapsed = time.monotonic() - t0
    assert proc.returncode == 2, proc.stderr
    assert elapsed < 60
    (line,) = proc.stderr.strip().splitlines()
    assert line.startswith(f"ebplan fmu cosim: {rr_fmu} does not hold the planner of scenario tetis-joint")
    assert "dim 2 (scenario 4)" in line
    assert "table path.f64 of" in line
    assert "ebplan fmu build tetis-joint" in line
    assert proc.stdout == ""
    assert not out.exists()


def test_the_check_names_a_parameter_and_accepts_the_same_build(rr_fmu: Path) -> None:
    same = check_planner_fmu(rr_fmu, planner_for("rr-planar"))
    assert same.matches
    assert same.same_build  # this install's sources: the GUID ebplan fmu build gives it
    other_v0 = check_planner_fmu(rr_fmu, planner_for("rr-planar", v0=10.0))
    assert other_v0.differences == ("v0 200.0 (scenario 10.0)",)
    newton = check_planner_fmu(rr_fmu, planner_for("rr-planar", update="newton"))
    assert {d.split()[0] for d in newton.differences} == {"update_rule", "mu"}


def test_a_changed_table_is_named(rr_fmu: Path, tmp_path: Path) -> None:
    with zipfile.ZipFile(rr_fmu) as zf:
        path = np.frombuffer(zf.read("resources/path.f64"), "<f8").copy()
    path[7] += 1e-3
    fmu = rewritten(rr_fmu, tmp_path / "edited.fmu", "resources/path.f64", edit=path.astype("<f8").tobytes())
    check = check_planner_fmu(fmu, planner_for("rr-planar"))
    assert check.differences == ("table path.f64 differs by up to 0.001",)


def test_same_tables_from_other_sources_match_but_are_not_the_same_build(rr_fmu: Path, tmp_path: Path) -> None:
    with zipfile.ZipFile(rr_fmu) as zf:
        xml = zf.read("modelDescription.xml").decode()
    guid = xml.split('guid="', 1)[1].split('"', 1)[0]
    other = "{00000000-0000-4000-8000-000000000000}"
    fmu = rewritten(rr_fmu, tmp_path / "older.fmu", "modelDescription.xml", text_edit=(guid, other))
    check = check_planner_fmu(fmu, planner_for("rr-planar"))
    assert check.matches
    assert not check.same_build
    assert (check.guid, check.expected_guid) == (other, guid)


def test_a_file_that_is_not_a_planner_fmu_is_named(tmp_path: Path, rr_fmu: Path) -> None:
    text = tmp_path / "notes.fmu"
    text.write_text("not a zip\n")
    with pytest.raises(FmuCheckError, match="not an FMU"):
        check_planner_fmu(text, planner_for("rr-planar"))
    with pytest.raises(FmuCheckError, match="no such file"):
        check_planner_fmu(tmp_path / "missing.fmu", planner_for("rr-planar"))
    bare = tmp_path / "bare.fmu"
    shutil.copy(rr_fmu, bare)
    with zipfile.ZipFile(bare, "w") as zf:
        zf.writestr("modelDescription.xml", '<fmiModelDescription guid="{x}"/>')
    with pytest.raises(FmuCheckError, match=r"no resources/params\.txt"):
        check_planner_fmu(bare, planner_for("rr-planar"))


def test_the_simulated_time_bound_ends_an_unfinished_run(
    rr_fmu: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """run.max_time_s bounds the co-simulation as it bounds ebplan sim: 2 s of rr-planar's ~95 s."""
    out = tmp_path / "out"
    rc = main(["fmu", "cosim", "rr-planar", "--set", "run.max_time_s=2", "--fmu", str(rr_fmu), "--out", str(out)])
    assert rc == 1
    err = capsys.readouterr().err
    assert "at most 200 ticks (run.max_time_s = 2 s of simulated time)" in err
    assert err.strip().splitlines()[-1] == (
        "ebplan fmu cosim: not finished at run.max_time_s = 2 s of simulated time (200 ticks)"
    )
    summary = json.loads((out / "summary.json").read_text())
    assert (summary["ended_by"], summary["ticks"], summary["finished"]) == ("max_ticks", 200, False)
    assert len((out / "trace.csv").read_text().splitlines()) == 201


def test_the_wall_time_bound_ends_a_run_with_its_trace(
    rr_fmu: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """At a budget of 1 (of 2e5) rr-planar crawls: 0.3 s of wall time end it, trace and summary
    written, exit 1; the progress line says where it was."""
    out = tmp_path / "out"
    rc = main(
        ["fmu", "cosim", "rr-planar", "--budget", "1", "--max-wall-s", "0.3", "--fmu", str(rr_fmu), "--out", str(out)]
    )
    assert rc == 1
    err = capsys.readouterr().err
    assert "fmu cosim: t = " in err
    assert " s wall of 0.3)" in err
    assert "not finished within --max-wall-s 0.3 s of wall time" in err.strip().splitlines()[-1]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ended_by"] == "wall_time"
    assert not summary["finished"]
    assert 0.3 <= summary["wall_s"] < 5.0  # the clock is read every 64 ticks (~10 ms of stepping here)
    rows = (out / "trace.csv").read_text().splitlines()
    assert len(rows) - 1 == summary["ticks"] > 0
