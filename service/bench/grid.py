"""The graded-grid comparison: the scenario flown by the uniform, graded and graded-coarse
real-time planners and the reference (GRID_PLANNERS); whole missions over seeds, per-slot
latency of the planners side by side, and the markdown table of the mission results."""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np

from planner.mission import closed_loop, run_mission
from planner.mpc import MpcPlanner
from planner.scenarios import Scenario
from planner.summary import latency_stats_ms
from planner.types import MissionLog, PlanStatus
from service.bench.common import mission_quality, realtime_scenario, relative_gap
from service.scenario_files import load_scenario

GRID_PLANNERS = ("uniform", "graded", "graded-coarse", "reference")


def grid_planner(scenario: Scenario, planner: str, reference_iter: int = 15,
                 reference_tol: float = 1e-4, budget: bool = True) -> Scenario:
    """The scenario flown by one of GRID_PLANNERS: ``uniform`` (the real-time defaults on
    the paper's grid, no load shedding: the planner before the graded grid), ``graded``
    (the real-time defaults on the graded grid), ``graded-coarse`` (the same on the first
    load-shedding level's grid) or ``reference`` (the uniform grid,
    ``reference_iter`` SCA iterations per slot to ``reference_tol``, no budget, no
    shedding). ``budget=False``: the real-time planners without the time budget (one SCA
    iteration per slot all the same), so that a loaded machine cannot decide the flight."""
    base = realtime_scenario(scenario, None, None, None, no_budget=not budget)
    st = base.planner
    if planner == "uniform":
        st = dataclasses.replace(st, grid="uniform", shed_levels=0)
    elif planner == "graded":
        st = dataclasses.replace(st, grid="graded")
    elif planner == "graded-coarse":  # the first load-shedding level as the grid in force
        st = dataclasses.replace(st, grid="graded", grid_fine_slots=max(1, st.grid_fine_slots // 2),
                                 grid_coarse_slots=2 * st.grid_coarse_slots)
    elif planner == "reference":
        st = dataclasses.replace(st, grid="uniform", sca_max_iter=reference_iter,
                                 sca_tol=reference_tol, time_budget_s=None, shed_levels=0)
    else:
        raise ValueError(f"planner must be one of {GRID_PLANNERS}, got {planner!r}")
    return dataclasses.replace(base, planner=st)


def flown_quality(log: MissionLog, scenario: Scenario) -> dict[str, Any]:
    """The flown mission's objective, energy, disguise (planner/summary.py) and in-band
    share (slots 1..K whose true 3-D distance lies in [d_min, d_max])."""
    q = mission_quality(log, scenario)
    st = scenario.planner
    dist = np.linalg.norm(log.position_m[1:] - log.target_m[1:], axis=1)
    q["in_band_share"] = float(np.mean((dist >= st.d_min_m) & (dist <= st.d_max_m)))
    lat = [r.solve_time_s for r in log.results[1:]]
    q["latency_ms"] = latency_stats_ms(lat) if lat else None
    q["fallbacks"] = sum(r.status is PlanStatus.FALLBACK for r in log.results)
    q["shed_slots"] = sum(r.shed_level > 0 for r in log.results)
    return q


def grid_missions(name: str, planner: str, seeds: int, slots: int | None = None,
                  reference_iter: int = 15, budget: bool = True) -> dict[str, Any]:
    """Whole planner-only missions of scenario ``name`` over forecast seeds 0..seeds-1,
    flown by ``planner`` (GRID_PLANNERS, ``budget`` as there); per seed and mean /
    standard deviation."""
    sc = grid_planner(load_scenario(name), planner, reference_iter, budget=budget)
    rows = []
    for seed in range(seeds):
        t0 = time.process_time()
        log = run_mission(sc, seed=seed, slots=slots)
        row = flown_quality(log, sc)
        row["cpu_s"] = time.process_time() - t0
        rows.append(row)
    keys = ("objective_J", "energy_used_J", "disguise_m2", "in_band_share")
    return {"scenario": name, "planner": planner, "seeds": seeds, "budget": budget,
            "slots": slots or sc.slots, "per_seed": rows,
            **{k: {"mean": float(np.mean([r[k] for r in rows])),
                   "std": float(np.std([r[k] for r in rows], ddof=1)) if seeds > 1 else 0.0}
               for k in keys}}


def grid_latency(name: str, slots: int, planners: tuple[str, ...] = ("uniform", "graded")
                 ) -> dict[str, Any]:
    """Per-slot wall and CPU time of ``MpcPlanner.step`` over a closed-loop mission of
    ``slots`` slots for each planner (GRID_PLANNERS, with the time budget), slot 0 (the
    cold start) excluded; and each p95 as a share of the first planner's."""
    out: dict[str, Any] = {"scenario": name, "slots": slots, "planners": {}}
    for planner in planners:
        sc = grid_planner(load_scenario(name), planner)
        mpc = MpcPlanner(sc.planner, sc.vehicle)
        wall, cpu = [], []
        step = mpc.step

        def timed(*args, _step=step, _wall=wall, _cpu=cpu, **kwargs):
            c0, w0 = time.process_time(), time.perf_counter()
            result = _step(*args, **kwargs)
            _cpu.append(time.process_time() - c0)
            _wall.append(time.perf_counter() - w0)
            return result

        mpc.step = timed
        for _ in closed_loop(sc, mpc, slots):
            pass
        out["planners"][planner] = {"stages": mpc.grids[0].stages,
                                    "wall_ms": latency_stats_ms(wall[1:]),
                                    "cpu_ms": latency_stats_ms(cpu[1:])}
    first = out["planners"][planners[0]]["wall_ms"]["p95"]
    for row in out["planners"].values():
        row["p95_share"] = row["wall_ms"]["p95"] / max(first, 1e-12)
    return out


def grid_table(rows: list[dict[str, Any]]) -> str:
    """A markdown table of ``grid_missions`` results: mean +- std, and each planner's
    mean gap to the reference of the same scenario (when present)."""
    ref = {r["scenario"]: r for r in rows if r["planner"] == "reference"}
    out = ["| scenario | planner | seeds x slots | objective J | energy J | disguise m^2 | "
           "in band | objective gap to reference (per seed) | fallbacks |",
           "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        cells = [f"{r[k]['mean']:.0f} +- {r[k]['std']:.0f}"
                 for k in ("objective_J", "energy_used_J", "disguise_m2")]
        band = f"{r['in_band_share']['mean']:.3f} +- {r['in_band_share']['std']:.3f}"
        gap = "-"
        base = ref.get(r["scenario"])
        if base is not None and r is not base:
            gaps = [relative_gap(p["objective_J"], b["objective_J"])
                    for p, b in zip(r["per_seed"], base["per_seed"], strict=False)]
            gap = ", ".join(f"{100 * g:+.1f}" for g in gaps) + " %"
        fb = sum(p["fallbacks"] for p in r["per_seed"])
        out.append(f"| {r['scenario']} | {r['planner']} | {r['seeds']} x {r['slots']} | "
                   + " | ".join(cells) + f" | {band} | {gap} | {fb} |")
    return "\n".join(out)
