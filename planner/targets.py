"""Target motion models (the truth a mission is scored on and the simulator flies):
linear, sinusoid, random, waypoints and the aircraft-like kinds of target_flight.py.
Pure, deterministic for a seed; headings clockwise from north (90 = east = +x).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from planner.keys import SettingsError, check_fields, key, show
from planner.target_flight import FLIGHT_KINDS, turn_radius_m

TARGET_KINDS = ("linear", "sinusoid", "random", "waypoints", "patrol", "loiter", "multirotor")
TRACK_SOURCES = ("cooperative", "remote-id")
# accuracy categories of the Remote ID Location message (ASTM F3411 / ASD-STAN EN 4709-002,
# as MAVLink's MAV_ODID_HOR_ACC, MAV_ODID_VER_ACC and MAV_ODID_SPEED_ACC enumerate them)
REMOTE_ID_HORIZONTAL_M = (1.0, 3.0, 10.0, 30.0, 92.6, 185.2, 555.6, 926.0, 1852.0)
REMOTE_ID_VERTICAL_M = (1.0, 3.0, 10.0, 25.0, 45.0, 150.0)
REMOTE_ID_SPEED_M_S = (0.3, 1.0, 3.0, 10.0)


def _one_of(allowed: tuple[float, ...]):
    def check(value: float) -> str | None:
        if value not in allowed:
            return f"must be one of {', '.join(f'{a:g}' for a in allowed)}, got {show(value)}"
        return None
    return check


def _positive_all(values: tuple[float, ...]) -> str | None:
    bad = [i for i, v in enumerate(values) if not v > 0]
    return f"[{bad[0]}] must be > 0, got {show(values[bad[0]])}" if bad else None


@dataclass(frozen=True)
class TargetSpec:
    """The ``[target]`` table: how the true target flies."""

    SECTION: ClassVar[str] = "target"
    kind: str = key("linear", "target motion: linear, sinusoid (weaving), random "
                    "(random turns), waypoints (instant corners), patrol (fixed-wing waypoint "
                    "loop, bank-limited turns), loiter (fixed-wing circle) or multirotor "
                    "(stops, turns on the spot, goes)", choices=TARGET_KINDS)
    speed_m_s: float = key(9.0, "target ground speed, m/s (patrol: at the start; "
                           "multirotor: the default speed along a leg)", ge=0)
    heading_deg: float = key(90.0, "compass heading, deg clockwise from north (90 = east "
                             "= +x); patrol and multirotor head for the first waypoint")
    altitude_m: float = key(100.0, "target altitude H, m")
    start_x_m: float = key(0.0, "target start east, m")
    start_y_m: float = key(0.0, "target start north, m")
    amplitude_m: float = key(10.0, "sinusoid: lateral amplitude, m")
    period_s: float = key(10.0, "sinusoid: period of the lateral oscillation, s",
                          allowed_doc="> 0 (sinusoid)")
    turn_rate_sigma_deg_s: float = key(8.0, "random: stationary std of the turn rate, deg/s")
    turn_rate_tau_s: float = key(3.0, "random: correlation time of the turn rate, s")
    max_turn_rate_deg_s: float = key(20.0, "random: hard bound on the turn rate, deg/s")
    waypoints: tuple[tuple[float, ...], ...] = key(
        factory=tuple, doc="waypoints / patrol / multirotor: the points flown to in turn, m "
        "(z_m: the altitude reached on the leg to the point)",
        allowed_doc="[x_m, y_m] or [x_m, y_m, z_m] points, at least one (two for a looped "
        "patrol)")
    loop: bool = key(False, "waypoints / patrol / multirotor: start over after the last one "
                     "(a patrol that does not loop flies on straight)")
    pause_s: float = key(0.0, "waypoints / multirotor: hover this long at each waypoint "
                         "(stop and go), s", ge=0)
    seed: int = key(0, "random: seed of the turn-rate process")
    leg_speeds_m_s: tuple[float, ...] = key(
        factory=tuple, doc="patrol / multirotor: speed on the leg to each waypoint, m/s "
        "(empty: speed_m_s on every leg)", check=_positive_all,
        allowed_doc="empty, or one number > 0 per waypoint")
    bank_max_deg: float = key(30.0, "patrol / loiter: bank limit of the coordinated turns, "
                              "deg; turn radius v^2 / (g tan(bank))", gt=0, le=75)
    accel_max_m_s2: float = key(1.0, "patrol / multirotor: largest acceleration along the "
                                "path (patrol: also vertically), m/s^2", gt=0, le=20)
    climb_rate_max_m_s: float = key(2.0, "patrol / multirotor: largest climb or descent "
                                    "rate, m/s", gt=0)
    yaw_rate_deg_s: float = key(45.0, "multirotor: yaw rate of the turn on the spot at a "
                                "waypoint, deg/s (the hover lasts pause_s plus the turn)",
                                gt=0)
    loiter_center_x_m: float = key(0.0, "loiter: circle centre east, m")
    loiter_center_y_m: float = key(100.0, "loiter: circle centre north, m")
    loiter_radius_m: float = key(60.0, "loiter: circle radius, m, at least the turn radius "
                                 "at speed_m_s and bank_max_deg", gt=0)
    loiter_direction: str = key("clockwise", "loiter: direction seen from above",
                                choices=("clockwise", "counter-clockwise"))
    track_source: str = key("cooperative", "simulator: how the target reports itself: "
                            "cooperative (10 Hz link) or remote-id (1 Hz broadcast with the "
                            "accuracies below; docs/simulator.md)", choices=TRACK_SOURCES)
    cooperative_sigma_m: float = key(0.0, "simulator, cooperative: 1-sigma noise of each "
                                     "horizontal position axis, m (0 = exact)", ge=0, le=100)
    remote_id_horizontal_accuracy_m: float = key(
        3.0, "simulator, remote-id: horizontal accuracy category, m (95 % bound)",
        check=_one_of(REMOTE_ID_HORIZONTAL_M),
        allowed_doc=" | ".join(f"{a:g}" for a in REMOTE_ID_HORIZONTAL_M))
    remote_id_vertical_accuracy_m: float = key(
        3.0, "simulator, remote-id: vertical accuracy category, m (95 % bound)",
        check=_one_of(REMOTE_ID_VERTICAL_M),
        allowed_doc=" | ".join(f"{a:g}" for a in REMOTE_ID_VERTICAL_M))
    remote_id_speed_accuracy_m_s: float = key(
        1.0, "simulator, remote-id: speed accuracy category, m/s (95 % bound)",
        check=_one_of(REMOTE_ID_SPEED_M_S),
        allowed_doc=" | ".join(f"{a:g}" for a in REMOTE_ID_SPEED_M_S))

    def __post_init__(self) -> None:
        check_fields(self)
        if self.kind == "sinusoid" and not self.period_s > 0:
            raise SettingsError("target.period_s", f"must be > 0 for a sinusoid, "
                                f"got {show(self.period_s)}")
        if self.kind in ("waypoints", "patrol", "multirotor"):
            least = 2 if self.kind == "patrol" and self.loop else 1
            if len(self.waypoints) < least:
                raise SettingsError("target.waypoints", f"needs at least {least} [x_m, y_m] "
                                    f"point{'s' if least > 1 else ''} for a "
                                    f"{'looped ' if least > 1 else ''}{self.kind}")
            for i, wp in enumerate(self.waypoints):
                if len(wp) not in (2, 3):
                    raise SettingsError("target.waypoints", f"[{i}] must be [x_m, y_m] or "
                                        f"[x_m, y_m, z_m] of finite numbers")
        if self.leg_speeds_m_s and self.kind in ("patrol", "multirotor") \
                and len(self.leg_speeds_m_s) != len(self.waypoints):
            raise SettingsError("target.leg_speeds_m_s", f"needs one speed per waypoint "
                                f"({len(self.waypoints)}), got {len(self.leg_speeds_m_s)}")
        if self.kind in ("patrol", "loiter", "multirotor") and not self.speed_m_s > 0:
            raise SettingsError("target.speed_m_s", f"must be > 0 for a {self.kind}, got "
                                f"{show(self.speed_m_s)}")
        if self.kind == "loiter":
            tightest = turn_radius_m(self.speed_m_s, self.bank_max_deg)
            if self.loiter_radius_m < tightest:
                raise SettingsError("target.loiter_radius_m", f"{self.loiter_radius_m:g} m is "
                                    f"tighter than a {self.bank_max_deg:g} deg bank allows at "
                                    f"{self.speed_m_s:g} m/s (at least {tightest:.1f} m)")
        if self.kind in FLIGHT_KINDS:
            FLIGHT_KINDS[self.kind](self, 1.0)  # a leg too short for its turns fails here


def _unit(heading_deg: float) -> np.ndarray:
    h = math.radians(heading_deg)
    return np.array([math.sin(h), math.cos(h)])


class TargetTrajectory:
    """Position and velocity of the true target at any time t >= 0."""

    SAMPLE_S = 0.05

    def __init__(self, spec: TargetSpec, duration_s: float) -> None:
        self.spec = spec
        self.duration_s = float(duration_s)
        self._grid_t: np.ndarray | None = None
        self._grid_p: np.ndarray | None = None
        self._flight = None  # the motion of an aircraft-like kind (planner/target_flight.py)
        if spec.kind in ("random", "waypoints"):
            self._build_grid()
        elif spec.kind in FLIGHT_KINDS:
            self._flight = FLIGHT_KINDS[spec.kind](spec, self.duration_s)

    # -- sampled kinds ---------------------------------------------------------------
    def _build_grid(self) -> None:
        s = self.spec
        n = int(math.ceil(self.duration_s / self.SAMPLE_S)) + 2
        t = np.arange(n) * self.SAMPLE_S
        pos = np.zeros((n, 3))
        pos[0] = (s.start_x_m, s.start_y_m, s.altitude_m)
        if s.kind == "random":
            rng = np.random.default_rng(s.seed)
            heading = math.radians(s.heading_deg)
            rate = 0.0
            decay = math.exp(-self.SAMPLE_S / s.turn_rate_tau_s)
            kick = math.radians(s.turn_rate_sigma_deg_s) * math.sqrt(1 - decay**2)
            bound = math.radians(s.max_turn_rate_deg_s)
            for k in range(1, n):
                rate = float(np.clip(decay * rate + kick * rng.standard_normal(), -bound, bound))
                heading += rate * self.SAMPLE_S
                step = s.speed_m_s * self.SAMPLE_S
                pos[k] = pos[k - 1] + (step * math.sin(heading), step * math.cos(heading), 0.0)
        else:
            points = [np.array([*wp[:2], wp[2] if len(wp) == 3 else s.altitude_m], dtype=float)
                      for wp in s.waypoints]
            index, here = 0, pos[0].copy()
            hold = 0.0  # hover time left at the waypoint just reached (pause_s)
            for k in range(1, n):
                budget = s.speed_m_s * self.SAMPLE_S
                if hold > 0:  # hovering: the slot's time goes to the pause first
                    used = min(hold, self.SAMPLE_S)
                    hold -= used
                    budget *= (self.SAMPLE_S - used) / self.SAMPLE_S
                while budget > 0 and index < len(points):
                    gap = points[index] - here
                    dist = float(np.linalg.norm(gap))
                    if dist <= budget:
                        here, budget = points[index].copy(), budget - dist
                        index += 1
                        if index == len(points) and s.loop:
                            index = 0
                        if s.pause_s > 0:
                            hold, budget = s.pause_s, 0.0
                    else:
                        here, budget = here + gap * (budget / dist), 0.0
                pos[k] = here
        self._grid_t, self._grid_p = t, pos

    def _extend(self, t_max: float) -> None:
        if self._grid_t is not None and t_max > self._grid_t[-1]:
            self.duration_s = max(t_max, 2 * self.duration_s)
            self._build_grid()
        if self._flight is not None and t_max > self._flight.end_s:
            self.duration_s = max(t_max, 2 * self.duration_s)
            self._flight = FLIGHT_KINDS[self.spec.kind](self.spec, self.duration_s)

    def position_m(self, t_s: np.ndarray | float) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        s = self.spec
        if s.kind in ("linear", "sinusoid"):
            along = _unit(s.heading_deg)
            across = np.array([along[1], -along[0]])  # to the right of the heading
            xy = (np.array([s.start_x_m, s.start_y_m])[None, :]
                  + (s.speed_m_s * t)[:, None] * along[None, :])
            if s.kind == "sinusoid":
                xy = xy + (s.amplitude_m * np.sin(2 * math.pi * t / s.period_s))[:, None] \
                    * across[None, :]
            out = np.column_stack([xy, np.full(t.shape, s.altitude_m)])
        elif self._flight is not None:
            self._extend(float(t.max()) + 1.0)
            out = self._flight.position_m(t)
        else:
            self._extend(float(t.max()) + 1.0)
            assert self._grid_t is not None and self._grid_p is not None
            out = np.column_stack([np.interp(t, self._grid_t, self._grid_p[:, i])
                                   for i in range(3)])
        return out if np.ndim(t_s) else out[0]

    def velocity_m_s(self, t_s: np.ndarray | float, dt: float = 1e-3) -> np.ndarray:
        t = np.asarray(t_s, dtype=float)
        if self._flight is not None:  # exact, continuous
            tt = np.atleast_1d(t)
            self._extend(float(tt.max()) + 1.0)
            out = self._flight.velocity_m_s(tt)
            return out if np.ndim(t) else out[0]
        lo, hi = np.maximum(t - dt, 0.0), t + dt
        dp = self.position_m(hi) - self.position_m(lo)
        return dp / (hi - lo)[..., None] if np.ndim(t) else dp / (hi - lo)
