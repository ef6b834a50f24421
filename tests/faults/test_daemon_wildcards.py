"""Wildcard key expressions never reach a command or the budget: the daemon (simulated EPOS2 drives
in another process behind the 127.0.0.1 socketcand hub, ``commands.auth = "usrpwd"``) is attacked
with every wildcard form (``*``, ``**``, ``$*`` and a partial ``le$*`` in every chunk position of
every command key and of the battery key, plus whole-key forms such as ``**/lease``) by a viewer
that knows the operator's lease token, by the operator itself, and by the battery's own publisher.

Before the allow-list ACL and the exact-key check (issue 22), a viewer's query on
``ebplan/e2e/*/lease`` was answered "lease acquired" and ``*/enable`` enabled the drives. Here no
wildcard query gets a reply, no wildcard put is taken as a battery reading, and the drives, sampled
every 20 ms throughout, never leave SWITCH_ON_DISABLED (nor move once the operator enabled them).
"""

from __future__ import annotations

import json
import time
from typing import Any

import pytest
import zenoh

from controller.daemon.states import Command
from controller.telemetry import ZenohSettings, open_session
from tests.support.daemon import PREFIX, DaemonRig, DriveWatch, Source, login, until

pytestmark = pytest.mark.integration

RESERVOIR = (
    "--set",
    'budget.source="reservoir"',
    "--set",
    "budget.reservoir_timeout_s=2.0",
    "--set",
    'commands.budget_publishers=["battery"]',
)
#: what each command asks of a successful attack (the command's JSON arguments)
ARGS: dict[str, dict[str, Any]] = {
    "lease": {"action": "acquire"},
    "run": {"path": "short", "budget": 1.8},
    "budget": {"budget": 5.0},
    "goto-start": {"path": "short"},
    "jog": {"axis": 1, "velocity_rad_s": 0.15},
}


def wildcard_forms(key: str) -> list[str]:
    """Every wildcard spelling that intersects ``key`` (and is not ``key``): ``*``, ``**``, ``$*``
    and a partial ``<head>$*`` in each chunk position, and whole-key forms; only the ones Zenoh
    accepts as key expressions (``**/**`` is not canonical, for one)."""
    chunks = key.split("/")
    forms: set[str] = {"**", f"**/{chunks[-1]}", f"{chunks[0]}/**", "/".join([*chunks[:-1], "**"])}
    for i, chunk in enumerate(chunks):
        for wild in ("*", "**", "$*", f"{chunk[:1]}$*", f"$*{chunk[-1:]}"):
            forms.add("/".join([*chunks[:i], wild, *chunks[i + 1 :]]))
        forms.add("/".join(["**", *chunks[i:]]))
    valid: set[str] = set()
    for form in forms:
        try:  # a lone ``$*`` chunk is spelled ``*`` in canon form; Zenoh's API refuses the other spelling
            valid.add(str(zenoh.KeyExpr.autocanonize(form)))
        except zenoh.ZError:
            continue
    return sorted(valid - {key})


def command_keys() -> list[str]:
    return [f"{PREFIX}/cmd/{c}" for c in Command]


class Peer:
    """A raw Zenoh session logged in as ``user``: queries and puts on any key expression."""

    def __init__(self, port: int, user: str) -> None:
        settings = ZenohSettings(listen=(), connect=(f"tcp/127.0.0.1:{port}",), extra=login(user))
        self.session = open_session(settings)

    def replies(self, keys: list[tuple[str, str]], timeout: float = 2.0) -> dict[str, int]:
        """Sends every (key, payload) query at once; the replies each got (0 everywhere is the aim)."""
        pending = [(key, self.session.get(key, payload=body, timeout=timeout)) for key, body in keys]
        return {key: sum(1 for r in handler if r.ok is not None) for key, handler in pending}

    def put(self, key: str, value: dict[str, Any]) -> None:
        self.session.put(key, json.dumps(value))

    def close(self) -> None:
        self.session.close()  # type: ignore[no-untyped-call]


def test_wildcard_forms_of_the_command_keys(daemon_rig: DaemonRig) -> None:
    rig = daemon_rig
    forms = [(k, form) for k in command_keys() for form in wildcard_forms(k)]
    assert len({f for _, f in forms}) > 150  # the forms, de-duplicated across commands
    for k in command_keys():  # each chunk position of each key: *, ** and a partial <head>$*
        chunks = k.split("/")
        for i, chunk in enumerate(chunks):
            for wild in ("*", "**", f"{chunk[:1]}$*"):
                assert "/".join([*chunks[:i], wild, *chunks[i + 1 :]]) in {f for _, f in forms}, (k, i, wild)
    rig.start_daemon(*RESERVOIR)
    op = Source(rig.zport, "operator", name="operator")
    viewer = Peer(rig.zport, "viewer")
    operator_raw = Peer(rig.zport, "operator")
    watch = DriveWatch(rig)
    try:
        assert op.wait(30)
        op.wait_state("idle", 30)
        op.acquire(ttl_s=30.0)
        seq = op.state()["seq"]

        def attack(peer: Peer, exact_too: bool) -> dict[str, int]:
            # the operator's lease token, leaked: the attack has everything but the key
            queries = []
            for key in command_keys():
                name = key.rsplit("/", 1)[-1]
                body = json.dumps({"client": "operator", "lease": op.token, "args": ARGS.get(name, {})})
                queries += [(form, body) for form in wildcard_forms(key)]
                if exact_too:
                    queries.append((key, body))
            got = peer.replies(queries)
            return {k: n for k, n in got.items() if n}

        # idle: the viewer (exact keys too: its ACL allows no command) and the operator's wildcards
        assert attack(viewer, exact_too=True) == {}
        assert attack(operator_raw, exact_too=False) == {}
        state = op.state()
        assert (state["state"], state["seq"], state["lease"]["holder"]) == ("idle", seq, "operator")
        # enabled and at the path start: nothing a wildcard sends moves the robot
        op.ok("enable")
        op.ok("goto-start", path="short")
        op.wait_state("ready", 30)
        time.sleep(0.3)
        watch.max_demand = 0.0
        seq = op.state()["seq"]
        assert attack(viewer, exact_too=True) == {}
        assert attack(operator_raw, exact_too=False) == {}
        time.sleep(0.3)
        state = op.state()
        assert (state["state"], state["seq"]) == ("ready", seq), state
        assert watch.max_demand == 0.0, "a wildcard command moved a joint"
        # the operator's own jog, on the exact key, does move (the watch sees motion)
        op.ok("jog", axis=1, velocity_rad_s=0.15)
        assert until(lambda: watch.max_demand > 0.0, 2.0)
        print(  # noqa: T201 - the figures of the closing note (-s)
            f"wildcard command forms: {len(forms)} per peer and state; drive states seen {sorted(watch.states)}"
        )
    finally:
        watch.stop()
        viewer.close()
        operator_raw.close()
        op.close()
    assert watch.states <= {"SWITCH_ON_DISABLED", "READY_TO_SWITCH_ON", "SWITCHED_ON", "OPERATION_ENABLED"}


def test_only_the_budget_publisher_sets_the_reservoir_budget(daemon_rig: DaemonRig) -> None:
    rig = daemon_rig
    battery_key = f"{PREFIX}/battery"
    rig.start_daemon(*RESERVOIR)
    op = Source(rig.zport, "operator", name="operator")
    peers = {user: Peer(rig.zport, user) for user in ("viewer", "operator", "battery")}
    watch = DriveWatch(rig)
    try:
        assert op.wait(30)
        op.wait_state("idle", 30)
        op.acquire(ttl_s=30.0)
        op.ok("enable")
        op.ok("goto-start", path="short")
        op.wait_state("ready", 30)
        forms = wildcard_forms(battery_key)
        assert len(forms) >= 12
        # every wildcard form from everyone, the exact key from the two who may not publish it
        for _ in range(3):
            for user, peer in peers.items():
                for form in forms + ([battery_key] if user != "battery" else []):
                    peer.put(form, {"joules": 1000.0})
            time.sleep(0.2)
        refused = op.refused("run", path="short")
        assert "no fresh reading" in refused["reason"], refused
        assert op.state()["state"] == "ready"
        # the budget publisher, on the exact key: the run starts on its reading
        peers["battery"].put(battery_key, {"joules": 0.3})  # the budget of the e2e config
        time.sleep(0.3)
        op.ok("run", path="short")
        op.ok("stop")
        op.wait_state("ready", 30)
    finally:
        watch.stop()
        for peer in peers.values():
            peer.close()
        op.close()
