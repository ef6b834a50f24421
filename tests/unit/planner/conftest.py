"""Shared planner fixtures: the thesis's RR path and lifted systems."""

from __future__ import annotations

import math

import pytest

from controller.planner import LiftedSystem, SinusoidPath, SinusoidTerm, thesis_system


@pytest.fixture(scope="session")
def rr_path() -> SinusoidPath:
    w = 20 * math.pi
    return SinusoidPath([0.0, 0.0], [SinusoidTerm(0, 1.0, w), SinusoidTerm(1, 1.0, w, kind="cos")])


@pytest.fixture(scope="session")
def rr_lifted() -> LiftedSystem:
    a_z, b_z = thesis_system(3e-4)
    return LiftedSystem(a_z, b_z, 0.01, 60_000)
