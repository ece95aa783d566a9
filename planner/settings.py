"""Settings dataclasses: every physical parameter and planner knob, one frozen
dataclass per section, with the paper's Tables I-II as defaults.

Frame convention for the whole ``planner`` package: the paper's local frame,
x east, y north, z up, metres, about a home origin.

``from_mapping`` builds a section from a plain dict (a TOML table), rejecting
unknown keys and out-of-range values with an error naming the key.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, TypeVar


class SettingsError(ValueError):
    """A configuration value is missing, unknown or out of range; names the key."""


def _positive(section: str, **values: float) -> None:
    for key, value in values.items():
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise SettingsError(f"{section}.{key} must be a finite number > 0, got {value!r}")


def _unit_interval(section: str, **values: float) -> None:
    for key, value in values.items():
        if not (isinstance(value, int | float) and 0 < value < 1):
            raise SettingsError(f"{section}.{key} must be in (0, 1), got {value!r}")


POWER_MODES = ("clip", "abs", "signed")
"""How the exact propulsion power F V is counted: ``clip`` = max(0, F V) (a propeller
neither regenerates nor brakes electrically; the default), ``abs`` = |F| V (the
paper's (8)), ``signed`` = F V (descents generate power; unphysical)."""

LOAD_FACTOR_BOUNDS = ("projection", "paper")
"""Convex bound of the load factor in the surrogate power: ``projection`` is a true
upper bound of the exact load factor, tight at the SCA point (see planner/power.py);
``paper`` is the paper's kappa^2 <= cos^2(theta) + |a|^2/g^2, NOT a bound in pull-ups."""

SOLAR_BOUNDS = ("tangent", "paper")
"""Linear solar harvest used by the program: ``tangent`` is derived from (5) and
verified to lie below it on the altitude range; ``paper`` is Table I's c3 z + c4,
which lies ABOVE (5) (model-notes.md item 5) and is reported as not a bound."""


@dataclass(frozen=True)
class FixedWingSettings:
    """Fixed-wing monitor airframe, Table I."""

    mass_kg: float = 4.0
    c1_kg_m: float = 9.26e-4  # parasitic drag coefficient, D = c1 V^2 + ...
    c2_kg_m3_s4: float = 2050.0  # induced drag coefficient, ... + c2 kappa^2 / V^2
    gravity_m_s2: float = 9.8
    v_min_m_s: float = 4.0
    v_max_m_s: float = 30.0
    a_max_m_s2: float = 4.0
    sin_climb_max: float = 0.7  # vartheta of (1f): v_z <= vartheta ||v||
    sin_dive_max: float = 0.7  # the paper bounds ascent only; a real airframe limits dives too
    bank_max_deg: float = 55.0  # used by the simulator's guidance, not by the planner

    def __post_init__(self) -> None:
        s = "fixed_wing"
        _positive(s, mass_kg=self.mass_kg, c1_kg_m=self.c1_kg_m,
                  c2_kg_m3_s4=self.c2_kg_m3_s4, gravity_m_s2=self.gravity_m_s2,
                  v_min_m_s=self.v_min_m_s, v_max_m_s=self.v_max_m_s,
                  a_max_m_s2=self.a_max_m_s2, bank_max_deg=self.bank_max_deg)
        _unit_interval(s, sin_climb_max=self.sin_climb_max, sin_dive_max=self.sin_dive_max)
        if self.v_min_m_s >= self.v_max_m_s:
            raise SettingsError(f"{s}.v_min_m_s must be below {s}.v_max_m_s")


@dataclass(frozen=True)
class RotaryWingSettings:
    """Rotary-wing monitor of the paper's comparison, (20)-(21) and Table II."""

    mass_kg: float = 4.0  # Table II "weight 4 kg": the vertical term uses m g
    gravity_m_s2: float = 9.8
    blade_profile_power_w: float = 3.4  # P0
    tip_speed_m_s: float = 60.0  # U_tip
    induced_power_w: float = 118.0  # P1
    induced_velocity_m_s: float = 5.4  # v0
    rotor_solidity: float = 0.05  # s
    disc_area_m2: float = 0.5  # A
    air_density_kg_m3: float = 1.225  # rho
    fuselage_drag_ratio: float = 0.3  # d_f
    v_max_m_s: float = 30.0
    a_max_m_s2: float = 4.0

    def __post_init__(self) -> None:
        _positive("rotary_wing", **{f.name: getattr(self, f.name)
                                    for f in dataclasses.fields(self)})


@dataclass(frozen=True)
class SolarSettings:
    """Solar harvest model (5) and its linear lower bound."""

    efficiency: float = 0.4  # eta
    panel_area_m2: float = 0.5  # S
    irradiance_w_m2: float = 1367.0  # P_i
    extinction: float = 0.8978  # alpha
    bound: str = "tangent"
    paper_c3_w_m: float = 0.0097
    paper_c4_w: float = 165.83
    enabled: bool = True  # False: no harvesting (the "W/O EH" curves)

    def __post_init__(self) -> None:
        _positive("solar", panel_area_m2=self.panel_area_m2,
                  irradiance_w_m2=self.irradiance_w_m2, extinction=self.extinction)
        _unit_interval("solar", efficiency=self.efficiency)
        if self.bound not in SOLAR_BOUNDS:
            raise SettingsError(f"solar.bound must be one of {SOLAR_BOUNDS}, got {self.bound!r}")


@dataclass(frozen=True)
class BatterySettings:
    """Battery: E0 and the consumable fraction eta0; the reserve is (1 - eta0) E0."""

    capacity_j: float = 4000.0  # E0
    consumable_fraction: float = 0.5  # eta0

    def __post_init__(self) -> None:
        _positive("battery", capacity_j=self.capacity_j)
        _unit_interval("battery", consumable_fraction=self.consumable_fraction)

    @property
    def reserve_j(self) -> float:
        return (1.0 - self.consumable_fraction) * self.capacity_j


@dataclass(frozen=True)
class PlannerSettings:
    """The SCA-MPC: horizon, weights, bounds of the tailing problem, solver knobs."""

    slot_s: float = 0.2  # delta
    horizon: int = 100  # L
    mu_horizontal: float = 0.4  # mu1
    mu_vertical: float = 0.6  # mu2
    d_min_m: float = 3.0
    d_max_m: float = 20.0
    z_min_m: float = 101.0  # z_l; must be above the target altitude H
    z_max_m: float = 400.0  # ceiling; also the top of the solar bound's validity range
    power_mode: str = "clip"
    load_factor_bound: str = "projection"
    # SCA (Algorithm 1)
    sca_tol: float = 1e-4  # relative objective change that ends the SCA loop
    # Real-time iteration: one SCA iteration per slot from the shifted previous plan
    # (the cold start converges; see planner/mpc.py and docs/bench.md)
    sca_max_iter: int = 1
    # Elastic constraints: penalty per metre of distance-band slack, per joule of
    # reserve slack (in objective units, J). Large: slack is a last resort.
    slack_penalty_dist_per_m: float = 200.0
    slack_penalty_energy_per_j: float = 20.0
    # Forecast uncertainty: the distance band is tightened by margin_sigmas * sigma_k
    # of the predicted target position, capped at margin_max_m.
    margin_sigmas: float = 2.0
    margin_max_m: float = 4.0
    # Credit the kinetic energy left at the horizon's end (an MPC terminal cost;
    # without it every plan brakes at its end to "spend" its kinetic energy).
    terminal_kinetic_credit: bool = True
    # Solver
    solver_tol: float = 1e-6
    time_budget_s: float | None = 0.15  # anytime mode: stop SCA when spent (None = no deadline)

    def __post_init__(self) -> None:
        s = "planner"
        _positive(s, slot_s=self.slot_s, d_min_m=self.d_min_m, d_max_m=self.d_max_m,
                  sca_tol=self.sca_tol, solver_tol=self.solver_tol,
                  slack_penalty_dist_per_m=self.slack_penalty_dist_per_m,
                  slack_penalty_energy_per_j=self.slack_penalty_energy_per_j)
        if not (isinstance(self.horizon, int) and self.horizon >= 2):
            raise SettingsError(f"{s}.horizon must be an integer >= 2, got {self.horizon!r}")
        if not (isinstance(self.sca_max_iter, int) and self.sca_max_iter >= 1):
            raise SettingsError(f"{s}.sca_max_iter must be an integer >= 1")
        if self.mu_horizontal < 0 or self.mu_vertical < 0:
            raise SettingsError(f"{s}.mu_horizontal and {s}.mu_vertical must be >= 0")
        if self.d_min_m >= self.d_max_m:
            raise SettingsError(f"{s}.d_min_m must be below {s}.d_max_m")
        if self.z_min_m >= self.z_max_m:
            raise SettingsError(f"{s}.z_min_m must be below {s}.z_max_m")
        if self.power_mode not in POWER_MODES:
            raise SettingsError(f"{s}.power_mode must be one of {POWER_MODES}")
        if self.load_factor_bound not in LOAD_FACTOR_BOUNDS:
            raise SettingsError(f"{s}.load_factor_bound must be one of {LOAD_FACTOR_BOUNDS}")
        if self.margin_sigmas < 0 or self.margin_max_m < 0:
            raise SettingsError(f"{s}.margin_sigmas and {s}.margin_max_m must be >= 0")
        if self.time_budget_s == 0:  # TOML has no null: 0 means "no deadline"
            object.__setattr__(self, "time_budget_s", None)
        if self.time_budget_s is not None and not self.time_budget_s > 0:
            raise SettingsError(f"{s}.time_budget_s must be > 0 (seconds) or 0 (no deadline)")


@dataclass(frozen=True)
class VehicleModel:
    """Everything the planner needs to know about the monitor."""

    airframe: FixedWingSettings = field(default_factory=FixedWingSettings)
    solar: SolarSettings = field(default_factory=SolarSettings)
    battery: BatterySettings = field(default_factory=BatterySettings)


T = TypeVar("T")


def from_mapping(cls: type[T], data: dict[str, Any] | None, section: str) -> T:
    """Build settings ``cls`` from a mapping; unknown keys and bad types name the key."""
    data = dict(data or {})
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise SettingsError(
            f"unknown key(s) in [{section}]: {', '.join(unknown)}; "
            f"allowed: {', '.join(sorted(fields))}")
    for key, value in data.items():
        default = fields[key].default
        if isinstance(default, bool) and not isinstance(value, bool):
            raise SettingsError(f"{section}.{key} must be true or false, got {value!r}")
        if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
            data[key] = float(value)
        elif isinstance(default, int | float | str) and not isinstance(value, type(default)):
            raise SettingsError(
                f"{section}.{key} must be of type {type(default).__name__}, got {value!r}")
    try:
        return cls(**data)
    except SettingsError:
        raise
    except (TypeError, ValueError) as exc:
        raise SettingsError(f"[{section}]: {exc}") from exc


FORECAST_KINDS = ("imm", "cv-kalman", "truth-noise", "growing-noise", "perfect")


@dataclass(frozen=True)
class ForecastSettings:
    """How the planner-only mission forecasts the target over the horizon.

    ``imm`` / ``cv-kalman``: filterpy filters fed noisy position measurements of the
    true target (one per slot), forecasting L steps with growing covariance.
    ``truth-noise``: the paper's model, truth + N(0, noise_sigma_m^2) per axis.
    ``growing-noise``: the paper's Fig. 13, truth + 0.5 t eps with t the lead time in
    seconds and eps ~ N(0, noise_sigma_m^2). ``perfect``: the truth (offline scheme).
    """

    kind: str = "imm"
    measurement_sigma_m: float = 0.5
    noise_sigma_m: float = 0.5

    def __post_init__(self) -> None:
        if self.kind not in FORECAST_KINDS:
            raise SettingsError(f"forecast.kind must be one of {FORECAST_KINDS}, "
                                f"got {self.kind!r}")
        if self.measurement_sigma_m < 0 or self.noise_sigma_m < 0:
            raise SettingsError("forecast.measurement_sigma_m and forecast.noise_sigma_m "
                                "must be >= 0")
