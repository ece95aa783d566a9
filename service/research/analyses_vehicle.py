"""The experiments on the target, the airframe and the battery (Figs. 9-10, 13, 18-22,
and the manoeuvring targets). Each analysis takes the scored missions of its experiment
and returns (results, figures, claims)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from planner.mission import cheapest_tailing_power_w
from planner.power import level_flight_power_w, rotary_level_power_w
from service.research import plots
from service.research.catalogue import MANOEUVRE_FULL_S, SETUPS, Sizes
from service.research.metrics import Flown, mission_row
from service.research.report import fmt, pct
from service.research.verdicts import Claim, plateau_verdict, verdict_of


def _estimation(runs: dict[str, Flown], plan: Sizes):
    by = {lab: mission_row(f) for lab, f in runs.items()}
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
        "; ".join(f"{lab}: heading change {fmt(r['shape']['heading_change_deg'])} deg, "
                  f"sum dz^2 {fmt(r['disguise_vertical_m2'], 1)} m^2, slack slots "
                  f"{r['slack_slots']}" for lab, r in by.items()),
        verdict_of(all(more_vertical) and all(fewer_turns),
                 partly=any(more_vertical) or any(fewer_turns)),
        "the forecast error enters through the tightened distance band (margin) and the "
        "elastic slack; we compare with the same mission under a constant-sigma forecast. "
        "One seed per mission: a single noise draw, not beyond a spread",
        "as configured, 1 seed")]
    return by, figs, claims


def _airframe(runs: dict[str, Flown], plan: Sizes):
    fw, rw = mission_row(runs["fixed-wing"]), mission_row(runs["rotary-wing"])
    figs = {"fig18_rotary_trajectories": plots.trajectory_3d(
        {"fixed-wing": runs["fixed-wing"].log, "rotary-wing": runs["rotary-wing"].log},
        "Fixed- vs rotary-wing monitor (Figs. 16, 18)")}
    far = rw["shape"]["horizontal_dist_mean_m"] > fw["shape"]["horizontal_dist_mean_m"]
    flat = rw["shape"]["altitude_range_m"] < fw["shape"]["altitude_range_m"]
    claims = [Claim(
        "Fig. 18", "the rotary-wing monitor keeps a larger horizontal distance, behind the "
        "target, and hardly changes altitude compared with the fixed wing",
        f"mean horizontal distance: rotary {fmt(rw['shape']['horizontal_dist_mean_m'], 1)} m "
        f"vs fixed {fmt(fw['shape']['horizontal_dist_mean_m'], 1)} m; altitude range "
        f"{fmt(rw['shape']['altitude_range_m'], 2)} vs {fmt(fw['shape']['altitude_range_m'], 2)}"
        f" m; rotary behind the target {100 * rw['shape']['behind_fraction']:.0f} % of the time",
        verdict_of(far and flat, partly=far or flat),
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
        r = mission_row(f)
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
              f"{fmt(min(fw_e))}..{fmt(max(fw_e))} J, rotary {fmt(min(rw_e))}.."
              f"{fmt(max(rw_e))} J; {fw_neg}/{n} fixed-wing runs drain the battery below "
              f"zero (lowest {fmt(fw_min)} J; the planner-only mission flies on)",
              verdict_of(fw_cheaper == n, partly=fw_cheaper > 0),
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
            f"{fmt(info.get('energy_spread_past_J'))} J; energy vs disguise "
            f"{'monotone' if info['monotone'] else 'not monotone'}" + nb_text,
            verdict, "rule: plateau_verdict (energy spread within 2 % of the mean among the "
            "points at or past the threshold, at least 2 points)",
            "as configured" + (" and reserve non-binding" if nb else "")))
    claims.append(Claim(
        "Fig. 19", "the rotary wing scores slightly higher in disguise",
        f"rotary more disguise at {rw_more_disguise}/{n} weights; disguise fixed "
        f"{fmt(min(fw_d))}..{fmt(max(fw_d))} m^2, rotary {fmt(min(rw_d))}.."
        f"{fmt(max(rw_d))} m^2",
        verdict_of(rw_more_disguise == n, partly=rw_more_disguise > 0),
        "rule: more disguise at every weight (agree), at some (partly)",
        "as configured, 1 seed per weight"))
    return data, figs, claims


def _targets(runs: dict[str, Flown], plan: Sizes):
    rows = {lab: mission_row(f) for lab, f in runs.items()}
    figs = {}
    for name, fig_no in (("paper-sinusoid", "20"), ("paper-random", "21")):
        logs = {f.spec.airframe: f.log for f in runs.values() if f.spec.scenario.name == name}
        figs[f"fig{fig_no}_{name.split('-')[1]}_trajectories"] = plots.trajectory_3d(
            logs, f"{name}: fixed- and rotary-wing monitors (Fig. {fig_no})")
    in_band = [r["violations"]["dist_m"] <= 0.5 for r in rows.values()]
    claims = [Claim(
        "Figs. 20-21", "the monitors keep a good disguise under sinusoidal and random target "
        "paths",
        "; ".join(f"{k}: distance {fmt(r['dist3d_min_m'], 1)}..{fmt(r['dist3d_max_m'], 1)} m,"
                  f" disguise {fmt(r['disguise_paper_mu_m2'])} m^2, fallbacks "
                  f"{r['fallback_slots']}" for k, r in rows.items()),
        verdict_of(all(in_band), partly=any(in_band)),
        "'good disguise' is not quantified in the paper; we check the monitor stays in the "
        "distance band (within 0.5 m) on the true target", "as configured, 1 seed")]
    return rows, figs, claims


def _battery(runs: dict[str, Flown], plan: Sizes):
    short_f, long_f = runs["30s"], runs["90s"]
    short, long = mission_row(short_f), mission_row(long_f)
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
            f"T = {duration:g} s: battery min {fmt(s['battery_min_J'])} J vs reserve "
            f"{fmt(reserve)} J (shortfall {fmt(s['reserve_violation_J'])} J); mean "
            f"propulsion {fmt(mean_w, 0)} W ({fmt(early_w)} W in the first "
            f"{k10 * run.log.slot_s:g} s, {fmt(rest_w)} W after), harvest {fmt(harvest_w)} W",
            verdict_of(kept) if duration >= paper_t else "not tested",
            f"the budget above the reserve is {fmt(budget_w)} W with the harvest of (5); the "
            f"cheapest steady flight that keeps the band costs about {fmt(cheap_w)} W "
            f"({how}); {'it fits' if cheap_w <= budget_w else 'it does not fit'} the budget"
            + short_note, "as configured, 1 seed"))
        close = math.isfinite(endurance) and abs(endurance - empty_claim) <= 0.25 * empty_claim
        claims.append(Claim(
            fig, f"without harvesting the battery supports only ~{empty_claim:g} s of flight",
            f"E0 = {fmt(s['battery_start_J'])} J lasts {fmt(endurance, 1)} s without "
            "harvesting" + ("" if empty_s is not None else " (extrapolated at the mean power)"),
            verdict_of(close) if duration >= paper_t else "not tested",
            f"we read 'support' as using up all of E0 (model-notes item 7); E0 over the "
            f"flown mean power {fmt(mean_w)} W is {fmt(s['battery_start_J'] / mean_w, 1)} s; "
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
        f"mean offset (east, north): first half ({fmt(first[0], 1)}, {fmt(first[1], 1)}) m, "
        f"second half ({fmt(second[0], 1)}, {fmt(second[1], 1)}) m; distance "
        f"{fmt(short['dist3d_min_m'], 1)}..{fmt(short['dist3d_max_m'], 1)} m",
        verdict_of(nw and se and in_band, partly=in_band or (nw and se)),
        "rule: the mean offset's quadrant in each half, and the band within 0.5 m",
        f"as configured, L = {short['horizon']}, 1 seed"))
    return data, figs, claims


def _manoeuvres(runs: dict[str, Flown], plan: Sizes):
    rows = {}
    for lab, f in runs.items():
        st = f.spec.scenario.planner
        dist = np.linalg.norm(f.log.position_m[1:] - f.log.target_m[1:], axis=1)
        row = mission_row(f)
        row["in_band_share"] = float(np.mean((dist >= st.d_min_m - 1e-6)
                                             & (dist <= st.d_max_m + 1e-6)))
        row["worst_over_d_max"] = float(np.max(dist) / st.d_max_m)
        rows[lab] = row
    ok = [r["in_band_share"] >= 0.98 and r["worst_over_d_max"] <= 1.2 for r in rows.values()]
    flown_s = min((f.log.slots * f.log.slot_s for f in runs.values()), default=0.0)
    claims = [Claim(
        "manoeuvres", "(not the paper's) with the IMM forecast the monitor keeps the band in "
        ">= 98 % of the slots and within 1.2 d_max of a target with sharp corners, stops "
        "and reversals",
        "; ".join(f"{k}: in band {pct(r['in_band_share'])}, worst "
                  f"{fmt(r['worst_over_d_max'], 2)} d_max, energy {fmt(r['energy_J'])} J, "
                  f"disguise {fmt(r['disguise_own_mu_m2'])} m^2" for k, r in rows.items()),
        verdict_of(all(ok), partly=any(ok)) if flown_s >= MANOEUVRE_FULL_S else "not tested",
        "rule: both bounds on every manoeuvre-* built-in (docs/manoeuvres.md); not tested "
        f"when shorter than {MANOEUVRE_FULL_S:g} s (not every manoeuvre flown)",
        "as configured (robust band, horizon" + (
            f"; horizon cut to L = {plan.manoeuvre_horizon}" if plan.manoeuvre_horizon
            else "") + f"), T = {flown_s:g} s, 1 seed")]
    return rows, {}, claims


ANALYSES = {"estimation": _estimation, "airframe": _airframe, "pareto": _pareto,
            "targets": _targets, "battery": _battery, "manoeuvres": _manoeuvres}
