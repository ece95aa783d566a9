"""Mission summary: what a flown ``MissionLog`` achieved, recomputed from its states
with the exact models and the true target. Pure numpy.

Conventions: docs/model.md, *What a mission summary measures*."""

from __future__ import annotations

from typing import Any

import numpy as np

from planner.power import battery_trace_j, propulsion_power_w, rotary_power_w, solar_power_w
from planner.scenarios import Scenario
from planner.settings import Airframe, PowerMode
from planner.types import MissionLog, PlanStatus

SUMMARY_SCHEMA_VERSION = 1
TRAJECTORY_SCHEMA_VERSION = 1
SLACK_EPS = 1e-6  # slack below this counts as unused
MODEL_AGREE_REL = 1e-6  # relative tolerance of model_check (float round-off only)


def _mu(scenario: Scenario, mu: tuple[float, float] | None) -> tuple[float, float]:
    if mu is None:
        return scenario.planner.mu_horizontal, scenario.planner.mu_vertical
    return float(mu[0]), float(mu[1])


def exact_power_w(velocity_m_s: np.ndarray, accel_m_s2: np.ndarray, scenario: Scenario,
                  airframe: str = Airframe.FIXED_WING, mode: str = PowerMode.CLIP
                  ) -> np.ndarray:
    """Exact propulsion power for rows of (v, a), W, counted by ``mode`` (default
    max(0, F V))."""
    v = np.asarray(velocity_m_s, dtype=float)
    a = np.asarray(accel_m_s2, dtype=float)
    airframe = Airframe(airframe)
    if airframe is Airframe.FIXED_WING:
        return propulsion_power_w(v, a, scenario.vehicle.airframe, mode)
    return rotary_power_w(np.linalg.norm(v[..., :2], axis=-1), v[..., 2], scenario.rotary,
                          mode)


def per_slot(log: MissionLog, scenario: Scenario, airframe: str = Airframe.FIXED_WING,
             mu: tuple[float, float] | None = None) -> dict[str, np.ndarray]:
    """Per-slot exact quantities, arrays of length K (see the module docstring)."""
    k = log.slots
    mu1, mu2 = _mu(scenario, mu)
    dt = log.slot_s
    power = exact_power_w(log.velocity_m_s[:k], log.accel_m_s2[:k], scenario, airframe)
    harvest = solar_power_w(log.position_m[:k, 2], scenario.vehicle.solar,
                            scenario.vehicle.home_alt_m)
    rel = log.position_m[1:k + 1] - log.target_m[1:k + 1]
    horiz_sq = np.sum(rel[:, :2] ** 2, axis=1)
    dz_sq = np.diff(log.position_m[:k + 1, 2]) ** 2
    disguise = mu1 * horiz_sq + mu2 * dz_sq
    return {
        "t_s": np.asarray(log.t_s[:k], dtype=float),
        "power_w": power,
        "harvest_w": np.asarray(harvest, dtype=float),
        "energy_j": power * dt,
        "horizontal_dist_sq_m2": horiz_sq,
        "dz_sq_m2": dz_sq,
        "disguise_m2": disguise,
        "objective_j": (power - disguise) * dt,
    }


def latency_stats_ms(values_s: list[float] | np.ndarray) -> dict[str, float | None]:
    """min / median / p95 / max of durations in seconds, as milliseconds (all None for
    no values). The one statistics helper of the summary and the bench."""
    if len(values_s) == 0:
        return {"min": None, "median": None, "p95": None, "max": None}
    arr = np.asarray(values_s, dtype=float) * 1000.0
    return {"min": float(np.min(arr)), "median": float(np.median(arr)),
            "p95": float(np.percentile(arr, 95)), "max": float(np.max(arr))}


def _excess(values: np.ndarray) -> float:
    return float(max(np.max(values, initial=0.0), 0.0))


def _violations(log: MissionLog, scenario: Scenario,
                airframe: Airframe) -> dict[str, float | None]:
    k = log.slots
    p = scenario.planner
    vel = log.velocity_m_s[1:k + 1]
    pos = log.position_m[1:k + 1]
    speed = np.linalg.norm(vel, axis=1)
    accel = np.linalg.norm(log.accel_m_s2[:k], axis=1)
    dist = np.linalg.norm(pos - log.target_m[1:k + 1], axis=1)
    out: dict[str, float | None] = {
        "dist_m": _excess(np.concatenate([dist - p.d_max_m, p.d_min_m - dist])),
        "alt_m": _excess(p.z_min_m - pos[:, 2]),
    }
    if airframe is Airframe.FIXED_WING:
        af = scenario.vehicle.airframe
        sin_pitch = vel[:, 2] / np.maximum(speed, 1e-12)
        out["speed_m_s"] = _excess(np.concatenate([speed - af.v_max_m_s, af.v_min_m_s - speed]))
        out["accel_m_s2"] = _excess(accel - af.a_max_m_s2)
        out["pitch"] = _excess(np.concatenate([sin_pitch - af.sin_climb_max,
                                               -sin_pitch - af.sin_dive_max]))
    else:
        rw = scenario.rotary
        out["speed_m_s"] = _excess(speed - rw.v_max_m_s)
        out["accel_m_s2"] = _excess(accel - rw.a_max_m_s2)
        out["pitch"] = None  # a rotary wing has no pitch bound in the paper's model
    return {key: out[key] for key in ("speed_m_s", "accel_m_s2", "pitch", "dist_m", "alt_m")}


def _first_time_at_or_below(t_s: np.ndarray, energy_j: np.ndarray, level_j: float) -> float | None:
    below = np.nonzero(energy_j <= level_j)[0]
    return float(t_s[below[0]]) if below.size else None


def _model_check(log: MissionLog, battery_j: np.ndarray) -> dict[str, Any] | None:
    if log.position_loop_m is None or log.battery_loop_j is None:
        return None
    loop_q = np.asarray(log.position_loop_m, dtype=float)
    loop_e = np.asarray(log.battery_loop_j, dtype=float)
    if loop_q.shape != log.position_m.shape or loop_e.shape != battery_j.shape:
        return {"position_max_abs_diff_m": None, "battery_max_abs_diff_J": None,
                "agree": False}
    pos_diff = float(np.max(np.abs(loop_q - log.position_m), initial=0.0))
    batt_diff = float(np.max(np.abs(loop_e - battery_j), initial=0.0))
    scale_m = max(1.0, float(np.max(np.abs(log.position_m), initial=0.0)))
    scale_j = max(1.0, float(np.max(np.abs(battery_j), initial=0.0)))
    return {"position_max_abs_diff_m": pos_diff, "battery_max_abs_diff_J": batt_diff,
            "agree": bool(pos_diff <= MODEL_AGREE_REL * scale_m
                          and batt_diff <= MODEL_AGREE_REL * scale_j)}


def summarize(log: MissionLog, scenario: Scenario, airframe: str = Airframe.FIXED_WING,
              mu: tuple[float, float] | None = None) -> dict[str, Any]:
    """Summary of a mission as plain JSON-ready values (keys documented in docs/scenarios.md).

    ``mu`` are the disguise weights to score with (default: the scenario's); pass the
    same weights for every scheme to compare them (the No-Disguise scheme is scored
    with the weights it ignored).
    """
    airframe = Airframe(airframe)
    k = log.slots
    dt = log.slot_s
    mu1, mu2 = _mu(scenario, mu)
    slots = per_slot(log, scenario, airframe, (mu1, mu2))
    battery = scenario.vehicle.battery
    reserve = battery.reserve_j
    start_j = float(log.battery_j[0])
    mode = PowerMode(scenario.planner.power_mode)

    # the battery as this module books it (the mode's power, the harvest at height +
    # home altitude), checked against the slot loop's own integration
    mode_power = (slots["power_w"] if mode is PowerMode.CLIP else
                  exact_power_w(log.velocity_m_s[:k], log.accel_m_s2[:k], scenario, airframe,
                                mode))
    booked = battery_trace_j(mode_power, slots["harvest_w"], dt, battery, start_j)

    dist = np.linalg.norm(log.position_m[1:k + 1] - log.target_m[1:k + 1], axis=1)
    results = list(log.results)
    latencies = [r.solve_time_s for r in results]
    iterations = [r.iterations for r in results]
    slack_d = [r.slack_dist_m for r in results]
    slack_e = [r.slack_energy_j for r in results]
    statuses = {s.value: sum(r.status is s for r in results) for s in PlanStatus}
    battery_min = float(np.min(log.battery_j))
    reserve_violation = max(0.0, reserve - battery_min)
    notes = [str(n) for n in log.notes]
    energy = float(np.sum(slots["energy_j"]))
    disguise = float(np.sum(slots["disguise_m2"]))
    t_rows = np.asarray(log.t_s, dtype=float)
    mass = (scenario.vehicle.airframe.mass_kg if airframe is Airframe.FIXED_WING
            else scenario.rotary.mass_kg)
    gravity = (scenario.vehicle.airframe.gravity_m_s2 if airframe is Airframe.FIXED_WING
               else scenario.rotary.gravity_m_s2)
    v0, v_end = log.velocity_m_s[0], log.velocity_m_s[k]
    mechanical = float(mass * gravity * (log.position_m[k, 2] - log.position_m[0, 2])
                       + 0.5 * mass * (v_end @ v_end - v0 @ v0))
    out: dict[str, Any] = {
        "schema_version": SUMMARY_SCHEMA_VERSION,
        "seed": log.seed,
        "slots": k,
        "duration_s": k * dt,
        "slot_s": dt,
        "horizon": scenario.planner.horizon if not results
        else int(results[0].plan.horizon),
        "airframe": airframe.value,
        "power_mode": mode.value,
        "home_alt_m": scenario.vehicle.home_alt_m,
        "mu": [mu1, mu2],
        "energy_used_J": energy,
        "energy_mode_J": None if mode is PowerMode.CLIP else float(np.sum(mode_power) * dt),
        "mechanical_energy_change_J": mechanical,
        "harvested_J": float(np.sum(slots["harvest_w"]) * dt),
        "mean_power_W": energy / (k * dt) if k else 0.0,
        "disguise_m2": disguise,
        "disguise_horizontal_m2": float(np.sum(slots["horizontal_dist_sq_m2"])),
        "disguise_vertical_m2": float(np.sum(slots["dz_sq_m2"])),
        "objective_J": energy - disguise * dt,
        "battery_start_J": start_j,
        "battery_min_J": battery_min,
        "battery_final_J": float(log.battery_j[-1]),
        "battery_no_harvest_final_J": float(log.battery_no_harvest_j[-1]),
        "reserve_J": reserve,
        "reserve_violation_J": reserve_violation,
        "time_below_reserve_s": _first_time_at_or_below(t_rows, log.battery_j, reserve - 1e-9),
        "empty_no_harvest_s": _first_time_at_or_below(t_rows, log.battery_no_harvest_j, 0.0),
        "dist3d_min_m": float(np.min(dist)) if k else None,
        "dist3d_max_m": float(np.max(dist)) if k else None,
        "violations": _violations(log, scenario, airframe),
        "plan_latency_ms": latency_stats_ms(latencies),
        "sca_iterations": {"median": float(np.median(iterations)) if iterations else None,
                           "max": int(max(iterations)) if iterations else None},
        "plans": len(results),
        "plan_status": statuses,
        "fallback_slots": statuses[PlanStatus.FALLBACK.value],
        "slack_used": {
            "max_dist_m": float(max(slack_d, default=0.0)),
            "max_energy_J": float(max(slack_e, default=0.0)),
            "slots": int(sum(d > SLACK_EPS or e > SLACK_EPS for d, e in zip(slack_d, slack_e,
                                                                               strict=True))),
        },
        "model_check": _model_check(log, booked),
        "notes": notes,
        "reserve_unreachable": bool(reserve_violation > 0.0 or log.reserve_unreachable),
    }
    return out


TRAJECTORY_COLUMNS = ("t_s", "x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s",
                      "ax_m_s2", "ay_m_s2", "az_m_s2", "target_x_m", "target_y_m",
                      "target_z_m", "battery_J")


TRAJECTORY_UNITS = {"t_s": "s", "x_m": "m", "y_m": "m", "z_m": "m (height above home)",
                    "vx_m_s": "m/s", "vy_m_s": "m/s", "vz_m_s": "m/s", "ax_m_s2": "m/s^2",
                    "ay_m_s2": "m/s^2", "az_m_s2": "m/s^2", "target_x_m": "m",
                    "target_y_m": "m", "target_z_m": "m", "battery_J": "J"}


def trajectory_rows(log: MissionLog) -> list[dict[str, float]]:
    """One dict per log row (K + 1 rows, the last is the end state with zero acceleration)."""
    table = np.column_stack([log.t_s, log.position_m, log.velocity_m_s, log.accel_m_s2,
                             log.target_m, log.battery_j])
    return [dict(zip(TRAJECTORY_COLUMNS, (float(x) for x in row), strict=True))
            for row in table]
