from __future__ import annotations

import math

import numpy as np
import pytest

from controller.planner import (
    FourierPath,
    LiftedSystem,
    LinePath,
    PathError,
    Planner,
    PlannerParams,
    SinusoidPath,
    SinusoidTerm,
    SplinePath,
    thesis_system,
)
from controller.planner.paths import GeometricPath

TETIS_FOURIER = FourierPath(
    a0=[0.0, -0.8746, 1.804, -0.9298],
    a=[[0, 0], [0.1957, 0.003245], [0.07579, -0.007746], [-0.2717, 0.004388]],
    b=[[0, 0], [0.1441, -0.02521], [-0.3625, -0.003591], [0.2181, 0.02882]],
    omega=4 * math.pi,
)
STAR_LIKE = SinusoidPath(
    [500.0, 57.0, -67.0, 0.0],
    [
        SinusoidTerm(0, 75, 2 * math.pi),
        SinusoidTerm(0, 75, 4 * math.pi),
        SinusoidTerm(2, 75, 2 * math.pi, kind="cos"),
        SinusoidTerm(2, 75, 4 * math.pi, kind="cos"),
    ],
    space="task",
)
PATHS: dict[str, GeometricPath] = {
    "rr-circle": SinusoidPath([0, 0], [SinusoidTerm(0, 1, 20 * math.pi), SinusoidTerm(1, 1, 20 * math.pi, kind="cos")]),
    "tetis-fourier": TETIS_FOURIER,
    "task-sinusoid": STAR_LIKE,
    "line": LinePath([0.0, 1.0], [2.0, -1.0]),
    "spline": SplinePath([[0, 0], [0.5, 1.0], [1.5, 0.5], [2.0, 2.0], [2.5, 1.0]]),
}


@pytest.mark.parametrize("name", sorted(PATHS))
def test_derivatives_match_finite_differences(name: str) -> None:
    path = PATHS[name]
    s = np.linspace(0.05, 0.95, 37)
    h = 1e-6
    vals = path.values(s, order=3)
    plus, minus = path.values(s + h, order=3), path.values(s - h, order=3)
    scale = np.max(np.abs(vals), axis=1, keepdims=True) + 1.0
    for k in range(3):
        fd = (plus[k] - minus[k]) / (2 * h)
        assert np.max(np.abs(fd - vals[k + 1]) / scale[k + 1]) < 1e-5, f"derivative {k + 1}"


@pytest.mark.parametrize("name", sorted(PATHS))
def test_tabulated_path_matches_the_analytic_one(name: str) -> None:
    path = PATHS[name]
    tab = path.tabulate()
    s = np.random.default_rng(1).uniform(0, 1, 500)
    exact, approx = path.values(s, order=2), tab.values(s, order=2)
    scale = np.max(np.abs(exact), axis=(1, 2)) + 1e-12
    for k in range(3):
        rel = np.max(np.abs(exact[k] - approx[k])) / scale[k]
        assert rel < 1e-7, f"row {k}: {rel}"


def test_kernel_evaluates_the_same_interpolant_as_python() -> None:
    path = PATHS["tetis-fourier"].tabulate(257)  # coarse grid: interpolation error is visible
    a_z, b_z = thesis_system(3e-2)
    planner = Planner(path, LiftedSystem(a_z, b_z, 0.01, 20_000), PlannerParams(mu=1.0), v0=5.0)
    for _ in range(300):
        planner.step(1e9)
    s, sd, sdd = planner.out.s, planner.out.sd, planner.out.sdd
    f = path.values([s], order=2)[:, 0, :]
    assert planner.out.q == pytest.approx(f[0], rel=1e-13, abs=1e-14)
    assert planner.out.qd == pytest.approx(f[1] * sd, rel=1e-12, abs=1e-14)
    assert planner.out.qdd == pytest.approx(f[2] * sd**2 + f[1] * sdd, rel=1e-12, abs=1e-14)


def test_bad_paths_raise_path_errors() -> None:
    with pytest.raises(PathError, match=r"terms\[0\]\.component"):
        SinusoidPath([0.0], [SinusoidTerm(3, 1.0, 1.0)])
    with pytest.raises(PathError, match=r"path\.knots"):
        SplinePath([[0.0], [1.0], [2.0]], knots=[0.0, 0.7, 0.5])
    with pytest.raises(PathError, match=r"path\.waypoints"):
        SplinePath([[0.0], [math.nan]])
    with pytest.raises(PathError, match=r"path\.a"):
        FourierPath([0.0, 1.0], [[1.0]], [[1.0]], omega=1.0)


# ---- coefficients a double can carry (issue 22: a path of 1e300 overflowed in the tables)
@pytest.mark.parametrize(
    ("build", "key"),
    [
        (lambda: SinusoidPath([1e300], []), "path.offset"),
        (lambda: SinusoidPath([0.0], [SinusoidTerm(0, 1e101, 1.0)]), "path.terms[0]"),
        (lambda: SinusoidPath([0.0], [SinusoidTerm(0, 1.0, 1e31)]), "path.terms[0].omega_pi"),
        (lambda: FourierPath([0.0], [[1e300]], [[0.0]], 1.0), "path.a"),
        (lambda: FourierPath([0.0], [[1.0, 1.0]], [[0.0, 0.0]], 1e30), "path.omega_pi"),
        (lambda: LinePath([0.0], [1e300]), "path.end"),
        (lambda: SplinePath([[0.0], [1e300]]), "path.waypoints"),
        (lambda: SplinePath([[0.0], [1.0], [1.0 + 1e-14], [2.0]]), "path.waypoints"),  # chord-length gap 5e-15
        (lambda: SplinePath([[0.0], [1.0], [2.0]], knots=[0.0, 1e-300, 1.0]), "path.knots"),
    ],
)
def test_coefficients_beyond_what_the_tables_carry_are_refused_naming_the_key(build, key) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(PathError) as err:
        build()
    assert err.value.parameter == key


def test_a_grid_beyond_any_number_is_infinite_not_an_overflow() -> None:
    spline = SplinePath([[0.0], [1.0], [2.0]], knots=[0.0, 1e-12, 1.0])
    assert spline.grid_nodes() > 1e11  # 2π / 1e-12 / 0.02: counted, never tabulated
    assert spline.grid_nodes(65) == 65
    path = SinusoidPath([0.0], [SinusoidTerm(0, 1.0, 1e30)])
    assert path.grid_nodes() == math.inf
    with pytest.raises(PathError, match="not finite"):
        path.tabulate()
    assert TETIS_FOURIER.grid_nodes() == TETIS_FOURIER.tabulate().grid_n
