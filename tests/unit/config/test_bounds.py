"""The plan's bounds (issue 22): every configuration that asks for a plan this machine cannot make
is refused naming the key and the bound, from the numbers alone, before anything is allocated;
what the bounds estimate is an upper bound on what the preparation allocates."""

from __future__ import annotations

import gc
import io
import tracemalloc
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from controller.config import ConfigError, PathConfig, ServiceConfig, load_service_config
from controller.config.bounds import lifted_problem, plan_samples_problem, planner_refusal, service_shape
from controller.planner.errors import PlannerError, PlannerParameterError
from controller.service.guard import start_check
from controller.service.motion import MotionError, build_motion
from controller.service.tick import guard_limits
from sim.scenarios.config import ScenarioError, load_scenario, scenario_bounds
from sim.scenarios.runner import run_scenario

ROOT = Path(__file__).resolve().parents[3]
NO_TELEMETRY = "telemetry.enabled=false"
MIB = 2**20
TASK_PATH = [
    'path.space="task"',
    "path.offset=[500.0, 57.0, -67.0, 0.0]",
    'path.terms=[{component=0, amplitude=50.0, omega_pi=4.0}, {component=2, amplitude=50.0, omega_pi=4.0, kind="cos"}]',
    "robot.q_seed=[0.1073, -0.4427, 1.806, -1.361]",
]


def traced(fn: Callable[[], Any]) -> tuple[Any, float]:
    """``fn()``'s result (or the exception it raised) and the peak of what it allocated [bytes]."""
    gc.collect()
    tracemalloc.start()
    try:
        result: Any = fn()
    except Exception as exc:  # the refusals are what is measured
        result = exc
    finally:
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    return result, peak


# (the overrides of the demo, what the refusal names): the attacks of issue 22 and their kin
ATTACKS = [
    (["path.terms=[]"], "path: the path does not move"),  # was PlannerError: ERR_NUMERIC, exit 4
    (["path.terms=[{component=0, amplitude=1e6, omega_pi=4.0}]"], "loops.max_duration_s = 120 s: joint 1 travels"),
    (["control.max_joint_velocity_rad_s=1e-12"], "at most 1e-12 rad/s (control.max_joint_velocity_rad_s)"),
    (["limits.joint_acceleration_rad_s2=[1e-12, 3.5, 3.5, 3.5]"], "(limits.joint_acceleration_rad_s2)"),
    (["path.grid_n=1000000"], "above loops.max_plan_mib = 512"),  # was > 2.5 min of tables
    (["planner.optimal.nodes=50000"], "above loops.max_prepare_s = 30"),  # was 118 s of cold plan
    (['planner.timing="thesis"', "lifted.horizon_max=5000000"], "above loops.max_plan_mib = 512"),  # Φ/Γ: 480 MB
    (["lifted.a=1e3"], "lifted: `a` = 1000: the thesis family is stable only for 0 < a < 2"),
    (["lifted.a=1e-300"], "lifted: `a` = 1e-300: the lifted system's poles"),
    (['planner.timing="thesis"', "lifted.a=1e-12"], "lifted: the thesis timing's fastest pace (planner.v_max"),
    (["budget.initial=1e300", "budget.measured_per_model=1e-300"], "budget.initial / budget.measured_per_model"),
    (["path.offset=[1e300, -0.44, 1.8, -1.37]"], "path.offset: an offset 1e+300 is not finite or beyond"),
    (["path.terms=[{component=1, amplitude=1e90, omega_pi=1e9}]"], "path: f''(s) of component 2 is"),
    (["paths.slow={kind='sinusoid', offset=[0.0, -0.44, 1.8, -1.37]}"], "paths.slow: the path does not move"),
]


@pytest.mark.parametrize(("overrides", "needle"), ATTACKS, ids=[a[1][:40] for a in ATTACKS])
def test_a_plan_beyond_the_bounds_is_refused_from_the_numbers_alone(overrides: list[str], needle: str) -> None:
    err, peak = traced(lambda: load_service_config(None, [NO_TELEMETRY, *overrides]))
    assert isinstance(err, ConfigError), err
    assert needle in str(err), str(err)
    assert peak < 8 * MIB  # the check built nothing of the size asked for (the path sampled at 4097 nodes)


def test_an_adaptive_grid_beyond_the_memory_bound_is_refused_before_it_is_counted_out(tmp_path: Path) -> None:
    """Spline knots 1e-9 apart ask the adaptive grid (no ``path.grid_n``) for 3e11 nodes: on main a
    MemoryError of 2.2 PiB, here a refusal naming the bound."""
    config = tmp_path / "adaptive.toml"
    config.write_text((ROOT / "controller/config/demo.toml").read_text(encoding="utf-8").replace("grid_n = 4097", ""))
    spline = ['path.kind="spline"', "path.waypoints=[[0,0,0,0],[1e-9,0,0,0],[1,0,0,0]]", "path.knots=[0, 1e-9, 1]"]
    err, peak = traced(lambda: load_service_config(config, [NO_TELEMETRY, *spline]))
    assert isinstance(err, ConfigError), err
    assert "grid nodes (path.grid_n)" in str(err)
    assert "above loops.max_plan_mib = 512" in str(err)
    assert peak < 8 * MIB
    load_service_config(config, [NO_TELEMETRY])  # the demo's own path on its adaptive grid: accepted


def test_build_motion_refuses_what_the_validation_refuses_on_a_copy_it_never_saw() -> None:
    """``model_copy`` does not validate (the daemon's named paths, the tools' variants)."""
    cfg = load_service_config(None, [NO_TELEMETRY])
    still = PathConfig(kind="sinusoid", offset=[0.0, -0.44, 1.8, -1.37])
    err, peak = traced(lambda: build_motion(cfg.model_copy(update={"path": still})))
    assert isinstance(err, MotionError)
    assert "path: the path does not move" in str(err)
    long_path = cfg.path.model_copy(update={"grid_n": 1_000_000})
    err, peak = traced(lambda: build_motion(cfg.model_copy(update={"path": long_path})))
    assert isinstance(err, MotionError)
    assert "loops.max_plan_mib" in str(err)
    assert peak < 8 * MIB


def test_a_task_path_too_long_for_its_joints_is_refused_after_its_ik_before_the_planner() -> None:
    """The configuration cannot say how far the joints of a task path travel: the IK grid can."""
    cfg = load_service_config(
        None, [NO_TELEMETRY, *TASK_PATH, "path.grid_n=129", "control.max_joint_velocity_rad_s=0.001"]
    )
    with pytest.raises(
        MotionError, match=r"loops.max_duration_s = 120 s: joint \d travels .* rad, at most 0.001 rad/s"
    ):
        build_motion(cfg)


def test_a_cold_plan_that_takes_longer_than_the_run_may_is_refused() -> None:
    """The least time the limits allow (the joints' travel at their caps: 3.2 s) is within 5 s; the
    optimal timing's plan at the budget is not (10 s): refused before the start check samples it."""
    cfg = load_service_config(None, [NO_TELEMETRY, "loops.max_duration_s=5"])
    with pytest.raises(
        MotionError, match=r"the optimal timing's plan takes 1\d.\d+ s to rest .* loops.max_duration_s = 5 s"
    ):
        build_motion(cfg)


def _shape_and_peak(overrides: list[str]) -> tuple[float, float]:
    cfg = load_service_config(None, [NO_TELEMETRY, *overrides])
    limits = cfg.limits.resolve(cfg.robot.model, len(cfg.drives.axes))
    estimate = service_shape(cfg, cfg.path, limits).memory_mib * MIB

    def prepare() -> None:  # what ControllerService does before anything moves (the trace aside)
        motion = build_motion(cfg)
        if cfg.guard.start_check:
            units = cfg.budget.initial / cfg.budget.measured_per_model
            start_check(motion.planner, units, guard_limits(cfg, motion.joints), motion.joint_path)

    result, peak = traced(prepare)
    assert not isinstance(result, Exception), result
    return estimate, peak


ONE_JOINT = [
    'robot.model="one-joint"',
    "drives.axes=[{node_id=1, gear_ratio=100.0}]",
    "sim.kt_nm_per_a=[0.02]",
    "path.offset=[0.0]",
    "limits.joint_acceleration_rad_s2=[3.5]",
]
SIZES = {
    "path table": ["path.grid_n=65537", 'planner.timing="thesis"', 'planner.energy_model="linearized"'],
    "energy tables": ["path.grid_n=4097"],  # the demo: the optimal timing's cold plan on the dynamic model
    "horizon and start check": [  # the thesis start check's prediction at a budget it cannot meet: every tick
        "path.grid_n=65",
        'planner.timing="thesis"',
        'planner.energy_model="linearized"',
        "lifted.horizon_max=100000",
        "budget.initial=1e-9",
        "loops.max_duration_s=2000",
    ],
    "optimal workspace": [
        *ONE_JOINT,
        "path.terms=[{component=0, amplitude=0.8, omega_pi=4.0}]",
        'planner.energy_model="linearized"',
        "planner.optimal.nodes=20000",
        "planner.optimal.cold_iter=1",
        'planner.short_budget="finish"',
        "path.grid_n=65",
        "guard.start_check=false",
    ],
    "task-path IK": [
        *TASK_PATH,
        "path.grid_n=1025",
        'planner.timing="thesis"',
        'planner.energy_model="linearized"',
        "lifted.horizon_max=2000",
    ],
}


@pytest.mark.parametrize("overrides", SIZES.values(), ids=list(SIZES))
def test_the_memory_estimate_bounds_what_the_preparation_allocates(overrides: list[str]) -> None:
    _shape_and_peak(["path.grid_n=65", "planner.optimal.nodes=8"])  # imports and caches, once
    estimate, peak = _shape_and_peak(overrides)
    assert peak <= estimate + 1 * MIB, (peak / MIB, estimate / MIB)  # the estimate is an upper bound ...
    assert estimate <= 4 * peak + 2 * MIB, (peak / MIB, estimate / MIB)  # ... and not a vague one


def test_the_optimal_workspace_estimate_covers_what_timing_c_asks_for() -> None:
    """The C planner sizes its workspace (``ebt_work_doubles``, ``ebt_follower_doubles``); the
    estimate's bytes per node must cover it when timing.c changes its arrays."""
    from controller.config.bounds import COSTS

    for overrides in ([], [*ONE_JOINT, "path.terms=[{component=0, amplitude=0.8, omega_pi=4.0}]"]):
        cfg = load_service_config(
            None, [NO_TELEMETRY, "path.grid_n=65", "planner.optimal.nodes=64", "guard.start_check=false", *overrides]
        )
        planner = build_motion(cfg).planner
        doubles = planner._work.size + planner._fwork.size  # type: ignore[union-attr]  # the C planner's arrays
        n = planner.dim
        assert doubles * 8 <= 64 * (n * COSTS.optimal_node_joint_b + COSTS.optimal_node_b), (n, doubles / 64)


@pytest.mark.parametrize(
    "config",
    [
        "controller/config/demo.toml",
        "deploy/config.toml",
        "tests/service/e2e_config.toml",
        "tests/service/daemon_config.toml",
    ],
)
@pytest.mark.parametrize("timing", ["thesis", "optimal"])
def test_the_shipped_configs_are_well_within_the_default_bounds(config: str, timing: str) -> None:
    """The defaults (loops.max_plan_mib = 512, loops.max_prepare_s = 30) leave a margin of 20× in
    memory and 3× in time over every shipped configuration (the optimal timing's cold plan
    counted at its cold_iter bound)."""
    cfg = load_service_config(ROOT / config, [f'planner.timing="{timing}"'])
    for path in [cfg.path, *cfg.paths.values()]:
        shape = service_shape(cfg, path, cfg.limits.resolve(cfg.robot.model, len(cfg.drives.axes)))
        assert shape.memory_mib * 20 < cfg.loops.max_plan_mib
        assert shape.prepare_s * 3 < cfg.loops.max_prepare_s


def test_the_soak_config_is_within_the_default_bounds() -> None:
    from tests.soak.test_soak import _overrides

    cfg = load_service_config(None, [*_overrides(600.0), NO_TELEMETRY])
    shape = service_shape(cfg, cfg.path, cfg.limits.resolve(cfg.robot.model, 4))
    assert shape.memory_mib < cfg.loops.max_plan_mib
    assert shape.prepare_s < cfg.loops.max_prepare_s


def test_the_lifted_system_is_refused_where_it_cannot_be_built() -> None:
    assert lifted_problem(1.999, None) == ""
    assert "stable only for 0 < a < 2" in lifted_problem(2.0, None)
    assert "negative poles" in lifted_problem(None, (-1.0, 0.0, -2.0))
    assert "are not all negative in doubles" in lifted_problem(None, (-1e-300, -1e-300, -1.0))
    assert "not controllable in doubles" in lifted_problem(None, (-1.0, -1e3, -1e9))
    assert lifted_problem(None, (-0.5, -1.0, -2.0)) == ""


def test_a_planner_refusal_names_the_configuration_key() -> None:
    text = planner_refusal(PlannerParameterError("energy.dynamic", "non-finite torque table entry"))
    assert text.startswith("path (the robot's torques")
    assert "non-finite torque table entry" in text
    assert planner_refusal(PlannerParameterError("planner.v_min", "must exceed")) == "planner.v_min: must exceed"
    assert planner_refusal(PlannerError("the cold plan failed: ERR_NUMERIC")).startswith('planner.timing = "optimal"')


def test_a_scenario_beyond_the_bounds_is_refused_by_its_loader_and_its_runner() -> None:
    with pytest.raises(ScenarioError, match=r"above run\.max_plan_mib = 512"):
        load_scenario("tetis-joint", ["path.grid_n=1000000"])
    # run.max_time_s ends a scenario whether or not it finished (the tools' short runs): no length check
    assert load_scenario("tetis-joint", ["run.max_time_s=0.1"], variant="optimal").run.max_time_s == 0.1
    # but a plan whose sampling by the start check would not fit is refused before it is sampled
    assert "above run.max_plan_mib = 512" in plan_samples_problem(
        1e6, 0.002, 4, scenario_bounds(load_scenario("tetis-joint"))
    )
    assert plan_samples_problem(100.0, 0.002, 4, scenario_bounds(load_scenario("tetis-joint"))) == ""
    cfg = load_scenario("one-joint")
    copy = cfg.model_copy(update={"path": cfg.path.model_copy(update={"grid_n": 5_000_000})})
    err, peak = traced(lambda: run_scenario(copy))
    assert isinstance(err, ScenarioError)
    assert "run.max_plan_mib" in str(err)
    assert peak < 8 * MIB


def test_ebplan_run_and_serve_exit_2_with_one_line_for_a_path_that_cannot_be_planned() -> None:
    from controller.daemon.entry import serve_command
    from controller.service.entry import run_command
    from sim.embedded import EmbeddedDrives

    def factory(cfg: ServiceConfig) -> EmbeddedDrives:
        return EmbeddedDrives()

    for overrides, needle in (
        (["path.terms=[]"], "configuration error: path: the path does not move"),
        (["loops.max_duration_s=5"], "ebplan run: the optimal timing's plan takes"),  # refused by build_motion
    ):
        err = io.StringIO()
        assert run_command(None, [NO_TELEMETRY, *overrides], None, factory, stderr=err, stdout=io.StringIO()) == 2
        lines = err.getvalue().strip().splitlines()
        assert len(lines) == 1, err.getvalue()
        assert needle in lines[0], err.getvalue()
    err = io.StringIO()
    assert serve_command(["--set", "path.terms=[]"], factory, stderr=err) == 2
    assert "ebplan serve: configuration error: path: the path does not move" in err.getvalue()
