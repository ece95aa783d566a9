"""Where a manoeuvring target can be (its reachable set) and the robust distance bands
built on it, ``reach`` and ``trail`` (docs/manoeuvres.md, *The reachable set and the
robust bands*).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planner.settings import PlannerSettings, RobustBand, SettingsError
from planner.types import TargetForecast

# share of the band's width that a tightening may take from each edge (problem.py caps
# its margin the same way)
BAND_SHARE = 0.45


@dataclass(frozen=True)
class TargetLimits:
    """What a target type can do: speed range, largest acceleration magnitude."""

    speed_min_m_s: float
    speed_max_m_s: float
    accel_max_m_s2: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.speed_min_m_s) and self.speed_min_m_s >= 0):
            raise SettingsError("target speed_min_m_s must be a finite number >= 0")
        for key in ("speed_max_m_s", "accel_max_m_s2"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0):
                raise SettingsError(f"target {key} must be a finite number > 0")
        if self.speed_min_m_s >= self.speed_max_m_s:
            raise SettingsError("target speed_min_m_s must be below speed_max_m_s")

    @property
    def can_reverse(self) -> bool:
        return self.speed_min_m_s == 0.0


# Defaults per target type (our choice, in line with small multirotors and fixed wings;
# a mission that knows its target sets planner.target_accel_max_m_s2 / _speed_max_m_s).
TARGET_TYPES: dict[str, TargetLimits] = {
    "rotary-wing": TargetLimits(speed_min_m_s=0.0, speed_max_m_s=15.0, accel_max_m_s2=5.0),
    "fixed-wing": TargetLimits(speed_min_m_s=9.0, speed_max_m_s=25.0, accel_max_m_s2=3.0),
}


def reach_radius_m(lead_s: np.ndarray | float, speed_m_s: float,
                   limits: TargetLimits) -> np.ndarray:
    """Radius of the disc about the constant-velocity extrapolation that holds every
    position the target can reach after ``lead_s`` (outer bound, see the module doc)."""
    tau = np.maximum(np.asarray(lead_s, dtype=float), 0.0)
    speed = max(float(speed_m_s), 0.0)
    return np.minimum(0.5 * limits.accel_max_m_s2 * tau**2,
                      (speed + limits.speed_max_m_s) * tau)


def simulate_target(p0: np.ndarray, v0: np.ndarray, accel: np.ndarray, dt: float,
                    limits: TargetLimits) -> np.ndarray:
    """Positions (K + 1, 2) of a planar target flying ``accel`` (K, 2) (clipped to the
    acceleration bound) with its speed kept inside the limits; for checking the bound."""
    p = np.array(p0, dtype=float)[:2]
    v = np.array(v0, dtype=float)[:2]
    out = [p.copy()]
    for a in np.asarray(accel, dtype=float):
        norm = float(np.linalg.norm(a))
        if norm > limits.accel_max_m_s2:
            a = a * (limits.accel_max_m_s2 / norm)
        v_new = v + a * dt
        speed = float(np.linalg.norm(v_new))
        if speed > limits.speed_max_m_s:  # the speed limit only removes acceleration
            v_new = v_new * (limits.speed_max_m_s / speed)
        p = p + 0.5 * (v + v_new) * dt
        v = v_new
        out.append(p.copy())
    return np.array(out)


def limits_from_settings(settings: PlannerSettings) -> TargetLimits:
    """The target limits a planner assumes (rotary-wing: it may stop and reverse)."""
    return TargetLimits(speed_min_m_s=0.0, speed_max_m_s=settings.target_speed_max_m_s,
                        accel_max_m_s2=settings.target_accel_max_m_s2)


def forecast_speed_m_s(forecast: TargetForecast, slot_s: float) -> float:
    """The target's horizontal speed at the forecast's start (first step of the mean)."""
    b = np.asarray(forecast.position_m, dtype=float)
    if b.shape[0] < 2:
        return 0.0
    return float(np.linalg.norm(b[1, :2] - b[0, :2]) / slot_s)


def reach_margin_m(settings: PlannerSettings, forecast: TargetForecast) -> np.ndarray:
    """Per-lead band tightening of ``robust_band = "reach"`` (zeros otherwise and beyond
    ``robust_lead_s``), before the cap at BAND_SHARE of the band's width."""
    steps = np.asarray(forecast.position_m).shape[0]
    if settings.robust_band is not RobustBand.REACH:
        return np.zeros(steps)
    lead = settings.slot_s * np.arange(1, steps + 1)
    radius = reach_radius_m(lead, forecast_speed_m_s(forecast, settings.slot_s),
                            limits_from_settings(settings))
    return np.where(lead <= settings.robust_lead_s + 1e-9, radius, 0.0)


def trail_band(settings: PlannerSettings, target_m: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, float, float]:
    """The ``trail`` band: disc centres (L, 3), a mask of the leads it applies to
    (lead <= robust_lead_s and a heading known), the disc radius and the trail
    distance. The heading at lead k is that of the forecast step k-1 -> k (the first
    step's for k = 1); a hovering forecast keeps the last heading seen; leads with no
    heading seen yet keep the ordinary band."""
    b = np.asarray(target_m, dtype=float)
    steps = b.shape[0]
    k_lead = min(steps, int(math.floor(settings.robust_lead_s / settings.slot_s + 1e-9)))
    width = settings.d_max_m - settings.d_min_m
    radius = BAND_SHARE * width
    trail = 0.5 * (settings.d_min_m + settings.d_max_m)
    step = np.diff(b[:, :2], axis=0)
    step = np.vstack([step[:1], step]) if steps > 1 else np.zeros((1, 2))
    norm = np.linalg.norm(step, axis=1)
    moving = norm > 1e-3 * settings.slot_s  # 1 mm/s
    heading = np.zeros((steps, 2))
    last = None
    for k in range(steps):
        if moving[k]:
            last = step[k] / norm[k]
        if last is not None:
            heading[k] = last
    active = np.zeros(steps, dtype=bool)
    active[:k_lead] = np.any(heading[:k_lead] != 0.0, axis=1)
    centre = b.copy()
    centre[active, :2] = b[active, :2] - trail * heading[active]
    return centre, active, radius, trail
