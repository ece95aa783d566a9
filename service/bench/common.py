"""What the planner benchmarks share: the converged reference's tolerances, the scenario with
the real-time SCA knobs, a mission's quality and the relative gap, memory and the machine."""

from __future__ import annotations

import dataclasses
import platform
import resource
import sys
from typing import Any

from planner.scenarios import Scenario
from planner.settings import PlannerSettings
from planner.summary import summarize
from planner.types import MissionLog

REFERENCE_TOL = 1e-6
REFERENCE_MAX_ITER = 500


def peak_rss_mb() -> float:
    """Peak resident set size of this process, MB (getrusage: KiB on Linux)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 1024.0 if sys.platform != "darwin" else peak / 2**20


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


def mission_quality(log: MissionLog, scenario: Scenario) -> dict[str, Any]:
    """The flown mission's objective, energy, disguise, violations and reserve shortfall."""
    summary = summarize(log, scenario)
    return {"objective_J": summary["objective_J"], "energy_used_J": summary["energy_used_J"],
            "disguise_m2": summary["disguise_m2"], "violations": summary["violations"],
            "reserve_violation_J": summary["reserve_violation_J"]}


def relative_gap(value: float, reference: float) -> float:
    return (value - reference) / max(abs(reference), 1e-12)


def machine_info() -> dict[str, Any]:
    """The CPU model, core count and the Python, cvxpy and Clarabel versions."""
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
