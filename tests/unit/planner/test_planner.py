"""Planner behaviour: energy sums, derivatives, updates, thesis examples, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.planner import (
    LiftedSystem,
    LinePath,
    Planner,
    PlannerParameterError,
    PlannerParams,
    SinusoidPath,
    StepFlags,
    StepStatus,
    thesis_system,
)
from controller.planner.offline import plan_offline
from sim import thesis


def naive_energy(path: SinusoidPath, lifted: LiftedSystem, v: float, integral: bool) -> float:
    """Eq. 4.2 (or Σ ṡ E Δt) by plain propagation on the analytic path."""
    z = np.zeros(3)
    total = 0.0
    while z[0] < 1.0:
        f = path.values([z[0]], order=2)[:, 0, :]
        e = float(np.sum(np.abs(f[1]) * np.abs(f[2] * z[1] ** 2 + f[1] * z[2])))
        total += z[1] * e * lifted.dt_s if integral else e
        z = lifted.ad @ z + lifted.bd * v
    return total


@pytest.mark.parametrize("energy_sum", ["per-sample", "integral"])
def test_prediction_equals_a_plain_loop(rr_path: SinusoidPath, rr_lifted: LiftedSystem, energy_sum: str) -> None:
    planner = Planner(rr_path, rr_lifted, PlannerParams(mu=1.0, energy_sum=energy_sum), v0=60.0)  # type: ignore[arg-type]
    pred = planner.predict(60.0)
    assert pytest.approx(naive_energy(rr_path, rr_lifted, 60.0, energy_sum == "integral"), rel=1e-8) == pred.J
    assert pred.m == rr_lifted.time_to_reach(60.0)


def test_integral_sum_does_not_depend_on_the_sampling_period(rr_path: SinusoidPath) -> None:
    a_z, b_z = thesis_system(3e-4)
    energies = {}
    for dt in (0.02, 0.01, 0.005):
        lifted = LiftedSystem(a_z, b_z, dt, int(200 / dt))
        for mode in ("integral", "per-sample"):
            planner = Planner(rr_path, lifted, PlannerParams(mu=1.0, energy_sum=mode), v0=40.0)
            energies[dt, mode] = planner.predict().J
    assert energies[0.005, "integral"] == pytest.approx(energies[0.02, "integral"], rel=5e-3)
    # the per-sample sum counts samples: it doubles when the period halves
    assert energies[0.005, "per-sample"] / energies[0.01, "per-sample"] == pytest.approx(2.0, rel=5e-3)


@pytest.mark.parametrize("energy_sum", ["per-sample", "integral"])
def test_fixed_horizon_derivative_matches_finite_differences(
    rr_path: SinusoidPath, rr_lifted: LiftedSystem, energy_sum: str
) -> None:
    params = PlannerParams(mu=1.0, derivative="fixed-horizon", energy_sum=energy_sum)  # type: ignore[arg-type]
    planner = Planner(rr_path, rr_lifted, params, v0=45.0)
    z = (0.1, 0.004, 1e-4)
    base = planner.predict(45.0, z)
    h = 1e-7
    plus, minus = planner.predict(45.0 + h, z), planner.predict(45.0 - h, z)
    assert plus.m == minus.m == base.m
    assert base.dJ == pytest.approx((plus.J - minus.J) / (2 * h), rel=1e-5)


@pytest.mark.parametrize("energy_sum", ["per-sample", "integral"])
def test_total_derivative_averages_to_the_secant(
    rr_path: SinusoidPath, rr_lifted: LiftedSystem, energy_sum: str
) -> None:
    # J(v) is only piecewise smooth: every |.| kink a sample crosses bends it, so the pointwise
    # derivative fluctuates around the secant slope (about ±15 % here); its mean over an
    # interval must be the secant, with the motion of the horizon end included.
    planner = Planner(rr_path, rr_lifted, PlannerParams(mu=1.0, energy_sum=energy_sum), v0=45.0)  # type: ignore[arg-type]
    lo, hi = 44.9, 45.1
    secant = (planner.predict(hi).J - planner.predict(lo).J) / (hi - lo)
    mean = np.mean([planner.predict(v).dJ for v in np.linspace(lo, hi, 201)])
    assert mean == pytest.approx(secant, rel=2e-2)


def test_strided_energy_tracks_the_exact_sum(rr_path: SinusoidPath, rr_lifted: LiftedSystem) -> None:
    exact_planner = Planner(rr_path, rr_lifted, PlannerParams(mu=1.0), v0=40.0)
    exact = exact_planner.predict()
    strided = Planner(rr_path, rr_lifted, PlannerParams(mu=1.0, stride_nodes=1024), v0=40.0).predict()
    assert strided.m == exact.m
    assert pytest.approx(exact.J, rel=1e-3) == strided.J
    secant = (exact_planner.predict(40.4).J - exact_planner.predict(39.6).J) / 0.8
    assert strided.dJ == pytest.approx(secant, rel=3e-2)


def test_energy_map_is_monotone_in_v(rr_path: SinusoidPath, rr_lifted: LiftedSystem) -> None:
    planner = Planner(rr_path, rr_lifted, PlannerParams(mu=1.0), v0=40.0)
    energies = [planner.predict(v).J for v in np.geomspace(10, 500, 40)]
    assert np.all(np.diff(energies) > 0)


# ---- chapter 3: offline planning, examples 1-3 ------------------------------------------


def test_example_1_converges_in_three_iterations() -> None:
    plan = thesis.one_joint_examples()["example-1"]
    assert plan.energies[0] == pytest.approx(2.6e5, rel=0.01)  # Fig. 3.1 starts at 2.6e5
    assert abs(plan.errors[3]) < 1e-5 * 1.3e5  # three updates bring J to the budget
    assert plan.converged
    assert np.all(np.diff(np.abs(plan.errors)) < 0)


def test_example_2_oscillates_with_mu_two() -> None:
    plan = thesis.one_joint_examples()["example-2"]
    e = np.array(plan.errors)
    assert not plan.converged
    assert np.all(np.sign(e[3:-1]) == -np.sign(e[4:]))  # the sign alternates …
    assert np.abs(e[4:]) == pytest.approx(np.abs(e[3]), rel=1e-9)  # … at a constant amplitude


def test_example_3_armijo_removes_the_oscillation() -> None:
    ex2, ex3 = thesis.one_joint_examples()["example-2"], thesis.one_joint_examples()["example-3"]
    assert ex3.converged
    assert abs(ex3.errors[-1]) < 1e-6
    assert ex3.errors[:2] == pytest.approx(ex2.errors[:2])  # the same steps until one would fail
    assert any(p.mu < 2.0 for p in ex3.predictions if p.mu > 0)  # μ was halved


# ---- chapter 4: receding horizon ----------------------------------------------------------


@pytest.mark.parametrize("v0", [10.0, 200.0])
def test_rr_planar_reproduces_the_thesis_plateaus(v0: float) -> None:
    run = thesis.rr_planar_planner(v0)
    assert run.v_before_drop == pytest.approx(42.48, rel=0.01)
    assert run.v_after_drop == pytest.approx(33.8, rel=0.01)
    assert run.status == StepStatus.FINISHED
    assert abs(run.budget_left) < 1e-3 * 2e5


@pytest.mark.parametrize("factor", [5.0, 0.2])
def test_newton_converges_within_three_predictions_without_tuning(
    rr_path: SinusoidPath, rr_lifted: LiftedSystem, factor: float
) -> None:
    budget = 2e5
    ref = Planner(rr_path, rr_lifted, PlannerParams(mu=1.0), v0=40.0)
    v_star = plan_offline(ref, budget, 40.0, tol=1e-12).v_final
    planner = Planner(rr_path, rr_lifted, PlannerParams(mu=1.0, update="newton"), v0=factor * v_star)
    remaining = budget
    for _ in range(3):
        assert planner.step(remaining) == StepStatus.PREDICTED
        remaining -= planner.out.energy_tick
    assert planner.v == pytest.approx(v_star, rel=0.01)


def test_budget_is_used_up_at_the_path_end_with_newton(rr_path: SinusoidPath, rr_lifted: LiftedSystem) -> None:
    planner = Planner(rr_path, rr_lifted, PlannerParams(mu=1.0, predict_every=10), v0=100.0)
    budget = 2e5
    while (status := planner.step(max(budget, 0.0))) in (StepStatus.OK, StepStatus.PREDICTED):
        budget -= planner.out.energy_tick
    assert status == StepStatus.FINISHED
    assert abs(budget) < 1e-3 * 2e5
    assert planner.out.qd == pytest.approx([0.0, 0.0])  # at rest at the end of the path


def test_predict_every_sets_the_prediction_rate(rr_path: SinusoidPath, rr_lifted: LiftedSystem) -> None:
    planner = Planner(rr_path, rr_lifted, PlannerParams(mu=1.0, predict_every=10), v0=50.0)
    statuses = [planner.step(2e5) for _ in range(30)]
    assert [k for k, s in enumerate(statuses) if s == StepStatus.PREDICTED] == [0, 10, 20]


# ---- bad input ----------------------------------------------------------------------------


@pytest.mark.parametrize("budget", [math.nan, -1.0, math.inf, -math.inf])
def test_bad_budget_gives_an_error_and_a_safe_setpoint(
    rr_path: SinusoidPath, rr_lifted: LiftedSystem, budget: float
) -> None:
    planner = Planner(rr_path, rr_lifted, PlannerParams(mu=1.0), v0=50.0)
    for _ in range(50):
        planner.step(2e5)
    last_q = planner.out.q.copy()
    z_before = planner.z
    assert planner.step(budget) == StepStatus.ERR_INVALID_BUDGET
    assert planner.out.q == pytest.approx(last_q)
    assert np.all(planner.out.qd == 0.0)
    assert np.all(planner.out.qdd == 0.0)
    assert np.all(planner.z == z_before)  # nothing advanced
    assert planner.step(2e5) >= 0  # and it resumes once the input is good


def test_corrupted_state_gives_an_error_and_a_safe_setpoint(rr_path: SinusoidPath, rr_lifted: LiftedSystem) -> None:
    planner = Planner(rr_path, rr_lifted, PlannerParams(mu=1.0), v0=50.0)
    for _ in range(5):
        planner.step(2e5)
    planner._state.z[1] = math.nan  # a corrupted state (e.g. a bad external write)
    assert planner.step(2e5) == StepStatus.ERR_INVALID_STATE
    assert np.all(np.isfinite(planner.out.q))
    assert np.all(planner.out.qd == 0.0)
    assert planner.reset(math.nan) == StepStatus.ERR_INVALID_STATE
    assert planner.reset(40.0, (0.0, math.inf, 0.0)) == StepStatus.ERR_INVALID_STATE
    assert planner.reset(40.0) == StepStatus.OK
    assert planner.step(2e5) == StepStatus.PREDICTED


def test_no_step_before_any_good_one_emits_the_path_start(rr_path: SinusoidPath, rr_lifted: LiftedSystem) -> None:
    planner = Planner(rr_path, rr_lifted, PlannerParams(mu=1.0), v0=50.0)
    assert planner.step(math.nan) == StepStatus.ERR_INVALID_BUDGET
    assert planner.out.q == pytest.approx(rr_path.values([0.0])[0, 0])


def test_v_stays_within_its_bounds(rr_path: SinusoidPath, rr_lifted: LiftedSystem) -> None:
    params = PlannerParams(mu=1.0, v_min=20.0, v_max=60.0)
    planner = Planner(rr_path, rr_lifted, params, v0=40.0)
    planner.step(0.0)  # no budget: as slow as allowed
    assert planner.v == 20.0
    assert planner.out.flags & StepFlags.V_AT_MIN
    planner.reset(40.0)
    planner.step(1e12)  # unlimited budget: as fast as allowed
    assert planner.v == 60.0
    assert planner.out.flags & StepFlags.V_AT_MAX


@pytest.mark.parametrize(
    ("kwargs", "parameter"),
    [
        ({"mu": 0.0}, "planner.mu"),
        ({"mu": 1.0, "update": "gradient"}, "planner.update"),
        ({"mu": 1.0, "energy_sum": "sum"}, "planner.energy_sum"),
        ({"mu": 1.0, "v_min": 0.5}, "planner.v_min"),
        ({"mu": 1.0, "v_min": 2.0, "v_max": 1.5}, "planner.v_max"),
        ({"mu": 1.0, "armijo_sigma": 1.0}, "planner.armijo_sigma"),
        ({"mu": 1.0, "predict_every": 0}, "planner.predict_every"),
    ],
)
def test_bad_parameters_name_the_field(rr_lifted: LiftedSystem, kwargs: dict[str, object], parameter: str) -> None:
    with pytest.raises(PlannerParameterError) as err:
        Planner(LinePath([0.0], [1.0]), rr_lifted, PlannerParams(**kwargs), v0=10.0)  # type: ignore[arg-type]
    assert err.value.parameter == parameter
