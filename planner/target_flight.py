"""Target kinds that fly like aircraft: a fixed-wing patrol and loiter, a multirotor;
positions and velocities exact and continuous, the fixed wing's lateral acceleration
within g tan(bank_max) (docs/simulator.md, *Kinds that fly like aircraft*). Pure.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from planner.keys import SettingsError

G_M_S2 = 9.80665
STEP_S = 0.02  # integration step; positions within a step are exact, not interpolated


def turn_radius_m(speed_m_s: float, bank_deg: float) -> float:
    """Radius of a coordinated level turn at ``bank_deg``: v^2 / (g tan(bank))."""
    return speed_m_s ** 2 / (G_M_S2 * math.tan(math.radians(bank_deg)))


def _points(spec: Any) -> list[np.ndarray]:
    return [np.array([wp[0], wp[1], wp[2] if len(wp) == 3 else spec.altitude_m], dtype=float)
            for wp in spec.waypoints]


def _speeds(spec: Any) -> list[float]:
    return list(spec.leg_speeds_m_s) or [spec.speed_m_s] * len(spec.waypoints)


def _legs(spec: Any, length_m: float) -> list[tuple[np.ndarray, np.ndarray, float, int]]:
    """(from, to, speed, waypoint index) legs from the start through the waypoints,
    repeated (loop) until they cover ``length_m``; with loop = false they end."""
    pts, speeds = _points(spec), _speeds(spec)
    here = np.array([spec.start_x_m, spec.start_y_m, spec.altitude_m])
    legs, total, i = [], 0.0, 0
    while True:
        to = pts[i]
        size = float(np.linalg.norm((to - here)[:2]))
        if size < 1e-6 and spec.kind == "patrol":
            raise SettingsError("target.waypoints", f"[{i}] is where the target already is "
                                f"(a leg of zero length)")
        legs.append((here, to, speeds[i], i))
        total += max(size, abs(to[2] - here[2]))
        here, i = to, i + 1
        if i == len(pts):
            if not spec.loop:
                return legs
            i = 0
        if total > length_m and len(legs) > len(pts) + 1:
            return legs


class _Vertical:
    """Altitude toward a target at the climb-rate and vertical-acceleration limits,
    braking early enough not to overshoot, then settling smoothly (no chatter)."""

    GAIN_1_S = 0.8

    def __init__(self, z_m: float, climb_m_s: float, accel_m_s2: float) -> None:
        self.z, self.vz = z_m, 0.0
        self.climb, self.accel = climb_m_s, accel_m_s2

    def step(self, target_m: float, dt: float) -> tuple[float, float, float]:
        """Advance one step; returns (z, vz, az) at the step's start."""
        err = target_m - self.z
        want = math.copysign(min(self.climb, math.sqrt(self.accel * abs(err)),
                                 self.GAIN_1_S * abs(err)), err)
        az = max(-self.accel, min(self.accel, (want - self.vz) / dt))
        start = (self.z, self.vz, az)
        self.z += self.vz * dt + 0.5 * az * dt * dt
        self.vz += az * dt
        return start


# ---------------------------------------------------------------------------------------
# fixed-wing patrol: lines and bank-limited arcs, speed and altitude schedules
# ---------------------------------------------------------------------------------------

class PatrolMotion:
    """A waypoint loop flown with coordinated turns: each corner is an arc of radius
    v^2/(g tan(bank)) at the incoming leg's speed; speed changes are made on the
    straight after the corner at accel_max_m_s2, altitude changes at the climb limits."""

    def __init__(self, spec: Any, duration_s: float) -> None:
        self.spec = spec
        top = max(_speeds(spec) + [spec.speed_m_s])
        legs = _legs(spec, top * (duration_s + 10.0) + 1000.0)
        self._build_path(legs)
        self._integrate(duration_s)

    # path: segment arrays (kind 0 = line, 1 = arc), arc-length parametrised
    def _build_path(self, legs: list) -> None:
        s, tan_bank = self.spec, math.tan(math.radians(self.spec.bank_max_deg))
        segs: list[tuple] = []
        entry_cut = 0.0  # tangent length the previous corner took from this leg's start
        v_prev = s.speed_m_s
        for n, (a, b, v, i) in enumerate(legs):
            d = (b - a)[:2]
            length = float(np.linalg.norm(d))
            u = d / length
            cut, arc = 0.0, None
            if n + 1 < len(legs):
                d2 = (legs[n + 1][1] - legs[n + 1][0])[:2]
                u2 = d2 / np.linalg.norm(d2)
                theta = math.atan2(u[0] * u2[1] - u[1] * u2[0], float(u @ u2))  # ccw +
                if abs(theta) > math.radians(170):
                    raise SettingsError("target.waypoints", f"[{i}]: a turn of "
                                        f"{math.degrees(abs(theta)):.0f} deg is too sharp "
                                        f"for a patrol (at most 170)")
                if abs(theta) > 1e-9:
                    radius = v * v / (G_M_S2 * tan_bank)
                    cut = radius * math.tan(abs(theta) / 2)
                    arc = (radius, theta, u)
            # the speed change happens on this straight, before the corner's arc
            need = abs(v * v - v_prev * v_prev) / (2 * s.accel_max_m_s2) + 2 * v * STEP_S
            if entry_cut + cut + need > length + 1e-9:
                raise SettingsError("target.waypoints", f"[{i}]: the leg is {length:.0f} m, "
                                    f"too short for its turns (radius "
                                    f"{turn_radius_m(v, s.bank_max_deg):.0f} m at bank_max_deg "
                                    f"{s.bank_max_deg:g}) and its speed change "
                                    f"({entry_cut + cut + need:.0f} m needed)")
            p0 = a[:2] + u * entry_cut
            segs.append((0, p0, u, length - entry_cut - cut, v, b[2]))
            if arc is not None:
                radius, theta, u_in = arc
                sign = 1.0 if theta > 0 else -1.0
                start = b[:2] - u_in * cut
                centre = start + sign * radius * np.array([-u_in[1], u_in[0]])
                phi0 = math.atan2(*(start - centre)[::-1])
                segs.append((1, centre, np.array([phi0, sign]), radius * abs(theta), v, b[2],
                             radius))
            entry_cut, v_prev = cut, v
        self._kind = np.array([g[0] for g in segs])
        self._p = np.array([g[1] for g in segs])
        self._aux = np.array([g[2] for g in segs])
        self._len = np.array([g[3] for g in segs])
        self._s0 = np.concatenate([[0.0], np.cumsum(self._len)[:-1]])
        self._v = np.array([g[4] for g in segs])
        self._z = np.array([g[5] for g in segs])
        self._r = np.array([g[6] if g[0] == 1 else 0.0 for g in segs])
        if not s.loop:  # after the last waypoint: straight on, for as long as asked
            self._len[-1] = 1e9

    def _on_path(self, along_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Horizontal position and unit tangent at arc lengths ``along_m``."""
        k = np.clip(np.searchsorted(self._s0, along_m, side="right") - 1, 0, len(self._s0) - 1)
        sigma = along_m - self._s0[k]
        arc = self._kind[k] == 1
        pos = self._p[k] + self._aux[k] * sigma[:, None]
        tan = self._aux[k].copy()
        if arc.any():
            r, phi0, sign = self._r[k][arc], self._aux[k][arc, 0], self._aux[k][arc, 1]
            phi = phi0 + sign * sigma[arc] / r
            pos[arc] = self._p[k][arc] + r[:, None] * np.column_stack([np.cos(phi), np.sin(phi)])
            tan[arc] = sign[:, None] * np.column_stack([-np.sin(phi), np.cos(phi)])
        return pos, tan

    def _integrate(self, duration_s: float) -> None:
        s = self.spec
        n = int(math.ceil(duration_s / STEP_S)) + 2
        along = np.zeros(n)
        speed = np.zeros(n)
        acc = np.zeros(n)
        vert = np.zeros((n, 3))
        climb = _Vertical(s.altitude_m, s.climb_rate_max_m_s, s.accel_max_m_s2)
        a_max = s.accel_max_m_s2
        v, x = s.speed_m_s, 0.0
        for k in range(n):
            seg = min(int(np.searchsorted(self._s0, x, side="right")) - 1, len(self._s0) - 1)
            a = max(-a_max, min(a_max, (self._v[seg] - v) / STEP_S))
            along[k], speed[k], acc[k] = x, v, a
            vert[k] = climb.step(float(self._z[seg]), STEP_S)
            x += v * STEP_S + 0.5 * a * STEP_S * STEP_S
            v += a * STEP_S
        self._t_end = (n - 1) * STEP_S
        self._along, self._speed, self._acc, self._vert = along, speed, acc, vert

    def _state(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        t = np.clip(t, 0.0, self._t_end)
        k = np.minimum((t / STEP_S).astype(int), len(self._along) - 1)
        tau = t - k * STEP_S
        along = self._along[k] + self._speed[k] * tau + 0.5 * self._acc[k] * tau ** 2
        speed = self._speed[k] + self._acc[k] * tau
        z0, vz0, az = self._vert[k].T
        return along, speed, z0 + vz0 * tau + 0.5 * az * tau ** 2, vz0 + az * tau

    @property
    def end_s(self) -> float:
        return self._t_end

    def position_m(self, t: np.ndarray) -> np.ndarray:
        along, _, z, _ = self._state(t)
        xy, _ = self._on_path(along)
        return np.column_stack([xy, z])

    def velocity_m_s(self, t: np.ndarray) -> np.ndarray:
        along, speed, _, vz = self._state(t)
        _, tan = self._on_path(along)
        return np.column_stack([tan * speed[:, None], vz])


# ---------------------------------------------------------------------------------------
# fixed-wing loiter: a circle entered along a vector field, turn rate at the bank limit
# ---------------------------------------------------------------------------------------

class LoiterMotion:
    """A circle about (loiter_center_x_m, loiter_center_y_m) at speed_m_s, joined from
    the start along a guidance vector field; each step turns at a constant rate of at
    most g tan(bank)/v, so positions are exact arcs and the heading is continuous."""

    FIELD_GAIN = 2.0  # how steeply the field points at the circle from off it
    HEADING_GAIN_1_S = 1.0

    def __init__(self, spec: Any, duration_s: float) -> None:
        s = self.spec = spec
        n = int(math.ceil(duration_s / STEP_S)) + 2
        v, r = s.speed_m_s, s.loiter_radius_m
        rate_max = G_M_S2 * math.tan(math.radians(s.bank_max_deg)) / v
        lam = 1.0 if s.loiter_direction == "clockwise" else -1.0
        centre = np.array([s.loiter_center_x_m, s.loiter_center_y_m])
        p = np.array([s.start_x_m, s.start_y_m], dtype=float)
        psi = math.radians(s.heading_deg)
        self._p, self._psi, self._w = np.zeros((n, 2)), np.zeros(n), np.zeros(n)
        for k in range(n):
            rel = p - centre
            d = float(np.hypot(*rel))
            bearing = math.atan2(rel[0], rel[1])  # compass bearing from the centre
            want = bearing + lam * (math.pi / 2 + math.atan(self.FIELD_GAIN * (d - r) / r))
            err = (want - psi + math.pi) % (2 * math.pi) - math.pi
            feed = lam * v / r * min(1.0, r / max(d, 1e-9))
            w = max(-rate_max, min(rate_max, feed + self.HEADING_GAIN_1_S * err))
            self._p[k], self._psi[k], self._w[k] = p, psi, w
            p = p + self._chord(v, psi, w, STEP_S)
            psi += w * STEP_S
        self._v, self._t_end, self._z = v, (n - 1) * STEP_S, s.altitude_m

    @staticmethod
    def _chord(v: Any, psi: Any, w: Any, tau: Any) -> np.ndarray:
        """Displacement after ``tau`` at speed v, heading psi, constant turn rate w."""
        psi, w, tau = np.asarray(psi), np.asarray(w), np.asarray(tau)
        small = np.abs(w * tau) < 1e-9
        safe_w = np.where(small, 1.0, w)
        dx = np.where(small, v * tau * np.sin(psi),
                      v * (np.cos(psi) - np.cos(psi + w * tau)) / safe_w)
        dy = np.where(small, v * tau * np.cos(psi),
                      v * (np.sin(psi + w * tau) - np.sin(psi)) / safe_w)
        return np.stack([dx, dy], axis=-1)

    @property
    def end_s(self) -> float:
        return self._t_end

    def _k(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = np.clip(t, 0.0, self._t_end)
        k = np.minimum((t / STEP_S).astype(int), len(self._psi) - 1)
        return k, t - k * STEP_S

    def position_m(self, t: np.ndarray) -> np.ndarray:
        k, tau = self._k(t)
        xy = self._p[k] + self._chord(self._v, self._psi[k], self._w[k], tau)
        return np.column_stack([xy, np.full(len(k), self._z)])

    def velocity_m_s(self, t: np.ndarray) -> np.ndarray:
        k, tau = self._k(t)
        psi = self._psi[k] + self._w[k] * tau
        return np.column_stack([self._v * np.sin(psi), self._v * np.cos(psi),
                                np.zeros(len(k))])


# ---------------------------------------------------------------------------------------
# multirotor: straight legs, stop at the limit, hover, turn on the spot, go again
# ---------------------------------------------------------------------------------------

class MultirotorMotion:
    """Straight 3-D legs from rest to rest: accelerate at accel_max_m_s2 to the leg's
    speed (capped so the climb rate stays within climb_rate_max_m_s), decelerate at
    the limit to a stop at the waypoint, hover pause_s plus the time to yaw to the
    next leg at yaw_rate_deg_s, go again. Phases of constant acceleration, exact."""

    def __init__(self, spec: Any, duration_s: float) -> None:
        s = self.spec = spec
        legs = _legs(spec, float("inf")) if not spec.loop else None
        if legs is None:  # loop: enough legs for the duration (each lasts >= its pause)
            legs = self._loop_legs(duration_s)
        a = s.accel_max_m_s2
        phases: list[tuple[float, float, np.ndarray, np.ndarray, float, float]] = []
        t = 0.0
        for n, (p, q, v_leg, i) in enumerate(legs):
            d = q - p
            length = float(np.linalg.norm(d))
            if length < 1e-6:
                raise SettingsError("target.waypoints", f"[{i}] is where the target already "
                                    f"is (a leg of zero length)")
            u = d / length
            v = min(v_leg, s.climb_rate_max_m_s / abs(u[2])) if abs(u[2]) > 1e-9 else v_leg
            v = min(v, math.sqrt(a * length))  # a short leg: accelerate, then brake
            t_acc = v / a
            cruise = length - v * t_acc
            for dur, v0, acc, s0 in ((t_acc, 0.0, a, 0.0), (cruise / v, v, 0.0, v * t_acc / 2),
                                     (t_acc, v, -a, length - v * t_acc / 2)):
                if dur > 1e-12:
                    phases.append((t, dur, p + u * s0, u, v0, acc))
                    t += dur
            hover = s.pause_s
            if n + 1 < len(legs):
                nxt = (legs[n + 1][1] - legs[n + 1][0])[:2]
                if np.linalg.norm(nxt) > 1e-6 and np.linalg.norm(d[:2]) > 1e-6:
                    h0, h1 = math.atan2(d[0], d[1]), math.atan2(nxt[0], nxt[1])
                    turn = abs((h1 - h0 + math.pi) % (2 * math.pi) - math.pi)
                    hover += math.degrees(turn) / s.yaw_rate_deg_s
            else:
                hover = float("inf")
            phases.append((t, hover, q, np.zeros(3), 0.0, 0.0))
            t += hover
        self._t0 = np.array([ph[0] for ph in phases])
        self._p0 = np.array([ph[2] for ph in phases])
        self._u = np.array([ph[3] for ph in phases])
        self._v0 = np.array([ph[4] for ph in phases])
        self._a = np.array([ph[5] for ph in phases])
        self._t_end = t

    def _loop_legs(self, duration_s: float) -> list:
        s = self.spec
        legs, span = [], 0.0
        here = np.array([s.start_x_m, s.start_y_m, s.altitude_m])
        pts, speeds = _points(s), _speeds(s)
        i = 0
        while span <= duration_s + 10.0 or len(legs) <= len(pts):
            legs.append((here, pts[i], speeds[i], i))
            # a lower bound of the leg's time from rest to rest: the phases last longer
            length = float(np.linalg.norm(pts[i] - here))
            span += max(length / speeds[i], 2.0 * math.sqrt(length / s.accel_max_m_s2)) \
                + s.pause_s + 1e-3
            here, i = pts[i], (i + 1) % len(pts)
        return legs

    @property
    def end_s(self) -> float:
        return self._t_end

    def _k(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = np.maximum(t, 0.0)
        k = np.clip(np.searchsorted(self._t0, t, side="right") - 1, 0, len(self._t0) - 1)
        return k, t - self._t0[k]

    def position_m(self, t: np.ndarray) -> np.ndarray:
        k, tau = self._k(t)
        along = self._v0[k] * tau + 0.5 * self._a[k] * tau ** 2
        return self._p0[k] + self._u[k] * along[:, None]

    def velocity_m_s(self, t: np.ndarray) -> np.ndarray:
        k, tau = self._k(t)
        return self._u[k] * (self._v0[k] + self._a[k] * tau)[:, None]


FLIGHT_KINDS = {"patrol": PatrolMotion, "loiter": LoiterMotion,
                "multirotor": MultirotorMotion}
