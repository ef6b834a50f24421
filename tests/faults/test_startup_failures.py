"""Every kind of start-up failure, each a subprocess of ``ebplan run`` with the shipped config and
one override (plus a free telemetry port): the documented exit code, one line on stderr naming the
field or the cause, no traceback, no process or port left behind, a bounded time.

The cases run in parallel threads (a module fixture) and each test asserts on its own case.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.support.processes import ROOT, free_port, spawn, stop

pytestmark = pytest.mark.integration
SHIPPED = ROOT / "controller" / "config" / "demo.toml"
BOUND_S = 20.0  # model building takes 1-2 s per process; 2 shared cores, several cases at once


@dataclass(frozen=True)
class Case:
    name: str
    overrides: tuple[str, ...]
    code: int
    needle: str  #: the last stderr line names this (field or cause)
    out: str = "base"  #: "base" (a fresh --out base), "file" (a file), "run" (a run's directory)
    needs: str = ""  #: "hub" (a socketcand hub), "master" (a hub with another master on it), "busy-port"


CASES = [
    # --- configuration: exit 2, nothing started ----------------------------------------------
    Case(
        "duplicate-node-ids",
        ("drives.axes=[{node_id=1, gear_ratio=100}, {node_id=1, gear_ratio=100}, {node_id=3, gear_ratio=100}]",),
        2,
        "node ids must be unique",
    ),
    Case("host-id-is-an-axis", ("drives.host_node_id=1",), 2, "host_node_id"),
    Case("consumer-heartbeat-below-period", ("drives.consumer_heartbeat_ms=15",), 2, "drives.consumer_heartbeat_ms"),
    Case(
        "drive-timeout-below-producer",
        ("drives.drive_heartbeat_timeout_s=0.05",),
        2,
        "drives: drive_heartbeat_timeout_s",
    ),
    Case("bus-overloaded", ("drives.bitrate=125000",), 2, "drives.max_bus_load"),
    Case("robot-id-wildcard", ('telemetry.robot_id="a/*/b"',), 2, "telemetry.robot_id"),
    Case("prefix-reserved-char", ('telemetry.prefix="ebplan/$x"',), 2, "telemetry.prefix"),
    Case("endpoint-bad-port", ('telemetry.listen=["tcp/127.0.0.1:notaport"]',), 2, "telemetry.listen"),
    Case("endpoint-bad-protocol", ('telemetry.connect=["carrier-pigeon/1.2.3.4:1"]',), 2, "telemetry.connect"),
    Case(
        "reservoir-key-space",
        ('budget.source="reservoir"', 'budget.reservoir_key="bat tery"'),
        2,
        "budget.reservoir_key",
    ),
    Case("max-duration-unbounded", ("loops.max_duration_s=1e9",), 2, "loops.max_duration_s"),
    Case("trace-too-large", ("loops.max_duration_s=80000",), 2, "loops.max_trace_mib"),
    Case("period-too-short", ("lifted.dt_s=0.0001",), 2, "lifted.dt_s"),
    Case("ramp-unbounded", ("loops.ramp_down_s=1e6",), 2, "loops.ramp_down_s"),
    # the thesis timing's prediction at an absurd budget breaks the limits (the optimal timing's plan
    # keeps them by construction: it just runs as fast as they allow)
    Case("budget-in-joules", ("budget.initial=1e6", 'planner.timing="thesis"'), 2, "guard: budget.initial"),
    # 1e308 A·rad / 0.55 A·rad per planner unit is inf planner units: refused by the validation
    # (issue 22; it was the guard's start check, on an infinite budget)
    Case(
        "budget-absurd",
        ("budget.initial=1e308", 'planner.timing="thesis"'),
        2,
        "budget.initial / budget.measured_per_model = 1e+308 / 0.55 is not a finite number",
    ),
    Case("unknown-key", ("drives.bogus=1",), 2, "drives.bogus"),
    # --- plans beyond the bounds (issue 22): exit 2 from the numbers alone, nothing allocated -----
    Case("path-that-does-not-move", ("path.terms=[]",), 2, "path: the path does not move"),  # was exit 4
    Case(
        "path-a-million-radians",
        ("path.terms=[{component=0, amplitude=1e6, omega_pi=4.0}]",),
        2,
        "loops.max_duration_s = 120 s: joint 1 travels 8e+06 rad",
    ),  # was 2.7 GiB asked for
    Case("speed-cap-1e-12", ("control.max_joint_velocity_rad_s=1e-12",), 2, "(control.max_joint_velocity_rad_s)"),
    Case("grid-a-million", ("path.grid_n=1000000",), 2, "loops.max_plan_mib = 512"),  # was > 2.5 min
    Case("cold-plan-longer-than-the-run", ("loops.max_duration_s=5",), 2, "the optimal timing's plan takes"),
    Case("override-nested-deep", ("planner.x=" + "[" * 3000 + "]" * 3000,), 2, "beyond the limit of 32"),
    Case("missing-config-file", ("--config=/nonexistent/ebplan.toml",), 2, "not found"),
    # --- start-up: exit 3, nothing moved ------------------------------------------------------
    Case(
        "socketcan-without-can0",
        ('drives.interface="socketcan"', 'drives.channel="can0"', "sim.enabled=false"),
        3,
        "socketcan bus 'can0'",
    ),
    Case(
        "socketcand-no-server",
        ('drives.interface="socketcand"', "sim.enabled=false", "drives.port={free}", "drives.connect_timeout_s=1"),
        3,
        "no socketcand server",
    ),
    Case("no-drives-on-the-bus", ("sim.enabled=false",), 3, "no boot-up"),
    Case(
        "another-master",
        ('drives.interface="socketcand"', 'drives.channel="can0"', "sim.enabled=false", "drives.port={hub}"),
        3,
        "another CANopen master",
        needs="master",
    ),
    Case("telemetry-port-in-use", ('telemetry.listen=["tcp/127.0.0.1:{busy}"]',), 3, "telemetry", needs="busy-port"),
    Case("out-is-a-file", (), 3, "output directory", out="file"),
    Case("out-holds-a-run", (), 3, "holds a run's data", out="run"),
    Case("robot-off-the-path-start", ("control.start_tolerance_rad=1e-9",), 3, "from the path start"),
    Case("reservoir-never-reads", ('budget.source="reservoir"', "budget.reservoir_timeout_s=0.5"), 3, "no reading"),
]


@dataclass
class Outcome:
    rc: int
    stdout: str
    stderr: str
    elapsed_s: float
    port: int
    leftover: bool  #: a process of the run's session is still there
    port_free: bool


def _port_free(port: int) -> bool:
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _session_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class _Master:
    """A socketcand hub with another master on it (SYNC and its heartbeat every 20 ms)."""

    def __init__(self) -> None:
        self.hub = spawn("sim.devices.socketcand_hub", "--port", "0")
        assert self.hub.stdout is not None
        self.port = int(self.hub.stdout.readline().split()[2])
        from drivers.bus import BusSpec, open_bus

        self.bus = open_bus(BusSpec(interface="socketcand", channel="can0", port=self.port))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        import can

        while not self._stop.wait(0.02):
            try:
                self.bus.send(can.Message(arbitration_id=0x080, data=b"", is_extended_id=False))
                self.bus.send(can.Message(arbitration_id=0x77F, data=b"\x05", is_extended_id=False))
            except (can.CanError, OSError):
                return

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.bus.shutdown()
        stop(self.hub)


def _run_case(case: Case, tmp: Path, master_port: int, busy_port: int) -> Outcome:
    port = busy_port if case.needs == "busy-port" else free_port()
    base = tmp / case.name
    out: Path = base / "runs"
    if case.out == "file":
        base.mkdir(parents=True)
        out = base / "a-file"
        out.write_text("not a directory")
    elif case.out == "run":
        out = base / "old-run"
        out.mkdir(parents=True)
        (out / "trace.csv").write_text("t,s\n0,0\n")
    config = str(SHIPPED)
    sets: list[str] = [f'telemetry.listen=["tcp/127.0.0.1:{port}"]']
    for o in case.overrides:
        if o.startswith("--config="):
            config = o.split("=", 1)[1]
            continue
        sets.append(
            o.replace("{free}", str(free_port())).replace("{hub}", str(master_port)).replace("{busy}", str(busy_port))
        )
    args = [sys.executable, "-m", "controller.cli", "run", "--config", config, "--out", str(out)]
    for s in sets:
        args += ["--set", s]
    t0 = time.monotonic()
    proc = subprocess.Popen(
        args, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True
    )
    try:
        stdout, stderr = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        stdout, stderr = proc.communicate()
        return Outcome(-999, stdout, stderr + "\n(hung: killed after 60 s)", time.monotonic() - t0, port, True, False)
    elapsed = time.monotonic() - t0
    leftover = _session_alive(proc.pid)
    port_free = True if case.needs == "busy-port" else _port_free(port)
    return Outcome(proc.returncode, stdout, stderr, elapsed, port, leftover, port_free)


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Outcome]]:
    tmp = tmp_path_factory.mktemp("startup")
    master = _Master()
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen()
    try:
        with ThreadPoolExecutor(max_workers=4) as pool:
            futures = {c.name: pool.submit(_run_case, c, tmp, master.port, busy.getsockname()[1]) for c in CASES}
            yield {name: f.result() for name, f in futures.items()}
    finally:
        busy.close()
        master.close()


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_start_up_failure_is_one_line_an_exit_code_and_nothing_left(case: Case, outcomes: dict[str, Outcome]) -> None:
    o = outcomes[case.name]
    lines = [line for line in o.stderr.splitlines() if line.strip()]
    last = lines[-1] if lines else ""
    report = f"rc={o.rc} elapsed={o.elapsed_s:.1f}s last={last!r}\n--- stderr ---\n{o.stderr[-3000:]}"
    assert o.rc == case.code, report
    assert case.needle in last, report
    assert "Traceback" not in o.stderr, report
    assert o.elapsed_s < BOUND_S, report
    assert not o.leftover, report
    assert o.port_free, f"telemetry port {o.port} still bound: {report}"
    if case.code == 2:
        assert "READY" not in o.stdout + o.stderr
    sys.stdout.write(f"{case.name}: rc={o.rc} {o.elapsed_s:.1f} s: {last}\n")
