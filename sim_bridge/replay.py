"""Replay of a recorded real-SITL flight through the simulator's plant and autopilot,
and the metrics that compare the two (docs/simulator.md, *Altitude and airspeed
against a real ArduPlane SITL*).

    python -m sim_bridge.replay TRACE.csv [...] [--markdown]"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sim_bridge.autopilot import Autopilot
from sim_bridge.plant import FixedWingPlant, PlantSettings
from wire import mavlink_ids as ids

EARTH_RADIUS_M = 6378137.0
HOME_ALT_AMSL_M = 584.09  # the SITL's home (the traces' first HOME_POSITION)
TRACE_PARAMS = {"AIRSPEED_CRUISE": 14.0}  # the operator's change to plane.parm
STEP_S = 0.05  # the simulator's autopilot period (sim_bridge.runner physics_step_s)
ROLL_ONLY_MASK = (ids.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
                  | ids.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
                  | ids.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
                  | ids.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE)
SPEED_STEP_MIN_M_S = 0.3  # a speed-demand change counted by the swing metric
SWING_WINDOW_S = 3.0
LAG_MAX_S = 8.0
TOLERANCE = 0.30
_NUMERIC = ("t_s", "x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s", "airspeed_m_s",
            "groundspeed_m_s", "climb_m_s", "cmd_roll_deg", "cmd_airspeed_m_s", "cmd_alt_m")


class TraceError(ValueError):
    """A trace file that cannot be replayed."""


@dataclass
class Trace:
    name: str
    columns: dict[str, np.ndarray]
    mode: list[str]
    cmd_event: list[str]

    def __getitem__(self, key: str) -> np.ndarray:
        return self.columns[key]


@dataclass
class Response:
    """One flight's channels on the trace grid (t_s >= 0): height above home, climb,
    sensed airspeed, ground speed, and the commands in force."""

    t_s: np.ndarray
    height_m: np.ndarray
    climb_m_s: np.ndarray
    airspeed_m_s: np.ndarray
    groundspeed_m_s: np.ndarray
    cmd_alt_m: np.ndarray
    cmd_airspeed_m_s: np.ndarray


def load_trace(path: str | Path) -> Trace:
    path = Path(path)
    try:
        with path.open(newline="") as f:
            rows = list(csv.DictReader(f))
    except OSError as exc:
        raise TraceError(f"{path}: cannot read ({exc.strerror})") from None
    if not rows:
        raise TraceError(f"{path}: no rows")
    missing = [c for c in (*_NUMERIC, "mode", "cmd_event") if c not in rows[0]]
    if missing:
        raise TraceError(f"{path}: missing columns {', '.join(missing)}")
    cols: dict[str, np.ndarray] = {}
    for c in _NUMERIC:
        try:
            cols[c] = np.array([float(r[c]) if r[c] != "" else math.nan for r in rows])
        except ValueError:
            raise TraceError(f"{path}: column {c} is not numeric") from None
    if not np.any(np.abs(cols["t_s"]) < 1e-6):
        raise TraceError(f"{path}: no row at t_s = 0")
    return Trace(path.stem, cols, [r["mode"] for r in rows], [r["cmd_event"] for r in rows])


def real_response(tr: Trace) -> Response:
    """The trace's own channels; z (ENU up at home) becomes height above home."""
    m = tr["t_s"] >= -1e-6
    x, y, z = tr["x_m"][m], tr["y_m"][m], tr["z_m"][m]
    height = z + (x * x + y * y) / (2.0 * EARTH_RADIUS_M)
    return Response(tr["t_s"][m], height, tr["climb_m_s"][m], tr["airspeed_m_s"][m],
                    tr["groundspeed_m_s"][m], tr["cmd_alt_m"][m], tr["cmd_airspeed_m_s"][m])


def replay(tr: Trace, plant_settings: PlantSettings | None = None,
           step_s: float = STEP_S, alt_rate_m_s: float = 0.0) -> Response:
    """Fly the trace's commands in the simulator from the trace's state at t_s = 0;
    ``alt_rate_m_s`` is the GUIDED_CHANGE_ALTITUDE rate sent (the flights sent 0)."""
    settings = plant_settings or PlantSettings(home_alt_m=HOME_ALT_AMSL_M, pitot_model="sitl")
    t = tr["t_s"]
    k0 = int(np.argmin(np.abs(t)))
    x, y = tr["x_m"][k0], tr["y_m"][k0]
    up = tr["z_m"][k0] + (x * x + y * y) / (2.0 * EARTH_RADIUS_M)
    vel = (tr["vx_m_s"][k0], tr["vy_m_s"][k0], tr["vz_m_s"][k0])
    plant = FixedWingPlant(settings, (x, y, up), vel)
    ap = Autopilot("ardupilot", settings.airframe, settings.battery, dict(TRACE_PARAMS))
    ap.home_alt_amsl_m = settings.home_alt_m
    ap.armed = True
    mode = tr.mode[k0] or "GUIDED"
    if mode not in ap.modes:
        raise TraceError(f"{tr.name}: unknown mode {mode!r} at t_s = 0")
    ap.custom_mode = ap.modes[mode]
    n_sub = max(1, int(round((t[k0 + 1] - t[k0]) / step_s))) if k0 + 1 < len(t) else 1
    sim_t = 0.0
    command = ap.tick(sim_t, plant.state)
    last_speed = last_alt = math.nan
    out = {k: [] for k in ("h", "climb", "aspd", "gs")}
    for k in range(k0, len(t)):
        s = plant.state
        out["h"].append(s.up_m)
        out["climb"].append(s.ground_vel_up_m_s)
        out["aspd"].append(ap.guidance.airspeed_estimate_m_s)
        out["gs"].append(s.groundspeed_m_s)
        spd, alt, roll = tr["cmd_airspeed_m_s"][k], tr["cmd_alt_m"][k], tr["cmd_roll_deg"][k]
        if math.isfinite(spd) and spd != last_speed:
            ap.command(sim_t, ids.MAV_CMD_GUIDED_CHANGE_SPEED, (0.0, spd, 0.0, 0.0))
            last_speed = spd
        if math.isfinite(alt) and alt != last_alt:
            ap.command(sim_t, ids.MAV_CMD_GUIDED_CHANGE_ALTITUDE, (0.0, 0.0, alt_rate_m_s, 0.0),
                       (math.nan, math.nan, alt), ids.MAV_FRAME_GLOBAL_RELATIVE_ALT)
            last_alt = alt
        event = tr.cmd_event[k]
        if event.startswith("SetMode "):
            ap.set_mode(sim_t, ap.modes[event.split()[1]])
        if math.isfinite(roll):
            ap.on_attitude_target(sim_t, ROLL_ONLY_MASK, math.radians(roll), 0.0, 0.0)
        if k + 1 < len(t):
            dt = (t[k + 1] - t[k]) / n_sub
            for _ in range(n_sub):
                plant.step(command, dt)
                sim_t += dt
                command = ap.tick(sim_t, plant.state)
    m = slice(k0, len(t))
    return Response(t[m], np.array(out["h"]), np.array(out["climb"]), np.array(out["aspd"]),
                    np.array(out["gs"]), tr["cmd_alt_m"][m], tr["cmd_airspeed_m_s"][m])


def _lag_s(cmd: np.ndarray, resp: np.ndarray, dt: float) -> float:
    """The delay (s) of ``resp`` behind ``cmd``: the lag that maximises the correlation of
    their increments (each command step against the change of the response it causes;
    the levels themselves correlate weakly when the command moves little)."""
    ok = np.isfinite(cmd) & np.isfinite(resp)
    c, r = np.diff(cmd[ok]), np.diff(resp[ok])
    best, best_lag = -math.inf, 0.0
    for lag in range(int(LAG_MAX_S / dt) + 1):
        a, b = c[: len(c) - lag], r[lag:]
        den = float(np.linalg.norm(a) * np.linalg.norm(b))
        score = float(a @ b) / den if den > 0 else -math.inf
        if score > best:
            best, best_lag = score, lag * dt
    return best_lag


def _mean_1s(x: np.ndarray, dt: float) -> np.ndarray:
    """Centred 1 s moving mean (NaN where the window is not full)."""
    n = max(1, int(round(1.0 / dt)))
    out = np.full(len(x), math.nan)
    if len(x) >= n:
        c = np.convolve(x, np.ones(n) / n, mode="valid")
        out[n // 2: n // 2 + len(c)] = c
    return out


def metrics(r: Response) -> dict[str, float]:
    """The comparison metrics of one flight (rows with t_s >= 0)."""
    dt = float(np.median(np.diff(r.t_s)))
    climb_1s = _mean_1s(r.climb_m_s, dt)
    err = r.height_m - r.cmd_alt_m
    err = err[np.isfinite(err)]
    climb = r.climb_m_s[np.isfinite(r.climb_m_s)]
    swings, h_swings = [], []
    cmd = r.cmd_airspeed_m_s
    for k in range(1, len(cmd)):
        if math.isfinite(cmd[k]) and math.isfinite(cmd[k - 1]) \
                and abs(cmd[k] - cmd[k - 1]) >= SPEED_STEP_MIN_M_S:
            w = (r.t_s >= r.t_s[k]) & (r.t_s <= r.t_s[k] + SWING_WINDOW_S)
            w &= np.isfinite(climb_1s)
            if np.count_nonzero(w) * dt >= 0.5 * SWING_WINDOW_S:
                swings.append(float(np.ptp(climb_1s[w])))
                h_swings.append(float(np.ptp(r.height_m[w])))
    aspd = r.airspeed_m_s[np.isfinite(r.airspeed_m_s)]
    ok = np.isfinite(r.groundspeed_m_s) & np.isfinite(r.airspeed_m_s) & (r.airspeed_m_s > 1)
    return {
        "alt_err_range_m": float(np.ptp(err)),
        "alt_err_std_m": float(np.std(err)),
        "climb_std_m_s": float(np.std(climb)),
        "climb_abs_p95_m_s": float(np.percentile(np.abs(climb), 95)),
        "climb_1s_std_m_s": float(np.nanstd(climb_1s)),
        "climb_1s_abs_p95_m_s": float(np.nanpercentile(np.abs(climb_1s), 95)),
        "climb_swing_after_speed_step_m_s": float(np.median(swings)) if swings else math.nan,
        "height_swing_after_speed_step_m": float(np.median(h_swings)) if h_swings
        else math.nan,
        "airspeed_lag_s": _lag_s(cmd, r.airspeed_m_s, dt),
        "airspeed_range_m_s": float(np.ptp(aspd)),
        "airspeed_std_m_s": float(np.std(aspd)),
        "groundspeed_excess_pct": 100.0 * (float(np.median(r.groundspeed_m_s[ok]
                                                           / r.airspeed_m_s[ok])) - 1.0),
    }


METRIC_LABELS = {
    "alt_err_range_m": "altitude about the command: range, m",
    "alt_err_std_m": "altitude about the command: std, m",
    "climb_std_m_s": "climb rate: std, m/s",
    "climb_abs_p95_m_s": "climb rate: p95 of abs(climb), m/s",
    "climb_1s_std_m_s": "climb rate, 1 s mean: std, m/s",
    "climb_1s_abs_p95_m_s": "climb rate, 1 s mean: p95 of abs(climb), m/s",
    "climb_swing_after_speed_step_m_s": "climb (1 s mean) swing in 3 s after a speed step "
                                        ">= 0.3 m/s (median peak-to-peak), m/s",
    "height_swing_after_speed_step_m": "height swing in 3 s after a speed step >= 0.3 m/s "
                                       "(median peak-to-peak), m",
    "airspeed_lag_s": "airspeed lag behind the speed command (cross-correlation of the "
                      "increments), s",
    "airspeed_range_m_s": "airspeed: range, m/s",
    "airspeed_std_m_s": "airspeed: std, m/s",
    "groundspeed_excess_pct": "ground speed / airspeed - 1 (median), %",
}


_OSCILLATION = ("the SITL's pitch loop oscillates at about 0.85 Hz in GUIDED (pitch +-10 deg, "
                "climb +-2 m/s, TECS's nav_pitch with it), which the plant's first-order "
                "path-angle lag does not reproduce; the 1 s mean rows compare the rest")
# Metrics that cannot be within 30 %, and why (docs/simulator.md prints these).
EXCEPTIONS = {"climb_std_m_s": _OSCILLATION, "climb_abs_p95_m_s": _OSCILLATION,
              "climb_swing_after_speed_step_m_s": _OSCILLATION}


def compare(paths: list[str | Path], plant_settings: PlantSettings | None = None,
            alt_rate_m_s: float = 0.0
            ) -> tuple[dict[str, dict[str, float]], dict[str, dict[str, dict[str, float]]]]:
    """(summary per metric: real and sim means over the flights, ratio, within,
    per-flight {name: {"real": ..., "sim": ...}})."""
    per: dict[str, dict[str, dict[str, float]]] = {}
    for p in paths:
        tr = load_trace(p)
        per[tr.name] = {"real": metrics(real_response(tr)),
                        "sim": metrics(replay(tr, plant_settings,
                                              alt_rate_m_s=alt_rate_m_s))}
    summary = {}
    for key in METRIC_LABELS:
        real = float(np.mean([v["real"][key] for v in per.values()]))
        sim = float(np.mean([v["sim"][key] for v in per.values()]))
        ratio = sim / real if real != 0 else math.nan
        summary[key] = {"real": real, "sim": sim, "ratio": ratio,
                        "within": bool(abs(ratio - 1.0) <= TOLERANCE)}
    return summary, per


def markdown(summary: dict[str, dict[str, float]],
             per: dict[str, dict[str, dict[str, float]]]) -> str:
    lines = ["| metric (mean over the flights) | real SITL | sim | sim / real | within 30 % |",
             "|---|---|---|---|---|"]
    for key, label in METRIC_LABELS.items():
        s = summary[key]
        verdict = "yes" if s["within"] else "no"
        if key in EXCEPTIONS:
            verdict += " (exception, below)"
        lines.append(f"| {label} | {s['real']:.2f} | {s['sim']:.2f} | {s['ratio']:.2f} | "
                     f"{verdict} |")
    lines.append("")
    for why in dict.fromkeys(EXCEPTIONS.values()):
        rows = "; ".join(METRIC_LABELS[k] for k, w in EXCEPTIONS.items() if w == why)
        lines.append(f"Exceptions ({rows}): {why}.")
    lines += ["", "| flight | " + " | ".join(METRIC_LABELS) + " |",
              "|---|" + "---|" * len(METRIC_LABELS)]
    for name, v in per.items():
        cells = [f"{v['real'][k]:.2f} / {v['sim'][k]:.2f}" for k in METRIC_LABELS]
        lines.append(f"| {name} (real / sim) | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim_bridge.replay", description=__doc__)
    ap.add_argument("traces", nargs="+", help="trace CSV files")
    ap.add_argument("--markdown", action="store_true", help="print the markdown tables")
    ap.add_argument("--alt-rate", type=float, default=0.0, metavar="M_S",
                    help="fly the altitude commands with this GUIDED_CHANGE_ALTITUDE rate "
                         "instead of the recorded 0")
    args = ap.parse_args(argv)
    try:
        summary, per = compare(args.traces, alt_rate_m_s=args.alt_rate)
    except TraceError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.markdown:
        print(markdown(summary, per))
        return 0
    for key, s in summary.items():
        note = "  (exception)" if key in EXCEPTIONS else ""
        print(f"{key:34s} real {s['real']:7.2f}  sim {s['sim']:7.2f}  ratio {s['ratio']:5.2f}"
              f"  {'ok' if s['within'] else 'OUT'}{note}")
    return 0 if all(s["within"] for k, s in summary.items() if k not in EXCEPTIONS) else 1


if __name__ == "__main__":
    sys.exit(main())
