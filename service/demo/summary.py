"""The demo's flight summary: the FLOWN trajectory (the simulator's ``truth.csv``) against
the TRUE target, joined with the daemon's flight record on Unix time, the checks of every
setpoint sent, the deadline figures and the verdict (``summary.json``)."""

from __future__ import annotations

import csv
import json
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from planner.scenarios import Scenario
from planner.summary import summarize
from planner.types import MissionLog
from service.daemon.record import read_record
from wire.geodesy import DEFAULT_HOME


def read_truth(path: Path) -> dict[str, np.ndarray]:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    out = {k: np.array([float(r[k]) for r in rows]) for k in rows[0] if k != "mode"} \
        if rows else {}
    out["mode"] = np.array([r["mode"] for r in rows]) if rows else np.array([])
    return out


def _interp(t: np.ndarray, tt: np.ndarray, values: np.ndarray) -> np.ndarray:
    return np.column_stack([np.interp(t, tt, values[:, i]) for i in range(values.shape[1])])


def setpoint_checks(lines: list[dict], envelope: dict | None) -> dict[str, Any]:
    """Every command the daemon sent: finite, and inside the envelope in force."""
    nonfinite, out_of_envelope, total = [], [], 0
    for line in lines:
        if line.get("kind") != "slot":
            continue
        for cmd in line.get("commands", []):
            total += 1
            numbers = {k: v for k, v in cmd.items() if k != "type" and not isinstance(v, bool)}
            if any(v is None or (isinstance(v, float) and not math.isfinite(v))
                   for v in numbers.values() if not isinstance(v, str)):
                nonfinite.append(cmd)
                continue
            if envelope is None:
                continue
            if "airspeed_m_s" in cmd and not (envelope["airspeed_min_m_s"] - 1e-6
                                              <= cmd["airspeed_m_s"]
                                              <= envelope["airspeed_max_m_s"] + 1e-6):
                out_of_envelope.append(cmd)
            if "roll_rad" in cmd and abs(math.degrees(cmd["roll_rad"])) > \
                    envelope["bank_max_deg"] + 1e-6:
                out_of_envelope.append(cmd)
            if cmd.get("use_pitch") and not (envelope["pitch_min_deg"] - 1e-6
                                             <= math.degrees(cmd["pitch_rad"])
                                             <= envelope["pitch_max_deg"] + 1e-6):
                out_of_envelope.append(cmd)
    return {"commands": total, "nonfinite": len(nonfinite),
            "out_of_envelope": len(out_of_envelope),
            "examples": (nonfinite + out_of_envelope)[:5]}


def analyse(scenario: Scenario, truth_path: Path, record_dir: Path) -> tuple[dict, MissionLog
                                                                               | None]:
    """The demo summary, from the simulator's true plant and target state (``truth.csv``)
    and the daemon's flight record (``record/record.jsonl``: state per slot, every command
    sent), joined on Unix time; also the flown mission as a MissionLog (None if too short)."""
    lines = read_record(record_dir)
    slots = [ln for ln in lines if ln.get("kind") == "slot"]
    footer = next((ln for ln in lines if ln.get("kind") == "footer"), None)
    daemon = footer["summary"] if footer else {}
    truth = read_truth(truth_path)
    p = scenario.planner
    out: dict[str, Any] = {}
    engaged_t = np.array([ln["t_s"] for ln in slots if ln["state"] in ("engaged", "fallback")])
    if len(truth.get("unix_s", [])) < 2:
        out["error"] = "no truth recorded"
        return out, None
    tt = truth["unix_s"]
    monitor = np.column_stack([truth["x_m"], truth["y_m"], truth["z_m"]])
    target = np.column_stack([truth["target_x_m"], truth["target_y_m"], truth["target_z_m"]])
    dist_all = np.linalg.norm(monitor - target, axis=1)
    inside = engaged_t[(engaged_t >= tt[0]) & (engaged_t <= tt[-1])]
    d_engaged = np.linalg.norm(_interp(inside, tt, monitor) - _interp(inside, tt, target),
                               axis=1) if len(inside) else np.array([])
    in_band = (d_engaged >= p.d_min_m) & (d_engaged <= p.d_max_m)
    out["in_band_fraction"] = float(np.mean(in_band)) if len(d_engaged) else 0.0
    out["engaged_dist3d_m"] = ({"median": float(np.median(d_engaged)),
                                "p95": float(np.percentile(d_engaged, 95)),
                                "min": float(np.min(d_engaged)),
                                "max": float(np.max(d_engaged))} if len(d_engaged) else None)
    out["dist3d_all_m"] = {"median": float(np.median(dist_all)), "max": float(np.max(dist_all))}
    log = None
    if len(inside) >= 3:
        dt = p.slot_s
        t = np.arange(inside[0], inside[-1], dt)
        pos = _interp(t, tt, monitor)
        vel = _interp(t, tt, np.column_stack([truth["air_vx_m_s"], truth["air_vy_m_s"],
                                              truth["air_vz_m_s"]]))
        acc = np.vstack([np.diff(vel, axis=0) / dt, np.zeros((1, 3))])
        battery = np.interp(t, tt, truth["battery_j"])
        power = np.interp(t[:-1], tt, truth["power_w"])
        harvest = np.interp(t[:-1], tt, truth["harvest_w"])
        no_harvest = battery[0] - np.concatenate([[0.0], np.cumsum(power * dt)])
        log = MissionLog(slot_s=dt, t_s=t - t[0], position_m=pos, velocity_m_s=vel,
                         accel_m_s2=acc, target_m=_interp(t, tt, target), battery_j=battery,
                         battery_no_harvest_j=no_harvest, power_w=power, harvest_w=harvest)
        # the harvest (5) is taken above sea level: the simulator's home is its altitude
        scored = replace(scenario, vehicle=replace(scenario.vehicle,
                                                   home_alt_m=DEFAULT_HOME.alt_m))
        flown = summarize(log, scored)
        flown.pop("model_check", None)  # the plant is not the planner's model: see below
        out.update(flown)
        out["plant_energy_used_J"] = float(np.sum(power) * dt)
        out["plant_mean_power_W"] = float(np.mean(power))
        out["model_power_vs_plant_W"] = {
            "note": "the planner's point-mass power on the flown (v, a) vs the simulator "
                    "airframe's actual thrust x airspeed",
            "model_mean_W": flown["mean_power_W"], "plant_mean_W": float(np.mean(power))}
    header = next((ln for ln in lines if ln.get("kind") == "header"), {})
    out["limits"] = daemon.get("limits")
    out["setpoint_checks"] = setpoint_checks(lines, daemon.get("limits"))
    for key in ("slots", "setpoints_sent", "tracks_received", "tracks_rejected",
                "deadline_misses", "engaged_s", "states", "flavor", "strategy",
                "plan_latency_ms", "plan_cpu_ms", "solve_status", "transitions", "plans",
                "plan_failures"):
        out[key] = daemon.get(key)
    out["record_lines"] = len(lines)
    out["record_header"] = bool(header)
    return out, log


def bench_figures(summary: dict[str, Any]) -> dict[str, Any]:
    """The deadline figures of a flight (``--load``, docs/bench.md): misses as a count
    and a share of the daemon's slots, plan latency quantiles, share in band."""
    slots = summary.get("slots") or 0
    misses = summary.get("deadline_misses")
    lat = summary.get("plan_latency_ms") or {}
    cpu = summary.get("plan_cpu_ms") or {}
    return {"deadline_misses": misses, "slots": slots,
            "miss_percent": (100.0 * misses / slots) if slots and misses is not None
            else None,
            "plan_latency_ms": {"p50": lat.get("median"), "p95": lat.get("p95"),
                                "max": lat.get("max")},
            "plan_cpu_ms": {"p50": cpu.get("median"), "p95": cpu.get("p95")},
            "in_band_fraction": summary.get("in_band_fraction")}


def add_flown(summary: dict[str, Any], scenario: Scenario, truth: Path, record_dir: Path,
              fault_log: Path | None, interrupted: str | None,
              problems: list[str]) -> MissionLog | None:
    """What was flown, added to ``summary`` (the run's facts): the analysis, the counts of
    the faults injected (``fault_log``, when faults were asked for), the deadline figures
    and the verdict; what went wrong is added to ``problems``. Returns the flown log."""
    log = None
    if (record_dir / "record.jsonl").exists() and truth.exists():
        try:
            flown, log = analyse(scenario, truth, record_dir)
            summary.update(flown)
        except Exception as exc:  # noqa: BLE001 - report what went wrong, do not hide it
            problems.append(f"analysis failed: {type(exc).__name__}: {exc}")
    else:
        problems.append("no flight record or truth log")
    if fault_log is not None:  # what the simulator injected (sim_bridge/faults.py counts)
        try:
            summary["faults"] = json.loads(fault_log.read_text())["counts"]
        except (OSError, ValueError, KeyError) as exc:
            problems.append(f"no fault log from the simulator ({exc})")
    summary["bench"] = bench_figures(summary)
    checks = summary.get("setpoint_checks") or {}
    if checks.get("nonfinite"):
        problems.append(f"{checks['nonfinite']} non-finite setpoint(s) sent")
    if checks.get("out_of_envelope"):
        problems.append(f"{checks['out_of_envelope']} out-of-envelope setpoint(s) sent")
    if not summary.get("engaged_s") and not interrupted:
        problems.append("never engaged")
    summary["problems"] = problems
    # an interrupted flight is not a verdict on the system: never "ok"
    summary["ok"] = not problems and not interrupted
    return log
