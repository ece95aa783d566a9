"""The mission gate: whole missions over forecast seeds, flown by a planner method and by
the reference (IPOPT converged on every slot); objective, energy and disguise per seed,
their mean and spread, and the per-seed gaps to the reference."""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np

from planner.mission import run_mission
from planner.scenarios import Scenario
from planner.settings import PlannerSettings
from planner.types import PlanStatus
from service.bench.common import (
    REFERENCE_TOL,
    mission_quality,
    realtime_scenario,
    relative_gap,
)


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
            q = mission_quality(log, sc)
            q["cpu_s"] = time.process_time() - t0
            q["fallbacks"] = sum(r.status is PlanStatus.FALLBACK for r in log.results)
            rows.append(q)
        out[name] = {"per_seed": rows,
                     **{k: {"mean": float(np.mean([r[k] for r in rows])),
                            "std": float(np.std([r[k] for r in rows], ddof=1))
                            if seeds > 1 else 0.0} for k in keys}}
    out["gap_per_seed"] = {k: [relative_gap(p[k], r[k]) for p, r in zip(
        out["planner"]["per_seed"], out["reference"]["per_seed"], strict=True)] for k in keys}
    return out
