"""``shadowwing bench``: per-slot planning latency of the real-time planner over a
closed-loop planner-only mission, its quality gap to a fully converged reference
run, the scaling of one SCA iteration with the horizon, and memory.

The real-time run uses the scenario with the SCA knobs (sca_max_iter, sca_tol,
time_budget_s) of ``PlannerSettings``' defaults unless given on the command line.
The reference runs every slot's SCA to convergence (tol 1e-6, cap 500) on the same
scenario, horizon and forecasts. The JSON schema is documented in docs/bench.md.
"""

from __future__ import annotations

import dataclasses
import json
import math
import platform
import resource
import sys
import time
from typing import Any

import numpy as np

from planner.mission import closed_loop, run_mission
from planner.mpc import MpcPlanner
from planner.scenarios import Scenario
from planner.settings import PlannerSettings
from planner.summary import latency_stats_ms, summarize
from planner.types import MissionLog, PlanStatus
from service.outputs import json_safe
from service.scenario_files import ScenarioError, load_scenario

SCHEMA_VERSION = 1
EXIT_BAD_INPUT = 2
REFERENCE_TOL = 1e-6
REFERENCE_MAX_ITER = 500
BIG_HORIZON = 150  # above this, the default is a shorter mission (the reference is slow)
BIG_HORIZON_SLOTS = 30
SOAK_SLOTS = 3000


def peak_rss_mb() -> float:
    """Peak resident set size of this process, MB (getrusage: KiB on Linux)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 1024.0 if sys.platform != "darwin" else peak / 2**20


def current_rss_mb() -> float:
    try:
        import psutil
    except ImportError:  # pragma: no cover - psutil is a dependency of the bench
        return float("nan")
    return psutil.Process().memory_info().rss / 2**20


def realtime_scenario(scenario: Scenario, max_iter: int | None, tol: float | None,
                      budget_s: float | None, no_budget: bool = False) -> Scenario:
    """The scenario with the real-time SCA knobs (defaults of PlannerSettings)."""
    defaults = PlannerSettings()
    budget = None if no_budget else (budget_s if budget_s is not None
                                     else defaults.time_budget_s)
    planner = dataclasses.replace(
        scenario.planner,
        sca_max_iter=max_iter if max_iter is not None else defaults.sca_max_iter,
        sca_tol=tol if tol is not None else defaults.sca_tol, time_budget_s=budget)
    return dataclasses.replace(scenario, planner=planner)


def _run(scenario: Scenario, horizon: int, slots: int, max_iter: int | None = None,
         tol: float | None = None) -> tuple[MissionLog, float]:
    t0 = time.perf_counter()
    log = run_mission(scenario, horizon=horizon, slots=slots, max_iter=max_iter, tol=tol)
    return log, time.perf_counter() - t0


def _quality(log: MissionLog, scenario: Scenario) -> dict[str, Any]:
    summary = summarize(log, scenario)
    return {"objective_J": summary["objective_J"], "energy_used_J": summary["energy_used_J"],
            "disguise_m2": summary["disguise_m2"], "violations": summary["violations"],
            "reserve_violation_J": summary["reserve_violation_J"]}


def _gap(value: float, reference: float) -> float:
    return (value - reference) / max(abs(reference), 1e-12)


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
    quality = _quality(log, scenario)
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
        ref_quality = _quality(ref_log, ref_sc)
        ref_iter = [r.iterations for r in ref_log.results]
        entry["reference"] = {
            "wall_s": ref_wall,
            "sca_tol": REFERENCE_TOL,
            "sca_max_iter": REFERENCE_MAX_ITER,
            "cap_hit_slots": int(sum(n >= REFERENCE_MAX_ITER for n in ref_iter)),
            "sca_iterations": {"median": float(np.median(ref_iter)), "max": int(max(ref_iter))},
            "quality": ref_quality,
            "gap": {key: _gap(quality[key], ref_quality[key])
                    for key in ("objective_J", "energy_used_J", "disguise_m2")},
        }
        entry["peak_rss_mb"] = peak_rss_mb()
    return entry


def per_slot_gaps(scenario: Scenario, horizon: int, slots: int, every: int,
                  method: str = "sca", warm_start: str = "shift",
                  reference: str = "sca", nlp_options: Any = None,
                  restart_floor: bool = False) -> dict[str, Any]:
    """The quality gate per slot: at every ``every``-th slot of the real-time closed
    loop (planner ``method`` with ``warm_start``), the executed plan's objective on the
    slot's exact problem (``planner.slotscore.score_plan``) against the plan converged
    from the same state, forecast and warm start. ``reference``: "sca" (SCA to tol
    REFERENCE_TOL, cap REFERENCE_MAX_ITER), "nlp" (IPOPT from the warm start, tol 1e-6,
    no time limit), "best" (both; the lower objective) or "none" (latency only). Also
    the per-slot latency (wall and CPU) and iteration counts of the planner and how many
    executed plans broke a hard bound.

    ``restart_floor`` (method "nlp"): at each sampled slot, a second NLP planner with the
    same options solves the slot again from the executed plan itself, i.e. from a primal
    start at the slot's own optimum; its iterations and CPU time are what no primal warm
    start can beat (key ``restart_floor``)."""
    from planner.slotscore import score_plan

    planner = MpcPlanner(scenario.planner, scenario.vehicle, horizon=horizon,
                         method=method, warm_start_kind=warm_start, nlp_options=nlp_options)
    ref_nlp = None
    if reference in ("nlp", "best"):
        from planner.nlp import NlpOptions, NlpPlanner

        ref_nlp = NlpPlanner(scenario.planner, scenario.vehicle, horizon, mu=planner.mu,
                             options=NlpOptions(solver="ipopt", tol=REFERENCE_TOL,
                                                warm_duals=False, mu_init=1e-2,
                                                max_iter=1000))
    floor_nlp = None
    if restart_floor:
        if method != "nlp":
            raise ValueError("restart_floor measures the NLP planner (method 'nlp')")
        from planner.nlp import NlpPlanner

        floor_nlp = NlpPlanner(scenario.planner, scenario.vehicle, horizon, mu=planner.mu,
                               options=planner.nlp.options)
    floor_iter, floor_cpu = [], []
    gaps, latency, iterations, infeasible, ref_iter = [], [], [], 0, []
    cold_ms, statuses, cpu = None, {}, []
    st, vehicle = scenario.planner, scenario.vehicle
    step_fn = planner.step

    def timed_step(*args, **kwargs):  # the planner's CPU time (less noisy than wall time)
        t0 = time.process_time()
        out = step_fn(*args, **kwargs)
        cpu.append(time.process_time() - t0)
        return out

    planner.step = timed_step
    for step in closed_loop(scenario, planner, slots):
        result = step.result
        statuses[result.status.value] = statuses.get(result.status.value, 0) + 1
        if step.k == 0:
            cold_ms = 1e3 * result.solve_time_s
        else:
            latency.append(result.solve_time_s)
            iterations.append(result.iterations)
        got = score_plan(result.plan, step.state, step.forecast, st, vehicle, planner.mu)
        infeasible += int(not got.feasible(1e-6))
        if not (step.k > 0 and step.k % every == 0):
            continue
        refs = []
        if reference in ("sca", "best"):
            conv = planner.sca.solve(step.state, step.forecast, step.warm_start,
                                     max_iter=REFERENCE_MAX_ITER, tol=REFERENCE_TOL)
            if conv.ok:
                refs.append(score_plan(conv.plan, step.state, step.forecast, st, vehicle,
                                       planner.mu).objective_j)
                ref_iter.append(conv.iterations)
        if ref_nlp is not None:
            conv = ref_nlp.solve(step.state, step.forecast, step.warm_start)
            if conv.ok:
                refs.append(conv.objective_j)
        if refs:
            gaps.append(_gap(got.objective_j, min(refs)))
        if floor_nlp is not None:
            if not floor_iter:  # build its solver outside the measurement
                floor_nlp.solve(step.state, step.forecast, result.plan.accel_m_s2)
            t0 = time.process_time()
            again = floor_nlp.solve(step.state, step.forecast, result.plan.accel_m_s2)
            floor_cpu.append(time.process_time() - t0)
            floor_iter.append(again.iterations)
    g = np.array(gaps)
    floor = None
    if floor_iter:
        it = np.array(floor_iter, float)
        floor = {"samples": len(floor_iter),
                 "iterations": {"median": float(np.median(it)),
                                "p95": float(np.percentile(it, 95)), "max": int(it.max())},
                 "cpu_ms": latency_stats_ms(floor_cpu),
                 "cpu_ms_per_iteration_median": float(np.median(
                     1e3 * np.array(floor_cpu) / np.maximum(it, 1)))}
    return {"horizon": horizon, "every": every, "samples": len(gaps), "method": method,
            "warm_start": warm_start, "reference": reference,
            "objective_gap": {"min": float(np.min(g)), "median": float(np.median(g)),
                              "p95": float(np.percentile(g, 95)), "max": float(np.max(g))}
            if gaps else None,
            "latency_ms": latency_stats_ms(latency or [0.0]),
            "cpu_ms": latency_stats_ms(cpu[1:] or [0.0]),
            "cold_start_cpu_ms": 1e3 * cpu[0] if cpu else None,
            "iterations": {"median": float(np.median(iterations or [0])),
                           "max": int(max(iterations or [0]))},
            "reference_sca_iterations_median": float(np.median(ref_iter)) if ref_iter
            else None,
            "cold_start_ms": cold_ms, "statuses": statuses, "restart_floor": floor,
            "gaps": [float(x) for x in gaps],
            "infeasible_plans": infeasible}


@dataclasses.dataclass(frozen=True)
class MethodSettings(PlannerSettings):
    """PlannerSettings with the NLP options that MpcPlanner reads, so that
    ``run_mission`` flies them (the options are the bench's flags, not settings keys)."""

    nlp_options: Any = None


def with_method(scenario: Scenario, method: str, nlp_options: Any = None) -> Scenario:
    st = scenario.planner
    fields = {f.name: getattr(st, f.name) for f in dataclasses.fields(PlannerSettings)}
    fields["method"] = method
    return dataclasses.replace(scenario, planner=MethodSettings(**fields,
                                                                nlp_options=nlp_options))


def mission_spread(scenario: Scenario, horizon: int, seeds: int, method: str = "nlp",
                   nlp_options: Any = None, slots: int | None = None) -> dict[str, Any]:
    """The mission gate: whole missions (no time budget) over ``seeds`` forecast seeds
    flown by the planner ``method`` and by the reference, IPOPT converged on every slot
    (tol REFERENCE_TOL, no time limit, the SCA-converged cold start); objective, energy
    and disguise per seed, their mean and standard deviation over the seeds, and the
    per-seed gaps of the planner to the reference."""
    from planner.nlp import NlpOptions

    base = realtime_scenario(scenario, None, None, None, no_budget=True)
    ref_options = NlpOptions(solver="ipopt", tol=REFERENCE_TOL, warm_duals=False,
                             mu_init=1e-2, max_iter=1000)
    runs = {"planner": with_method(base, method, nlp_options),
            "reference": with_method(base, "nlp", ref_options)}
    keys = ("objective_J", "energy_used_J", "disguise_m2")
    out: dict[str, Any] = {"horizon": horizon, "seeds": seeds, "method": method,
                           "slots": slots or scenario.slots}
    for name, sc in runs.items():
        rows = []
        for seed in range(seeds):
            t0 = time.process_time()
            log = run_mission(sc, horizon=horizon, seed=seed, slots=slots)
            q = _quality(log, sc)
            q["cpu_s"] = time.process_time() - t0
            q["fallbacks"] = sum(r.status is PlanStatus.FALLBACK for r in log.results)
            rows.append(q)
        out[name] = {"per_seed": rows,
                     **{k: {"mean": float(np.mean([r[k] for r in rows])),
                            "std": float(np.std([r[k] for r in rows], ddof=1))
                            if seeds > 1 else 0.0} for k in keys}}
    out["gap_per_seed"] = {k: [_gap(p[k], r[k]) for p, r in zip(
        out["planner"]["per_seed"], out["reference"]["per_seed"], strict=True)] for k in keys}
    return out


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
    q = _quality(log, scenario)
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
            gaps = [_gap(p["objective_J"], b["objective_J"])
                    for p, b in zip(r["per_seed"], base["per_seed"], strict=False)]
            gap = ", ".join(f"{100 * g:+.1f}" for g in gaps) + " %"
        fb = sum(p["fallbacks"] for p in r["per_seed"])
        out.append(f"| {r['scenario']} | {r['planner']} | {r['seeds']} x {r['slots']} | "
                   + " | ".join(cells) + f" | {band} | {gap} | {fb} |")
    return "\n".join(out)


def scaling_exponent(entries: list[dict[str, Any]]) -> float | None:
    """Least-squares slope of log(per-iteration time) against log(L)."""
    pts = [(e["horizon"], e["per_iteration_ms"]) for e in entries if e["per_iteration_ms"] > 0]
    if len({h for h, _ in pts}) < 2:
        return None
    x = np.log([h for h, _ in pts])
    y = np.log([t for _, t in pts])
    return float(np.polyfit(x, y, 1)[0])


def soak(scenario: Scenario, horizon: int, slots: int) -> dict[str, Any]:
    """A long closed loop (default 3,000 slots = 10 min of flight) that keeps no log,
    so RSS reflects the planner alone: forecast, plan, fly the first acceleration on
    the exact dynamics, book the battery. RSS is sampled every 100 slots."""
    planner = MpcPlanner(scenario.planner, scenario.vehicle, horizon=horizon)
    latency = np.empty(slots)
    statuses = dict.fromkeys((s.value for s in PlanStatus), 0)
    samples: list[list[float]] = []
    reasons: dict[str, int] = {}
    t0 = time.perf_counter()
    for step in closed_loop(scenario, planner, slots):
        k, result = step.k, step.result
        latency[k] = result.solve_time_s
        statuses[result.status.value] += 1
        if result.message:
            reasons[result.message] = reasons.get(result.message, 0) + 1
        if (k + 1) % 100 == 0 or k + 1 == slots:
            samples.append([k + 1, current_rss_mb()])
    wall = time.perf_counter() - t0
    rss = [m for _, m in samples]
    # growth: last tenth against the second tenth (after warm-up allocations)
    tenth = max(1, len(rss) // 10)
    growth = float(np.mean(rss[-tenth:]) - np.mean(rss[tenth:2 * tenth])) if len(rss) >= 3 else 0.0
    return {"horizon": horizon, "slots": slots, "wall_s": wall,
            "latency_ms": latency_stats_ms(list(latency)), "plan_status": statuses,
            "messages": reasons,
            "rss_mb": samples, "rss_growth_mb": growth, "peak_rss_mb": peak_rss_mb()}


def _machine() -> dict[str, Any]:
    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    import os

    import clarabel
    import cvxpy

    return {"cpu": model, "cores": os.cpu_count(), "python": platform.python_version(),
            "cvxpy": cvxpy.__version__, "clarabel": clarabel.__version__}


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


def _bad_flags(args) -> str | None:
    """The first bad command-line number, as a message naming the flag (or None)."""
    def number(name: str) -> float | None:
        return getattr(args, name, None)

    for flag, name in (("--sca-tol", "sca_tol"), ("--time-budget", "time_budget")):
        value = number(name)
        if value is not None and not (math.isfinite(value) and value > 0):
            return f"{flag} must be a finite number > 0, got {value!r}"
    for flag, name, low in (("--max-iter", "max_iter", 1), ("--slots", "slots", 1),
                            ("--per-slot", "per_slot", 1), ("--soak", "soak", 1),
                            ("--soak-horizon", "soak_horizon", 2)):
        value = number(name)
        if value is not None and value < low:
            return f"{flag} must be an integer >= {low}, got {value!r}"
    return None


def run(args) -> int:
    """``shadowwing bench``; exit 2 (one line on stderr) on a bad scenario or flag."""
    problem = _bad_flags(args)
    if problem is None:
        try:
            scenario = load_scenario(args.scenario)
        except ScenarioError as exc:
            problem = str(exc)
    if problem is not None:
        print(f"shadowwing bench: error: {problem}", file=sys.stderr)
        return EXIT_BAD_INPUT
    rt = realtime_scenario(scenario, getattr(args, "max_iter", None),
                           getattr(args, "sca_tol", None), getattr(args, "time_budget", None),
                           getattr(args, "no_budget", False))
    reference_sc = dataclasses.replace(
        scenario, planner=dataclasses.replace(scenario.planner, time_budget_s=None))
    quiet = getattr(args, "quiet", False)
    st = rt.planner
    report: dict[str, Any] = {
        "schema_version": SCHEMA_VERSION,
        "scenario": args.scenario,
        "machine": _machine(),
        "settings": {"sca_max_iter": st.sca_max_iter, "sca_tol": st.sca_tol,
                     "time_budget_s": st.time_budget_s, "solver_tol": st.solver_tol},
        "horizons": [],
        "scaling_exponent": None,
        "soak": None,
    }
    for horizon in args.horizons:
        slots = args.slots if args.slots is not None else (
            scenario.slots if horizon <= BIG_HORIZON else min(scenario.slots,
                                                              BIG_HORIZON_SLOTS))
        entry = bench_horizon(rt, horizon, slots, not args.no_reference, reference_sc)
        report["horizons"].append(entry)
        if not quiet:
            ref = entry["reference"]
            extra = (f"; reference {ref['wall_s']:.1f} s, objective gap "
                     f"{ref['gap']['objective_J']:+.3%}"
                     + (f", CAP HIT in {ref['cap_hit_slots']} slots"
                        if ref["cap_hit_slots"] else "") if ref else "")
            print(f"L = {horizon}: {slots} slots, p95 {entry['latency_ms']['p95']:.1f} ms"
                  f"{extra}", file=sys.stderr, flush=True)
        if args.json:  # after every horizon, so that a long run can be inspected
            _write(args.json, report)
    report["scaling_exponent"] = scaling_exponent(report["horizons"])
    every = getattr(args, "per_slot", None)
    if every:
        method = getattr(args, "method", None) or "sca"
        warm = getattr(args, "warm_start", None) or "shift"
        ref_kind = getattr(args, "per_slot_reference", None) or "sca"
        report["per_slot"] = [per_slot_gaps(rt, h, args.slots or min(scenario.slots, 150),
                                            every, method, warm, ref_kind)
                              for h in args.horizons]
        for row in report["per_slot"]:
            gap, lat = row["objective_gap"], row["latency_ms"]
            print(f"per slot, L = {row['horizon']} ({row['method']}, warm start "
                  f"{row['warm_start']}): executed plan objective vs the plan converged "
                  f"({row['reference']}) from the same state, {row['samples']} slots: min "
                  f"{gap['min']:+.1%}, median {gap['median']:+.1%}, p95 {gap['p95']:+.1%}, "
                  f"max {gap['max']:+.1%}; latency median {lat['median']:.0f} ms, p95 "
                  f"{lat['p95']:.0f} ms; iterations median {row['iterations']['median']:g}; "
                  f"plans breaking a hard bound: {row['infeasible_plans']}")
    soak_slots = getattr(args, "soak", None)
    if soak_slots:
        report["soak"] = soak(rt, getattr(args, "soak_horizon", 100), soak_slots)
    report["peak_rss_mb"] = peak_rss_mb()
    print(format_table(report))
    if report["soak"]:
        s = report["soak"]
        print(f"soak: {s['slots']} slots at L = {s['horizon']} in {s['wall_s']:.0f} s, "
              f"p95 {s['latency_ms']['p95']:.1f} ms, RSS growth {s['rss_growth_mb']:+.1f} MB, "
              f"peak RSS {s['peak_rss_mb']:.0f} MB")
    if args.json:
        _write(args.json, report)
    return 0


def _write(path: str, report: dict[str, Any]) -> None:
    with open(path, "w", encoding="utf-8") as fh:
        json.dump(json_safe(report), fh, indent=2, allow_nan=False)
        fh.write("\n")


def _per_slot_main(argv: list[str] | None = None) -> int:
    """``python -m service.bench``: the per-slot gate for one planner configuration
    (method, warm start, budget), printed and optionally written as JSON."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m service.bench")
    parser.add_argument("--scenario", default="paper-linear")
    parser.add_argument("--horizon", type=int, default=100)
    parser.add_argument("--slots", type=int, default=60)
    parser.add_argument("--every", type=int, default=5)
    parser.add_argument("--method", choices=("sca", "nlp"), default="sca")
    parser.add_argument("--warm-start", choices=("shift", "track"), default="shift")
    parser.add_argument("--reference", choices=("sca", "nlp", "best", "none"), default="nlp")
    parser.add_argument("--max-iter", type=int, default=None)
    parser.add_argument("--nlp-solver", choices=("ipopt", "fatrop"), default="fatrop")
    parser.add_argument("--nlp-max-iter", type=int, default=300)
    parser.add_argument("--nlp-mu-init", type=float, default=1e-2)
    parser.add_argument("--nlp-tol", type=float, default=None,
                        help="the NLP's optimality tolerance (default: NlpOptions')")
    parser.add_argument("--nlp-jit", action="store_true")
    parser.add_argument("--nlp-objective-scale", type=float, default=None,
                        help="fatrop's objective factor (default: NlpOptions')")
    parser.add_argument("--nlp-cold-start", choices=("sca", "nlp"), default="sca")
    parser.add_argument("--restart-floor", action="store_true",
                        help="(nlp) also solve each sampled slot again from its own "
                             "executed plan: the iterations no primal warm start can beat")
    parser.add_argument("--time-budget", type=float, default=None)
    parser.add_argument("--no-budget", action="store_true")
    parser.add_argument("--json", default=None)
    parser.add_argument("--missions", type=int, default=None, metavar="SEEDS",
                        help="the mission gate over SEEDS seeds instead of the per-slot one")
    parser.add_argument("--grid-missions", type=int, default=None, metavar="SEEDS",
                        help="fly --scenario over SEEDS seeds with --grid-planner (the "
                             "graded-grid comparison, docs/bench.md)")
    parser.add_argument("--grid-planner", choices=GRID_PLANNERS, default="graded")
    parser.add_argument("--mission-slots", type=int, default=None,
                        help="slots per mission (default: the scenario's)")
    parser.add_argument("--reference-iter", type=int, default=15)
    parser.add_argument("--mission-no-budget", action="store_true",
                        help="--grid-missions: the real-time planners without the budget")
    parser.add_argument("--grid-latency", type=int, default=None, metavar="SLOTS",
                        help="per-slot latency of the uniform and the graded planner "
                             "over SLOTS slots of --scenario, and the ratio")
    parser.add_argument("--grid-table", nargs="+", default=None, metavar="JSON",
                        help="print the table of --grid-missions JSON files")
    args = parser.parse_args(argv)
    if args.grid_latency is not None:
        try:
            row = grid_latency(args.scenario, args.grid_latency)
        except ScenarioError as exc:
            print(f"python -m service.bench: error: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
        for name, r in row["planners"].items():
            w, c = r["wall_ms"], r["cpu_ms"]
            print(f"{name:10s} {r['stages']:3d} stages  wall median {w['median']:6.1f} "
                  f"p95 {w['p95']:6.1f} ms  CPU median {c['median']:6.1f} p95 {c['p95']:6.1f} "
                  f"ms  p95 / {next(iter(row['planners']))}'s {r['p95_share']:.2f}")
        row["machine"] = _machine()
        if args.json:
            _write(args.json, row)
        return 0
    if args.grid_table:
        rows = [json.loads(open(f, encoding="utf-8").read()) for f in args.grid_table]
        print(grid_table(rows))
        return 0
    if args.grid_missions is not None:
        try:
            row = grid_missions(args.scenario, args.grid_planner, args.grid_missions,
                                args.mission_slots, args.reference_iter,
                                budget=not args.mission_no_budget)
        except ScenarioError as exc:
            print(f"python -m service.bench: error: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
        row["machine"] = _machine()
        print(grid_table([row]))
        if args.json:
            _write(args.json, row)
        return 0
    if args.horizon < 2 or args.slots < 2 or args.every < 1:
        print("python -m service.bench: error: --horizon >= 2, --slots >= 2, --every >= 1",
              file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        scenario = load_scenario(args.scenario)
    except ScenarioError as exc:
        print(f"python -m service.bench: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    rt = realtime_scenario(scenario, args.max_iter, None, args.time_budget, args.no_budget)
    nlp_options = None
    if args.method == "nlp":
        from planner.nlp import NlpOptions

        nlp_options = NlpOptions(solver=args.nlp_solver, max_iter=args.nlp_max_iter,
                                 mu_init=args.nlp_mu_init,
                                 jit=args.nlp_jit, cold_start=args.nlp_cold_start,
                                 time_limit_s=rt.planner.time_budget_s,
                                 **({} if args.nlp_tol is None else {"tol": args.nlp_tol}),
                                 **({} if args.nlp_objective_scale is None else
                                    {"objective_scale": args.nlp_objective_scale}))
    if args.missions is not None:
        row = mission_spread(scenario, args.horizon, args.missions, args.method,
                             nlp_options)
        row["machine"] = _machine()
        print(json.dumps(json_safe(row), indent=1))
        if args.json:
            _write(args.json, row)
        return 0
    if args.restart_floor and args.method != "nlp":
        print("python -m service.bench: error: --restart-floor needs --method nlp",
              file=sys.stderr)
        return EXIT_BAD_INPUT
    row = per_slot_gaps(rt, args.horizon, args.slots, args.every, args.method,
                        args.warm_start, args.reference, nlp_options, args.restart_floor)
    row["nlp_options"] = None if nlp_options is None else dataclasses.asdict(nlp_options)
    row["time_budget_s"] = rt.planner.time_budget_s
    row["sca_max_iter"] = rt.planner.sca_max_iter
    row["machine"] = _machine()
    print(json.dumps(json_safe(row), indent=1))
    if args.json:
        _write(args.json, row)
    return 0


if __name__ == "__main__":
    sys.exit(_per_slot_main())
