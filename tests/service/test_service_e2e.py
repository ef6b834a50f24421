"""End to end: the service in a subprocess, simulated EPOS2 drives (moving a simulated Tetis) in
another, both on the 127.0.0.1 socketcand hub in a third; a Zenoh subscriber and a fake
systemd notify socket in the test."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from controller.telemetry import ZenohSettings, query_config, subscribe
from tests.support.outputs import run_summary
from tests.support.processes import NotifySocket, free_port, spawn, stop

pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[2]
CONFIG = Path(__file__).with_name("e2e_config.toml")
Q0 = ["0", "-0.44", "1.8", "-1.37"]


@pytest.fixture
def drives() -> Iterator[int]:
    """The hub and the simulated drives (own processes); yields the hub's port."""
    hub = spawn("sim.devices.socketcand_hub", "--port", "0")
    assert hub.stdout is not None
    port = int(hub.stdout.readline().split()[2])
    sim = spawn(
        "sim.devices.epos2",
        "--interface",
        "socketcand",
        "--port",
        str(port),
        "--channel",
        "can0",
        "--gear",
        "100",
        "--nodes",
        "1",
        "2",
        "3",
        "4",
        "--robot",
        "tetis",
        "--payload-kg",
        "0.2",
        "--q0",
        *Q0,
    )
    try:
        assert sim.stdout is not None
        assert sim.stdout.readline().strip() == "ready"
        yield port
    finally:
        stop(sim)
        stop(hub)


class Telemetry:
    """Collects the service's samples through a Zenoh peer session connected to it."""

    def __init__(self, port: int) -> None:
        self.settings = ZenohSettings(listen=(), connect=(f"tcp/127.0.0.1:{port}",))
        self.samples: list[tuple[str, dict[str, Any]]] = []
        self.session, self.sub = subscribe(self.settings, "ebplan/e2e", self._on)

    def _on(self, stream: str, payload: dict[str, Any]) -> None:
        self.samples.append((stream, payload))

    def stream(self, name: str) -> list[dict[str, Any]]:
        return [p for s, p in list(self.samples) if s == name]

    def close(self) -> None:
        self.sub.undeclare()  # type: ignore[no-untyped-call]
        self.session.close()  # type: ignore[no-untyped-call]


def start_service(
    tmp_path: Path, hub_port: int, zenoh_port: int, *extra: str
) -> tuple[subprocess.Popen[str], NotifySocket]:
    notify = NotifySocket(tmp_path / "notify.sock")
    env = dict(os.environ, NOTIFY_SOCKET=str(tmp_path / "notify.sock"), WATCHDOG_USEC="1000000")
    env.pop("WATCHDOG_PID", None)
    proc = spawn(
        "controller.cli",
        "run",
        "--config",
        str(CONFIG),
        "--out",
        str(tmp_path / "out"),
        "--set",
        f"drives.port={hub_port}",
        "--set",
        f'telemetry.listen=["tcp/127.0.0.1:{zenoh_port}"]',
        *extra,
        env=env,
    )
    return proc, notify


def test_path_completes_with_the_budget_used_and_telemetry_and_notify(tmp_path: Path, drives: int) -> None:
    zport = free_port()
    proc, notify = start_service(tmp_path, drives, zport)
    tele = Telemetry(zport)
    try:
        config = None
        deadline = time.monotonic() + 20
        while config is None and time.monotonic() < deadline and proc.poll() is None:
            config = query_config(tele.session, "ebplan/e2e", timeout_s=0.5)
            time.sleep(0.1)
        out, _ = proc.communicate(timeout=90)
    finally:
        tele.close()
        notify.close()
        stop(proc)
    assert proc.returncode == 0, out
    summary = run_summary(tmp_path / "out" / "latest" / "summary.json")  # the one schema
    assert summary["kind"] == "run"
    assert summary["completed"], summary["reason"]
    assert abs(summary["budget_left_fraction"]) < 0.01, summary
    assert summary["axes_disabled"]
    # telemetry arrived: planner and joint streams, status transitions, the config queryable
    planner = tele.stream("planner")
    assert len(planner) > 100
    assert planner[-1]["s"] == pytest.approx(1.0)
    assert len(tele.stream("joints")) > 100
    states = [p["state"] for p in tele.stream("status")]
    assert "running" in states
    assert states[-1] == "stopping"
    assert config is not None
    assert config["telemetry"]["robot_id"] == "e2e"
    # systemd: READY, a watchdog from the control loop, STOPPING
    msgs = notify.messages
    ready = next(i for i, m in enumerate(msgs) if m.startswith("READY=1"))
    assert sum(m == "WATCHDOG=1" for m in msgs[ready:]) >= 5
    # STOPPING=1 comes after READY; the ramp to zero may still send WATCHDOG=1 after it
    assert msgs.index("STOPPING=1") > ready


def test_sigterm_mid_path_stops_the_axes_and_exits_zero(tmp_path: Path, drives: int) -> None:
    zport = free_port()
    proc, notify = start_service(tmp_path, drives, zport)
    tele = Telemetry(zport)
    try:
        deadline = time.monotonic() + 40
        while time.monotonic() < deadline and proc.poll() is None:
            planner = tele.stream("planner")
            if planner and planner[-1]["s"] > 0.2:
                break
            time.sleep(0.05)
        assert proc.poll() is None, "the service ended before s reached 0.2"
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=30)
    finally:
        tele.close()
        notify.close()
        stop(proc)
    assert proc.returncode == 0, out
    summary = json.loads((tmp_path / "out" / "latest" / "summary.json").read_text())
    assert not summary["completed"]
    assert summary["reason"].startswith("stop requested")
    assert summary["axes_disabled"]  # ramped to zero and disabled (CiA 402 switch-on disabled)
    assert "STOPPING=1" in notify.messages


def test_bad_configuration_exits_2_before_starting(tmp_path: Path) -> None:
    proc = spawn("controller.cli", "run", "--config", str(CONFIG), "--set", "planner.mu=-1", "--set", "drives.axes=[]")
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 2
    assert "planner.mu" in out
