"""The planners the FMU tools export by name (the thesis's objects of ``sim.thesis``) or from a
scenario file, and their "model" budget meters."""

from __future__ import annotations

from dataclasses import dataclass

from controller.planner import LiftedSystem, Planner, PlannerParams, Timing, thesis_system

from .errors import FmuBuildError


@dataclass(frozen=True)
class MeterSpec:
    """The "model" budget meter of a scenario: budget -= energy_tick, one drop of the remainder."""

    budget0: float
    drop_at_s: float | None = None
    drop_fraction: float = 0.0


SCENARIOS: dict[str, tuple[str, MeterSpec]] = {
    "rr-planar": (
        "thesis §4.3.1 RR planar circle, fixed-gain mu = 1e-5, per-sample energy, dt = 10 ms",
        MeterSpec(2e5, drop_at_s=0.3, drop_fraction=0.2),
    ),
    "one-joint": ("thesis §3.3 one joint, line path s*q_f, newton (fixed horizon), dt = 1 ms", MeterSpec(1.3e5)),
}


def planner_for(
    name: str,
    v0: float | None = None,
    update: str | None = None,
    mu: float | None = None,
    energy_sum: str | None = None,
    armijo: bool | None = None,
) -> Planner:
    """The planner of a named scenario (thesis objects of ``sim.thesis``), with optional overrides."""
    from sim import thesis

    if name == "rr-planar":
        # exactly sim.thesis.rr_planar_planner's construction (§4.3.1 printed parameters)
        a_z, b_z = thesis_system(3e-4)
        lifted = LiftedSystem(a_z, b_z, 0.01, 60_000)
        upd = update or "fixed-gain"
        params = PlannerParams(
            mu=mu if mu is not None else (1e-5 if upd == "fixed-gain" else 1.0),
            update=upd,  # type: ignore[arg-type]
            energy_sum=energy_sum or "per-sample",  # type: ignore[arg-type]
            armijo=bool(armijo) if armijo is not None else False,
        )
        return Planner(thesis.rr_planar_path(), lifted, params, v0=200.0 if v0 is None else v0)
    if name == "one-joint":
        if update not in (None, "newton") or energy_sum not in (None, "per-sample"):
            raise FmuBuildError("one-joint is the thesis's newton / per-sample setting")
        p = thesis.one_joint_planner(mu=1.0 if mu is None else mu, armijo=bool(armijo))
        if v0 is not None:
            p.reset(v0)
        return p
    raise FmuBuildError(f"unknown scenario {name!r}; known: {', '.join(sorted(SCENARIOS))}")


def meter_for(name: str) -> MeterSpec:
    if name not in SCENARIOS:
        raise FmuBuildError(f"unknown scenario {name!r}; known: {', '.join(sorted(SCENARIOS))}")
    return SCENARIOS[name][1]


def from_scenario_file(
    scenario: str, variant: str | None = None, overrides: tuple[str, ...] = ()
) -> tuple[Timing, MeterSpec, str]:
    """Planner, model budget meter and description of a TOML scenario (``sim/scenarios``: a
    built-in name or a ``.toml`` file), as ``ebplan sim`` configures it."""
    from controller.config import ConfigError
    from sim.scenarios.config import load_scenario

    try:
        cfg = load_scenario(scenario, overrides, variant=variant)
    except (ConfigError, OSError) as exc:
        raise FmuBuildError(str(exc)) from exc
    from sim.scenarios.runner import scenario_planner

    # either timing as ebplan sim builds it (the optimal timing's cold plan at the initial budget)
    planner = scenario_planner(cfg, cfg.budget.initial)
    dist = list(cfg.budget.disturbances)
    if len(dist) > 1:
        raise FmuBuildError(f"{scenario}: the co-simulation meter supports one budget drop, got {len(dist)}")
    drop = dist[0] if dist else None
    if drop is not None and drop.at_s is None:
        raise FmuBuildError(f"{scenario}: the co-simulation meter supports a budget drop at s, not at t")
    at_s = None if drop is None or drop.at_s is None else float(drop.at_s)  # at_t was refused above
    meter = MeterSpec(
        float(cfg.budget.initial), drop_at_s=at_s, drop_fraction=0.0 if drop is None else float(drop.drop_fraction)
    )
    return planner, meter, str(cfg.description)


def run_time_limit_s(scenario: str, variant: str | None = None, overrides: tuple[str, ...] = ()) -> float:
    """The scenario's ``run.max_time_s`` (simulated time): for a built-in FMU scenario its TOML
    twin's (``sim/scenarios/rr-planar.toml``, ``one-joint.toml``)."""
    from controller.config import ConfigError
    from sim.scenarios.config import load_scenario

    try:
        return float(load_scenario(scenario, overrides, variant=variant).run.max_time_s)
    except (ConfigError, OSError) as exc:
        raise FmuBuildError(str(exc)) from exc
