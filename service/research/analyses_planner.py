"""The experiments on the planner's own choices (Figs. 4-8, 11-12, 14-18): SCA
convergence, horizon, disguise weights, offline against online. Each analysis takes the
scored missions of its experiment and returns (results, figures, claims)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from planner.mission import closed_loop
from planner.mpc import MpcPlanner
from planner.types import PlanStatus
from service.research import plots
from service.research.catalogue import OFFLINE_MAX_ITER, OFFLINE_TOL, SETUPS, MissionSpec, Sizes
from service.research.metrics import (
    Flown,
    path_distance_m,
    plan_revision,
    setup_rows,
)
from service.research.report import binding_text, fmt, mean_std, pct
from service.research.verdicts import (
    Claim,
    closeness_verdict,
    convergence_verdict,
    iterations_to_within,
    online_offline_verdict,
    settle_slot,
    trend_verdict,
    verdict_of,
)

# Replaying a slot's SCA iteration by iteration (Fig. 4): up to this many iterations.
REPLAY_MAX_ITER = 60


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
        f"{pct(stats.get('cap_fraction', 0.0))} stop at the cap unconverged, "
        f"{pct(stats.get('within_fraction', 0.0))} converge within 10; within 1 % of their "
        f"own final objective after median "
        f"{fmt(float(np.median(to_1pct)) if to_1pct else None)} iterations. Replayed to "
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
        s_verdict = verdict_of(settle <= 5, partly=settle <= 10)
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
                f"{k}: {fmt(v)} J" for k, v in sorted(obj_by_cap.items()))
            + f"; path {cap} vs {top} iterations: mean "
            f"{fmt(path_distance_m(run.log, capped[f'cap {top}'].log), 2)} m apart",
            closeness_verdict(obj_by_cap[cap], obj_by_cap[top]),
            f"rule: the {cap}-iteration mission's objective within 5 % (agree) / 15 % "
            f"(partly) of the {top}-iteration one's", "as configured, 1 seed"))
    return data, figs, claims


def _horizon(runs: dict[str, Flown], plan: Sizes):
    claims: list[Claim] = []
    figs: dict[str, Any] = {}
    data: dict[str, Any] = {}
    for setup in SETUPS:
        rows = setup_rows(runs, setup)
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
            "; ".join(f"{lab}: energy {fmt(x)} J ({fmt(y)} J net of the mechanical energy "
                      f"left), disguise {fmt(z)} m^2, objective {fmt(w)} J"
                      for lab, x, y, z, w in zip(labels, e, ea, d, o, strict=True)),
            verdict_of(energy_down and disguise_up, partly=energy_down or disguise_up),
            f"rule: agree if both energies fall and the disguise rises from the shortest to "
            f"the longest horizon. The objective {trend} with L; {binding_text(rows.values())}",
            f"{setup}, 1 seed"))
        if setup == SETUPS[0] and len(flown) == 3:
            short, long = flown[labels[0]], flown[labels[-1]]
            figs["fig07_planned_paths"] = plots.planned_paths(
                {labels[0]: short.log, labels[-1]: long.log},
                "Planned L-step paths at every 10th slot (Fig. 7)")
            rev = {lab: plan_revision(flown[lab].log) for lab in (labels[0], labels[-1])}
            parts, refined = [], []
            for lab, r in rev.items():
                n = max(len(r) // 5, 1)
                early, late = float(np.mean(r[:n])), float(np.mean(r[-n:]))
                parts.append(f"{lab}: plan revision {fmt(early, 2)} m in the first fifth of "
                             f"the slots, {fmt(late, 2)} m in the last")
                refined.append(late < early)
            claims.append(Claim(
                "Fig. 7", "the planned trajectory is progressively refined over time",
                "; ".join(parts), verdict_of(all(refined), partly=any(refined)),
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
        by = setup_rows(runs, setup)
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
            ", ".join(f"{k} {fmt(r['energy_J'])} J (net {fmt(r['energy_adjusted_J'])} J)"
                      for k, r in by.items()),
            verdict_of(nd_lowest), "rule: ND lowest in energy and in energy net of the "
            f"mechanical energy left; {binding_text(by.values())}", f"{setup}, 1 seed"))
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
                fmt(v, 1) for v in [*amp, nd_amp]) + " m^2; altitude reversals per 10 s: "
            + ", ".join(fmt(v, 1) for v in [*freq, nd_freq])
            + f"; the (0, 1) and ND paths are {fmt(same, 2)} m apart on average",
            trend_verdict(amp, freq, nd_amp, nd_freq),
            "rule: agree if amplitude and frequency both rise with mu2 and (0, 1) exceeds ND "
            "in both; disagree if neither rises or ND exceeds (0, 1) in both. Why (0, 1) "
            f"flies like ND: with mu1 = 0 only dz^2 counts; one slot's steepest climb at "
            f"{speed:g} m/s ({fmt(dz, 2)} m) earns {fmt(reward, 2)} J of objective but "
            f"costs {fmt(climb)} J of m g dz, so vertical weaving never pays",
            f"{setup}, 1 seed"))
        dev_v = path_distance_m(flown["(0, 1)"].log, flown["No Disguise"].log)
        dev_h = path_distance_m(flown["(1, 0)"].log, flown["No Disguise"].log)
        claims.append(Claim(
            "Fig. 11", "the disguise is more susceptible to the elevation than to the "
            "horizontal separation",
            f"mean distance from the ND path: (0, 1) {fmt(dev_v, 2)} m, (1, 0) "
            f"{fmt(dev_h, 2)} m",
            verdict_of(dev_v > dev_h), "rule: agree if weighting only the elevation moves the "
            "path further from ND than weighting only the horizontal separation",
            f"{setup}, 1 seed"))
        h_beats_v = by["(1, 0)"]["objective_own_mu_J"] < by["(0, 1)"]["objective_own_mu_J"]
        claims.append(Claim(
            "Fig. 12", "(mu1, mu2) = (1, 0) suppresses the objective more than (0, 1): "
            "keeping horizontal separation pays more than varying height",
            f"objective (own weights): (1,0) {fmt(by['(1, 0)']['objective_own_mu_J'])} J, "
            f"(0,1) {fmt(by['(0, 1)']['objective_own_mu_J'])} J",
            verdict_of(h_beats_v), f"the horizontal term reaches d_max^2 = {st.d_max_m**2:g} "
            f"m^2 per slot, the vertical one at most ({fmt(dz, 2)} m)^2 = {fmt(dz**2, 2)} "
            "m^2 per slot", f"{setup}, 1 seed"))
    return data, figs, claims


def _offline(runs: dict[str, Flown], plan: Sizes):
    claims: list[Claim] = []
    figs: dict[str, Any] = {}
    data: dict[str, Any] = {}
    bars: dict[str, dict[str, float]] = {}
    for setup in SETUPS:
        rows = setup_rows(runs, setup)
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
            f"objective (mu = (0.4, 0.6)): online {mean_std(on_obj)} J ({len(online)} "
            f"seed(s)) vs offline {fmt(off['objective_paper_mu_J'])} J; energy net of the "
            f"mechanical energy left {mean_std(on_e)} vs {fmt(off['energy_adjusted_J'])} J; "
            f"disguise {mean_std(on_d)} vs {fmt(off['disguise_paper_mu_m2'])} m^2; offline "
            f"distance {fmt(off['dist3d_min_m'], 2)}..{fmt(off['dist3d_max_m'], 2)} m; "
            f"offline with and without disguise fly {fmt(same, 2)} m apart",
            verdict,
            "rule: online_offline_verdict (offline better beyond the online seeds' spread, "
            "gap <= 15 %, energy and disguise in the stated direction). The offline plan: "
            f"{offline_plan.iterations} SCA iterations ({offline_plan.status.value}), reserve "
            f"penalty {pct(off['plan_terms']['penalty_share'])} of its objective, band slack "
            f"{fmt(offline_plan.slack_dist_m, 2)} m (the elastic band: the offline plan has "
            "no forecast margin, so it rides on d_min / d_max and the penalised slack lets "
            "it cross them by centimetres); online: "
            + binding_text(online), f"{setup}, {len(online)} seed(s)"))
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
            verdict_of(within30 and faster, partly=within30 or faster),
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
                f"{n}: {fmt(g, 2)} m" for n, g in gaps.items()),
            "not tested" if first is None and max(gaps) < 20 else verdict_of(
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
            f"behind the target {pct(sh['behind_fraction_first_half'])} of the first half, "
            f"{pct(sh['behind_fraction_second_half'])} of the second; left of it "
            f"{pct(sh['left_fraction'])}; heading change offline "
            f"{fmt(sh['heading_change_deg'])} deg vs online {fmt(shn['heading_change_deg'])}",
            verdict_of(n_ok == 3, partly=n_ok > 0),
            "rule: behind > 50 % in the first half and < 50 % in the second, >= 90 % on one "
            "side, less heading change than online", "as configured (the rotary wing's "
            "harvest exceeds its power: the reserve does not bind), 1 seed"))
    return data, figs, claims


ANALYSES = {"convergence": _convergence, "horizon": _horizon, "weights": _weights,
            "offline": _offline}
