"""The flight record: append-only JSON lines, one per slot, flushed every slot, and
its reader into a ``MissionLog`` (docs/daemon.md, *Flight record*)."""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from wire.telemetry import to_json_value

RECORD_NAME = "record.jsonl"


def dumps(obj: Any) -> str:
    """One record line: the wire's JSON conversion (numpy, dataclasses, NaN -> null)."""
    return json.dumps(to_json_value(obj, "record"), allow_nan=False, separators=(",", ":"))


class FlightRecord:
    def __init__(self, directory: str | Path, fsync_every_s: float = 5.0) -> None:
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.path = self.dir / RECORD_NAME
        self._f = open(self.path, "a", encoding="utf-8")  # noqa: SIM115 - long-lived
        self._fsync_every_s = fsync_every_s
        self._last_sync = time.monotonic()
        self.lines = 0

    def write(self, kind: str, payload: dict[str, Any]) -> None:
        if self._f.closed:
            return
        self._f.write(dumps({"kind": kind, **payload}) + "\n")
        self._f.flush()
        self.lines += 1
        now = time.monotonic()
        if now - self._last_sync >= self._fsync_every_s:
            os.fsync(self._f.fileno())
            self._last_sync = now

    def close(self) -> None:
        if not self._f.closed:
            self._f.flush()
            os.fsync(self._f.fileno())
            self._f.close()


def read_record(path: str | Path) -> list[dict[str, Any]]:
    """All complete lines of a record (a directory or the .jsonl file)."""
    p = Path(path)
    if p.is_dir():
        p = p / RECORD_NAME
    out = []
    with open(p, encoding="utf-8") as f:
        for line in f:
            line = line.strip()
            if not line:
                continue
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                continue  # a torn last line after a crash
    return out


def _vec(d: dict | None, keys: tuple[str, str, str]) -> list[float]:
    if not d:
        return [math.nan] * 3
    return [math.nan if d.get(k) is None else float(d[k]) for k in keys]


def slots_array(lines: list[dict], section: str, keys: tuple[str, str, str]) -> np.ndarray:
    """(K, 3) array of one vector over the slot lines (NaN where missing)."""
    return np.array([_vec(line.get(section), keys) for line in lines if line["kind"] == "slot"],
                    dtype=float).reshape(-1, 3)


def record_to_mission_log(lines: list[dict[str, Any]], slot_s: float,
                          states: tuple[str, ...] = ("engaged", "fallback")) -> Any:
    """The slots in ``states`` that have a vehicle state and a track, as a MissionLog
    (rows at the slot times; acceleration by finite differences of the velocity)."""
    from planner.types import MissionLog

    rows = [ln for ln in lines if ln.get("kind") == "slot" and ln.get("state") in states
            and ln.get("vehicle") and ln.get("track")]
    if len(rows) < 2:
        raise ValueError("the record holds fewer than two usable slots")
    t = np.array([float(r["t_s"]) for r in rows])
    pos = slots_array(rows, "vehicle", ("x_m", "y_m", "z_m"))
    vel = slots_array(rows, "vehicle", ("vx_m_s", "vy_m_s", "vz_m_s"))
    target = slots_array(rows, "track", ("x_m", "y_m", "z_m"))
    dt = np.diff(t)
    acc = np.vstack([np.diff(vel, axis=0) / np.maximum(dt, 1e-3)[:, None], np.zeros((1, 3))])
    battery = np.array([math.nan if r["vehicle"].get("battery_j") is None
                        else float(r["vehicle"]["battery_j"]) for r in rows])
    k = len(rows) - 1
    return MissionLog(slot_s=slot_s, t_s=t - t[0], position_m=pos, velocity_m_s=vel,
                      accel_m_s2=acc, target_m=target, battery_j=battery,
                      battery_no_harvest_j=battery.copy(), power_w=np.full(k, math.nan),
                      harvest_w=np.full(k, math.nan))


def slot_line(loop: Any, now: float) -> dict[str, Any]:
    """The record line of one control slot of ``loop`` (a ControlLoop) at ``now``."""
    v = loop.vehicle
    line: dict[str, Any] = {"t_s": now, "state": loop.state.value,
                            "reason": loop.decision.reason}
    if v is not None:
        line["vehicle"] = {"t_s": v.t_s, "x_m": v.east_m, "y_m": v.north_m, "z_m": v.up_m,
                           "vx_m_s": v.vel_east_m_s, "vy_m_s": v.vel_north_m_s,
                           "vz_m_s": v.vel_up_m_s, "airspeed_m_s": v.airspeed_m_s,
                           "roll_rad": v.roll_rad, "battery_j": v.battery_j,
                           "mode": v.mode_name}
    if loop._last_track_local is not None:
        t = loop._last_track_local
        line["track"] = {"stamp_s": loop._last_track_stamp, "x_m": t[0], "y_m": t[1],
                         "z_m": t[2]}
    res = loop.plan
    if res is not None:
        line["plan"] = {"t0_s": loop.plan_t0_s, "status": res.status.value,
                        "start_from": loop._start_from, "slack_dist_m": res.slack_dist_m,
                        "iterations": res.iterations, "solve_ms": res.solve_time_s * 1e3,
                        "first_position_m": res.plan.position_m[1],
                        "first_accel_m_s2": res.plan.accel_m_s2[0]}
        if res.message:
            line["plan"]["message"] = res.message
        if loop.plan_arrived_s > now - loop.slot_s:
            line["plan"]["position_m"] = res.plan.position_m
    if loop.forecast is not None:
        line["forecast_m"] = loop.forecast.position_m[::10]
    line["course_weight"] = round(loop.predictor.weight(), 3)  # to a weave's mean course
    line["commands"] = loop._slot_commands
    st = loop.stats
    line["timings"] = {"latency_ms": st.last_latency_ms, "deadline_misses": st.deadline_misses,
                       "plan_failures": st.plan_failures,
                       "commands_refused": st.commands_refused}
    if st.faults_injected:
        line["faults_injected"] = dict(st.faults_injected)
    return line
