"""Exact point-mass fixed-wing plant for the simulator. Pure computation, no I/O.

Frame: the planner's local frame, x east, y north, z up, metres about home (ground
level at home is z = 0). The state velocity is the AIR-relative velocity; the ground
velocity adds the steady wind and the gusts.

Contract: ``plant.step(command, dt_s) -> PlantState``. The command is an acceleration
of the air-relative velocity (what guidance asks for); the plant enforces the
airframe's limits in this order: bank (lateral acceleration <= g tan(bank_max)),
|a| <= a_max, airspeed in [v_min, v_max], flight-path angle within the climb and dive
limits (v_z / |v| in [-sin_dive_max, sin_climb_max]). The acceleration actually
applied is reported in the state (``accel_*``).

Energy: battery energy changes by the integral of (harvest - propulsion power), with
propulsion the exact model of planner.power (max(0, F V) by default) and harvest (5)
of planner.power.solar_power_w at the plant altitude z (the planner's convention).
Within an internal sub-step the acceleration is constant, so the velocity is linear in
time and the integral is taken with Simpson's rule on the sub-step. Energy is capped
at the capacity (surplus harvest is shed) and floored at zero.

On the ground (z = 0, not yet flying) induced drag is absent (the wheels carry the
weight) and the aircraft lifts off once its airspeed reaches ``liftoff_speed_m_s``
and the command asks to climb.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from planner.power import propulsion_power_w, solar_power_w
from planner.settings import BatterySettings, FixedWingSettings, SolarSettings


@dataclass(frozen=True)
class PlantSettings:
    """Plant configuration: the airframe, power models and disturbances."""

    airframe: FixedWingSettings = field(default_factory=FixedWingSettings)
    solar: SolarSettings = field(default_factory=SolarSettings)
    battery: BatterySettings = field(default_factory=BatterySettings)
    power_mode: str = "clip"
    internal_step_s: float = 0.02
    wind_east_m_s: float = 0.0
    wind_north_m_s: float = 0.0
    gust_sigma_m_s: float = 0.0  # stationary std of each horizontal gust component
    gust_tau_s: float = 3.0  # correlation time of the gusts (first-order Gauss-Markov)
    gps_sigma_m: float = 0.0  # std of the GPS position noise per axis
    liftoff_speed_m_s: float | None = None  # None: 1.3 v_min
    ground_friction_m_s2: float = 0.5  # rolling deceleration with the motor off
    seed: int = 0

    def __post_init__(self) -> None:
        if not self.internal_step_s > 0:
            raise ValueError("plant.internal_step_s must be > 0")
        if self.gust_sigma_m_s < 0 or self.gps_sigma_m < 0 or not self.gust_tau_s > 0:
            raise ValueError("plant gust/gps noise parameters must be >= 0 (tau > 0)")


@dataclass(frozen=True)
class PlantCommand:
    """Acceleration of the air-relative velocity requested by guidance, m/s^2 (ENU)."""

    accel_east_m_s2: float = 0.0
    accel_north_m_s2: float = 0.0
    accel_up_m_s2: float = 0.0
    motor_enabled: bool = True  # False (disarmed): no thrust, the plant glides/rolls


@dataclass(frozen=True)
class PlantState:
    t_s: float
    east_m: float
    north_m: float
    up_m: float
    air_vel_east_m_s: float
    air_vel_north_m_s: float
    air_vel_up_m_s: float
    ground_vel_east_m_s: float
    ground_vel_north_m_s: float
    ground_vel_up_m_s: float
    accel_east_m_s2: float
    accel_north_m_s2: float
    accel_up_m_s2: float
    airspeed_m_s: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float  # compass heading of the air velocity, clockwise from north
    battery_j: float
    propulsion_power_w: float
    harvest_w: float
    on_ground: bool
    gps_east_m: float
    gps_north_m: float
    gps_up_m: float

    @property
    def position_m(self) -> np.ndarray:
        return np.array([self.east_m, self.north_m, self.up_m])

    @property
    def air_velocity_m_s(self) -> np.ndarray:
        return np.array([self.air_vel_east_m_s, self.air_vel_north_m_s, self.air_vel_up_m_s])

    @property
    def ground_velocity_m_s(self) -> np.ndarray:
        return np.array([self.ground_vel_east_m_s, self.ground_vel_north_m_s,
                         self.ground_vel_up_m_s])

    @property
    def accel_m_s2(self) -> np.ndarray:
        return np.array([self.accel_east_m_s2, self.accel_north_m_s2, self.accel_up_m_s2])


def _norm(v: np.ndarray) -> float:
    return float(math.sqrt(float(v @ v)))


class FixedWingPlant:
    """The exact point-mass plant; deterministic for ``settings.seed``."""

    def __init__(self, settings: PlantSettings, position_m=(0.0, 0.0, 0.0),
                 air_velocity_m_s=(0.0, 0.0, 0.0), battery_j: float | None = None,
                 on_ground: bool | None = None, heading_deg: float = 0.0) -> None:
        self.settings = settings
        af = settings.airframe
        self._rng = np.random.default_rng(settings.seed)
        self._p = np.asarray(position_m, dtype=float).copy()
        self._v = np.asarray(air_velocity_m_s, dtype=float).copy()
        self._a = np.zeros(3)
        self._t = 0.0
        self._gust = np.zeros(2)
        self._gps_err = np.zeros(3)
        self._on_ground = (self._p[2] <= 0.0) if on_ground is None else bool(on_ground)
        if not self._on_ground:
            speed = _norm(self._v)
            if speed < af.v_min_m_s:
                h = math.radians(heading_deg) if speed < 1e-6 else None
                direction = (np.array([math.sin(h), math.cos(h), 0.0]) if h is not None
                             else self._v / speed)
                self._v = direction * af.v_min_m_s
        self._heading = math.radians(heading_deg)
        if _norm(self._v[:2]) > 0.5:
            self._heading = math.atan2(self._v[0], self._v[1])
        self._battery = settings.battery.capacity_j if battery_j is None else float(battery_j)
        self._power = 0.0
        self._harvest = float(solar_power_w(self._p[2], settings.solar))
        self._state = self._make_state()

    # -- public ---------------------------------------------------------------------
    @property
    def state(self) -> PlantState:
        return self._state

    @property
    def liftoff_speed_m_s(self) -> float:
        s = self.settings
        return s.liftoff_speed_m_s or 1.3 * s.airframe.v_min_m_s

    def set_battery_capacity_j(self, capacity_j: float) -> None:
        """Swap in a battery of ``capacity_j`` (same reserve fraction), fully charged."""
        self.settings = replace(self.settings,
                                battery=replace(self.settings.battery, capacity_j=capacity_j))
        self.set_battery_j(capacity_j)

    def set_battery_j(self, battery_j: float) -> None:
        self._battery = float(battery_j)
        self._state = self._make_state()

    def step(self, command: PlantCommand, dt_s: float) -> PlantState:
        """Advance by ``dt_s`` seconds under ``command``; returns the new state."""
        if not (math.isfinite(dt_s) and dt_s >= 0):
            raise ValueError(f"dt_s must be finite and >= 0, got {dt_s!r}")
        cmd = np.array([command.accel_east_m_s2, command.accel_north_m_s2,
                        command.accel_up_m_s2], dtype=float)
        if not np.all(np.isfinite(cmd)):
            cmd = np.zeros(3)
        n = int(math.ceil(dt_s / self.settings.internal_step_s - 1e-9))
        for _ in range(n):
            self._substep(cmd, dt_s / n, command.motor_enabled)
        self._state = self._make_state()
        return self._state

    # -- internals ------------------------------------------------------------------
    def _limit_accel(self, cmd: np.ndarray, dt: float) -> np.ndarray:
        af = self.settings.airframe
        g = af.gravity_m_s2
        v = self._v
        speed = _norm(v)
        a = cmd.copy()
        if speed > 1e-6:
            t_hat = v / speed
            # Bank limit: the horizontal part of a perpendicular to the velocity.
            lat = np.array([-t_hat[1], t_hat[0], 0.0])
            lat_n = _norm(lat)
            if lat_n > 1e-9:
                lat /= lat_n
                a_lat = float(a @ lat)
                up_perp = np.array([0.0, 0.0, 1.0]) - t_hat[2] * t_hat
                support = g * _norm(up_perp) + float(a @ up_perp) / max(_norm(up_perp), 1e-9)
                lim = max(support, 0.0) * math.tan(math.radians(af.bank_max_deg))
                a = a + (float(np.clip(a_lat, -lim, lim)) - a_lat) * lat
        a_n = _norm(a)
        if a_n > af.a_max_m_s2:
            a *= af.a_max_m_s2 / a_n
        v_new = v + a * dt
        v_new = self._project_velocity(v_new)
        a = (v_new - v) / dt
        a_n = _norm(a)
        if a_n > af.a_max_m_s2:
            a *= af.a_max_m_s2 / a_n
        return a

    def _project_velocity(self, v: np.ndarray) -> np.ndarray:
        """Project an air velocity onto the flight envelope (speed and path angle)."""
        af = self.settings.airframe
        speed = _norm(v)
        h = v[:2]
        h_n = _norm(h)
        if h_n < 1e-6:
            h_dir = np.array([math.sin(self._heading), math.cos(self._heading)])
        else:
            h_dir = h / h_n
        speed = float(np.clip(speed, af.v_min_m_s, af.v_max_m_s))
        sin_g = v[2] / max(_norm(v), 1e-9)
        sin_g = float(np.clip(sin_g, -af.sin_dive_max, af.sin_climb_max))
        cos_g = math.sqrt(1.0 - sin_g * sin_g)
        return np.array([h_dir[0] * cos_g * speed, h_dir[1] * cos_g * speed, sin_g * speed])

    def _ground_substep(self, cmd: np.ndarray, dt: float, motor: bool) -> np.ndarray:
        af = self.settings.airframe
        h_dir = np.array([math.sin(self._heading), math.cos(self._heading), 0.0])
        speed = float(self._v @ h_dir)
        along = float(cmd @ h_dir) if motor else -self.settings.ground_friction_m_s2
        along = float(np.clip(along, -af.a_max_m_s2, af.a_max_m_s2))
        new_speed = float(np.clip(speed + along * dt, 0.0, af.v_max_m_s))
        if motor and new_speed >= self.liftoff_speed_m_s and cmd[2] > 0:
            self._on_ground = False
        return (new_speed - speed) / dt * h_dir

    def _power_w(self, v: np.ndarray, a: np.ndarray, on_ground: bool, motor: bool) -> float:
        if not motor:
            return 0.0
        af = self.settings.airframe
        if on_ground:
            speed = _norm(v)
            return max(0.0, af.c1_kg_m * speed**3 + af.mass_kg * float(a @ v))
        return float(propulsion_power_w(v, a, af, self.settings.power_mode))

    def _substep(self, cmd: np.ndarray, dt: float, motor: bool) -> None:
        s = self.settings
        motor = motor and self._battery > 0.0  # an empty battery drives no motor
        was_on_ground = self._on_ground
        if was_on_ground:
            a = self._ground_substep(cmd, dt, motor)
        else:
            if not motor:  # unpowered: a glide at the best the envelope allows
                cmd = cmd.copy()
                cmd[2] = min(cmd[2], -1.0)
            a = self._limit_accel(cmd, dt)
        v0 = self._v
        v_mid = v0 + 0.5 * dt * a
        v1 = v0 + dt * a
        p0 = self._p
        # Energy: Simpson on the sub-step (velocity linear, altitude quadratic).
        z_mid = p0[2] + 0.5 * dt * v0[2] + 0.125 * dt * dt * a[2]
        z1 = p0[2] + dt * v0[2] + 0.5 * dt * dt * a[2]
        powers = [self._power_w(v, a, was_on_ground, motor) for v in (v0, v_mid, v1)]
        harvests = [float(solar_power_w(z, s.solar)) for z in (p0[2], z_mid, z1)]
        net = [h - p for p, h in zip(powers, harvests, strict=True)]
        energy = dt / 6.0 * (net[0] + 4.0 * net[1] + net[2])
        self._battery = float(np.clip(self._battery + energy, 0.0, s.battery.capacity_j))
        # Wind and gusts (first-order Gauss-Markov per horizontal axis).
        if s.gust_sigma_m_s > 0:
            decay = math.exp(-dt / s.gust_tau_s)
            kick = s.gust_sigma_m_s * math.sqrt(1.0 - decay * decay)
            self._gust = decay * self._gust + kick * self._rng.standard_normal(2)
        wind = np.array([s.wind_east_m_s + self._gust[0], s.wind_north_m_s + self._gust[1],
                         0.0])
        if was_on_ground:
            wind = np.zeros(3)  # the wheels hold the aircraft on the runway
        self._p = p0 + dt * (0.5 * (v0 + v1) + wind)
        self._v = v1
        self._a = a
        self._t += dt
        self._power = powers[2]
        self._harvest = harvests[2]
        if not was_on_ground and self._p[2] <= 0.0 and self._v[2] <= 0.0:  # touchdown
            self._on_ground = True
            self._p[2] = 0.0
            self._v = np.array([self._v[0], self._v[1], 0.0])
        if _norm(self._v[:2]) > 0.5:
            self._heading = math.atan2(self._v[0], self._v[1])
        if s.gps_sigma_m > 0:
            self._gps_err = s.gps_sigma_m * self._rng.standard_normal(3)

    def _make_state(self) -> PlantState:
        g = self.settings.airframe.gravity_m_s2
        v, a = self._v, self._a
        speed = _norm(v)
        wind = np.zeros(3) if self._on_ground else np.array(
            [self.settings.wind_east_m_s + self._gust[0],
             self.settings.wind_north_m_s + self._gust[1], 0.0])
        vg = v + wind
        pitch = math.asin(float(np.clip(v[2] / speed, -1, 1))) if speed > 1e-6 else 0.0
        roll = 0.0
        if speed > 1e-6 and not self._on_ground:
            t_hat = v / speed
            lat = np.array([-t_hat[1], t_hat[0], 0.0])
            if _norm(lat) > 1e-9:
                lat /= _norm(lat)
                up_perp = np.array([0.0, 0.0, 1.0]) - t_hat[2] * t_hat
                vertical = g * _norm(up_perp) + float(a @ up_perp) / max(_norm(up_perp), 1e-9)
                # lat points left of the track: a left turn is a negative roll
                roll = math.atan2(-float(a @ lat), max(vertical, 1e-3))
        gps = self._p + self._gps_err
        return PlantState(
            t_s=self._t, east_m=float(self._p[0]), north_m=float(self._p[1]),
            up_m=float(self._p[2]), air_vel_east_m_s=float(v[0]),
            air_vel_north_m_s=float(v[1]), air_vel_up_m_s=float(v[2]),
            ground_vel_east_m_s=float(vg[0]), ground_vel_north_m_s=float(vg[1]),
            ground_vel_up_m_s=float(vg[2]), accel_east_m_s2=float(a[0]),
            accel_north_m_s2=float(a[1]), accel_up_m_s2=float(a[2]), airspeed_m_s=speed,
            roll_rad=roll, pitch_rad=pitch, yaw_rad=self._heading % (2 * math.pi),
            battery_j=self._battery, propulsion_power_w=self._power,
            harvest_w=self._harvest, on_ground=self._on_ground,
            gps_east_m=float(gps[0]), gps_north_m=float(gps[1]), gps_up_m=float(gps[2]))


def with_airframe(settings: PlantSettings, **changes) -> PlantSettings:
    """A copy of ``settings`` with airframe fields changed (test and scenario helper)."""
    return replace(settings, airframe=replace(settings.airframe, **changes))
