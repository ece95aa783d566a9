"""Which missions the Section V reproduction flies: the paper's solver settings, the
two battery setups, the sizes of the full and quick sets (docs/experiments.md)."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from planner.scenarios import Scenario

MANOEUVRE_SCENARIOS = ("manoeuvre-corners", "manoeuvre-stop-go", "manoeuvre-reverse")
MANOEUVRE_FULL_S = 40.0  # the built-ins' length: shorter runs do not fly every manoeuvre
SCENARIOS_NEEDED = ("paper-linear", "paper-sinusoid", "paper-random", "paper-linear-90s"
                    ) + MANOEUVRE_SCENARIOS
EXPERIMENTS = ("convergence", "horizon", "weights", "offline", "estimation", "airframe",
               "pareto", "targets", "battery", "manoeuvres")
PAPER_MU = (0.4, 0.6)
# The paper reports that 15 SCA iterations per slot suffice (Fig. 5), so the experiments
# cap there with no deadline (`shadowwing plan` runs one per slot in a 0.15 s budget).
PAPER_SCA = {"sca_max_iter": 15, "sca_tol": 1e-4, "time_budget_s": None, "grid": "uniform"}
# The offline program (L = N) from a cold start: its own cap and the same tolerance.
OFFLINE_MAX_ITER = 300
OFFLINE_TOL = PAPER_SCA["sca_tol"]
NONBINDING_BATTERY_FACTOR = 10.0
SETUPS = ("as configured", "reserve non-binding")


def paper_solve(scenario: Scenario) -> Scenario:
    """The scenario with the paper's per-slot SCA (converged, no deadline)."""
    return dataclasses.replace(scenario, planner=dataclasses.replace(scenario.planner,
                                                                     **PAPER_SCA))


def nonbinding(scenario: Scenario) -> Scenario:
    """The same mission with a battery NONBINDING_BATTERY_FACTOR times larger (same eta0),
    so that the reserve constraint does not bind; nothing else changes."""
    f = NONBINDING_BATTERY_FACTOR
    battery = dataclasses.replace(scenario.vehicle.battery,
                                  capacity_j=scenario.vehicle.battery.capacity_j * f)
    start = scenario.start
    if start.battery_j is not None:
        start = dataclasses.replace(start, battery_j=start.battery_j * f)
    return dataclasses.replace(scenario, vehicle=dataclasses.replace(scenario.vehicle,
                                                                     battery=battery),
                               start=start)


def with_cap(scenario: Scenario, cap: int) -> Scenario:
    return dataclasses.replace(scenario, planner=dataclasses.replace(scenario.planner,
                                                                     sca_max_iter=int(cap)))


@dataclass(frozen=True)
class MissionSpec:
    """One mission to fly: a scenario and the run_mission options. ``label`` is the
    mission's role in its experiment (not part of the identity: equal keys fly once)."""

    key: str
    scenario: Scenario
    scheme: str = "proposed"
    mu: tuple[float, float] | None = None
    horizon: int | None = None
    airframe: str = "fixed-wing"
    seed: int | None = None
    max_iter: int | None = None
    tol: float | None = None
    label: str = ""


@dataclass(frozen=True)
class Sizes:
    """Sizes of the experiment set."""

    duration_s: float
    horizons: tuple[int, int, int]  # the paper's L = 50, 100, 150
    pareto_duration_s: float
    pareto_mu1: tuple[float, ...]
    battery_duration_s: float
    convergence_slots: tuple[int, ...]
    pareto_nonbinding_mu1: tuple[float, ...] = (0.0, 0.4, 1.0)
    seeds: int = 5  # seeds of the online run compared with the offline plan
    iteration_caps: tuple[int, ...] = (1, 5, 30)  # Fig. 5, beside PAPER_SCA's 15
    offline_caps: tuple[int, ...] = (1, 5, 10, 20)  # Fig. 15
    # the manoeuvre built-ins' horizon: None = as configured (their own L); a test's tiny
    # sizes shorten it (at the configured L a 1 s run is 14-28 s of cold start)
    manoeuvre_horizon: int | None = None


FULL = Sizes(30.0, (50, 100, 150), 60.0, (0.0, 0.2, 0.4, 0.6, 0.8, 1.0), 90.0, (0, 1, 5, 20))
QUICK = Sizes(6.0, (15, 30, 45), 8.0, (0.2, 0.5, 0.8), 12.0, (0, 1, 5, 20),
              pareto_nonbinding_mu1=(0.2, 0.8), seeds=3, iteration_caps=(1, 5, 30),
              offline_caps=(1, 5, 20))


def _with(scenario: Scenario, duration_s: float | None = None, **forecast: Any) -> Scenario:
    out = scenario
    if duration_s is not None:
        out = dataclasses.replace(out, duration_s=float(duration_s))
    if forecast:
        out = dataclasses.replace(out, forecast=dataclasses.replace(out.forecast, **forecast))
    return out


def _mu_tag(mu: tuple[float, float] | None) -> str:
    return "scenario-mu" if mu is None else f"mu={mu[0]:g},{mu[1]:g}"


def mission_specs(base: Mapping[str, Scenario], plan: Sizes,
                  only: Sequence[str] | None = None) -> dict[str, list[MissionSpec]]:
    """The missions of each experiment; equal keys are flown once."""
    only = tuple(only or EXPERIMENTS)
    lin = _with(base["paper-linear"], plan.duration_s)
    lin_nb = nonbinding(lin)
    l50, l100, l150 = plan.horizons

    def spec(scn: Scenario, tag: str, scheme: str = "proposed", mu=None, horizon=None,
             airframe: str = "fixed-wing", seed: int | None = None, label: str = "",
             cap: int | None = None) -> MissionSpec:
        if mu is None:  # the same mission whether its weights are implicit or explicit
            mu = (0.0, 0.0) if scheme == "no-disguise" else (
                scn.planner.mu_horizontal, scn.planner.mu_vertical)
        max_iter = tol = None
        if scheme == "offline":
            max_iter, tol = (cap or OFFLINE_MAX_ITER), OFFLINE_TOL
        elif cap is not None:
            scn = with_cap(scn, cap)
        if scn.vehicle.battery.capacity_j != base["paper-linear"].vehicle.battery.capacity_j:
            tag += f"/E0={scn.vehicle.battery.capacity_j:g}"
        if cap is not None:
            tag += f"/cap={cap}"
        if seed is not None:
            tag += f"/seed={seed}"
        key = (f"{scn.name}/{tag}/T={scn.duration_s:g}/{scheme}/{_mu_tag(mu)}/"
               f"L={horizon if scheme != 'offline' else 'N'}/{airframe}")
        return MissionSpec(key, scn, scheme, mu, horizon, airframe, seed, max_iter, tol,
                           label)

    growing = _with(lin, kind="growing-noise")
    weight_pairs = (("(0.4, 0.6)", PAPER_MU), ("(1, 0)", (1.0, 0.0)), ("(0, 1)", (0.0, 1.0)))
    offline_pairs = weight_pairs + (("(0, 0)", (0.0, 0.0)),)
    seed0 = lin.seed
    sets: dict[str, list[MissionSpec]] = {
        "convergence": [spec(lin, "base", horizon=l50, label="run")]
        + [spec(lin, "base", horizon=l50, cap=c, label=f"cap {c}")
           for c in plan.iteration_caps],
        "horizon": [spec(s, "base", horizon=h, label=f"{setup}|L = {h}")
                    for setup, s in zip(SETUPS, (lin, lin_nb), strict=True)
                    for h in plan.horizons],
        "weights": [spec(s, "base", mu=m, horizon=l100, label=f"{setup}|{name}")
                    for setup, s in zip(SETUPS, (lin, lin_nb), strict=True)
                    for name, m in weight_pairs]
        + [spec(s, "base", "no-disguise", horizon=l100, label=f"{setup}|No Disguise")
           for setup, s in zip(SETUPS, (lin, lin_nb), strict=True)],
        "offline": [spec(s, "base", "offline", mu=m, label=f"{setup}|offline {name}")
                    for setup, s in zip(SETUPS, (lin, lin_nb), strict=True)
                    for name, m in offline_pairs]
        + [spec(lin, "base", mu=PAPER_MU, horizon=l100, label="as configured|online"),
           spec(lin, "base", "no-disguise", horizon=l100, label="as configured|online ND")]
        + [spec(lin_nb, "base", mu=PAPER_MU, horizon=l100,
                seed=None if i == 0 else seed0 + i, label=f"reserve non-binding|online #{i}")
           for i in range(max(1, plan.seeds))]
        + [spec(lin_nb, "base", "no-disguise", horizon=l100,
                label="reserve non-binding|online ND")]
        + [spec(lin_nb, "base", "offline", mu=PAPER_MU, cap=c, label=f"offline cap {c}")
           for c in plan.offline_caps]
        + [spec(lin, "base", "offline", mu=PAPER_MU, airframe="rotary-wing",
                label="rotary offline"),
           spec(lin, "base", mu=PAPER_MU, horizon=l100, airframe="rotary-wing",
                label="rotary online")],
        "estimation": [spec(lin, "base", mu=PAPER_MU, horizon=h, label=f"truth-noise, L = {h}")
                       for h in (l100, l150)]
        + [spec(growing, "growing", mu=PAPER_MU, horizon=h, label=f"growing-noise, L = {h}")
           for h in (l100, l150)],
        "airframe": [spec(lin, "base", mu=PAPER_MU, horizon=l100, airframe=a, label=a)
                     for a in ("fixed-wing", "rotary-wing")],
        "pareto": [spec(_with(base["paper-linear"], plan.pareto_duration_s), "pareto",
                        mu=(m1, round(1.0 - m1, 10)), horizon=l100, airframe=a,
                        label=f"as configured|{a}|{m1:g}")
                   for a in ("fixed-wing", "rotary-wing") for m1 in plan.pareto_mu1]
        + [spec(nonbinding(_with(base["paper-linear"], plan.pareto_duration_s)), "pareto",
                mu=(m1, round(1.0 - m1, 10)), horizon=l100, airframe="fixed-wing",
                label=f"reserve non-binding|fixed-wing|{m1:g}")
           for m1 in plan.pareto_nonbinding_mu1],
        "targets": [spec(_with(base[name], plan.duration_s), "base", mu=PAPER_MU,
                         horizon=l100, airframe=a, label=f"{name} {a}")
                    for name in ("paper-sinusoid", "paper-random")
                    for a in ("fixed-wing", "rotary-wing")],
        # not the paper's: manoeuvring targets (docs/manoeuvres.md), each as configured
        "manoeuvres": [spec(_with(base[name], min(base[name].duration_s,
                                                  plan.battery_duration_s)), "base",
                            horizon=plan.manoeuvre_horizon, label=name)
                       for name in MANOEUVRE_SCENARIOS],
        "battery": [spec(lin, "base", mu=PAPER_MU, horizon=l100, label="30s"),
                    spec(_with(base["paper-linear-90s"], plan.battery_duration_s), "base",
                         mu=PAPER_MU, horizon=l100, label="90s")],
    }
    return {name: specs for name, specs in sets.items() if name in only}
