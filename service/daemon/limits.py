"""The flight envelope in force: the tighter of the autopilot's parameters and the
configured vehicle model, and the planner's airframe settings derived from it. Pure
(docs/daemon.md, *The envelope in force*).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from planner.envelope import envelope_of, orbit_check_for
from planner.sca import clip_speed
from planner.settings import FixedWingSettings
from service.daemon.vehicle import Envelope

PARAM_NAMES = {
    "ardupilot": {"airspeed_min": "AIRSPEED_MIN", "airspeed_cruise": "AIRSPEED_CRUISE",
                  "airspeed_max": "AIRSPEED_MAX", "bank": "ROLL_LIMIT_DEG",
                  "pitch_max": "PTCH_LIM_MAX_DEG", "pitch_min": "PTCH_LIM_MIN_DEG",
                  "loiter_radius": "WP_LOITER_RAD"},
    "px4": {"airspeed_min": "FW_AIRSPD_MIN", "airspeed_cruise": "FW_AIRSPD_TRIM",
            "airspeed_max": "FW_AIRSPD_MAX", "bank": "FW_R_LIM", "pitch_max": "FW_P_LIM_MAX",
            "pitch_min": "FW_P_LIM_MIN", "loiter_radius": "NAV_LOITER_RAD"},
}
SPEED_MARGIN_M_S = 1.0  # plan this far inside the autopilot's airspeed limits
# a plan from the measured state starts with its speed this far inside the planner's range
START_SPEED_MARGIN_M_S = 0.05
START_UP_MARGIN_M = 0.05  # ... and its height this far inside [z_min, z_max]
# share of the acceleration bound a start's vertical speed may need to stop short of a bound
START_PULLOUT_SHARE = 0.5


def _param(params: dict[str, float], name: str) -> float | None:
    value = params.get(name)
    if value is None or not math.isfinite(value):
        return None
    return float(value)


def envelope_from(flavor: str, params: dict[str, float],
                  airframe: FixedWingSettings) -> Envelope:
    """The envelope from the autopilot's ``params`` and the configured ``airframe``;
    each limit is the tighter of the two, and ``sources`` says which won."""
    names = PARAM_NAMES[flavor]
    sources: dict[str, str] = {}

    def tighter(key: str, config_value: float, autopilot_value: float | None,
                lower_is_tighter: bool) -> float:
        if autopilot_value is None:
            sources[key] = "config"
            return config_value
        ap_tighter = (autopilot_value < config_value if lower_is_tighter
                      else autopilot_value > config_value)
        sources[key] = f"autopilot {names[key]}" if ap_tighter else "config"
        return autopilot_value if ap_tighter else config_value

    v_min = tighter("airspeed_min", airframe.v_min_m_s, _param(params, names["airspeed_min"]),
                    lower_is_tighter=False)
    v_max = tighter("airspeed_max", airframe.v_max_m_s, _param(params, names["airspeed_max"]),
                    lower_is_tighter=True)
    bank_cfg = airframe.bank_max_deg
    bank = tighter("bank", bank_cfg, _param(params, names["bank"]), lower_is_tighter=True)
    pitch_max_cfg = math.degrees(math.asin(airframe.sin_climb_max))
    pitch_min_cfg = -math.degrees(math.asin(airframe.sin_dive_max))
    pitch_max = tighter("pitch_max", pitch_max_cfg, _param(params, names["pitch_max"]),
                        lower_is_tighter=True)
    pitch_min = tighter("pitch_min", pitch_min_cfg, _param(params, names["pitch_min"]),
                        lower_is_tighter=False)
    cruise = _param(params, names["airspeed_cruise"])
    sources["airspeed_cruise"] = (f"autopilot {names['airspeed_cruise']}" if cruise is not None
                                  else "config")
    if cruise is None:
        cruise = 0.5 * (v_min + v_max)
    radius = _param(params, names["loiter_radius"])
    sources["loiter_radius"] = (f"autopilot {names['loiter_radius']}" if radius is not None
                                else "config")
    if v_min >= v_max:
        raise ValueError(f"empty airspeed envelope: min {v_min} >= max {v_max}")
    raw = {n: float(params[n]) for n in names.values() if _param(params, n) is not None}
    return Envelope(airspeed_min_m_s=v_min, airspeed_max_m_s=v_max,
                    airspeed_cruise_m_s=min(max(cruise, v_min), v_max), bank_max_deg=bank,
                    pitch_max_deg=pitch_max, pitch_min_deg=pitch_min,
                    loiter_radius_m=abs(radius) if radius is not None else 80.0,
                    params=raw, sources=sources)


def planning_airframe(airframe: FixedWingSettings, envelope: Envelope) -> FixedWingSettings:
    """The planner's airframe inside ``envelope`` (speed margin, bank and pitch bounds)."""
    v_min = envelope.airspeed_min_m_s + SPEED_MARGIN_M_S
    v_max = envelope.airspeed_max_m_s - SPEED_MARGIN_M_S
    if v_min >= v_max:  # a very narrow envelope: no margin rather than none at all
        v_min, v_max = envelope.airspeed_min_m_s, envelope.airspeed_max_m_s
    g = airframe.gravity_m_s2
    a_bank = g * math.tan(math.radians(min(max(envelope.bank_max_deg, 1.0), 80.0)))
    sin_climb = math.sin(math.radians(max(envelope.pitch_max_deg, 1.0)))
    sin_dive = math.sin(math.radians(max(-envelope.pitch_min_deg, 1.0)))
    planned = replace(airframe, v_min_m_s=max(airframe.v_min_m_s, v_min),
                      v_max_m_s=min(airframe.v_max_m_s, v_max),
                      sin_climb_max=min(airframe.sin_climb_max, sin_climb),
                      sin_dive_max=min(airframe.sin_dive_max, sin_dive),
                      bank_max_deg=min(airframe.bank_max_deg, envelope.bank_max_deg))
    env = envelope_of(planned)
    if env is not None:
        # the fixed-wing model bounds the turn by the (capped) bank itself; the ball only
        # has to stay outside the envelope's box
        return replace(planned, a_max_m_s2=min(airframe.a_max_m_s2, env.magnitude_max))
    return replace(planned, a_max_m_s2=min(airframe.a_max_m_s2, a_bank))


def orbit_note(airframe: FixedWingSettings, d_min_m: float, d_max_m: float) -> str:
    """What the daemon says at engagement about a hovering target: whether the band
    admits an orbit at the planning airframe's v_min under its lateral limit
    (planner/envelope.py ``orbit_check``)."""
    return orbit_check_for(airframe, d_min_m, d_max_m).message


def start_velocity_in_range(velocity_m_s: np.ndarray, airframe: FixedWingSettings
                            ) -> np.ndarray:
    """The plan's start velocity with its speed inside the planning ``airframe``'s range,
    START_SPEED_MARGIN_M_S inside it (direction kept; the array itself when already
    inside). The planner keeps SPEED_MARGIN_M_S inside the autopilot's airspeed limits
    from the first slot on, so an aircraft flying at its AIRSPEED_MIN (a cruise speed set
    to it, a gust) starts below the planned floor: every plan from that state breaks a
    hard bound, and no cold start is ever usable. The autopilot flies the commanded
    speed within its own limits, so the plan may start from the nearest speed it allows."""
    lo = airframe.v_min_m_s + START_SPEED_MARGIN_M_S
    return clip_speed(np.asarray(velocity_m_s, dtype=float), lo,
                      max(lo, airframe.v_max_m_s - START_SPEED_MARGIN_M_S))


def start_state_in_bounds(position_m: np.ndarray, velocity_m_s: np.ndarray,
                          airframe: FixedWingSettings, z_min_m: float, z_max_m: float
                          ) -> tuple[np.ndarray, np.ndarray]:
    """A plan's start inside the planner's hard bounds: the height inside [z_min_m,
    z_max_m], the speed inside the planning ``airframe``'s range, the vertical speed
    inside its climb and dive limits and slow enough to stop short of the floor and
    the ceiling (horizontal speed rescaled to keep the speed). TECS lets a real aircraft
    wander metres below the floor; a start there makes every plan infeasible."""
    pos = np.array(position_m, dtype=float)
    lo, hi = z_min_m + START_UP_MARGIN_M, max(z_min_m + START_UP_MARGIN_M,
                                              z_max_m - START_UP_MARGIN_M)
    pos[2] = min(max(pos[2], lo), hi)
    vel = np.array(start_velocity_in_range(velocity_m_s, airframe), dtype=float)
    speed = float(np.linalg.norm(vel))
    if not (math.isfinite(speed) and speed > 0.0):
        return pos, vel
    env = envelope_of(airframe)  # the fixed wing pulls out with its normal acceleration
    a = START_PULLOUT_SHARE * (airframe.a_max_m_s2 if env is None
                               else min(airframe.a_max_m_s2, env.normal_max))
    up_max = min(airframe.sin_climb_max * speed, math.sqrt(2.0 * a * max(z_max_m - pos[2], 0)))
    down_max = min(airframe.sin_dive_max * speed, math.sqrt(2.0 * a * max(pos[2] - z_min_m, 0)))
    vz = min(max(vel[2], -down_max), up_max)
    if vz != vel[2]:
        horizontal = float(np.hypot(vel[0], vel[1]))
        scale = math.sqrt(max(speed * speed - vz * vz, 0.0)) / horizontal if horizontal > 0 \
            else 0.0
        vel = np.array([vel[0] * scale, vel[1] * scale, vz])
    return pos, vel


def limits_summary(envelope: Envelope) -> dict:
    """The envelope as the status / summary report it."""
    return {"airspeed_min_m_s": envelope.airspeed_min_m_s,
            "airspeed_max_m_s": envelope.airspeed_max_m_s,
            "airspeed_cruise_m_s": envelope.airspeed_cruise_m_s,
            "bank_max_deg": envelope.bank_max_deg, "pitch_max_deg": envelope.pitch_max_deg,
            "pitch_min_deg": envelope.pitch_min_deg,
            "loiter_radius_m": envelope.loiter_radius_m, "sources": dict(envelope.sources),
            "params": dict(envelope.params)}
