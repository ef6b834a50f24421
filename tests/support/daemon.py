"""The daemon rig: ``ebplan serve`` in a subprocess (simulated EPOS2 drives in another process behind
the 127.0.0.1 socketcand hub, :class:`tests.support.processes.Rig`, or embedded), a users file for
its Zenoh login, and in-process command sources and watchers speaking the command protocol."""

from __future__ import annotations

import json
import os
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

from controller.telemetry import CommandClient, ZenohSettings, subscribe
from tests.support.processes import ROOT, NotifySocket, Rig, free_port, spawn, wait_for

DAEMON_CONFIG = ROOT / "tests" / "service" / "daemon_config.toml"
PREFIX = "ebplan/e2e"
USERS = {"operator": "op-secret", "viewer": "view-secret", "battery": "bat-secret"}


def write_users(directory: Path) -> Path:
    path = directory / "users"
    path.write_text("".join(f"{u}:{p}\n" for u, p in USERS.items()))
    path.chmod(0o600)
    return path


def login(user: str | None, password: str | None = None) -> dict[str, Any]:
    if user is None:
        return {}
    return {"transport": {"auth": {"usrpwd": {"user": user, "password": password or USERS[user]}}}}


class Source:
    """A command source in the test: a Zenoh session logged in as ``user``, with its lease."""

    def __init__(
        self, port: int, user: str | None = "operator", password: str | None = None, name: str = "test"
    ) -> None:
        settings = ZenohSettings(listen=(), connect=(f"tcp/127.0.0.1:{port}",), extra=login(user, password))
        self.client = CommandClient(settings, PREFIX)
        self.name = name
        self.token: str | None = None

    def wait(self, timeout: float = 10.0) -> bool:
        return self.client.wait_for_daemon(timeout)

    def send(self, command: str, timeout: float = 20.0, lease: bool = True, **args: Any) -> dict[str, Any] | None:
        body = {"client": self.name, "lease": self.token if lease else None, "args": args}
        return self.client.query(f"cmd/{command}", json.dumps(body), timeout)

    def ok(self, command: str, **args: Any) -> dict[str, Any]:
        reply = self.send(command, **args)
        assert reply is not None, f"{command}: no reply"
        assert reply["accepted"], reply
        return reply

    def refused(self, command: str, **args: Any) -> dict[str, Any]:
        reply = self.send(command, **args)
        assert reply is not None, f"{command}: no reply"
        assert not reply["accepted"], reply
        return reply

    def acquire(self, ttl_s: float | None = None) -> dict[str, Any]:
        reply = self.ok("lease", action="acquire", **({} if ttl_s is None else {"ttl_s": ttl_s}))
        self.token = reply["lease"]["token"]
        return reply

    def state(self) -> dict[str, Any]:
        reply = self.client.query("state", "", 5.0)
        assert reply is not None, "no state reply"
        return reply

    def wait_state(self, name: str, timeout: float = 30.0, renew: bool = True) -> dict[str, Any]:
        deadline = time.monotonic() + timeout
        last: dict[str, Any] = {}
        renewed = time.monotonic()
        while time.monotonic() < deadline:
            # a state query may go unanswered for seconds while the daemon builds its tables on a
            # loaded machine (a thread holding the GIL): waiting is what this helper is for
            reply = self.client.query("state", "", 5.0)
            if reply is None:
                continue
            last = reply
            if last["state"] == name:
                return last
            if renew and self.token is not None and time.monotonic() - renewed > 0.5:
                self.send("lease", action="renew")
                renewed = time.monotonic()
            time.sleep(0.05)
        raise AssertionError(f"not {name} within {timeout} s: {last}")

    def close(self) -> None:
        self.client.close()


class StatusLog:
    """Every ``<prefix>/status`` sample (and the joints) of the daemon, in arrival order."""

    def __init__(self, port: int, user: str = "viewer") -> None:
        settings = ZenohSettings(listen=(), connect=(f"tcp/127.0.0.1:{port}",), extra=login(user))
        self.samples: list[tuple[str, dict[str, Any]]] = []
        self._lock = threading.Lock()
        self.session, self.sub = subscribe(settings, PREFIX, self._on)

    def _on(self, stream: str, payload: dict[str, Any]) -> None:
        with self._lock:
            self.samples.append((stream, payload))

    def stream(self, name: str) -> list[dict[str, Any]]:
        with self._lock:
            return [p for s, p in self.samples if s == name]

    def transitions(self) -> list[tuple[int, str | None, str]]:
        """(seq, previous, state) of every transition seen, in order, each once."""
        seen: dict[int, tuple[int, str | None, str]] = {}
        for p in self.stream("status"):
            seq = p.get("seq")
            if isinstance(seq, int) and seq not in seen:
                seen[seq] = (seq, p.get("previous"), p["state"])
        return [seen[k] for k in sorted(seen)]

    def close(self) -> None:
        self.sub.undeclare()  # type: ignore[no-untyped-call]
        self.session.close()  # type: ignore[no-untyped-call]


def serve_args(config: Path, zport: int, users: Path, out: Path, *extra: str) -> list[str]:
    return [
        "controller.cli",
        "serve",
        "--config",
        str(config),
        "--out",
        str(out),
        "--set",
        f'telemetry.listen=["tcp/127.0.0.1:{zport}"]',
        "--set",
        f'commands.users_file="{users}"',
        *extra,
    ]


class DaemonRig(Rig):
    """Hub + simulated drives (another process, with their JSON report) + the daemon."""

    def __init__(self, tmp_path: Path) -> None:
        super().__init__(tmp_path)
        self.users = write_users(tmp_path)
        self.daemon: subprocess.Popen[str] | None = None

    def start_daemon(self, *extra: str) -> subprocess.Popen[str]:
        if self.notify is None:
            self.notify = NotifySocket(self.tmp / "notify.sock")
        env = dict(os.environ, NOTIFY_SOCKET=str(self.tmp / "notify.sock"), WATCHDOG_USEC="2000000")
        env.pop("WATCHDOG_PID", None)
        self.daemon = self.proc = spawn(
            *serve_args(
                DAEMON_CONFIG, self.zport, self.users, self.out_base, "--set", f"drives.port={self.hub_port}", *extra
            ),
            env=env,
        )
        return self.daemon

    def kill_daemon(self) -> None:
        assert self.daemon is not None
        self.daemon.kill()
        self.daemon.wait(10)
        for stream in (self.daemon.stdin, self.daemon.stdout):
            if stream:
                stream.close()

    def daemon_output(self, timeout: float = 30.0) -> tuple[int, str]:
        assert self.daemon is not None
        out, _ = self.daemon.communicate(timeout=timeout)
        return self.daemon.returncode, out

    def drive_states(self) -> list[str]:
        return [d["state"] for d in self.drives()]


def embedded_daemon(tmp_path: Path, *extra: str, config: Path = DAEMON_CONFIG) -> tuple[subprocess.Popen[str], int]:
    """The daemon with the embedded simulated drives (one process, a virtual bus of its own), on
    ``config`` (a copy the test may rewrite before a ``reload``)."""
    zport = free_port()
    users = write_users(tmp_path)
    proc = spawn(
        *serve_args(
            config,
            zport,
            users,
            tmp_path / "out",
            "--set",
            "sim.enabled=true",
            "--set",
            'drives.interface="virtual"',
            "--set",
            f'drives.channel="emb-{zport}"',
            *extra,
        )
    )
    return proc, zport


class DriveWatch:
    """Samples the simulated drives' report every 20 ms: every state and demand seen."""

    def __init__(self, rig: DaemonRig) -> None:
        self.rig = rig
        self.states: set[str] = set()
        self.max_demand = 0.0  #: profile demand [rpm]
        self.max_velocity = 0.0  #: measured [rpm]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.02):
            for d in self.rig.drives():
                self.states.add(d["state"])
                self.max_demand = max(self.max_demand, abs(d["demand_rpm"]))
                self.max_velocity = max(self.max_velocity, abs(d["velocity_rpm"]))

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2)


def until(pred: Any, timeout: float) -> bool:
    return wait_for(pred, timeout)
