"""Warm starts for a slot's solve: the previous plan shifted with a tail that stays
inside the bounds (docs/planner.md, *Warm starts*)."""

from __future__ import annotations

import numpy as np

from planner.envelope import envelope_of, project
from planner.sca import clip_accel, clip_speed
from planner.settings import PlannerSettings, VehicleModel
from planner.slotscore import band_margin_m
from planner.types import Plan, TargetForecast

# closed-loop bandwidth of the tracking law, rad/s (critically damped); slow enough that
# the acceleration bound is rarely active, fast enough to settle within a few seconds
OMEGA_RAD_S = 0.6
_INSIDE = 0.5  # aim this far inside the band and the altitude range, m
BRAKE_M_S2 = 2.5  # vertical braking of the altitude guard (within a_max = 4 m/s^2)
# the previous plan's last slots are re-flown by the tracking law, not copied: a plan
# may end diving onto the floor, which one appended slot cannot stop
REFLY_SLOTS = 15


def band_point(target_m: np.ndarray, offset_m: np.ndarray, settings: PlannerSettings,
               margin_m: float) -> np.ndarray:
    """target + offset projected into the (tightened) distance band and the altitude
    range: the altitude is clipped first, then the horizontal offset is scaled so that
    the 3-D distance lies inside [d_min + margin, d_max - margin]."""
    st = settings
    lo = st.d_min_m + margin_m + _INSIDE
    hi = max(lo, st.d_max_m - margin_m - _INSIDE)
    z = float(np.clip(target_m[2] + offset_m[2], st.z_min_m + _INSIDE, st.z_max_m - _INSIDE))
    dz = z - target_m[2]
    if abs(dz) > hi:  # the altitude range forces a point closer to the target's height
        z = target_m[2] + np.sign(dz) * 0.9 * hi
        z = float(np.clip(z, st.z_min_m + _INSIDE, st.z_max_m - _INSIDE))
        dz = z - target_m[2]
    horiz = np.asarray(offset_m[:2], float)
    h_norm = float(np.linalg.norm(horiz))
    want = float(np.clip(np.hypot(h_norm, dz), lo, hi))
    h_want = np.sqrt(max(want**2 - dz**2, 0.0))
    direction = horiz / h_norm if h_norm > 1e-6 else np.array([1.0, 0.0])
    return np.array([target_m[0] + h_want * direction[0], target_m[1] + h_want * direction[1], z])


def _limit(v: np.ndarray, a: np.ndarray, dt: float, vehicle: VehicleModel) -> np.ndarray:
    """The acceleration nearest ``a`` whose next velocity keeps the speed range and the
    climb/dive limits, within the acceleration ball (a few fixed-point passes)."""
    af = vehicle.airframe
    a_max = af.a_max_m_s2 * (1.0 - 1e-6)
    for _ in range(3):
        n = float(np.linalg.norm(a))
        if n > a_max:
            a = a * (a_max / n)
        w = clip_speed(v + dt * a, af.v_min_m_s + 0.05, af.v_max_m_s - 0.05)
        speed = float(np.linalg.norm(w))
        climb, dive = 0.98 * af.sin_climb_max * speed, 0.98 * af.sin_dive_max * speed
        if w[2] > climb or w[2] < -dive:
            h = float(np.linalg.norm(w[:2]))
            wz = float(np.clip(w[2], -dive, climb))
            scale = np.sqrt(max(speed**2 - wz**2, 0.0)) / max(h, 1e-9)
            w = np.array([w[0] * scale, w[1] * scale, wz]) if h > 1e-9 else \
                np.array([np.sqrt(max(speed**2 - wz**2, 0.0)), 0.0, wz])
        a_new = (w - v) / dt
        if np.allclose(a_new, a, atol=1e-9):
            break
        a = a_new
    n = float(np.linalg.norm(a))
    a = a * (a_max / n) if n > a_max else a
    env = envelope_of(af)
    # the fixed wing: along, across and normal to the path of this slot's start velocity
    return a if env is None else project(v, a, env)


def _altitude_guard(z: float, vz: float, az: float, settings: PlannerSettings,
                    dt: float) -> float:
    """A vertical acceleration that keeps the altitude range: once the stopping distance
    of the vertical speed (at BRAKE_M_S2) reaches the room left to the floor or the
    ceiling, brake at that rate."""
    floor, ceiling = settings.z_min_m + _INSIDE, settings.z_max_m - _INSIDE
    if vz < 0 and z + vz * dt - floor <= vz * vz / (2 * BRAKE_M_S2):
        return max(az, BRAKE_M_S2)
    if vz > 0 and ceiling - (z + vz * dt) <= vz * vz / (2 * BRAKE_M_S2):
        return min(az, -BRAKE_M_S2)
    return az


def tracking_warm_start(previous: Plan | None, shift: int, q0: np.ndarray, v0: np.ndarray,
                        forecast: TargetForecast, settings: PlannerSettings,
                        vehicle: VehicleModel) -> np.ndarray:
    """Accelerations (L, 3) of the warm start for a slot starting at (q0, v0).

    ``previous``: the last plan (None: no previous plan, the reference is the band point
    at the current offset from the first forecast point); ``shift``: slots elapsed since
    its start."""
    st = settings
    dt = st.slot_s
    b = np.asarray(forecast.position_m, float)
    L = b.shape[0]
    margin = band_margin_m(st, forecast)
    shift = max(0, int(shift))
    kept = 0 if previous is None else max(0, min(L, previous.horizon) - shift)
    follow = max(0, kept - REFLY_SLOTS)  # slots copied from the previous plan
    q_ref = np.empty((L + 1, 3))
    v_ref = np.empty((L + 1, 3))
    a_ff = np.zeros((L, 3))
    if kept:
        q_ref[:kept + 1] = previous.position_m[shift:shift + kept + 1]
        v_ref[:kept + 1] = previous.velocity_m_s[shift:shift + kept + 1]
        a_ff[:kept] = previous.accel_m_s2[shift:shift + kept]
        offset = q_ref[kept] - (b[kept - 1] if kept >= 1 else b[0])
    else:
        q_ref[0], v_ref[0] = q0, v0
        offset = q0 - b[0]
    # target velocity and acceleration along the forecast (finite differences)
    bt = np.vstack([2 * b[0] - b[1], b]) if L >= 2 else np.vstack([b[0], b])
    vt = np.gradient(bt, dt, axis=0)
    at = np.gradient(vt, dt, axis=0)
    for k in range(kept + 1, L + 1):
        q_ref[k] = band_point(b[k - 1], offset, st, float(margin[k - 1]))
        v_ref[k] = vt[k]
        a_ff[k - 1] = at[k]
    kp, kd = OMEGA_RAD_S**2, 2.0 * OMEGA_RAD_S
    accel = np.empty((L, 3))
    q, v = np.asarray(q0, float).copy(), np.asarray(v0, float).copy()
    for k in range(L):
        # aim at the reference one slot ahead (where this slot's acceleration lands)
        if k < follow and np.allclose(q, q_ref[k], atol=1e-9) and np.allclose(v, v_ref[k],
                                                                           atol=1e-9):
            # on the previous plan (feasible): keep its acceleration exactly
            a = clip_accel(a_ff[k], vehicle.airframe.a_max_m_s2)
            accel[k] = a
            q = q + v * dt + 0.5 * a * dt**2
            v = v + a * dt
            continue
        a = a_ff[k] + kp * (q_ref[k + 1] - (q + v * dt)) + kd * (v_ref[k + 1] - v)
        a[2] = _altitude_guard(q[2], v[2], a[2], st, dt)
        a = _limit(v, a, dt, vehicle)
        accel[k] = a
        q = q + v * dt + 0.5 * a * dt**2
        v = v + a * dt
    return accel
