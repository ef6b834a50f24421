"""Every schema-valid configuration either plans or is refused with the project's configuration
error naming a key, never another exception (issue 22: a ``[path]`` with ``terms = []`` was a
``PlannerError: ERR_NUMERIC`` traceback and the daemon's exit 4).

Each example goes the way ``ebplan run`` goes before anything moves: the configuration validated
(:func:`controller.config.load_service_config`'s model), then the service built on it
(:class:`controller.service.app.ControllerService`: the robot model, the joint path, the planner's
tables and cold plan, the trace, the guard's start check). Draws are hostile: degenerate and
repeated terms, zero and huge amplitudes and frequencies, coincident waypoints and knots, paths
beyond the joint limits, limits of 1e-12 and 1e12, unstable and barely stable lifted systems,
budgets of 1e-300 and 1e300. They are small where it costs (grids, optimal-timing nodes), and the
preparation bounds themselves are set low (``loops.max_prepare_s``, ``loops.max_plan_mib``) so an
example that would take long is one the bounds refuse in milliseconds: that is what they are for.

The default run draws 40 examples from a fixed seed (< 20 s here); ``-m slow`` runs 400.
"""

from __future__ import annotations

import re
import tomllib
from typing import Any

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from controller.config import ConfigError, ServiceConfig, format_validation_error
from controller.service.app import ControllerService, ServiceError
from controller.service.motion import MotionError
from sim.embedded import EmbeddedDrives
from tests.support.processes import ROOT

BASE: dict[str, Any] = tomllib.loads((ROOT / "controller" / "config" / "demo.toml").read_text(encoding="utf-8"))
JOINTS = {"one-joint": 1, "rr-planar": 2, "tetis": 4}
#: a refusal names the table (and mostly the key) it is about
KEY = re.compile(r"\b(path|paths|lifted|planner|limits|control|budget|loops|guard|robot|drives|sim)\b[.:`\s]")

extreme = st.sampled_from([0.0, 5e-324, 1e-300, 1e-12, 1e-6, 1e6, 1e12, 1e100, 1e300, -1e300])
ordinary = st.floats(-2.0, 2.0)
value = st.one_of(ordinary, ordinary, ordinary, extreme)
frequency = st.one_of(st.floats(-30.0, 30.0), st.floats(-30.0, 30.0), st.sampled_from([0.0, 1e-9, 1e3, 1e9, 1e300]))


@st.composite
def paths(draw: st.DrawFn, n: int) -> dict[str, Any]:
    """A joint path of ``n`` components of any kind, hostile numbers among ordinary ones."""
    kind = draw(st.sampled_from(["sinusoid", "sinusoid", "fourier", "line", "spline"]))
    offset = draw(st.lists(value, min_size=n, max_size=n))
    path: dict[str, Any] = {"kind": kind, "space": "joint", "grid_n": draw(st.sampled_from([None, 2, 3, 17, 65]))}
    if kind == "sinusoid":
        term = st.fixed_dictionaries(
            {
                "component": st.integers(0, n - 1),
                "amplitude": value,
                "omega_pi": frequency,
                "phase": value,
                "kind": st.sampled_from(["sin", "cos"]),
            }
        )
        terms: list[dict[str, Any]] = draw(st.lists(term, max_size=3))
        repeat = draw(st.booleans())
        if terms and repeat:
            terms.append(dict(terms[0]))  # a repeated term
        path |= {"offset": offset, "terms": terms}
    elif kind == "fourier":
        h = draw(st.integers(0, 3))
        row = st.lists(value, min_size=h, max_size=h)
        path |= {
            "a0": offset,
            "a": draw(st.lists(row, min_size=n, max_size=n)),
            "b": draw(st.lists(row, min_size=n, max_size=n)),
            "omega_pi": draw(st.one_of(st.floats(0.01, 30.0), st.sampled_from([1e-9, 1e300]))),
        }
    elif kind == "line":
        end = draw(st.one_of(st.lists(value, min_size=n, max_size=n), st.just(offset)))
        path |= {"start": offset, "end": end}
    else:
        k = draw(st.integers(2, 5))
        waypoints = [offset, *draw(st.lists(st.lists(value, min_size=n, max_size=n), min_size=k - 1, max_size=k - 1))]
        if draw(st.booleans()):
            waypoints[1] = list(waypoints[0])  # a repeated waypoint
        path["waypoints"] = waypoints
        if draw(st.booleans()):
            inner = draw(st.lists(st.sampled_from([1e-300, 1e-12, 0.5, 1.0 - 1e-12]), min_size=k - 2, max_size=k - 2))
            path["knots"] = [0.0, *sorted(inner), 1.0]
    return path


def per_joint(n: int, values: st.SearchStrategy[Any]) -> st.SearchStrategy[list[Any]]:
    return st.lists(values, min_size=n, max_size=n)


positive = st.one_of(st.sampled_from([0.5, 2.0, 11.0]), st.sampled_from([1e-12, 1e12]))


def hostile(n: int) -> dict[str, st.SearchStrategy[Any]]:
    """One hostile change each, by dotted key (the draws pick a few)."""
    return {
        "path": paths(n),
        "lifted.a": st.sampled_from([1e-300, 1e-12, 3e-4, 3e-2, 1.0, 1.999, 2.0, 1e3]),
        "lifted.poles": per_joint(3, st.sampled_from([-1e-300, -1e-9, -0.5, -1.0, -1e3, -1e9, 0.0])),
        "lifted.horizon_max": st.sampled_from([1, 50, 20000]),
        "lifted.dt_s": st.sampled_from([0.005, 0.1]),
        "planner.timing": st.sampled_from(["thesis", "optimal"]),
        "planner.energy_model": st.sampled_from(["linearized", "dynamic"]),
        "planner.v0": st.sampled_from([1e-300, 1.0, 1e6, 1e300]),
        "planner.v_max": st.sampled_from([1.01, 1e3, 1e300]),
        "planner.predict_every": st.sampled_from([1, 1000]),
        "planner.stride_nodes": st.sampled_from([3, 1024]),
        "planner.short_budget": st.sampled_from(["refuse", "stop"]),
        "planner.optimal.nodes": st.sampled_from([8, 64]),
        "planner.optimal.cold_iter": st.sampled_from([1, 4000]),
        "planner.optimal.kin_margin": st.sampled_from([0.0, 0.45]),
        "limits.joint_velocity_rad_s": per_joint(n, positive),
        "limits.joint_acceleration_rad_s2": per_joint(n, positive),
        "limits.joint_torque_nm": per_joint(n, positive),
        "limits.joint_position_rad": per_joint(
            n, st.tuples(st.sampled_from([-1e300, -1.0, 0.0]), st.sampled_from([1e-9, 1.0, 1e300]))
        ),
        "control.max_joint_velocity_rad_s": st.sampled_from([1e-12, 0.5, 100.0]),
        "budget.initial": st.sampled_from([1e-300, 1e-6, 1e6, 1e300]),
        "budget.measured_per_model": st.sampled_from([1e-300, 1.0, 1e300]),
        "loops.max_duration_s": st.sampled_from([1e-3, 30.0]),
        "guard.enabled": st.just(False),
        "guard.path_speed_step_max": st.just(0.05),
    }


def base(robot: str, timing: str) -> dict[str, Any]:
    """A small plannable configuration: the demo's, on a coarse grid, with ``robot`` and ``timing``."""
    n = JOINTS[robot]
    planner = dict(BASE["planner"]) | {
        "timing": timing,
        "short_budget": "finish",
        "optimal": {"nodes": 16, "cold_iter": 200, "iter_budget": 8, "kin_margin": 0.2},
    }
    return dict(BASE) | {
        "robot": {"model": robot},
        "path": {
            "kind": "sinusoid",
            "offset": [0.1] * n,
            "terms": [{"component": 0, "amplitude": 0.3, "omega_pi": 2.0}],
            "grid_n": 65,
        },
        "lifted": {"a": 3e-3, "dt_s": 0.02, "horizon_max": 2000},
        "planner": planner,
        "limits": {},
        "control": {"k_per_s": 1.0, "max_joint_velocity_rad_s": 2.0},
        "budget": {"source": "currents", "initial": 0.2, "measured_per_model": 1.0},
        "drives": {
            "interface": "virtual",
            "channel": "fuzz",
            "axes": [{"node_id": i + 1, "gear_ratio": 100.0} for i in range(n)],
        },
        "sim": {"enabled": True, "kt_nm_per_a": [0.02] * n},
        # the preparation bounds are what keeps each example short: a plan estimated to take longer
        # or to need more is refused before it is built
        "loops": {"max_duration_s": 120.0, "max_prepare_s": 2.0, "max_plan_mib": 64},
        "telemetry": {"enabled": False},
        "guard": {"enabled": True, "path_speed_step_max": 1.0},  # a 16-node optimal plan steps ṡ coarsely
    }


@st.composite
def configs(draw: st.DrawFn) -> dict[str, Any]:
    """:func:`base` with 0 to 4 hostile changes."""
    robot = draw(st.sampled_from(list(JOINTS)))
    n = JOINTS[robot]
    data = base(robot, draw(st.sampled_from(["thesis", "optimal"])))
    data = {k: (dict(v) if isinstance(v, dict) else v) for k, v in data.items()}
    changes = hostile(n)
    for key in draw(st.lists(st.sampled_from(sorted(changes)), max_size=4, unique=True)):
        *tables, last = key.split(".")
        node = data
        for t in tables:
            node[t] = dict(node[t])
            node = node[t]
        node[last] = draw(changes[key])
        if key == "lifted.poles":
            node.pop("a", None)
        if key == "lifted.a":
            node.pop("poles", None)
    if data["planner"]["energy_model"] == "dynamic":
        data["planner"]["energy_sum"] = "integral"
    return data


def check(data: dict[str, Any]) -> str:
    """``ebplan run``'s path to the first move on ``data``: "planned", or the refusal (asserted to
    be a configuration error naming a key)."""
    try:
        cfg = ServiceConfig.model_validate(data)
    except ValidationError as exc:
        message = format_validation_error(exc)
    else:
        try:
            ControllerService(cfg, EmbeddedDrives())
        except (ConfigError, MotionError, ServiceError) as exc:  # what ebplan run turns into exit 2
            message = str(exc)
        else:
            return "planned"
    assert message, "a refusal without a reason"
    assert KEY.search(message), f"the refusal names no configuration key: {message}"
    return message


def _demo(**changes: Any) -> dict[str, Any]:
    data = dict(BASE)
    data["telemetry"] = {"enabled": False}
    for dotted, v in changes.items():
        table, key = dotted.split("__")
        data[table] = dict(data[table]) | {key: v}
    return data


# the attacks of issue 22 and the cases these draws found, each pinned
FOUND = [
    _demo(path__terms=[]),  # ERR_NUMERIC on main (exit 4)
    _demo(path__terms=[{"component": 0, "amplitude": 1e6, "omega_pi": 4.0}]),  # 2.7 GiB on main
    _demo(control__max_joint_velocity_rad_s=1e-12),  # 23 GB on main
    _demo(path__grid_n=1_000_000),  # > 2.5 min on main
    _demo(path__kind="spline", path__waypoints=[[0.0] * 4, [0.1] * 4, [0.5] * 4], path__knots=[0.0, 1e-12, 1.0]),
    _demo(lifted__a=1e3),  # PlannerParameterError naming lifted.a_z
    _demo(lifted__a=1e-300),  # an eigenvalue 0 in doubles
    _demo(budget__initial=1e300, budget__measured_per_model=1e-300),  # an infinite budget
    _demo(path__terms=[{"component": 1, "amplitude": 1e300, "omega_pi": 1e-9}]),  # torque tables overflow
]


@pytest.mark.parametrize("data", FOUND, ids=lambda d: str(d["path"].get("terms", d["path"].get("kind")))[:40])
def test_the_found_cases_are_refused_naming_a_key(data: dict[str, Any]) -> None:
    assert check(data) != "planned"


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(data=configs())
def test_a_schema_valid_config_plans_or_is_refused_naming_a_key(data: dict[str, Any]) -> None:
    event(check(data).split(":")[0][:40])  # --hypothesis-show-statistics: which refusals the draws reach


@pytest.mark.slow
@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(data=configs())
def test_many_schema_valid_configs_plan_or_are_refused_naming_a_key(data: dict[str, Any]) -> None:
    check(data)


def test_the_demo_still_plans() -> None:
    """The pinned cases' base is plannable: the test can tell a refusal from a plan."""
    data = _demo()
    data["loops"] = dict(data["loops"]) | {"max_prepare_s": 30.0}
    assert check(data) == "planned"


@pytest.mark.parametrize("timing", ["thesis", "optimal"])
@pytest.mark.parametrize("robot", list(JOINTS))
def test_the_draws_base_plans(robot: str, timing: str) -> None:
    """Every draw starts from a configuration that plans: a refusal is the hostile change's (a
    schema change that refused the base would make every draw pass for nothing)."""
    assert check(base(robot, timing)) == "planned"
