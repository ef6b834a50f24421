from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from controller.planner import LiftedSystem, PlannerParameterError, system_from_poles, thesis_system


def test_thesis_system_has_unit_dc_gain_and_printed_poles() -> None:
    # thesis eq. 2.29: a = 5e-2 has poles -0.06, -0.74, -1.20
    a_z, b_z = thesis_system(5e-2)
    lifted = LiftedSystem(a_z, b_z, 0.01, 10)
    assert lifted.dc_gain == pytest.approx(1.0)
    assert np.sort(lifted.poles.real) == pytest.approx([-1.20, -0.74, -0.06], abs=0.01)


def test_zoh_matches_ode_solution_with_held_input() -> None:
    a_z, b_z = thesis_system(3e-2)
    lifted = LiftedSystem(a_z, b_z, 0.05, 10)
    z0 = np.array([0.1, 0.2, -0.3])
    v = 7.0
    sol = solve_ivp(lambda _t, z: a_z @ z + b_z * v, (0, 0.05), z0, rtol=1e-12, atol=1e-14)
    assert lifted.ad @ z0 + lifted.bd * v == pytest.approx(sol.y[:, -1], rel=1e-9, abs=1e-12)


def test_horizon_tables_equal_the_recursion() -> None:
    a_z, b_z = thesis_system(3e-4)
    lifted = LiftedSystem(a_z, b_z, 0.01, 3000)
    z0 = np.array([0.2, 0.01, 0.0])
    z = lifted.simulate(z0, 40.0, 3000)
    for j in (0, 1, 255, 256, 257, 1000, 3000):
        assert lifted.phi[j] @ z0 + lifted.gamma[j] * 40.0 == pytest.approx(z[j], rel=1e-11, abs=1e-13)


def test_from_poles_places_the_poles_and_dc_gain() -> None:
    a_z, b_z = system_from_poles((-0.5, -2.0, -3.0), dc_gain=2.0)
    lifted = LiftedSystem(a_z, b_z, 0.01, 10)
    assert np.sort(lifted.poles.real) == pytest.approx([-3.0, -2.0, -0.5])
    assert lifted.dc_gain == pytest.approx(2.0)
    assert lifted.v_reach == pytest.approx(0.5)


@pytest.mark.parametrize(
    ("a_z", "b_z", "dt", "parameter"),
    [
        ([[0, 1, 0], [0, 0, 1], [1, -1, -2]], [0, 0, 1], 0.01, "lifted.a_z"),  # unstable
        ([[0, 1, 0], [0, 0, 1], [-1, -3, -3]], [0, 0, 0], 0.01, "lifted.b_z"),  # uncontrollable
        ([[0, 1, 0], [0, 0, 1], [-1, -3, -3]], [0, 0, 1], 0.0, "dt_s"),
        ([[0, 1], [0, 0]], [0, 1], 0.01, "lifted.a_z"),
        ([[0, 1, 0], [0, 0, 1], [-1, -3, np.nan]], [0, 0, 1], 0.01, "lifted.a_z"),
    ],
)
def test_invalid_systems_name_the_parameter(a_z: object, b_z: object, dt: float, parameter: str) -> None:
    with pytest.raises(PlannerParameterError) as err:
        LiftedSystem(np.array(a_z, dtype=float), np.array(b_z, dtype=float), dt, 10)
    assert err.value.parameter == parameter
    assert parameter in str(err.value)
