"""What a flown mission measured, for the experiments: its shape relative to the target,
the share of the reserve penalty in its plans, and its scored row (planner.summary: the
true target and the exact power model, whatever the planner assumed)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from planner.summary import summarize
from planner.types import MissionLog, PlanResult
from service.research.catalogue import PAPER_MU, MissionSpec

SLACK_EPS_J = 1e-3


@dataclass
class Flown:
    spec: MissionSpec
    log: MissionLog
    wall_s: float
    summary: dict[str, Any]  # scored with the mission's own weights
    paper_summary: dict[str, Any]  # scored with mu = (0.4, 0.6), comparable across runs


def shape_metrics(log: MissionLog) -> dict[str, float]:
    """How the monitor flew relative to the target: turns, height changes, where it sits."""
    vel = log.velocity_m_s
    heading = np.unwrap(np.arctan2(vel[:, 0], vel[:, 1]))
    rel = log.position_m - log.target_m
    tgt_v = np.gradient(log.target_m, log.slot_s, axis=0)
    tgt_speed = np.maximum(np.linalg.norm(tgt_v[:, :2], axis=1), 1e-9)
    along = np.sum(rel[:, :2] * tgt_v[:, :2], axis=1) / tgt_speed
    across = (tgt_v[:, 0] * rel[:, 1] - tgt_v[:, 1] * rel[:, 0]) / tgt_speed  # left > 0
    horiz = np.linalg.norm(rel[:, :2], axis=1)
    duration = max(log.slots * log.slot_s, 1e-9)
    reversals = altitude_reversals(log.position_m[:, 2])
    half = max(len(along) // 2, 1)
    return {
        "heading_change_deg": float(np.degrees(np.sum(np.abs(np.diff(heading))))),
        "altitude_std_m": float(np.std(log.position_m[:, 2])),
        "altitude_range_m": float(np.ptp(log.position_m[:, 2])),
        "vertical_moves": reversals,
        "altitude_reversals_per_10s": 10.0 * reversals / duration,
        "horizontal_dist_mean_m": float(np.mean(horiz[1:])),
        "behind_fraction": float(np.mean(along[1:] < 0.0)),
        "behind_fraction_first_half": float(np.mean(along[1:half + 1] < 0.0)),
        "behind_fraction_second_half": float(np.mean(along[half:] < 0.0)),
        "left_fraction": float(np.mean(across[1:] > 0.0)),
    }


def altitude_reversals(z: Sequence[float], deadband_m: float = 0.05) -> int:
    """How often the climb/descent direction reverses, ignoring moves below
    ``deadband_m`` per slot (so numerical jitter of a level flight is not counted)."""
    dz = np.diff(np.asarray(z, dtype=float))
    signs = np.sign(dz[np.abs(dz) > deadband_m])
    return int(np.sum(signs[1:] != signs[:-1])) if signs.size > 1 else 0


def path_distance_m(a: MissionLog, b: MissionLog) -> float:
    """Mean 3-D distance between two missions' positions slot by slot."""
    n = min(len(a.position_m), len(b.position_m))
    return float(np.mean(np.linalg.norm(a.position_m[:n] - b.position_m[:n], axis=1)))


def plan_terms(results: Sequence[PlanResult], penalty_per_j: float) -> dict[str, float]:
    """How much of the planned objective is the reserve penalty: the fraction of plans
    whose reserve slack is used, and sum(penalty) / sum(|objective|) over the plans."""
    if not results:
        return {"reserve_binding_fraction": 0.0, "penalty_share": 0.0}
    slack = np.array([r.slack_energy_j for r in results], dtype=float)
    obj = np.array([abs(r.objective_j) for r in results], dtype=float)
    pen = penalty_per_j * np.nan_to_num(slack)
    total = float(np.nansum(obj))
    return {"reserve_binding_fraction": float(np.mean(slack > SLACK_EPS_J)),
            "penalty_share": float(np.sum(pen) / total) if total > 0 else 0.0}


def score_mission(spec: MissionSpec, log: MissionLog, wall_s: float) -> Flown:
    own = spec.mu if spec.mu is not None else (
        (0.0, 0.0) if spec.scheme == "no-disguise" else None)
    summary = summarize(log, spec.scenario, spec.airframe, mu=own)
    paper = summarize(log, spec.scenario, spec.airframe, mu=PAPER_MU)
    summary["shape"] = shape_metrics(log)
    summary["plan_terms"] = plan_terms(log.results,
                                       spec.scenario.planner.slack_penalty_energy_per_j)
    return Flown(spec, log, wall_s, summary, paper)


def mission_row(f: Flown) -> dict[str, Any]:
    s, p = f.summary, f.paper_summary
    return {
        "key": f.spec.key, "scheme": f.spec.scheme, "airframe": f.spec.airframe,
        "mu": s["mu"], "horizon": s["horizon"], "slots": s["slots"], "seed": s["seed"],
        "battery_capacity_J": f.spec.scenario.vehicle.battery.capacity_j,
        "energy_J": s["energy_used_J"],
        "mechanical_energy_change_J": s["mechanical_energy_change_J"],
        "energy_adjusted_J": s["energy_used_J"] - s["mechanical_energy_change_J"],
        "disguise_own_mu_m2": s["disguise_m2"],
        "objective_own_mu_J": s["objective_J"], "disguise_paper_mu_m2": p["disguise_m2"],
        "objective_paper_mu_J": p["objective_J"],
        "disguise_horizontal_m2": s["disguise_horizontal_m2"],
        "disguise_vertical_m2": s["disguise_vertical_m2"],
        "battery_min_J": s["battery_min_J"], "reserve_violation_J": s["reserve_violation_J"],
        "dist3d_min_m": s["dist3d_min_m"], "dist3d_max_m": s["dist3d_max_m"],
        "violations": s["violations"], "fallback_slots": s["fallback_slots"],
        "slack_slots": s["slack_used"]["slots"], "slack_max_dist_m": s["slack_used"][
            "max_dist_m"], "sca_iterations": s["sca_iterations"],
        "plan_status": s["plan_status"],
        "plan_latency_ms": s["plan_latency_ms"], "wall_s": f.wall_s,
        "empty_no_harvest_s": s["empty_no_harvest_s"],
        "time_below_reserve_s": s["time_below_reserve_s"], "shape": s["shape"],
        "plan_terms": s["plan_terms"],
        "model_check_agree": s["model_check"]["agree"],
    }


def pick_runs(flown: Mapping[str, Flown], specs: Sequence[MissionSpec]) -> dict[str, Flown]:
    return {s.label: flown[s.key] for s in specs}


def setup_rows(runs: Mapping[str, Flown], setup: str) -> dict[str, dict[str, Any]]:
    prefix = setup + "|"
    return {lab[len(prefix):]: mission_row(f) for lab, f in runs.items() if lab.startswith(prefix)}


def plan_revision(log: MissionLog) -> np.ndarray:
    """Per slot, the mean distance between plan k's and plan k+1's overlapping steps."""
    out = []
    for a, b in zip(log.results[:-1], log.results[1:], strict=True):
        pa, pb = a.plan.position_m[2:], b.plan.position_m[1:-1]
        n = min(len(pa), len(pb))
        out.append(float(np.mean(np.linalg.norm(pa[:n] - pb[:n], axis=1))) if n else 0.0)
    return np.asarray(out)
