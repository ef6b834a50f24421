"""The wheel (scripts/build-wheel) carries all the code and package data, and the lock files pin
exactly what pyproject.toml asks for. The wheel installed and run: scripts/check-wheel (CI)."""

from __future__ import annotations

import email.parser
import os
import re
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parents[2]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
PACKAGES = ("controller", "drivers", "sim", "fmu", "tools")
LOCKS = ROOT / "requirements"


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> zipfile.ZipFile:
    """Built once (2-4 s) with this environment's setuptools (dev.lock's, as build.lock's)."""
    out = tmp_path_factory.mktemp("dist")
    proc = subprocess.run(
        [str(ROOT / "scripts" / "build-wheel"), str(out)],
        capture_output=True,
        text=True,
        check=False,
        env=dict(os.environ, BUILD_PYTHON=sys.executable),
    )
    assert proc.returncode == 0, proc.stderr
    return zipfile.ZipFile(proc.stdout.strip().splitlines()[-1])


def source_files() -> set[str]:
    """Every file of the packages that an installed ebplan reads: code and package data (not the
    build products, not the packages' README)."""
    out = set()
    for top in PACKAGES:
        for p in (ROOT / top).rglob("*"):
            rel = p.relative_to(ROOT).as_posix()
            if (
                p.is_file()
                and "__pycache__" not in p.parts
                and not p.name.endswith((".so", ".src-digest", ".pyc"))
                and p.name != "README.md"
            ):
                out.add(rel)
    return out


def test_wheel_has_every_module_and_data_file(wheel: zipfile.ZipFile) -> None:
    names = set(wheel.namelist())
    missing = sorted(source_files() - names)
    assert missing == []
    for must in (
        "controller/config/demo.toml",
        "controller/planner/kernel.c",
        "controller/planner/kernel.h",
        "fmu/c/fmi2_common.c",
        "fmu/c/fmu_model.h",
        "fmu/c/planner_model.c",
        "fmu/c/plant_model.c",
        "fmu/c/fmi2Functions.h",
        "fmu/c/fmi2FunctionTypes.h",
        "fmu/c/fmi2TypesPlatform.h",
        "sim/scenarios/rr-planar.toml",
        "controller/robot/urdf/tetis.urdf",
    ):
        assert must in names


def test_wheel_has_the_prebuilt_kernel_with_its_source_digest(wheel: zipfile.ZipFile) -> None:
    from controller.planner import _binding

    libs = [n for n in wheel.namelist() if re.fullmatch(r"controller/planner/_ebplan_kernel\..*\.so", n)]
    assert len(libs) == 1
    assert wheel.read(libs[0] + ".src-digest").decode().strip() == _binding.source_digest()


def test_wheel_has_nothing_else(wheel: zipfile.ZipFile) -> None:
    tops = {n.split("/")[0] for n in wheel.namelist()}
    assert tops == {*PACKAGES, "ebplan-0.1.0.dist-info"}
    assert not [n for n in wheel.namelist() if "__pycache__" in n or n.startswith("tests/")]


def test_wheel_metadata_runtime_dependencies_and_extras(wheel: zipfile.ZipFile) -> None:
    meta = email.parser.Parser().parsestr(wheel.read("ebplan-0.1.0.dist-info/METADATA").decode())
    reqs = [Requirement(r) for r in meta.get_all("Requires-Dist") or []]
    runtime = {canonicalize_name(r.name) for r in reqs if r.marker is None}
    assert runtime == {"numpy", "scipy", "pydantic", "pin", "python-can", "canopen", "eclipse-zenoh", "mcap"}
    assert set(meta.get_all("Provides-Extra") or []) == {"plot", "fmu", "bench", "view", "dev"}
    entry = wheel.read("ebplan-0.1.0.dist-info/entry_points.txt").decode()
    assert "ebplan = controller.cli:main" in entry


# ---- lock files ---------------------------------------------------------------------------


def pins(lock: str) -> dict[str, tuple[str, str | None, int]]:
    """name -> (version, marker, number of hashes) of every requirement of a lock file."""
    out: dict[str, tuple[str, str | None, int]] = {}
    text = (LOCKS / lock).read_text()
    for block in re.split(r"\n(?=[a-z0-9])", text.split("\n", 1)[1]):
        head = block.split("\\", 1)[0].strip()
        if not head or head.startswith("#"):
            continue
        req = Requirement(head)
        (spec,) = req.specifier
        assert spec.operator == "==", head
        key = f"{canonicalize_name(req.name)}{'' if req.marker is None else ' ; ' + str(req.marker)}"
        out[key] = (spec.version, None if req.marker is None else str(req.marker), block.count("--hash=sha256:"))
    return out


@pytest.mark.parametrize("lock", ["runtime.lock", "dev.lock", "build.lock"])
def test_locks_pin_everything_with_hashes_and_say_how_to_regenerate(lock: str) -> None:
    got = pins(lock)
    assert got
    assert all(n >= 1 for _, _, n in got.values())
    head = (LOCKS / lock).read_text().splitlines()[:3]
    assert "./scripts/lock" in head[0]
    assert head[2].strip().startswith("#    uv pip compile --generate-hashes --universal --python-version 3.11")
    assert head[2].strip().endswith(f"-o requirements/{lock}")


def test_runtime_and_build_locks_are_dev_lock_versions() -> None:
    """What the robot runs (runtime.lock) is what the tests ran against (dev.lock)."""
    dev = pins("dev.lock")
    for lock in ("runtime.lock", "build.lock"):
        for key, (version, _, _) in pins(lock).items():
            assert key in dev, (lock, key)
            assert dev[key][0] == version, (lock, key, version, dev[key][0])


def satisfied(lock: str, requirement: str) -> bool:
    req = Requirement(requirement)
    return any(
        key.split(" ; ")[0] == canonicalize_name(req.name) and req.specifier.contains(version)
        for key, (version, _, _) in pins(lock).items()
    )


def test_locks_are_current_with_pyproject() -> None:
    """Every requirement of pyproject.toml is pinned, within its range (else: ./scripts/lock)."""
    project = PYPROJECT["project"]
    runtime = {k.split(" ; ")[0] for k in pins("runtime.lock")}
    for requirement in project["dependencies"]:
        assert satisfied("runtime.lock", requirement), requirement
    for extra, reqs in project["optional-dependencies"].items():
        for requirement in reqs:
            if not requirement.startswith("ebplan["):
                assert satisfied("dev.lock", requirement), (extra, requirement)
    for requirement in PYPROJECT["build-system"]["requires"]:
        assert satisfied("build.lock", requirement), requirement
    assert not runtime & {"matplotlib", "fmpy", "cvxpy", "toppra", "clarabel", "pytest", "setuptools", "uv"}
