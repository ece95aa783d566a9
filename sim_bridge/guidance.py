"""Guidance of the simulated autopilot: navigation targets -> bank, flight-path angle
and thrust for sim_bridge.plant, after ArduPlane's L1 and TECS (docs/simulator.md,
*Guidance*)."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from sim_bridge.airframes import Airframe
from sim_bridge.plant import PlantCommand, PlantState, eas2tas
from sim_bridge.tecs import AirspeedFilter, Tecs, TecsInput, TecsParams

__all__ = ["Guidance", "GuidanceLimits", "LateralTarget", "LongitudinalTarget", "eas2tas"]

ALT_TARGET_PERIOD_S = 0.1  # ArduPlane's adjust_altitude_target task runs at 10 Hz (Plane.cpp)


@dataclass(frozen=True)
class GuidanceLimits:
    """The autopilot parameters guidance reads, in SI units."""

    roll_limit_rad: float = math.radians(65.0)
    pitch_max_rad: float = math.radians(25.0)
    pitch_min_rad: float = math.radians(-20.0)
    airspeed_min_m_s: float = 10.0  # EAS
    airspeed_max_m_s: float = 30.0
    l1_period_s: float = 15.0
    l1_damping: float = 0.75
    climb_max_m_s: float = 5.0
    sink_max_m_s: float = 5.0
    time_const_s: float = 5.0
    throttle_max: float = 1.0
    heading_p: float = math.radians(50.0)  # bank (rad) per rad of course error
    eas2tas: float = 1.0
    stall_prevention: bool = True
    tecs: TecsParams | None = None  # None: ArduPlane's defaults with the limits above


@dataclass(frozen=True)
class LateralTarget:
    """What the lateral channel tracks. kind: 'loiter' | 'line' | 'course' | 'course_p' |
    'bank'."""

    kind: str = "loiter"
    east_m: float = 0.0  # loiter centre, or the line's end point
    north_m: float = 0.0
    radius_m: float = 80.0
    clockwise: bool = True
    course_rad: float = 0.0  # 'course' / 'course_p': compass course, clockwise from north
    bank_rad: float = 0.0  # 'bank': commanded roll (right positive)
    accel_limit_m_s2: float = 1e3  # 'course_p': lateral-acceleration limit
    use_heading: bool = False  # 'course_p': hold the heading instead of the ground course
    origin_east_m: float = 0.0  # 'line': start point
    origin_north_m: float = 0.0


@dataclass(frozen=True)
class LongitudinalTarget:
    up_m: float = 100.0
    airspeed_m_s: float = 22.0  # equivalent airspeed demand
    pitch_rad: float | None = None  # attitude override
    max_climb_rate_m_s: float | None = None  # optional extra limit on the demand slew
    thrust_fraction: float | None = None  # throttle override 0..1
    takeoff: bool = False  # TECS flight stage TAKEOFF


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


class Guidance:
    """Navigation targets -> PlantCommand. One instance per autopilot (it keeps the
    slewed height and speed demands and the L1 indecision memory)."""

    def __init__(self, airframe: Airframe) -> None:
        self.af = airframe
        self.reset()

    def reset(self) -> None:
        self._t_last: float | None = None
        self._h_cmd: float | None = None  # height fed to TECS (slewed at a commanded rate)
        self._h_cmd_t_s = -math.inf  # when the slewed height was last moved
        self._last_nu = 0.0
        self.tecs = Tecs()
        self.airspeed_sensor = AirspeedFilter()

    @property
    def airspeed_estimate_m_s(self) -> float:
        """The autopilot's filtered equivalent airspeed (NaN before the first reading)."""
        return self.airspeed_sensor.value

    # -- lateral --------------------------------------------------------------------
    def _l1_loiter(self, s: PlantState, tgt: LateralTarget, lim: GuidanceLimits) -> float:
        """Lateral acceleration demand (right positive) of the L1 loiter law."""
        period, zeta = lim.l1_period_s, lim.l1_damping
        radius = max(tgt.radius_m, 1.0) * lim.eas2tas**2
        direction = 1.0 if tgt.clockwise else -1.0
        omega = 2.0 * math.pi / period
        kx, kv, k_l1 = omega * omega, 2.0 * zeta * omega, 4.0 * zeta * zeta
        # north-east components, as the L1 law is written
        vn, ve = s.ground_vel_north_m_s, s.ground_vel_east_m_s
        gs = max(math.hypot(vn, ve), 1.0)
        l1_dist = zeta * period * gs / math.pi
        rn, re = s.north_m - tgt.north_m, s.east_m - tgt.east_m
        dist = math.hypot(rn, re)
        if dist > 0.1:
            un, ue = rn / dist, re / dist
        elif math.hypot(vn, ve) > 0.1:
            un, ue = vn / math.hypot(vn, ve), ve / math.hypot(vn, ve)
        else:
            un, ue = math.cos(s.yaw_rad), math.sin(s.yaw_rad)
        cross_vel = un * ve - ue * vn  # velocity across the radial
        inbound_vel = -(un * vn + ue * ve)  # velocity along the radial, toward the centre
        nu = math.atan2(cross_vel, inbound_vel)
        bearing_to_centre = math.atan2(-ue, -un)
        if (abs(nu) > 0.9 * math.pi and abs(self._last_nu) > 0.9 * math.pi
                and abs(_wrap(bearing_to_centre - s.yaw_rad)) > math.radians(120)
                and nu * self._last_nu < 0):
            nu = self._last_nu  # keep the earlier turn decision when pointing away
        self._last_nu = nu
        nu = _clip(nu, -math.pi / 2, math.pi / 2)
        capture = k_l1 * gs * gs / l1_dist * math.sin(nu)
        radial_err = dist - radius
        pd = radial_err * kx + (-inbound_vel) * kv
        tangent_vel = cross_vel * direction
        if inbound_vel < 0 and tangent_vel < 0:
            pd = max(pd, 0.0)  # flying the wrong way round: do not turn further away
        centripetal = tangent_vel * tangent_vel / max(0.5 * radius, radius + radial_err)
        circle = direction * (pd + centripetal)
        if radial_err > 0 and direction * capture < direction * circle:
            return capture
        return circle

    def _l1_line(self, s: PlantState, tgt: LateralTarget, lim: GuidanceLimits) -> float:
        """L1 track of the line origin -> end (update_waypoint without the integrator)."""
        zeta = lim.l1_damping
        vn, ve = s.ground_vel_north_m_s, s.ground_vel_east_m_s
        gs = max(math.hypot(vn, ve), 0.1)
        l1_dist = zeta * lim.l1_period_s * gs / math.pi
        an, ae = tgt.north_m - tgt.origin_north_m, tgt.east_m - tgt.origin_east_m
        length = math.hypot(an, ae)
        if length < 1e-6:
            an, ae = tgt.north_m - s.north_m, tgt.east_m - s.east_m
            length = max(math.hypot(an, ae), 1e-6)
        an, ae = an / length, ae / length
        rn, re = s.north_m - tgt.origin_north_m, s.east_m - tgt.origin_east_m
        cross_err = rn * ae - re * an  # > 0 right of the line
        nu2 = math.atan2(vn * ae - ve * an, vn * an + ve * ae)
        nu1 = math.asin(_clip(cross_err / max(l1_dist, 0.1), -0.7071, 0.7071))
        nu = _clip(nu1 + nu2, -math.pi / 2, math.pi / 2)
        return 4.0 * zeta * zeta * gs * gs / l1_dist * math.sin(nu)

    def _l1_heading(self, s: PlantState, course: float, lim: GuidanceLimits) -> float:
        omega_a = math.sqrt(2.0) * math.pi / lim.l1_period_s
        nu = _clip(_wrap(course - s.yaw_rad), -math.pi / 2, math.pi / 2)
        return 2.0 * math.sin(nu) * s.groundspeed_m_s * omega_a

    def bank_demand(self, s: PlantState, tgt: LateralTarget, lim: GuidanceLimits) -> float:
        """The autopilot's nav roll, rad (right positive), all limits applied."""
        g = self.af.gravity_m_s2
        roll_lim = lim.roll_limit_rad
        if tgt.kind == "bank":
            bank = tgt.bank_rad
        elif tgt.kind == "course_p":
            reference = s.yaw_rad if tgt.use_heading else s.course_rad
            bank_lim = min(math.atan(max(tgt.accel_limit_m_s2, 0.05) / g), roll_lim)
            bank = _clip(lim.heading_p * _wrap(tgt.course_rad - reference), -bank_lim,
                         bank_lim)
        else:
            if tgt.kind == "loiter":
                accel = self._l1_loiter(s, tgt, lim)
            elif tgt.kind == "line":
                accel = self._l1_line(s, tgt, lim)
            elif tgt.kind == "course":
                accel = self._l1_heading(s, tgt.course_rad, lim)
            else:
                raise ValueError(f"unknown lateral target kind {tgt.kind!r}")
            bank = math.cos(s.pitch_rad) * math.atan(accel / g)
        bank = _clip(bank, -roll_lim, roll_lim)
        if lim.stall_prevention:  # ArduPlane update_load_factor
            eas = s.airspeed_m_s / lim.eas2tas
            n_max = (eas / max(lim.airspeed_min_m_s, 1.0)) ** 2
            if n_max <= 1.0:
                stall_lim = math.radians(25.0)
            else:
                stall_lim = math.acos(1.0 / n_max)
            bank = _clip(bank, -stall_lim, stall_lim)
        return bank

    # -- longitudinal ----------------------------------------------------------------
    def _dt(self, t_s: float) -> float:
        dt = 0.0 if self._t_last is None else _clip(t_s - self._t_last, 0.0, 1.0)
        self._t_last = t_s
        return dt

    def tecs_params(self, lim: GuidanceLimits) -> TecsParams:
        """The TECS tuning: ``lim.tecs`` with the limits' pitch, speed and rate bounds."""
        base = lim.tecs or TecsParams()
        return replace(base, climb_max_m_s=lim.climb_max_m_s, sink_max_m_s=lim.sink_max_m_s,
                       time_const_s=lim.time_const_s, throttle_max=lim.throttle_max,
                       pitch_max_rad=min(base.pitch_max_rad, lim.pitch_max_rad),
                       pitch_min_rad=max(base.pitch_min_rad, lim.pitch_min_rad),
                       airspeed_min_m_s=lim.airspeed_min_m_s,
                       airspeed_max_m_s=lim.airspeed_max_m_s,
                       stall_prevention=lim.stall_prevention)

    def tecs_input(self, s: PlantState, tgt: LongitudinalTarget, lim: GuidanceLimits,
                   dt: float) -> TecsInput:
        """What TECS reads this step; slews the height demand at a commanded rate."""
        if self._h_cmd is None:
            self._h_cmd = s.up_m
        rate = tgt.max_climb_rate_m_s
        if rate is None:
            self._h_cmd = tgt.up_m
        elif s.t_s - self._h_cmd_t_s >= ALT_TARGET_PERIOD_S - 1e-9:
            # ArduPlane's GUIDED altitude slew (ModeGuided::update_target_altitude, 10 Hz):
            # the interim target is the current height moved by at most rate x period
            step = rate * min(s.t_s - self._h_cmd_t_s, 1.0)
            self._h_cmd = _clip(tgt.up_m, s.up_m - step, s.up_m + step)
            self._h_cmd_t_s = s.t_s
        v = max(s.airspeed_m_s, 1.0)
        eas = s.pitot_airspeed_m_s
        if not math.isfinite(eas):
            eas = v / lim.eas2tas
        eas = self.airspeed_sensor.update(s.t_s, eas)
        vel_dot = (s.accel_east_m_s2 * s.air_vel_east_m_s + s.accel_north_m_s2
                   * s.air_vel_north_m_s + s.accel_up_m_s2 * s.air_vel_up_m_s) / v
        return TecsInput(height_m=s.up_m, climb_rate_m_s=s.ground_vel_up_m_s, eas_m_s=eas,
                         eas2tas=lim.eas2tas, vel_dot_m_s2=vel_dot, roll_rad=s.roll_rad,
                         load_factor=1.0 / max(math.cos(s.roll_rad), 0.1),
                         hgt_dem_m=self._h_cmd, eas_dem_m_s=tgt.airspeed_m_s,
                         takeoff=tgt.takeoff)

    def longitudinal(self, s: PlantState, tgt: LongitudinalTarget, lim: GuidanceLimits,
                     dt: float) -> tuple[float, float]:
        """(flight-path angle demand rad, thrust demand N)."""
        af = self.af
        self.tecs.params = self.tecs_params(lim)
        x = self.tecs_input(s, tgt, lim, dt)
        t_max = af.thrust_max_n
        if not self.tecs.ready:  # airborne start: trimmed as the plant is
            self.tecs.trim(x, s.pitch_rad, _clip(s.thrust_n / t_max, 0.0, 1.0))
        pitch, throttle = self.tecs.update(x, dt, s.pitch_rad)
        if tgt.thrust_fraction is not None:
            throttle = _clip(tgt.thrust_fraction, 0.0, 1.0)
        if tgt.pitch_rad is not None:
            pitch = tgt.pitch_rad
        alpha = s.pitch_rad - s.path_angle_rad
        pitch = _clip(pitch, lim.pitch_min_rad, lim.pitch_max_rad)
        return pitch - alpha, throttle * t_max

    # -- composition -----------------------------------------------------------------
    def command(self, state: PlantState, lateral: LateralTarget,
                longitudinal: LongitudinalTarget, limits: GuidanceLimits | None = None,
                motor_enabled: bool = True) -> PlantCommand:
        lim = limits or GuidanceLimits()
        dt = self._dt(state.t_s)
        bank = self.bank_demand(state, lateral, lim)
        gamma, thrust = self.longitudinal(state, longitudinal, lim, dt)
        return PlantCommand(bank, gamma, thrust if motor_enabled else 0.0, motor_enabled)
