"""The SCA-MPC off the event loop: one spawned worker process holding an ``MpcPlanner``,
fed ``PlanRequest``s and answering through asyncio futures, rebuilt by ``configure`` when
the envelope changes. Why a process, spawn and its nice: docs/daemon.md, docs/deploy.md.
"""

from __future__ import annotations

import asyncio
import math
import multiprocessing as mp
import os
import threading
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np

from planner.mpc import MpcPlanner
from planner.settings import PlannerSettings, VehicleModel
from planner.types import MonitorState, PlanResult, TargetForecast

_PLANNER: MpcPlanner | None = None

# Nice levels the worker sits below a prioritised control loop: the loop, which sends the
# setpoints, wins the CPU whenever it wakes; the worker still outweighs the video pipeline.
WORKER_NICE_ABOVE_LOOP = 5


@dataclass(frozen=True)
class PlanRequest:
    seq: int
    t0_s: float  # the time the plan starts at (daemon clock)
    position_m: np.ndarray
    velocity_m_s: np.ndarray
    battery_j: float
    forecast: TargetForecast
    shift: int  # slots since the previous plan's start (>= horizon: cold start)
    max_iter: int | None = None
    cold_budget_s: float | None = None  # a cold start's wall-time budget (None: no budget)


@dataclass(frozen=True)
class PlanReply:
    seq: int
    t0_s: float
    result: PlanResult | None
    error: str
    compute_s: float  # wall time inside the worker
    # the solving thread's CPU time: wall well above it means the machine kept the
    # worker off its core (contention), not that the plan was costly
    compute_cpu_s: float = math.nan


def worker_nice(loop_nice: int) -> int:
    """The worker's nice for a control loop at ``loop_nice``: the loop's own when it has
    no priority (>= 0), else WORKER_NICE_ABOVE_LOOP above it but at most 0."""
    if loop_nice >= 0:
        return loop_nice
    return min(loop_nice + WORKER_NICE_ABOVE_LOOP, 0)


def set_process_nice(nice: int) -> int:
    """Every thread of this process at ``nice`` (on Linux a nice value is per thread,
    and numpy's BLAS starts threads at import); returns the nice in force. Raising the
    value needs no privilege; a refusal leaves the inherited one."""
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        tids = [0]
    for tid in tids:
        try:
            os.setpriority(os.PRIO_PROCESS, tid, nice)
        except OSError:  # a thread gone meanwhile, or not permitted
            pass
    return os.getpriority(os.PRIO_PROCESS, 0)


def _init_worker(parent_pid: int, loop_nice: int) -> None:
    """The worker's initializer: its scheduling (worker_nice), then the parent watch."""
    if loop_nice < 0:
        set_process_nice(worker_nice(loop_nice))
    _exit_with_parent(parent_pid)


def _exit_with_parent(parent_pid: int, period_s: float = 1.0) -> None:
    """A thread that ends the worker once the daemon that started it is gone. A daemon
    killed with SIGKILL cannot shut its pool down, and the spawned worker would
    otherwise live on as an orphan (seen after the kill -9 test)."""

    def watch() -> None:
        while True:
            time.sleep(period_s)
            if os.getppid() != parent_pid:
                os._exit(0)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def _configure(settings: PlannerSettings, vehicle: VehicleModel) -> float:
    global _PLANNER
    t0 = time.perf_counter()
    _PLANNER = MpcPlanner(settings, vehicle)
    return time.perf_counter() - t0


def _solve(req: PlanRequest) -> PlanReply:
    t0, c0 = time.perf_counter(), time.thread_time()
    if _PLANNER is None:
        return PlanReply(req.seq, req.t0_s, None, "planner not configured", 0.0)
    try:
        state = MonitorState(t_s=req.t0_s, position_m=np.asarray(req.position_m, float),
                             velocity_m_s=np.asarray(req.velocity_m_s, float),
                             battery_j=float(req.battery_j))
        result = _PLANNER.step(state, req.forecast, max_iter=req.max_iter, shift=req.shift,
                               cold_budget_s=req.cold_budget_s)
    except Exception as exc:  # noqa: BLE001 - a failed solve is a status, not a crash
        return PlanReply(req.seq, req.t0_s, None, f"{type(exc).__name__}: {exc}",
                         time.perf_counter() - t0, time.thread_time() - c0)
    return PlanReply(req.seq, req.t0_s, result, "", time.perf_counter() - t0,
                     time.thread_time() - c0)


class PlannerWorker:
    """One planning process. ``submit`` returns an awaitable PlanReply."""

    def __init__(self) -> None:
        self._pool: ProcessPoolExecutor | None = None
        self.configured: tuple[PlannerSettings, VehicleModel] | None = None

    def start(self) -> None:
        if self._pool is None:
            # the loop's nice is read here, in the thread that spawns the worker
            self._pool = ProcessPoolExecutor(max_workers=1, mp_context=mp.get_context("spawn"),
                                             initializer=_init_worker,
                                             initargs=(os.getpid(),
                                                       os.getpriority(os.PRIO_PROCESS, 0)))

    async def configure(self, settings: PlannerSettings, vehicle: VehicleModel) -> float:
        """Build (and compile) the planner in the worker; returns the build time, s."""
        assert self._pool is not None, "start() first"
        loop = asyncio.get_running_loop()
        build_s = await loop.run_in_executor(self._pool, _configure, settings, vehicle)
        self.configured = (settings, vehicle)
        return float(build_s)

    def submit(self, req: PlanRequest) -> asyncio.Future:
        return self.submit_call(_solve, req)

    def submit_call(self, fn: Callable[..., PlanReply], *args: Any) -> asyncio.Future:
        """``fn(*args)`` run in the worker, where the planner ``configure`` built lives;
        ``fn`` is a module-level function (it travels by name)."""
        assert self._pool is not None, "start() first"
        return asyncio.get_running_loop().run_in_executor(self._pool, fn, *args)

    def stop(self) -> None:
        pool, self._pool = self._pool, None
        if pool is None:
            return
        # A solve in progress is abandoned: the worker is terminated, not awaited.
        for proc in list(getattr(pool, "_processes", {}).values()):
            proc.terminate()
        pool.shutdown(wait=False, cancel_futures=True)
