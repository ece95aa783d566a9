"""Scenarios: a mission described by plain data (a TOML table), parsed without I/O.

Turns a mapping into typed, validated settings through ``planner.keys.build``; reading
files is service/scenario_files.py's job (rules: docs/scenarios.md)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

from planner.keys import build, check_fields, check_sections, key, reference, show
from planner.settings import (
    BatterySettings,
    FixedWingSettings,
    ForecastSettings,
    PlannerSettings,
    RotaryWingSettings,
    SettingsError,
    SolarSettings,
    VehicleModel,
)
from planner.targets import TargetSpec


@dataclass(frozen=True)
class MonitorStart:
    """The ``[start]`` table: the monitor's state at t = 0 (paper frame). Model-notes: the
    paper's printed start violates d_min; (-3, 0, 102) at (9, 0, 0) m/s is feasible."""

    SECTION: ClassVar[str] = "start"
    x_m: float = key(-3.0, "monitor start east, m")
    y_m: float = key(0.0, "monitor start north, m")
    z_m: float = key(102.0, "monitor start height above home z0, m")
    vx_m_s: float = key(9.0, "start velocity east, m/s")
    vy_m_s: float = key(0.0, "start velocity north, m/s")
    vz_m_s: float = key(0.0, "start velocity up, m/s")
    battery_j: float | None = key(None, "battery at t = 0, J; leave it out for a full "
                                  "battery (E0)", ge=0)

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True)
class ScenarioHome:
    """The ``[home]`` table: the origin of the planner's frame. z is the height above
    it; ``alt_m`` (above mean sea level) is where the solar model (5) is evaluated from."""

    SECTION: ClassVar[str] = "home"
    alt_m: float = key(0.0, "altitude of the home (the frame's origin) above mean sea "
                       "level, m; the solar harvest (5) is evaluated at z + alt_m (0: the "
                       "paper's sea-level home)", ge=-500, le=9000)

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True)
class ScenarioHead:
    """The ``[scenario]`` table: what the mission is called and how long it runs."""

    SECTION: ClassVar[str] = "scenario"
    name: str = key("custom", "identifier shown in outputs", default_doc="the file name")
    description: str = key("", "free text")
    duration_s: float = key(30.0, "mission length T, s (slots = duration_s / "
                            "planner.slot_s)", gt=0)
    seed: int = key(0, "seed of the forecast noise (the target has its own seed in "
                    "[target])")

    def __post_init__(self) -> None:
        check_fields(self)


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
            raise SettingsError("scenario.duration_s", f"must be a finite number > 0, "
                                f"got {show(self.duration_s)}")
        if self.duration_s / self.planner.slot_s > 1e6:
            raise SettingsError("scenario.duration_s", f"{self.duration_s:g} s is more than "
                                f"a million slots of planner.slot_s")
        if self.planner.z_min_m <= self.target.altitude_m and self.target.kind != "waypoints":
            raise SettingsError("planner.z_min_m", f"must be above the target altitude "
                                f"target.altitude_m ({self.target.altitude_m:g}), "
                                f"got {show(self.planner.z_min_m)}")

    @property
    def slots(self) -> int:
        return int(round(self.duration_s / self.planner.slot_s))


# every table of a scenario file, in the order docs/scenarios.md lists them
SECTIONS: dict[str, type] = {
    "scenario": ScenarioHead, "planner": PlannerSettings, "fixed_wing": FixedWingSettings,
    "solar": SolarSettings, "battery": BatterySettings, "home": ScenarioHome,
    "rotary_wing": RotaryWingSettings, "start": MonitorStart, "target": TargetSpec,
    "forecast": ForecastSettings}


def scenario_from_mapping(data: dict[str, Any], default_name: str = "custom") -> Scenario:
    """Build a Scenario from a parsed TOML document (docs/scenarios.md)."""
    if not isinstance(data, dict):
        raise SettingsError(f"a scenario must be a table of sections, got {show(data)}")
    check_sections(data, SECTIONS)
    t = {name: build(cls, data.get(name), name) for name, cls in SECTIONS.items()}
    head = t["scenario"]
    return Scenario(
        name=head.name if "name" in (data.get("scenario") or {}) else default_name,
        description=head.description,
        duration_s=head.duration_s,
        seed=head.seed,
        planner=t["planner"],
        vehicle=VehicleModel(airframe=t["fixed_wing"], solar=t["solar"],
                             battery=t["battery"], home_alt_m=t["home"].alt_m),
        rotary=t["rotary_wing"],
        start=t["start"],
        target=t["target"],
        forecast=t["forecast"],
    )


def key_reference() -> str:
    """Every scenario key as Markdown, one table per section (docs/scenarios.md embeds it)."""
    return "\n".join(reference(cls, name) for name, cls in SECTIONS.items())
