"""The setpoint guard (controller/service/guard.py): each bound trips with its name, NaN trips,
the stop at the path end is allowed; an absurd budget never commands a joint beyond its limits
(service and sim: refused at start, or stopped at the first tick with the start check off); a
stuck joint trips the tracking-error bound."""

from __future__ import annotations

import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from controller.robot.limits import JointLimits
from controller.service.guard import GuardCode, GuardLimits, SetpointGuard
from sim.scenarios.runner import main as sim_main
from tests.support.outputs import strict_json
from tests.support.processes import ROOT, free_port

N = 2


def guard(**over: float) -> SetpointGuard:
    limits = JointLimits.none(N).replaced(position=[(-1.0, 1.0)] * N, velocity=[2.0] * N, acceleration=[10.0] * N)
    return SetpointGuard(
        GuardLimits.of(limits, path_speed_step=over.get("step", 0.05), tracking_error=over.get("track", 0.3), dt_s=0.02)
    )


def z(*x: float) -> np.ndarray:
    return np.array(x, dtype=float)


@pytest.mark.parametrize(
    ("call", "code", "words"),
    [
        (lambda g: g.check_setpoint(z(1.5, 0), z(0, 0), z(0, 0), 0.0, 0.0), GuardCode.SETPOINT_POSITION, "joint 1"),
        (lambda g: g.check_setpoint(z(0, 0), z(0, -2.5), z(0, 0), 0.0, 0.0), GuardCode.SETPOINT_VELOCITY, "joint 2"),
        (lambda g: g.check_setpoint(z(0, 0), z(0, 0), z(11, 0), 0.0, 0.0), GuardCode.SETPOINT_ACCELERATION, "rad/s²"),
        (lambda g: g.check_setpoint(z(0, 0), z(0, 0), z(0, 0), 0.001, 0.2), GuardCode.PATH_SPEED_STEP, "Δṡ"),
        (lambda g: g.check_setpoint(z(0, 0), z(0, 0), z(0, 0), 1.0, 0.0, True), GuardCode.PATH_JUMP, "Δs"),
        (lambda g: g.check_command(z(0, 3.0)), GuardCode.COMMAND_VELOCITY, "commanded velocity"),
        (lambda g: g.check_command(z(0.5, 0)), GuardCode.COMMAND_ACCELERATION, "commanded acceleration"),
        (lambda g: g.check_tracking(z(0.5, 0), z(0.1, 0)), GuardCode.TRACKING_ERROR, "tracking error"),
        (lambda g: g.check_tracking(z(0, 0), z(0, -1.2)), GuardCode.MEASURED_POSITION, "measured position"),
        (lambda g: g.check_setpoint(z(0, math.nan), z(0, 0), z(0, 0), 0.0, 0.0), GuardCode.SETPOINT_POSITION, "NaN"),
        (lambda g: g.check_command(z(math.nan, 0)), GuardCode.COMMAND_VELOCITY, "NaN"),
    ],
)
def test_each_bound_trips_naming_itself(call: object, code: GuardCode, words: str) -> None:
    g = guard()
    assert callable(call)
    assert call(g) == code
    assert g.code == code
    assert words in g.message()
    assert call(g) == code  # latched


def test_a_path_at_speed_passes_and_the_stop_at_the_end_is_allowed() -> None:
    g = guard()
    s, sd = 0.0, 0.0
    for _ in range(100):  # accelerate gently, then hold
        sd = min(sd + 0.01, 0.5)
        s += sd * 0.02
        assert g.check_setpoint(z(0, 0), z(sd, 0), z(0.5, 0), s, sd) == 0
        assert g.check_command(z(sd, 0)) == 0
    assert g.check_setpoint(z(0, 0), z(0, 0), z(0, 0), min(1.0, s + sd * 0.02), 0.0, stopping=True) == 0
    assert g.check_command(z(0, 0), stopping=True) == 0  # ṡ, u drop to 0 at the end: a stop


def run(*overrides: str, timeout: float = 90) -> tuple[subprocess.CompletedProcess[str], float]:
    args = [sys.executable, "-m", "controller.cli", "run", "--set", f'telemetry.listen=["tcp/127.0.0.1:{free_port()}"]']
    for o in overrides:
        args += ["--set", o]
    t0 = time.monotonic()
    proc = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=timeout, check=False)
    return proc, time.monotonic() - t0


@pytest.mark.integration
def test_a_budget_in_joules_is_refused_at_start_and_with_the_check_off_stopped_before_moving(tmp_path: Path) -> None:
    refused, elapsed = run("budget.initial=1e6", 'planner.timing="thesis"')
    assert refused.returncode == 2, refused.stderr
    assert "guard: budget.initial = 1e+06" in refused.stderr
    assert "rad/s" in refused.stderr
    assert elapsed < 20
    stopped, _ = run("budget.initial=1e6", "guard.start_check=false", 'planner.timing="thesis"')
    assert stopped.returncode == 1, stopped.stdout + stopped.stderr
    assert "guard: setpoint velocity of joint 1" in stopped.stderr
    assert "Traceback" not in stopped.stderr


@pytest.mark.integration
def test_with_the_start_check_off_no_command_beyond_the_limits_reaches_the_drives(tmp_path: Path) -> None:
    args = [
        sys.executable,
        "-m",
        "controller.cli",
        "run",
        "--out",
        str(tmp_path / "runs"),
        "--set",
        "telemetry.enabled=false",
        "--set",
        "budget.initial=1e6",
        "--set",
        "guard.start_check=false",
        "--set",
        'planner.timing="thesis"',
    ]
    proc = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=90, check=False)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    run_dir = (tmp_path / "runs" / "latest").resolve()
    summary = strict_json(run_dir / "summary.json")
    assert summary["guard"]["tripped"] == "SETPOINT_VELOCITY"
    assert summary["axes_disabled"]
    trace = np.genfromtxt(run_dir / "trace.csv", delimiter=",", names=True, ndmin=1)
    for j in range(1, 5):  # every command recorded (i.e. sent) is within the 2 rad/s command limit
        assert np.all(np.abs(np.atleast_1d(trace[f"u{j}"])) <= 2.0 + 1e-9)


@pytest.mark.integration
def test_the_optimal_timing_at_an_absurd_budget_runs_within_the_limits(tmp_path: Path) -> None:
    """The optimal timing's plan keeps the joint limits whatever the budget: a budget in joules
    (1e6 A·rad) starts, runs as fast as the limits allow and ends at rest with the budget slack."""
    args = [
        sys.executable,
        "-m",
        "controller.cli",
        "run",
        "--out",
        str(tmp_path / "runs"),
        "--set",
        "telemetry.enabled=false",
        "--set",
        "budget.initial=1e6",
    ]
    proc = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    summary = strict_json((tmp_path / "runs" / "latest").resolve() / "summary.json")
    assert summary["completed"]
    assert "energy" not in summary["optimal"]["binding"]  # the limits bind, not the budget


@pytest.mark.integration
def test_a_stuck_joint_trips_the_tracking_error_bound(tmp_path: Path) -> None:
    proc, elapsed = run("sim.stuck_joints=[1]")
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "guard: tracking error |q_d − q| of joint 1" in proc.stderr
    assert "guard.tracking_error_rad" in proc.stderr
    assert elapsed < 30


@pytest.mark.parametrize("scenario", ["tetis-joint", "rr-planar", "tetis-kinematic"])
def test_sim_refuses_an_absurd_budget_and_with_the_check_off_does_not_call_it_finished(
    tmp_path: Path, scenario: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert sim_main([scenario, "--quiet", "--set", "budget.initial=1e308", "--out", str(tmp_path / "a")]) == 2
    assert "guard: budget.initial = 1e+308" in capsys.readouterr().err
    rc = sim_main(
        [
            scenario,
            "--quiet",
            "--set",
            "budget.initial=1e308",
            "--set",
            "guard.start_check=false",
            "--out",
            str(tmp_path / "b"),
        ]
    )
    assert rc == 1
    assert "stopped by the setpoint guard" in capsys.readouterr().err
    summary = strict_json(tmp_path / "b" / "summary.json")
    assert summary["finished"] is False
    assert summary["status"].startswith("GUARD_")
    bound = 100.0 if summary["tracking_error_unit"] == "mm" else 0.3  # guard.tracking_error_mm / _rad
    assert summary["max_tracking_error"] < bound  # not the 470 rad the unguarded run reported
