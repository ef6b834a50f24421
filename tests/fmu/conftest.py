"""Fixtures of the FMU tests: the planner FMUs are built once per session."""

from __future__ import annotations

from pathlib import Path

import pytest

from fmu.build import build_fmu, meter_for, planner_for


@pytest.fixture(scope="session")
def rr_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The rr-planar planner FMU (thesis §4.3.1 defaults: fixed-gain, μ = 1e-5, per-sample)."""
    out = tmp_path_factory.mktemp("fmu") / "rr_planar.fmu"
    return build_fmu(planner_for("rr-planar"), out, model_name="RRPlanar", budget0=meter_for("rr-planar").budget0)


@pytest.fixture(scope="session")
def one_joint_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("fmu") / "one_joint.fmu"
    return build_fmu(planner_for("one-joint"), out, model_name="OneJoint", budget0=meter_for("one-joint").budget0)
