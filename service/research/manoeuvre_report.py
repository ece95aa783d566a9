"""The manoeuvring-target table of docs/manoeuvres.md: planner-only missions per
scenario, forecast and robust band (columns: docs/manoeuvres.md, *What is there*).

    nice -n 19 python -m service.research.manoeuvre_report [--quick] [--only NAME]"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time

import numpy as np

from planner.mission import run_mission
from planner.scenarios import Scenario
from planner.settings import ForecastSettings
from planner.summary import summarize
from planner.types import PlanStatus
from service.scenario_files import load_scenario

MANOEUVRE = ("manoeuvre-corners", "manoeuvre-stop-go", "manoeuvre-reverse")
GENTLE = ("paper-linear", "paper-sinusoid", "paper-random")


def band_figures(position_m: np.ndarray, target_m: np.ndarray, d_min_m: float,
                 d_max_m: float) -> dict[str, float]:
    """In-band share, worst and closest 3-D distance over rows 1..K of a trajectory."""
    dist = np.linalg.norm(np.asarray(position_m)[1:] - np.asarray(target_m)[1:], axis=1)
    inside = (dist >= d_min_m - 1e-6) & (dist <= d_max_m + 1e-6)
    return {"in_band": float(np.mean(inside)), "worst_m": float(np.max(dist)),
            "worst_over_d_max": float(np.max(dist) / d_max_m),
            "closest_m": float(np.min(dist))}


def variant(scenario: Scenario, forecast: str | None = None,
            robust_band: str | None = None, robust_lead_s: float | None = None) -> Scenario:
    planner = scenario.planner
    if robust_band is not None:
        planner = dataclasses.replace(planner, robust_band=robust_band)
    if robust_lead_s is not None:
        planner = dataclasses.replace(planner, robust_lead_s=robust_lead_s)
    fc = scenario.forecast
    if forecast is not None:
        fc = dataclasses.replace(fc, kind=forecast)
    return dataclasses.replace(scenario, planner=planner, forecast=fc)


# the quick-gate IMM of the table: it re-initialises on the first measurement outside
# its gate instead of the fifth (`[forecast] max_outliers`)
QUICK_GATE_MAX_OUTLIERS = 1


def quick_gate(scenario: Scenario) -> Scenario:
    fc = dataclasses.replace(scenario.forecast, max_outliers=QUICK_GATE_MAX_OUTLIERS)
    return dataclasses.replace(scenario, forecast=fc)


def fly(scenario: Scenario) -> dict[str, object]:
    t0 = time.perf_counter()
    log = run_mission(scenario)
    summary = summarize(log, scenario)
    st = scenario.planner
    kind = scenario.forecast.kind.value
    if scenario.forecast.max_outliers != ForecastSettings().max_outliers:
        kind += f" (max_outliers {scenario.forecast.max_outliers})"
    row: dict[str, object] = {"scenario": scenario.name, "forecast": kind,
                              "robust_band": st.robust_band.value}
    row.update(band_figures(log.position_m, log.target_m, st.d_min_m, st.d_max_m))
    row.update({"energy_J": summary["energy_used_J"], "disguise_m2": summary["disguise_m2"],
                "latency_p95_ms": summary["plan_latency_ms"]["p95"],
                "fallbacks": sum(r.status is PlanStatus.FALLBACK for r in log.results),
                # slots whose convex solve failed after a first iterate (that iterate flown)
                "solver_failed": sum(r.status is PlanStatus.SOLVER_FAILED for r in log.results),
                "wall_s": time.perf_counter() - t0})
    return row


def _budget(scenario: Scenario, budget_s: float | None) -> Scenario:
    """The scenario with another per-slot time budget (0: none; None: its own)."""
    if budget_s is None:
        return scenario
    planner = dataclasses.replace(scenario.planner, time_budget_s=budget_s or None)
    return dataclasses.replace(scenario, planner=planner)


# the trail band's lead as measured for docs/manoeuvres.md; contingency uses the file's
TRAIL_LEAD_S = 3.0
# the branch length contingency flies on a gentle scenario (the paper-* files keep 3 s)
GENTLE_CONTINGENCY_LEAD_S = 5.0


def rows(quick: bool = False, only: str | None = None, budget_s: float | None = None):
    """The table's missions: each manoeuvre-* with the perfect forecast, the IMM with
    off, trail and contingency, and the quick-gate IMM (max_outliers 1) with off and
    contingency; each gentle paper-* with off (its own setting) and contingency."""
    for name in MANOEUVRE[:1] if quick else MANOEUVRE:
        if only and name != only:
            continue
        sc = _budget(load_scenario(name), budget_s)
        if quick:
            sc = dataclasses.replace(sc, duration_s=4.0)
        yield fly(variant(sc, forecast="perfect", robust_band="off"))
        yield fly(variant(sc, robust_band="off"))
        if not quick:
            yield fly(variant(sc, robust_band="trail", robust_lead_s=TRAIL_LEAD_S))
        yield fly(variant(sc, robust_band="contingency"))
        for band in ("off", "contingency"):
            yield fly(quick_gate(variant(sc, robust_band=band)))
    for name in () if quick else GENTLE:
        if only and name != only:
            continue
        sc = _budget(load_scenario(name), budget_s)
        yield fly(variant(sc, robust_band="off"))
        yield fly(variant(sc, robust_band="contingency",
                          robust_lead_s=GENTLE_CONTINGENCY_LEAD_S))


def markdown(row: dict[str, object]) -> str:
    return (f"| {row['scenario']} | {row['forecast']} | {row['robust_band']} | "
            f"{100 * row['in_band']:.1f} % | {row['worst_m']:.1f} m "
            f"({row['worst_over_d_max']:.2f} d_max) | {row['closest_m']:.1f} m | "
            f"{row['energy_J']:.0f} | {row['disguise_m2']:.4g} | "
            f"{row['latency_p95_ms']:.0f} | {row['fallbacks']} |")


# the manoeuvre bar (docs/manoeuvres.md): in band in this share of the slots, and
# never further than this many d_max from the true target
BAR_IN_BAND = 0.98
BAR_WORST_OVER_D_MAX = 1.2


def seed_spread(name: str, seeds: int, budget_s: float | None = None,
                sca_max_iter: int | None = None) -> dict[str, object]:
    """One built-in as shipped (its own forecast and robust band; ``sca_max_iter``: SCA
    iterations per slot instead of its own) over forecast seeds 0..seeds-1: the per-seed
    rows, their mean / worst, and the bar's verdict (every seed must meet it)."""
    base = _budget(load_scenario(name), budget_s)
    if sca_max_iter is not None:
        base = dataclasses.replace(base, planner=dataclasses.replace(
            base.planner, sca_max_iter=int(sca_max_iter)))
    per_seed = [fly(dataclasses.replace(base, seed=seed)) for seed in range(seeds)]
    in_band = [float(r["in_band"]) for r in per_seed]
    worst = [float(r["worst_over_d_max"]) for r in per_seed]
    meets = min(in_band) >= BAR_IN_BAND and max(worst) <= BAR_WORST_OVER_D_MAX
    return {"scenario": name, "forecast": base.forecast.kind.value,
            "robust_band": base.planner.robust_band.value, "seeds": seeds,
            "in_band_mean": float(np.mean(in_band)), "in_band_min": min(in_band),
            "worst_over_d_max_max": max(worst),
            "closest_m_min": min(float(r["closest_m"]) for r in per_seed),
            "energy_J_mean": float(np.mean([r["energy_J"] for r in per_seed])),
            "disguise_m2_mean": float(np.mean([r["disguise_m2"] for r in per_seed])),
            "sca_max_iter": base.planner.sca_max_iter,
            "failed_slots": [int(r.get("fallbacks", 0)) + int(r.get("solver_failed", 0))
                             for r in per_seed],
            "bar": "met" if meets else "not met", "per_seed": per_seed}


def seed_markdown(row: dict[str, object]) -> str:
    seeds = ", ".join(f"{100 * r['in_band']:.1f}" for r in row["per_seed"])
    return (f"| {row['scenario']} | {row['forecast']}, {row['robust_band']} | {row['seeds']} | "
            f"{100 * row['in_band_mean']:.1f} % ({seeds}) | "
            f"{100 * row['in_band_min']:.1f} % | {row['worst_over_d_max_max']:.2f} d_max | "
            f"{row['closest_m_min']:.1f} m | {row['energy_J_mean']:.0f} | "
            f"{row['disguise_m2_mean']:.4g} | "
            f"{', '.join(str(n) for n in row.get('failed_slots', []))} | {row['bar']} |")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="one short mission per band")
    parser.add_argument("--json", help="also write the rows to this file")
    parser.add_argument("--only", choices=MANOEUVRE + GENTLE,
                        help="only this scenario's rows")
    parser.add_argument("--time-budget", type=float, metavar="S",
                        help="per-slot planning budget for every row, s (0 = no deadline: "
                        "the same plans whatever the machine's load); default: each "
                        "scenario's own")
    parser.add_argument("--seeds", type=int, metavar="N",
                        help="instead of the table: each manoeuvre built-in as shipped over "
                        "forecast seeds 0..N-1, with the bar's verdict")
    parser.add_argument("--sca-max-iter", type=int, metavar="N",
                        help="with --seeds: N SCA iterations per slot instead of the "
                        "built-in's own")
    args = parser.parse_args(argv)
    if args.sca_max_iter is not None and args.seeds is None:
        parser.error("--sca-max-iter goes with --seeds")
    if args.seeds is not None:
        if args.seeds < 1:
            parser.error("--seeds must be >= 1")
        if args.only and args.only not in MANOEUVRE:
            parser.error(f"--seeds flies the manoeuvre built-ins only, not {args.only}")
        if args.sca_max_iter is not None and args.sca_max_iter < 1:
            parser.error("--sca-max-iter must be >= 1")
        print("| built-in | forecast, band | seeds | in band, mean (per seed) | in band, "
              "worst seed | worst distance | closest | energy, J (mean) | disguise, m^2 "
              "(mean) | failed or fallback slots per seed | bar (>= "
              f"{100 * BAR_IN_BAND:.0f} %, <= {BAR_WORST_OVER_D_MAX} d_max, every seed) |")
        print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
        out = []
        for name in MANOEUVRE:
            if args.only and name != args.only:
                continue
            out.append(seed_spread(name, args.seeds, args.time_budget, args.sca_max_iter))
            print(seed_markdown(out[-1]), flush=True)
        if args.json:
            with open(args.json, "w", encoding="utf-8") as fh:
                json.dump(out, fh, indent=1)
        return 0
    print("| scenario | forecast | robust band | in band | worst distance | closest | "
          "energy, J | disguise, m^2 | plan p95, ms | fallbacks |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    out = []
    for row in rows(args.quick, args.only, args.time_budget):
        out.append(row)
        print(markdown(row), flush=True)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(out, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
