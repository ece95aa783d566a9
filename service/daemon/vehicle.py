"""Plain values the MAVLink side hands to the loop: the vehicle's state in the planner's
frame (converted once, at the edge, by mavlink_io) and the autopilot's flight envelope.
No I/O here."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

FLAVORS = ("ardupilot", "px4")


@dataclass(frozen=True)
class VehicleState:
    """The monitor as last reported. Frame: x east, y north, z up, metres about home.

    ``t_s`` is the daemon's monotonic clock when the position was received. Fields the
    autopilot has not reported yet are NaN (never guessed).
    """

    t_s: float
    east_m: float
    north_m: float
    up_m: float
    vel_east_m_s: float
    vel_north_m_s: float
    vel_up_m_s: float
    roll_rad: float = math.nan
    pitch_rad: float = math.nan
    yaw_rad: float = math.nan  # compass heading, clockwise from north
    airspeed_m_s: float = math.nan
    battery_j: float = math.nan  # energy left, J (from BATTERY_STATUS)
    battery_remaining_pct: float = math.nan
    armed: bool = False
    airborne: bool = False
    custom_mode: int = -1
    mode_name: str = ""
    flavor: str = ""

    @property
    def position_m(self) -> np.ndarray:
        return np.array([self.east_m, self.north_m, self.up_m])

    @property
    def velocity_m_s(self) -> np.ndarray:
        return np.array([self.vel_east_m_s, self.vel_north_m_s, self.vel_up_m_s])

    @property
    def groundspeed_m_s(self) -> float:
        return math.hypot(self.vel_east_m_s, self.vel_north_m_s)

    @property
    def finite(self) -> bool:
        return bool(np.all(np.isfinite(np.concatenate([self.position_m, self.velocity_m_s]))))

    def carried_to(self, t_s: float, max_age_s: float) -> VehicleState:
        """The position carried along the velocity from ``self.t_s`` to ``t_s`` (at most
        ``max_age_s`` ahead; an older sample is carried that far only, a sample from
        the future not at all), every other field as it is."""
        age = min(max(t_s - self.t_s, 0.0), max_age_s)
        if not (age > 0.0 and self.finite):
            return self
        return replace(self, t_s=self.t_s + age, east_m=self.east_m + age * self.vel_east_m_s,
                       north_m=self.north_m + age * self.vel_north_m_s,
                       up_m=self.up_m + age * self.vel_up_m_s)


@dataclass(frozen=True)
class Envelope:
    """The flight envelope the planner must stay inside.

    Built from the autopilot's parameters (ArduPlane AIRSPEED_MIN/MAX/CRUISE,
    ROLL_LIMIT_DEG, PTCH_LIM_MAX_DEG/MIN_DEG, WP_LOITER_RAD; PX4 FW_AIRSPD_MIN/MAX/TRIM,
    FW_R_LIM, FW_P_LIM_MAX/MIN, NAV_LOITER_RAD) and the configured vehicle model: the
    tighter of the two wins. ``sources`` says, per limit, where it came from.
    """

    airspeed_min_m_s: float
    airspeed_max_m_s: float
    airspeed_cruise_m_s: float
    bank_max_deg: float
    pitch_max_deg: float
    pitch_min_deg: float  # negative: nose down
    loiter_radius_m: float
    # the altitude window commands stay in, metres above home: the planner's
    # [z_min_m, z_max_m], the floor raised to clear the target (loop_commands)
    up_min_m: float = -math.inf
    up_max_m: float = math.inf
    params: dict[str, float] = field(default_factory=dict)  # raw autopilot values read
    sources: dict[str, str] = field(default_factory=dict)  # limit -> "autopilot NAME" | "config"

    def clamp_up_m(self, up_m: float) -> float:
        """``up_m`` inside the altitude window."""
        return min(max(up_m, self.up_min_m), max(self.up_min_m, self.up_max_m))
