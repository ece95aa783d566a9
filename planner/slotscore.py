"""One slot's plan scored exactly: the objective of (19) and the hard constraints of (12)
with the exact power and harvest, the common yardstick of every planner (docs/model.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.envelope import envelope_excess
from planner.power import count_power, solar_power_w, thrust_power_w
from planner.reachable import reach_margin_m
from planner.settings import PlannerSettings, VehicleModel
from planner.types import MonitorState, Plan, TargetForecast


@dataclass(frozen=True)
class SlotScore:
    objective_j: float  # energy - delta sum f + penalties - terminal credit
    energy_j: float  # delta sum max(0, F V) (by power_mode)
    disguise_m2: float  # sum f_k
    slack_dist_m: float  # sum of the distance-band slack
    slack_energy_j: float  # reserve slack
    violation: float  # worst violation of a hard bound (m/s, m/s^2, m, sine): 0 = feasible
    slack_dist_max_m: float = 0.0  # the largest per-slot distance-band slack
    # accel_model fixed-wing: the worst excess over the exact envelope on any slot, m/s^2
    # (the executed slot 0's enters ``violation``; see score_plan)
    envelope_excess_m_s2: float = 0.0

    def feasible(self, tol: float = 1e-6) -> bool:
        return self.violation <= tol


def band_margin_m(settings: PlannerSettings, forecast: TargetForecast) -> np.ndarray:
    """The band tightening of the program (problem.py): margin_sigmas sigma, capped at
    margin_max_m, or the target's reachable-set radius near the horizon's start when
    that is larger (``robust_band = "reach"``, planner/reachable.py)."""
    margin = np.minimum(settings.margin_sigmas * np.asarray(forecast.sigma_m, float),
                        settings.margin_max_m)
    margin = np.maximum(margin, reach_margin_m(settings, forecast))
    return np.minimum(margin, 0.45 * (settings.d_max_m - settings.d_min_m))


def score_plan(plan: Plan, state: MonitorState, forecast: TargetForecast,
               settings: PlannerSettings, vehicle: VehicleModel,
               mu: tuple[float, float] | None = None) -> SlotScore:
    """Exact objective and worst hard-constraint violation of ``plan`` on the slot's
    problem (fixed-wing). The plan must start at the state (its row 0)."""
    st, af = settings, vehicle.airframe
    dt = st.slot_s
    mu1, mu2 = mu if mu is not None else (st.mu_horizontal, st.mu_vertical)
    q, v, a = plan.position_m, plan.velocity_m_s, plan.accel_m_s2
    b = np.asarray(forecast.position_m, float)
    power = count_power(thrust_power_w(v[:-1], a, af), st.power_mode)
    energy = float(dt * np.sum(power))
    f = mu1 * np.sum((q[1:, :2] - b[:, :2]) ** 2, axis=1) + mu2 * np.diff(q[:, 2]) ** 2
    disguise = float(np.sum(f))
    margin = band_margin_m(st, forecast)
    dist = np.linalg.norm(q[1:] - b, axis=1)
    slack_d = np.maximum.reduce([np.zeros_like(dist), dist - (st.d_max_m - margin),
                                 (st.d_min_m + margin) - dist])
    harvest = solar_power_w(q[:-1, 2], vehicle.solar, vehicle.home_alt_m)
    above = state.battery_j - vehicle.battery.reserve_j - np.cumsum(dt * (power - harvest))
    slack_e = float(max(0.0, -np.min(above)))
    objective = (energy - dt * disguise + st.slack_penalty_dist_per_m * float(np.sum(slack_d))
                 + st.slack_penalty_energy_per_j * slack_e)
    if st.terminal_kinetic_credit:
        objective -= 0.5 * af.mass_kg * float(v[-1] @ v[-1])
    speed = np.linalg.norm(v[1:], axis=1)
    viol = [np.linalg.norm(a, axis=1) - af.a_max_m_s2, speed - af.v_max_m_s,
            af.v_min_m_s - speed, v[1:, 2] - af.sin_climb_max * speed,
            -v[1:, 2] - af.sin_dive_max * speed, st.z_min_m - q[1:, 2], q[1:, 2] - st.z_max_m]
    env_excess = 0.0
    if af.accel_model == "fixed-wing":
        # the exact envelope in each slot's own path frame; a hard bound on the slot
        # flown now, scored on the rest (the program holds it about the reference's frame)
        excess = envelope_excess(v[:-1], a, af)
        env_excess = float(np.max(excess))
        viol.append(excess[:1])
    violation = float(max(0.0, max(float(np.max(x)) for x in viol)))
    return SlotScore(float(objective), energy, disguise, float(np.sum(slack_d)), slack_e,
                     violation, slack_dist_max_m=float(np.max(slack_d)),
                     envelope_excess_m_s2=env_excess)
