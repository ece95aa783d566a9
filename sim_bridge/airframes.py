"""Airframe presets for the simulator's fixed-wing plant (``small-uav``, ``paper``).
Pure data; numbers and sources in docs/simulator.md, *Airframe and plant*."""

from __future__ import annotations

import math
from dataclasses import dataclass

from planner.settings import FixedWingSettings


@dataclass(frozen=True)
class Airframe:
    """One simulated airframe. SI units; angles in degrees where the name says so."""

    name: str
    mass_kg: float
    c1_kg_m: float  # parasitic drag, D = c1 V^2 + c2 n^2 / V^2
    c2_kg_m3_s4: float  # induced drag at load factor n
    stall_speed_m_s: float  # 1 g stall: the load factor is capped at (V / V_stall)^2
    v_max_m_s: float  # never-exceed airspeed (the plant caps the airspeed there)
    thrust_max_n: float
    battery_capacity_j: float
    gravity_m_s2: float = 9.80665
    load_factor_max: float = 3.8  # structural limit on n
    bank_max_deg: float = 70.0  # the airframe's own bank limit (the autopilot's is lower)
    roll_tau_s: float = 0.5  # first-order lag from commanded to achieved bank
    roll_rate_max_deg_s: float = 180.0
    path_tau_s: float = 0.7  # first-order lag of the flight-path angle
    path_rate_max_deg_s: float = 30.0
    path_angle_max_deg: float = 45.0  # the airframe's own climb / dive limit
    thrust_tau_s: float = 0.15  # motor and propeller spin-up lag
    wing_area_m2: float = 0.45  # for the reported pitch (angle of attack) only
    lift_slope_per_rad: float = 5.0
    lift_zero_alpha: float = 0.3  # C_L at zero angle of attack
    air_density_kg_m3: float = 1.225
    rolling_resistance: float = 0.04  # ground roll: decel = this * g
    liftoff_speed_m_s: float | None = None  # None: 1.3 * stall speed
    # Drag coefficient ceiling on the wing area: no body's exceeds a flat plate's broadside
    # to the flow (about 1.28, Hoerner, Fluid-Dynamic Drag); it bounds the c2 n^2 / V^2
    # term where a polar fitted for cruise is extrapolated to a stalled, slow wing.
    cd_max: float = 1.28
    # Past the critical angle of attack the lift breaks to this fraction of C_L,max (a
    # typical post-stall drop): a wing asked for more than C_L,max gives less, not all.
    post_stall_lift: float = 0.7
    source: str = ""

    def __post_init__(self) -> None:
        for key in ("mass_kg", "c1_kg_m", "c2_kg_m3_s4", "stall_speed_m_s", "v_max_m_s",
                    "thrust_max_n", "battery_capacity_j", "gravity_m_s2", "load_factor_max",
                    "bank_max_deg", "roll_tau_s", "roll_rate_max_deg_s", "path_tau_s",
                    "path_rate_max_deg_s", "path_angle_max_deg", "thrust_tau_s",
                    "wing_area_m2", "lift_slope_per_rad", "air_density_kg_m3", "cd_max",
                    "post_stall_lift"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"airframe {self.name!r}: {key} must be > 0, got {value!r}")
        if self.stall_speed_m_s >= self.v_max_m_s:
            raise ValueError(f"airframe {self.name!r}: stall_speed_m_s must be below v_max_m_s")
        if not (self.bank_max_deg < 89.0 and self.path_angle_max_deg < 89.0):
            raise ValueError(f"airframe {self.name!r}: angle limits must be below 89 deg")
        # the stall speed, mass and wing must agree on a wing that exists (flapped
        # wings reach a C_L,max of about 2.5)
        if self.post_stall_lift > 1.0:
            raise ValueError(f"airframe {self.name!r}: post_stall_lift must be <= 1")
        if self.cl_max > 2.5:
            raise ValueError(f"airframe {self.name!r}: stall speed, mass and wing area imply "
                             f"C_L,max {self.cl_max:.1f} (> 2.5); enlarge wing_area_m2")

    # Names shared with planner.settings.FixedWingSettings (read by the autopilot).
    @property
    def v_min_m_s(self) -> float:
        return self.stall_speed_m_s

    @property
    def cl_max(self) -> float:
        """The maximum lift coefficient the 1 g stall speed implies on this wing."""
        return 2.0 * self.mass_kg * self.gravity_m_s2 / (
            self.air_density_kg_m3 * self.wing_area_m2 * self.stall_speed_m_s ** 2)

    def lift_limit(self, airspeed_m_s: float) -> float:
        """The largest load factor the wing gives at ``airspeed_m_s``: C_L,max q S / (m g)
        (= (V / V_stall)^2), capped by the structure."""
        return min(self.load_factor_max, (airspeed_m_s / self.stall_speed_m_s) ** 2)

    @property
    def liftoff_m_s(self) -> float:
        return self.liftoff_speed_m_s or 1.3 * self.stall_speed_m_s

    def drag_n(self, airspeed_m_s: float, load_factor: float) -> float:
        """D = c1 V^2 + c2 n^2 / V^2, N."""
        v = max(airspeed_m_s, 1e-3)
        polar = self.c1_kg_m * v * v + self.c2_kg_m3_s4 * load_factor * load_factor / (v * v)
        return min(polar, 0.5 * self.air_density_kg_m3 * v * v * self.wing_area_m2
                   * self.cd_max)

    def level_power_w(self, airspeed_m_s: float) -> float:
        """Thrust power of straight and level flight, c1 V^3 + c2 / V, W."""
        return self.drag_n(airspeed_m_s, 1.0) * airspeed_m_s


def _small_uav() -> Airframe:
    mass, g = 2.0, 9.80665
    # SITL flight altitude: ISA density at 684 m (the SITL's drag scales with the EAS)
    rho = 1.225 * (1.0 - 2.25577e-5 * 684.0) ** 4.2559
    area, span, oswald = 0.45, 1.88, 0.9
    aspect = span * span / area
    cd0, cl_max = 0.1, 1.2
    return Airframe(
        name="small-uav", mass_kg=mass, c1_kg_m=0.5 * rho * area * cd0,
        c2_kg_m3_s4=2.0 * mass**2 * g**2 / (rho * area * math.pi * oswald * aspect),
        stall_speed_m_s=math.sqrt(2.0 * mass * g / (rho * area * cl_max)), v_max_m_s=35.0,
        thrust_max_n=mass * g / 0.7, battery_capacity_j=14.8 * 5.0 * 3600.0, gravity_m_s2=g,
        bank_max_deg=75.0, roll_tau_s=0.5, roll_rate_max_deg_s=180.0, path_tau_s=0.7,
        wing_area_m2=area, lift_slope_per_rad=6.9, lift_zero_alpha=0.56,
        air_density_kg_m3=rho,
        source="ArduPilot libraries/SITL/SIM_Plane.cpp/.h (mass, wing, thrust, c_drag_p "
               "0.1, lift curve) at 684 m AMSL; C_L,max 1.2 assumed; 4S 5000 mAh battery")


def _paper() -> Airframe:
    fw = FixedWingSettings()
    return Airframe(
        name="paper", mass_kg=fw.mass_kg, c1_kg_m=fw.c1_kg_m, c2_kg_m3_s4=fw.c2_kg_m3_s4,
        stall_speed_m_s=fw.v_min_m_s, v_max_m_s=fw.v_max_m_s, thrust_max_n=40.0,
        battery_capacity_j=22.2 * 5.0 * 3600.0, gravity_m_s2=fw.gravity_m_s2,
        bank_max_deg=fw.bank_max_deg, roll_tau_s=0.7, roll_rate_max_deg_s=90.0,
        path_tau_s=1.0, path_rate_max_deg_s=20.0,
        path_angle_max_deg=math.degrees(math.asin(fw.sin_climb_max)),
        # the wing that stalls at Table I's v_min with a C_L,max of 1.5 (2.67 m^2; a
        # 0.5 m^2 wing would need C_L,max 8); C_L0 puts alpha near 0 at 15 m/s
        wing_area_m2=2.0 * fw.mass_kg * fw.gravity_m_s2 / (1.225 * 1.5 * fw.v_min_m_s ** 2),
        lift_zero_alpha=0.1,
        source="paper Table I via planner.settings.FixedWingSettings; thrust, attitude "
               "dynamics, C_L,max 1.5 and 6S 5000 mAh battery assumed")


AIRFRAMES: dict[str, Airframe] = {a.name: a for a in (_small_uav(), _paper())}
DEFAULT_AIRFRAME = "small-uav"


def airframe(name: str) -> Airframe:
    """The preset called ``name``; a clear error lists the valid names."""
    try:
        return AIRFRAMES[name]
    except KeyError:
        raise ValueError(f"unknown airframe {name!r}; choose one of "
                         f"{', '.join(sorted(AIRFRAMES))}") from None
