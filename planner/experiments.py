"""Section V of the paper, reproduced: which missions to fly, how to score them, and a
report comparing each of the paper's claims with what we measure. Pure computation:
``run_all`` returns data, figures and Markdown; ``service/outputs.py`` writes them.

Every number is measured on the TRUE target with the EXACT power model
(planner.summary), whatever the planner assumed. Missions are independent, so they run
in a process pool (at most 2 workers: the companion computer has 2 cores).

Two battery setups. "as configured" is the paper's battery (E0 = 4000 J, reserve
2000 J): with honest physics the reserve cannot be kept (model-notes item 6), so the
elastic reserve penalty (``slack_penalty_energy_per_j`` J per J of shortfall) is
active in most plans and a comparison of schemes then mostly measures who pays less
penalty. "reserve non-binding" flies the same missions with a battery
``NONBINDING_BATTERY_FACTOR`` times larger (same eta0): the power model, the band and
the weights are unchanged, the reserve never binds (checked per plan and reported), and
the comparison measures the paper's energy-disguise trade-off.

Every verdict is computed from the run it describes by a rule stated in the report
(the functions ``*_verdict`` below; tests drive each rule both ways).

``quick=True`` shortens everything (T = 6 s, horizons scaled by 0.3, fewer points and
seeds) so that the whole set runs in a few minutes; its numbers show the machinery
works, not the paper's long-horizon behaviour.
"""

# Everything is imported at the top, none inside the analyses: a run that lasts an hour
# must not import a module (possibly being edited) after its missions have flown.
from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from planner import plots
from planner.mission import cheapest_tailing_power_w, closed_loop, run_mission
from planner.mpc import MpcPlanner
from planner.power import level_flight_power_w, rotary_level_power_w
from planner.scenarios import Scenario
from planner.summary import summarize
from planner.types import MissionLog, PlanResult, PlanStatus

MANOEUVRE_SCENARIOS = ("manoeuvre-corners", "manoeuvre-stop-go", "manoeuvre-reverse")
MANOEUVRE_FULL_S = 40.0  # the built-ins' length: shorter runs do not fly every manoeuvre
SCENARIOS_NEEDED = ("paper-linear", "paper-sinusoid", "paper-random", "paper-linear-90s"
                    ) + MANOEUVRE_SCENARIOS
EXPERIMENTS = ("convergence", "horizon", "weights", "offline", "estimation", "airframe",
               "pareto", "targets", "battery", "manoeuvres")
MAX_WORKERS = 2
PAPER_MU = (0.4, 0.6)
# The paper runs Algorithm 1 "until convergence" at every slot and reports that 15
# iterations per slot suffice (Fig. 5). The experiments cap at 15 with the tolerance
# below and no deadline; `shadowwing plan` defaults to 1 iteration per slot in a
# 0.15 s budget (PlannerSettings).
PAPER_SCA = {"sca_max_iter": 15, "sca_tol": 1e-4, "time_budget_s": None, "grid": "uniform"}
# The offline program (L = N) from a cold start: its own cap and the same tolerance.
OFFLINE_MAX_ITER = 300
OFFLINE_TOL = PAPER_SCA["sca_tol"]
# Replaying a slot's SCA iteration by iteration (Fig. 4): up to this many iterations.
REPLAY_MAX_ITER = 60
NONBINDING_BATTERY_FACTOR = 10.0
SETUPS = ("as configured", "reserve non-binding")
SLACK_EPS_J = 1e-3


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


@dataclass
class Flown:
    spec: MissionSpec
    log: MissionLog
    wall_s: float
    summary: dict[str, Any]  # scored with the mission's own weights
    paper_summary: dict[str, Any]  # scored with mu = (0.4, 0.6), comparable across runs


@dataclass
class Claim:
    figure: str
    claim: str  # the paper's claim, in our words
    measured: str
    verdict: str  # "agree" | "disagree" | "partly" | "not tested"
    why: str
    setup: str = "as configured"  # which battery setup, seeds, rule


@dataclass
class ExperimentReport:
    results: dict[str, Any]
    figures: dict[str, Any]
    markdown: str
    claims: list[Claim] = field(default_factory=list)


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


# --- verdict rules (pure; each is tested with inputs that agree and disagree) -------------

def _verdict(ok: bool, partly: bool = False) -> str:
    return "agree" if ok else ("partly" if partly else "disagree")


def iterations_to_within(history: Sequence[float], final: float | None = None,
                         rel: float = 0.01) -> int | None:
    """First iteration (1-based) whose objective is within ``rel`` of ``final`` (default:
    the history's last value), scaled by max(|final|, 1 J)."""
    if not len(history):
        return None
    final = history[-1] if final is None else final
    scale = max(abs(final), 1.0)
    for i, h in enumerate(history, 1):
        if abs(h - final) <= rel * scale:
            return i
    return None


def convergence_verdict(iterations: Sequence[int], converged: Sequence[bool], cap: int,
                        within: int = 10) -> tuple[str, dict[str, float]]:
    """"Converges within ``within`` iterations": a slot that stops at the cap without
    meeting the tolerance counts as not converged. disagree when half or more of the
    slots hit the cap; agree when the median converged slot needs <= ``within``
    iterations and at most 10 % of the slots hit the cap; partly otherwise."""
    its = np.asarray(iterations, dtype=float)
    ok = np.asarray(converged, dtype=bool)
    if its.size == 0:
        return "not tested", {}
    hit_cap = ~ok
    eff = np.where(ok, its, np.inf)
    med = float(np.median(eff))
    stats = {"cap_fraction": float(np.mean(hit_cap)), "median_converged_iter": med,
             "within_fraction": float(np.mean(ok & (its <= within)))}
    if not math.isfinite(med):
        return "disagree", stats
    if med <= within and stats["cap_fraction"] <= 0.1:
        return "agree", stats
    return "partly", stats


def settle_slot(objectives: Sequence[float], rel: float = 0.05) -> int | None:
    """The first slot from which every slot's converged objective stays within ``rel``
    (of max(|J|, 1 J)) of the previous slot's; None if it never settles."""
    j = np.asarray(objectives, dtype=float)
    if j.size < 2:
        return None
    jumps = np.abs(np.diff(j)) > rel * np.maximum(np.abs(j[1:]), 1.0)
    if not jumps.any():
        return 0
    last = int(np.nonzero(jumps)[0][-1]) + 1  # slot index of the last jump
    return last if last < j.size - 1 else None


def closeness_verdict(value: float, reference: float, agree_rel: float = 0.05,
                      partly_rel: float = 0.15) -> str:
    """agree if |value - reference| <= agree_rel |reference|, partly within partly_rel."""
    gap = abs(value - reference) / max(abs(reference), 1.0)
    return _verdict(gap <= agree_rel, partly=gap <= partly_rel)


def beyond_spread(values: Sequence[float], reference: float) -> int:
    """+1 if mean - std > reference, -1 if mean + std < reference, 0 inside the spread
    (the sample standard deviation; 0 for a single value)."""
    v = np.asarray(values, dtype=float)
    mean = float(np.mean(v))
    std = float(np.std(v, ddof=1)) if v.size > 1 else 0.0
    if mean - std > reference:
        return 1
    if mean + std < reference:
        return -1
    return 0


def online_offline_verdict(online_obj: Sequence[float], offline_obj: float,
                           online_energy: Sequence[float], offline_energy: float,
                           online_disguise: Sequence[float], offline_disguise: float,
                           near_rel: float = 0.15) -> str:
    """The paper: offline (perfect knowledge) is better, online nearly as good, with
    slightly more energy and slightly less disguise. disagree when the offline objective
    is not below the online one beyond the spread of the online seeds; agree when it is,
    the gap is within ``near_rel`` of |offline|, and both the energy and the disguise
    differ in the stated direction beyond the spread; partly otherwise."""
    better = beyond_spread(online_obj, offline_obj) > 0
    if not better:
        return "disagree"
    near = (float(np.mean(online_obj)) - offline_obj) <= near_rel * max(abs(offline_obj), 1.0)
    more_e = beyond_spread(online_energy, offline_energy) > 0
    less_d = beyond_spread(online_disguise, offline_disguise) < 0
    return _verdict(near and more_e and less_d, partly=True)


def trend_verdict(amplitude: Sequence[float], frequency: Sequence[float],
                  baseline_amplitude: float, baseline_frequency: float) -> str:
    """Fig. 11: altitude varies more and more often as mu2 rises (``amplitude`` and
    ``frequency`` ordered by rising mu2), and more than the no-disguise baseline at the
    top. agree when amplitude and frequency both rise and the top exceeds the baseline
    in both; disagree when neither rises or the baseline exceeds the top in both;
    partly otherwise."""
    a, f = np.asarray(amplitude, float), np.asarray(frequency, float)
    a_up, f_up = bool(np.all(np.diff(a) > 0)), bool(np.all(np.diff(f) > 0))
    over_a, over_f = a[-1] > baseline_amplitude, f[-1] > baseline_frequency
    if (not a_up and not f_up) or (baseline_amplitude > a[-1] and baseline_frequency > f[-1]):
        return "disagree"
    return _verdict(a_up and f_up and over_a and over_f, partly=True)


def plateau_verdict(disguise: Sequence[float], energy: Sequence[float], threshold: float,
                    rel: float = 0.02) -> tuple[str, dict[str, Any]]:
    """"Energy stops growing once the disguise passes ``threshold``": among the points
    at or past it (at least 2 needed, else not tested), the energy spread is within
    ``rel`` of their mean energy."""
    d, e = np.asarray(disguise, float), np.asarray(energy, float)
    past = d >= threshold
    order = np.argsort(d)
    info = {"points_past": int(past.sum()),
            "monotone": bool(np.all(np.diff(e[order]) >= 0))}
    if past.sum() < 2:
        return "not tested", info
    spread = float(np.ptp(e[past]))
    info["energy_spread_past_J"] = spread
    return _verdict(spread <= rel * float(np.mean(e[past]))), info


# --- flying -----------------------------------------------------------------------------

def _fly(spec: MissionSpec) -> tuple[str, MissionLog, float]:
    started = time.perf_counter()
    log = run_mission(spec.scenario, scheme=spec.scheme, mu=spec.mu, horizon=spec.horizon,
                      airframe=spec.airframe, seed=spec.seed, max_iter=spec.max_iter,
                      tol=spec.tol)
    return spec.key, log, time.perf_counter() - started


def fly_all(specs: Iterable[MissionSpec], workers: int = MAX_WORKERS,
            progress: Callable[[str], None] | None = None,
            runner: Callable[[MissionSpec], tuple[str, MissionLog, float]] | None = None
            ) -> dict[str, tuple[MissionLog, float]]:
    """Fly every distinct mission (by key), in a pool of at most 2 processes."""
    unique: dict[str, MissionSpec] = {}
    for spec in specs:
        unique.setdefault(spec.key, spec)
    runner = runner or _fly
    todo = sorted(unique.values(), key=lambda s: -s.scenario.slots * (
        s.horizon or s.scenario.slots) * s.scenario.planner.sca_max_iter)
    out: dict[str, tuple[MissionLog, float]] = {}
    workers = max(1, min(int(workers), MAX_WORKERS))

    def done(key: str, log: MissionLog, wall: float) -> None:
        out[key] = (log, wall)
        if progress:
            progress(f"[{len(out)}/{len(todo)}] {key}: {log.slots} slots in {wall:.0f} s")

    if workers == 1 or len(todo) == 1:
        for spec in todo:
            done(*runner(spec))
        return out
    with ProcessPoolExecutor(max_workers=workers) as pool:
        for key, log, wall in pool.map(runner, todo):
            done(key, log, wall)
    return out


# --- which missions ---------------------------------------------------------------------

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


# --- measuring --------------------------------------------------------------------------

def shape_metrics(log: MissionLog) -> dict[str, float]:
    """How the monitor flew relative to the target: turns, height changes, where it sits."""
    vel = log.velocity_m_s
    heading = np.unwrap(np.arctan2(vel[:, 0], vel[:, 1]))
    rel = log.position_m - log.target_m
    tgt_v = np.gradient(log.target_m, log.slot_s, axis=0)
    tgt_speed = np.maximum(np.linalg.norm(tgt_v[:, :2], axis=1), 1e-9)
    along = np.sum(rel[:, :2] * tgt_v[:, :2], axis=1) / tgt_speed
    across = (tgt_v[:, 0] * rel[:, 1] - tgt_v[:, 1] * rel[:, 0]) / tgt_speed  # left > 0
    horiz = np.linalg.norm(rel[:, :2], axis=1)
    duration = max(log.slots * log.slot_s, 1e-9)
    reversals = altitude_reversals(log.position_m[:, 2])
    half = max(len(along) // 2, 1)
    return {
        "heading_change_deg": float(np.degrees(np.sum(np.abs(np.diff(heading))))),
        "altitude_std_m": float(np.std(log.position_m[:, 2])),
        "altitude_range_m": float(np.ptp(log.position_m[:, 2])),
        "vertical_moves": reversals,
        "altitude_reversals_per_10s": 10.0 * reversals / duration,
        "horizontal_dist_mean_m": float(np.mean(horiz[1:])),
        "behind_fraction": float(np.mean(along[1:] < 0.0)),
        "behind_fraction_first_half": float(np.mean(along[1:half + 1] < 0.0)),
        "behind_fraction_second_half": float(np.mean(along[half:] < 0.0)),
        "left_fraction": float(np.mean(across[1:] > 0.0)),
    }


def altitude_reversals(z: Sequence[float], deadband_m: float = 0.05) -> int:
    """How often the climb/descent direction reverses, ignoring moves below
    ``deadband_m`` per slot (so numerical jitter of a level flight is not counted)."""
    dz = np.diff(np.asarray(z, dtype=float))
    signs = np.sign(dz[np.abs(dz) > deadband_m])
    return int(np.sum(signs[1:] != signs[:-1])) if signs.size > 1 else 0


def path_distance_m(a: MissionLog, b: MissionLog) -> float:
    """Mean 3-D distance between two missions' positions slot by slot."""
    n = min(len(a.position_m), len(b.position_m))
    return float(np.mean(np.linalg.norm(a.position_m[:n] - b.position_m[:n], axis=1)))


def plan_terms(results: Sequence[PlanResult], penalty_per_j: float) -> dict[str, float]:
    """How much of the planned objective is the reserve penalty: the fraction of plans
    whose reserve slack is used, and sum(penalty) / sum(|objective|) over the plans."""
    if not results:
        return {"reserve_binding_fraction": 0.0, "penalty_share": 0.0}
    slack = np.array([r.slack_energy_j for r in results], dtype=float)
    obj = np.array([abs(r.objective_j) for r in results], dtype=float)
    pen = penalty_per_j * np.nan_to_num(slack)
    total = float(np.nansum(obj))
    return {"reserve_binding_fraction": float(np.mean(slack > SLACK_EPS_J)),
            "penalty_share": float(np.sum(pen) / total) if total > 0 else 0.0}


def _score(spec: MissionSpec, log: MissionLog, wall_s: float) -> Flown:
    own = spec.mu if spec.mu is not None else (
        (0.0, 0.0) if spec.scheme == "no-disguise" else None)
    summary = summarize(log, spec.scenario, spec.airframe, mu=own)
    paper = summarize(log, spec.scenario, spec.airframe, mu=PAPER_MU)
    summary["shape"] = shape_metrics(log)
    summary["plan_terms"] = plan_terms(log.results,
                                       spec.scenario.planner.slack_penalty_energy_per_j)
    return Flown(spec, log, wall_s, summary, paper)


def _row(f: Flown) -> dict[str, Any]:
    s, p = f.summary, f.paper_summary
    return {
        "key": f.spec.key, "scheme": f.spec.scheme, "airframe": f.spec.airframe,
        "mu": s["mu"], "horizon": s["horizon"], "slots": s["slots"], "seed": s["seed"],
        "battery_capacity_J": f.spec.scenario.vehicle.battery.capacity_j,
        "energy_J": s["energy_used_J"],
        "mechanical_energy_change_J": s["mechanical_energy_change_J"],
        "energy_adjusted_J": s["energy_used_J"] - s["mechanical_energy_change_J"],
        "disguise_own_mu_m2": s["disguise_m2"],
        "objective_own_mu_J": s["objective_J"], "disguise_paper_mu_m2": p["disguise_m2"],
        "objective_paper_mu_J": p["objective_J"],
        "disguise_horizontal_m2": s["disguise_horizontal_m2"],
        "disguise_vertical_m2": s["disguise_vertical_m2"],
        "battery_min_J": s["battery_min_J"], "reserve_violation_J": s["reserve_violation_J"],
        "dist3d_min_m": s["dist3d_min_m"], "dist3d_max_m": s["dist3d_max_m"],
        "violations": s["violations"], "fallback_slots": s["fallback_slots"],
        "slack_slots": s["slack_used"]["slots"], "slack_max_dist_m": s["slack_used"][
            "max_dist_m"], "sca_iterations": s["sca_iterations"],
        "plan_status": s["plan_status"],
        "plan_latency_ms": s["plan_latency_ms"], "wall_s": f.wall_s,
        "empty_no_harvest_s": s["empty_no_harvest_s"],
        "time_below_reserve_s": s["time_below_reserve_s"], "shape": s["shape"],
        "plan_terms": s["plan_terms"],
        "model_check_agree": s["model_check"]["agree"],
    }


def _pick(flown: Mapping[str, Flown], specs: Sequence[MissionSpec]) -> dict[str, Flown]:
    return {s.label: flown[s.key] for s in specs}


def _fmt(x: float | None, digits: int = 0) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return f"{x:,.{digits}f}"


def _pct(x: float) -> str:
    return f"{100 * x:.0f} %"


def _binding_text(rows: Iterable[Mapping[str, Any]]) -> str:
    fr = [r["plan_terms"]["reserve_binding_fraction"] for r in rows]
    sh = [r["plan_terms"]["penalty_share"] for r in rows]
    if not fr:
        return ""
    return (f"reserve slack used in {_pct(min(fr))}-{_pct(max(fr))} of plans, reserve "
            f"penalty {_pct(min(sh))}-{_pct(max(sh))} of the planned objective")


def _setup_rows(runs: Mapping[str, Flown], setup: str) -> dict[str, dict[str, Any]]:
    prefix = setup + "|"
    return {lab[len(prefix):]: _row(f) for lab, f in runs.items() if lab.startswith(prefix)}


def _mean_std(values: Sequence[float]) -> str:
    v = np.asarray(values, dtype=float)
    std = float(np.std(v, ddof=1)) if v.size > 1 else 0.0
    return f"{_fmt(float(np.mean(v)))} ± {_fmt(std)}"


# --- the experiments: each returns (results, figures, claims) ----------------------------

def replay_iterations(spec: MissionSpec, slots: Sequence[int],
                      max_iter: int = REPLAY_MAX_ITER) -> dict[int, dict[str, list[float]]]:
    """Fly the first max(slots) + 1 slots of ``spec`` again (same seed, same planner) and,
    at each slot in ``slots``, re-run its SCA one iteration at a time from the slot's own
    initial guess, until the tolerance or ``max_iter``: objective (19), planned
    propulsion energy and disguise f per iteration (Fig. 4)."""
    scn = spec.scenario
    st = scn.planner
    horizon = int(spec.horizon or st.horizon)
    wanted = sorted({int(k) for k in slots if 0 <= int(k) < scn.slots})
    if not wanted:
        return {}
    mk = dict(airframe=spec.airframe, rotary=scn.rotary, horizon=horizon, mu=spec.mu)
    flying = MpcPlanner(st, scn.vehicle, **mk)
    replaying = MpcPlanner(st, scn.vehicle, **mk)  # a separate solver: no shared state
    out: dict[int, dict[str, list[float]]] = {}
    for step in closed_loop(scn, flying, wanted[-1] + 1, seed=spec.seed,
                            airframe=spec.airframe):
        if step.k not in wanted:
            continue
        init = np.asarray(step.warm_start, dtype=float)
        curves: dict[str, list[float]] = {"objective (J)": [], "energy (J)": [],
                                          "disguise f (m^2)": []}
        for _ in range(max_iter):
            r = replaying.sca.solve(step.state, step.forecast, init, max_iter=1)
            if not r.ok:
                break
            curves["objective (J)"].append(float(r.objective_j))
            curves["energy (J)"].append(float(r.energy_j))
            curves["disguise f (m^2)"].append(float(r.disguise_m2))
            init = r.plan.accel_m_s2
            h = curves["objective (J)"]
            if len(h) >= 2 and abs(h[-2] - h[-1]) <= st.sca_tol * max(1.0, abs(h[-1])):
                break
        curves["flown run's objective (J)"] = list(step.result.objective_history)
        out[step.k] = curves
    return out


def _convergence(runs: dict[str, Flown], plan: Sizes):
    run = runs["run"]
    st = run.spec.scenario.planner
    cap, tol = st.sca_max_iter, st.sca_tol
    results = run.log.results
    iters = [r.iterations for r in results]
    converged = [r.status is PlanStatus.CONVERGED for r in results]
    warm_i, warm_c = iters[1:] or iters, converged[1:] or converged
    verdict, stats = convergence_verdict(warm_i, warm_c, cap)
    to_1pct = [iterations_to_within(r.objective_history) for r in results[1:]]
    to_1pct = [x for x in to_1pct if x is not None]
    replay = replay_iterations(run.spec, plan.convergence_slots)
    replay_1pct = {k: iterations_to_within(c["objective (J)"]) for k, c in replay.items()}
    replay_n = {k: len(c["objective (J)"]) for k, c in replay.items()}
    finals = [r.objective_j for r in results]
    settle = settle_slot(finals)
    histories = {f"slot {k}": list(results[k].objective_history) or [results[k].objective_j]
                 for k in plan.convergence_slots if k < len(results)}
    figs = {"fig04_convergence": plots.convergence(
                histories, f"SCA objective per iteration as flown (cap {cap}), "
                f"L = {run.summary['horizon']} (Fig. 4)"),
            "fig04_convergence_terms": plots.convergence_panels(
                {f"slot {k}": {n: v for n, v in c.items() if n != "flown run's objective (J)"}
                 for k, c in replay.items()},
                f"Objective, energy and disguise per SCA iteration, replayed to tol {tol:g} "
                f"or {REPLAY_MAX_ITER} iterations (Fig. 4)")}
    data = {"iterations_per_slot": iters, "converged_per_slot": converged,
            "histories": histories, "tolerance": tol, "cap": cap, "stats": stats,
            "warm_iterations_to_1pct_of_own_final": to_1pct, "replay": {
                str(k): c for k, c in replay.items()},
            "replay_iterations_to_1pct": {str(k): v for k, v in replay_1pct.items()},
            "slot_objectives_J": finals, "settle_slot": settle}
    # Fig. 5: the whole mission flown with other per-slot caps
    capped = {lab: f for lab, f in runs.items() if lab.startswith("cap ")}
    paths = {f"{cap} iterations/slot": run.log} | {
        f"{lab[4:]} iterations/slot": f.log for lab, f in capped.items()}
    figs["fig05_iterations_trajectories"] = plots.trajectory_3d(
        paths, f"Trajectory for different SCA iterations per slot, L = "
        f"{run.summary['horizon']} (Fig. 5)")
    obj_by_cap = {cap: run.paper_summary["objective_J"]} | {
        int(lab[4:]): f.paper_summary["objective_J"] for lab, f in capped.items()}
    data["fig5_objective_by_cap_J"] = {str(k): v for k, v in sorted(obj_by_cap.items())}
    claims = [Claim(
        "Fig. 4", "the per-slot SCA objective converges within about 10 iterations",
        f"tolerance: relative objective change <= {tol:g} between iterations, cap {cap}. "
        f"Cold start (slot 0): {iters[0] if iters else 'n/a'} iterations. Warm slots: "
        f"{_pct(stats.get('cap_fraction', 0.0))} stop at the cap unconverged, "
        f"{_pct(stats.get('within_fraction', 0.0))} converge within 10; within 1 % of their "
        f"own final objective after median "
        f"{_fmt(float(np.median(to_1pct)) if to_1pct else None)} iterations. Replayed to "
        "convergence: " + ", ".join(
            f"slot {k}: {replay_n[k]} iterations, within 1 % after {replay_1pct[k]}"
            for k in replay),
        verdict,
        "rule: disagree if half or more of the warm slots hit the cap without meeting the "
        "tolerance, agree if the median converged slot needs <= 10 iterations and <= 10 % "
        "hit the cap, else partly. Energy and disguise per iteration: fig04_convergence_terms",
        f"as configured, L = {run.summary['horizon']}, 1 seed")]
    if settle is None:
        s_verdict = "disagree"
    else:
        s_verdict = _verdict(settle <= 5, partly=settle <= 10)
    claims.append(Claim(
        "Fig. 4", "the objective becomes stable within 5 optimisation slots",
        f"the slot's planned objective stays within 5 % of the previous slot's from slot "
        f"{settle if settle is not None else 'never'} of {len(finals)}",
        s_verdict, "rule: first slot after which no slot-to-slot change exceeds 5 %; agree "
        "<= 5, partly <= 10", f"as configured, L = {run.summary['horizon']}, 1 seed"))
    top = max(obj_by_cap)
    if top > cap:
        claims.append(Claim(
            "Fig. 5", "15 SCA iterations per slot give the desirable trajectory",
            "mission objective (mu = (0.4, 0.6)) by cap: " + ", ".join(
                f"{k}: {_fmt(v)} J" for k, v in sorted(obj_by_cap.items()))
            + f"; path {cap} vs {top} iterations: mean "
            f"{_fmt(path_distance_m(run.log, capped[f'cap {top}'].log), 2)} m apart",
            closeness_verdict(obj_by_cap[cap], obj_by_cap[top]),
            f"rule: the {cap}-iteration mission's objective within 5 % (agree) / 15 % "
            f"(partly) of the {top}-iteration one's", "as configured, 1 seed"))
    return data, figs, claims


def _plan_revision(log: MissionLog) -> np.ndarray:
    """Per slot, the mean distance between plan k's and plan k+1's overlapping steps."""
    out = []
    for a, b in zip(log.results[:-1], log.results[1:], strict=True):
        pa, pb = a.plan.position_m[2:], b.plan.position_m[1:-1]
        n = min(len(pa), len(pb))
        out.append(float(np.mean(np.linalg.norm(pa[:n] - pb[:n], axis=1))) if n else 0.0)
    return np.asarray(out)


def _horizon(runs: dict[str, Flown], plan: Sizes):
    claims: list[Claim] = []
    figs: dict[str, Any] = {}
    data: dict[str, Any] = {}
    for setup in SETUPS:
        rows = _setup_rows(runs, setup)
        flown = {lab.split("|", 1)[1]: f for lab, f in runs.items() if lab.startswith(setup)}
        data[setup] = rows
        labels = list(rows)
        e = [rows[k]["energy_J"] for k in labels]
        ea = [rows[k]["energy_adjusted_J"] for k in labels]
        d = [rows[k]["disguise_paper_mu_m2"] for k in labels]
        o = [rows[k]["objective_paper_mu_J"] for k in labels]
        tag = "" if setup == SETUPS[0] else "_nonbinding"
        figs[f"fig06_horizon_trajectories{tag}"] = plots.trajectory_3d(
            {lab: f.log for lab, f in flown.items()},
            f"Monitor trajectory for different horizons, {setup} (Fig. 6)")
        figs[f"fig08_horizon_objectives{tag}"] = plots.grouped_bars(
            {lab: {"energy (J)": r["energy_J"], "objective (J)": r["objective_paper_mu_J"]}
             for lab, r in rows.items()}, f"Energy and objective vs horizon, {setup} (Fig. 8)",
            "J")
        energy_down = e[-1] < e[0] and ea[-1] < ea[0]
        disguise_up = d[-1] > d[0]
        trend = "falls" if o[-1] < o[0] else "rises"
        claims.append(Claim(
            "Figs. 6, 8", "a longer horizon (L = 150 vs 50) significantly lowers the energy "
            "and raises the disguise",
            "; ".join(f"{lab}: energy {_fmt(x)} J ({_fmt(y)} J net of the mechanical energy "
                      f"left), disguise {_fmt(z)} m^2, objective {_fmt(w)} J"
                      for lab, x, y, z, w in zip(labels, e, ea, d, o, strict=True)),
            _verdict(energy_down and disguise_up, partly=energy_down or disguise_up),
            f"rule: agree if both energies fall and the disguise rises from the shortest to "
            f"the longest horizon. The objective {trend} with L; {_binding_text(rows.values())}",
            f"{setup}, 1 seed"))
        if setup == SETUPS[0] and len(flown) == 3:
            short, long = flown[labels[0]], flown[labels[-1]]
            figs["fig07_planned_paths"] = plots.planned_paths(
                {labels[0]: short.log, labels[-1]: long.log},
                "Planned L-step paths at every 10th slot (Fig. 7)")
            rev = {lab: _plan_revision(flown[lab].log) for lab in (labels[0], labels[-1])}
            parts, refined = [], []
            for lab, r in rev.items():
                n = max(len(r) // 5, 1)
                early, late = float(np.mean(r[:n])), float(np.mean(r[-n:]))
                parts.append(f"{lab}: plan revision {_fmt(early, 2)} m in the first fifth of "
                             f"the slots, {_fmt(late, 2)} m in the last")
                refined.append(late < early)
            claims.append(Claim(
                "Fig. 7", "the planned trajectory is progressively refined over time",
                "; ".join(parts), _verdict(all(refined), partly=any(refined)),
                "plan revision: mean distance between consecutive plans over the steps "
                "both cover; rule: agree if it shrinks from the first to the last fifth",
                f"{setup}, 1 seed"))
            data["plan_revision_m"] = {k: v.tolist() for k, v in rev.items()}
    return data, figs, claims


def _weights(runs: dict[str, Flown], plan: Sizes):
    claims: list[Claim] = []
    figs: dict[str, Any] = {}
    data: dict[str, Any] = {}
    for setup in SETUPS:
        by = _setup_rows(runs, setup)
        flown = {lab.split("|", 1)[1]: f for lab, f in runs.items() if lab.startswith(setup)}
        data[setup] = by
        tag = "" if setup == SETUPS[0] else "_nonbinding"
        figs[f"fig11_weights_trajectories{tag}"] = plots.trajectory_3d(
            {lab: f.log for lab, f in flown.items()},
            f"Trajectories for different disguise weights, {setup} (Fig. 11)")
        figs[f"fig12_weights_objectives{tag}"] = plots.grouped_bars(
            {lab: {"energy (J)": r["energy_J"], "objective, own mu (J)":
                   r["objective_own_mu_J"]} for lab, r in by.items()},
            f"Energy and objective for different weights, {setup} (Fig. 12)", "J")
        nd = by["No Disguise"]
        nd_lowest = all(nd["energy_J"] <= r["energy_J"] + 1e-9 and nd["energy_adjusted_J"]
                        <= r["energy_adjusted_J"] + 1e-9 for r in by.values())
        claims.append(Claim(
            "Fig. 12", "the No-Disguise baseline uses the least energy",
            ", ".join(f"{k} {_fmt(r['energy_J'])} J (net {_fmt(r['energy_adjusted_J'])} J)"
                      for k, r in by.items()),
            _verdict(nd_lowest), "rule: ND lowest in energy and in energy net of the "
            f"mechanical energy left; {_binding_text(by.values())}", f"{setup}, 1 seed"))
        order = ("(1, 0)", "(0.4, 0.6)", "(0, 1)")  # mu2 rising
        amp = [by[k]["disguise_vertical_m2"] for k in order]
        freq = [by[k]["shape"]["altitude_reversals_per_10s"] for k in order]
        nd_amp, nd_freq = nd["disguise_vertical_m2"], nd["shape"]["altitude_reversals_per_10s"]
        same = path_distance_m(flown["(0, 1)"].log, flown["No Disguise"].log)
        scn = flown["(0, 1)"].spec.scenario
        af, st = scn.vehicle.airframe, scn.planner
        speed = scn.target.speed_m_s
        dz = af.sin_climb_max * speed * st.slot_s
        reward = dz**2 * st.slot_s  # mu2 = 1: f_t = dz^2 per slot, times delta in (11a)
        climb = af.mass_kg * af.gravity_m_s2 * dz
        claims.append(Claim(
            "Fig. 11", "raising mu2 from 0 to 1 makes the altitude vary more, and more often, "
            "than without disguise",
            "sum dz^2 for (1,0), (0.4,0.6), (0,1), ND: " + ", ".join(
                _fmt(v, 1) for v in [*amp, nd_amp]) + " m^2; altitude reversals per 10 s: "
            + ", ".join(_fmt(v, 1) for v in [*freq, nd_freq])
            + f"; the (0, 1) and ND paths are {_fmt(same, 2)} m apart on average",
            trend_verdict(amp, freq, nd_amp, nd_freq),
            "rule: agree if amplitude and frequency both rise with mu2 and (0, 1) exceeds ND "
            "in both; disagree if neither rises or ND exceeds (0, 1) in both. Why (0, 1) "
            f"flies like ND: with mu1 = 0 only dz^2 counts; one slot's steepest climb at "
            f"{speed:g} m/s ({_fmt(dz, 2)} m) earns {_fmt(reward, 2)} J of objective but "
            f"costs {_fmt(climb)} J of m g dz, so vertical weaving never pays",
            f"{setup}, 1 seed"))
        dev_v = path_distance_m(flown["(0, 1)"].log, flown["No Disguise"].log)
        dev_h = path_distance_m(flown["(1, 0)"].log, flown["No Disguise"].log)
        claims.append(Claim(
            "Fig. 11", "the disguise is more susceptible to the elevation than to the "
            "horizontal separation",
            f"mean distance from the ND path: (0, 1) {_fmt(dev_v, 2)} m, (1, 0) "
            f"{_fmt(dev_h, 2)} m",
            _verdict(dev_v > dev_h), "rule: agree if weighting only the elevation moves the "
            "path further from ND than weighting only the horizontal separation",
            f"{setup}, 1 seed"))
        h_beats_v = by["(1, 0)"]["objective_own_mu_J"] < by["(0, 1)"]["objective_own_mu_J"]
        claims.append(Claim(
            "Fig. 12", "(mu1, mu2) = (1, 0) suppresses the objective more than (0, 1): "
            "keeping horizontal separation pays more than varying height",
            f"objective (own weights): (1,0) {_fmt(by['(1, 0)']['objective_own_mu_J'])} J, "
            f"(0,1) {_fmt(by['(0, 1)']['objective_own_mu_J'])} J",
            _verdict(h_beats_v), f"the horizontal term reaches d_max^2 = {st.d_max_m**2:g} "
            f"m^2 per slot, the vertical one at most ({_fmt(dz, 2)} m)^2 = {_fmt(dz**2, 2)} "
            "m^2 per slot", f"{setup}, 1 seed"))
    return data, figs, claims


def _offline(runs: dict[str, Flown], plan: Sizes):
    claims: list[Claim] = []
    figs: dict[str, Any] = {}
    data: dict[str, Any] = {}
    bars: dict[str, dict[str, float]] = {}
    for setup in SETUPS:
        rows = _setup_rows(runs, setup)
        flown = {lab.split("|", 1)[1]: f for lab, f in runs.items() if lab.startswith(setup)}
        data[setup] = rows
        off = rows["offline (0.4, 0.6)"]
        online = [r for k, r in rows.items() if k == "online" or k.startswith("online #")]
        on_obj = [r["objective_paper_mu_J"] for r in online]
        on_e = [r["energy_adjusted_J"] for r in online]
        on_d = [r["disguise_paper_mu_m2"] for r in online]
        same = path_distance_m(flown["offline (0.4, 0.6)"].log, flown["offline (0, 0)"].log)
        offline_plan = flown["offline (0.4, 0.6)"].log.results[0]
        tag = "" if setup == SETUPS[0] else "_nonbinding"
        online_key = "online" if "online" in flown else "online #0"
        figs[f"fig16_offline_trajectories{tag}"] = plots.trajectory_3d(
            {k: flown[k].log for k in ("offline (0.4, 0.6)", "offline (0, 0)", online_key,
                                       "online ND")},
            f"Offline vs online trajectories, {setup} (Fig. 16)")
        for k, r in rows.items():
            if k.startswith("offline"):
                bars[f"{k[8:]}{' NB' if tag else ''}"] = {
                    "energy (J)": r["energy_J"], "objective, own mu (J)": r["objective_own_mu_J"]}
        verdict = online_offline_verdict(on_obj, off["objective_paper_mu_J"], on_e,
                                         off["energy_adjusted_J"], on_d,
                                         off["disguise_paper_mu_m2"])
        claims.append(Claim(
            "Figs. 16-17", "the online scheme is nearly as good as the offline one (perfect "
            "knowledge), with slightly more energy and slightly less disguise",
            f"objective (mu = (0.4, 0.6)): online {_mean_std(on_obj)} J ({len(online)} "
            f"seed(s)) vs offline {_fmt(off['objective_paper_mu_J'])} J; energy net of the "
            f"mechanical energy left {_mean_std(on_e)} vs {_fmt(off['energy_adjusted_J'])} J; "
            f"disguise {_mean_std(on_d)} vs {_fmt(off['disguise_paper_mu_m2'])} m^2; offline "
            f"distance {_fmt(off['dist3d_min_m'], 2)}..{_fmt(off['dist3d_max_m'], 2)} m; "
            f"offline with and without disguise fly {_fmt(same, 2)} m apart",
            verdict,
            "rule: online_offline_verdict (offline better beyond the online seeds' spread, "
            "gap <= 15 %, energy and disguise in the stated direction). The offline plan: "
            f"{offline_plan.iterations} SCA iterations ({offline_plan.status.value}), reserve "
            f"penalty {_pct(off['plan_terms']['penalty_share'])} of its objective, band slack "
            f"{_fmt(offline_plan.slack_dist_m, 2)} m (the elastic band: the offline plan has "
            "no forecast margin, so it rides on d_min / d_max and the penalised slack lets "
            "it cross them by centimetres); online: "
            + _binding_text(online), f"{setup}, {len(online)} seed(s)"))
        offl = {k[8:]: flown[k].log.results[0] for k in flown if k.startswith("offline (")}
        its = {k: r.iterations for k, r in offl.items()}
        conv = {k: r.status is PlanStatus.CONVERGED for k, r in offl.items()}
        to1 = {k: iterations_to_within(r.objective_history) for k, r in offl.items()}
        within30 = all(conv[k] and its[k] < 30 for k in its)
        faster = (to1.get("(0, 1)") or math.inf) < (to1.get("(1, 0)") or math.inf)
        figs[f"fig14_offline_convergence{tag}"] = plots.convergence(
            {k: list(r.objective_history) for k, r in offl.items()},
            f"Offline SCA objective per iteration, {setup} (Fig. 14)")
        claims.append(Claim(
            "Fig. 14", "the offline SCA converges in fewer than 30 iterations, faster when "
            "mu1 < mu2",
            "iterations (status; within 1 % of the final after): " + ", ".join(
                f"{k} {its[k]} ({'converged' if conv[k] else 'cap'}; {to1[k]})" for k in its),
            _verdict(within30 and faster, partly=within30 or faster),
            f"tolerance {OFFLINE_TOL:g}, cap {OFFLINE_MAX_ITER}, cold start from the "
            "straight-line guess; 'faster' compares iterations to 1 % for (0, 1) and (1, 0)",
            setup))
        data[f"{setup} offline iterations"] = {k: {"iterations": its[k], "converged": conv[k],
                                                   "to_1pct": to1[k]} for k in its}
    figs["fig17_offline_objectives"] = plots.grouped_bars(
        bars, "Offline schemes for every weight pair; NB = reserve non-binding (Fig. 17)", "J")
    # Fig. 15: the offline trajectory after n iterations
    capped = {int(lab.split()[-1]): f for lab, f in runs.items() if lab.startswith("offline cap")}
    final = runs["reserve non-binding|offline (0.4, 0.6)"]
    if capped:
        figs["fig15_offline_iterations"] = plots.trajectory_3d(
            {f"{n} iterations": f.log for n, f in sorted(capped.items())}
            | {f"converged ({final.log.results[0].iterations})": final.log},
            "Offline trajectory by SCA iterations, reserve non-binding (Fig. 15)")
        gaps = {n: path_distance_m(f.log, final.log) for n, f in sorted(capped.items())}
        alt = {n: abs(f.summary["shape"]["altitude_std_m"]
                      - final.summary["shape"]["altitude_std_m"]) for n, f in capped.items()}
        ok = [n for n in gaps if gaps[n] <= 1.0 and alt[n] <= 0.2]
        first = min(ok) if ok else None
        data["fig15_path_gap_m"] = {str(n): g for n, g in gaps.items()}
        claims.append(Claim(
            "Fig. 15", "the offline horizontal path and the elevation variance settle in "
            "fewer than 20 iterations",
            "mean distance to the converged path after n iterations: " + ", ".join(
                f"{n}: {_fmt(g, 2)} m" for n, g in gaps.items()),
            "not tested" if first is None and max(gaps) < 20 else _verdict(
                first is not None and first < 20),
            "rule: the first cap whose path is within 1 m of the converged one and whose "
            "altitude standard deviation is within 0.2 m must be below 20",
            "reserve non-binding, mu = (0.4, 0.6)"))
    if "rotary offline" in runs:
        ro, rn = runs["rotary offline"], runs["rotary online"]
        sh, shn = ro.summary["shape"], rn.summary["shape"]
        behind_then_ahead = (sh["behind_fraction_first_half"] > 0.5
                             > sh["behind_fraction_second_half"])
        one_side = max(sh["left_fraction"], 1 - sh["left_fraction"]) >= 0.9
        smoother = sh["heading_change_deg"] < shn["heading_change_deg"]
        figs["fig18_rotary_offline"] = plots.trajectory_3d(
            {"rotary offline": ro.log, "rotary online": rn.log},
            "Rotary-wing monitor, offline vs online (Fig. 18 text)")
        n_ok = sum((behind_then_ahead, one_side, smoother))
        claims.append(Claim(
            "Fig. 18 (text)", "offline, the rotary wing flies more smoothly, first behind then "
            "ahead of the target, always on the same side",
            f"behind the target {_pct(sh['behind_fraction_first_half'])} of the first half, "
            f"{_pct(sh['behind_fraction_second_half'])} of the second; left of it "
            f"{_pct(sh['left_fraction'])}; heading change offline "
            f"{_fmt(sh['heading_change_deg'])} deg vs online {_fmt(shn['heading_change_deg'])}",
            _verdict(n_ok == 3, partly=n_ok > 0),
            "rule: behind > 50 % in the first half and < 50 % in the second, >= 90 % on one "
            "side, less heading change than online", "as configured (the rotary wing's "
            "harvest exceeds its power: the reserve does not bind), 1 seed"))
    return data, figs, claims


def _estimation(runs: dict[str, Flown], plan: Sizes):
    by = {lab: _row(f) for lab, f in runs.items()}
    figs = {"fig13_growing_error_trajectories": plots.trajectory_3d(
        {lab: f.log for lab, f in runs.items()},
        "Growing estimation error 0.5 t eps (Fig. 13)")}
    rows = list(by.values())
    base, grow = rows[:2], rows[2:]
    more_vertical = [g["disguise_vertical_m2"] > b["disguise_vertical_m2"]
                     for b, g in zip(base, grow, strict=True)]
    fewer_turns = [g["shape"]["heading_change_deg"] < b["shape"]["heading_change_deg"]
                   for b, g in zip(base, grow, strict=True)]
    claims = [Claim(
        "Fig. 13", "with an estimation error growing with lead time, the monitor turns less "
        "horizontally and changes its altitude more, especially at L = 150",
        "; ".join(f"{lab}: heading change {_fmt(r['shape']['heading_change_deg'])} deg, "
                  f"sum dz^2 {_fmt(r['disguise_vertical_m2'], 1)} m^2, slack slots "
                  f"{r['slack_slots']}" for lab, r in by.items()),
        _verdict(all(more_vertical) and all(fewer_turns),
                 partly=any(more_vertical) or any(fewer_turns)),
        "the forecast error enters through the tightened distance band (margin) and the "
        "elastic slack; we compare with the same mission under a constant-sigma forecast. "
        "One seed per mission: a single noise draw, not beyond a spread",
        "as configured, 1 seed")]
    return by, figs, claims


def _airframe(runs: dict[str, Flown], plan: Sizes):
    fw, rw = _row(runs["fixed-wing"]), _row(runs["rotary-wing"])
    figs = {"fig18_rotary_trajectories": plots.trajectory_3d(
        {"fixed-wing": runs["fixed-wing"].log, "rotary-wing": runs["rotary-wing"].log},
        "Fixed- vs rotary-wing monitor (Figs. 16, 18)")}
    far = rw["shape"]["horizontal_dist_mean_m"] > fw["shape"]["horizontal_dist_mean_m"]
    flat = rw["shape"]["altitude_range_m"] < fw["shape"]["altitude_range_m"]
    claims = [Claim(
        "Fig. 18", "the rotary-wing monitor keeps a larger horizontal distance, behind the "
        "target, and hardly changes altitude compared with the fixed wing",
        f"mean horizontal distance: rotary {_fmt(rw['shape']['horizontal_dist_mean_m'], 1)} m "
        f"vs fixed {_fmt(fw['shape']['horizontal_dist_mean_m'], 1)} m; altitude range "
        f"{_fmt(rw['shape']['altitude_range_m'], 2)} vs {_fmt(fw['shape']['altitude_range_m'], 2)}"
        f" m; rotary behind the target {100 * rw['shape']['behind_fraction']:.0f} % of the time",
        _verdict(far and flat, partly=far or flat),
        "a rotary wing pays m g per metre climbed with no gliding back, so height changes "
        "are expensive; its level-flight power barely depends on position",
        "as configured, 1 seed")]
    return {"fixed-wing": fw, "rotary-wing": rw}, figs, claims


def _pareto(runs: dict[str, Flown], plan: Sizes):
    fronts: dict[str, tuple[list[float], list[float], list[str]]] = {}
    data: dict[str, list[dict[str, Any]]] = {}
    for lab, f in runs.items():
        setup, airframe, _ = lab.split("|")
        name = airframe if setup == SETUPS[0] else f"{airframe}, reserve non-binding"
        r = _row(f)
        d, e, tags = fronts.setdefault(name, ([], [], []))
        d.append(r["disguise_own_mu_m2"])
        e.append(r["energy_J"])
        tags.append(f"mu1={r['mu'][0]:g}")
        data.setdefault(name, []).append(r)
    figs = {"fig19_pareto": plots.pareto(
        fronts, f"Energy vs disguise, mu1 + mu2 = 1, T = {plan.pareto_duration_s:g} s (Fig. 19)")}
    fw_e, rw_e = fronts["fixed-wing"][1], fronts["rotary-wing"][1]
    fw_d, rw_d = fronts["fixed-wing"][0], fronts["rotary-wing"][0]
    fw_cheaper = sum(a < b for a, b in zip(fw_e, rw_e, strict=True))
    rw_more_disguise = sum(b > a for a, b in zip(fw_d, rw_d, strict=True))
    n = len(fw_e)
    first = next(iter(runs.values()))
    scn = first.spec.scenario
    speed = scn.target.speed_m_s
    fw_level = float(level_flight_power_w(max(speed, scn.vehicle.airframe.v_min_m_s),
                                          scn.vehicle.airframe))
    rw_level = float(rotary_level_power_w(speed, scn.rotary))
    fw_min = min(r["battery_min_J"] for r in data["fixed-wing"])
    fw_neg = sum(r["battery_min_J"] < 0 for r in data["fixed-wing"])
    claims = [
        Claim("Fig. 19", "along the mu1 + mu2 = 1 sweep the fixed wing uses less energy than "
              "the rotary wing",
              f"fixed-wing cheaper at {fw_cheaper}/{n} weights; energy fixed "
              f"{_fmt(min(fw_e))}..{_fmt(max(fw_e))} J, rotary {_fmt(min(rw_e))}.."
              f"{_fmt(max(rw_e))} J; {fw_neg}/{n} fixed-wing runs drain the battery below "
              f"zero (lowest {_fmt(fw_min)} J; the planner-only mission flies on)",
              _verdict(fw_cheaper == n, partly=fw_cheaper > 0),
              f"level flight at the target's {speed:g} m/s costs {fw_level:.0f} W for the "
              f"fixed wing (c1 V^3 + c2 / V, Table I) but {rw_level:.0f} W for the rotary "
              "wing ((20), Table II)", "as configured, 1 seed per weight")]
    for airframe, paper_threshold in (("fixed-wing", 14000.0), ("rotary-wing", 12000.0)):
        d, e, _ = fronts[airframe]
        verdict, info = plateau_verdict(d, e, paper_threshold)
        nb = fronts.get(f"{airframe}, reserve non-binding")
        nb_text = ""
        if nb:
            v_nb, info_nb = plateau_verdict(nb[0], nb[1], paper_threshold)
            nb_text = (f"; reserve non-binding: {info_nb['points_past']} points past it, "
                       f"{'monotone' if info_nb['monotone'] else 'not monotone'}, verdict "
                       f"{v_nb}")
        claims.append(Claim(
            "Fig. 19", f"the {airframe} energy stops growing once the disguise passes "
            f"~{paper_threshold:,.0f} m^2",
            f"{info['points_past']}/{len(d)} points past it, energy spread there "
            f"{_fmt(info.get('energy_spread_past_J'))} J; energy vs disguise "
            f"{'monotone' if info['monotone'] else 'not monotone'}" + nb_text,
            verdict, "rule: plateau_verdict (energy spread within 2 % of the mean among the "
            "points at or past the threshold, at least 2 points)",
            "as configured" + (" and reserve non-binding" if nb else "")))
    claims.append(Claim(
        "Fig. 19", "the rotary wing scores slightly higher in disguise",
        f"rotary more disguise at {rw_more_disguise}/{n} weights; disguise fixed "
        f"{_fmt(min(fw_d))}..{_fmt(max(fw_d))} m^2, rotary {_fmt(min(rw_d))}.."
        f"{_fmt(max(rw_d))} m^2",
        _verdict(rw_more_disguise == n, partly=rw_more_disguise > 0),
        "rule: more disguise at every weight (agree), at some (partly)",
        "as configured, 1 seed per weight"))
    return data, figs, claims


def _targets(runs: dict[str, Flown], plan: Sizes):
    rows = {lab: _row(f) for lab, f in runs.items()}
    figs = {}
    for name, fig_no in (("paper-sinusoid", "20"), ("paper-random", "21")):
        logs = {f.spec.airframe: f.log for f in runs.values() if f.spec.scenario.name == name}
        figs[f"fig{fig_no}_{name.split('-')[1]}_trajectories"] = plots.trajectory_3d(
            logs, f"{name}: fixed- and rotary-wing monitors (Fig. {fig_no})")
    in_band = [r["violations"]["dist_m"] <= 0.5 for r in rows.values()]
    claims = [Claim(
        "Figs. 20-21", "the monitors keep a good disguise under sinusoidal and random target "
        "paths",
        "; ".join(f"{k}: distance {_fmt(r['dist3d_min_m'], 1)}..{_fmt(r['dist3d_max_m'], 1)} m,"
                  f" disguise {_fmt(r['disguise_paper_mu_m2'])} m^2, fallbacks "
                  f"{r['fallback_slots']}" for k, r in rows.items()),
        _verdict(all(in_band), partly=any(in_band)),
        "'good disguise' is not quantified in the paper; we check the monitor stays in the "
        "distance band (within 0.5 m) on the true target", "as configured, 1 seed")]
    return rows, figs, claims


def _battery(runs: dict[str, Flown], plan: Sizes):
    short_f, long_f = runs["30s"], runs["90s"]
    short, long = _row(short_f), _row(long_f)
    reserve = short_f.summary["reserve_J"]
    figs = {"fig10_battery": plots.battery(
                short_f.log, reserve, short_f.spec.scenario.vehicle.battery.capacity_j,
                f"Battery, T = {short['slots'] * short_f.log.slot_s:g} s (Fig. 10)"),
            "fig22_battery_90s": plots.batteries(
                {"90 s mission": long_f.log}, reserve,
                f"Battery, T = {long['slots'] * long_f.log.slot_s:g} s, d in "
                f"[{long_f.spec.scenario.planner.d_min_m:g}, "
                f"{long_f.spec.scenario.planner.d_max_m:g}] m (Fig. 22)"),
            "fig22_trajectory_90s": plots.trajectory_3d(
                long_f.log, "Linear target, d in [20, 100] m (Fig. 22)"),
            "fig09_relative": plots.relative_2d(
                short_f.log, short_f.spec.scenario.planner.d_min_m,
                short_f.spec.scenario.planner.d_max_m,
                f"Monitor in the target's frame, L = {short['horizon']} (Fig. 9)")}
    claims = []
    data: dict[str, Any] = {"30s": short, "90s": long}
    for run, row, fig, empty_claim, paper_t in ((short_f, short, "Fig. 10", 26.0, 30.0),
                                                (long_f, long, "Fig. 22", 40.0, 90.0)):
        s = run.summary
        scn = run.spec.scenario
        duration = row["slots"] * run.log.slot_s
        mean_w = s["mean_power_W"]
        empty_s = s["empty_no_harvest_s"]
        endurance = empty_s if empty_s is not None else (
            s["battery_start_J"] / mean_w if mean_w > 0 else math.inf)
        kept = s["reserve_violation_J"] <= 0.0
        short_note = "; quick runs are too short to test this" if duration < paper_t else ""
        cheap_w, how = cheapest_tailing_power_w(scn)
        harvest_w = s["harvested_J"] / duration
        budget_w = (s["battery_start_J"] - reserve) / duration + harvest_w
        # where the energy went: the first tenth of the mission vs the rest
        k10 = max(1, run.log.slots // 10)
        p = run.log.power_w
        early_w, rest_w = float(np.mean(p[:k10])), float(np.mean(p[k10:])) if len(p) > k10 \
            else float("nan")
        data[f"{fig} power"] = {"cheapest_tailing_W": cheap_w, "cheapest_how": how,
                                "budget_W": budget_w, "first_tenth_W": early_w,
                                "rest_W": rest_w}
        claims.append(Claim(
            fig, "with harvesting the battery stays above the reserve (1 - eta0) E0 for the "
            "whole mission",
            f"T = {duration:g} s: battery min {_fmt(s['battery_min_J'])} J vs reserve "
            f"{_fmt(reserve)} J (shortfall {_fmt(s['reserve_violation_J'])} J); mean "
            f"propulsion {_fmt(mean_w, 0)} W ({_fmt(early_w)} W in the first "
            f"{k10 * run.log.slot_s:g} s, {_fmt(rest_w)} W after), harvest {_fmt(harvest_w)} W",
            _verdict(kept) if duration >= paper_t else "not tested",
            f"the budget above the reserve is {_fmt(budget_w)} W with the harvest of (5); the "
            f"cheapest steady flight that keeps the band costs about {_fmt(cheap_w)} W "
            f"({how}); {'it fits' if cheap_w <= budget_w else 'it does not fit'} the budget"
            + short_note, "as configured, 1 seed"))
        close = math.isfinite(endurance) and abs(endurance - empty_claim) <= 0.25 * empty_claim
        claims.append(Claim(
            fig, f"without harvesting the battery supports only ~{empty_claim:g} s of flight",
            f"E0 = {_fmt(s['battery_start_J'])} J lasts {_fmt(endurance, 1)} s without "
            "harvesting" + ("" if empty_s is not None else " (extrapolated at the mean power)"),
            _verdict(close) if duration >= paper_t else "not tested",
            f"we read 'support' as using up all of E0 (model-notes item 7); E0 over the "
            f"flown mean power {_fmt(mean_w)} W is {_fmt(s['battery_start_J'] / mean_w, 1)} s; "
            f"rule: within 25 % of the paper's figure" + short_note, "as configured, 1 seed"))
    # Fig. 9: the monitor's offset in the target's frame
    rel = short_f.log.position_m - short_f.log.target_m
    half = len(rel) // 2
    first, second = rel[1:half, :2].mean(axis=0), rel[half:, :2].mean(axis=0)
    nw = first[0] < 0 < first[1]
    se = second[1] < 0 < second[0]
    in_band = short["violations"]["dist_m"] <= 0.5
    claims.append(Claim(
        "Fig. 9", "seen from the target the monitor travels first north-west, then south-east "
        "of it, within [d_min, d_max]",
        f"mean offset (east, north): first half ({_fmt(first[0], 1)}, {_fmt(first[1], 1)}) m, "
        f"second half ({_fmt(second[0], 1)}, {_fmt(second[1], 1)}) m; distance "
        f"{_fmt(short['dist3d_min_m'], 1)}..{_fmt(short['dist3d_max_m'], 1)} m",
        _verdict(nw and se and in_band, partly=in_band or (nw and se)),
        "rule: the mean offset's quadrant in each half, and the band within 0.5 m",
        f"as configured, L = {short['horizon']}, 1 seed"))
    return data, figs, claims


def _manoeuvres(runs: dict[str, Flown], plan: Sizes):
    rows = {}
    for lab, f in runs.items():
        st = f.spec.scenario.planner
        dist = np.linalg.norm(f.log.position_m[1:] - f.log.target_m[1:], axis=1)
        row = _row(f)
        row["in_band_share"] = float(np.mean((dist >= st.d_min_m - 1e-6)
                                             & (dist <= st.d_max_m + 1e-6)))
        row["worst_over_d_max"] = float(np.max(dist) / st.d_max_m)
        rows[lab] = row
    ok = [r["in_band_share"] >= 0.98 and r["worst_over_d_max"] <= 1.2 for r in rows.values()]
    flown_s = min((f.log.slots * f.log.slot_s for f in runs.values()), default=0.0)
    claims = [Claim(
        "issue 14", "(not the paper's) with the IMM forecast the monitor keeps the band in "
        ">= 98 % of the slots and within 1.2 d_max of a target with sharp corners, stops "
        "and reversals",
        "; ".join(f"{k}: in band {_pct(r['in_band_share'])}, worst "
                  f"{_fmt(r['worst_over_d_max'], 2)} d_max, energy {_fmt(r['energy_J'])} J, "
                  f"disguise {_fmt(r['disguise_own_mu_m2'])} m^2" for k, r in rows.items()),
        _verdict(all(ok), partly=any(ok)) if flown_s >= MANOEUVRE_FULL_S else "not tested",
        "rule: both bounds on every manoeuvre-* built-in (docs/manoeuvres.md); not tested "
        f"when shorter than {MANOEUVRE_FULL_S:g} s (not every manoeuvre flown)",
        "as configured (robust band, horizon" + (
            f"; horizon cut to L = {plan.manoeuvre_horizon}" if plan.manoeuvre_horizon
            else "") + f"), T = {flown_s:g} s, 1 seed")]
    return rows, {}, claims


ANALYSES = {"convergence": _convergence, "horizon": _horizon, "weights": _weights,
            "offline": _offline, "estimation": _estimation, "airframe": _airframe,
            "pareto": _pareto, "targets": _targets, "battery": _battery,
            "manoeuvres": _manoeuvres}


# --- the whole set ----------------------------------------------------------------------

def render_markdown(claims: Sequence[Claim], plan: Sizes, quick: bool,
                    missions: Mapping[str, Flown], wall_s: float) -> str:
    from planner.settings import BatterySettings, PlannerSettings

    first = min((f.spec.scenario for f in missions.values()), default=None,
                key=lambda scn: scn.vehicle.battery.capacity_j)
    st = first.planner if first else PlannerSettings()
    battery = first.vehicle.battery if first else BatterySettings()
    dflt = PlannerSettings()
    lines = [
        "# Section V reproduced",
        "",
        f"Mode: {'quick (shortened; not the paper sizes)' if quick else 'full'}; "
        f"T = {plan.duration_s:g} s, horizons {plan.horizons} (the paper's 50/100/150), "
        f"Pareto T = {plan.pareto_duration_s:g} s with mu1 in {plan.pareto_mu1}, battery "
        f"run T = {plan.battery_duration_s:g} s. {len(missions)} missions, "
        f"{wall_s:.0f} s wall time.",
        "",
        "All figures are measured on the true target with the exact power model "
        "(max(0, F V), the solar model (5)), whatever the planner assumed. The disguise "
        "measure is the sum of f_t of (3) over the slots; the objective is (11a), "
        "sum (P - f) delta.",
        "",
        "Settings: every online mission runs the SCA with at most "
        f"{PAPER_SCA['sca_max_iter']} iterations per slot, tolerance "
        f"{PAPER_SCA['sca_tol']:g} (relative objective change), no deadline (`shadowwing "
        f"plan` defaults: {dflt.sca_max_iter} iteration(s) per slot within a "
        f"{dflt.time_budget_s:g} s budget); the first slot and "
        f"the offline program start cold (offline: cap {OFFLINE_MAX_ITER}, tolerance "
        f"{OFFLINE_TOL:g}). Distance-band margin: {st.margin_sigmas:g} sigma of the forecast, "
        f"at most {st.margin_max_m:g} m (offline: none, perfect knowledge). Elastic "
        f"penalties: {st.slack_penalty_dist_per_m:g} J per m of band slack, "
        f"{st.slack_penalty_energy_per_j:g} J per J of reserve slack. Setup \"as "
        f"configured\": the scenario's battery (E0 = {battery.capacity_j:g} J, reserve "
        f"{battery.reserve_j:g} J; the missions table says in how many plans it binds); "
        f"\"reserve non-binding\": the same missions with E0 x {NONBINDING_BATTERY_FACTOR:g} "
        "(same eta0), so the energy-disguise trade-off is what is compared. Energies "
        "'net' subtract the mechanical energy (potential + kinetic) left at the end "
        "relative to the start.",
        "",
        "| Figure | Paper's claim (our words) | Our measurement | Verdict | Why | Setup |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for c in claims:
        cells = [c.figure, c.claim, c.measured, c.verdict, c.why, c.setup]
        lines.append("| " + " | ".join(x.replace("|", "/") for x in cells) + " |")
    lines += ["", "## Missions", "",
              "| Mission | slots | energy (J) | net energy (J) | disguise mu=(0.4,0.6) (m^2) | "
              "battery min (J) | distance (m) | fallbacks | slack slots | reserve binds | "
              "median iters | wall (s) |",
              "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for key, f in missions.items():
        s = f.summary
        lines.append(
            f"| {key} | {s['slots']} | {_fmt(s['energy_used_J'])} | "
            f"{_fmt(s['energy_used_J'] - s['mechanical_energy_change_J'])} | "
            f"{_fmt(f.paper_summary['disguise_m2'])} | {_fmt(s['battery_min_J'])} | "
            f"{_fmt(s['dist3d_min_m'], 1)}..{_fmt(s['dist3d_max_m'], 1)} | "
            f"{s['fallback_slots']} | {s['slack_used']['slots']} | "
            f"{_pct(s['plan_terms']['reserve_binding_fraction'])} | "
            f"{_fmt(s['sca_iterations']['median'], 0)} | {f.wall_s:.0f} |")
    notes = sorted({n for f in missions.values() for n in f.summary["notes"]})
    if notes:
        lines += ["", "## Warnings raised by the missions", ""] + [f"- {n}" for n in notes]
    return "\n".join(lines) + "\n"


def run_all(base: Mapping[str, Scenario], quick: bool = False,
            progress: Callable[[str], None] | None = None, workers: int = MAX_WORKERS,
            only: Sequence[str] | None = None, sizes: Sizes | None = None,
            runner: Callable[[MissionSpec], tuple[str, MissionLog, float]] | None = None
            ) -> ExperimentReport:
    """Fly and analyse the experiment set (``only``: a subset of EXPERIMENTS)."""
    unknown = sorted(set(only or ()) - set(EXPERIMENTS))
    if unknown:
        raise ValueError(f"unknown experiment(s) {unknown}; allowed: {EXPERIMENTS}")
    plan = sizes or (QUICK if quick else FULL)
    started = time.perf_counter()
    sets = mission_specs({name: paper_solve(scn) for name, scn in base.items()}, plan, only)
    flown_raw = fly_all([s for specs in sets.values() for s in specs], workers, progress,
                        runner)
    specs_by_key = {s.key: s for specs in sets.values() for s in specs}
    flown = {key: _score(specs_by_key[key], log, wall)
             for key, (log, wall) in flown_raw.items()}
    results: dict[str, Any] = {"quick": quick, "plan": dataclasses.asdict(plan)}
    figures: dict[str, Any] = {}
    claims: list[Claim] = []
    for name, specs in sets.items():
        data, figs, new_claims = ANALYSES[name](_pick(flown, specs), plan)
        results[name] = data
        figures.update(figs)
        claims.extend(new_claims)
    wall = time.perf_counter() - started
    results["claims"] = [dataclasses.asdict(c) for c in claims]
    results["wall_time_s"] = wall
    markdown = render_markdown(claims, plan, quick, flown, wall)
    return ExperimentReport(results, figures, markdown, claims)


