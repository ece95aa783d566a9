"""Settings dataclasses: every physical parameter and planner knob, one frozen dataclass
per TOML section, each field declared once with ``planner.keys.key``, the paper's Tables
I-II as defaults (unit suffixes: docs/formats.md; frame: docs/design.md).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import ClassVar

# SettingsError and file_key are re-exported: callers import them from here
from planner.keys import SettingsError, build, check_fields, file_key, key, show  # noqa: F401

from_mapping = build
"""Build a section from a TOML table: ``from_mapping(PlannerSettings, table, "planner")``."""


class Airframe(enum.StrEnum):
    """The monitor's airframe class: the paper's fixed wing, or its rotary-wing comparison."""

    FIXED_WING = "fixed-wing"
    ROTARY_WING = "rotary-wing"


class PowerMode(enum.StrEnum):
    """How the exact propulsion power F V is counted: ``clip`` = max(0, F V) (a propeller
    neither regenerates nor brakes electrically; the default), ``abs`` = |F| V (the
    paper's (8)), ``signed`` = F V (descents generate power; unphysical)."""

    CLIP = "clip"
    ABS = "abs"
    SIGNED = "signed"


class LoadFactorBound(enum.StrEnum):
    """Convex bound of the load factor in the surrogate power: ``projection`` is a true
    upper bound of the exact load factor, tight at the SCA point (see planner/power.py);
    ``paper`` is the paper's kappa^2 <= cos^2(theta) + |a|^2/g^2, NOT a bound in pull-ups."""

    PROJECTION = "projection"
    PAPER = "paper"


class SolarBound(enum.StrEnum):
    """Linear solar harvest used by the program: ``tangent`` is derived from (5) and
    verified to lie below it on the altitude range; ``paper`` is Table I's c3 z + c4,
    which lies ABOVE (5) (model-notes.md item 5) and is reported as not a bound."""

    TANGENT = "tangent"
    PAPER = "paper"


class RobustBand(enum.StrEnum):
    """How the distance band guards against a target that manoeuvres (planner/reachable.py,
    docs/manoeuvres.md): ``off`` = the band about the mean forecast (the paper's; the
    default), ``reach`` = tightened near the horizon's start by the target's reachable
    set, ``trail`` = held behind the target near the horizon's start, ``contingency`` =
    branch plans for the target turning, reversing or stopping now
    (planner/contingency.py), each of robust_lead_s, that must keep the band."""

    OFF = "off"
    REACH = "reach"
    TRAIL = "trail"
    CONTINGENCY = "contingency"


AIRFRAMES = tuple(a.value for a in Airframe)
ACCEL_MODELS = ("isotropic", "fixed-wing")
POWER_MODES = tuple(m.value for m in PowerMode)
LOAD_FACTOR_BOUNDS = tuple(b.value for b in LoadFactorBound)
SOLAR_BOUNDS = tuple(b.value for b in SolarBound)


@dataclass(frozen=True)
class FixedWingSettings:
    """Fixed-wing monitor airframe, Table I."""

    SECTION: ClassVar[str] = "fixed_wing"
    mass_kg: float = key(4.0, "monitor mass m, kg", gt=0)
    c1_kg_m: float = key(9.26e-4, "parasitic drag coefficient c1 (D = c1 V^2 + ...), kg/m",
                         gt=0)
    c2_kg_m3_s4: float = key(2050.0, "induced drag coefficient c2 (... + c2 kappa^2 / V^2), "
                             "kg m^3/s^4", gt=0)
    gravity_m_s2: float = key(9.8, "gravity g, m/s^2", gt=0)
    v_min_m_s: float = key(4.0, "lowest planned speed v_min, m/s (the daemon uses the "
                           "tighter of this and the autopilot's minimum airspeed)", gt=0)
    v_max_m_s: float = key(30.0, "highest planned speed v_max, m/s", gt=0)
    a_max_m_s2: float = key(4.0, "largest planned acceleration a_max, m/s^2", gt=0)
    sin_climb_max: float = key(0.7, "sine of the steepest climb (vartheta of (1f): "
                               "v_z <= vartheta |v|)", gt=0, lt=1)
    # the paper bounds ascent only; a real airframe limits dives too
    sin_dive_max: float = key(0.7, "sine of the steepest dive", gt=0, lt=1)
    bank_max_deg: float = key(55.0, "bank angle limit, deg, of the daemon's commands and "
                              "the simulator's guidance; with accel_model fixed-wing also "
                              "the planner's (lateral acceleration g tan(bank))", gt=0, lt=90)
    accel_model: str = key("isotropic", "the planner's acceleration bound: isotropic = the "
                           "paper's ball |a| <= a_max; fixed-wing = the envelope along, "
                           "across and normal to the flight path (planner/envelope.py)",
                           choices=ACCEL_MODELS)
    accel_along_max_m_s2: float = key(2.0, "fixed-wing: largest acceleration along the path "
                                      "(thrust and the speed loop), m/s^2", gt=0)
    brake_max_m_s2: float = key(1.8, "fixed-wing: largest deceleration along the path "
                                "(drag at idle and the speed loop), m/s^2", gt=0)
    accel_normal_max_m_s2: float = key(2.0, "fixed-wing: largest acceleration normal to the "
                                       "path in its vertical plane (what TECS delivers), "
                                       "m/s^2", gt=0)
    stall_speed_m_s: float = key(0.0, "fixed-wing: 1 g stall speed, m/s; the lateral limit is "
                                 "also g sqrt(n^2 - 1) with n = (v_min / stall)^2 "
                                 "(0 = bank limit only)", ge=0)

    def __post_init__(self) -> None:
        check_fields(self)
        if self.v_min_m_s >= self.v_max_m_s:
            raise SettingsError("fixed_wing.v_min_m_s",
                                f"must be below fixed_wing.v_max_m_s ({self.v_max_m_s:g}), "
                                f"got {show(self.v_min_m_s)}")
        if self.accel_model == "fixed-wing" and self.stall_speed_m_s >= self.v_min_m_s:
            raise SettingsError("fixed_wing.stall_speed_m_s",
                                f"must be below fixed_wing.v_min_m_s ({self.v_min_m_s:g}) "
                                f"with accel_model fixed-wing, got {show(self.stall_speed_m_s)}")


@dataclass(frozen=True)
class RotaryWingSettings:
    """Rotary-wing monitor of the paper's comparison, (20)-(21) and Table II."""

    SECTION: ClassVar[str] = "rotary_wing"
    mass_kg: float = key(4.0, "Table II's weight as a mass, kg (the vertical power is "
                         "m g dz/dt)", gt=0)
    gravity_m_s2: float = key(9.8, "gravity g, m/s^2", gt=0)
    blade_profile_power_w: float = key(3.4, "blade profile power P0, W", gt=0)
    tip_speed_m_s: float = key(60.0, "rotor tip speed U_tip, m/s", gt=0)
    induced_power_w: float = key(118.0, "induced power in hover P1, W", gt=0)
    induced_velocity_m_s: float = key(5.4, "mean rotor induced velocity in hover v0, m/s",
                                      gt=0)
    rotor_solidity: float = key(0.05, "rotor solidity s", gt=0)
    disc_area_m2: float = key(0.5, "rotor disc area A, m^2", gt=0)
    air_density_kg_m3: float = key(1.225, "air density rho, kg/m^3", gt=0)
    fuselage_drag_ratio: float = key(0.3, "fuselage drag ratio d_f", gt=0)
    v_max_m_s: float = key(30.0, "highest speed, m/s", gt=0)
    a_max_m_s2: float = key(4.0, "largest acceleration, m/s^2", gt=0)

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True)
class SolarSettings:
    """Solar harvest model (5) and its linear lower bound. (5) is a function of the
    altitude above mean sea level; the home's altitude is ``VehicleModel.home_alt_m``."""

    SECTION: ClassVar[str] = "solar"
    efficiency: float = key(0.4, "panel efficiency eta", gt=0, lt=1)
    panel_area_m2: float = key(0.5, "panel area S, m^2", gt=0)
    irradiance_w_m2: float = key(1367.0, "solar irradiance P_i above the atmosphere, W/m^2",
                                 gt=0)
    extinction: float = key(0.8978, "atmospheric extinction alpha", gt=0)
    bound: SolarBound = key(SolarBound.TANGENT, "linear harvest bound: tangent (a lower "
                            "bound derived from (5)) or paper (Table I's c3 z + c4, above (5))")
    paper_c3_w_m: float = key(0.0097, "Table I's linear harvest slope c3, W/m (bound = paper)")
    paper_c4_w: float = key(165.83, "Table I's linear harvest offset c4, W (bound = paper)")
    enabled: bool = key(True, "harvest solar energy at all (false: the \"W/O EH\" curves)")

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True)
class BatterySettings:
    """Battery: E0 and the consumable fraction eta0; the reserve is (1 - eta0) E0."""

    SECTION: ClassVar[str] = "battery"
    capacity_j: float = key(4000.0, "battery energy E0 the planner budgets, J", gt=0)
    consumable_fraction: float = key(0.5, "consumable share eta0; the reserve is "
                                     "(1 - eta0) E0", gt=0, lt=1)

    def __post_init__(self) -> None:
        check_fields(self)

    @property
    def reserve_j(self) -> float:
        return (1.0 - self.consumable_fraction) * self.capacity_j


def _check_rejoin_enter(value: float) -> str | None:
    if 0 < value <= 5.0:
        return ("must be 0 (off) or above 5 m (the distance beyond the band at which the "
                f"SCA takes over again), got {show(value)}")
    return None


GRIDS = ("uniform", "graded")


@dataclass(frozen=True)
class PlannerSettings:
    """The SCA-MPC: horizon, weights, bounds of the tailing problem, solver knobs.

    A new knob is one more field here: ``name: type = key(default, "doc", ge=...)``;
    both loaders and both key references pick it up."""

    SECTION: ClassVar[str] = "planner"
    slot_s: float = key(0.2, "slot length delta, s: the control loop's period", gt=0, le=5)
    horizon: int = key(100, "planning horizon L, slots", ge=2, le=2000)
    mu_horizontal: float = key(0.4, "disguise weight mu1 of (3): weight of the squared "
                               "horizontal distance", ge=0)
    mu_vertical: float = key(0.6, "disguise weight mu2 of (3): weight of the squared "
                             "altitude change per slot", ge=0)
    d_min_m: float = key(3.0, "distance band lower edge, m: the 3-D monitor-target "
                         "distance is never below it", gt=0)
    d_max_m: float = key(20.0, "distance band upper edge, m: never above it", gt=0)
    z_min_m: float = key(101.0, "lowest planned height above home z_l, m; above the "
                         "target's altitude")
    z_max_m: float = key(400.0, "highest planned height above home, m (also the top of the "
                         "solar bound's validity range)")
    power_mode: PowerMode = key(PowerMode.CLIP, "how F V counts: clip = max(0, F V), "
                                "abs = |F| V (the paper's (8)), signed = F V")
    load_factor_bound: LoadFactorBound = key(
        LoadFactorBound.PROJECTION, "convex load-factor bound of the surrogate power: "
        "projection (a true upper bound) or paper (the paper's (9), not a bound)")
    method: str = key("sca", "sca = Algorithm 1 (the paper's SCA); nlp = the exact per-slot "
                      "problem by CasADi + fatrop (pip install shadowwing[nlp]; docs/bench.md: "
                      "its p95 latency is above the slot budget on 2 cores)",
                      choices=("sca", "nlp"))
    sca_tol: float = key(1e-4, "relative objective change that ends the SCA loop", gt=0)
    # real-time iteration: the cold start converges; see planner/mpc.py and docs/bench.md
    sca_max_iter: int = key(1, "SCA iterations per slot; 1 = real-time iteration from the "
                            "shifted previous plan (the experiments use 15, as the paper)",
                            ge=1)
    # elastic constraints, in objective units (J): large, slack is a last resort
    slack_penalty_dist_per_m: float = key(200.0, "objective penalty per metre of "
                                          "distance-band slack, J/m", gt=0)
    slack_penalty_energy_per_j: float = key(20.0, "objective penalty per joule of reserve "
                                            "slack, J/J", gt=0)
    margin_sigmas: float = key(2.0, "distance band tightened by this many standard "
                               "deviations of the forecast target position", ge=0)
    margin_max_m: float = key(4.0, "cap of that tightening, m", ge=0)
    robust_band: RobustBand = key(RobustBand.OFF, "band against a manoeuvring target "
                                  "(docs/manoeuvres.md): off = about the mean forecast, "
                                  "reach = tightened by the target's reachable set, trail = "
                                  "held behind the target, contingency = branch plans for a "
                                  "turn, reversal or stop must keep the band")
    robust_lead_s: float = key(3.0, "how far into the horizon the robust band applies, s",
                               gt=0)
    target_accel_max_m_s2: float = key(5.0, "the target's largest acceleration (reach), "
                                       "m/s^2", gt=0)
    target_speed_max_m_s: float = key(15.0, "the target's largest speed (reach), m/s", gt=0)
    # an MPC terminal cost: without it every plan brakes at its end to "spend" its
    # kinetic energy
    terminal_kinetic_credit: bool = key(True, "credit the kinetic energy left at the "
                                        "horizon end")
    # a low-drag fixed wing cannot brake at a_max; fixed wing only (planner/rejoin.py)
    rejoin_enter_m: float = key(30.0, "beyond d_max by this much the plan is the rejoin "
                                "guidance (docs/daemon.md), not the SCA, until back within "
                                "5 m of the band at under 3 m/s relative; 0 = off",
                                ge=0, le=10000, check=_check_rejoin_enter,
                                allowed_doc="0 or > 5 and <= 10000")
    rejoin_brake_m_s2: float = key(0.3, "the rejoin plan's largest deceleration along the "
                                   "flight path, m/s^2 (a low-drag fixed wing brakes at its "
                                   "drag)", gt=0, le=20)
    rejoin_closing_max_m_s: float = key(10.0, "the rejoin plan's fastest approach relative "
                                        "to the target, m/s", gt=0, le=100)
    solver_tol: float = key(1e-6, "convex solver tolerance", gt=0)
    time_budget_s: float | None = key(0.15, "anytime budget per slot, s: the SCA's best "
                                      "iterate when spent, never a late plan; 0 or unset = "
                                      "no deadline", ge=0)
    # the subproblem's time grid (planner/grid.py, docs/planner.md); the paper's is uniform
    grid: str = key("graded", "time grid of the plan's subproblem: uniform = one stage per "
                    "slot (the paper's), graded = stages lengthening with the lead (fixed "
                    "wing, projection bound, power_mode clip or signed, robust_band not "
                    "contingency; else uniform)", choices=GRIDS)
    grid_fine_slots: int = key(10, "graded grid: a stage starting s slots ahead lasts "
                               "1 + s // this many slots (at most grid_coarse_slots)",
                               ge=1, le=1000)
    grid_coarse_slots: int = key(5, "graded grid: the longest stage, slots", ge=1, le=1000)
    # load shedding (planner/shedding.py): coarser grids under sustained overload
    shed_levels: int = key(2, "load shedding: coarser grids the planner may move to under "
                           "sustained overload; 0 = off", ge=0, le=1000)
    shed_after_slots: int = key(3, "load shedding: slots in a row over shed_load_fraction "
                                "of the budget before a coarser grid", ge=1, le=1000)
    shed_load_fraction: float = key(0.8, "load shedding: share of time_budget_s a slot may "
                                    "take", gt=0, lt=1)
    recover_after_slots: int = key(25, "load shedding: slots in a row whose finer-grid "
                                   "estimate is under recover_load_fraction of the budget "
                                   "before the finer grid again", ge=1, le=1000)
    recover_load_fraction: float = key(0.5, "load shedding: share of the budget under which "
                                       "the finer grid comes back", gt=0, lt=1)

    def __post_init__(self) -> None:
        check_fields(self)
        s = "planner"
        if self.d_min_m >= self.d_max_m:
            raise SettingsError(f"{s}.d_min_m", f"must be below {s}.d_max_m "
                                f"({self.d_max_m:g}), got {show(self.d_min_m)}")
        if self.z_min_m >= self.z_max_m:
            raise SettingsError(f"{s}.z_min_m", f"must be below {s}.z_max_m "
                                f"({self.z_max_m:g}), got {show(self.z_min_m)}")
        if self.recover_load_fraction >= self.shed_load_fraction:
            raise SettingsError(f"{s}.recover_load_fraction", f"must be below "
                                f"{s}.shed_load_fraction ({self.shed_load_fraction:g}), got "
                                f"{show(self.recover_load_fraction)}")
        if self.time_budget_s == 0:  # TOML has no null: 0 means "no deadline"
            object.__setattr__(self, "time_budget_s", None)


@dataclass(frozen=True)
class VehicleModel:
    """Everything the planner needs to know about the monitor.

    ``home_alt_m`` is the altitude of the planner's origin (home) above mean sea level:
    the planner's z is the height above home, and the solar harvest (5) is evaluated at
    z + home_alt_m (planner.power.solar_power_w). 0 is the paper's setting (home at sea
    level); a daemon sets it from the autopilot's home position."""

    airframe: FixedWingSettings = field(default_factory=FixedWingSettings)
    solar: SolarSettings = field(default_factory=SolarSettings)
    battery: BatterySettings = field(default_factory=BatterySettings)
    home_alt_m: float = 0.0

    def __post_init__(self) -> None:
        value = self.home_alt_m
        if not (isinstance(value, int | float) and not isinstance(value, bool)
                and -500.0 <= value <= 9000.0):
            raise SettingsError("home.alt_m", f"must be a home altitude above mean sea level "
                                f"in -500..9000 m, got {show(value)}")


class ForecastKind(enum.StrEnum):
    """How the planner-only mission forecasts the target (see ForecastSettings)."""

    IMM = "imm"
    CV_KALMAN = "cv-kalman"
    TRUTH_NOISE = "truth-noise"
    GROWING_NOISE = "growing-noise"
    PERFECT = "perfect"


FORECAST_KINDS = tuple(k.value for k in ForecastKind)


def check_confirm_outliers(value: int) -> str | None:
    """0 (off) or at least 2: one outlier alone must never re-initialise the filter."""
    if value == 1:
        return "must be 0 (off) or at least 2 (1 would trust every bad fix), got 1"
    return None


@dataclass(frozen=True)
class ForecastSettings:
    """How the planner-only mission forecasts the target over the horizon.

    ``imm`` / ``cv-kalman``: filterpy filters fed noisy position measurements of the
    true target (one per slot), forecasting L steps with growing covariance.
    ``truth-noise``: the paper's model, truth + N(0, noise_sigma_m^2) per axis.
    ``growing-noise``: the paper's Fig. 13, truth + 0.5 t eps with t the lead time in
    seconds and eps ~ N(0, noise_sigma_m^2). ``perfect``: the truth (offline scheme).
    """

    SECTION: ClassVar[str] = "forecast"
    kind: ForecastKind = key(ForecastKind.IMM, "how the target is forecast: imm or "
                             "cv-kalman filter noisy measurements, truth-noise = truth + "
                             "N(0, noise_sigma_m^2), growing-noise = truth + 0.5 t eps "
                             "(Fig. 13), perfect = the truth")
    measurement_sigma_m: float = key(0.5, "imm / cv-kalman: 1-sigma position measurement "
                                     "noise, m", ge=0)
    noise_sigma_m: float = key(0.5, "truth-noise / growing-noise: sigma of the forecast "
                               "error eps, m", ge=0)
    max_outliers: int = key(5, "imm / cv-kalman: consecutive fixes outside the filter's "
                            "gate before it re-initialises on the fix (1: a slot after a "
                            "sharp turn)", ge=1, le=100)
    # planner/predictor.py FilterTuning
    confirm_outliers: int = key(2, "imm / cv-kalman: re-initialise already at this many "
                                "consecutive outliers whose innovations grow the same way "
                                "(a turn or a stop; a lone bad fix is still ignored); 0 = off",
                                ge=0, le=100, check=check_confirm_outliers,
                                allowed_doc="0 or 2..100")

    def __post_init__(self) -> None:
        check_fields(self)
