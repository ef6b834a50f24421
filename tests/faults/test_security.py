"""Security: by default the service listens on loopback only; an ACL on the router (a Python
Zenoh session in router mode standing in for zenohd) denies a client's command put and passes
its telemetry. ``systemd-analyze security`` of the unit is checked in tests/deploy."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from controller.telemetry import ZenohSettings, open_session
from tests.support.processes import ROOT, free_port, wait_for

pytestmark = pytest.mark.integration
LISTEN = "0A"  # TCP_LISTEN in /proc/net/tcp
LOOPBACK4 = "0100007F"  # 127.0.0.1, little-endian hex
LOOPBACK6 = "00000000000000000000000001000000"  # ::1


def listening(pid: int) -> list[tuple[str, str]]:
    """(protocol, local address) of every listening TCP / bound UDP socket of ``pid``."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = fd.readlink().as_posix()
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    found = []
    for proto in ("tcp", "tcp6", "udp", "udp6"):
        for line in Path(f"/proc/{pid}/net/{proto}").read_text().splitlines()[1:]:
            f = line.split()
            local, state, inode = f[1], f[3], f[9]
            if inode not in inodes:
                continue
            if proto.startswith("tcp") and state != LISTEN:
                continue
            found.append((proto, local))
    return found


def test_the_shipped_service_listens_on_loopback_only(tmp_path: Path) -> None:
    # the embedded demo with the shipped config on a free port (stopped by SIGTERM once checked; a
    # shorter loops.max_duration_s is refused now: the plan takes longer, config/bounds.py)
    port = free_port()
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "controller.cli",
            "run",
            "--set",
            f'telemetry.listen=["tcp/127.0.0.1:{port}"]',
            "--set",
            f'drives.channel="sec-{port}"',
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        assert wait_for(lambda: proc.poll() is not None or bool(listening(proc.pid)), 30), "nothing listening"
        time.sleep(1.0)  # running: every socket is open by now
        assert proc.poll() is None
        sockets = listening(proc.pid)
        assert sockets, "expected the Zenoh listener"
        for proto, local in sockets:
            addr = local.split(":")[0]
            assert addr in (LOOPBACK4, LOOPBACK6), (proto, local, sockets)
        proc.send_signal(signal.SIGTERM)
        proc.wait(30)
    finally:
        if proc.stdout:
            proc.stdout.close()
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
    assert proc.returncode == 0


def test_the_default_listen_endpoint_is_loopback() -> None:
    from controller.config import TelemetryConfig, load_service_config

    assert TelemetryConfig().listen == ["tcp/127.0.0.1:7447"]
    assert all("127.0.0.1" in e or "[::1]" in e for e in load_service_config().telemetry.listen)


def test_router_acl_denies_the_command_put_and_passes_telemetry(tmp_path: Path) -> None:
    port = free_port()
    acl = {
        "enabled": True,
        "default_permission": "allow",
        "rules": [
            {
                "id": "no-cmd",
                "permission": "deny",
                "flows": ["ingress"],
                "messages": ["put", "delete"],
                "key_exprs": ["ebplan/*/cmd/**"],
            }
        ],
        "subjects": [{"id": "loopback-clients", "interfaces": ["lo"]}],
        "policies": [{"rules": ["no-cmd"], "subjects": ["loopback-clients"]}],
    }
    router = open_session(
        ZenohSettings(mode="router", listen=(f"tcp/127.0.0.1:{port}",), extra={"access_control": acl})
    )
    got: list[str] = []
    lock = threading.Lock()

    def on(sample: object) -> None:
        with lock:
            got.append(str(sample.key_expr))  # type: ignore[attr-defined]

    # the service side: a peer connected to the router, subscribed to everything of the robot
    robot = open_session(ZenohSettings(mode="peer", listen=(), connect=(f"tcp/127.0.0.1:{port}",)))
    sub = robot.declare_subscriber("ebplan/tetis/**", on)
    client = open_session(ZenohSettings(mode="client", listen=(), connect=(f"tcp/127.0.0.1:{port}",)))
    try:
        time.sleep(0.5)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and "ebplan/tetis/ui/ping" not in got:
            client.put("ebplan/tetis/cmd/stop", b"{}")
            client.put("ebplan/tetis/ui/ping", b"{}")
            time.sleep(0.1)
        for _ in range(5):
            client.put("ebplan/tetis/cmd/stop", b"{}")
        time.sleep(0.5)
        with lock:
            seen = set(got)
        assert "ebplan/tetis/ui/ping" in seen  # telemetry-like traffic passes
        assert "ebplan/tetis/cmd/stop" not in seen  # the command put is denied at the router
    finally:
        sub.undeclare()  # type: ignore[no-untyped-call]
        client.close()  # type: ignore[no-untyped-call]
        robot.close()  # type: ignore[no-untyped-call]
        router.close()  # type: ignore[no-untyped-call]
