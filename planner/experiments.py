"""Section V of the paper, reproduced: which missions to fly, how to score them, and a
report comparing each of the paper's claims with what we measure. Pure computation:
``run_all`` returns data, figures and Markdown; ``service/outputs.py`` writes them.

Every number is measured on the TRUE target with the EXACT power model
(planner.summary), whatever the planner assumed. Missions are independent, so they run
in a process pool (at most 2 workers: the companion computer has 2 cores).

``quick=True`` shortens everything (T = 6 s, horizons scaled by 0.3, 3 Pareto points)
so that the whole set runs in a couple of minutes; its numbers show the machinery
works, not the paper's long-horizon behaviour.
"""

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
from planner.power import level_flight_power_w, rotary_level_power_w
from planner.scenarios import Scenario
from planner.summary import summarize
from planner.types import MissionLog

SCENARIOS_NEEDED = ("paper-linear", "paper-sinusoid", "paper-random", "paper-linear-90s")
EXPERIMENTS = ("convergence", "horizon", "weights", "offline", "estimation", "airframe",
               "pareto", "targets", "battery")
MAX_WORKERS = 2
PAPER_MU = (0.4, 0.6)
# The paper runs Algorithm 1 "until convergence" at every slot and reports that 15
# iterations per slot suffice (Fig. 5). The experiments do the same, not the daemon's
# real-time defaults (one SCA iteration per slot within a time budget).
PAPER_SCA = {"sca_max_iter": 15, "sca_tol": 1e-4, "time_budget_s": None}


def paper_solve(scenario: Scenario) -> Scenario:
    """The scenario with the paper's per-slot SCA (converged, no deadline)."""
    return dataclasses.replace(scenario, planner=dataclasses.replace(scenario.planner,
                                                                     **PAPER_SCA))


@dataclass(frozen=True)
class MissionSpec:
    """One mission to fly: a scenario and the run_mission options."""

    key: str
    scenario: Scenario
    scheme: str = "proposed"
    mu: tuple[float, float] | None = None
    horizon: int | None = None
    airframe: str = "fixed-wing"
    seed: int | None = None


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
    verdict: str  # "agree" | "disagree" | "partly" | "not tested" (run too short)
    why: str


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


FULL = Sizes(30.0, (50, 100, 150), 60.0, (0.0, 0.2, 0.4, 0.6, 0.8, 1.0), 90.0, (0, 1, 5, 20))
QUICK = Sizes(6.0, (15, 30, 45), 8.0, (0.2, 0.5, 0.8), 12.0, (0, 1, 5, 20))


# --- flying -----------------------------------------------------------------------------

def _fly(spec: MissionSpec) -> tuple[str, MissionLog, float]:
    from planner.mission import run_mission

    started = time.perf_counter()
    log = run_mission(spec.scenario, scheme=spec.scheme, mu=spec.mu, horizon=spec.horizon,
                      airframe=spec.airframe, seed=spec.seed)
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
    todo = sorted(unique.values(), key=lambda s: -s.scenario.slots * (s.horizon or 100))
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
    l50, l100, l150 = plan.horizons

    def spec(scn: Scenario, tag: str, scheme: str = "proposed", mu=None, horizon=None,
             airframe: str = "fixed-wing") -> MissionSpec:
        if mu is None:  # the same mission whether its weights are implicit or explicit
            mu = (0.0, 0.0) if scheme == "no-disguise" else (
                scn.planner.mu_horizontal, scn.planner.mu_vertical)
        key = (f"{scn.name}/{tag}/T={scn.duration_s:g}/{scheme}/{_mu_tag(mu)}/"
               f"L={horizon if scheme != 'offline' else 'N'}/{airframe}")
        return MissionSpec(key, scn, scheme, mu, horizon, airframe)

    growing = _with(lin, kind="growing-noise")
    sets: dict[str, list[MissionSpec]] = {
        "convergence": [spec(lin, "base", horizon=l50)],
        "horizon": [spec(lin, "base", horizon=h) for h in plan.horizons],
        "weights": [spec(lin, "base", mu=m, horizon=l100)
                    for m in (PAPER_MU, (1.0, 0.0), (0.0, 1.0))]
        + [spec(lin, "base", "no-disguise", horizon=l100)],
        "offline": [spec(lin, "base", mu=PAPER_MU, horizon=l100),
                    spec(lin, "base", "offline", mu=PAPER_MU),
                    spec(lin, "base", "no-disguise", horizon=l100),
                    spec(lin, "base", "offline", mu=(0.0, 0.0))],
        "estimation": [spec(lin, "base", mu=PAPER_MU, horizon=h) for h in (l100, l150)]
        + [spec(growing, "growing", mu=PAPER_MU, horizon=h) for h in (l100, l150)],
        "airframe": [spec(lin, "base", mu=PAPER_MU, horizon=l100, airframe=a)
                     for a in ("fixed-wing", "rotary-wing")],
        "pareto": [spec(_with(base["paper-linear"], plan.pareto_duration_s), "pareto",
                        mu=(m1, round(1.0 - m1, 10)), horizon=l100, airframe=a)
                   for a in ("fixed-wing", "rotary-wing") for m1 in plan.pareto_mu1],
        "targets": [spec(_with(base[name], plan.duration_s), "base", mu=PAPER_MU,
                         horizon=l100, airframe=a)
                    for name in ("paper-sinusoid", "paper-random")
                    for a in ("fixed-wing", "rotary-wing")],
        "battery": [spec(lin, "base", mu=PAPER_MU, horizon=l100),
                    spec(_with(base["paper-linear-90s"], plan.battery_duration_s), "base",
                         mu=PAPER_MU, horizon=l100)],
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
    return {
        "heading_change_deg": float(np.degrees(np.sum(np.abs(np.diff(heading))))),
        "altitude_std_m": float(np.std(log.position_m[:, 2])),
        "altitude_range_m": float(np.ptp(log.position_m[:, 2])),
        "vertical_moves": int(np.sum(np.abs(np.diff(np.sign(np.diff(log.position_m[:, 2])))) > 0)),
        "horizontal_dist_mean_m": float(np.mean(horiz[1:])),
        "behind_fraction": float(np.mean(along[1:] < 0.0)),
        "left_fraction": float(np.mean(across[1:] > 0.0)),
    }


def _score(spec: MissionSpec, log: MissionLog, wall_s: float) -> Flown:
    own = spec.mu if spec.mu is not None else (
        (0.0, 0.0) if spec.scheme == "no-disguise" else None)
    summary = summarize(log, spec.scenario, spec.airframe, mu=own)
    paper = summarize(log, spec.scenario, spec.airframe, mu=PAPER_MU)
    summary["shape"] = shape_metrics(log)
    return Flown(spec, log, wall_s, summary, paper)


def _row(f: Flown) -> dict[str, Any]:
    s, p = f.summary, f.paper_summary
    return {
        "key": f.spec.key, "scheme": f.spec.scheme, "airframe": f.spec.airframe,
        "mu": s["mu"], "horizon": s["horizon"], "slots": s["slots"],
        "energy_J": s["energy_used_J"], "disguise_own_mu_m2": s["disguise_m2"],
        "objective_own_mu_J": s["objective_J"], "disguise_paper_mu_m2": p["disguise_m2"],
        "objective_paper_mu_J": p["objective_J"],
        "disguise_horizontal_m2": s["disguise_horizontal_m2"],
        "disguise_vertical_m2": s["disguise_vertical_m2"],
        "battery_min_J": s["battery_min_J"], "reserve_violation_J": s["reserve_violation_J"],
        "dist3d_min_m": s["dist3d_min_m"], "dist3d_max_m": s["dist3d_max_m"],
        "violations": s["violations"], "fallback_slots": s["fallback_slots"],
        "slack_slots": s["slack_used"]["slots"], "sca_iterations": s["sca_iterations"],
        "plan_latency_ms": s["plan_latency_ms"], "wall_s": f.wall_s,
        "empty_no_harvest_s": s["empty_no_harvest_s"],
        "time_below_reserve_s": s["time_below_reserve_s"], "shape": s["shape"],
        "model_check_agree": s["model_check"]["agree"],
    }


def _pick(flown: Mapping[str, Flown], specs: Sequence[MissionSpec]) -> list[Flown]:
    return [flown[s.key] for s in specs]


def _fmt(x: float | None, digits: int = 0) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return f"{x:,.{digits}f}"


def _verdict(ok: bool, partly: bool = False) -> str:
    return "agree" if ok else ("partly" if partly else "disagree")


# --- the experiments: each returns (results, figures, claims) ----------------------------

def _convergence(runs: list[Flown], plan: Sizes):
    run = runs[0]
    results = run.log.results
    slots = [k for k in plan.convergence_slots if k < len(results)]
    histories = {f"slot {k}": list(results[k].objective_history) or [results[k].objective_j]
                 for k in slots}
    iters = [r.iterations for r in results]
    warm = iters[1:] or iters
    fig = plots.convergence(histories, "SCA convergence of the online scheme, "
                            f"L = {run.summary['horizon']} (Fig. 4)")
    data = {"iterations_per_slot": iters, "histories": histories,
            "cold_start_iterations": iters[0] if iters else None,
            "warm_median_iterations": float(np.median(warm)) if warm else None,
            "warm_max_iterations": int(max(warm)) if warm else None}
    med = data["warm_median_iterations"]
    claims = [Claim(
        "Fig. 4", "the per-slot SCA objective converges within about 10 iterations and the "
        "objective settles within 5 slots",
        f"cold start (slot 0): {data['cold_start_iterations']} iterations; warm-started "
        f"slots: median {_fmt(med, 1)}, max {data['warm_max_iterations']} "
        f"(cap {run.spec.scenario.planner.sca_max_iter})",
        _verdict(med is not None and med <= 10, partly=med is not None and med <= 15),
        "slot 0 starts cold from a straight-line guess, later slots warm-start from the "
        "shifted previous plan (model-notes item 9: 35-55 cold vs 5-13 warm at L = 100); "
        "the iteration cap and tolerance are planner.sca_max_iter / sca_tol")]
    return data, {"fig04_convergence": fig}, claims


def _horizon(runs: list[Flown], plan: Sizes):
    rows = [_row(f) for f in runs]
    e = [r["energy_J"] for r in rows]
    d = [r["disguise_paper_mu_m2"] for r in rows]
    labels = [f"L = {r['horizon']}" for r in rows]
    figs = {"fig06_horizon_trajectories": plots.trajectory_3d(
                {lab: f.log for lab, f in zip(labels, runs, strict=True)},
                "Monitor trajectory for different horizons (Fig. 6)"),
            "fig08_horizon_objectives": plots.grouped_bars(
                {lab: {"energy (J)": r["energy_J"], "objective (J)": r["objective_paper_mu_J"]}
                 for lab, r in zip(labels, rows, strict=True)},
                "Energy and objective vs horizon (Fig. 8)", "J")}
    energy_down = e[-1] < e[0]
    disguise_up = d[-1] > d[0]
    claims = [Claim(
        "Figs. 6, 8", "a longer horizon (L = 150 vs 50) significantly lowers the energy and "
        "raises the disguise",
        "; ".join(f"{lab}: energy {_fmt(x)} J, disguise {_fmt(y)} m^2"
                  for lab, x, y in zip(labels, e, d, strict=True)),
        _verdict(energy_down and disguise_up, partly=energy_down or disguise_up),
        "measured on the exact model; a longer horizon sees more of the energy/disguise "
        "trade-off, but the reserve constraint and distance band dominate in short missions")]
    return {"runs": rows}, figs, claims


def _weights(runs: list[Flown], plan: Sizes):
    rows = [_row(f) for f in runs]
    labels = ["(0.4, 0.6)", "(1, 0)", "(0, 1)", "No Disguise"]
    by = dict(zip(labels, rows, strict=True))
    figs = {"fig11_weights_trajectories": plots.trajectory_3d(
                {lab: f.log for lab, f in zip(labels, runs, strict=True)},
                "Trajectories for different disguise weights (Fig. 11)"),
            "fig12_weights_objectives": plots.grouped_bars(
                {lab: {"energy (J)": r["energy_J"], "objective, own mu (J)":
                       r["objective_own_mu_J"]} for lab, r in by.items()},
                "Energy and objective for different weights (Fig. 12)", "J")}
    nd_lowest = all(by["No Disguise"]["energy_J"] <= r["energy_J"] + 1e-9 for r in rows)
    vert = [by[k]["disguise_vertical_m2"] for k in ("(1, 0)", "(0.4, 0.6)", "(0, 1)")]
    vert_up = vert[0] <= vert[1] <= vert[2]
    h_beats_v = by["(1, 0)"]["objective_own_mu_J"] < by["(0, 1)"]["objective_own_mu_J"]
    claims = [
        Claim("Fig. 12", "the No-Disguise baseline uses the least energy",
              ", ".join(f"{k} {_fmt(r['energy_J'])} J" for k, r in by.items()),
              _verdict(nd_lowest), "ND only minimises energy within the distance band"),
        Claim("Fig. 11", "raising mu2 from 0 to 1 makes the altitude vary more",
              "sum dz^2 for mu = (1,0), (0.4,0.6), (0,1): "
              + ", ".join(_fmt(v, 1) for v in vert) + " m^2",
              _verdict(vert_up, partly=vert[2] > vert[0]),
              "altitude changes cost climb energy (m g v_z, not regenerated in a dive with "
              "the physical max(0, F V) power), which damps the vertical weaving"),
        Claim("Fig. 12", "(mu1, mu2) = (1, 0) suppresses the objective more than (0, 1): "
              "keeping horizontal separation pays more than varying height",
              f"objective (own weights): (1,0) {_fmt(by['(1, 0)']['objective_own_mu_J'])} J, "
              f"(0,1) {_fmt(by['(0, 1)']['objective_own_mu_J'])} J",
              _verdict(h_beats_v), "horizontal distance squared (up to d_max^2 = 400 m^2 per "
              "slot) dwarfs the squared altitude step per 0.2 s slot"),
    ]
    return {"runs": dict(zip(labels, rows, strict=True))}, figs, claims


def _offline(runs: list[Flown], plan: Sizes):
    rows = [_row(f) for f in runs]
    labels = ["online (0.4, 0.6)", "offline (0.4, 0.6)", "online ND", "offline ND"]
    by = dict(zip(labels, rows, strict=True))
    figs = {"fig16_offline_trajectories": plots.trajectory_3d(
                {lab: f.log for lab, f in zip(labels, runs, strict=True)},
                "Offline vs online trajectories (Figs. 11, 16)"),
            "fig17_offline_objectives": plots.grouped_bars(
                {lab: {"energy (J)": r["energy_J"],
                       "objective, mu=(0.4,0.6) (J)": r["objective_paper_mu_J"]}
                 for lab, r in by.items()}, "Offline vs online (Figs. 12, 17)", "J")}
    on, off = by["online (0.4, 0.6)"], by["offline (0.4, 0.6)"]
    better = off["objective_paper_mu_J"] <= on["objective_paper_mu_J"]
    close = abs(off["objective_paper_mu_J"] - on["objective_paper_mu_J"]) <= 0.15 * max(
        abs(on["objective_paper_mu_J"]), 1.0)
    offline_iters = runs[1].log.results[0].iterations if runs[1].log.results else None
    claims = [
        Claim("Figs. 16-17", "the online scheme is nearly as good as the offline one (perfect "
              "knowledge), with slightly more energy and slightly less disguise",
              f"objective: online {_fmt(on['objective_paper_mu_J'])} J vs offline "
              f"{_fmt(off['objective_paper_mu_J'])} J; energy {_fmt(on['energy_J'])} vs "
              f"{_fmt(off['energy_J'])} J; disguise {_fmt(on['disguise_paper_mu_m2'])} vs "
              f"{_fmt(off['disguise_paper_mu_m2'])} m^2",
              _verdict(better and close, partly=better or close),
              "offline plans the whole mission at once with the true target; online sees "
              "a noisy forecast over L slots"),
        Claim("Fig. 14", "the offline SCA converges in fewer than 30 iterations",
              f"offline iterations: {offline_iters}",
              _verdict(offline_iters is not None and offline_iters < 30),
              "one large program (L = N) from a cold start"),
    ]
    return {"runs": by}, figs, claims


def _estimation(runs: list[Flown], plan: Sizes):
    rows = [_row(f) for f in runs]
    labels = [f"{kind}, L = {r['horizon']}" for kind, r in
              zip(("truth-noise", "truth-noise", "growing-noise", "growing-noise"), rows,
                  strict=True)]
    by = dict(zip(labels, rows, strict=True))
    figs = {"fig13_growing_error_trajectories": plots.trajectory_3d(
        {lab: f.log for lab, f in zip(labels, runs, strict=True)},
        "Growing estimation error 0.5 t eps (Fig. 13)")}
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
        "elastic slack; we compare with the same mission under a constant-sigma forecast")]
    return {"runs": by}, figs, claims


def _airframe(runs: list[Flown], plan: Sizes):
    rows = [_row(f) for f in runs]
    fw, rw = rows
    figs = {"fig18_rotary_trajectories": plots.trajectory_3d(
        {"fixed-wing": runs[0].log, "rotary-wing": runs[1].log},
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
        "are expensive; its level-flight power barely depends on position")]
    return {"fixed-wing": fw, "rotary-wing": rw}, figs, claims


def _pareto(runs: list[Flown], plan: Sizes):
    fronts: dict[str, tuple[list[float], list[float], list[str]]] = {}
    data: dict[str, list[dict[str, Any]]] = {}
    for f in runs:
        r = _row(f)
        d, e, tags = fronts.setdefault(f.spec.airframe, ([], [], []))
        d.append(r["disguise_own_mu_m2"])
        e.append(r["energy_J"])
        tags.append(f"mu1={r['mu'][0]:g}")
        data.setdefault(f.spec.airframe, []).append(r)
    figs = {"fig19_pareto": plots.pareto(
        fronts, f"Energy vs disguise, mu1 + mu2 = 1, T = {plan.pareto_duration_s:g} s (Fig. 19)")}
    fw_e, rw_e = fronts["fixed-wing"][1], fronts["rotary-wing"][1]
    fw_d, rw_d = fronts["fixed-wing"][0], fronts["rotary-wing"][0]
    fw_cheaper = sum(a < b for a, b in zip(fw_e, rw_e, strict=True))
    rw_more_disguise = sum(b > a for a, b in zip(fw_d, rw_d, strict=True))
    n = len(fw_e)
    scn = runs[0].spec.scenario
    speed = scn.target.speed_m_s
    fw_level = float(level_flight_power_w(max(speed, scn.vehicle.airframe.v_min_m_s),
                                          scn.vehicle.airframe))
    rw_level = float(rotary_level_power_w(speed, scn.rotary))
    claims = [
        Claim("Fig. 19", "along the mu1 + mu2 = 1 sweep the fixed wing uses less energy than "
              "the rotary wing",
              f"fixed-wing cheaper at {fw_cheaper}/{n} weights; energy fixed "
              f"{_fmt(min(fw_e))}..{_fmt(max(fw_e))} J, rotary {_fmt(min(rw_e))}.."
              f"{_fmt(max(rw_e))} J",
              _verdict(fw_cheaper == n, partly=fw_cheaper > 0),
              f"level flight at the target's {speed:g} m/s costs {fw_level:.0f} W for the "
              f"fixed wing (c1 V^3 + c2 / V, Table I) but {rw_level:.0f} W for the rotary "
              "wing ((20), Table II): with the paper's own parameters the rotary wing is "
              "the cheaper one in this mission"),
        Claim("Fig. 19", "the rotary wing scores slightly higher in disguise; energy stops "
              "growing past ~14,000 m^2 (fixed) / ~12,000 m^2 (rotary)",
              f"rotary more disguise at {rw_more_disguise}/{n} weights; disguise fixed "
              f"{_fmt(min(fw_d))}..{_fmt(max(fw_d))} m^2, rotary {_fmt(min(rw_d))}.."
              f"{_fmt(max(rw_d))} m^2",
              _verdict(rw_more_disguise == n, partly=rw_more_disguise > 0),
              "the disguise scale depends on T, mu and d_max; the plateau values are not "
              "comparable unless the paper's unstated forecast noise is matched"),
    ]
    return data, figs, claims


def _targets(runs: list[Flown], plan: Sizes):
    rows = {f"{f.spec.scenario.name} {f.spec.airframe}": _row(f) for f in runs}
    figs = {}
    for name, fig_no in (("paper-sinusoid", "20"), ("paper-random", "21")):
        logs = {f.spec.airframe: f.log for f in runs if f.spec.scenario.name == name}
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
        "distance band (within 0.5 m) on the true target")]
    return rows, figs, claims


def _battery(runs: list[Flown], plan: Sizes):
    short, long = (_row(f) for f in runs)
    reserve = runs[0].summary["reserve_J"]
    figs = {"fig10_battery": plots.battery(
                runs[0].log, reserve, runs[0].spec.scenario.vehicle.battery.capacity_j,
                f"Battery, T = {short['slots'] * runs[0].log.slot_s:g} s (Fig. 10)"),
            "fig22_battery_90s": plots.batteries(
                {"90 s mission": runs[1].log}, reserve,
                f"Battery, T = {long['slots'] * runs[1].log.slot_s:g} s, d in [20, 100] m "
                "(Fig. 22)"),
            "fig22_trajectory_90s": plots.trajectory_3d(
                runs[1].log, "Linear target, d in [20, 100] m (Fig. 22)")}
    claims = []
    for run, row, fig, empty_claim, paper_t in ((runs[0], short, "Fig. 10", 26.0, 30.0),
                                                (runs[1], long, "Fig. 22", 40.0, 90.0)):
        s = run.summary
        duration = row["slots"] * run.log.slot_s
        mean_w = s["mean_power_W"]
        empty_s = s["empty_no_harvest_s"]
        endurance = empty_s if empty_s is not None else (
            s["battery_start_J"] / mean_w if mean_w > 0 else math.inf)
        kept = s["reserve_violation_J"] <= 0.0
        short_note = "; quick runs are too short to test this" if duration < 30 else ""
        claims.append(Claim(
            fig, "with harvesting the battery stays above the reserve (1 - eta0) E0 for the "
            "whole mission",
            f"T = {duration:g} s: battery min {_fmt(s['battery_min_J'])} J vs reserve "
            f"{_fmt(reserve)} J (shortfall {_fmt(s['reserve_violation_J'])} J); mean "
            f"propulsion {_fmt(mean_w, 0)} W, harvest {_fmt(s['harvested_J'] / duration, 0)} W",
            _verdict(kept) if duration >= paper_t else "not tested",
            "with the true solar model (5) the harvest at ~100 m is ~113 W, and tailing a "
            "9 m/s target costs more than the reserve allows (model-notes items 5-6; Table "
            "I's c3 z + c4 overstates the harvest by ~48 %); the planner reports the "
            "shortfall instead of hiding it" + short_note))
        close = math.isfinite(endurance) and abs(endurance - empty_claim) <= 0.25 * empty_claim
        claims.append(Claim(
            fig, f"without harvesting the battery supports only ~{empty_claim:g} s of flight",
            f"E0 = {_fmt(s['battery_start_J'])} J lasts {_fmt(endurance, 1)} s without "
            "harvesting" + ("" if empty_s is not None else " (extrapolated at the mean power)"),
            _verdict(close) if duration >= paper_t else "not tested",
            "we read 'support' as using up all of E0 (model-notes item 7); the time scales "
            "as E0 over the mean propulsion power of the flown path" + short_note))
    return {"30s": short, "90s": long}, figs, claims


ANALYSES = {"convergence": _convergence, "horizon": _horizon, "weights": _weights,
            "offline": _offline, "estimation": _estimation, "airframe": _airframe,
            "pareto": _pareto, "targets": _targets, "battery": _battery}


# --- the whole set ----------------------------------------------------------------------

def render_markdown(claims: Sequence[Claim], plan: Sizes, quick: bool,
                    missions: Mapping[str, Flown], wall_s: float) -> str:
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
        "| Figure | Paper's claim (our words) | Our measurement | Verdict | Why |",
        "| --- | --- | --- | --- | --- |",
    ]
    for c in claims:
        cells = [c.figure, c.claim, c.measured, c.verdict, c.why]
        lines.append("| " + " | ".join(x.replace("|", "/") for x in cells) + " |")
    lines += ["", "## Missions", "",
              "| Mission | slots | energy (J) | disguise mu=(0.4,0.6) (m^2) | battery min (J) | "
              "distance (m) | fallbacks | slack slots | median iters | wall (s) |",
              "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for key, f in missions.items():
        s = f.summary
        lines.append(
            f"| {key} | {s['slots']} | {_fmt(s['energy_used_J'])} | "
            f"{_fmt(f.paper_summary['disguise_m2'])} | {_fmt(s['battery_min_J'])} | "
            f"{_fmt(s['dist3d_min_m'], 1)}..{_fmt(s['dist3d_max_m'], 1)} | "
            f"{s['fallback_slots']} | {s['slack_used']['slots']} | "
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


