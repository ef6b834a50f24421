"""``ebplan record``, ``monitor`` and ``view`` against a service that logs peers in: the telemetry
of a stand-in service (:class:`controller.telemetry.Telemetry`, real Zenoh on 127.0.0.1, the
daemon's user/password login) and the tools in subprocesses, as an engineer runs them.

- every tool logs in with ``--credentials``/``$EBPLAN_CREDENTIALS`` (ctl's file format), and a
  refused login is named as such, not as "no service";
- ``record`` follows the service across runs and stops until the service shuts down (its
  liveliness token goes away), into MCAP or a rosbag2 directory; on SIGINT it closes a valid
  file; with nothing seen it leaves no file.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from controller.config import load_service_config
from controller.streams import JointsSample, PlannerSample, StatusSample
from controller.telemetry import Telemetry, ZenohSettings, history_samples
from controller.views.mcap_file import check, messages
from tests.support.processes import ROOT, free_port

pytestmark = pytest.mark.integration
PREFIX = "ebplan/tetis"


class Service:
    """The telemetry side of a service: publishes what the tests offer, logs peers in."""

    def __init__(self, tmp: Path, port: int) -> None:
        users = tmp / "users"
        users.write_text("viewer:view-secret\n")
        cfg = load_service_config()
        self.dt = cfg.lifted.dt_s
        self.telemetry = Telemetry(
            ZenohSettings(
                listen=(f"tcp/127.0.0.1:{port}",),
                extra={"transport": {"auth": {"usrpwd": {"dictionary_file": str(users)}}}},
            ),
            PREFIX,
            cfg.model_dump_json(),
            history=history_samples(10.0, self.dt, 1),
        )
        self.telemetry.start()

    def run(self, ticks: int, state_after: str = "stopping") -> None:
        """A run's samples at the control rate (t from 0), then a status."""
        t = self.telemetry
        t.offer(StatusSample(0.0, "running", [], 0, 0, 0, ""))
        for k in range(ticks):
            tk = k * self.dt
            t.offer(PlannerSample(tk, k / ticks, 0.1, 0.0, 0.0, 0.0, 1.0, 1.0, 10.0, ticks - k, 0))
            q = [0.1 * k / ticks, -0.44, 1.8, -1.37]
            t.offer(JointsSample(tk, q, [0.0] * 4, [0.2] * 4, [0.0] * 4, q, [0.0] * 4, [0.0] * 4))
            time.sleep(self.dt)
        t.offer(StatusSample(ticks * self.dt, state_after, [], 0, 0, ticks, "run ended"))
        time.sleep(0.3)

    def stop(self) -> None:
        self.telemetry.stop()


@pytest.fixture
def service(tmp_path: Path) -> Iterator[tuple[Service, int]]:
    port = free_port()
    s = Service(tmp_path, port)
    try:
        yield s, port
    finally:
        s.stop()


def tool(*args: str, env: dict[str, str] | None = None) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "controller.cli", *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, **(env or {})},
    )


def cred(tmp: Path, line: str) -> Path:
    path = tmp / f"cred-{abs(hash(line))}"
    path.write_text(line + "\n")
    return path


def test_a_refused_login_is_named_as_such_by_every_tool(tmp_path: Path, service: tuple[Service, int]) -> None:
    _, port = service
    endpoint = f"tcp/127.0.0.1:{port}"
    wrong = cred(tmp_path, "viewer:wrong")
    cases = [
        (("monitor", "--wait", "2", "--credentials", str(wrong)), "login refused for user 'viewer'"),
        (("record", "--wait", "2", "--out", str(tmp_path / "r.mcap"), "--credentials", str(wrong)), "login refused"),
        (("monitor", "--wait", "2"), "takes no link without a login: --credentials"),
        (("monitor", "--wait", "2", "--connect", f"tcp/127.0.0.1:{free_port()}"), "nothing listens there"),
    ]
    procs = [(tool(*args) if "--connect" in args else tool(*args, "--connect", endpoint), want) for args, want in cases]
    view = tool("view", "--port", "0", "--connect", endpoint, "--credentials", str(wrong))
    ctl = subprocess.run(
        [sys.executable, "-m", "controller.cli", "ctl", "--connect", endpoint, "--credentials", str(wrong),
         "--connect-timeout", "2", "status"],
        cwd=ROOT, capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    for proc, want in procs:
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == 1, err
        assert want in err.splitlines()[-1], err
    assert ctl.returncode == 3
    assert "login refused for user 'viewer'" in ctl.stderr
    _, err = view.communicate(timeout=60)  # view waits for a service that may come, not for a refusal
    assert view.returncode == 1, err
    assert "ebplan view: login refused for user 'viewer'" in err
    assert not (tmp_path / "r.mcap").exists()  # nothing seen: no file left behind


def test_record_follows_runs_and_stops_and_ends_with_the_service(tmp_path: Path, service: tuple[Service, int]) -> None:
    svc, port = service
    out, bag = tmp_path / "rec.mcap", tmp_path / "bag"
    creds = cred(tmp_path, "viewer:view-secret")
    env = {"EBPLAN_CREDENTIALS": str(creds)}  # the environment's credentials, as ctl takes them
    rec = tool("record", "--connect", f"tcp/127.0.0.1:{port}", "--out", str(out), env=env)
    ros = tool("record", "--connect", f"tcp/127.0.0.1:{port}", "--ros2", "--out", str(bag), env=env)
    time.sleep(2.0)  # both recorders up and subscribed before the first run
    svc.run(60, "stopping")  # a run stopped by the operator
    time.sleep(1.0)
    svc.run(40, "finished")  # and another
    time.sleep(1.0)
    assert rec.poll() is None  # still recording: a stop is not the end
    svc.stop()  # the service shuts down: its liveliness token goes away
    for proc in (rec, ros):
        text, err = proc.communicate(timeout=30)
        assert proc.returncode == 0, text + err
    report = check(out)
    assert report.ok, "\n".join(report.lines())
    planner = [m.data["t"] for m in messages(out, ["/planner"])]
    assert len(planner) == 100  # both runs, every sample
    assert planner.count(0.0) == 2
    states = [m.data["state"] for m in messages(out, ["/status"])]
    assert states == ["running", "stopping", "running", "finished"]
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts == {
        "/joint_states": 100,
        "/tf": 100,
        "/robot_description": 1,
        "/ebplan/controller_state": 100,
    }


def test_sigint_closes_a_valid_file_and_nothing_seen_leaves_none(tmp_path: Path, service: tuple[Service, int]) -> None:
    svc, port = service
    out = tmp_path / "rec.mcap"
    creds = cred(tmp_path, "viewer:view-secret")
    rec = tool("record", "--connect", f"tcp/127.0.0.1:{port}", "--out", str(out), "--credentials", str(creds))
    time.sleep(2.0)
    svc.run(30, "running")
    rec.send_signal(signal.SIGINT)
    _, err = rec.communicate(timeout=30)
    assert rec.returncode == 0, err
    assert "received" in err.splitlines()[-1]
    report = check(out)  # indexed, CRCs right: a finished file
    assert report.ok, "\n".join(report.lines())
    assert report.per_topic["/planner"] == 30
    # nothing seen (logged in, but the service sends nothing): no file, exit 1
    empty = tmp_path / "empty.mcap"
    rec = tool("record", "--connect", f"tcp/127.0.0.1:{port}", "--out", str(empty), "--credentials", str(creds),
               "--wait", "2", "--prefix", "ebplan/other")  # fmt: skip
    _, err = rec.communicate(timeout=30)
    assert rec.returncode == 1
    assert "but no service under ebplan/other" in err.splitlines()[-1]
    assert not empty.exists()
