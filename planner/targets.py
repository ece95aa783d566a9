"""Target motion models: linear (Section V), sinusoidal and random (Figs. 20-21), and
scripted waypoints. Pure computation, deterministic for a seed.

Headings are compass headings: degrees clockwise from north, so 90 = east (+x).
The paper's b_x = 9 t, b_y = 0 is ``linear`` with speed 9 m/s, heading 90.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from planner.keys import SettingsError, check_fields, key, show

TARGET_KINDS = ("linear", "sinusoid", "random", "waypoints")


@dataclass(frozen=True)
class TargetSpec:
    """The ``[target]`` table: how the true target flies."""

    SECTION: ClassVar[str] = "target"
    kind: str = key("linear", "target motion: linear, sinusoid (weaving), random "
                    "(random turns) or waypoints", choices=TARGET_KINDS)
    speed_m_s: float = key(9.0, "target ground speed, m/s", ge=0)
    heading_deg: float = key(90.0, "compass heading, deg clockwise from north (90 = east "
                             "= +x)")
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
        factory=tuple, doc="waypoints: the points flown to in turn, m",
        allowed_doc="[x_m, y_m] or [x_m, y_m, z_m] points, at least one (waypoints)")
    loop: bool = key(False, "waypoints: start over after the last one")
    pause_s: float = key(0.0, "waypoints: hover this long at each waypoint (stop and go), s",
                         ge=0)
    seed: int = key(0, "random: seed of the turn-rate process")

    def __post_init__(self) -> None:
        check_fields(self)
        if self.kind == "sinusoid" and not self.period_s > 0:
            raise SettingsError("target.period_s", f"must be > 0 for a sinusoid, "
                                f"got {show(self.period_s)}")
        if self.kind == "waypoints":
            if len(self.waypoints) < 1:
                raise SettingsError("target.waypoints", "needs at least one [x_m, y_m] point")
            for i, wp in enumerate(self.waypoints):
                if len(wp) not in (2, 3):
                    raise SettingsError("target.waypoints", f"[{i}] must be [x_m, y_m] or "
                                        f"[x_m, y_m, z_m] of finite numbers")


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
        if spec.kind in ("random", "waypoints"):
            self._build_grid()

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
        else:
            self._extend(float(t.max()) + 1.0)
            assert self._grid_t is not None and self._grid_p is not None
            out = np.column_stack([np.interp(t, self._grid_t, self._grid_p[:, i])
                                   for i in range(3)])
        return out if np.ndim(t_s) else out[0]

    def velocity_m_s(self, t_s: np.ndarray | float, dt: float = 1e-3) -> np.ndarray:
        t = np.asarray(t_s, dtype=float)
        lo, hi = np.maximum(t - dt, 0.0), t + dt
        dp = self.position_m(hi) - self.position_m(lo)
        return dp / (hi - lo)[..., None] if np.ndim(t) else dp / (hi - lo)
