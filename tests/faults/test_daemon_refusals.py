"""The daemon refuses what cannot be planned and stays up (issue 22): a ``run`` with a sent path
that does not move or is a million radians long, and a ``reload`` of a file nested 5000 deep or
with a named path that cannot be planned, are each refused with the reason in the reply, in
milliseconds, and the daemon keeps serving (on main: exit 4 "internal error" for ``terms = []``,
a RecursionError for the nested file)."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import pytest

from tests.support.daemon import DAEMON_CONFIG, Source, embedded_daemon
from tests.support.processes import stop

pytestmark = pytest.mark.integration
OFFSET = [0.0, -0.44, 1.8, -1.37]


def _refused_quickly(op: Source, command: str, needle: str, **args: object) -> float:
    t = time.monotonic()
    reply = op.refused(command, **args)
    took = time.monotonic() - t
    assert needle in reply["reason"], reply
    return took


def test_unplannable_runs_and_reloads_are_refused_and_the_daemon_stays_up(tmp_path: Path) -> None:
    config = tmp_path / "daemon.toml"
    text = DAEMON_CONFIG.read_text(encoding="utf-8")
    config.write_text(text, encoding="utf-8")
    proc, zport = embedded_daemon(tmp_path, config=config)
    op = Source(zport, name="operator")
    try:
        assert op.wait(40), "no daemon"
        op.wait_state("idle", 30)
        op.acquire()
        op.ok("enable")
        still = {"kind": "sinusoid", "offset": OFFSET, "terms": []}
        took = [_refused_quickly(op, "run", "path: the path does not move", path_config=still)]
        long_path = {"kind": "sinusoid", "offset": OFFSET, "terms": [{"component": 0, "amplitude": 1e6, "omega_pi": 4}]}
        took.append(_refused_quickly(op, "run", "loops.max_duration_s", path_config=long_path))
        assert op.state()["state"] == "ready"
        op.ok("disable")
        config.write_text(text + "\n[planner.x]\ny = " + "[" * 5000 + "]" * 5000 + "\n", encoding="utf-8")
        took.append(_refused_quickly(op, "reload", "beyond the limit of 32"))
        config.write_text(text + "\n[paths.still]\nkind = 'sinusoid'\noffset = [0.0, -0.44, 1.8, -1.37]\n")
        took.append(_refused_quickly(op, "reload", "paths.still: the path does not move"))
        assert op.state()["state"] == "idle"
        assert max(took) < 5.0, took  # refused from the numbers: no table was built (a reply over Zenoh)
        sys.stdout.write(f"refused in {', '.join(f'{t * 1000:.0f}' for t in took)} ms (run, run, reload, reload)\n")
        config.write_text(text, encoding="utf-8")
        op.ok("reload")  # the daemon is whole: the file as it was reloads
        op.ok("shutdown")
        out, _ = proc.communicate(timeout=30)
    finally:
        op.close()
        stop(proc)
    assert proc.returncode == 0, out
    assert "Traceback" not in out
