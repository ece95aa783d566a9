"""The per-slot quality gate: at sampled slots of the real-time closed loop, the executed
plan's objective on the slot's exact problem against the plan converged from the same
state, forecast and warm start; with the planner's per-slot latency and iterations."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from planner.mission import closed_loop
from planner.mpc import MpcPlanner
from planner.scenarios import Scenario
from planner.summary import latency_stats_ms
from service.bench.common import REFERENCE_MAX_ITER, REFERENCE_TOL, relative_gap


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
            gaps.append(relative_gap(got.objective_j, min(refs)))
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
