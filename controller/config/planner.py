"""Configuration of the planner side: the path, the lifted system and the planner.

Shared by the service configuration (:mod:`controller.config.service`) and the ``sim`` scenario
files; each model maps onto the plain objects of :mod:`controller.planner` (``build()``,
``to_params()``), so no pydantic object reaches the control loop.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Literal

from pydantic import Field, model_validator

from controller.config.loading import Frozen
from controller.planner import (
    DynamicTables,
    FourierPath,
    GeometricPath,
    LiftedSystem,
    LinePath,
    Planner,
    PlannerParams,
    SinusoidPath,
    SinusoidTerm,
    SplinePath,
    thesis_system,
)
from controller.planner.correction import ModelCorrection
from controller.planner.lifted import system_from_poles
from controller.planner.optimal import OptimalPlanner, TimingParams

if TYPE_CHECKING:
    from controller.robot.limits import JointLimits


class SinusoidTermConfig(Frozen):
    """``amplitude · sin(omega_pi·π·s + phase)`` (``kind = "cos"``: cosine) on ``component``."""

    component: int = Field(ge=0, description="the path component the term adds to (0-based)")
    amplitude: float = Field(description="amplitude of the term, in the path's units (rad for a joint path)")
    omega_pi: float = Field(description="angular frequency in s, in multiples of π")
    phase: float = Field(default=0.0, description="phase added to omega_pi·π·s [rad]")
    kind: Literal["sin", "cos"] = Field(default="sin", description="sin or cos")


class PathConfig(Frozen):
    """The path ``f(s)``: ``sinusoid`` (offset + terms), ``fourier`` (Table 4.1 form), ``line``
    (``start`` → ``end``) or ``spline`` (C² cubic through ``waypoints``, optional ``knots``)."""

    kind: Literal["sinusoid", "fourier", "line", "spline"] = Field(
        description=(
            "sinusoid (offset + terms), fourier (thesis Table 4.1), line (start → end) or spline (through waypoints)"
        )
    )
    space: Literal["joint", "task"] = Field(
        default="joint",
        description=(
            "joint: the components are joint angles; task: end-effector coordinates, mapped to joints by IK at start-up"
        ),
    )
    offset: list[float] = Field(
        default_factory=list,
        description="sinusoid: the constant part of each component (its length is the path's dimension)",
    )
    terms: list[SinusoidTermConfig] = Field(default_factory=list, description="sinusoid: the terms added to the offset")
    a0: list[float] = Field(default_factory=list, description="fourier: the constant term of each component")
    a: list[list[float]] = Field(
        default_factory=list, description="fourier: cosine coefficients a_i, one list of harmonics per component"
    )
    b: list[list[float]] = Field(
        default_factory=list, description="fourier: sine coefficients b_i, one list of harmonics per component"
    )
    omega_pi: float = Field(
        default=0.0,
        description="fourier: the fundamental angular frequency in s, in multiples of π (two turns over s: 4)",
    )
    start: list[float] = Field(default_factory=list, description="line: f(0)")
    end: list[float] = Field(default_factory=list, description="line: f(1)")
    waypoints: list[list[float]] = Field(
        default_factory=list, description="spline: the points the C² cubic passes through, at least two"
    )
    knots: list[float] | None = Field(
        default=None,
        description="spline: the s of each waypoint, increasing from 0 to 1 (default: chord-length spacing)",
    )
    grid_n: int | None = Field(default=None, ge=2, le=1_000_000, description="tabulation nodes (default adaptive)")

    @model_validator(mode="after")
    def _check(self) -> PathConfig:
        if self.kind == "sinusoid" and not self.offset:
            raise ValueError("a sinusoid path needs `offset`")
        if self.kind == "fourier" and (not self.a0 or self.omega_pi <= 0):
            raise ValueError("a fourier path needs `a0`, `a`, `b` and `omega_pi` > 0")
        if self.kind == "line" and (not self.start or len(self.start) != len(self.end)):
            raise ValueError("a line path needs `start` and `end` of equal length")
        if self.kind == "spline" and len(self.waypoints) < 2:
            raise ValueError("a spline path needs at least two `waypoints`")
        return self

    @property
    def dim(self) -> int:
        if self.kind == "spline":
            return len(self.waypoints[0])
        return len({"sinusoid": self.offset, "fourier": self.a0, "line": self.start}[self.kind])

    def build(self) -> GeometricPath:
        """The planner path (raises the planner's PathError on inconsistent coefficients)."""
        if self.kind == "sinusoid":
            terms = [SinusoidTerm(t.component, t.amplitude, t.omega_pi * math.pi, t.phase, t.kind) for t in self.terms]
            return SinusoidPath(self.offset, terms, space=self.space)
        if self.kind == "fourier":
            return FourierPath(self.a0, self.a, self.b, self.omega_pi * math.pi, space=self.space)
        if self.kind == "spline":
            return SplinePath(self.waypoints, self.knots, space=self.space)
        return LinePath(self.start, self.end, space=self.space)


class LiftedConfig(Frozen):
    """The lifted system, sampled at the control period ``dt_s``.

    Either the thesis family (``a``: ``A_z = [[0,1,0],[0,0,1],[-a,-1,-2]]``, ``B_z = [0,0,a]``)
    or three real negative ``poles`` [1/s] with a ``dc_gain``.
    """

    a: float | None = Field(
        default=None,
        gt=0.0,
        description="the thesis family's parameter: A_z = [[0,1,0],[0,0,1],[−a,−1,−2]], B_z = (0, 0, a)",
    )
    poles: tuple[float, float, float] | None = Field(
        default=None, description="instead of a: three real negative poles of the lifted system [1/s]"
    )
    dc_gain: float = Field(
        default=1.0, gt=0.0, description="with poles: the system's DC gain K_dc (v_min defaults to 1.001/K_dc)"
    )
    dt_s: float = Field(ge=1e-4, le=10.0, description="control period [s], 0.1 ms to 10 s")
    horizon_max: int = Field(ge=1, le=5_000_000, description="longest horizon tabulated [ticks]")

    @model_validator(mode="after")
    def _one(self) -> LiftedConfig:
        if (self.a is None) == (self.poles is None):
            raise ValueError("give exactly one of `a` (thesis family) and `poles`")
        from controller.config.bounds import lifted_problem

        problem = lifted_problem(self.a, self.poles, self.dc_gain)
        if problem:
            raise ValueError(problem)
        return self

    def build(self) -> LiftedSystem:
        a_z, b_z = thesis_system(self.a) if self.a is not None else system_from_poles(self.poles, self.dc_gain)  # type: ignore[arg-type]
        return LiftedSystem(a_z, b_z, self.dt_s, self.horizon_max)


class CopperLossConfig(Frozen):
    """Motor data for the copper losses ``R (τ / (k_t G))²`` [W] the dynamic model adds per joint."""

    resistance_ohm: list[float] = Field(description="terminal resistance per motor [Ω]")
    torque_constant_nm_per_a: list[float] = Field(description="k_t per motor [N·m/A]")
    gear_ratio: list[float] = Field(description="motor revolutions per joint revolution")

    @model_validator(mode="after")
    def _positive(self) -> CopperLossConfig:
        n = len(self.resistance_ohm)
        if not n or len(self.torque_constant_nm_per_a) != n or len(self.gear_ratio) != n:
            raise ValueError("resistance_ohm, torque_constant_nm_per_a and gear_ratio need one entry per joint each")
        if any(r < 0 for r in self.resistance_ohm) or any(
            x <= 0 for x in (*self.torque_constant_nm_per_a, *self.gear_ratio)
        ):
            raise ValueError("need resistance_ohm >= 0, torque_constant_nm_per_a > 0 and gear_ratio > 0")
        return self


class EnergyModelConfig(Frozen):
    """Options of the ``dynamic`` energy model (``planner.energy_model = "dynamic"``).

    ``regeneration``: negative mechanical power is recovered at ``regen_efficiency`` (cost
    ``P⁺ − η P⁻``) instead of paid as ``|P|`` (the thesis, and drives without a regenerative
    supply); ``copper``: motor copper losses added to the work.
    """

    regeneration: bool = Field(
        default=False, description="negative power is recovered at regen_efficiency instead of paid as |P|"
    )
    regen_efficiency: float = Field(default=0.0, ge=0.0, le=1.0, description="η: fraction of P⁻ recovered")
    copper: CopperLossConfig | None = Field(
        default=None, description="motor data: the copper losses R (τ / (k_t G))² are added to the work"
    )

    def table_options(self) -> dict[str, Any]:
        """Keyword arguments of :func:`controller.robot.dynamic_tables`."""
        from controller.robot.tables import MotorConstants

        c = self.copper
        copper = (
            None
            if c is None
            else MotorConstants(tuple(c.resistance_ohm), tuple(c.torque_constant_nm_per_a), tuple(c.gear_ratio))
        )
        return {"copper": copper, "regeneration": self.regeneration, "regen_efficiency": self.regen_efficiency}


class OptimalTimingConfig(Frozen):
    """``[planner.optimal]``: settings of ``planner.timing = "optimal"`` (controller.planner.optimal)."""

    nodes: int = Field(
        default=1000,
        ge=8,
        le=200_000,
        description=("planner segments over the whole path (a fixed uniform grid; about 200 per turn of the path)"),
    )
    iter_budget: int = Field(
        default=8,
        ge=1,
        le=100_000,
        description=(
            "Newton iterations per control tick at most: an unfinished re-plan resumes at the next tick while the "
            "previous plan is followed"
        ),
    )
    fast_iter: int = Field(
        default=15,
        ge=1,
        le=10_000,
        description=("iterations of the simultaneous (b, λ) Newton before the nested price search"),
    )
    cold_iter: int = Field(default=4000, ge=1, le=1_000_000, description="iterations of the cold plan (before moving)")
    follower: Literal["smooth", "exact", "switch-step"] = Field(
        default="smooth",
        description=(
            "smooth: s̈ continuous (C¹ ṡ²(s), bounded jerk); exact: the plan's piecewise-constant s̈; switch-step: "
            "smooth inside a plan, s̈ steps at a re-plan"
        ),
    )
    tol_energy: float = Field(default=1e-4, gt=0.0, lt=0.1, description="relative |W − E| a plan accepts")
    lambda_cap: float = Field(
        default=4.0, gt=1.0, description=("the finish pace's energy price, times the last price that met its budget")
    )
    end_deadband: float = Field(
        default=0.002,
        ge=0.0,
        lt=0.5,
        description=(
            "in the last 5 % of s, a shortfall below this fraction of the initial budget keeps the current plan "
            "instead of the finish pace"
        ),
    )
    tau_margin: float = Field(default=0.0, ge=0.0, lt=0.5, description="plan at (1 − margin) × the torque limits")
    kin_margin: float = Field(
        default=0.01,
        ge=0.0,
        lt=0.5,
        description=(
            "plan at (1 − margin) × the joint speed and acceleration limits (enforced at the grid's nodes and "
            "midpoints; between them the path's curvature adds O(1/N))"
        ),
    )

    def to_timing(
        self, short_budget: str, limits: JointLimits | None, max_duration_s: float = math.inf
    ) -> TimingParams:
        """The plain settings of the planner, with the joint limits (None: no limit) and the run's
        time limit (``loops.max_duration_s``: a jerk limit the path cannot finish within is refused)."""

        def vec(x: Any) -> tuple[float, ...]:
            return () if x is None else tuple(float(v) for v in x)

        return TimingParams(
            nodes=self.nodes,
            short_budget=short_budget,  # type: ignore[arg-type]
            iter_budget=self.iter_budget,
            fast_iter=self.fast_iter,
            cold_iter=self.cold_iter,
            follower=self.follower,
            tol_energy=self.tol_energy,
            lambda_cap=self.lambda_cap,
            end_deadband=self.end_deadband,
            tau_margin=self.tau_margin,
            kin_margin=self.kin_margin,
            tau_max=vec(None if limits is None else limits.torque),
            vel_max=vec(None if limits is None else limits.velocity),
            acc_max=vec(None if limits is None else limits.acceleration),
            jerk_max=vec(None if limits is None else limits.jerk),
            max_duration_s=max_duration_s,
        )


class PlannerConfig(Frozen):
    """Maps onto :class:`controller.planner.PlannerParams` (same names) plus ``v0``, and, with
    ``timing = "optimal"``, onto :class:`controller.planner.optimal.TimingParams`.

    Each update rule has its own gain: ``mu`` for ``fixed-gain`` (v per energy unit, the thesis's
    1e-8 … 1), ``newton_step`` for ``newton`` (dimensionless, default 1: a full Newton step). A
    ``mu`` with ``update = "newton"`` and no ``newton_step`` is refused (it would have been the
    newton step: a fixed-gain ``mu = 1e-5`` left in place made newton barely move).
    """

    timing: Literal["thesis", "optimal"] = Field(
        default="thesis",
        description=(
            "thesis: the lifted system driven by one v (RHPC-Newton); optimal: the least time to rest within the "
            "budget and the joint limits, re-planned (docs/optimal-timing.md)"
        ),
    )
    v0: float | None = Field(default=None, gt=0.0, description='initial v (timing = "thesis")')
    mu: float | None = Field(default=None, gt=0.0, description="fixed-gain step gain [v per energy unit]")
    newton_step: float | None = Field(
        default=None, gt=0.0, description=("newton step gain (dimensionless; default 1: a full Newton step)")
    )
    update: Literal["fixed-gain", "newton"] = Field(
        default="fixed-gain",
        description="the update of v: newton (eq. 3.3 / 3.25) or fixed-gain (v ← v − μ e, eq. 4.5)",
    )
    energy_sum: Literal["per-sample", "integral"] = Field(
        default="per-sample",
        description="per-sample: eq. 4.2 as printed; integral: Σ ṡ E Δt (eq. 3.21, joules with the dynamic model)",
    )
    derivative: Literal["total", "fixed-horizon"] = Field(
        default="total",
        description="newton's ∂J/∂v: total (the horizon end moves with v) or fixed-horizon (m held, thesis §3.3)",
    )
    armijo: bool = Field(default=False, description="backtrack the update on the predicted error (eq. 3.27–3.28)")
    predict_every: int = Field(
        default=1, ge=1, description="a prediction every N control ticks: the prediction rate is the control rate / N"
    )
    v_min: float | None = Field(default=None, description="lower bound of v (default 1.001/K_dc: s still tends past 1)")
    v_max: float = Field(default=1e9, gt=0.0, description="upper bound of v")
    stride_nodes: int = Field(
        default=0,
        ge=0,
        description=(
            "0: the prediction sums every sample; P > 0: about P quadrature nodes over the horizon (ebplan bench)"
        ),
    )
    freeze_ticks: int = Field(default=0, ge=0, description="hold v when fewer ticks remain (0: never)")
    short_budget: Literal["refuse", "stop", "finish"] = Field(
        default="refuse",
        description=(
            'timing = "optimal", a budget below the least energy the path needs: refuse to start (mid-path: a stop), '
            "stop at rest where the budget runs out, or finish at the slowest admissible pace and report the overspend"
        ),
    )
    optimal: OptimalTimingConfig = Field(
        default_factory=OptimalTimingConfig, description='settings of timing = "optimal"'
    )
    energy_model: Literal["linearized", "dynamic"] = Field(
        default="linearized",
        description=(
            "linearized: the thesis's unit-mass model (planner units); dynamic: the robot's work "
            "m s̈ + c ṡ² + b ṡ + g (J)"
        ),
    )
    energy: EnergyModelConfig = Field(
        default_factory=EnergyModelConfig, description=("options of the dynamic model: regeneration, copper losses")
    )
    model_correction: Literal["none", "online"] = Field(
        default="none",
        description=(
            "online: scale the prediction by the measured/model energy ratio of the executed ticks "
            "(controller.planner.correction); none: the thesis"
        ),
    )
    correction_prior: float = Field(
        default=0.02, gt=0.0, description=("weight of the prior κ = 1, as a fraction of the initial budget")
    )
    correction_limits: tuple[float, float] = Field(default=(0.5, 2.0), description="[κ_min, κ_max]")

    @model_validator(mode="after")
    def _gains(self) -> PlannerConfig:
        if self.timing == "thesis" and self.v0 is None:
            raise ValueError('v0: required with timing = "thesis"')
        if self.timing == "thesis" and self.update == "fixed-gain" and self.mu is None:
            raise ValueError('mu: required with update = "fixed-gain" (the step gain of v <- v - mu e)')
        if self.update == "newton" and self.mu is not None and self.newton_step is None:
            raise ValueError(
                'mu: is the gain of update = "fixed-gain"; update = "newton" takes planner.newton_step '
                "(default 1: a full Newton step); remove mu or give newton_step"
            )
        return self

    @property
    def gain(self) -> float:
        """The step gain of the selected update rule (``mu`` or ``newton_step``)."""
        if self.update == "fixed-gain":
            return self.mu if self.mu is not None else 1.0
        return self.newton_step if self.newton_step is not None else 1.0

    @model_validator(mode="after")
    def _energy_options(self) -> PlannerConfig:
        e = self.energy
        if self.energy_model != "dynamic" and (e.regeneration or e.copper is not None):
            raise ValueError('energy: regeneration and copper losses are options of energy_model = "dynamic"')
        return self

    @model_validator(mode="after")
    def _correction_limits(self) -> PlannerConfig:
        lo, hi = self.correction_limits
        if not 0.0 < lo <= 1.0 <= hi:
            raise ValueError(f"correction_limits: need 0 < min <= 1 <= max, got {list(self.correction_limits)}")
        return self

    def correction(self, initial_budget: float) -> ModelCorrection | None:
        """The online model correction of a run with this initial budget (planner units), or None."""
        if self.model_correction == "none":
            return None
        return ModelCorrection(initial_budget, self.correction_prior, self.correction_limits)

    def to_params(self) -> PlannerParams:
        return PlannerParams(
            mu=self.gain,
            update=self.update,
            energy_sum=self.energy_sum,
            derivative=self.derivative,
            armijo=self.armijo,
            predict_every=self.predict_every,
            v_min=self.v_min,
            v_max=self.v_max,
            stride_nodes=self.stride_nodes,
            freeze_ticks=self.freeze_ticks,
        )


def build_planner(
    cfg: PlannerConfig,
    path: GeometricPath,
    lifted: LiftedSystem,
    *,
    v0: float | None = None,
    dynamic: DynamicTables | None = None,
    grid_n: int | None = None,
    limits: JointLimits | None = None,
    budget: float = math.nan,
    torque_tables: DynamicTables | None = None,
    max_duration_s: float = math.inf,
) -> Planner | OptimalPlanner:
    """The planner ``cfg.timing`` selects: the thesis's :class:`Planner`, or the
    :class:`OptimalPlanner` with the joint ``limits`` and the cold plan for ``budget`` (planner
    units; raises :class:`controller.planner.optimal.ShortBudgetError` under policy refuse)."""
    if cfg.timing == "thesis":
        start = cfg.v0 if v0 is None else v0
        if start is None:  # the config's validator requires v0 with the thesis timing
            raise ValueError('planner.v0: required with timing = "thesis"')
        return Planner(path, lifted, cfg.to_params(), v0=start, dynamic=dynamic, grid_n=grid_n)
    return OptimalPlanner(
        path,
        lifted,
        cfg.to_params(),
        cfg.optimal.to_timing(cfg.short_budget, limits, max_duration_s),
        budget=budget,
        dynamic=dynamic if cfg.energy_model == "dynamic" else None,
        grid_n=grid_n,
        torque_tables=torque_tables if torque_tables is not None else dynamic,
        energy_model=cfg.energy_model,
    )
