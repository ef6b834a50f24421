"""Security of the command interface: the daemon (embedded simulated drives, its own process) logs
peers in with user/password and its access control keeps the commands to the operators. A peer
without credentials, one with a wrong password, and one with credentials outside the ACL get
nothing accepted (the robot does not move); the operator does. The shipped daemon listens on
loopback only."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from controller.config import load_service_config
from controller.daemon.security import SecurityError, command_security
from tests.faults.test_security import LOOPBACK4, LOOPBACK6, listening
from tests.support.daemon import DAEMON_CONFIG, Source, embedded_daemon, write_users
from tests.support.processes import ROOT, free_port, stop

pytestmark = pytest.mark.integration


def test_only_the_authenticated_operator_can_command(tmp_path: Path) -> None:
    proc, zport = embedded_daemon(tmp_path)
    operator = Source(zport, "operator", name="operator")
    try:
        assert operator.wait(40), "no daemon"
        operator.wait_state("idle", 30)
        # no credentials, a wrong password: no link at all (the daemon's token is never seen)
        for user, password in ((None, None), ("operator", "wrong"), ("intruder", "x")):
            peer = Source(zport, user, password, name=f"peer-{user}")
            try:
                assert not peer.wait(1.5), user
                assert peer.send("lease", timeout=1.0, action="acquire") is None
                assert peer.send("enable", timeout=1.0) is None
                assert peer.send("stop", timeout=1.0) is None
            finally:
                peer.close()
        # a user of the file but not an operator: connected, may read the state, commands dropped
        viewer = Source(zport, "viewer", name="viewer")
        try:
            assert viewer.wait(10)
            assert viewer.state()["state"] == "idle"
            commands: list[tuple[str, dict[str, Any]]] = [
                ("lease", {"action": "acquire"}),
                ("enable", {}),
                ("run", {}),
                ("stop", {}),
                ("shutdown", {}),
            ]
            for command, args in commands:  # args: the command's JSON arguments (Source.send's **args)
                assert viewer.send(command, timeout=1.0, **args) is None, command
        finally:
            viewer.close()
        state = operator.state()
        assert state["state"] == "idle"
        assert state["lease"] is None
        assert state["seq"] == 1
        # the operator: accepted, the robot enabled
        operator.acquire()
        assert operator.ok("enable")["state"] == "ready"
        operator.ok("shutdown")
        out, _ = proc.communicate(timeout=30)
    finally:
        operator.close()
        stop(proc)
    assert proc.returncode == 0, out
    assert "shut down: shutdown (from operator)" in out


def test_the_daemon_listens_on_loopback_only(tmp_path: Path) -> None:
    proc, zport = embedded_daemon(tmp_path)
    try:
        source = Source(zport)
        try:
            assert source.wait(40)
        finally:
            source.close()
        sockets = listening(proc.pid)
        assert sockets
        assert all(local.split(":")[0] in (LOOPBACK4, LOOPBACK6) for _, local in sockets), sockets
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=30)
    finally:
        stop(proc)
    assert proc.returncode == 0, out


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ([], "commands.users_file: needed"),
        (["commands.users_file=USERS", "commands.operators=[]"], "commands.operators: name the users"),
        (["commands.users_file=USERS", 'commands.operators=["root"]'], "['root'] not in commands.users_file"),
        (['commands.auth="none"'], "only with the embedded simulation"),
        (["commands.users_file=USERS", "telemetry.zenoh={access_control={enabled=false}}"], "sets its own"),
    ],
)
def test_an_unsecured_command_interface_is_refused(tmp_path: Path, overrides: list[str], message: str) -> None:
    users = write_users(tmp_path)
    sets = [o.replace("USERS", f'"{users}"') for o in overrides]
    cfg = load_service_config(DAEMON_CONFIG, sets)
    with pytest.raises(SecurityError, match=message.replace("[", r"\[").replace("]", r"\]")):
        command_security(cfg)


def test_serve_refuses_a_real_robot_without_a_login(tmp_path: Path) -> None:
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "controller.cli",
            "serve",
            "--config",
            str(DAEMON_CONFIG),
            "--set",
            'commands.auth="none"',
            "--set",
            f'telemetry.listen=["tcp/127.0.0.1:{free_port()}"]',
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 2
    assert "configuration error" in proc.stderr
    assert "commands.auth" in proc.stderr
