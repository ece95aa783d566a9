"""The last check of a command before the wire: every field finite, and inside the
envelope in force (airspeed, bank, pitch, velocity) and the height window (metres above
our home), never farther than MAX_DISTANCE_M from home. Pure; the MAVLink edge asks it
about every command it sends, and refuses the command when it answers."""

from __future__ import annotations

import math
from collections.abc import Callable

from service.daemon.commands import (
    AttitudeTarget,
    ChangeSpeed,
    CommandError,
    PositionTarget,
    check_finite,
)
from service.daemon.vehicle import Envelope

NONFINITE = "nonfinite"  # the reason of a command with a NaN or infinite field
MAX_DISTANCE_M = 500_000.0  # a point farther than this from home is a broken plan
WIND_ALLOWANCE_M_S = 20.0  # a velocity feed-forward may exceed the airspeed limit by this
EPS = 1e-6  # values at the limit, give or take float noise, pass

Refusal = tuple[str, str]  # (reason, detail)
HeightWindow = tuple[float, float]  # (lowest, highest) metres above our home


def _airspeed(env: Envelope, cmd: ChangeSpeed) -> Refusal | None:
    if not env.airspeed_min_m_s - EPS <= cmd.airspeed_m_s <= env.airspeed_max_m_s + EPS:
        return "airspeed", (f"{cmd.airspeed_m_s:.2f} m/s outside [{env.airspeed_min_m_s:g}, "
                            f"{env.airspeed_max_m_s:g}]")
    return None


def _attitude(env: Envelope, cmd: AttitudeTarget) -> Refusal | None:
    if abs(math.degrees(cmd.roll_rad)) > env.bank_max_deg + EPS:
        return "bank", f"roll {math.degrees(cmd.roll_rad):.1f} deg beyond {env.bank_max_deg:g}"
    if cmd.use_pitch and not (env.pitch_min_deg - EPS <= math.degrees(cmd.pitch_rad)
                              <= env.pitch_max_deg + EPS):
        return "pitch", (f"pitch {math.degrees(cmd.pitch_rad):.1f} deg outside "
                         f"[{env.pitch_min_deg:g}, {env.pitch_max_deg:g}]")
    return None


def _velocity(env: Envelope, cmd: PositionTarget) -> Refusal | None:
    if not cmd.use_velocity:
        return None
    speed = math.hypot(cmd.vel_east_m_s, cmd.vel_north_m_s, cmd.vel_up_m_s)
    if speed > env.airspeed_max_m_s + WIND_ALLOWANCE_M_S:
        return "speed", (f"velocity {speed:.1f} m/s beyond airspeed max "
                         f"{env.airspeed_max_m_s:g} + {WIND_ALLOWANCE_M_S:g} (wind)")
    return None


# the envelope's own limits, by command type (the height and distance hold for all)
ENVELOPE_CHECKS: dict[type, Callable[[Envelope, object], Refusal | None]] = {
    ChangeSpeed: _airspeed, AttitudeTarget: _attitude, PositionTarget: _velocity}


def envelope_violation(envelope: Envelope | None, window: HeightWindow,
                       cmd: object) -> Refusal | None:
    """(reason, detail) if ``cmd`` leaves the height ``window``, goes farther than
    MAX_DISTANCE_M from home, or leaves ``envelope`` (None: no envelope known yet)."""
    lo, hi = window
    up = getattr(cmd, "up_m", None)
    if up is not None and not lo <= up <= hi:
        return "altitude", f"{up:.1f} m above home outside [{lo:g}, {hi:g}]"
    east, north = getattr(cmd, "east_m", None), getattr(cmd, "north_m", None)
    if east is not None and north is not None and math.hypot(east, north) > MAX_DISTANCE_M:
        return "distance", f"{math.hypot(east, north):.0f} m from home"
    check = ENVELOPE_CHECKS.get(type(cmd))
    if check is None or envelope is None:
        return None
    return check(envelope, cmd)


def refusal(envelope: Envelope | None, window: HeightWindow, cmd: object) -> Refusal | None:
    """(reason, message) if ``cmd`` must not be sent: NONFINITE for a field that is not
    finite, else the reason of ``envelope_violation``."""
    try:
        check_finite(cmd)
    except CommandError as exc:
        return NONFINITE, str(exc)
    problem = envelope_violation(envelope, window, cmd)
    if problem is None:
        return None
    return problem[0], f"{type(cmd).__name__} outside the envelope: {problem[1]}"
