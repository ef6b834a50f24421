"""The unknown payload on the last link, identified online from measured joint torques.

The rigid-body dynamics are linear in the inertial parameters, ``τ = Y(q, q̇, q̈) π``; Pinocchio
computes ``Y`` (``computeJointTorqueRegressor``, 10 columns per body). A payload rigidly fixed to the
last link adds ``π_p`` to that link's 10 parameters, so the torque the nominal model does not explain
is ``r = τ_meas − ID_nominal(q, q̇, q̈) = Y_last(q, q̇, q̈) π_p`` (``Y_last``: the last joint's
columns; parameters in its joint frame: ``m, m c_x, m c_y, m c_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz``,
the inertia about the joint frame's origin). :class:`PayloadIdentifier` fits ``π_p``:

* **per control tick** :meth:`~PayloadIdentifier.observe` copies ``(q, q̇, q̈, τ)`` into a
  preallocated buffer (every ``decimation``-th tick; a sample with a NaN or inf, or an entry beyond
  ``max_reading``, is refused and counted). Bounded work, no numpy allocation (the tracemalloc
  test): Pinocchio's regressor call allocates its result, so it is not made here;
* **between re-plans** :meth:`~PayloadIdentifier.update` builds the regressors of the buffered
  samples and folds them into the information form of recursive least squares with a forgetting
  factor λ per sample (``A ← λᵐ A + Σ YᵀY``, ``b ← λᵐ b + Σ Yᵀ r``), parameters normalised by a
  mass and a length scale so that one condition number compares them.

**Excitation.** Only directions of parameter space the motion excites are identified: the
eigenvectors of ``A`` whose eigenvalue is within ``max_condition`` of the largest (and the largest
above ``min_information`` per sample); the others keep their last value (unless physical
consistency moves them, below). Some directions no motion
of the robot excites (a planar arm never feels its links' ``I_xx``); others only some motions do:
the directions a motion along the path does not excite do not change the torques along it, nor the
planner's tables there. No excited direction: the estimate is frozen (status FROZEN).

**Bad input** is refused with a status and a reason, and the estimate is left as it was (the
caller keeps the last good model; the refused batch is not folded in): a non-finite reading
(per sample), torques the rigid-body model cannot explain (the fit's residual above
``max_residual`` × the torques' RMS: a wrong torque constant, a stalled joint), an estimate that
is not a physical body, or one that diverges (a mass beyond ``max_payload_kg``, or a step larger
than ``max_step`` in normalised units).

**Physical consistency** (Wensing, Kim, Slotine 2017): a body is realisable iff its pseudo-inertia
``J = [[Σ, h], [hᵀ, m]] ⪰ 0`` with ``Σ = ½ tr(I) 1 − I`` — mass ≥ 0 and the inertia about the
centre of mass positive semidefinite, with the triangle inequalities. The estimate handed on is the
realisable body nearest the least-squares one in the data's metric (``(θ' − θ)ᵀ A (θ' − θ)``, the
squared torque residual the change adds; :func:`nearest_realisable`): directions the motion does
not excite cost nothing there and move as realisability needs, and a point mass (on the set's
boundary, where noise puts half its estimates just outside) costs next to nothing. An estimate
whose nearest realisable body leaves more than ``consistency_tol`` of the torque the nominal model
misses unexplained (a negative mass, an inertia breaking the triangle inequalities) is refused.

:meth:`~PayloadIdentifier.identified_model` gives the nominal :class:`RobotModel` with the last
accepted payload added, from which the planner's dynamic tables (:mod:`controller.robot.tables`)
and the energy correction can be rebuilt between re-plans. The planner itself never imports this.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from controller.robot.model import RobotModel

F64 = npt.NDArray[np.float64]

__all__ = [
    "IdentStatus",
    "IdentificationParams",
    "IdentificationReport",
    "PayloadEstimate",
    "PayloadIdentifier",
    "SampleStatus",
    "nearest_realisable",
    "pseudo_inertia",
]

_P = 10  # inertial parameters of one body


class SampleStatus(IntEnum):
    """What :meth:`PayloadIdentifier.observe` did with one tick's reading."""

    TAKEN = 1
    SKIPPED = 0  #: not a decimation tick
    REFUSED_NONFINITE = -1  #: a NaN, inf or an entry beyond max_reading in q, q̇, q̈ or τ: dropped
    BUFFER_FULL = -2  #: the buffer is full (update() not called often enough): dropped


class IdentStatus(IntEnum):
    """The outcome of :meth:`PayloadIdentifier.update` (≥ 0: nothing wrong)."""

    UPDATED = 1  #: a new estimate accepted
    FROZEN = 0  #: the motion excites nothing (or no sample): the estimate kept
    REFUSED_INCONSISTENT = -2  #: torques the rigid-body model cannot explain
    REFUSED_NONPHYSICAL = -3  #: no realisable body has these parameters
    REFUSED_DIVERGING = -4  #: beyond max_payload_kg, or a step beyond max_step


@dataclass(frozen=True)
class IdentificationParams:
    """Settings of :class:`PayloadIdentifier` (units in the names; scales default from the robot)."""

    decimation: int = 5  #: one sample every this many ticks
    max_reading: float = 1e6  #: a reading beyond this (rad, rad/s, rad/s², N·m) is refused, as NaN is
    window: int = 64  #: samples buffered between two updates
    forgetting: float = 0.999  #: λ per sample (0.999: ~1000 samples of memory)
    max_condition: float = 1e4  #: directions below λ_max / this are not excited
    min_information: float = 1e-8  #: λ_max per sample below this [N²m² per normalised unit²]: frozen
    max_residual: float = 0.2  #: the fit's residual RMS over the torques' RMS, above: inconsistent
    residual_floor_nm: float = 1e-3  #: a residual RMS below this is never inconsistent [N·m]
    max_payload_kg: float = 50.0  #: a mass beyond this: diverging
    max_step: float = 5.0  #: an update moving the estimate more than this (normalised): diverging
    #: the nearest realisable body may leave this fraction more of the torque the nominal model misses
    consistency_tol: float = 0.1
    mass_scale_kg: float | None = None  #: default: the nominal last link's mass
    length_scale_m: float | None = None  #: default: the last joint to the task frame (≥ 0.05 m)

    def __post_init__(self) -> None:
        checks = (
            ("decimation", self.decimation >= 1),
            ("max_reading", self.max_reading > 0.0),
            ("window", self.window >= 1),
            ("forgetting", 0.0 < self.forgetting <= 1.0),
            ("max_condition", self.max_condition > 1.0),
            ("min_information", self.min_information >= 0.0),
            ("max_residual", self.max_residual > 0.0),
            ("residual_floor_nm", self.residual_floor_nm >= 0.0),
            ("max_payload_kg", self.max_payload_kg > 0.0),
            ("max_step", self.max_step > 0.0),
            ("consistency_tol", self.consistency_tol >= 0.0),
            ("mass_scale_kg", self.mass_scale_kg is None or self.mass_scale_kg > 0.0),
            ("length_scale_m", self.length_scale_m is None or self.length_scale_m > 0.0),
        )
        for name, ok in checks:
            value = getattr(self, name)
            if not ok or (isinstance(value, float) and not math.isfinite(value)):
                raise ValueError(f"identification.{name}: {value!r} is out of range")


@dataclass(frozen=True)
class PayloadEstimate:
    """A payload in the last link's frame: mass [kg], centre of mass (3,) [m], inertia about it (3, 3)
    [kg·m²]; ``parameters``: the 10 parameters in the last joint's frame (module doc)."""

    mass_kg: float
    com_m: F64
    inertia_com: F64
    parameters: F64

    @property
    def inertia_zz(self) -> float:
        """``I_zz`` about the centre of mass [kg·m²] (the planar arms' one inertia)."""
        return float(self.inertia_com[2, 2])


@dataclass(frozen=True)
class IdentificationReport:
    """What one :meth:`PayloadIdentifier.update` found (for the caller's log)."""

    status: IdentStatus
    reason: str
    samples: int  #: samples used by this update
    refused_samples: int  #: samples refused since the previous update (non-finite, buffer full)
    excited: int  #: parameter directions identified (of 10)
    condition: float  #: λ_max / λ_min over the excited directions (inf: none)
    residual_ratio: float  #: the batch's residual RMS over its torque RMS (NaN: no fit)
    estimate: PayloadEstimate | None  #: the accepted estimate after this update (None: none yet)


def pseudo_inertia(pi: F64) -> F64:
    """The 4×4 pseudo-inertia ``[[Σ, h], [hᵀ, m]]`` of 10 parameters ``(m, h, I_xx, I_xy, I_yy,
    I_xz, I_yz, I_zz)``, ``Σ = ½ tr(I) 1 − I``: positive semidefinite iff a body has them."""
    m, hx, hy, hz, ixx, ixy, iyy, ixz, iyz, izz = (float(x) for x in pi)
    inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    out = np.empty((4, 4))
    out[:3, :3] = 0.5 * np.trace(inertia) * np.eye(3) - inertia
    out[:3, 3] = out[3, :3] = (hx, hy, hz)
    out[3, 3] = m
    return out


# orthonormal coordinates of a pseudo-inertia: its upper triangle, off-diagonals × √2 (Frobenius = 2-norm)
_IU = np.triu_indices(4)
_W = np.where(_IU[0] == _IU[1], 1.0, math.sqrt(2.0))


def _j_coords(j: F64) -> F64:
    return np.asarray(j[_IU] * _W)


def _j_matrix(u: F64) -> F64:
    j = np.zeros((4, 4))
    j[_IU] = u / _W
    return j + np.triu(j, 1).T


#: θ → the orthonormal coordinates of J(θ) (a linear bijection of the 10 parameters), and back
_TO_J = np.column_stack([_j_coords(pseudo_inertia(e)) for e in np.eye(_P)])
_FROM_J = np.linalg.inv(_TO_J)


def _psd_part(u: F64) -> F64:
    w, v = np.linalg.eigh(_j_matrix(u))
    return _j_coords((v * np.maximum(w, 0.0)) @ v.T)


def nearest_realisable(theta: F64, info: F64, iterations: int = 100) -> F64:
    """The parameters nearest ``theta`` in the metric of ``info`` (``(θ' − θ)ᵀ A (θ' − θ)``: the
    squared torque residual the change adds) whose pseudo-inertia is positive semidefinite:
    accelerated projected gradient (FISTA) with the eigenvalue clip as the projection. A ridge of
    1e-9 λ_max keeps directions ``info`` does not weigh where they were unless realisability needs
    them elsewhere."""
    if float(np.linalg.eigvalsh(pseudo_inertia(theta))[0]) >= 0.0:
        return theta  # realisable already: it is its own nearest
    u_hat = _TO_J @ theta
    a = _FROM_J.T @ info @ _FROM_J
    a += 1e-9 * max(float(np.linalg.eigvalsh(a)[-1]), 1e-300) * np.eye(_P)
    step = 1.0 / float(np.linalg.eigvalsh(a)[-1])
    u = _psd_part(u_hat)
    y, t = u.copy(), 1.0
    for _ in range(iterations):
        u_next = _psd_part(y - step * (a @ (y - u_hat)))
        t_next = 0.5 * (1.0 + math.sqrt(1.0 + 4.0 * t * t))
        y = u_next + ((t - 1.0) / t_next) * (u_next - u)
        done = float(np.linalg.norm(u_next - u)) <= 1e-10 * (1.0 + float(np.linalg.norm(u)))
        u, t = u_next, t_next
        if done:
            break
    return np.asarray(_FROM_J @ u)


@dataclass
class _Fit:
    """The information-form least squares, normalised parameters."""

    info: F64 = field(default_factory=lambda: np.zeros((_P, _P)))
    rhs: F64 = field(default_factory=lambda: np.zeros(_P))
    samples: float = 0.0  #: the effective number of samples (forgetting applied)


class PayloadIdentifier:
    """Fits the payload on the last link of ``nominal`` from measured joint torques (module doc).

    Per tick, :meth:`observe`; between re-plans, :meth:`update`; the model to plan with,
    :meth:`identified_model` (the nominal one until an estimate is accepted).
    """

    def __init__(self, nominal: RobotModel, params: IdentificationParams | None = None) -> None:
        self.nominal = nominal
        self.params = p = params or IdentificationParams()
        n = nominal.nq
        self.n = n
        pm = nominal.pin_model
        frame = pm.frames[pm.getFrameId(nominal.link_frames[-1])]
        self._joint = int(frame.parentJoint)
        self._link_in_joint = pin.SE3(frame.placement)
        self._columns = slice(_P * (self._joint - 1), _P * self._joint)
        self._data = pm.createData()
        mass = p.mass_scale_kg or max(float(pm.inertias[self._joint].mass), 1e-3)
        task = pm.frames[pm.getFrameId(nominal.task_spec.frame)]
        reach = float(np.linalg.norm(task.placement.translation)) if int(task.parentJoint) == self._joint else 0.0
        length = p.length_scale_m or max(reach, 0.05)
        #: π = scale ⊙ θ: θ the normalised parameters (mass, first moments, inertias of order 1)
        self.scale = np.array([mass] + [mass * length] * 3 + [mass * length * length] * 6)
        self._buf = np.zeros((p.window, 4, n))  # q, q̇, q̈, τ per sample
        # views made once (indexing makes a new view object each time): the sample and its 4 rows
        self._rows = [(b, b[0], b[1], b[2], b[3]) for b in self._buf]
        self._ones = np.ones(n)
        self._ones4 = np.ones(4)
        self._over = np.zeros((4, n))
        self._bound = np.array(p.max_reading)
        self._probe4 = np.zeros(4)
        self._probe = np.zeros(())
        # the 0 and 1 of min(max(·, 0), 1): 0-d arrays (a Python float is boxed on every call)
        self._probe0, self._one0 = np.zeros(()), np.ones(())
        self._count = 0
        self._skip = 0  # ticks to skip before the next sample (small ints: no allocation)
        self._refused = 0
        self._fit = _Fit()
        self._theta = np.zeros(_P)  # the accepted estimate, normalised (the prior: no payload)
        self._accepted: PayloadEstimate | None = None
        self._model: RobotModel | None = None
        self.last_report: IdentificationReport | None = None

    # ------------------------------------------------------------------ per tick
    def observe(self, q: F64, qd: F64, qdd: F64, tau: F64) -> SampleStatus:
        """One tick's measured state, acceleration (or an estimate of it) and joint torque [N·m];
        no numpy allocation, O(n). A sample with a NaN, an inf or an entry beyond ``max_reading``
        is refused."""
        if self._skip:
            self._skip -= 1
            return SampleStatus.SKIPPED
        self._skip = self.params.decimation - 1
        k = self._count
        if k >= self.params.window:
            self._refused += 1
            return SampleStatus.BUFFER_FULL
        row, row_q, row_qd, row_qdd, row_tau = self._rows[k]
        np.copyto(row_q, q)
        np.copyto(row_qd, qd)
        np.copyto(row_qdd, qdd)
        np.copyto(row_tau, tau)
        # Σ max(|x| − bound, 0) over the sample: 0 unless an entry is NaN, inf or beyond the bound
        over = self._over
        np.abs(row, out=over)
        np.subtract(over, self._bound, out=over)
        np.maximum(over, self._probe0, out=over)
        np.minimum(over, self._one0, out=over)  # each term ≤ 1: the sum cannot overflow
        np.dot(self._ones4, np.dot(over, self._ones, out=self._probe4), out=self._probe)
        if self._probe.item() != 0.0:
            self._refused += 1
            return SampleStatus.REFUSED_NONFINITE
        self._count = k + 1
        return SampleStatus.TAKEN

    # ------------------------------------------------------------------ between re-plans
    def update(self) -> IdentificationReport:
        """Folds the buffered samples into the fit and, where the motion excites, updates the
        estimate; refuses bad data with a reason (module doc). Empties the buffer."""
        p = self.params
        m = self._count
        refused, self._refused, self._count = self._refused, 0, 0
        if m == 0:
            return self._report(IdentStatus.FROZEN, "no samples since the last update", 0, refused, 0)
        n = self.n
        y = np.empty((m * n, _P))
        r = np.empty(m * n)
        tau = np.empty(m * n)
        pm = self.nominal.pin_model
        for i in range(m):
            q, qd, qdd, t = self._buf[i]
            reg = np.asarray(pin.computeJointTorqueRegressor(pm, self._data, q, qd, qdd)).reshape(n, -1)  # (1, ·) too
            y[i * n : (i + 1) * n] = reg[:, self._columns] * self.scale
            r[i * n : (i + 1) * n] = t - self.nominal.inverse_dynamics(q, qd, qdd)
            tau[i * n : (i + 1) * n] = t
        decay = p.forgetting**m
        fit = _Fit(decay * self._fit.info + y.T @ y, decay * self._fit.rhs + y.T @ r, decay * self._fit.samples + m)
        if not (bool(np.all(np.isfinite(fit.info))) and bool(np.all(np.isfinite(fit.rhs)))):  # pragma: no cover
            why = "inconsistent torques: the batch's regressor is not finite"  # (observe bounds every reading)
            return self._report(IdentStatus.REFUSED_INCONSISTENT, why, m, refused, 0)
        w, v = np.linalg.eigh(fit.info)
        w_max = float(w[-1])
        excited = (w >= w_max / p.max_condition) & (w > 0.0)
        if w_max <= p.min_information * fit.samples * n or not bool(np.any(excited)):
            self._fit = fit  # no information lost: it is what the motion gave
            why = f"not excited: largest information {w_max / max(fit.samples * n, 1.0):.3g} per sample"
            return self._report(IdentStatus.FROZEN, why, m, refused, 0)
        ve, vu = v[:, excited], v[:, ~excited]
        theta = ve @ ((ve.T @ fit.rhs) / w[excited]) + vu @ (vu.T @ self._theta)
        cond = w_max / float(np.min(w[excited]))
        k = int(np.count_nonzero(excited))
        rms_res = math.sqrt(float(np.mean((r - y @ theta) ** 2)))
        rms_tau = math.sqrt(float(np.mean(tau**2)))
        ratio = rms_res / rms_tau if rms_tau > 0.0 else math.inf
        if rms_res > p.residual_floor_nm and ratio > p.max_residual:
            why = (
                f"inconsistent torques: the fit leaves {rms_res:.3g} N·m RMS, {100 * ratio:.1f} % of the "
                f"torques' (max_residual {100 * p.max_residual:g} %)"
            )
            return self._report(IdentStatus.REFUSED_INCONSISTENT, why, m, refused, k, cond, ratio)
        # the nearest realisable body in the data's metric: what forcing physics costs the fit
        physical = nearest_realisable(theta, fit.info)
        rms_r = math.sqrt(float(np.mean(r**2)))
        cost = math.sqrt(float(np.mean((r - y @ physical) ** 2))) - rms_res
        if cost > max(p.consistency_tol * rms_r, p.residual_floor_nm):
            why = (
                f"not a physical body: {_violation(theta * self.scale)}; the nearest one leaves {cost:.3g} N·m RMS "
                f"more of the torque the nominal model misses ({rms_r:.3g} N·m RMS; consistency_tol "
                f"{100 * p.consistency_tol:g} %)"
            )
            return self._report(IdentStatus.REFUSED_NONPHYSICAL, why, m, refused, k, cond, ratio)
        theta = physical
        pi = theta * self.scale
        step = float(np.linalg.norm(ve.T @ (theta - self._theta)))  # the excited part: the rest is a choice
        if pi[0] > p.max_payload_kg or (self._accepted is not None and step > p.max_step):
            why = (
                f"diverging: mass {pi[0]:.4g} kg (max_payload_kg {p.max_payload_kg:g})"
                if pi[0] > p.max_payload_kg
                else f"diverging: the estimate moved {step:.3g} (normalised) in one update (max_step {p.max_step:g})"
            )
            return self._report(IdentStatus.REFUSED_DIVERGING, why, m, refused, k, cond, ratio)
        self._fit, self._theta = fit, theta
        self._accepted = self._estimate(pi)
        self._model = None
        return self._report(IdentStatus.UPDATED, f"{k} of 10 directions excited", m, refused, k, cond, ratio)

    def _report(
        self,
        status: IdentStatus,
        reason: str,
        samples: int,
        refused: int,
        excited: int,
        condition: float = math.inf,
        residual: float = math.nan,
    ) -> IdentificationReport:
        if refused:
            reason += f"; {refused} sample(s) refused (non-finite or buffer full)"
        rep = IdentificationReport(status, reason, samples, refused, excited, condition, residual, self._accepted)
        self.last_report = rep
        return rep

    def _estimate(self, pi: F64) -> PayloadEstimate:
        if pi[0] <= 1e-12:  # no mass: no centre of mass either (realisable: h = 0 then)
            rot = self._link_in_joint.rotation
            i_o = pseudo_inertia(pi)[:3, :3]
            i_o = np.trace(i_o) * np.eye(3) - i_o
            return PayloadEstimate(0.0, np.zeros(3), rot.T @ i_o @ rot, pi.copy())
        body = self._link_in_joint.actInv(pin.Inertia.FromDynamicParameters(pi))
        return PayloadEstimate(float(body.mass), np.array(body.lever), np.array(body.inertia), pi.copy())

    # ------------------------------------------------------------------ results
    @property
    def estimate(self) -> PayloadEstimate | None:
        """The last accepted payload (None: none yet)."""
        return self._accepted

    def identified_model(self) -> RobotModel:
        """The nominal robot with the last accepted payload on its last link (the nominal robot
        itself until one is accepted)."""
        est = self._accepted
        if est is None or est.mass_kg <= 0.0:
            return self.nominal
        if self._model is None:
            self._model = self.nominal.with_payload(est.mass_kg, est.com_m, est.inertia_com)
        return self._model

    def reset(self) -> None:
        """Forget every sample and estimate (a new payload was mounted)."""
        self._count = self._skip = self._refused = 0
        self._fit = _Fit()
        self._theta = np.zeros(_P)
        self._accepted = self._model = self.last_report = None


def _violation(pi: F64) -> str:
    """Which realisability condition ``pi`` breaks first, in words."""
    m = float(pi[0])
    if m <= 0.0:
        return f"mass {m:.4g} kg"
    c = pi[1:4] / m
    i_o = np.array([[pi[4], pi[5], pi[7]], [pi[5], pi[6], pi[8]], [pi[7], pi[8], pi[9]]])
    i_c = i_o - m * (float(c @ c) * np.eye(3) - np.outer(c, c))
    d = np.diag(i_c)
    for a, b, cc, names in ((0, 1, 2, "Ixx + Iyy ≥ Izz"), (1, 2, 0, "Iyy + Izz ≥ Ixx"), (0, 2, 1, "Ixx + Izz ≥ Iyy")):
        if d[a] + d[b] < d[cc]:
            return f"the inertia about the centre of mass breaks {names} by {d[cc] - d[a] - d[b]:.3g} kg·m²"
    return f"the inertia about the centre of mass is not positive semidefinite (eigenvalues {np.linalg.eigvalsh(i_c)})"
