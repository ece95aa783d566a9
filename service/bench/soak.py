"""The memory soak of ``shadowwing bench --soak``: a long closed loop that keeps no log, so
that the resident set size sampled along it reflects the planner alone."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from planner.mission import closed_loop
from planner.mpc import MpcPlanner
from planner.scenarios import Scenario
from planner.summary import latency_stats_ms
from planner.types import PlanStatus
from service.bench.common import peak_rss_mb


def current_rss_mb() -> float:
    try:
        import psutil
    except ImportError:  # pragma: no cover - psutil is a dependency of the bench
        return float("nan")
    return psutil.Process().memory_info().rss / 2**20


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
