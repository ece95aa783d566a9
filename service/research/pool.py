"""Fly a set of independent missions, each distinct key once, in a pool of at most two
processes (the companion computer has 2 cores)."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor

from planner.mission import run_mission
from planner.types import MissionLog
from service.research.catalogue import MissionSpec

MAX_WORKERS = 2


def _fly(spec: MissionSpec) -> tuple[str, MissionLog, float]:
    started = time.perf_counter()
    log = run_mission(spec.scenario, scheme=spec.scheme, mu=spec.mu, horizon=spec.horizon,
                      airframe=spec.airframe, seed=spec.seed, max_iter=spec.max_iter,
                      tol=spec.tol)
    return spec.key, log, time.perf_counter() - started


def fly_all(specs: Iterable[MissionSpec], workers: int = MAX_WORKERS,
            progress: Callable[[str], None] | None = None,
            runner: Callable[[MissionSpec], tuple[str, MissionLog, float]] | None = None
            ) -> dict[str, tuple[MissionLog, float]]:
    """Fly every distinct mission (by key), in a pool of at most 2 processes."""
    unique: dict[str, MissionSpec] = {}
    for spec in specs:
        unique.setdefault(spec.key, spec)
    runner = runner or _fly
    todo = sorted(unique.values(), key=lambda s: -s.scenario.slots * (
        s.horizon or s.scenario.slots) * s.scenario.planner.sca_max_iter)
    out: dict[str, tuple[MissionLog, float]] = {}
    workers = max(1, min(int(workers), MAX_WORKERS))

    def done(key: str, log: MissionLog, wall: float) -> None:
        out[key] = (log, wall)
        if progress:
            progress(f"[{len(out)}/{len(todo)}] {key}: {log.slots} slots in {wall:.0f} s")

    if workers == 1 or len(todo) == 1:
        for spec in todo:
            done(*runner(spec))
        return out
    with ProcessPoolExecutor(max_workers=workers) as pool:
        for key, log, wall in pool.map(runner, todo):
            done(key, log, wall)
    return out
