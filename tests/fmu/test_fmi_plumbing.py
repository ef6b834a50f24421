"""The FMI plumbing is written once (fmu/c/fmi2_common.c) and the variables once (fmu/variables.py):
every fmi2* entry point is defined in one C file, the binary's fmu_variables.h and the
modelDescription.xml of each FMU carry the same variables, and the setters check that table."""

from __future__ import annotations

import re
import shutil
import subprocess
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

from fmu.binary import C_DIR
from fmu.cosim import Fmu2, PlannerFmu
from fmu.plant import build_plant_fmu

pytestmark = pytest.mark.fmu

#: a function definition ``fmi2Status fmi2X(`` or one written through a macro, ``GETTER(fmi2X, ...``
DEFINITION = re.compile(r"^(?:[A-Za-z_][\w \*]*\b|[A-Z]+\()(fmi2[A-Z]\w*)\s*[(,]", re.MULTILINE)


def test_every_fmi2_entry_point_is_defined_in_one_file() -> None:
    where: dict[str, list[str]] = {}
    for c in sorted(C_DIR.glob("*.c")):
        for name in DEFINITION.findall(c.read_text()):
            where.setdefault(name, []).append(c.name)
    assert where, "no fmi2 definitions found"
    assert {n: files for n, files in where.items() if files != ["fmi2_common.c"]} == {}
    assert len(where) == 34  # the 25 common and 9 Co-Simulation functions of FMI 2.0


@pytest.mark.skipif(shutil.which("nm") is None, reason="no nm")
def test_the_binary_exports_the_fmi2_functions_only(rr_fmu: Path, tmp_path: Path) -> None:
    with zipfile.ZipFile(rr_fmu) as zf:
        so = tmp_path / "planner.so"
        so.write_bytes(zf.read("binaries/linux64/RRPlanar.so"))
    nm = subprocess.run(["nm", "-D", "--defined-only", str(so)], capture_output=True, text=True, check=True)
    exported = {line.split()[-1] for line in nm.stdout.splitlines() if line.split()[-2:-1] == ["T"]}
    assert len(exported) == 34
    assert all(name.startswith("fmi2") for name in exported), exported  # no model_*, ebp_*, fmu_log


def table_of(fmu_path: Path) -> tuple[dict[int, tuple[str, str, str, str]], dict[int, tuple[str, str, str, str]]]:
    """(vr -> name, type, causality, variability) of fmu_variables.h and of modelDescription.xml."""
    with zipfile.ZipFile(fmu_path) as zf:
        header = zf.read("sources/fmu_variables.h").decode()
        md = ET.fromstring(zf.read("modelDescription.xml"))
    kinds = {"FMU_REAL": "Real", "FMU_INTEGER": "Integer", "FMU_BOOLEAN": "Boolean"}
    from_header = {
        int(vr): (name, kinds[t], c.removeprefix("FMU_").lower(), v.removeprefix("FMU_").lower())
        for vr, t, c, v, name in re.findall(r"X\((\d+), (\w+), (\w+), (\w+), \"([^\"]+)\"", header)
    }
    from_xml = {
        int(sv.get("valueReference", "-1")): (
            sv.get("name", ""),
            next(iter(sv)).tag,
            sv.get("causality", ""),
            sv.get("variability", ""),
        )
        for sv in md.iter("ScalarVariable")
    }
    return from_header, from_xml


def test_the_header_and_the_model_description_hold_the_same_variables(rr_fmu: Path, tmp_path: Path) -> None:
    plant = build_plant_fmu([0.0, 1.0], tmp_path / "plant.fmu")
    for fmu in (rr_fmu, plant):
        header, xml = table_of(fmu)
        assert len(xml) > 20
        assert header == xml


def test_the_setters_check_the_variable_table(rr_fmu: Path, tmp_path: Path) -> None:
    logs: list[str] = []
    with PlannerFmu(rr_fmu, log=lambda st, cat, msg: logs.append(msg)) as fmu:
        with pytest.raises(FMICallException):
            fmu.raw.setReal([fmu.vr("s")], [0.5])  # an output
        with pytest.raises(FMICallException):
            fmu.raw.setReal([fmu.vr("update_rule")], [1.0])  # an Integer
        with pytest.raises(FMICallException):
            fmu.set("derivative", 2)  # outside the enumeration
        assert fmu.get("derivative") == 0
        fmu.set("budget", 1.0)  # an input, at any time
    assert any("s (value reference 40) is not settable" in m for m in logs), logs
    assert any("update_rule (value reference 10) is a Integer variable" in m for m in logs), logs
    assert any("derivative = 2 is outside its range [0, 1]" in m for m in logs), logs
    plant = build_plant_fmu([0.0], tmp_path / "plant.fmu")
    with Fmu2(plant, log=lambda st, cat, msg: logs.append(msg)) as p:
        with pytest.raises(FMICallException):
            p.set("J", 2.0)  # fixed: before initialization only
        p.set("q_d[1]", 0.25)
        p.raw.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.01)
        assert np.isfinite(p.get("q[1]"))
    assert any("J cannot be set in this state" in m for m in logs), logs
