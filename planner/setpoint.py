"""What to command now, given a plan: the pure ``plan -> setpoint`` step.

Evaluates a plan exactly at any time, adds the command latency, never returns a NaN
(docs/planner.md, *Setpoints from a plan*)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planner.types import Plan


class SetpointError(ValueError):
    """A plan or time that cannot give a finite setpoint."""


@dataclass(frozen=True)
class Setpoint:
    """The reference state at ``t_s`` (position, velocity, acceleration; ENU)."""

    t_s: float
    east_m: float
    north_m: float
    up_m: float
    vel_east_m_s: float
    vel_north_m_s: float
    vel_up_m_s: float
    accel_east_m_s2: float
    accel_north_m_s2: float
    accel_up_m_s2: float
    beyond_horizon: bool = False  # True: extrapolated past the plan's end

    @property
    def position_m(self) -> np.ndarray:
        return np.array([self.east_m, self.north_m, self.up_m])

    @property
    def velocity_m_s(self) -> np.ndarray:
        return np.array([self.vel_east_m_s, self.vel_north_m_s, self.vel_up_m_s])

    @property
    def accel_m_s2(self) -> np.ndarray:
        return np.array([self.accel_east_m_s2, self.accel_north_m_s2, self.accel_up_m_s2])

    @property
    def speed_m_s(self) -> float:
        return float(np.linalg.norm(self.velocity_m_s))


def reference_at(plan: Plan, t0_s: float, slot_s: float, t_s: float) -> Setpoint:
    """The plan's state at time ``t_s`` (clamped to t0_s before its start)."""
    if not (math.isfinite(t0_s) and math.isfinite(t_s) and slot_s > 0):
        raise SetpointError(f"bad times t0_s={t0_s!r} t_s={t_s!r} slot_s={slot_s!r}")
    L = plan.horizon
    tau = max(0.0, t_s - t0_s)
    k = int(tau // slot_s)
    if k >= L:  # past the horizon: hold the final velocity, no acceleration
        p, v = plan.position_m[L], plan.velocity_m_s[L]
        dt = tau - L * slot_s
        pos, vel, acc = p + v * dt, v, np.zeros(3)
        beyond = True
    else:
        dt = tau - k * slot_s
        a = plan.accel_m_s2[k]
        p, v = plan.position_m[k], plan.velocity_m_s[k]
        pos, vel, acc = p + v * dt + 0.5 * a * dt * dt, v + a * dt, a
        beyond = False
    values = np.concatenate([pos, vel, acc])
    if not np.all(np.isfinite(values)):
        raise SetpointError("the plan holds non-finite values")
    return Setpoint(float(t_s), *(float(x) for x in values), beyond_horizon=beyond)


def setpoint_from_plan(plan: Plan, t0_s: float, slot_s: float, now_s: float,
                       latency_s: float = 0.0) -> Setpoint:
    """What to command at ``now_s``: the plan at ``now_s + latency_s``."""
    if not (math.isfinite(latency_s) and latency_s >= 0):
        raise SetpointError(f"latency_s must be finite and >= 0, got {latency_s!r}")
    return reference_at(plan, t0_s, slot_s, now_s + latency_s)
