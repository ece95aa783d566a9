"""How late the forecast learns of a manoeuvre: the IMM's outlier gate on the
manoeuvre-* built-ins, forecaster only (docs/manoeuvres.md, *The forecast's delay*).

    python -m service.research.forecast_delay [--json FILE]"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math

import numpy as np

from planner.forecast_spread import trusted_slots
from planner.predictor import FilterTuning, TargetForecaster
from planner.targets import TargetTrajectory
from service.scenario_files import load_scenario

SCENARIOS = ("manoeuvre-corners", "manoeuvre-reverse", "manoeuvre-stop-go")
GATES = (("5 alone", 5, 0), ("5, confirm 2 (default)", 5, 2), ("1", 1, 0))
LEADS = (1, 5, 10)
ERROR_M = 2.0  # a lead-1 error above this counts as a slot the forecast got wrong
VELOCITY_TOL_M_S = 2.0  # the forecast "knows" a manoeuvre once its velocity is this close
JUMP_M_S = 3.0  # a true velocity change of more than this within one slot is a manoeuvre
HOVER_M_S = 1.0  # below this the target hovers (planner/contingency.py HOVER_SPEED_M_S)
DELAY_SEEDS = (0, 1, 2)
# (label, stated velocity sigma m/s, drawn velocity noise m/s); None: positions only.
# The demo's sim publishes the exact velocity and the daemon states 1 m/s for it.
VELOCITY_CASES = (("positions only", None, None),
                  ("+ velocity, stated 1 m/s, exact (the demo's track)", 1.0, 0.0),
                  ("+ velocity, stated 1 m/s, noise 1 m/s", 1.0, 1.0))
VELOCITY_SCENARIOS = (*SCENARIOS, "demo-sinusoid")


def measure(name: str, max_outliers: int, confirm: int, seed: int = 0) -> dict:
    sc = load_scenario(name)
    dt, slots = sc.planner.slot_s, sc.slots
    trajectory = TargetTrajectory(sc.target, sc.duration_s + 60.0)
    fc = TargetForecaster(sc.forecast, trajectory, seed,
                          FilterTuning(max_outliers=max_outliers, confirm_outliers=confirm))
    worst = {lead: 0.0 for lead in LEADS}
    wrong = 0
    for k in range(slots):
        t = k * dt
        f = fc.forecast(t, dt, max(LEADS))
        truth = np.asarray(trajectory.position_m(t + dt * np.arange(1, max(LEADS) + 1)))
        err = np.linalg.norm(f.position_m - truth.reshape(-1, 3), axis=1)
        for lead in LEADS:
            worst[lead] = max(worst[lead], float(err[lead - 1]))
        wrong += int(err[0] > ERROR_M)
    return {"scenario": name, "max_outliers": max_outliers, "confirm_outliers": confirm,
            "slots": slots, "slots_lead1_over_2m": wrong,
            "worst_m": {str(lead): round(worst[lead], 1) for lead in LEADS}}


def velocity_delays(name: str, seed: int, velocity_sigma_m_s: float | None = None,
                    velocity_noise_m_s: float | None = None,
                    errors: dict | None = None) -> list[dict]:
    """Each manoeuvre of the built-in's target path (kind, time) and the delay until the
    forecast's velocity is within VELOCITY_TOL_M_S of the truth (None: not within 6 s).
    A scenario whose forecast is not a filter is forecast by the IMM. ``errors``, when
    given, receives the forecast's position error per slot at each lead of LEADS."""
    sc = load_scenario(name)
    dt, slots = sc.planner.slot_s, sc.slots
    trajectory = TargetTrajectory(sc.target, sc.duration_s + 60.0)
    settings = sc.forecast
    if settings.kind not in ("imm", "cv-kalman"):
        settings = dataclasses.replace(settings, kind="imm")
    fc = TargetForecaster(settings, trajectory, seed,
                          FilterTuning(max_outliers=settings.max_outliers,
                                       confirm_outliers=settings.confirm_outliers),
                          velocity_sigma_m_s=velocity_sigma_m_s,
                          velocity_noise_m_s=velocity_noise_m_s)
    t = dt * np.arange(slots)
    h = 5e-4  # the velocity just after each slot's start (a difference over [t, t + 2h]):
    # a centred one averages the two sides of a corner and misnames stops and reversals
    v_true = np.asarray(trajectory.velocity_m_s(t + h, dt=h))[:, :2]
    v_fc = np.empty_like(v_true)
    lead_err = {lead: [] for lead in LEADS}
    for k, tk in enumerate(t):
        b = fc.forecast(float(tk), dt, max(LEADS)).position_m
        v_fc[k] = (b[1, :2] - b[0, :2]) / dt
        truth = np.asarray(trajectory.position_m(tk + dt * np.arange(1, max(LEADS) + 1)))
        err = np.linalg.norm(b - truth.reshape(-1, 3), axis=1)
        for lead in LEADS:
            lead_err[lead].append(float(err[lead - 1]))
    if errors is not None:
        errors.update(lead_err)
    out = []
    jump = np.r_[False, np.linalg.norm(np.diff(v_true, axis=0), axis=1) > JUMP_M_S]
    for k in range(1, slots):
        if not jump[k] or jump[k - 1]:  # a manoeuvre spread over two slots counts once
            continue
        kind = ("set-off" if np.linalg.norm(v_true[k - 1]) < HOVER_M_S else
                "stop" if np.linalg.norm(v_true[k]) < HOVER_M_S else "turn")
        known = next((j for j in range(k, min(k + int(6.0 / dt), slots))
                      if np.linalg.norm(v_fc[j] - v_true[j]) < VELOCITY_TOL_M_S), None)
        out.append({"kind": kind, "t_s": round(float(t[k]), 1),
                    "delay_s": None if known is None else round((known - k) * dt, 1)})
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", help="also write the rows to this file")
    args = parser.parse_args(argv)
    rows = []
    print("| built-in | gate (max_outliers) | slots with lead-1 error > 2 m | "
          "worst error at lead 1 / 5 / 10 slots |")
    print("| --- | --- | --- | --- |")
    for name in SCENARIOS:
        for label, n, confirm in GATES:
            r = measure(name, n, confirm)
            rows.append(r)
            w = r["worst_m"]
            print(f"| {name.removeprefix('manoeuvre-')} | {label} | "
                  f"{r['slots_lead1_over_2m']} of {r['slots']} | "
                  f"{w['1']} / {w['5']} / {w['10']} m |")
    print()
    print(f"| built-in | manoeuvre | manoeuvres (seeds {DELAY_SEEDS[0]}-{DELAY_SEEDS[-1]}) | "
          f"delay until the forecast velocity is within {VELOCITY_TOL_M_S:g} m/s, s |")
    print("| --- | --- | --- | --- |")
    delays = []
    for name in SCENARIOS:
        found = [m for seed in DELAY_SEEDS for m in velocity_delays(name, seed)]
        delays.append({"scenario": name, "manoeuvres": found})
        for kind in ("turn", "stop", "set-off"):
            d = [m["delay_s"] for m in found if m["kind"] == kind]
            if not d:
                continue
            known = [x for x in d if x is not None]
            span = f"{min(known)}-{max(known)}" if known else "-"
            late = len(d) - len(known)
            print(f"| {name.removeprefix('manoeuvre-')} | {kind} | {len(d)} | {span}"
                  + (f" ({late} not within 6 s)" if late else "") + " |")
    print()
    vel_rows = velocity_table()
    print()
    trust_rows = trust_table()
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({"gates": rows, "delays": delays, "velocity": vel_rows,
                       "trust": trust_rows}, fh, indent=1)
    return 0 if all(math.isfinite(v) for r in rows for v in r["worst_m"].values()) else 1


def velocity_table() -> list[dict]:
    """The delay and the forecast error with and without the track's velocity (printed
    as a markdown table; the rows returned)."""
    print(f"| built-in | track | manoeuvres (seeds {DELAY_SEEDS[0]}-{DELAY_SEEDS[-1]}) | "
          "delay, s: span (median) | error at lead 1 / 10 slots, m: mean (worst) |")
    print("| --- | --- | --- | --- | --- |")
    out = []
    for name in VELOCITY_SCENARIOS:
        for label, sigma, noise in VELOCITY_CASES:
            found, err1, err10 = [], [], []
            for seed in DELAY_SEEDS:
                errors: dict = {}
                found += velocity_delays(name, seed, sigma, noise, errors)
                err1 += errors[1]
                err10 += errors[10]
            d = [m["delay_s"] for m in found if m["delay_s"] is not None]
            late = len(found) - len(d)
            span = (f"{min(d)}-{max(d)} ({float(np.median(d)):.1f})" if d else "-") + (
                f", {late} not within 6 s" if late else "")
            row = {"scenario": name, "track": label, "manoeuvres": len(found),
                   "delay_s": d, "not_known": late,
                   "lead1_mean_m": float(np.mean(err1)), "lead1_worst_m": float(np.max(err1)),
                   "lead10_mean_m": float(np.mean(err10)),
                   "lead10_worst_m": float(np.max(err10))}
            out.append(row)
            print(f"| {name.removeprefix('manoeuvre-')} | {label} | {len(found)} | {span} | "
                  f"{row['lead1_mean_m']:.2f} ({row['lead1_worst_m']:.1f}) / "
                  f"{row['lead10_mean_m']:.2f} ({row['lead10_worst_m']:.1f}) |")
    return out


TRUST_SCENARIOS = ("demo", "demo-sinusoid", "manoeuvre-corners")
TRUST_SIGMAS = 2.0  # the planner's margin_sigmas default


def trust(name: str, kind: str, seed: int = 0, horizon: int = 100) -> dict:
    """How far the forecast is right against half the band's width (the slack of a
    monitor at mid-band), and how far ``trusted_slots`` (the TRUST_SIGMAS spread within
    that tolerance) says it is: the daemon's track (exact velocity, stated 1 m/s)."""
    sc = load_scenario(name)
    dt = sc.planner.slot_s
    tol = 0.5 * (sc.planner.d_max_m - sc.planner.d_min_m)
    trajectory = TargetTrajectory(sc.target, sc.duration_s + 60.0)
    settings = dataclasses.replace(sc.forecast, kind=kind)
    fc = TargetForecaster(settings, trajectory, seed,
                          FilterTuning(max_outliers=settings.max_outliers,
                                       confirm_outliers=settings.confirm_outliers),
                          velocity_sigma_m_s=1.0, velocity_noise_m_s=0.0)
    right, trusted, wrong_in, n_in, wrong_out, n_out = [], [], 0, 0, 0, 0
    far_fc, far_turn = [], []  # errors at leads 25, 50 and the horizon's end
    for k in range(10, min(sc.slots, 300)):
        f = fc.forecast(k * dt, dt, horizon)
        err = np.linalg.norm((np.asarray(trajectory.position_m(f.t_s)) - f.position_m)[:, :2],
                             axis=1)
        err_turn = np.linalg.norm((np.asarray(trajectory.position_m(f.t_s))
                                   - f.turn_mean_m)[:, :2], axis=1)
        far_fc.append(err[[24, 49, horizon - 1]])
        far_turn.append(err_turn[[24, 49, horizon - 1]])
        over = np.nonzero(err > tol)[0]
        right.append(int(over[0]) if over.size else horizon)
        n = trusted_slots(f, tol, TRUST_SIGMAS)
        trusted.append(n)
        wrong_in += int(np.sum(err[:n] > tol))
        n_in += n
        wrong_out += int(np.sum(err[n:] > tol))
        n_out += horizon - n
    return {"scenario": name, "kind": kind, "tolerance_m": tol,
            "right_s_median": float(np.median(right)) * dt,
            "trusted_s_median": float(np.median(trusted)) * dt,
            "trusted_s_p10": float(np.percentile(trusted, 10)) * dt,
            "wrong_within": wrong_in / max(n_in, 1), "wrong_beyond": wrong_out / max(n_out, 1),
            "error_m_leads_25_50_end": [float(x) for x in np.mean(far_fc, axis=0)],
            "turn_mean_error_m_leads_25_50_end": [float(x) for x in np.mean(far_turn, axis=0)]}


def trust_table() -> list[dict]:
    print(f"| scenario | filter | tolerance (half the band) | forecast right for, s (median) "
          f"| trusted ({TRUST_SIGMAS:g} sigma spread within it), s: median (p10) | "
          "leads wrong within the trusted span | leads wrong beyond it | mean error at "
          "5 / 10 / 20 s, m: forecast (turn-averaged mean) |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    out = []
    for name in TRUST_SCENARIOS:
        for kind in ("cv-kalman", "imm"):
            r = trust(name, kind)
            out.append(r)
            print(f"| {name} | {kind} | {r['tolerance_m']:g} m | {r['right_s_median']:.1f} | "
                  f"{r['trusted_s_median']:.1f} ({r['trusted_s_p10']:.1f}) | "
                  f"{100 * r['wrong_within']:.1f} % | {100 * r['wrong_beyond']:.1f} % | "
                  + " / ".join(f"{a:.1f} ({b:.1f})" for a, b in zip(
                      r["error_m_leads_25_50_end"], r["turn_mean_error_m_leads_25_50_end"],
                      strict=True)) + " |")
    return out


if __name__ == "__main__":
    raise SystemExit(main())
