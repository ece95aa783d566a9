"""The horizon sweep of ``shadowwing bench``: per horizon, the real-time planner's latency,
iterations and quality gap to a run converged on every slot (tol 1e-6, cap 500) on the same
scenario and forecasts; the scaling of one SCA iteration with the horizon; the table."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from planner.mission import run_mission
from planner.scenarios import Scenario
from planner.summary import latency_stats_ms
from planner.types import MissionLog, PlanStatus
from service.bench.common import (
    REFERENCE_MAX_ITER,
    REFERENCE_TOL,
    mission_quality,
    peak_rss_mb,
    relative_gap,
)


def _run(scenario: Scenario, horizon: int, slots: int, max_iter: int | None = None,
         tol: float | None = None) -> tuple[MissionLog, float]:
    t0 = time.perf_counter()
    log = run_mission(scenario, horizon=horizon, slots=slots, max_iter=max_iter, tol=tol)
    return log, time.perf_counter() - t0


def bench_horizon(scenario: Scenario, horizon: int, slots: int, reference: bool,
                  reference_scenario: Scenario | None = None) -> dict[str, Any]:
    """One horizon: the real-time mission, then (optionally) the converged reference."""
    log, wall = _run(scenario, horizon, slots)
    results = log.results
    latency = [r.solve_time_s for r in results]
    solver = [r.solver_time_s for r in results]
    iterations = [r.iterations for r in results]
    total_iter = max(1, sum(iterations))
    warm_it = iterations[1:] or iterations  # slot 0 is the cold start
    quality = mission_quality(log, scenario)
    statuses = {s.value: sum(r.status is s for r in results) for s in PlanStatus}
    entry: dict[str, Any] = {
        "horizon": horizon,
        "slots": len(results),
        "wall_s": wall,
        "latency_ms": latency_stats_ms(latency),
        "sca_iterations": {"median": float(np.median(warm_it)),
                           "mean": float(np.mean(warm_it)), "max": int(max(warm_it))},
        "cold_start": {"latency_ms": 1e3 * latency[0], "iterations": iterations[0],
                       "status": results[0].status.value},
        "per_iteration_ms": 1e3 * sum(latency) / total_iter,
        "solver_ms_per_slot": float(np.median(solver) * 1e3),
        "modelling_ms_per_slot": float(np.median(np.subtract(latency, solver)) * 1e3),
        "solver_fraction": float(sum(solver) / max(sum(latency), 1e-12)),
        "plan_status": statuses,
        "quality": quality,
        "reference": None,
        "peak_rss_mb": peak_rss_mb(),
    }
    if reference:
        ref_sc = reference_scenario or scenario
        ref_log, ref_wall = _run(ref_sc, horizon, slots, max_iter=REFERENCE_MAX_ITER,
                                 tol=REFERENCE_TOL)
        ref_quality = mission_quality(ref_log, ref_sc)
        ref_iter = [r.iterations for r in ref_log.results]
        entry["reference"] = {
            "wall_s": ref_wall,
            "sca_tol": REFERENCE_TOL,
            "sca_max_iter": REFERENCE_MAX_ITER,
            "cap_hit_slots": int(sum(n >= REFERENCE_MAX_ITER for n in ref_iter)),
            "sca_iterations": {"median": float(np.median(ref_iter)), "max": int(max(ref_iter))},
            "quality": ref_quality,
            "gap": {key: relative_gap(quality[key], ref_quality[key])
                    for key in ("objective_J", "energy_used_J", "disguise_m2")},
        }
        entry["peak_rss_mb"] = peak_rss_mb()
    return entry


def scaling_exponent(entries: list[dict[str, Any]]) -> float | None:
    """Least-squares slope of log(per-iteration time) against log(L)."""
    pts = [(e["horizon"], e["per_iteration_ms"]) for e in entries if e["per_iteration_ms"] > 0]
    if len({h for h, _ in pts}) < 2:
        return None
    x = np.log([h for h, _ in pts])
    y = np.log([t for _, t in pts])
    return float(np.polyfit(x, y, 1)[0])


def format_table(report: dict[str, Any]) -> str:
    head = (f"{'L':>5} {'slots':>5} {'med ms':>8} {'p95 ms':>8} {'max ms':>8} {'it/slot':>7} "
            f"{'ms/it':>7} {'solver%':>7} {'obj gap':>9} {'E gap':>9} {'disg gap':>9} "
            f"{'ref s':>7} {'RSS MB':>7}")
    lines = [head]
    for e in report["horizons"]:
        ref = e["reference"]
        gaps = (["{:+.3%}".format(ref["gap"][k]) for k in ("objective_J", "energy_used_J",
                                                            "disguise_m2")]
                if ref else ["-", "-", "-"])
        lines.append(
            f"{e['horizon']:>5} {e['slots']:>5} {e['latency_ms']['median']:>8.1f} "
            f"{e['latency_ms']['p95']:>8.1f} {e['latency_ms']['max']:>8.1f} "
            f"{e['sca_iterations']['mean']:>7.2f} {e['per_iteration_ms']:>7.1f} "
            f"{100 * e['solver_fraction']:>6.0f}% {gaps[0]:>9} {gaps[1]:>9} {gaps[2]:>9} "
            f"{(ref['wall_s'] if ref else float('nan')):>7.1f} {e['peak_rss_mb']:>7.0f}")
    exp = report["scaling_exponent"]
    lines.append("per-iteration time ~ L^" + (f"{exp:.2f}" if exp is not None else "?")
                 + " (least squares over the horizons above)")
    return "\n".join(lines)
