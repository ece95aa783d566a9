"""shadowwing planner: pure computation (no I/O). Paper frame: x east, y north, z up, metres.

The public API is named here (``from planner import MpcPlanner``); each name is imported
on first use, so that ``import planner.settings`` stays light (no solver imported).
"""

from __future__ import annotations

import importlib
from typing import Any

_HOMES = {
    "planner.mpc": ("MpcPlanner",),
    "planner.settings": (
        "Airframe", "BatterySettings", "FixedWingSettings", "ForecastKind", "ForecastSettings",
        "LoadFactorBound", "PlannerSettings", "PowerMode", "RobustBand", "RotaryWingSettings",
        "SettingsError", "SolarBound", "SolarSettings", "VehicleModel",
    ),
    "planner.types": (
        "MonitorState", "Plan", "PlanResult", "PlanStatus", "TargetForecast", "TargetObservation",
    ),
    "planner.predictor": (
        "CvKalmanPredictor", "FilterTuning", "ImmPredictor", "KalmanPredictor",
        "PredictorError", "TargetForecaster", "UpdateResult", "UpdateStatus", "make_predictor",
    ),
    "planner.setpoint": ("Setpoint", "setpoint_from_plan"),
}
_MODULE_OF = {name: module for module, names in _HOMES.items() for name in names}
__all__ = sorted(_MODULE_OF)


def __getattr__(name: str) -> Any:
    module = _MODULE_OF.get(name)
    if module is None:
        raise AttributeError(f"module 'planner' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))

