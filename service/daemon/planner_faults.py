"""TEST ONLY: the solver faults of the ``[planner_faults]`` config section, injected by a
wrapper around the planner worker that the control loop uses only when a fault window is
configured; production requests and the worker's own solve know nothing of them.
"""

from __future__ import annotations

import asyncio
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from planner.settings import PlannerSettings, VehicleModel
from service.daemon import planner_worker
from service.daemon.config_sections import PlannerFaultsConfig
from service.daemon.planner_worker import PlanReply, PlanRequest


def _solve_with_fault(req: PlanRequest, kind: str, delay_s: float) -> PlanReply:
    """The worker's solve with one fault: "fail" (no plan), "nan" (NaN positions) or
    "overrun" (``delay_s`` more inside the worker, so the reply's compute time shows it)."""
    t0 = time.perf_counter()
    if kind == "fail":
        return PlanReply(req.seq, req.t0_s, None, "injected solver failure ([planner_faults])",
                         time.perf_counter() - t0)
    if delay_s > 0:
        time.sleep(delay_s)
    reply = planner_worker._solve(req)
    result = reply.result
    if kind == "nan" and result is not None:
        bad = replace(result.plan, position_m=np.full_like(result.plan.position_m, np.nan))
        result = replace(result, plan=bad)
    return replace(reply, result=result, compute_s=time.perf_counter() - t0)


class FaultyWorker:
    """A PlannerWorker whose solves submitted inside a fault window (counted in engaged
    seconds, read from ``engaged_s``) carry that fault; ``counts`` counts them by kind."""

    def __init__(self, worker: planner_worker.PlannerWorker, faults: PlannerFaultsConfig,
                 engaged_s: Callable[[], float], counts: Counter) -> None:
        self.worker = worker
        self.faults = faults
        self.engaged_s = engaged_s
        self.counts = counts

    async def configure(self, settings: PlannerSettings, vehicle: VehicleModel) -> float:
        return await self.worker.configure(settings, vehicle)

    def submit(self, req: PlanRequest) -> asyncio.Future:
        kind, delay_s = self.faults.active(self.engaged_s())
        if not kind:
            return self.worker.submit(req)
        self.counts[kind] += 1
        return self.worker.submit_call(_solve_with_fault, req, kind, delay_s)


def with_faults(worker: Any, faults: PlannerFaultsConfig, engaged_s: Callable[[], float],
                counts: Counter) -> Any:
    """``worker`` behind the ``faults`` schedule if any of its windows is open (length
    > 0), else ``worker`` itself."""
    if not any(length > 0 for length in (faults.fail_for_s, faults.nan_for_s,
                                         faults.overrun_for_s)):
        return worker
    return FaultyWorker(worker, faults, engaged_s, counts)
