"""The service's control tick (budget → planner step → command) allocates no numpy array, and
stops commanding motion on bad budget readings."""

from __future__ import annotations

import asyncio
import math
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.config import load_service_config
from controller.planner import StepStatus
from controller.service import ControllerService, CurrentsBudget, ExitCode, ReservoirBudget, ServiceError
from controller.service.drives import Epos2Drives
from tests.support.alloc import traced_bytes


@pytest.fixture(scope="module", params=["model-source", "currents-online-correction", "thesis-timing"])
def service(request: pytest.FixtureRequest) -> ControllerService:
    extra = {
        "model-source": ['budget.source="model"'],
        "currents-online-correction": ['budget.source="currents"', 'planner.model_correction="online"'],
        "thesis-timing": ['planner.timing="thesis"', 'budget.source="model"'],
    }[request.param]
    return _service(*extra)


def _service(*overrides: str) -> ControllerService:
    return ControllerService(
        load_service_config(None, ["telemetry.enabled=false", "sim.enabled=false", *overrides]), Epos2Drives()
    )


class FollowingDrives:
    """Drive feedback of a robot that follows the setpoint exactly, its eq. 5.1 meter reading
    ``excess`` × the model energy of each tick (allocation-free: the arrays are its own)."""

    def __init__(self, service: ControllerService, excess: float = 1.0) -> None:
        n = service.motion.joints
        self.out = service.planner.out
        self.q_rad = service.motion.q_start.copy()
        self.qd_rad_s = np.zeros(n)
        self.current_a = np.zeros(n)
        self.energy_a_rad = 0.0
        self._per_model = excess * service.budget.measured_per_model

    def tick(self) -> FollowingDrives:
        np.copyto(self.q_rad, self.out.q)
        np.copyto(self.qd_rad_s, self.out.qd)
        self.energy_a_rad += self.out.raw.energy_tick * self._per_model
        return self


@pytest.mark.alloc
def test_a_tick_allocates_less_than_one_temporary(service: ControllerService) -> None:
    """The whole tick (plan and command, then settle with the drives' answer) with the setpoint
    guard in: the robot follows the setpoint exactly and the meter reads the model's energy (so the
    guard checks every bound every tick and never trips)."""
    now = time.monotonic()
    tick = service.tick
    drives = FollowingDrives(service)
    np.copyto(tick.q, service.motion.q_start)

    def one_tick() -> None:
        status = tick.plan_and_command(now)
        tick.settle(0.0, status, drives.tick())

    _, one_temporary = traced_bytes(lambda: np.negative(tick.cmd))
    grown, peak = traced_bytes(one_tick)
    assert tick.guard is not None
    assert tick.guard.code == 0, tick.guard.message()
    assert service.planner.finished  # the whole path went through the guard
    assert grown == 0
    assert peak < one_temporary


def test_bad_budget_reading_zeroes_the_command() -> None:
    service = ControllerService(
        load_service_config(None, ["sim.enabled=false", 'budget.source="reservoir"', "budget.initial=10"]),
        Epos2Drives(),
    )
    np.copyto(service.tick.q, service.motion.q_start)
    assert isinstance(service.budget, ReservoirBudget)
    service.tick.cmd.fill(1.0)
    # no reading yet: the reservoir reads NaN, the planner refuses it, the command is zero
    assert service.tick.plan_and_command(time.monotonic()) == StepStatus.ERR_INVALID_BUDGET
    assert np.all(service.tick.cmd == 0.0)


@settings(max_examples=60, deadline=None)
@given(reading=st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=5), st.none()))
def test_reservoir_readings_never_raise_and_bad_ones_read_nan(reading: object) -> None:
    cfg = load_service_config(None, ['budget.source="reservoir"', "budget.initial=10"])
    source = ReservoirBudget(cfg.budget)
    source.on_reservoir({"joules": reading})
    value = source.remaining(time.monotonic())
    if isinstance(reading, float) and math.isfinite(reading):
        assert value == reading
    elif isinstance(reading, float):  # NaN or ±inf passes through as such: the planner refuses it
        assert not math.isfinite(value)
    else:  # a string or null: malformed, read as NaN
        assert math.isnan(value)


def test_a_stale_reservoir_reads_nan() -> None:
    cfg = load_service_config(
        None,
        [
            'budget.source="reservoir"',
            "budget.initial=10",
            "budget.reservoir_timeout_s=0.1",
            "budget.measured_per_model=1.0",
        ],
    )
    source = ReservoirBudget(cfg.budget)
    source.on_reservoir({"joules": 5.0})
    assert source.planner_budget(time.monotonic()) == 5.0
    assert math.isnan(source.planner_budget(time.monotonic() + 1.0))


def test_an_unwritable_out_dir_is_a_start_up_failure_naming_it(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    cfg = load_service_config(None, ["telemetry.enabled=false", "sim.enabled=false"])
    service = ControllerService(cfg, Epos2Drives(), out_dir=blocker / "out")  # nothing is created yet
    result = asyncio.run(service.run())
    assert result.exit_code == ExitCode.STARTUP
    assert "output directory" in result.reason
    assert str(blocker / "out") in result.reason
    assert not service.axes_disabled  # the drives were never opened


def _online_service() -> ControllerService:
    return _service('budget.source="currents"', 'planner.model_correction="online"')


def test_the_online_correction_learns_the_metered_excess_and_scales_the_planner_budget() -> None:
    service = _online_service()
    b = service.budget
    assert isinstance(b, CurrentsBudget)
    tick = service.tick
    assert tick.correction is not None
    now = time.monotonic()
    np.copyto(tick.q, service.motion.q_start)
    drives = FollowingDrives(service, excess=1.10)  # the drives meter 10 % more than the model
    for _ in range(300):  # the robot follows (the guard stays quiet)
        status = tick.plan_and_command(now)
        assert tick.settle(0.0, status, drives.tick()) >= 0
    corr = tick.correction
    assert corr.model_energy > 0.0
    assert corr.kappa == pytest.approx(1.10, rel=0.05)  # the prior (2 % of the budget) pulls it toward 1
    assert corr.kappa > 1.05
    # the last tick gave the planner the metered remaining budget divided by κ
    tick.plan_and_command(now)
    assert tick.last_budget == pytest.approx(b.planner_budget(now) / corr.kappa, rel=1e-12)


def test_the_online_correction_refuses_a_reservoir_source() -> None:
    from controller.config import ConfigError

    with pytest.raises(ConfigError, match=r"planner\.model_correction"):
        load_service_config(None, ['budget.source="reservoir"', 'planner.model_correction="online"'])


@pytest.mark.alloc
def test_the_optimal_timing_replans_in_the_tick_without_allocating() -> None:
    """Ticks that re-plan (every predict_every ticks, resumed while unfinished) allocate nothing."""
    service = _service('budget.source="model"', "planner.predict_every=1")
    now = time.monotonic()
    cmd = service.tick.cmd
    _, one_temporary = traced_bytes(lambda: np.negative(cmd))
    grown, peak = traced_bytes(
        lambda: service.tick.plan_and_command(now), calls=300
    )  # the re-plan is in the planning half
    assert grown == 0
    assert peak < one_temporary
    assert service.tick.status_message().startswith("binding: ")


def test_a_budget_below_the_least_energy_refuses_to_start_naming_it() -> None:
    with pytest.raises(
        ServiceError,
        match=r"budget.initial = 0.2 A·rad is below the least energy the path needs "
        r"within the limits, [0-9.]+ A·rad \(planner.short_budget = \"refuse\"\)",
    ):
        _service("budget.initial=0.2")
