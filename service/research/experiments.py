"""Section V of the paper, reproduced: fly the catalogue's missions, score them, run each
experiment's analysis and render the report. ``run_all`` returns data, figures and
Markdown (``service/outputs.py`` writes them); ``quick=True`` shortens everything so that
the set runs in minutes, and its numbers then show the machinery works, not the paper's."""

# Everything is imported at the top, none inside the analyses: a run that lasts an hour
# must not import a module (possibly being edited) after its missions have flown.
from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from planner.scenarios import Scenario
from planner.types import MissionLog
from service.research import analyses_planner, analyses_vehicle
from service.research.catalogue import (
    EXPERIMENTS,
    FULL,
    QUICK,
    SCENARIOS_NEEDED,
    MissionSpec,
    Sizes,
    mission_specs,
    paper_solve,
)
from service.research.metrics import pick_runs, score_mission
from service.research.pool import MAX_WORKERS, fly_all
from service.research.report import render_markdown
from service.research.verdicts import Claim

__all__ = ["ANALYSES", "EXPERIMENTS", "FULL", "QUICK", "SCENARIOS_NEEDED", "ExperimentReport",
           "MissionSpec", "Sizes", "run_all"]


@dataclass
class ExperimentReport:
    results: dict[str, Any]
    figures: dict[str, Any]
    markdown: str
    claims: list[Claim] = field(default_factory=list)


# the experiment set in EXPERIMENTS' order, each name to its analysis
ANALYSES = {name: (analyses_planner.ANALYSES | analyses_vehicle.ANALYSES)[name]
            for name in EXPERIMENTS}


def run_all(base: Mapping[str, Scenario], quick: bool = False,
            progress: Callable[[str], None] | None = None, workers: int = MAX_WORKERS,
            only: Sequence[str] | None = None, sizes: Sizes | None = None,
            runner: Callable[[MissionSpec], tuple[str, MissionLog, float]] | None = None
            ) -> ExperimentReport:
    """Fly and analyse the experiment set (``only``: a subset of EXPERIMENTS)."""
    unknown = sorted(set(only or ()) - set(EXPERIMENTS))
    if unknown:
        raise ValueError(f"unknown experiment(s) {unknown}; allowed: {EXPERIMENTS}")
    plan = sizes or (QUICK if quick else FULL)
    started = time.perf_counter()
    sets = mission_specs({name: paper_solve(scn) for name, scn in base.items()}, plan, only)
    flown_raw = fly_all([s for specs in sets.values() for s in specs], workers, progress,
                        runner)
    specs_by_key = {s.key: s for specs in sets.values() for s in specs}
    flown = {key: score_mission(specs_by_key[key], log, wall)
             for key, (log, wall) in flown_raw.items()}
    results: dict[str, Any] = {"quick": quick, "plan": dataclasses.asdict(plan)}
    figures: dict[str, Any] = {}
    claims: list[Claim] = []
    for name, specs in sets.items():
        data, figs, new_claims = ANALYSES[name](pick_runs(flown, specs), plan)
        results[name] = data
        figures.update(figs)
        claims.extend(new_claims)
    wall = time.perf_counter() - started
    results["claims"] = [dataclasses.asdict(c) for c in claims]
    results["wall_time_s"] = wall
    markdown = render_markdown(claims, plan, quick, flown, wall)
    return ExperimentReport(results, figures, markdown, claims)
