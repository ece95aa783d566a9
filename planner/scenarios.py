"""Scenarios: a mission described by plain data (a TOML table), parsed without I/O.

Reading files is the caller's business (service/scenario_files.py); this module only
turns a mapping into typed, validated settings. Unknown keys are errors that name the
section and key.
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
            raise SettingsError("scenario.duration_s must be > 0")
        if self.planner.z_min_m <= self.target.altitude_m and self.target.kind != "waypoints":
            raise SettingsError(
                f"planner.z_min_m ({self.planner.z_min_m}) must be above the target "
                f"altitude target.altitude_m ({self.target.altitude_m})")

    @property
    def slots(self) -> int:
        return int(round(self.duration_s / self.planner.slot_s))


_SECTIONS = {"scenario", "planner", "fixed_wing", "solar", "battery", "rotary_wing", "start",
             "target", "forecast"}


def scenario_from_mapping(data: dict[str, Any], default_name: str = "custom") -> Scenario:
    """Build a Scenario from a parsed TOML document (see README, "Scenario files")."""
    unknown = sorted(set(data) - _SECTIONS)
    if unknown:
        raise SettingsError(f"unknown section(s) {', '.join(unknown)}; "
                            f"allowed: {', '.join(sorted(_SECTIONS))}")
    head = dict(data.get("scenario", {}))
    allowed_head = {"name", "description", "duration_s", "seed"}
    bad = sorted(set(head) - allowed_head)
    if bad:
        raise SettingsError(f"unknown key(s) in [scenario]: {', '.join(bad)}; "
                            f"allowed: {', '.join(sorted(allowed_head))}")
    target = dict(data.get("target", {}))
    if "waypoints" in target:
        target["waypoints"] = tuple(tuple(float(c) for c in wp) for wp in target["waypoints"])
    try:
        duration = float(head.get("duration_s", 30.0))
        seed = int(head.get("seed", 0))
    except (TypeError, ValueError) as exc:
        raise SettingsError(f"[scenario]: {exc}") from exc
    return Scenario(
        name=str(head.get("name", default_name)),
        description=str(head.get("description", "")),
        duration_s=duration,
        seed=seed,
        planner=from_mapping(PlannerSettings, data.get("planner"), "planner"),
        vehicle=VehicleModel(
            airframe=from_mapping(FixedWingSettings, data.get("fixed_wing"), "fixed_wing"),
            solar=from_mapping(SolarSettings, data.get("solar"), "solar"),
            battery=from_mapping(BatterySettings, data.get("battery"), "battery"),
        ),
        rotary=from_mapping(RotaryWingSettings, data.get("rotary_wing"), "rotary_wing"),
        start=from_mapping(MonitorStart, data.get("start"), "start"),
        target=from_mapping(TargetSpec, target, "target"),
        forecast=from_mapping(ForecastSettings, data.get("forecast"), "forecast"),
    )
