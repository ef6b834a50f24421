"""The simulated EPOS2's Homing Mode on its own (sim/devices/epos2/homing.py): a motor that follows
the velocity target exactly, a home switch and index pulses; where each method finds home."""

from __future__ import annotations

import pytest

from sim.devices.epos2.homing import HomeReference, Phase, SimHoming

QPR = 2000.0  # 500 lines


def run(h: SimHoming, raw: float, steps: int = 20_000, dt: float = 0.001) -> float:
    """Move a motor that follows the target at once (rpm → qc/s); returns the final raw position."""
    rpm = 0.0
    for _ in range(steps):
        target = h.step(raw, standing=rpm == 0.0)
        rpm = target
        raw += rpm / 60.0 * QPR * dt
        if h.phase is Phase.DONE:
            break
    return raw


def homing(ref: HomeReference, method: int, raw: float, offset: int = 0) -> tuple[SimHoming, float]:
    h = SimHoming(ref, QPR)
    h.start(method, 600, 60, offset, raw)
    return h, run(h, raw)


SWITCH = HomeReference(switch_qc=5000.0, switch_width_qc=1000.0, index_qc=300.0)


@pytest.mark.parametrize(
    ("method", "start", "home"),
    [
        (23, 0.0, 5000.0),  # positive search, home at the negative edge
        (23, 5500.0, 5000.0),  # starting on the switch: straight to the edge
        (27, 9000.0, 6000.0),  # negative search, home at the positive edge
        (27, 5500.0, 6000.0),
        (7, 0.0, 4300.0),  # then on to the index pulse below the negative edge (300 + 2 × 2000)
        (11, 9000.0, 6300.0),  # the index pulse above the positive edge
        (34, 1000.0, 2300.0),  # the next index pulse up
        (33, 1000.0, 300.0),  # the next index pulse down
        (35, 1234.0, 1234.0),  # where it is
    ],
)
def test_each_method_finds_its_home(method: int, start: float, home: float) -> None:
    h, _ = homing(SWITCH, method, start, offset=100)
    assert (h.phase, h.attained, h.error, h.homed) == (Phase.DONE, True, False, True)
    assert h.shift_qc == pytest.approx(-100 - home)  # 0x6064 reads -home_offset at home


def test_a_search_beyond_the_travel_limit_is_a_homing_error() -> None:
    h, raw = homing(HomeReference(switch_qc=5000.0, travel_limit_qc=2000.0), 23, 7500.0)  # started past it
    assert (h.phase, h.attained, h.error, h.homed) == (Phase.DONE, False, True, False)
    assert raw == pytest.approx(9500.0, abs=50.0)


@pytest.mark.parametrize(("ref", "method"), [(HomeReference(has_index=False), 34), (SWITCH, 17), (SWITCH, -3)])
def test_what_is_not_modelled_or_not_wired_is_an_error_at_once(ref: HomeReference, method: int) -> None:
    h = SimHoming(ref, QPR)
    h.start(method, 600, 60, 0, 0.0)
    assert h.error
    assert h.step(0.0, standing=True) == 0.0
    assert h.phase is Phase.DONE


def test_without_a_switch_the_search_goes_on_until_interrupted() -> None:
    h = SimHoming(HomeReference(), QPR)
    h.start(23, 600, 60, 0, 0.0)
    assert run(h, 0.0, steps=1000) == pytest.approx(20_000.0)  # 600 rpm = 20000 qc/s for 1 s, still searching
    assert h.phase is Phase.SEARCH
    h.interrupt()
    assert h.step(20_000.0, standing=True) == 0.0
    assert (h.phase, h.attained, h.error) == (Phase.DONE, False, False)
