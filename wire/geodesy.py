"""Geodetic <-> local frame conversions about a home origin, done once at the edges.

x east and y north on home's tangent plane, z the height above home (docs/formats.md)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pymap3d


class GeodesyError(ValueError):
    """A coordinate that is not finite or out of range."""


@dataclass(frozen=True)
class Home:
    lat_deg: float
    lon_deg: float
    alt_m: float  # AMSL

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lat_deg) and math.isfinite(self.lon_deg)
                and math.isfinite(self.alt_m)):
            raise GeodesyError(f"home must be finite, got {self!r}")
        if abs(self.lat_deg) > 90 or abs(self.lon_deg) > 180:
            raise GeodesyError(f"home latitude/longitude out of range: {self!r}")

    @classmethod
    def parse(cls, text: str) -> Home:
        """``LAT,LON,ALT_AMSL`` (degrees, metres)."""
        try:
            lat, lon, alt = (float(p) for p in text.split(","))
        except ValueError as exc:
            raise GeodesyError(f"home expects LAT,LON,ALT, got {text!r}") from exc
        return cls(lat, lon, alt)

    @classmethod
    def of(cls, value: Home | Sequence[float]) -> Home:
        """``value`` itself if a Home, else a Home from ``(lat_deg, lon_deg, alt_m)``."""
        if isinstance(value, Home):
            return value
        try:
            lat, lon, alt = (float(v) for v in value)
        except (TypeError, ValueError) as exc:
            raise GeodesyError(f"home must be a Home or (lat_deg, lon_deg, alt_m), "
                               f"got {value!r}") from exc
        return cls(lat, lon, alt)

    def as_tuple(self) -> tuple[float, float, float]:
        return self.lat_deg, self.lon_deg, self.alt_m


# The one default home of the project (the simulator's, its target's, the CLI's): the
# field ArduPilot's SITL starts at by default (CMAC, Canberra; "CMAC" in
# Tools/autotest/locations.txt of the ArduPilot tree), altitude AMSL.
DEFAULT_HOME = Home(-35.363261, 149.165230, 584.0)
EARTH_RADIUS_M = 6371008.8  # mean radius: only the first guess of to_geodetic uses it


def to_local(home: Home, lat_deg: float, lon_deg: float,
             alt_m: float) -> tuple[float, float, float]:
    """Geodetic (alt AMSL) -> (east_m, north_m, up_m) about ``home``: east and north of
    the point's foot at home's altitude, up its height above home."""
    if not (math.isfinite(lat_deg) and math.isfinite(lon_deg) and math.isfinite(alt_m)):
        raise GeodesyError(f"non-finite position {lat_deg!r}, {lon_deg!r}, {alt_m!r}")
    if abs(lat_deg) > 90 or abs(lon_deg) > 180:
        raise GeodesyError(f"latitude/longitude out of range: {lat_deg!r}, {lon_deg!r}")
    e, n, _ = pymap3d.geodetic2enu(lat_deg, lon_deg, home.alt_m, *home.as_tuple())
    return float(e), float(n), float(alt_m - home.alt_m)


def to_geodetic(home: Home, east_m: float, north_m: float,
                up_m: float) -> tuple[float, float, float]:
    """(east_m, north_m, up_m) about ``home`` -> (lat_deg, lon_deg, alt_m AMSL), the exact
    inverse of ``to_local``: the foot's tangent-plane height is found by iteration."""
    lat, lon, alt = to_geodetic_array(home, np.array([[east_m, north_m, up_m]], dtype=float))[0]
    return float(lat), float(lon), float(alt)


def to_geodetic_array(home: Home, enu_m: np.ndarray) -> np.ndarray:
    """``to_geodetic`` of every row of an (N, 3) east, north, up array at once: (N, 3)
    lat_deg, lon_deg, alt_m AMSL (a plan's path costs four vectorised calls, not 4 N)."""
    enu = np.asarray(enu_m, dtype=float).reshape(-1, 3)
    east, north = enu[:, 0], enu[:, 1]
    u = -(east * east + north * north) / (2.0 * EARTH_RADIUS_M)
    for _ in range(4):  # d alt / d u is 1 to within 1e-5 near home: converges in two
        lat, lon, foot_alt = pymap3d.enu2geodetic(east, north, u, *home.as_tuple())
        u = u + (home.alt_m - np.asarray(foot_alt, dtype=float))
    return np.column_stack([np.asarray(lat, dtype=float).reshape(-1),
                            np.asarray(lon, dtype=float).reshape(-1),
                            home.alt_m + enu[:, 2]])


def ned_to_enu(north: float, east: float, down: float) -> tuple[float, float, float]:
    """A NED vector (position or velocity) as ENU."""
    return east, north, -down


def enu_to_ned(east: float, north: float, up: float) -> tuple[float, float, float]:
    return north, east, -up
