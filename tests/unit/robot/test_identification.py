"""The payload identified online (controller/robot/identification.py): exact on exact torques, a
physical body only, bad input refused with a reason while the last good model stays, and a
per-tick call that allocates nothing."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from controller.robot import RobotModel, builtin, rr_planar_payload, tetis_payload
from controller.robot.identification import (
    IdentificationParams,
    IdentificationReport,
    IdentStatus,
    PayloadIdentifier,
    SampleStatus,
    nearest_realisable,
    pseudo_inertia,
)
from tests.support.alloc import traced_bytes

F64 = npt.NDArray[np.float64]
DT = 0.002


def swing(n: int, k: int, q0: F64) -> tuple[F64, F64, F64]:
    """A multi-sine motion of every joint at tick ``k``."""
    t = k * DT
    amp, w = np.linspace(0.3, 0.6, n), np.linspace(2.0, 5.0, n)
    return q0 + amp * np.sin(w * t), amp * w * np.cos(w * t), -amp * w * w * np.sin(w * t)


def feed(
    ident: PayloadIdentifier, torque: RobotModel | None, ticks: int, q0: F64, start: int = 0, **kw: object
) -> IdentificationReport | None:
    """Samples of ``swing`` with ``torque``'s exact inverse dynamics, an update every 50 ticks; the
    last report. ``kw``: ``scale`` (torque factor), ``stall`` (a joint held still), ``extra`` (π added)."""
    rep = None
    n = ident.n
    for k in range(start, start + ticks):
        q, qd, qdd = swing(n, k, q0)
        stall = kw.get("stall")
        if isinstance(stall, int):
            q[stall], qd[stall], qdd[stall] = q0[stall], 0.0, 0.0
        tau = torque.inverse_dynamics(q, qd, qdd) if torque is not None else ident.nominal.inverse_dynamics(q, qd, qdd)
        if isinstance(stall, int):
            tau[stall] = 40.0  # the motor pushing against whatever holds the joint
        extra = kw.get("extra")
        if isinstance(extra, np.ndarray):
            tau = tau + regressor_last(ident.nominal, q, qd, qdd) @ extra
        tau = tau * float(kw.get("scale", 1.0))  # type: ignore[arg-type]
        ident.observe(q, qd, qdd, tau)
        if k % 50 == 49:
            rep = ident.update()
    return rep


def regressor_last(robot: RobotModel, q: F64, qd: F64, qdd: F64) -> F64:
    import pinocchio as pin

    pm = robot.pin_model
    y = pin.computeJointTorqueRegressor(pm, pm.createData(), q, qd, qdd)
    return np.asarray(y[:, -10:])


RR_Q0 = np.array([0.2, 0.4])
TETIS_Q0 = np.array([0.0, -0.87, 1.8, -0.93])


def test_the_rr_planar_payload_is_identified_and_its_model_is_the_true_one() -> None:
    ident = PayloadIdentifier(builtin("rr-planar"))
    true = rr_planar_payload()
    rep = feed(ident, true, 1000, RR_Q0)
    assert rep is not None
    assert rep.status == IdentStatus.UPDATED
    assert rep.excited == 4  # m, m c_x, m c_y, I_zz: all a planar arm's torques depend on
    est = ident.estimate
    assert est is not None
    assert est.mass_kg == pytest.approx(10.0, abs=1e-6)
    np.testing.assert_allclose(est.com_m, [-0.5, 0.0, 0.0], atol=1e-6)
    assert est.inertia_zz == pytest.approx(12.2, abs=1e-6)
    assert np.linalg.eigvalsh(est.inertia_com)[0] >= -1e-9  # a body: the unexcited part chosen so
    model = ident.identified_model()
    rng = np.random.default_rng(1)
    for _ in range(20):  # every state of a planar arm, not only the motion's
        q, qd, qdd = rng.uniform(-3, 3, 2), rng.uniform(-3, 3, 2), rng.uniform(-9, 9, 2)
        np.testing.assert_allclose(model.inverse_dynamics(q, qd, qdd), true.inverse_dynamics(q, qd, qdd), atol=1e-6)


def test_the_tetis_point_mass_is_identified_as_a_physical_body() -> None:
    ident = PayloadIdentifier(builtin("tetis"))
    true = tetis_payload(0.2)
    rep = feed(ident, true, 2000, TETIS_Q0)
    assert rep is not None
    assert rep.status == IdentStatus.UPDATED
    est = ident.estimate
    assert est is not None
    assert est.mass_kg == pytest.approx(0.2, rel=1e-3)
    assert float(np.linalg.norm(est.com_m)) < 1e-3  # the point mass sits at the DH frame 4 origin
    assert np.linalg.eigvalsh(pseudo_inertia(est.parameters))[0] >= -1e-12
    model = ident.identified_model()
    for k in range(0, 2000, 97):  # along the motion it was identified on
        q, qd, qdd = swing(4, k, TETIS_Q0)
        np.testing.assert_allclose(model.inverse_dynamics(q, qd, qdd), true.inverse_dynamics(q, qd, qdd), atol=1e-3)


def test_the_nearest_realisable_body_of_a_realisable_one_is_itself() -> None:
    pi = np.array([2.0, 0.2, -0.1, 0.05, 0.3, 0.01, 0.4, 0.0, 0.02, 0.5])
    assert np.linalg.eigvalsh(pseudo_inertia(pi))[0] > 0.0
    np.testing.assert_allclose(nearest_realisable(pi, np.eye(10)), pi, atol=1e-12)
    negative = pi.copy()
    negative[0] = -1.0
    fixed = nearest_realisable(negative, np.eye(10))
    assert np.linalg.eigvalsh(pseudo_inertia(fixed))[0] >= -1e-12


def test_a_nan_or_absurd_reading_is_refused_and_changes_nothing() -> None:
    ident = PayloadIdentifier(builtin("rr-planar"), IdentificationParams(decimation=1))
    q, qd, qdd = swing(2, 3, RR_Q0)
    tau = np.array([1.0, math.nan])
    assert ident.observe(q, qd, qdd, tau) == SampleStatus.REFUSED_NONFINITE
    assert ident.observe(q, np.array([1e300, 0.0]), qdd, np.ones(2)) == SampleStatus.REFUSED_NONFINITE
    rep = ident.update()
    assert rep.status == IdentStatus.FROZEN
    assert "2 sample(s) refused" in rep.reason
    assert ident.estimate is None
    assert ident.identified_model() is ident.nominal


def test_no_motion_no_excitation_the_estimate_is_frozen() -> None:
    # one-joint turns about the vertical: at rest the payload makes no torque at all
    ident = PayloadIdentifier(builtin("one-joint"), IdentificationParams(decimation=1))
    for _ in range(50):
        ident.observe(np.array([0.3]), np.zeros(1), np.zeros(1), np.zeros(1))
    rep = ident.update()
    assert rep.status == IdentStatus.FROZEN
    assert rep.reason.startswith("not excited")
    assert ident.identified_model() is ident.nominal


@pytest.mark.parametrize(
    ("bad", "status", "words"),
    [
        ({"scale": 1.5}, IdentStatus.REFUSED_INCONSISTENT, "inconsistent torques"),  # a wrong torque constant
        ({"stall": 0}, IdentStatus.REFUSED_INCONSISTENT, "inconsistent torques"),  # joint 1 stalled
    ],
)
def test_torques_the_model_cannot_explain_are_refused_and_the_last_good_model_stays(
    bad: dict[str, object], status: IdentStatus, words: str
) -> None:
    ident = PayloadIdentifier(builtin("rr-planar"))
    true = rr_planar_payload()
    assert feed(ident, true, 500, RR_Q0).status == IdentStatus.UPDATED  # type: ignore[union-attr]
    good, model = ident.estimate, ident.identified_model()
    rep = feed(ident, true, 50, RR_Q0, start=500, **bad)
    assert rep is not None
    assert rep.status == status
    assert words in rep.reason
    assert ident.estimate is good
    assert ident.identified_model() is model
    assert feed(ident, true, 100, RR_Q0, start=550).status == IdentStatus.UPDATED  # type: ignore[union-attr]


def test_a_negative_mass_is_not_a_physical_body() -> None:
    nominal = builtin("rr-planar")
    ident = PayloadIdentifier(nominal)
    minus = -(
        rr_planar_payload().pin_model.inertias[2].toDynamicParameters()
        - nominal.pin_model.inertias[2].toDynamicParameters()
    )
    rep = feed(ident, None, 500, RR_Q0, extra=np.asarray(minus))
    assert rep is not None
    assert rep.status == IdentStatus.REFUSED_NONPHYSICAL
    assert rep.reason.startswith("not a physical body: mass -")
    assert ident.estimate is None


def test_a_diverging_estimate_is_refused() -> None:
    nominal = builtin("rr-planar")
    heavy = IdentificationParams(max_payload_kg=5.0)
    rep = feed(PayloadIdentifier(nominal, heavy), rr_planar_payload(), 1000, RR_Q0)
    assert rep is not None
    assert rep.status == IdentStatus.REFUSED_DIVERGING
    assert "mass 10 kg (max_payload_kg 5)" in rep.reason
    # a jump: 10 kg, then (short memory) 14 kg within one update
    ident = PayloadIdentifier(nominal, IdentificationParams(forgetting=0.5, max_step=0.01))
    assert feed(ident, rr_planar_payload(), 1000, RR_Q0).status == IdentStatus.UPDATED  # type: ignore[union-attr]
    rep = feed(ident, rr_planar_payload(14.0, 12.2), 50, RR_Q0, start=1000)
    assert rep is not None
    assert rep.status == IdentStatus.REFUSED_DIVERGING
    assert "in one update" in rep.reason
    assert ident.estimate is not None
    assert ident.estimate.mass_kg == pytest.approx(10.0, abs=1e-6)


def test_bad_settings_name_the_field() -> None:
    for field, value in (("forgetting", 0.0), ("decimation", 0), ("max_residual", math.nan), ("window", -1)):
        with pytest.raises(ValueError, match=f"identification.{field}"):
            IdentificationParams(**{field: value})  # type: ignore[arg-type]


@pytest.fixture
def primed() -> PayloadIdentifier:
    """Every tick a sample, room for the 250 calls of a measurement (counts stay small ints: a
    Python int above 256 is an allocation of its own, which is not what this checks)."""
    return PayloadIdentifier(builtin("tetis"), IdentificationParams(decimation=1, window=256))


@pytest.mark.alloc
@pytest.mark.parametrize("reading", ["good", "nan"])
def test_observe_allocates_less_than_one_temporary(primed: PayloadIdentifier, reading: str) -> None:
    q, qd, qdd = swing(4, 7, TETIS_Q0)
    tau = np.ones(4) if reading == "good" else np.array([1.0, math.nan, 1.0, 1.0])
    expected = SampleStatus.TAKEN if reading == "good" else SampleStatus.REFUSED_NONFINITE
    assert primed.observe(q, qd, qdd, tau) == expected
    _, one_temporary = traced_bytes(lambda: np.negative(q))
    grown, peak = traced_bytes(lambda: primed.observe(q, qd, qdd, tau), calls=200)
    assert grown == 0
    assert peak < one_temporary


@pytest.mark.alloc
def test_the_alloc_check_catches_a_planted_temporary(primed: PayloadIdentifier) -> None:
    q, qd, qdd = swing(4, 7, TETIS_Q0)
    tau = np.ones(4)

    def leaky() -> SampleStatus:
        return primed.observe(q, qd, qdd, tau * 1.0)  # the kind of temporary a careless caller adds

    _, one_temporary = traced_bytes(lambda: np.negative(q))
    _, peak = traced_bytes(leaky, calls=200)
    assert peak >= one_temporary


floats = st.floats(width=64, allow_nan=True, allow_infinity=True)


@settings(max_examples=60, deadline=None)
@given(
    readings=st.lists(arrays(np.float64, (4, 2), elements=floats), min_size=1, max_size=20),
)
def test_any_reading_gives_a_status_and_never_a_non_finite_model(readings: list[F64]) -> None:
    ident = PayloadIdentifier(builtin("rr-planar"), IdentificationParams(decimation=1))
    for r in readings:
        assert ident.observe(r[0], r[1], r[2], r[3]) in SampleStatus
    rep = ident.update()
    assert rep.status in IdentStatus
    if ident.estimate is not None:
        assert np.all(np.isfinite(ident.estimate.parameters))
        assert np.linalg.eigvalsh(pseudo_inertia(ident.estimate.parameters))[0] >= -1e-9
