"""Fixed-wing plant for the simulator: an airframe model of its own (not the planner's
point mass). Pure computation, no I/O (dynamics: docs/simulator.md, *Airframe and
plant*)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from planner.power import count_power, solar_power_w
from planner.settings import BatterySettings, SolarSettings
from sim_bridge.airframes import DEFAULT_AIRFRAME, Airframe, airframe

_MIN_AIRSPEED = 1.0  # numerical floor of the airborne airspeed, m/s


@dataclass(frozen=True)
class PlantSettings:
    """Plant configuration: the airframe, power models and disturbances. ``battery``
    None means the airframe's own pack (``Airframe.battery_capacity_j``)."""

    airframe: Airframe = field(default_factory=lambda: airframe(DEFAULT_AIRFRAME))
    solar: SolarSettings = field(default_factory=SolarSettings)
    battery: BatterySettings | None = None
    power_mode: str = "clip"
    internal_step_s: float = 0.01
    wind_east_m_s: float = 0.0
    wind_north_m_s: float = 0.0
    gust_sigma_m_s: float = 0.0  # stationary std of each horizontal gust component
    gust_tau_s: float = 3.0  # correlation time of the gusts (first-order Gauss-Markov)
    gps_sigma_m: float = 0.0  # std of the GPS position noise per axis
    seed: int = 0
    home_alt_m: float = 0.0  # home altitude AMSL: the harvest (5) is taken at up_m + this
    # Airspeed sensor: "eas" reports the equivalent airspeed; "sitl" divides by EAS2TAS
    # twice, as ArduPilot's SITL does (SIM_Aircraft.cpp update_eas_airspeed hands an EAS
    # to AP_HAL_SITL/sitl_airspeed.cpp, which converts it as if it were a TAS).
    pitot_model: str = "eas"

    def __post_init__(self) -> None:
        if self.battery is None:
            object.__setattr__(self, "battery",
                               BatterySettings(capacity_j=self.airframe.battery_capacity_j))
        if not self.internal_step_s > 0:
            raise ValueError("plant.internal_step_s must be > 0")
        if self.gust_sigma_m_s < 0 or self.gps_sigma_m < 0 or not self.gust_tau_s > 0:
            raise ValueError("plant gust/gps noise parameters must be >= 0 (tau > 0)")
        count_power(np.array([1.0]), self.power_mode)  # raises on an unknown mode
        if self.pitot_model not in ("eas", "sitl"):
            raise ValueError(f"plant.pitot_model must be 'eas' or 'sitl', got "
                             f"{self.pitot_model!r}")


@dataclass(frozen=True)
class PlantCommand:
    """What the autopilot's inner loops ask of the airframe."""

    bank_rad: float = 0.0  # right wing down positive
    path_angle_rad: float = 0.0  # flight-path angle of the air velocity, climb positive
    thrust_n: float = 0.0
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
    accel_east_m_s2: float  # acceleration of the air-relative velocity
    accel_north_m_s2: float
    accel_up_m_s2: float
    airspeed_m_s: float
    roll_rad: float
    pitch_rad: float  # path angle plus angle of attack
    yaw_rad: float  # compass heading of the air velocity, clockwise from north
    battery_j: float
    propulsion_power_w: float  # battery power drawn by the motor (T V, per power_mode)
    harvest_w: float
    on_ground: bool
    gps_east_m: float
    gps_north_m: float
    gps_up_m: float
    path_angle_rad: float = 0.0
    thrust_n: float = 0.0
    load_factor: float = 1.0
    drag_n: float = 0.0
    pitot_airspeed_m_s: float = math.nan  # what the airspeed sensor reads (EAS scale)

    @property
    def position_m(self) -> np.ndarray:
        return np.array([self.east_m, self.north_m, self.up_m])

    @property
    def air_velocity_m_s(self) -> np.ndarray:
        return np.array([self.air_vel_east_m_s, self.air_vel_north_m_s, self.air_vel_up_m_s])

    @property
    def accel_m_s2(self) -> np.ndarray:
        return np.array([self.accel_east_m_s2, self.accel_north_m_s2, self.accel_up_m_s2])

    @property
    def groundspeed_m_s(self) -> float:
        return math.hypot(self.ground_vel_east_m_s, self.ground_vel_north_m_s)

    @property
    def course_rad(self) -> float:
        """Course over ground, clockwise from north (the heading when not moving)."""
        if self.groundspeed_m_s < 0.5:
            return self.yaw_rad
        return math.atan2(self.ground_vel_east_m_s, self.ground_vel_north_m_s) % (2 * math.pi)


def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


def eas2tas(altitude_amsl_m: float) -> float:
    """sqrt(rho0 / rho) of the ISA troposphere at ``altitude_amsl_m``."""
    sigma = max(1.0 - 2.25577e-5 * altitude_amsl_m, 0.05) ** 4.2559
    return 1.0 / math.sqrt(sigma)


class FixedWingPlant:
    """The fixed-wing plant; deterministic for ``settings.seed``."""

    def __init__(self, settings: PlantSettings, position_m=(0.0, 0.0, 0.0),
                 air_velocity_m_s=(0.0, 0.0, 0.0), battery_j: float | None = None,
                 on_ground: bool | None = None, heading_deg: float = 0.0) -> None:
        self.settings = settings
        af = settings.airframe
        self._rng = np.random.default_rng(settings.seed)
        e, n, u = (float(c) for c in position_m)
        ve, vn, vu = (float(c) for c in air_velocity_m_s)
        if not all(math.isfinite(c) for c in (e, n, u, ve, vn, vu)):
            raise ValueError("plant position and velocity must be finite")
        self._e, self._n, self._u = e, n, u
        self._on_ground = (u <= 0.0) if on_ground is None else bool(on_ground)
        speed = math.sqrt(ve * ve + vn * vn + vu * vu)
        horiz = math.hypot(ve, vn)
        self._psi = math.atan2(ve, vn) if horiz > 0.5 else math.radians(heading_deg)
        self._gamma = 0.0 if self._on_ground or speed < 1e-6 else math.atan2(vu, max(horiz,
                                                                                   1e-9))
        if self._on_ground:
            self._u = max(self._u, 0.0)
            self._gamma = 0.0
            self._v = horiz
        else:
            self._v = max(speed, af.stall_speed_m_s * 1.1)
            lim = math.radians(af.path_angle_max_deg)
            self._gamma = _clip(self._gamma, -lim, lim)
        self._phi = 0.0
        # start trimmed: the thrust of steady level flight at the initial airspeed
        self._thrust = 0.0 if self._on_ground else min(af.drag_n(self._v, 1.0)
                                                       + af.mass_kg * af.gravity_m_s2
                                                       * math.sin(self._gamma),
                                                       af.thrust_max_n)
        self._t = 0.0
        self._gust = np.zeros(2)
        self._gps_err = np.zeros(3)
        cap = settings.battery.capacity_j
        self._battery = cap if battery_j is None else float(battery_j)
        self._last_cmd = PlantCommand(0.0, self._gamma, self._thrust, True)
        self._power = 0.0
        self._harvest = float(solar_power_w(self._u, settings.solar, settings.home_alt_m))
        self._state = self._make_state()

    # -- public ---------------------------------------------------------------------
    @property
    def state(self) -> PlantState:
        return self._state

    @property
    def liftoff_speed_m_s(self) -> float:
        return self.settings.airframe.liftoff_m_s

    def set_battery_capacity_j(self, capacity_j: float) -> None:
        """Swap in a battery of ``capacity_j`` (same reserve fraction), fully charged."""
        self.settings = replace(self.settings,
                                battery=replace(self.settings.battery, capacity_j=capacity_j))
        self.set_battery_j(capacity_j)

    def set_battery_j(self, battery_j: float) -> None:
        self._battery = float(battery_j)
        self._state = self._make_state()

    def step(self, command: PlantCommand, dt_s: float) -> PlantState:
        """Advance by ``dt_s`` seconds under ``command``; returns the new state. A
        non-finite command field keeps the previous command's value."""
        if not (math.isfinite(dt_s) and dt_s >= 0):
            raise ValueError(f"dt_s must be finite and >= 0, got {dt_s!r}")
        prev = self._last_cmd
        cmd = PlantCommand(
            command.bank_rad if math.isfinite(command.bank_rad) else prev.bank_rad,
            command.path_angle_rad if math.isfinite(command.path_angle_rad)
            else prev.path_angle_rad,
            command.thrust_n if math.isfinite(command.thrust_n) else prev.thrust_n,
            bool(command.motor_enabled))
        self._last_cmd = cmd
        n = int(math.ceil(dt_s / self.settings.internal_step_s - 1e-9))
        for _ in range(n):
            self._substep(cmd, dt_s / n)
        self._state = self._make_state()
        return self._state

    # -- dynamics -------------------------------------------------------------------
    def _flight_rates(self, v: float, gamma: float, phi: float, thrust: float,
                      gamma_dot_dem: float) -> tuple[float, float, float, float, float]:
        """(V_dot, gamma_dot, psi_dot, load factor, drag) in flight."""
        af = self.settings.airframe
        g = af.gravity_m_s2
        v = max(v, _MIN_AIRSPEED)
        cos_g, cos_p = math.cos(gamma), math.cos(phi)
        n_req = (cos_g + v * gamma_dot_dem / g) / max(cos_p, 1e-3)
        n_lim = af.lift_limit(v)
        if n_req > n_lim and n_lim < af.load_factor_max:  # stalled: the lift breaks
            n_lim *= af.post_stall_lift
        n = _clip(n_req, 0.0, n_lim)
        gamma_dot = g * (n * cos_p - cos_g) / v
        psi_dot = g * n * math.sin(phi) / (v * max(cos_g, 1e-3))
        drag = af.drag_n(v, n)
        v_dot = (thrust - drag) / af.mass_kg - g * math.sin(gamma)
        return v_dot, gamma_dot, psi_dot, n, drag

    def _gamma_dot_dem(self, gamma: float, cmd: PlantCommand) -> float:
        af = self.settings.airframe
        lim = math.radians(af.path_angle_max_deg)
        target = _clip(cmd.path_angle_rad, -lim, lim)
        rate = math.radians(af.path_rate_max_deg_s)
        return _clip((target - gamma) / af.path_tau_s, -rate, rate)

    def _substep(self, cmd: PlantCommand, dt: float) -> None:
        s = self.settings
        af = s.airframe
        motor = cmd.motor_enabled and self._battery > 0.0
        # actuators: motor lag (exact first order) and the rate-limited roll lag
        t_cmd = _clip(cmd.thrust_n, 0.0, af.thrust_max_n) if motor else 0.0
        thrust0 = self._thrust
        k = 1.0 - math.exp(-dt / af.thrust_tau_s)
        thrust1 = thrust0 + (t_cmd - thrust0) * k
        thrust_mid = thrust0 + (t_cmd - thrust0) * (1.0 - math.exp(-0.5 * dt / af.thrust_tau_s))
        self._thrust = thrust1
        # wind and gusts (first-order Gauss-Markov per horizontal axis)
        if s.gust_sigma_m_s > 0:
            decay = math.exp(-dt / s.gust_tau_s)
            kick = s.gust_sigma_m_s * math.sqrt(1.0 - decay * decay)
            self._gust = decay * self._gust + kick * self._rng.standard_normal(2)
        wind_e = s.wind_east_m_s + float(self._gust[0])
        wind_n = s.wind_north_m_s + float(self._gust[1])
        z0 = self._u
        if self._on_ground:
            self._ground_substep(cmd, dt, thrust_mid, motor)
            power = thrust_mid * self._v_mid
            z_mid = z0
        else:
            bank_lim = math.radians(af.bank_max_deg)
            phi_target = _clip(cmd.bank_rad, -bank_lim, bank_lim)
            rate = math.radians(af.roll_rate_max_deg_s)
            phi_dot = _clip((phi_target - self._phi) / af.roll_tau_s, -rate, rate)
            phi0 = self._phi
            phi1 = _clip(phi0 + phi_dot * dt, -bank_lim, bank_lim)
            phi_mid = 0.5 * (phi0 + phi1)
            v0, gam0, psi0 = self._v, self._gamma, self._psi
            # midpoint rule: rates at the start, then at the half step
            vd, gd, pd, _, _ = self._flight_rates(v0, gam0, phi0, thrust0,
                                                  self._gamma_dot_dem(gam0, cmd))
            v_h = v0 + 0.5 * dt * vd
            gam_h = gam0 + 0.5 * dt * gd
            psi_h = psi0 + 0.5 * dt * pd
            vd, gd, pd, _, _ = self._flight_rates(v_h, gam_h, phi_mid, thrust_mid,
                                                  self._gamma_dot_dem(gam_h, cmd))
            v_h = max(v_h, _MIN_AIRSPEED)
            ce = v_h * math.cos(gam_h)
            self._e += dt * (ce * math.sin(psi_h) + wind_e)
            self._n += dt * (ce * math.cos(psi_h) + wind_n)
            self._u += dt * v_h * math.sin(gam_h)
            z_mid = 0.5 * (z0 + self._u)
            self._v = _clip(v0 + dt * vd, _MIN_AIRSPEED, af.v_max_m_s)
            # the lift-limited path angle is left to the physics (a stalled wing drops
            # the nose past the commanded dive limit); 85 deg only guards psi_dot
            lim = math.radians(85.0)
            self._gamma = _clip(gam0 + dt * gd, -lim, lim)
            self._psi = (psi0 + dt * pd) % (2 * math.pi)
            self._phi = phi1
            power = thrust_mid * v_h
            if self._u <= 0.0 and self._gamma <= 0.0:  # touchdown
                self._on_ground = True
                self._u = 0.0
                self._gamma = 0.0
                self._phi = 0.0
        # energy: the same midpoint rule as the motion
        drawn = float(count_power(np.array([power]), s.power_mode)[0])
        harvest = float(solar_power_w(z_mid, s.solar, s.home_alt_m))
        self._battery = _clip(self._battery + dt * (harvest - drawn), 0.0,
                              s.battery.capacity_j)
        self._power = drawn
        self._harvest = harvest
        self._t += dt
        if s.gps_sigma_m > 0:
            self._gps_err = s.gps_sigma_m * self._rng.standard_normal(3)

    def _ground_substep(self, cmd: PlantCommand, dt: float, thrust_mid: float,
                        motor: bool) -> None:
        af = self.settings.airframe
        g = af.gravity_m_s2

        def accel(v: float, thrust: float) -> float:
            resist = af.rolling_resistance * g if v > 1e-6 else 0.0
            return (thrust - af.c1_kg_m * v * v) / af.mass_kg - resist

        v0 = self._v
        v_h = max(0.0, v0 + 0.5 * dt * accel(v0, self._thrust))
        v1 = _clip(v0 + dt * accel(v_h, thrust_mid), 0.0, af.v_max_m_s)
        self._v_mid = 0.5 * (v0 + v1)
        self._e += dt * self._v_mid * math.sin(self._psi)
        self._n += dt * self._v_mid * math.cos(self._psi)
        self._v = v1
        if motor and v1 >= af.liftoff_m_s and cmd.path_angle_rad > 0:
            self._on_ground = False

    # -- reporting ------------------------------------------------------------------
    def _make_state(self) -> PlantState:
        s = self.settings
        af = s.airframe
        g = af.gravity_m_s2
        v, gam, psi, phi = self._v, self._gamma, self._psi, self._phi
        ch, sh = math.cos(gam), math.sin(gam)
        t_hat = (ch * math.sin(psi), ch * math.cos(psi), sh)
        air = tuple(v * c for c in t_hat)
        if self._on_ground:
            wind = (0.0, 0.0)
            n, drag = 0.0, af.c1_kg_m * v * v
            acc = (0.0, 0.0, 0.0)
            alpha = 0.0
        else:
            wind = (s.wind_east_m_s + float(self._gust[0]),
                    s.wind_north_m_s + float(self._gust[1]))
            vd, gd, pd, n, drag = self._flight_rates(v, gam, phi, self._thrust,
                                                     self._gamma_dot_dem(gam, self._last_cmd))
            # a = V_dot t + V gamma_dot e_gamma + V cos(gamma) psi_dot e_psi
            e_gam = (-sh * math.sin(psi), -sh * math.cos(psi), ch)
            e_psi = (math.cos(psi), -math.sin(psi), 0.0)
            acc = tuple(vd * t + v * gd * eg + v * ch * pd * ep
                        for t, eg, ep in zip(t_hat, e_gam, e_psi, strict=True))
            cl = n * af.mass_kg * g / (0.5 * af.air_density_kg_m3 * v * v * af.wing_area_m2)
            alpha = _clip((cl - af.lift_zero_alpha) / af.lift_slope_per_rad, -0.3, 0.3)
        gps = (self._e + self._gps_err[0], self._n + self._gps_err[1],
               self._u + self._gps_err[2])
        e2t = eas2tas(s.home_alt_m + self._u)
        pitot = v / (e2t * e2t if s.pitot_model == "sitl" else e2t)
        return PlantState(
            t_s=self._t, east_m=self._e, north_m=self._n, up_m=self._u,
            air_vel_east_m_s=air[0], air_vel_north_m_s=air[1], air_vel_up_m_s=air[2],
            ground_vel_east_m_s=air[0] + wind[0], ground_vel_north_m_s=air[1] + wind[1],
            ground_vel_up_m_s=air[2], accel_east_m_s2=acc[0], accel_north_m_s2=acc[1],
            accel_up_m_s2=acc[2], airspeed_m_s=v, roll_rad=phi,
            pitch_rad=gam + alpha, yaw_rad=psi % (2 * math.pi), battery_j=self._battery,
            propulsion_power_w=self._power, harvest_w=self._harvest,
            on_ground=self._on_ground, gps_east_m=float(gps[0]), gps_north_m=float(gps[1]),
            gps_up_m=float(gps[2]), path_angle_rad=gam, thrust_n=self._thrust,
            load_factor=n, drag_n=drag, pitot_airspeed_m_s=pitot)
