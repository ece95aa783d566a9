"""Power models: exact fixed-wing propulsion, its convex surrogate, solar harvest,
battery bookkeeping and the rotary-wing comparison model. Pure numpy.

The load factor and the projection bound are derived in docs/model.md."""

from __future__ import annotations

import numpy as np

from planner.settings import (
    BatterySettings,
    FixedWingSettings,
    RotaryWingSettings,
    SolarSettings,
)

E_Z = np.array([0.0, 0.0, 1.0])


def load_factor_sq(v: np.ndarray, a: np.ndarray, gravity_m_s2: float) -> np.ndarray:
    """True load factor squared for velocity rows ``v`` and accelerations ``a`` (..., 3)."""
    v = np.asarray(v, dtype=float)
    w = np.asarray(a, dtype=float) + gravity_m_s2 * E_Z
    speed_sq = np.maximum(np.sum(v * v, axis=-1), 1e-12)
    w_par_sq = np.sum(w * v, axis=-1) ** 2 / speed_sq
    return np.maximum(np.sum(w * w, axis=-1) - w_par_sq, 0.0) / gravity_m_s2**2


def thrust_power_w(v: np.ndarray, a: np.ndarray, af: FixedWingSettings) -> np.ndarray:
    """Signed thrust power F V of the exact model, W."""
    v = np.asarray(v, dtype=float)
    a = np.asarray(a, dtype=float)
    speed = np.linalg.norm(v, axis=-1)
    n_sq = load_factor_sq(v, a, af.gravity_m_s2)
    return (af.c1_kg_m * speed**3 + af.c2_kg_m3_s4 * n_sq / np.maximum(speed, 1e-9)
            + af.mass_kg * af.gravity_m_s2 * v[..., 2]
            + af.mass_kg * np.sum(a * v, axis=-1))


def count_power(signed_w: np.ndarray, mode: str) -> np.ndarray:
    """Battery power drawn for a signed thrust power under ``mode`` (see POWER_MODES)."""
    if mode == "clip":
        return np.maximum(signed_w, 0.0)
    if mode == "abs":
        return np.abs(signed_w)
    if mode == "signed":
        return np.asarray(signed_w, dtype=float)
    raise ValueError(f"unknown power mode {mode!r}")


def propulsion_power_w(v: np.ndarray, a: np.ndarray, af: FixedWingSettings,
                       mode: str = "clip") -> np.ndarray:
    """Exact propulsion power drawn from the battery, W (max(0, F V) by default)."""
    return count_power(thrust_power_w(v, a, af), mode)


def projection_lambda(v: np.ndarray, a: np.ndarray, gravity_m_s2: float) -> np.ndarray:
    """lambda = (a + g e_z).v / |v|^2: the projection bound is tight at (v, a)."""
    v = np.asarray(v, dtype=float)
    w = np.asarray(a, dtype=float) + gravity_m_s2 * E_Z
    return np.sum(w * v, axis=-1) / np.maximum(np.sum(v * v, axis=-1), 1e-12)


def surrogate_thrust_power_w(v: np.ndarray, a: np.ndarray, af: FixedWingSettings,
                             v_ref: np.ndarray | None = None, a_ref: np.ndarray | None = None,
                             bound: str = "projection") -> np.ndarray:
    """The program's upper bound (13) of F V at (v, a), linearised at (v_ref, a_ref)
    (default: at (v, a) itself, where it is tight), with zeta = V, xi = V^3.

    The m a.v term is exact here; in the program it is the telescoped form, equal at
    the linearisation point and above it elsewhere.
    """
    v = np.asarray(v, dtype=float)
    a = np.asarray(a, dtype=float)
    g = af.gravity_m_s2
    speed = np.maximum(np.linalg.norm(v, axis=-1), 1e-9)
    if bound == "projection":
        lam = projection_lambda(v if v_ref is None else v_ref, a if a_ref is None else a_ref, g)
        u = a + g * E_Z - lam[..., None] * v
        induced = np.sum(u * u, axis=-1) / (g**2 * speed)
    elif bound == "paper":
        induced = (np.sum(v[..., :2] ** 2, axis=-1) / speed**3
                   + np.sum(a * a, axis=-1) / (g**2 * speed))
    else:
        raise ValueError(f"unknown load-factor bound {bound!r}")
    return (af.c1_kg_m * speed**3 + af.c2_kg_m3_s4 * induced
            + af.mass_kg * g * v[..., 2] + af.mass_kg * np.sum(a * v, axis=-1))


def level_flight_power_w(speed_m_s: np.ndarray | float, af: FixedWingSettings) -> np.ndarray:
    """Straight-and-level power c1 V^3 + c2 / V, W."""
    speed = np.asarray(speed_m_s, dtype=float)
    return af.c1_kg_m * speed**3 + af.c2_kg_m3_s4 / speed


# --- solar -------------------------------------------------------------------------

_Z_SCALE = 2.2556e-5
_EXPONENT = 5.2561


def solar_power_amsl_w(altitude_amsl_m: np.ndarray | float, solar: SolarSettings) -> np.ndarray:
    """Harvested solar power (5) at ``altitude_amsl_m`` metres above mean sea level, W."""
    alt = np.asarray(altitude_amsl_m, dtype=float)
    if not solar.enabled:
        return np.zeros_like(alt)
    base = np.clip(1.0 - _Z_SCALE * alt, 0.0, None)
    return (solar.efficiency * solar.panel_area_m2 * solar.irradiance_w_m2
            * np.exp(-solar.extinction * base**_EXPONENT))


def solar_power_w(height_m: np.ndarray | float, solar: SolarSettings,
                  home_alt_m: float = 0.0) -> np.ndarray:
    """Harvested solar power at ``height_m`` above home (the planner's z), W: (5) at
    the altitude ``height_m + home_alt_m`` above mean sea level. ``home_alt_m`` is the
    home's altitude AMSL (``VehicleModel.home_alt_m``); 0 is the paper's sea-level home."""
    return solar_power_amsl_w(np.asarray(height_m, dtype=float) + home_alt_m, solar)


def solar_slope_w_m(height_m: float, solar: SolarSettings, home_alt_m: float = 0.0) -> float:
    """d P_s / d z of (5) at ``height_m`` above a home at ``home_alt_m`` AMSL."""
    alt = height_m + home_alt_m
    base = max(1.0 - _Z_SCALE * alt, 0.0)
    return float(solar_power_amsl_w(alt, solar) * solar.extinction * _EXPONENT
                 * base ** (_EXPONENT - 1.0) * _Z_SCALE)


def solar_lower_line(z_ref_m: float, z_lo_m: float, z_hi_m: float,
                     solar: SolarSettings, home_alt_m: float = 0.0
                     ) -> tuple[float, float, float]:
    """A line slope * z + intercept that lies below the harvest on [z_lo, z_hi], with
    z the height above a home at ``home_alt_m`` AMSL (the planner's frame).

    The tangent at ``z_ref`` (a global lower bound where (5) is convex, i.e. below
    about 860 m AMSL with Table I values), verified on a dense grid and shifted down by
    any excess, so the result is a lower bound on the whole range whatever the values.
    Returns (slope, intercept, shift) with shift >= 0 the correction applied.
    """
    if not solar.enabled:
        return 0.0, 0.0, 0.0
    z_ref = float(np.clip(z_ref_m, z_lo_m, z_hi_m))
    slope = solar_slope_w_m(z_ref, solar, home_alt_m)
    intercept = float(solar_power_w(z_ref, solar, home_alt_m)) - slope * z_ref
    grid = np.linspace(z_lo_m, z_hi_m, 257)
    excess = float(np.max(slope * grid + intercept - solar_power_w(grid, solar, home_alt_m)))
    shift = max(excess, 0.0)
    return slope, intercept - shift, shift


def paper_solar_line(solar: SolarSettings) -> tuple[float, float]:
    """Table I's (17): c3 z + c4, as printed (the paper's home is at sea level). Not a
    lower bound of (5) (model-notes.md item 5)."""
    return solar.paper_c3_w_m, solar.paper_c4_w


def program_solar_line(z_ref_m: float, z_lo_m: float, z_hi_m: float,
                       solar: SolarSettings, home_alt_m: float = 0.0) -> tuple[float, float]:
    """The solar line the program uses, by ``solar.bound``, in the planner's frame
    (z above a home at ``home_alt_m`` AMSL)."""
    if not solar.enabled:
        return 0.0, 0.0
    if solar.bound == "paper":
        return paper_solar_line(solar)
    slope, intercept, _ = solar_lower_line(z_ref_m, z_lo_m, z_hi_m, solar, home_alt_m)
    return slope, intercept


# --- battery -----------------------------------------------------------------------

def battery_trace_j(power_w: np.ndarray, harvest_w: np.ndarray, slot_s: float,
                    battery: BatterySettings, start_j: float | None = None) -> np.ndarray:
    """Battery energy at the start of each slot and after the last, J (length K + 1).

    Energy is not clipped at the capacity: the bookkeeping stays exact and a full
    battery simply shows a value above E0 (harvest beyond capacity would be shed).
    """
    start = battery.capacity_j if start_j is None else start_j
    net = (np.asarray(harvest_w, dtype=float) - np.asarray(power_w, dtype=float)) * slot_s
    return start + np.concatenate([[0.0], np.cumsum(net)])


# --- rotary wing (20)-(21) ---------------------------------------------------------

def rotary_level_power_w(horizontal_speed_m_s: np.ndarray | float,
                         rw: RotaryWingSettings) -> np.ndarray:
    """Level-flight power (20) of the rotary-wing monitor, W."""
    vh = np.asarray(horizontal_speed_m_s, dtype=float)
    v0 = rw.induced_velocity_m_s
    blade = rw.blade_profile_power_w * (1.0 + 3.0 * vh**2 / rw.tip_speed_m_s**2)
    induced = rw.induced_power_w * np.sqrt(np.sqrt(1.0 + vh**4 / (4.0 * v0**4))
                                           - vh**2 / (2.0 * v0**2))
    parasite = 0.5 * rw.fuselage_drag_ratio * rw.air_density_kg_m3 * rw.rotor_solidity \
        * rw.disc_area_m2 * vh**3
    return blade + induced + parasite


def rotary_power_w(horizontal_speed_m_s: np.ndarray | float, climb_rate_m_s: np.ndarray | float,
                   rw: RotaryWingSettings, mode: str = "clip") -> np.ndarray:
    """Total rotary-wing power: (20) plus the vertical term (21), W g dz/dt.

    (21) is signed in the paper; descending lowers the power needed but does not
    recharge the battery, so the sum is counted by ``mode`` like the fixed-wing power.
    """
    vertical = rw.mass_kg * rw.gravity_m_s2 * np.asarray(climb_rate_m_s, dtype=float)
    return count_power(rotary_level_power_w(horizontal_speed_m_s, rw) + vertical, mode)
