"""Scenarios: a mission described by plain data (a TOML table), parsed without I/O.

Reading files is the caller's business (service/scenario_files.py); this module only
turns a mapping into typed, validated settings. Every value is checked against its
field's annotated type (``planner.settings.from_mapping``), the ``[scenario]`` table
included: nothing is coerced (``seed = 1.7`` is an error, not seed 1), non-finite
numbers are rejected, and unknown keys are errors that name the section and key.
Keys follow the unit-suffix convention of planner/settings.py (``battery_J``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from planner.settings import (
    BatterySettings,
    FixedWingSettings,
    ForecastSettings,
    PlannerSettings,
    RotaryWingSettings,
    SettingsError,
    SolarSettings,
    VehicleModel,
    from_mapping,
)
from planner.targets import TargetSpec


@dataclass(frozen=True)
class MonitorStart:
    """The monitor's state at t = 0 (paper frame). Model-notes: the paper's printed
    start violates d_min; (-3, 0, 102) at (9, 0, 0) m/s is feasible."""

    x_m: float = -3.0
    y_m: float = 0.0
    z_m: float = 102.0
    vx_m_s: float = 9.0
    vy_m_s: float = 0.0
    vz_m_s: float = 0.0
    battery_j: float | None = None  # None: a full battery, E0

    def __post_init__(self) -> None:
        for key in ("x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s"):
            if not math.isfinite(getattr(self, key)):
                raise SettingsError(f"start.{key} must be finite")
        if self.battery_j is not None and not (
                isinstance(self.battery_j, int | float) and not isinstance(self.battery_j, bool)
                and math.isfinite(self.battery_j) and self.battery_j >= 0):
            raise SettingsError(f"start.battery_J must be a finite number >= 0 (J), "
                                f"got {self.battery_j!r}")


@dataclass(frozen=True)
class ScenarioHome:
    """The ``[home]`` table: the origin of the planner's frame. z is the height above
    it; ``alt_m`` (above mean sea level) is where the solar model (5) is evaluated from."""

    alt_m: float = 0.0


@dataclass(frozen=True)
class ScenarioHead:
    """The ``[scenario]`` table: what the mission is called and how long it runs."""

    name: str = "custom"
    description: str = ""
    duration_s: float = 30.0
    seed: int = 0


@dataclass(frozen=True)
class Scenario:
    name: str = "custom"
    description: str = ""
    duration_s: float = 30.0
    seed: int = 0
    planner: PlannerSettings = field(default_factory=PlannerSettings)
    vehicle: VehicleModel = field(default_factory=VehicleModel)
    rotary: RotaryWingSettings = field(default_factory=RotaryWingSettings)
    start: MonitorStart = field(default_factory=MonitorStart)
    target: TargetSpec = field(default_factory=TargetSpec)
    forecast: ForecastSettings = field(default_factory=ForecastSettings)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise SettingsError(f"scenario.duration_s must be a finite number > 0, "
                                f"got {self.duration_s!r}")
        if self.duration_s / self.planner.slot_s > 1e6:
            raise SettingsError(f"scenario.duration_s of {self.duration_s:g} s is more than "
                                f"a million slots of planner.slot_s")
        if self.planner.z_min_m <= self.target.altitude_m and self.target.kind != "waypoints":
            raise SettingsError(
                f"planner.z_min_m ({self.planner.z_min_m}) must be above the target "
                f"altitude target.altitude_m ({self.target.altitude_m})")

    @property
    def slots(self) -> int:
        return int(round(self.duration_s / self.planner.slot_s))


_SECTIONS = {"scenario", "planner", "fixed_wing", "solar", "battery", "home", "rotary_wing",
             "start", "target", "forecast"}


def scenario_from_mapping(data: dict[str, Any], default_name: str = "custom") -> Scenario:
    """Build a Scenario from a parsed TOML document (docs/scenarios.md)."""
    if not isinstance(data, dict):
        raise SettingsError(f"a scenario must be a table of sections, got {data!r}")
    unknown = sorted(str(k) for k in set(data) - _SECTIONS)
    if unknown:
        raise SettingsError(f"unknown section(s) {', '.join(unknown)}; "
                            f"allowed: {', '.join(sorted(_SECTIONS))}")
    head = from_mapping(ScenarioHead, data.get("scenario"), "scenario")
    return Scenario(
        name=head.name if "name" in (data.get("scenario") or {}) else default_name,
        description=head.description,
        duration_s=head.duration_s,
        seed=head.seed,
        planner=from_mapping(PlannerSettings, data.get("planner"), "planner"),
        vehicle=VehicleModel(
            airframe=from_mapping(FixedWingSettings, data.get("fixed_wing"), "fixed_wing"),
            solar=from_mapping(SolarSettings, data.get("solar"), "solar"),
            battery=from_mapping(BatterySettings, data.get("battery"), "battery"),
            home_alt_m=from_mapping(ScenarioHome, data.get("home"), "home").alt_m,
        ),
        rotary=from_mapping(RotaryWingSettings, data.get("rotary_wing"), "rotary_wing"),
        start=from_mapping(MonitorStart, data.get("start"), "start"),
        target=from_mapping(TargetSpec, data.get("target"), "target"),
        forecast=from_mapping(ForecastSettings, data.get("forecast"), "forecast"),
    )
