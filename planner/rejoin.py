"""Rejoining the distance band from far outside it: a guidance plan, not the SCA.

``rejoin_plan`` closes at a speed the monitor can still brake from; ``RejoinGate``
hands over to and back from the SCA (why: docs/daemon.md, *Timing*)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.sca import rollout
from planner.settings import PlannerSettings, VehicleModel
from planner.types import Plan, TargetForecast
from planner.warmstart import _altitude_guard, _limit, band_point

TAU_S = 2.0  # velocity-error time constant of the law
GAIN_1_S = 0.4  # closing speed per metre near the aim point (linear zone)
# the airspeed loop's lag: the braking starts this much earlier (ArduPlane's TECS follows
# an airspeed demand with a lag of seconds; the ArduPlane adapter leads it by 2.5 s)
SPEED_LAG_S = 2.5


def closing_speed_m_s(e_m: float, brake_m_s2: float, closing_max_m_s: float) -> float:
    """The approach speed at distance e from the aim point: the largest s that can
    still brake to zero within e at ``brake_m_s2`` after SPEED_LAG_S at s
    (s^2 / 2b + s T = e), capped, and linear near the point."""
    b, t = brake_m_s2, SPEED_LAG_S
    s = b * (-t + np.sqrt(t * t + 2.0 * max(e_m, 0.0) / b))
    return float(min(closing_max_m_s, s, GAIN_1_S * e_m))


@dataclass(frozen=True)
class RejoinTuning:
    enter_m: float = 30.0  # rejoin once the distance exceeds d_max by this much
    exit_m: float = 5.0  # hand back to the SCA within this much of the band ...
    exit_speed_m_s: float = 3.0  # ... at a speed relative to the target under this
    brake_m_s2: float = 0.3  # the deceleration along the flight path the plan may ask for
    closing_max_m_s: float = 10.0  # the fastest approach relative to the target

    def __post_init__(self) -> None:
        for name in ("enter_m", "exit_m", "exit_speed_m_s", "brake_m_s2", "closing_max_m_s"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and np.isfinite(v) and v > 0):
                raise ValueError(f"rejoin {name} must be > 0, got {v!r}")
        if self.exit_m >= self.enter_m:
            raise ValueError("rejoin exit_m must be below enter_m (hysteresis)")


def _target_states(forecast: TargetForecast, slot_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Target positions and velocities at the plan's states 0..L (the forecast holds
    the ends of slots 1..L; state 0 is extrapolated one slot back)."""
    b = np.asarray(forecast.position_m, float)
    if len(b) >= 2:
        vel = np.diff(b, axis=0) / slot_s
        vel = np.vstack([vel[:1], vel])  # (L, 3): slot k's velocity
    else:
        vel = np.zeros_like(b)
    pos = np.vstack([b[:1] - vel[:1] * slot_s, b])  # (L + 1, 3)
    vel = np.vstack([vel[:1], vel])
    return pos, vel


def distance_and_closing(q: np.ndarray, v: np.ndarray, forecast: TargetForecast,
                         slot_s: float) -> tuple[float, float]:
    """The distance to the target now and the speed relative to it (|v - v_target|)."""
    pos, vel = _target_states(forecast, slot_s)
    return float(np.linalg.norm(q - pos[0])), float(np.linalg.norm(v - vel[0]))


def rejoin_plan(q0: np.ndarray, v0: np.ndarray, forecast: TargetForecast,
                settings: PlannerSettings, vehicle: VehicleModel,
                tuning: RejoinTuning, margin_m: float = 0.0) -> Plan:
    """The guidance plan over the forecast's horizon from (q0, v0)."""
    st, dt = settings, settings.slot_s
    L = len(forecast.position_m)
    tgt, tvel = _target_states(forecast, dt)
    q, v = np.asarray(q0, float).copy(), np.asarray(v0, float).copy()
    accel = np.zeros((L, 3))
    a_max = vehicle.airframe.a_max_m_s2
    for k in range(L):
        b, vt = tgt[k], tvel[k]
        aim = band_point(b, q - b, st, margin_m)
        e_vec = q - aim
        e = float(np.linalg.norm(e_vec))
        speed = closing_speed_m_s(e, tuning.brake_m_s2, tuning.closing_max_m_s)
        v_des = vt - (e_vec / e) * speed if e > 1e-6 else vt.copy()
        dv = v_des - v
        s = float(np.linalg.norm(v))
        u = v / s if s > 1e-6 else np.array([1.0, 0.0, 0.0])
        along = float(dv @ u)
        perp = dv - along * u
        # the speed channel first (a turn at the full bound must not leave the speed to
        # whatever the autopilot's airspeed loop drifts to), the turn gets the rest
        a_along = float(np.clip(along / TAU_S, -min(tuning.brake_m_s2, 0.5 * a_max),
                                0.5 * a_max))
        a_perp = perp / TAU_S
        p_norm = float(np.linalg.norm(a_perp))
        if along < 0 and float(v_des @ v) < 0:  # turning back: turn at the full bound
            if p_norm < 1e-6:  # head-on: turn to the left in the horizontal plane
                perp = np.array([-u[1], u[0], 0.0])
                p_norm = 1.0
                a_perp = perp
            a_perp = a_perp / p_norm * a_max
            p_norm = a_max
        room = np.sqrt(max(a_max**2 - a_along**2, 0.0))
        if p_norm > room:
            a_perp = a_perp * (room / p_norm)
        a = a_along * u + a_perp
        a[2] = _altitude_guard(float(q[2]), float(v[2]), float(a[2]), st, dt)
        a = _limit(v, a, dt, vehicle)  # brakes harder only above the speed range
        accel[k] = a
        q = q + dt * v + 0.5 * dt * dt * a
        v = v + dt * a
    return rollout(np.asarray(q0, float), np.asarray(v0, float), accel, dt)


class RejoinGate:
    """Hysteresis between rejoining (guidance plan) and tailing (the SCA)."""

    def __init__(self, settings: PlannerSettings, tuning: RejoinTuning) -> None:
        self.settings = settings
        self.tuning = tuning
        self.active = False
        self.distance_m = float("nan")  # to the target at the last update

    def reset(self) -> None:
        self.active = False
        self.distance_m = float("nan")

    def update(self, q0: np.ndarray, v0: np.ndarray, forecast: TargetForecast) -> bool:
        st, tu = self.settings, self.tuning
        d, rel = distance_and_closing(np.asarray(q0, float), np.asarray(v0, float), forecast,
                                      st.slot_s)
        self.distance_m = d
        if not self.active and d > st.d_max_m + tu.enter_m:
            self.active = True
        elif self.active and d <= st.d_max_m + tu.exit_m and rel <= tu.exit_speed_m_s:
            self.active = False
        return self.active
