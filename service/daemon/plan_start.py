"""Where a slot's plan starts: the previous plan's state, channel by channel, where the
aircraft is close to it, else the measured state. Pure."""

from __future__ import annotations

import math

import numpy as np

from planner.setpoint import Setpoint

# the label the flight record carries, by (horizontal from plan, vertical from plan)
START_LABELS = {(True, True): "plan", (True, False): "measured-vertical",
                (False, True): "measured-horizontal", (False, False): "measured"}


def start_from_plan(prev: Setpoint, pos: np.ndarray, vel: np.ndarray, *,
                    horizontal_m: float, horizontal_m_s: float, vertical_m: float,
                    vertical_m_s: float) -> tuple[np.ndarray, np.ndarray, str]:
    """(position, velocity, label) of the slot's start. Each channel comes from the plan
    ``prev`` while the measured ``pos`` / ``vel`` are within its tolerances: the plan
    stays self-consistent and the adapter's feedback removes the tracking error. The
    channels are judged apart because TECS swings the vertical speed by metres per
    second whenever the speed demand changes (docs/daemon.md)."""
    if prev.beyond_horizon:
        return pos, vel, "measured"
    dp, dv = prev.position_m - pos, prev.velocity_m_s - vel
    horizontal = (math.hypot(dp[0], dp[1]) <= horizontal_m
                  and math.hypot(dv[0], dv[1]) <= horizontal_m_s)
    vertical = abs(dp[2]) <= vertical_m and abs(dv[2]) <= vertical_m_s
    pos, vel = np.array(pos, dtype=float), np.array(vel, dtype=float)
    if horizontal:
        pos[:2], vel[:2] = prev.position_m[:2], prev.velocity_m_s[:2]
    if vertical:
        pos[2], vel[2] = prev.position_m[2], prev.velocity_m_s[2]
    return pos, vel, START_LABELS[(horizontal, vertical)]
