"""The fixed wing's acceleration envelope (``accel_model = "fixed-wing"``): what thrust,
drag and the speed loop deliver along the flight path, what the bank limit (and the stall
margin) allow across it, what TECS delivers normal to it in its vertical plane. The exact
check, the program's linear form about a reference direction, and the orbit verdict. Pure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planner.settings import FixedWingSettings

_EZ = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class AccelEnvelope:
    """Limits of the acceleration in the path frame (t along, h horizontal across, n the
    upward normal in the vertical plane), m/s^2. ``lateral_max`` is the program's
    constant: the bank limit, or the stall-limited turn at the speed floor if lower."""

    along_max: float
    brake_max: float
    lateral_max: float
    normal_max: float

    @property
    def magnitude_max(self) -> float:
        """The largest |a| inside the envelope (the corner of its box)."""
        return math.sqrt(max(self.along_max, self.brake_max) ** 2 + self.lateral_max**2
                         + self.normal_max**2)


def lateral_limit_m_s2(af: FixedWingSettings, speed_m_s: float | np.ndarray | None = None
                       ) -> float | np.ndarray:
    """Largest horizontal acceleration across the path at ``speed_m_s`` (default: the
    speed floor v_min): g tan(bank) in a level turn, and below it g sqrt(n^2 - 1), the
    turn at the load factor n = (V / V_stall)^2 the wing can lift (if ``stall_speed_m_s``)."""
    g = af.gravity_m_s2
    bank = g * math.tan(math.radians(af.bank_max_deg))
    speed = af.v_min_m_s if speed_m_s is None else speed_m_s
    if af.stall_speed_m_s <= 0.0:
        return bank if np.ndim(speed) == 0 else np.full(np.shape(speed), bank)
    n = (np.asarray(speed, float) / af.stall_speed_m_s) ** 2
    stall = g * np.sqrt(np.maximum(n * n - 1.0, 0.0))
    out = np.minimum(bank, stall)
    return float(out) if np.ndim(out) == 0 else out


def envelope_of(af: FixedWingSettings) -> AccelEnvelope | None:
    """The airframe's envelope, None for the isotropic model (the paper's ball)."""
    if af.accel_model != "fixed-wing":
        return None
    return AccelEnvelope(af.accel_along_max_m_s2, af.brake_max_m_s2,
                         float(lateral_limit_m_s2(af)), af.accel_normal_max_m_s2)


def path_frame(velocity_m_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit vectors (..., 3) along the path t, horizontal across it h = e_z x t / |.|, and
    the upward normal n = t x h. A velocity with no horizontal part takes h = east x t."""
    v = np.asarray(velocity_m_s, float)
    t = v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)
    h = np.cross(_EZ, t)
    hn = np.linalg.norm(h, axis=-1, keepdims=True)
    flat = hn[..., 0] < 1e-9
    if np.any(flat):
        h = np.where(flat[..., None], np.cross(np.array([1.0, 0.0, 0.0]), t), h)
        hn = np.linalg.norm(h, axis=-1, keepdims=True)
    h = h / np.maximum(hn, 1e-12)
    return t, h, np.cross(t, h)


def components(velocity_m_s: np.ndarray, accel_m_s2: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The acceleration along, across and normal to the path of ``velocity_m_s``."""
    t, h, n = path_frame(velocity_m_s)
    a = np.asarray(accel_m_s2, float)
    return np.sum(a * t, axis=-1), np.sum(a * h, axis=-1), np.sum(a * n, axis=-1)


def envelope_excess(velocity_m_s: np.ndarray, accel_m_s2: np.ndarray,
                    af: FixedWingSettings) -> np.ndarray:
    """Per row, the largest excess (m/s^2, 0 inside) of ``accel_m_s2`` over the exact
    envelope in the path frame of ``velocity_m_s`` (the slot's start velocity), the
    lateral limit at the row's own speed."""
    along, lat, nrm = components(velocity_m_s, accel_m_s2)
    speed = np.linalg.norm(np.asarray(velocity_m_s, float), axis=-1)
    lat_max = lateral_limit_m_s2(af, speed)
    out = np.maximum.reduce([along - af.accel_along_max_m_s2, -along - af.brake_max_m_s2,
                             np.abs(lat) - lat_max, np.abs(nrm) - af.accel_normal_max_m_s2])
    return np.maximum(out, 0.0)


def project(velocity_m_s: np.ndarray, accel_m_s2: np.ndarray, env: AccelEnvelope
            ) -> np.ndarray:
    """``accel_m_s2`` with each path-frame component clipped to the envelope's box (the
    nearest point of the box: the frame is orthonormal)."""
    t, h, n = path_frame(velocity_m_s)
    a = np.asarray(accel_m_s2, float)
    eps = 1e-9
    along = np.clip(np.sum(a * t, -1), -env.brake_max * (1 - eps), env.along_max * (1 - eps))
    lat = np.clip(np.sum(a * h, -1), -env.lateral_max * (1 - eps), env.lateral_max * (1 - eps))
    nrm = np.clip(np.sum(a * n, -1), -env.normal_max * (1 - eps), env.normal_max * (1 - eps))
    return along[..., None] * t + lat[..., None] * h + nrm[..., None] * n


@dataclass(frozen=True)
class OrbitCheck:
    """Whether a monitor at its speed floor can circle a hovering target inside the band."""

    admitted: bool
    radius_min_m: float  # the tightest turn at v_min: v_min^2 / a_lat
    height_max_m: float  # the largest height offset that keeps that turn in the band (nan: none)
    message: str


def orbit_check(v_min_m_s: float, lateral_max_m_s2: float, d_min_m: float, d_max_m: float,
                height_offset_m: float = 0.0) -> OrbitCheck:
    """The band [d_min, d_max] admits an orbit about a hovering target at v_min if the
    tightest turn, radius r = v_min^2 / a_lat, flown ``height_offset_m`` above (or below)
    it keeps sqrt(r^2 + dz^2) <= d_max (a wider orbit reaches d_min from inside)."""
    if not (v_min_m_s > 0 and lateral_max_m_s2 > 0 and 0 <= d_min_m < d_max_m):
        raise ValueError("orbit_check needs v_min > 0, a_lat > 0 and 0 <= d_min < d_max")
    r = v_min_m_s**2 / lateral_max_m_s2
    room = d_max_m**2 - r * r
    height_max = math.sqrt(room) if room >= 0 else float("nan")
    ok = room >= height_offset_m**2
    if ok:
        msg = (f"a hovering target can be orbited inside the band: the tightest turn at "
               f"v_min {v_min_m_s:g} m/s is {r:.1f} m (a_lat {lateral_max_m_s2:.1f} m/s^2), "
               f"within d_max {d_max_m:g} m up to {height_max:.1f} m above it")
    else:
        msg = (f"the band cannot hold an orbit of a hovering target: the tightest turn at "
               f"v_min {v_min_m_s:g} m/s is {r:.1f} m (a_lat {lateral_max_m_s2:.1f} m/s^2)"
               f"{'' if room < 0 else f' at {abs(height_offset_m):g} m height offset'}, "
               f"beyond d_max {d_max_m:g} m")
    return OrbitCheck(ok, r, height_max, msg)


def orbit_check_for(af: FixedWingSettings, d_min_m: float, d_max_m: float,
                    height_offset_m: float = 0.0) -> OrbitCheck:
    """``orbit_check`` with the airframe's speed floor and lateral limit (the bank limit
    and the stall margin, whatever its ``accel_model``: an orbit is flown by banking)."""
    return orbit_check(af.v_min_m_s, float(lateral_limit_m_s2(af)), d_min_m, d_max_m,
                       height_offset_m)
