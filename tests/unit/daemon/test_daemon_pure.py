"""The daemon's pure parts: the state machine tables (and docs/service.md holding them), the
command protocol and its shipped JSON Schemas, the lease, the slow moves' setpoints."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from controller.config import ServiceConfig, load_service_config
from controller.daemon.lease import LeaseError, Leases
from controller.daemon.moves import Jog, Setpoint, Trapezoid
from controller.daemon.protocol import SCHEMA_DIR, RequestError, RunRequest, json_schemas, parse_request
from controller.daemon.runs import run_config
from controller.daemon.states import ACCEPTS, TRANSITIONS, WHY, Command, State, commands_table, markdown_table

ROOT = Path(__file__).resolve().parents[3]


def test_every_transition_is_explained_and_every_state_reachable() -> None:
    for src, dsts in TRANSITIONS.items():
        for dst in dsts:
            assert (src, dst) in WHY
    reached = {dst for dsts in TRANSITIONS.values() for dst in dsts} | {State.STARTING, State.SHUTTING_DOWN}
    assert reached == set(State)
    assert set(ACCEPTS) == set(Command)
    # only enable powers the drives; nothing from idle moves
    assert TRANSITIONS[State.IDLE] == {State.ENABLING, State.RELOADING}
    assert TRANSITIONS[State.FAULT] == {State.RESETTING}


def test_docs_hold_the_state_machine_tables() -> None:
    doc = (ROOT / "docs" / "service.md").read_text()
    assert markdown_table() in doc
    assert commands_table() in doc


def test_the_shipped_json_schemas_are_generated_from_the_models() -> None:
    for name, schema in json_schemas().items():
        assert json.loads((SCHEMA_DIR / name).read_text()) == schema, "python -m controller.daemon.protocol"


def test_requests_parse_and_bad_ones_name_the_field() -> None:
    req = parse_request("run", '{"client": "c", "args": {"path": "short", "budget": 0.3}}')
    assert isinstance(req, RunRequest)  # the typed union: the command picks the model
    assert req.args.budget == 0.3
    assert parse_request("enable", "").command == "enable"
    for command, payload, text in (
        ("jog", '{"args": {"axis": 0, "velocity_rad_s": 0.1}}', "jog.args.axis"),
        ("run", '{"args": {"budget": -1}}', "budget"),
        ("run", '{"args": {"budget": NaN}}', "budget"),
        ("enable", '{"command": "run"}', "the key says"),
        ("enable", "[1]", "JSON object"),
        ("enable", '{"args": {"x": 1}}', "x"),
        ("launch", "{}", "command"),
    ):
        with pytest.raises(RequestError, match=text):
            parse_request(command, payload)


def test_the_schema_validates_what_the_models_accept() -> None:
    jsonschema = pytest.importorskip("jsonschema")
    schema = json_schemas()["command.schema.json"]
    jsonschema.validate({"command": "jog", "args": {"axis": 1, "velocity_rad_s": 0.1}}, schema)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({"command": "jog", "args": {"axis": 0, "velocity_rad_s": 0.1}}, schema)


def test_one_lease_at_a_time_renewed_by_commands_and_expiring() -> None:
    leases = Leases(2.0, 10.0)
    a = leases.acquire("a", 0.0)
    with pytest.raises(LeaseError, match="held by 'a'"):
        leases.acquire("b", 1.0)
    with pytest.raises(LeaseError, match="held by 'a'"):
        leases.check("wrong", 1.0)
    assert leases.check(a.token, 1.5).expires == 3.5  # a command renews it
    assert leases.expire(3.0) is None
    assert leases.expire(3.6) is a
    assert leases.held(3.6) is None
    b = leases.acquire("b", 3.7, ttl_s=1.0)
    with pytest.raises(LeaseError, match="lease_max_s"):
        leases.renew(b.token, 3.8, ttl_s=60.0)
    leases.release(b.token, 3.9)
    with pytest.raises(LeaseError, match="no lease"):
        leases.check(b.token, 4.0)


def test_the_goto_trapezoid_keeps_its_speed_and_acceleration_and_arrives() -> None:
    start, end = np.array([0.0, 1.0]), np.array([0.5, 0.0])
    trap = Trapezoid(start, end, v_max=0.2, a_max=0.5)
    sp = Setpoint.zeros(2)
    dt = 0.02
    qs = []
    for k in range(int(trap.duration_s / dt) + 3):
        done = trap.sample(k * dt, sp)
        assert np.all(np.abs(sp.qd) <= 0.2 + 1e-9)
        assert np.all(np.abs(sp.qdd) <= 0.5 + 1e-9)
        qs.append(sp.q.copy())
    assert done
    assert np.allclose(qs[-1], end)
    speed = np.abs(np.diff(np.array(qs), axis=0)) / dt
    assert np.max(speed) <= 0.2 + 1e-6
    assert trap.duration_s == pytest.approx(1.0 / 0.2 + 0.2 / 0.5)  # distance 1 rad at 0.2 rad/s


def test_jog_stops_short_of_the_limit() -> None:
    jog = Jog(np.array([-1.0]), np.array([0.3]), acceleration=1.0, margin=0.02, dt_s=0.02)
    sp = Setpoint.zeros(1)
    jog.start(sp, sp.q, 0, 0.2)
    for _ in range(400):
        jog.step(sp)
    assert jog.at_limit
    assert sp.q[0] <= 0.28 + 1e-9
    assert sp.qd[0] == pytest.approx(0.0, abs=0.03)
    jog.halt(sp)
    assert sp.qd[0] == 0.0


def test_a_joint_outside_its_range_holds_there_and_jogs_only_back_toward_it() -> None:
    """Before the zero offsets are set (the commissioning's sign step) a joint can read 0 rad
    outside a range of [0.5, 2]: the hold must not fault, a jog away must not move it, a jog
    back toward the range must (before, enabling there faulted the daemon at once)."""
    from controller.robot.limits import JointLimits
    from controller.service.guard import GuardLimits, SetpointGuard

    limits = JointLimits.none(1).replaced(position=[(0.5, 2.0)], velocity=[2.0], acceleration=[10.0])
    guard = SetpointGuard(GuardLimits.of(limits, path_speed_step=0.05, tracking_error=0.3, dt_s=0.02))
    zero = np.zeros(1)
    assert guard.check_setpoint(zero, zero, zero, 0.0, 0.0) != 0  # the configured limits: outside
    guard.reset()
    guard.allow_from(zero)
    assert guard.check_setpoint(zero, zero, zero, 0.0, 0.0) == 0  # holding where it stands
    assert guard.check_setpoint(np.array([1.0]), zero, zero, 0.0, 0.0) == 0  # back inside
    assert guard.check_setpoint(np.array([-0.1]), zero, zero, 0.0, 0.0) != 0  # further out: tripped
    guard.reset()
    guard.allow_from(np.array([1.0]))  # from a pose within the range: the configured bounds again
    assert guard.check_setpoint(zero, zero, zero, 0.0, 0.0) != 0

    jog = Jog(np.array([0.5]), np.array([2.0]), acceleration=1.0, margin=0.02, dt_s=0.02)
    sp = Setpoint.zeros(1)
    jog.allow_from(sp.q)
    jog.start(sp, sp.q, 0, -0.1)  # away from the range
    for _ in range(100):
        jog.step(sp)
    assert sp.q[0] == 0.0
    jog.start(sp, sp.q, 0, 0.1)  # toward it
    for _ in range(100):
        jog.step(sp)
    assert 0.05 < sp.q[0] < 0.25  # moving inward at its speed, no jump onto the limit


def test_a_run_config_is_validated_like_the_file() -> None:
    base: ServiceConfig = load_service_config(ROOT / "tests" / "service" / "daemon_config.toml")
    name, cfg = run_config(base, "short", None, 0.4, "currents")
    assert name == "short"
    assert cfg.path.terms[0].amplitude == 0.5
    assert (cfg.budget.initial, cfg.budget.source) == (0.4, "currents")
    with pytest.raises(ValueError, match="no such path"):
        run_config(base, "nope", None, None, None)
    with pytest.raises(ValueError, match=r"path\.kind"):
        run_config(base, None, {"kind": "spiral"}, None, None)
    with pytest.raises(ValueError, match="one component per drive axis"):
        run_config(base, None, {"kind": "sinusoid", "space": "joint", "offset": [0.0], "terms": []}, None, None)
