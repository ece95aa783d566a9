"""Settings dataclasses: every physical parameter and planner knob, one frozen
dataclass per section, with the paper's Tables I-II as defaults.

Frame convention for the whole ``planner`` package: the paper's local frame,
x east, y north, z up, metres, about a home origin.

``from_mapping`` builds a section from a plain dict (a TOML table): every value is
checked against its field's annotated type (bool, int, float, str, an enum, a tuple,
``X | None``), non-finite numbers are rejected, and unknown keys and out-of-range
values raise ``SettingsError`` with one line naming ``section.key``.

Unit suffixes (one convention for every name in a file the project reads or writes:
TOML scenarios, summary.json, trajectory.csv, bench JSON, the wire schemas): the unit
is written as its SI symbol, so joules and watts are upper case (``capacity_J``,
``irradiance_W_m2``, ``energy_used_J``) and metres, seconds, kilograms, degrees are
lower case (``d_min_m``, ``slot_s``, ``mass_kg``, ``heading_deg``). Python attribute
names stay lower case (PEP 8); ``file_key`` maps an attribute to its key in a file. A
key written with the other case (``capacity_j``) is rejected with an error that names
the right spelling.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import types
import typing
from dataclasses import dataclass, field
from typing import Any, TypeVar


class SettingsError(ValueError):
    """A configuration value is missing, unknown or out of range; names the key."""


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _positive(section: str, **values: float) -> None:
    for key, value in values.items():
        if not (_is_number(value) and math.isfinite(value) and value > 0):
            raise SettingsError(f"{section}.{key} must be a finite number > 0, got {value!r}")


def _unit_interval(section: str, **values: float) -> None:
    for key, value in values.items():
        if not (_is_number(value) and 0 < value < 1):
            raise SettingsError(f"{section}.{key} must be in (0, 1), got {value!r}")


def _finite(section: str, obj: Any) -> None:
    """Every float field of the dataclass ``obj`` is a finite number (NaN passes every
    comparison, so range checks alone would let it through)."""
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if isinstance(value, float) and not math.isfinite(value):
            raise SettingsError(f"{section}.{file_key(f.name)} must be a finite number, "
                                f"got {value!r}")


def _choice(section: str, key: str, enum_cls: type[enum.Enum], value: Any) -> Any:
    """``value`` as a member of ``enum_cls`` (a member or its string value)."""
    try:
        return enum_cls(value)
    except ValueError:
        raise SettingsError(
            f"{section}.{key} must be one of {', '.join(repr(m.value) for m in enum_cls)}, "
            f"got {value!r}") from None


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
POWER_MODES = tuple(m.value for m in PowerMode)
LOAD_FACTOR_BOUNDS = tuple(b.value for b in LoadFactorBound)
SOLAR_BOUNDS = tuple(b.value for b in SolarBound)

# unit symbols written upper case in file keys (SI: J, W); every other token is as is
_UPPER_UNITS = {"j": "J", "w": "W"}


def file_key(name: str) -> str:
    """The key of attribute ``name`` in a file (SI symbol case: ``capacity_j`` ->
    ``capacity_J``, ``irradiance_w_m2`` -> ``irradiance_W_m2``)."""
    return "_".join(_UPPER_UNITS.get(token, token) for token in name.split("_"))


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
        _finite(s, self)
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
        _positive("rotary_wing", **{file_key(f.name): getattr(self, f.name)
                                    for f in dataclasses.fields(self)})


@dataclass(frozen=True)
class SolarSettings:
    """Solar harvest model (5) and its linear lower bound. (5) is a function of the
    altitude above mean sea level; the home's altitude is ``VehicleModel.home_alt_m``."""

    efficiency: float = 0.4  # eta
    panel_area_m2: float = 0.5  # S
    irradiance_w_m2: float = 1367.0  # P_i
    extinction: float = 0.8978  # alpha
    bound: SolarBound = SolarBound.TANGENT
    paper_c3_w_m: float = 0.0097
    paper_c4_w: float = 165.83
    enabled: bool = True  # False: no harvesting (the "W/O EH" curves)

    def __post_init__(self) -> None:
        _finite("solar", self)
        _positive("solar", panel_area_m2=self.panel_area_m2,
                  irradiance_W_m2=self.irradiance_w_m2, extinction=self.extinction)
        _unit_interval("solar", efficiency=self.efficiency)
        object.__setattr__(self, "bound", _choice("solar", "bound", SolarBound, self.bound))


@dataclass(frozen=True)
class BatterySettings:
    """Battery: E0 and the consumable fraction eta0; the reserve is (1 - eta0) E0."""

    capacity_j: float = 4000.0  # E0
    consumable_fraction: float = 0.5  # eta0

    def __post_init__(self) -> None:
        _finite("battery", self)
        _positive("battery", capacity_J=self.capacity_j)
        _unit_interval("battery", consumable_fraction=self.consumable_fraction)

    @property
    def reserve_j(self) -> float:
        return (1.0 - self.consumable_fraction) * self.capacity_j


GRIDS = ("uniform", "graded")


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
    power_mode: PowerMode = PowerMode.CLIP
    load_factor_bound: LoadFactorBound = LoadFactorBound.PROJECTION
    # "sca": Algorithm 1 (the paper's); "nlp": the exact per-slot problem by a Newton-type
    # NLP solver (planner/nlp.py, CasADi: the optional dependency shadowwing[nlp])
    method: str = "sca"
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
    # Manoeuvring targets (planner/reachable.py): the robust band for leads up to
    # robust_lead_s, and the target's limits that the "reach" band assumes.
    robust_band: RobustBand = RobustBand.OFF
    robust_lead_s: float = 3.0
    target_accel_max_m_s2: float = 5.0
    target_speed_max_m_s: float = 15.0
    # Credit the kinetic energy left at the horizon's end (an MPC terminal cost;
    # without it every plan brakes at its end to "spend" its kinetic energy).
    terminal_kinetic_credit: bool = True
    # Rejoining the band from far outside it (planner/rejoin.py): beyond d_max +
    # rejoin_enter_m the plan is a guidance law that closes at most at
    # rejoin_closing_max_m_s and brakes at most at rejoin_brake_m_s2 (a low-drag fixed wing
    # cannot brake at a_max); 0 = off (the SCA chases the target itself). Fixed wing only.
    rejoin_enter_m: float = 30.0
    rejoin_brake_m_s2: float = 0.3
    rejoin_closing_max_m_s: float = 10.0
    # Solver
    solver_tol: float = 1e-6
    time_budget_s: float | None = 0.15  # anytime mode: stop SCA when spent (None = no deadline)
    # Time grid of the subproblem (planner/grid.py, docs/planner.md): "uniform" = one
    # stage per slot (the paper's); "graded" = a stage starting s slots ahead lasts
    # min(grid_coarse_slots, 1 + s // grid_fine_slots) slots. Fixed wing, projection
    # bound, power_mode clip or signed, robust_band not contingency; else uniform.
    grid: str = "graded"
    grid_fine_slots: int = 10
    grid_coarse_slots: int = 5
    # Load shedding (planner/mpc.py): after shed_after_slots warm slots in a row over
    # shed_load_fraction of time_budget_s, plan on the next coarser grid (up to
    # shed_levels); back one level after recover_after_slots slots whose cost, scaled to
    # the finer grid, stays under recover_load_fraction of the budget. 0 levels = off.
    shed_levels: int = 2
    shed_after_slots: int = 3
    shed_load_fraction: float = 0.8
    recover_after_slots: int = 25
    recover_load_fraction: float = 0.5

    def __post_init__(self) -> None:
        s = "planner"
        _finite(s, self)
        _positive(s, slot_s=self.slot_s, d_min_m=self.d_min_m, d_max_m=self.d_max_m,
                  sca_tol=self.sca_tol, solver_tol=self.solver_tol,
                  slack_penalty_dist_per_m=self.slack_penalty_dist_per_m,
                  slack_penalty_energy_per_J=self.slack_penalty_energy_per_j)
        for key in ("horizon", "sca_max_iter"):
            if isinstance(getattr(self, key), bool):
                raise SettingsError(f"{s}.{key} must be an integer, got {getattr(self, key)!r}")
        if not (isinstance(self.horizon, int) and self.horizon >= 2):
            raise SettingsError(f"{s}.horizon must be an integer >= 2, got {self.horizon!r}")
        if not (isinstance(self.sca_max_iter, int) and self.sca_max_iter >= 1):
            raise SettingsError(f"{s}.sca_max_iter must be an integer >= 1")
        if self.method not in ("sca", "nlp"):
            raise SettingsError(f"{s}.method must be 'sca' or 'nlp', got {self.method!r}")
        if self.mu_horizontal < 0 or self.mu_vertical < 0:
            raise SettingsError(f"{s}.mu_horizontal and {s}.mu_vertical must be >= 0")
        if self.d_min_m >= self.d_max_m:
            raise SettingsError(f"{s}.d_min_m must be below {s}.d_max_m")
        if self.z_min_m >= self.z_max_m:
            raise SettingsError(f"{s}.z_min_m must be below {s}.z_max_m")
        object.__setattr__(self, "power_mode",
                           _choice(s, "power_mode", PowerMode, self.power_mode))
        object.__setattr__(self, "load_factor_bound",
                           _choice(s, "load_factor_bound", LoadFactorBound,
                                   self.load_factor_bound))
        if self.margin_sigmas < 0 or self.margin_max_m < 0:
            raise SettingsError(f"{s}.margin_sigmas and {s}.margin_max_m must be >= 0")
        object.__setattr__(self, "robust_band",
                           _choice(s, "robust_band", RobustBand, self.robust_band))
        _positive(s, robust_lead_s=self.robust_lead_s,
                  target_accel_max_m_s2=self.target_accel_max_m_s2,
                  target_speed_max_m_s=self.target_speed_max_m_s)
        if self.rejoin_enter_m < 0 or 0 < self.rejoin_enter_m <= 5.0:
            raise SettingsError(f"{s}.rejoin_enter_m must be 0 (off) or above 5 m (the "
                                f"distance beyond the band at which the SCA takes over again)")
        _positive(s, rejoin_brake_m_s2=self.rejoin_brake_m_s2,
                  rejoin_closing_max_m_s=self.rejoin_closing_max_m_s)
        if self.grid not in GRIDS:
            raise SettingsError(f"{s}.grid must be one of {', '.join(map(repr, GRIDS))}, "
                                f"got {self.grid!r}")
        for key in ("grid_fine_slots", "grid_coarse_slots", "shed_levels", "shed_after_slots",
                    "recover_after_slots"):
            value = getattr(self, key)
            low = 0 if key == "shed_levels" else 1
            if not (isinstance(value, int) and not isinstance(value, bool)
                    and low <= value <= 1000):
                raise SettingsError(f"{s}.{key} must be an integer in {low}..1000, "
                                    f"got {value!r}")
        _unit_interval(s, shed_load_fraction=self.shed_load_fraction,
                       recover_load_fraction=self.recover_load_fraction)
        if self.recover_load_fraction >= self.shed_load_fraction:
            raise SettingsError(f"{s}.recover_load_fraction must be below "
                                f"{s}.shed_load_fraction")
        if self.time_budget_s == 0:  # TOML has no null: 0 means "no deadline"
            object.__setattr__(self, "time_budget_s", None)
        if self.time_budget_s is not None and not (
                _is_number(self.time_budget_s) and math.isfinite(self.time_budget_s)
                and self.time_budget_s > 0):
            raise SettingsError(f"{s}.time_budget_s must be > 0 (seconds) or 0 (no deadline)")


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
        if not (_is_number(self.home_alt_m) and -500.0 <= self.home_alt_m <= 9000.0):
            raise SettingsError(f"home.alt_m must be a home altitude above mean sea level "
                                f"in [-500, 9000] m, got {self.home_alt_m!r}")


T = TypeVar("T")


def _type_name(hint: Any) -> str:
    if isinstance(hint, type) and issubclass(hint, enum.Enum):
        return "one of " + ", ".join(repr(m.value) for m in hint)
    names = {bool: "true or false", int: "an integer", float: "a finite number",
             str: "a string"}
    if hint in names:
        return names[hint]
    if typing.get_origin(hint) is tuple:
        return "an array"
    return str(hint)


def _convert(where: str, value: Any, hint: Any) -> Any:
    """``value`` checked against the annotation ``hint``, converted to its Python type
    (int -> float for float fields, str -> enum member, list -> tuple)."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        options = [h for h in typing.get_args(hint) if h is not type(None)]
        if value is None and len(options) < len(typing.get_args(hint)):
            return None
        errors = []
        for option in options:
            try:
                return _convert(where, value, option)
            except SettingsError as exc:
                errors.append(exc)
        if len(errors) == 1:
            raise errors[0]
        raise SettingsError(f"{where} must be {' or '.join(_type_name(o) for o in options)}, "
                            f"got {value!r}")
    if origin is tuple:
        args = typing.get_args(hint)
        if not isinstance(value, list | tuple):
            raise SettingsError(f"{where} must be an array, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(f"{where}[{i}]", v, args[0]) for i, v in enumerate(value))
        if len(args) != len(value):
            raise SettingsError(f"{where} must have {len(args)} elements, got {value!r}")
        return tuple(_convert(f"{where}[{i}]", v, a)
                     for i, (v, a) in enumerate(zip(value, args, strict=True)))
    if hint is bool:
        if not isinstance(value, bool):
            raise SettingsError(f"{where} must be true or false, got {value!r}")
        return value
    if hint is int:
        if not isinstance(value, int) or isinstance(value, bool):
            raise SettingsError(f"{where} must be an integer, got {value!r}")
        return value
    if hint is float:
        if not _is_number(value):
            raise SettingsError(f"{where} must be a finite number, got {value!r}")
        number = float(value)
        if not math.isfinite(number):
            raise SettingsError(f"{where} must be a finite number, got {value!r}")
        return number
    if hint is str:
        if not isinstance(value, str):
            raise SettingsError(f"{where} must be a string, got {value!r}")
        return value
    if isinstance(hint, type) and issubclass(hint, enum.Enum):
        if isinstance(value, hint):
            return value
        if not isinstance(value, str):
            raise SettingsError(f"{where} must be {_type_name(hint)}, got {value!r}")
        try:
            return hint(value)
        except ValueError:
            raise SettingsError(f"{where} must be {_type_name(hint)}, got {value!r}") from None
    raise TypeError(f"from_mapping cannot check the annotation {hint!r} of {where}")


def from_mapping(cls: type[T], data: Any, section: str) -> T:
    """Build settings ``cls`` from a mapping (a TOML table) whose keys are the fields'
    ``file_key`` names. Every value is checked against its field's annotation (also
    for fields whose default is None or a factory); errors are one line naming
    ``section.key``."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise SettingsError(f"[{section}] must be a table, got {data!r}")
    hints = typing.get_type_hints(cls)
    by_key = {file_key(f.name): f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    wrong_case = {k.lower(): k for k in by_key if k != k.lower()}
    kwargs: dict[str, Any] = {}
    unknown = []
    for key, value in data.items():
        if not isinstance(key, str) or key not in by_key:
            right = wrong_case.get(str(key).lower())
            if right is not None:
                raise SettingsError(
                    f"{section}.{key}: unit suffixes are written as SI symbols (J, W upper "
                    f"case); write {right}")
            unknown.append(str(key))
            continue
        name = by_key[key]
        kwargs[name] = _convert(f"{section}.{key}", value, hints[name])
    if unknown:
        raise SettingsError(
            f"unknown key(s) in [{section}]: {', '.join(sorted(unknown))}; "
            f"allowed: {', '.join(sorted(by_key))}")
    try:
        return cls(**kwargs)
    except SettingsError:
        raise
    except (TypeError, ValueError) as exc:
        raise SettingsError(f"[{section}]: {exc}") from exc


class ForecastKind(enum.StrEnum):
    """How the planner-only mission forecasts the target (see ForecastSettings)."""

    IMM = "imm"
    CV_KALMAN = "cv-kalman"
    TRUTH_NOISE = "truth-noise"
    GROWING_NOISE = "growing-noise"
    PERFECT = "perfect"


FORECAST_KINDS = tuple(k.value for k in ForecastKind)


@dataclass(frozen=True)
class ForecastSettings:
    """How the planner-only mission forecasts the target over the horizon.

    ``imm`` / ``cv-kalman``: filterpy filters fed noisy position measurements of the
    true target (one per slot), forecasting L steps with growing covariance.
    ``truth-noise``: the paper's model, truth + N(0, noise_sigma_m^2) per axis.
    ``growing-noise``: the paper's Fig. 13, truth + 0.5 t eps with t the lead time in
    seconds and eps ~ N(0, noise_sigma_m^2). ``perfect``: the truth (offline scheme).
    """

    kind: ForecastKind = ForecastKind.IMM
    measurement_sigma_m: float = 0.5
    noise_sigma_m: float = 0.5
    max_outliers: int = 5  # imm / cv-kalman: consecutive gated-out fixes before a re-init
    # imm / cv-kalman: re-init already at this many consecutive outliers growing the same
    # way (a manoeuvre; planner/predictor.py FilterTuning); 0 = off
    confirm_outliers: int = 2

    def __post_init__(self) -> None:
        _finite("forecast", self)
        object.__setattr__(self, "kind", _choice("forecast", "kind", ForecastKind, self.kind))
        if self.measurement_sigma_m < 0 or self.noise_sigma_m < 0:
            raise SettingsError("forecast.measurement_sigma_m and forecast.noise_sigma_m "
                                "must be >= 0")
        if (not isinstance(self.max_outliers, int) or isinstance(self.max_outliers, bool)
                or not 1 <= self.max_outliers <= 100):
            raise SettingsError(f"forecast.max_outliers must be an integer in 1..100, "
                                f"got {self.max_outliers!r}")
        if (not isinstance(self.confirm_outliers, int) or isinstance(self.confirm_outliers, bool)
                or self.confirm_outliers == 1 or not 0 <= self.confirm_outliers <= 100):
            raise SettingsError(f"forecast.confirm_outliers must be 0 (off) or an integer in "
                                f"2..100, got {self.confirm_outliers!r}")
