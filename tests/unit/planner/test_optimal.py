"""The optimal timing (``controller.planner.optimal``, ``timing.c``) on paths with known answers:
the closed-form line, the limits, the short-budget policies, the rest at the end, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.planner import (
    DynamicTables,
    LinePath,
    OptimalPlanner,
    PlannerParams,
    ShortBudgetError,
    StepStatus,
    TimingFlags,
    TimingParams,
    TimingStatus,
)
from controller.planner.errors import PlannerParameterError
from controller.planner.lifted import LiftedSystem, thesis_system

LENGTH, INERTIA, TAU_MAX = 2.0, 0.5, 1.0
LIFTED = LiftedSystem(*thesis_system(3e-2), 0.01, 10)


def line_tables(grid_n: int = 257) -> DynamicTables:
    """One joint ``q = L s`` of inertia m, no gravity or friction: τ = m L s̈ along the path."""
    tab = np.zeros((8, grid_n, 1))
    tab[0, :, 0] = INERTIA * LENGTH
    return DynamicTables(tab)


def line_planner(budget: float, **timing: object) -> OptimalPlanner:
    t = {"nodes": 400, "short_budget": "finish", "tau_max": (TAU_MAX,), **timing}
    return OptimalPlanner(
        LinePath([0.0], [LENGTH]),
        LIFTED,
        PlannerParams(mu=1.0, predict_every=5),
        TimingParams(**t),  # type: ignore[arg-type]
        budget=budget,
        dynamic=line_tables(),
        grid_n=257,
    )


def closed_form(energy: float) -> float:
    """Bang–coast–bang at |τ| = τ_max to v = √(E/m): T = L/v + v m / τ_max."""
    v = math.sqrt(energy / INERTIA)
    return LENGTH / v + v * INERTIA / TAU_MAX


def run_to_rest(planner: OptimalPlanner, budget: float, max_ticks: int = 10_000) -> tuple[int, float]:
    status = StepStatus.OK
    for _ in range(max_ticks):
        status = StepStatus(planner.step(max(budget, 0.0)))
        if status < 0 or status in (StepStatus.FINISHED, StepStatus.STOPPED):
            return status, budget
        budget -= planner.out.energy_tick
    return status, budget


@pytest.mark.parametrize("energy", [0.05, 0.2, 0.5])
def test_the_plan_is_the_closed_form_bang_coast_bang(energy: float) -> None:
    planner = line_planner(energy)
    plan = planner.cold_plan
    assert plan.status == TimingStatus.OK
    assert plan.flags & TimingFlags.BIND_ENERGY
    assert plan.flags & TimingFlags.BIND_TORQUE
    assert plan.time == pytest.approx(closed_form(energy), rel=5e-3)  # 400 segments: the ramps are a few
    assert plan.energy == pytest.approx(energy, rel=2e-4)
    assert plan.peak_tau_ratio <= 1.0 + 1e-9


def test_the_closed_loop_ends_at_rest_and_spends_the_budget() -> None:
    energy = 0.2
    planner = line_planner(energy)
    status, left = run_to_rest(planner, energy)
    assert status == StepStatus.FINISHED
    assert planner.out.s == 1.0
    assert planner.out.sd == 0.0
    assert planner.finished
    assert planner.out.q[0] == pytest.approx(LENGTH)
    assert abs(left) <= 1e-3 * energy
    assert planner.time_at_rest == pytest.approx(closed_form(energy), rel=3e-3)
    assert planner.step(energy) == StepStatus.FINISHED  # held at rest
    assert planner.out.energy_tick == 0.0


def test_a_slack_budget_is_the_time_optimal_plan_under_the_limit() -> None:
    planner = line_planner(50.0)
    plan = planner.cold_plan
    assert plan.status == TimingStatus.OK_LIMITED
    assert not plan.flags & TimingFlags.BIND_ENERGY
    assert plan.flags & TimingFlags.BIND_TORQUE
    # bang-bang at τ_max: T = 2 √(L m / τ_max)
    assert plan.time == pytest.approx(2 * math.sqrt(LENGTH * INERTIA / TAU_MAX), rel=3e-3)
    assert plan.energy < 50.0


def test_velocity_and_acceleration_limits_hold_in_the_plan() -> None:
    planner = line_planner(50.0, tau_max=(), vel_max=(1.5,), acc_max=(2.0,), kin_margin=0.0)
    s, b = planner.plan_nodes()
    sd = np.sqrt(b)
    assert np.max(sd * LENGTH) <= 1.5 * (1 + 1e-9)
    a = np.diff(b) / (2 * np.diff(s))
    assert np.max(np.abs(a * LENGTH)) <= 2.0 * (1 + 1e-9)
    assert planner.cold_plan.flags & TimingFlags.BIND_VELOCITY
    assert planner.cold_plan.flags & TimingFlags.BIND_ACCEL
    # trapezoid: accelerate at 2 rad/s² to 1.5 rad/s, cruise, brake
    assert planner.cold_plan.time == pytest.approx(LENGTH / 1.5 + 1.5 / 2.0, rel=3e-3)


def test_refuse_says_the_least_energy_before_moving() -> None:
    with pytest.raises(ShortBudgetError) as err:
        OptimalPlanner(
            LinePath([0.0], [LENGTH]),
            LIFTED,
            PlannerParams(mu=1.0),
            TimingParams(nodes=200, short_budget="refuse", tau_max=(TAU_MAX,), acc_max=(0.5,)),
            budget=0.0,
            dynamic=line_tables(),
            grid_n=257,
        )
    assert err.value.least_energy > 0.0
    assert "least energy" in str(err.value)


def test_finish_reports_the_overspend_and_stop_rests_within_the_budget() -> None:
    # a gravity-like constant torque makes the least energy positive: |f'| |g| L
    tab = line_tables().table.copy()
    tab[4, :, 0] = 0.3  # g
    dyn = DynamicTables(tab)
    least = LENGTH * 0.3
    for policy in ("finish", "stop"):
        planner = OptimalPlanner(
            LinePath([0.0], [LENGTH]),
            LIFTED,
            PlannerParams(mu=1.0, predict_every=5),
            TimingParams(nodes=200, short_budget=policy, tau_max=(TAU_MAX,)),
            budget=0.5 * least,
            dynamic=dyn,
            grid_n=257,
        )
        cold = planner.cold_plan
        assert cold.energy_least >= least * 0.99
        status, left = run_to_rest(planner, 0.5 * least)
        if policy == "finish":
            assert cold.status == TimingStatus.SHORT_FINISH
            assert status == StepStatus.FINISHED
            assert left < 0.0  # the overspend, reported
        else:
            assert cold.status == TimingStatus.SHORT_STOP
            assert cold.s_end < 1.0
            assert status == StepStatus.STOPPED
            assert planner.out.sd == 0.0
            assert planner.out.s == pytest.approx(cold.s_end)
            assert left >= -1e-3 * least


def test_bad_budgets_are_a_safe_setpoint_and_the_run_goes_on() -> None:
    planner = line_planner(0.2)
    assert planner.step(0.2) == StepStatus.OK
    for bad in (math.nan, math.inf, -1.0):
        assert planner.step(bad) == StepStatus.ERR_INVALID_BUDGET
        assert planner.out.sd == 0.0
        assert planner.out.qd[0] == 0.0
        assert np.isfinite(planner.out.q[0])
    status, _ = run_to_rest(planner, 0.2)
    assert status == StepStatus.FINISHED


def test_the_kernel_block_carries_the_optimal_settings() -> None:
    planner = line_planner(0.2)
    block = planner.kernel_block()
    assert block.int_param("timing") == 1
    assert block.int_param("opt.nodes") == 400
    assert block.array_param("opt.tau_max")[0] == TAU_MAX
    assert block.tables["dyn"] is not None


def test_a_budget_drop_below_the_braking_energy_finishes_and_reports_the_overspend() -> None:
    """On the coasting plateau (v = √(E/m) = 1 rad/s) only the paid braking, m v²/2 = 0.25, is left;
    30 % of it removed at s = 0.5 is short by 0.075: policy finish ends at rest that much over."""
    energy = 0.5
    planner = line_planner(energy)
    budget, dropped, status = energy, False, StepStatus.OK
    for _ in range(10_000):
        status = StepStatus(planner.step(max(budget, 0.0)))
        if status == StepStatus.FINISHED:
            break
        budget -= planner.out.energy_tick
        if not dropped and planner.out.s >= 0.5:
            budget *= 0.7
            dropped = True
    assert status == StepStatus.FINISHED
    assert planner.out.sd == 0.0
    assert planner.last_plan.flags & TimingFlags.SHORT
    assert budget == pytest.approx(-0.3 * 0.25, rel=0.05)


def closed_loop_trace(planner: OptimalPlanner, budget: float, drop_at_s: float | None = None) -> np.ndarray:
    """Resets ``planner`` to ``budget`` and runs it to rest on its own meter (30 % of the remaining
    budget removed at ``drop_at_s``): every tick's status, path state, energy, setpoint and flags."""
    planner.reset(budget)
    rows = []
    for _ in range(10_000):
        status = planner.step(max(budget, 0.0))
        o = planner.out
        rows.append((status, o.s, o.sd, o.sdd, o.energy_tick, o.v, *o.q, *o.qd, *o.qdd, o.raw.flags, o.raw.pred.J))
        if status < 0 or status in (StepStatus.FINISHED, StepStatus.STOPPED):
            break
        budget -= o.energy_tick
        if drop_at_s is not None and o.s >= drop_at_s:
            budget *= 0.7
            drop_at_s = None
    return np.array(rows)


def test_a_reset_is_a_reset_runs_a_b_a_give_the_same_a() -> None:
    # issue 23: the node s of a re-plan's partial first segment survived reset, so a second run on
    # the same planner followed a grid shifted at one node (budget left -0.0001 % -> -0.072 %)
    planner = line_planner(0.2, nodes=200)
    first = closed_loop_trace(planner, 0.2)
    closed_loop_trace(planner, 0.5, drop_at_s=0.43)  # B: another budget and a drop mid-path
    again = closed_loop_trace(planner, 0.2)
    fresh = closed_loop_trace(line_planner(0.2, nodes=200), 0.2)
    assert first.shape == again.shape == fresh.shape
    assert np.array_equal(first, again)  # bit for bit, not approximately
    assert np.array_equal(first, fresh)


def measured_loop(planner: OptimalPlanner, budget: float, lag: float | None) -> tuple[np.ndarray, list[float]]:
    """The open loop on the planner's own meter; before every re-plan tick the arm's measured
    state is handed over (lag None: the call is not made at all): ``lag`` of s behind the setpoint's
    state, at 95 % of its speed when lagging. Returns the trace and the s each re-plan started from."""
    planner.reset(budget)
    rows, starts = [], []
    every = planner.params.predict_every
    for tick in range(10_000):
        if lag is not None and tick > 0 and tick % every == 0:
            s, sd, _ = planner.state
            planner.set_measured_state(max(s - lag, 0.0), (0.95 if lag > 0.0 else 1.0) * sd)
        status = planner.step(max(budget, 0.0))
        o = planner.out
        rows.append((status, o.s, o.sd, o.sdd, o.energy_tick, *o.q))
        if status == StepStatus.PREDICTED:
            starts.append(planner.last_plan.s_start)
        if status < 0 or status in (StepStatus.FINISHED, StepStatus.STOPPED):
            break
        budget -= o.energy_tick
    return np.array(rows), starts


def test_a_re_plan_starts_from_the_measured_state_when_given() -> None:
    planner = line_planner(0.2)
    plain, _ = measured_loop(planner, 0.2, None)
    same, _ = measured_loop(planner, 0.2, 0.0)
    # the setpoint's own state handed back in: the same motion bit for bit
    assert np.array_equal(plain, same)
    lagging, starts = measured_loop(planner, 0.2, 0.01)
    assert planner.replanned_from_measured
    assert lagging[-1, 0] == StepStatus.FINISHED  # the follower joins the plans and ends at rest
    assert planner.out.s == 1.0
    assert planner.out.sd == 0.0
    # the plans start where the arm was, behind the setpoint (the splice keeps the setpoint's path)
    setpoint_s = lagging[np.flatnonzero(lagging[:, 0] == StepStatus.PREDICTED), 1]
    assert len(starts) == len(setpoint_s) > 5
    behind = np.array(starts[1:]) - setpoint_s[1:]
    assert np.all(behind < -0.005)
    assert not np.array_equal(lagging[:, 1], plain[: len(lagging), 1])


def test_a_measured_state_off_the_path_is_ignored() -> None:
    planner = line_planner(0.2)
    plain, _ = measured_loop(planner, 0.2, None)
    planner.reset(0.2)
    budget = 0.2
    rows = []
    for _ in range(10_000):
        planner.set_measured_state(math.nan, 1.0)  # every tick: never used
        status = planner.step(max(budget, 0.0))
        o = planner.out
        rows.append((status, o.s, o.sd, o.sdd, o.energy_tick, *o.q))
        assert not planner.replanned_from_measured
        if status < 0 or status in (StepStatus.FINISHED, StepStatus.STOPPED):
            break
        budget -= o.energy_tick
    assert np.array_equal(np.array(rows), plain)


@pytest.mark.parametrize(("multiple", "drop"), [(2.5, False), (1.5, True)])
def test_the_executed_setpoint_keeps_the_torque_limit(multiple: float, drop: bool) -> None:
    # issue 21: the plan kept |τ| <= τ_max at its segment midpoints, the follower's C¹ profile between
    # them and its joins after a re-plan reached 1.006 (torque-bound) and 1.02 (after a drop); the node
    # rows plan the follower's profile
    from tools.optimum import Problem, scenario_optimal_planner

    planner, _ = scenario_optimal_planner("tetis-joint", ['planner.short_budget="finish"'], budget=1e12)
    problem = Problem.of(planner)
    tau_max = np.array(problem.tau_max)
    budget = multiple * problem.floor()
    planner.reset(budget)
    peak, replans = 0.0, 0
    for _ in range(5_000):
        status = planner.step(max(budget, 0.0))
        if status < 0 or status in (StepStatus.FINISHED, StepStatus.STOPPED):
            break
        replans += status == StepStatus.PREDICTED
        peak = max(peak, float(np.max(np.abs(planner.model_torque) / tau_max)))
        budget -= planner.out.energy_tick
        if drop and planner.out.s >= 0.5:
            budget *= 0.7
            drop = False
    assert status == StepStatus.FINISHED
    assert replans >= 5
    assert peak <= 1.0 + 1e-5


def test_a_jerk_limit_slows_the_plan_and_binds() -> None:
    # issue 24: the jerk rows at the follower's interval ends, the one-tick steps at a switch and at rest
    free = line_planner(50.0)
    limited = line_planner(50.0, jerk_max=(20.0,))
    assert not free.cold_plan.flags & TimingFlags.BIND_JERK
    assert limited.cold_plan.flags & TimingFlags.BIND_JERK
    assert limited.cold_plan.time > 1.2 * free.cold_plan.time
    status, _ = run_to_rest(limited, 50.0)
    assert status == StepStatus.FINISHED
    assert limited.out.s == 1.0


@pytest.mark.parametrize("jerk", [0.0, -1.0, math.nan])
def test_a_jerk_limit_that_is_not_positive_is_refused_naming_the_key(jerk: float) -> None:
    with pytest.raises(PlannerParameterError, match=r"limits\.joint_jerk_rad_s3"):
        line_planner(0.2, jerk_max=(jerk,))


def test_a_jerk_limit_too_low_for_the_run_time_is_refused_with_the_least_feasible_value() -> None:
    with pytest.raises(PlannerParameterError, match=r"limits.joint_jerk_rad_s3: .* least feasible jerk limit") as err:
        line_planner(50.0, jerk_max=(1.0,), max_duration_s=3.0)
    least = float(str(err.value).split("about [")[1].split("]")[0])
    assert least > 1.0
    assert line_planner(50.0, jerk_max=(10 * least,), max_duration_s=3.0).cold_plan.time <= 3.0
