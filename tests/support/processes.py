"""The fault-injection rig: the service (``ebplan run``) in a subprocess, simulated EPOS2 drives in
another (``python -m sim.devices.epos2 --report FILE``: their state as JSON, EMCY injected through
stdin), both behind the 127.0.0.1 socketcand hub in a third; a Zenoh peer session in the test to
watch telemetry and publish the battery; a fake systemd NOTIFY_SOCKET."""

from __future__ import annotations

import io
import json
import os
import random
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from controller.telemetry import subscribe, tool_settings

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "tests" / "service" / "e2e_config.toml"
Q0 = ["0", "-0.44", "1.8", "-1.37"]
NODES = (1, 2, 3, 4)
PREFIX = "ebplan/e2e"


def free_port() -> int:
    """A TCP port on 127.0.0.1 free now, for a process started next to listen on.

    Not from the kernel's ephemeral range (``bind(0)`` would give one): every outgoing connection
    on the machine takes its local port from there, so a port picked there can be taken before the
    process binds it. Below that range only a program that binds an explicit port competes."""
    try:
        low = int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        low = 32768  # Linux's default
    rng = random.SystemRandom()
    for _ in range(200):
        port = rng.randrange(10000, max(low, 10001))
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
            return port
    raise RuntimeError("no free TCP port on 127.0.0.1 below the ephemeral range after 200 tries")


def spawn(*args: str, env: dict[str, str] | None = None) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", *args],
        cwd=ROOT,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
    )


def stop(proc: subprocess.Popen[str]) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
    for stream in (proc.stdin, proc.stdout):
        if stream:
            stream.close()


def wait_for(pred: Callable[[], bool], timeout: float, step: float = 0.02) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(step)
    return pred()


class NotifySocket:
    """A datagram socket standing in for systemd's NOTIFY_SOCKET."""

    def __init__(self, path: Path) -> None:
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(str(path))
        self.sock.settimeout(0.2)
        self.messages: list[str] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self.messages.append(self.sock.recv(4096).decode())
            except TimeoutError:
                continue
            except OSError:
                return

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.sock.close()


class Watcher:
    """A Zenoh peer connected to the service: collects samples, may publish (the battery)."""

    def __init__(self, port: int, on_sample: Callable[[str, dict[str, Any]], None] | None = None) -> None:
        self.settings = tool_settings([f"tcp/127.0.0.1:{port}"])
        self.samples: list[tuple[str, dict[str, Any]]] = []
        self._extra = on_sample
        self.session, self.sub = subscribe(self.settings, PREFIX, self._on)

    def _on(self, stream: str, payload: dict[str, Any]) -> None:
        self.samples.append((stream, payload))
        if self._extra is not None:
            self._extra(stream, payload)

    def stream(self, name: str) -> list[dict[str, Any]]:
        return [p for s, p in list(self.samples) if s == name]

    def s(self) -> float:
        planner = self.stream("planner")
        return float(planner[-1]["s"]) if planner else -1.0

    def put(self, key: str, payload: dict[str, Any] | str) -> None:
        text = payload if isinstance(payload, str) else json.dumps(payload)
        self.session.put(key, text.encode())

    def close(self) -> None:
        self.sub.undeclare()  # type: ignore[no-untyped-call]
        self.session.close()  # type: ignore[no-untyped-call]


class Rig:
    """Hub + simulated drives (with a JSON report) + helpers to run the service against them."""

    def __init__(self, tmp_path: Path) -> None:
        self.tmp = tmp_path
        self.report_path = tmp_path / "drives.json"
        self.hub = spawn("sim.devices.socketcand_hub", "--port", "0")
        assert self.hub.stdout is not None
        self.hub_port = int(self.hub.stdout.readline().split()[2])
        self.sim = spawn(
            "sim.devices.epos2",
            "--interface",
            "socketcand",
            "--port",
            str(self.hub_port),
            "--channel",
            "can0",
            "--gear",
            "100",
            "--nodes",
            *map(str, NODES),
            "--robot",
            "tetis",
            "--payload-kg",
            "0.2",
            "--q0",
            *Q0,
            "--report",
            str(self.report_path),
        )
        assert self.sim.stdout is not None
        assert self.sim.stdout.readline().strip() == "ready"
        assert wait_for(self.report_path.exists, 5)
        self.proc: subprocess.Popen[str] | None = None
        self.notify: NotifySocket | None = None
        self.watcher: Watcher | None = None
        self.zport = free_port()
        self.out_base = tmp_path / "out"  #: the service's --out: each run makes its directory in it

    @property
    def out_dir(self) -> Path:
        """The directory of the latest run (``--out BASE/latest``)."""
        return (self.out_base / "latest").resolve()

    # -- the drives --------------------------------------------------------------------------
    def report(self) -> dict[str, Any]:
        for _ in range(20):
            try:
                data: dict[str, Any] = json.loads(self.report_path.read_text())
                return data
            except (json.JSONDecodeError, FileNotFoundError):
                time.sleep(0.01)
        raise AssertionError("no drive report")

    def drives(self) -> list[dict[str, Any]]:
        drives: list[dict[str, Any]] = self.report()["drives"]
        return drives

    def at_rest(self) -> bool:
        """Every drive's profile demand and measured velocity are zero (nothing moving)."""
        return all(d["demand_rpm"] == 0.0 and abs(d["velocity_rpm"]) < 1.0 for d in self.drives())

    def inject(self, node: int, code: int) -> None:
        assert self.sim.stdin is not None
        assert self.sim.stdout is not None
        self.sim.stdin.write(f"fault {node} {code:#06x}\n")
        self.sim.stdin.flush()
        assert "injected" in self.sim.stdout.readline()

    def command(self, line: str) -> None:
        """``freeze NODE`` / ``silence NODE`` (see :mod:`sim.devices.epos2`)."""
        assert self.sim.stdin is not None
        assert self.sim.stdout is not None
        self.sim.stdin.write(line + "\n")
        self.sim.stdin.flush()
        assert "injected" in self.sim.stdout.readline()

    # -- the bus -----------------------------------------------------------------------------
    def kill_hub(self) -> None:
        """SIGKILL the socketcand hub: every connection to it (service and drives) is gone."""
        self.hub.send_signal(signal.SIGKILL)
        self.hub.wait(10)

    def hub_command(self, line: str) -> str:
        """``mute`` / ``unmute`` the hub (see :mod:`sim.devices.socketcand_hub`); its answer."""
        assert self.hub.stdin is not None
        assert self.hub.stdout is not None
        self.hub.stdin.write(line + "\n")
        self.hub.stdin.flush()
        return self.hub.stdout.readline().strip()

    # -- the service -------------------------------------------------------------------------
    def start(self, *extra: str, watch: bool = True) -> subprocess.Popen[str]:
        self.notify = NotifySocket(self.tmp / "notify.sock")
        env = dict(os.environ, NOTIFY_SOCKET=str(self.tmp / "notify.sock"), WATCHDOG_USEC="1000000")
        env.pop("WATCHDOG_PID", None)
        self.proc = spawn(
            "controller.cli",
            "run",
            "--config",
            str(CONFIG),
            "--out",
            str(self.out_base),
            "--set",
            f"drives.port={self.hub_port}",
            "--set",
            f'telemetry.listen=["tcp/127.0.0.1:{self.zport}"]',
            *extra,
            env=env,
        )
        if watch:
            self.watcher = Watcher(self.zport)
        return self.proc

    def wait_s(self, s_min: float, timeout: float = 40.0) -> None:
        """Until the planner's path parameter passes ``s_min`` (the robot is moving mid-path)."""
        assert self.watcher is not None
        assert self.proc is not None
        ok = wait_for(
            lambda: (
                (self.watcher is not None and self.watcher.s() > s_min)
                or self.proc is None
                or self.proc.poll() is not None
            ),
            timeout,
        )
        assert ok, f"s did not reach {s_min}"
        if self.proc.poll() is not None:
            raise AssertionError(f"the service ended before s reached {s_min}: {self.finish(5)[1]}")

    def finish(self, timeout: float = 60.0) -> tuple[int, str]:
        assert self.proc is not None
        out, _ = self.proc.communicate(timeout=timeout)
        return self.proc.returncode, out

    def summary(self) -> dict[str, Any]:
        data: dict[str, Any] = json.loads((self.out_dir / "summary.json").read_text())
        return data

    def trace_rows(self) -> int:
        lines = (self.out_dir / "trace.csv").read_text().splitlines()
        return len(lines) - 1

    def trace(self) -> tuple[list[str], npt.NDArray[np.float64]]:
        """``trace.csv``: its header and rows; every line complete (newline-terminated, every column)."""
        text = (self.out_dir / "trace.csv").read_text()
        assert text.endswith("\n"), f"trace.csv ends in a partial line: {text[-200:]!r}"
        first, body = text.split("\n", 1)
        header = first.split(",")
        if not body:
            return header, np.zeros((0, len(header)))
        rows = np.loadtxt(io.StringIO(body), delimiter=",", ndmin=2)
        assert rows.shape[1] == len(header), rows.shape
        return header, rows

    def progress(self) -> dict[str, Any]:
        data: dict[str, Any] = json.loads((self.out_dir / "progress.json").read_text())
        return data

    def kill(self) -> None:
        assert self.proc is not None
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(10)

    def close(self) -> None:
        if self.watcher is not None:
            self.watcher.close()
        if self.notify is not None:
            self.notify.close()
        if self.proc is not None:
            stop(self.proc)
        stop(self.sim)
        stop(self.hub)
