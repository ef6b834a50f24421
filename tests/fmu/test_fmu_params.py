"""The FMU's resources/params.txt holds exactly the keys of layout.py, and the FMU's loader (which
iterates the generated ebp_params_keys.h) refuses anything else, naming the key."""

from __future__ import annotations

import zipfile
from collections.abc import Callable
from pathlib import Path

import pytest

from controller.planner.layout import LAYOUT
from fmu.cosim import PlannerFmu

pytestmark = pytest.mark.fmu


def _params(fmu: Path) -> list[str]:
    with zipfile.ZipFile(fmu) as zf:
        return zf.read("resources/params.txt").decode().splitlines()


def _with_params(fmu: Path, out: Path, edit: Callable[[list[str]], list[str]]) -> Path:
    """A copy of ``fmu`` with its params.txt lines passed through ``edit`` (nothing rebuilt)."""
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(out, "w", zipfile.ZIP_STORED) as dst:  # stored: fast
        for item in src.infolist():
            data = src.read(item.filename)
            if item.filename == "resources/params.txt":
                data = ("\n".join(edit(data.decode().splitlines())) + "\n").encode()
            dst.writestr(item.filename, data)
    return out


def _instantiation_errors(fmu: Path) -> list[str]:
    logs: list[str] = []
    with pytest.raises(Exception, match="Failed to instantiate"):  # FMPy raises a bare Exception
        PlannerFmu(fmu, log=lambda status, category, message: logs.append(message))
    return logs


def test_params_txt_holds_exactly_the_layout_keys(rr_fmu: Path, one_joint_fmu: Path) -> None:
    want = [k.key for k in LAYOUT.param_keys()] + [k.name for k in LAYOUT.meta_keys()]
    for fmu in (rr_fmu, one_joint_fmu):
        keys = [line.split()[0] for line in _params(fmu) if line and not line.startswith("#")]
        assert keys == want


def test_an_unknown_key_is_rejected_naming_it(rr_fmu: Path, tmp_path: Path) -> None:
    bad = _with_params(rr_fmu, tmp_path / "unknown.fmu", lambda lines: [*lines, "joint_limit_qd0 0x1p+0"])
    logs = _instantiation_errors(bad)
    assert any("unknown key joint_limit_qd0" in m for m in logs), logs
    with PlannerFmu(rr_fmu) as ok:  # the untouched FMU still loads
        assert ok.dim == 2


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda lines: [ln for ln in lines if not ln.startswith("armijo_sigma ")], "missing key armijo_sigma"),
        (lambda lines: [*lines, next(ln for ln in lines if ln.startswith("mu "))], "key mu given twice"),
        (
            lambda lines: [ln.replace("0x", "0y") if ln.startswith("dt ") else ln for ln in lines],
            "cannot parse value 0y",
        ),
        (lambda lines: [("grid_n 2.5" if ln.startswith("grid_n ") else ln) for ln in lines], "value 2.5 of grid_n"),
        (
            lambda lines: [("kernel_version 1" if ln.startswith("kernel_version ") else ln) for ln in lines],
            "kernel_version 1 does not match",
        ),
        (lambda lines: [("has_dyn 1" if ln.startswith("has_dyn ") else ln) for ln in lines], "dyn.f64"),
    ],
    ids=["missing", "repeated", "bad-double", "bad-int", "version", "table-absent"],
)
def test_a_bad_params_txt_is_rejected_naming_the_key(
    rr_fmu: Path, tmp_path: Path, edit: Callable[[list[str]], list[str]], message: str
) -> None:
    logs = _instantiation_errors(_with_params(rr_fmu, tmp_path / "bad.fmu", edit))
    assert any(message in m for m in logs), logs
