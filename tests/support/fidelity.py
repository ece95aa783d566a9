"""The in-process fidelity rig: synthetic targets and the band check, shared by the
in-process and the over-the-wire fidelity tests."""

from __future__ import annotations

import math
from dataclasses import dataclass

ALT_M = 100.0


SETTLE_S = 30.0


# -- the target --------------------------------------------------------------------
@dataclass
class Target:
    """Synthetic target: north at ``speed``, straight or weaving +-30 deg every 20 s."""

    speed_m_s: float
    weave: bool
    east_m: float = 0.0
    north_m: float = 0.0
    t_s: float = 0.0

    def heading(self, t_s: float) -> float:
        if not self.weave:
            return 0.0
        return math.radians(30.0) * math.sin(2 * math.pi * t_s / 20.0)

    def turn_rate(self, t_s: float) -> float:
        if not self.weave:
            return 0.0
        return math.radians(30.0) * 2 * math.pi / 20.0 * math.cos(2 * math.pi * t_s / 20.0)

    def velocity(self) -> tuple[float, float]:
        h = self.heading(self.t_s)
        return self.speed_m_s * math.sin(h), self.speed_m_s * math.cos(h)

    def advance(self, dt: float) -> None:
        h = self.heading(self.t_s + 0.5 * dt)  # midpoint rule
        self.east_m += dt * self.speed_m_s * math.sin(h)
        self.north_m += dt * self.speed_m_s * math.cos(h)
        self.t_s += dt


def within(sim: float, real: float) -> bool:
    return abs(sim - real) <= max(0.3 * abs(real), 3.0)
