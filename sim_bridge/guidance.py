"""Guidance for the simulated fixed-wing: lateral path following and a total-energy
speed/height controller, producing the acceleration command for the plant. Pure.

Frame: x east, y north, z up (metres about home), as in sim_bridge.plant.

Lateral: a vector-field path follower in the NPFG spirit. For a straight line, a
circle or a bare course, a desired ground course is formed from the path bearing plus
a bounded correction toward the path, and the lateral acceleration is a feed-forward
(V^2 / R for circles) plus a proportional term on the course error. Far from a loiter
circle the field points at the centre, so "fly to the point, then circle it" needs no
separate logic. The lateral demand is bounded by g tan(bank_max) and a_max.

Longitudinal (TECS-style structure): a height-rate demand from the height error and a
speed-rate demand from the airspeed error, with speed given priority when the aircraft
is slow (underspeed protection: the climb demand is withdrawn). Because the plant is a
kinematic point mass (gravity enters the power, not the motion), the thrust channel is
the acceleration along the velocity and the pitch channel the acceleration normal to
it in the vertical plane; climb and dive rates stay inside the path-angle limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planner.settings import FixedWingSettings
from sim_bridge.plant import PlantCommand, PlantState


@dataclass(frozen=True)
class GuidanceGains:
    course_gain_1_s: float = 0.8  # lateral acceleration per (rad of course error * m/s)
    approach_gain: float = 1.2  # slope of the approach angle vs normalised path error
    line_lookahead_s: float = 6.0  # line following: path error scale = V * this
    height_gain_1_s: float = 0.25  # height-rate demand per metre of height error
    speed_gain_1_s: float = 0.6  # speed-rate demand per m/s of speed error
    path_angle_gain_1_s: float = 1.2  # normal acceleration per rad of path-angle error
    climb_fraction: float = 0.8  # fraction of the airframe's path-angle limit used


@dataclass(frozen=True)
class LateralTarget:
    """What the lateral channel tracks. kind: 'loiter' | 'line' | 'course' | 'bank'."""

    kind: str = "loiter"
    east_m: float = 0.0  # loiter centre, or line end point
    north_m: float = 0.0
    radius_m: float = 80.0
    clockwise: bool = True
    origin_east_m: float = 0.0  # line start point
    origin_north_m: float = 0.0
    course_rad: float = 0.0  # 'course': compass course, clockwise from north
    bank_rad: float = 0.0  # 'bank': commanded roll (right positive)


@dataclass(frozen=True)
class LongitudinalTarget:
    up_m: float = 100.0
    airspeed_m_s: float = 15.0
    pitch_rad: float | None = None  # attitude override: flight-path angle demand
    max_climb_rate_m_s: float | None = None  # optional extra limit on |height rate|


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


class Guidance:
    """Computes the plant acceleration command from the state and the targets."""

    def __init__(self, airframe: FixedWingSettings, gains: GuidanceGains | None = None) -> None:
        self.af = airframe
        self.gains = gains or GuidanceGains()

    # -- lateral --------------------------------------------------------------------
    def desired_course(self, state: PlantState, target: LateralTarget) -> tuple[float, float]:
        """(desired compass course rad, feed-forward lateral acceleration, right +)."""
        g = self.gains
        px, py = state.east_m, state.north_m
        vg = math.hypot(state.ground_vel_east_m_s, state.ground_vel_north_m_s)
        if target.kind == "course":
            return target.course_rad, 0.0
        if target.kind == "line":
            ox, oy = target.origin_east_m, target.origin_north_m
            dx, dy = target.east_m - ox, target.north_m - oy
            length = math.hypot(dx, dy)
            if length < 1e-3:
                return math.atan2(target.east_m - px, target.north_m - py), 0.0
            bearing = math.atan2(dx, dy)
            # cross-track error, positive when the aircraft is right of the line
            cross = ((px - ox) * dy - (py - oy) * dx) / length
            scale = max(vg, 1.0) * g.line_lookahead_s
            return bearing - math.atan(g.approach_gain * cross / scale), 0.0
        # loiter
        rx, ry = px - target.east_m, py - target.north_m
        dist = math.hypot(rx, ry)
        radius = max(target.radius_m, 1.0)
        if dist < 1e-3:
            return state.yaw_rad, 0.0
        radial = math.atan2(rx, ry)  # bearing from the centre to the aircraft
        sign = 1.0 if target.clockwise else -1.0
        tangent = radial + sign * math.pi / 2
        err = (dist - radius) / radius  # > 0 outside the circle
        correction = math.atan(g.approach_gain * 2.0 * err)  # up to 90 deg toward centre
        ff = sign * vg * vg / radius if abs(err) < 0.5 else 0.0
        return tangent + sign * correction, ff

    def lateral_accel(self, state: PlantState, target: LateralTarget) -> float:
        """Lateral acceleration demand, m/s^2, positive to the right."""
        lim = min(self.af.gravity_m_s2 * math.tan(math.radians(self.af.bank_max_deg)),
                  self.af.a_max_m_s2)
        if target.kind == "bank":
            bank = float(np.clip(target.bank_rad, -math.radians(self.af.bank_max_deg),
                                 math.radians(self.af.bank_max_deg)))
            return float(np.clip(self.af.gravity_m_s2 * math.tan(bank), -lim, lim))
        course_dem, ff = self.desired_course(state, target)
        vg_e, vg_n = state.ground_vel_east_m_s, state.ground_vel_north_m_s
        vg = math.hypot(vg_e, vg_n)
        course = math.atan2(vg_e, vg_n) if vg > 0.5 else state.yaw_rad
        err = _wrap(course_dem - course)
        demand = ff + self.gains.course_gain_1_s * max(vg, 1.0) * err
        return float(np.clip(demand, -lim, lim))

    # -- longitudinal ----------------------------------------------------------------
    def longitudinal(self, state: PlantState, target: LongitudinalTarget) -> tuple[float, float]:
        """(along-velocity acceleration, normal-in-vertical-plane acceleration), m/s^2."""
        af, g = self.af, self.gains
        speed = max(state.airspeed_m_s, 1e-3)
        v_dem = float(np.clip(target.airspeed_m_s, af.v_min_m_s, af.v_max_m_s))
        max_climb = g.climb_fraction * af.sin_climb_max * speed
        max_sink = g.climb_fraction * af.sin_dive_max * speed
        if target.max_climb_rate_m_s is not None:
            max_climb = min(max_climb, target.max_climb_rate_m_s)
            max_sink = min(max_sink, target.max_climb_rate_m_s)
        hdot_dem = float(np.clip(g.height_gain_1_s * (target.up_m - state.up_m),
                                 -max_sink, max_climb))
        vdot_dem = float(np.clip(g.speed_gain_1_s * (v_dem - speed),
                                 -af.a_max_m_s2, af.a_max_m_s2))
        # Underspeed protection: trade the climb demand for speed when slow.
        if speed < v_dem - 2.0 and hdot_dem > 0:
            hdot_dem *= max(0.0, 1.0 - (v_dem - 2.0 - speed) / 3.0)
        # Thrust channel: the speed-rate demand. Path channel: the height-rate demand as
        # a flight-path angle. (The plant is kinematic: gravity shows up in the power,
        # not in the motion, so no energy is traded between the channels here.)
        a_along = vdot_dem
        if target.pitch_rad is not None:
            gamma_dem = float(target.pitch_rad)
        else:
            gamma_dem = math.asin(float(np.clip(hdot_dem / speed, -af.sin_dive_max,
                                                af.sin_climb_max)))
        gamma_dem = float(np.clip(gamma_dem, -math.asin(af.sin_dive_max * g.climb_fraction),
                                  math.asin(af.sin_climb_max * g.climb_fraction)))
        gamma = math.asin(float(np.clip(state.air_vel_up_m_s / speed, -1.0, 1.0)))
        a_normal = g.path_angle_gain_1_s * speed * (gamma_dem - gamma)
        return a_along, a_normal

    # -- composition -----------------------------------------------------------------
    def command(self, state: PlantState, lateral: LateralTarget,
                longitudinal: LongitudinalTarget, motor_enabled: bool = True,
                along_override_m_s2: float | None = None) -> PlantCommand:
        """The acceleration command, allocated within a_max: turn, then path, then speed."""
        af = self.af
        v = state.air_velocity_m_s
        speed = float(np.linalg.norm(v))
        if speed < 1e-3:
            h = state.yaw_rad
            t_hat = np.array([math.sin(h), math.cos(h), 0.0])
        else:
            t_hat = v / speed
        right = np.array([t_hat[1], -t_hat[0], 0.0])
        rn = float(np.linalg.norm(right))
        right = right / rn if rn > 1e-9 else np.array([math.cos(state.yaw_rad),
                                                       -math.sin(state.yaw_rad), 0.0])
        normal = np.cross(right, t_hat)  # up-ish, perpendicular to the velocity
        a_lat = self.lateral_accel(state, lateral)
        a_along, a_normal = self.longitudinal(state, longitudinal)
        if along_override_m_s2 is not None:
            a_along = along_override_m_s2
        budget = af.a_max_m_s2
        a_lat = float(np.clip(a_lat, -budget, budget))
        rest = math.sqrt(max(budget**2 - a_lat**2, 0.0))
        a_normal = float(np.clip(a_normal, -rest, rest))
        rest = math.sqrt(max(rest**2 - a_normal**2, 0.0))
        a_along = float(np.clip(a_along, -rest, rest))
        acc = a_lat * right + a_normal * normal + a_along * t_hat
        return PlantCommand(float(acc[0]), float(acc[1]), float(acc[2]), motor_enabled)
