"""The planner-only closed-loop mission (Algorithm 1 slot by slot) and the offline
variant (L = N, perfect knowledge), flown and booked on the exact model and the true
target. No I/O."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from planner.mpc import MpcPlanner
from planner.power import (
    level_flight_power_w,
    propulsion_power_w,
    rotary_power_w,
    solar_power_w,
)
from planner.predictor import FilterTuning, TargetForecaster
from planner.sca import clip_accel, rollout
from planner.scenarios import Scenario
from planner.settings import Airframe
from planner.targets import TargetTrajectory
from planner.types import MissionLog, MonitorState, PlanResult, TargetForecast

SCHEMES = ("proposed", "no-disguise", "offline")


def cheapest_tailing_power_w(scenario: Scenario) -> tuple[float, str]:
    """An estimate of the cheapest steady flight that keeps a straight-flying target at
    speed U inside the distance band: the least of level flight at U (at least v_min)
    and a level orbit about the target, ground velocity U + W (cos wt, sin wt), i.e. a
    circle of radius r = W / w in the target's frame, with r up to 95 % of the band's
    horizontal reach at the lowest allowed height and the centripetal acceleration W w
    within a_max. Power is the exact fixed-wing model (clip mode: no regeneration),
    averaged over the circle. Returns (watts, what was assumed)."""
    af, st = scenario.vehicle.airframe, scenario.planner
    speed = float(scenario.target.speed_m_s)
    level_v = max(af.v_min_m_s, speed)
    best_w = float(level_flight_power_w(level_v, af))
    how = f"level flight at {level_v:g} m/s"
    dz = max(st.z_min_m - scenario.target.altitude_m, 0.0)
    reach = math.sqrt(max(st.d_max_m**2 - dz**2, 0.0))
    inner = math.sqrt(max(st.d_min_m**2 - dz**2, 0.0))
    phase = np.linspace(0.0, 2.0 * np.pi, 361)[:-1]
    for radius in np.linspace(max(inner, 0.5), 0.95 * reach, 20):
        for rel_speed in np.linspace(0.5, af.v_max_m_s, 60):
            omega = rel_speed / radius
            if rel_speed * omega > af.a_max_m_s2:
                break
            v = np.column_stack([speed + rel_speed * np.cos(phase),
                                 rel_speed * np.sin(phase), np.zeros_like(phase)])
            ground = np.linalg.norm(v, axis=1)
            if ground.min() < af.v_min_m_s or ground.max() > af.v_max_m_s:
                continue
            a = rel_speed * omega * np.column_stack([-np.sin(phase), np.cos(phase),
                                                     np.zeros_like(phase)])
            watts = float(np.mean(propulsion_power_w(v, a, af, scenario.planner.power_mode)))
            if watts < best_w:
                best_w = watts
                how = (f"an orbit of {radius:.0f} m about the target at {rel_speed:.1f} m/s "
                       f"relative speed")
    return best_w, how


def reserve_outlook(scenario: Scenario, slots: int) -> str | None:
    """A warning when honest physics cannot keep the battery reserve (model-notes 6).

    An estimate, not a bound: tailing costs at least about the cheapest steady flight
    that keeps the band (``cheapest_tailing_power_w``: level flight at the target's
    speed or an orbit about it); the budget is the consumable energy spread over the
    mission plus the harvest at the start altitude. The optimiser's own detection
    (reserve slack in a plan) is reported separately.
    """
    st = scenario.planner
    duration = slots * st.slot_s
    speed = scenario.target.speed_m_s
    need_w, how = cheapest_tailing_power_w(scenario)
    harvest_w = float(solar_power_w(scenario.start.z_m, scenario.vehicle.solar,
                                    scenario.vehicle.home_alt_m))
    battery = scenario.vehicle.battery
    start_j = battery.capacity_j if scenario.start.battery_j is None else scenario.start.battery_j
    budget_w = (start_j - battery.reserve_j) / duration + harvest_w
    if need_w <= budget_w:
        return None
    return (f"battery reserve likely cannot be kept: tailing a {speed:g} m/s target for "
            f"{duration:g} s costs at least about {need_w:.0f} W (the cheapest steady flight "
            f"in the band: {how}), but the budget above the reserve "
            f"({battery.reserve_j:.0f} J) is {budget_w:.0f} W including {harvest_w:.0f} W of "
            f"harvest. The planner minimises the shortfall (elastic reserve constraint, "
            f"reported as reserve_violation_J); a daemon must RTL or land.")


def run_mission(scenario: Scenario, scheme: str = "proposed",
                mu: tuple[float, float] | None = None, horizon: int | None = None,
                airframe: str = "fixed-wing", seed: int | None = None,
                progress: Callable[[int, int], None] | None = None,
                slots: int | None = None, max_iter: int | None = None,
                tol: float | None = None) -> MissionLog:
    if scheme not in SCHEMES:
        raise ValueError(f"scheme must be one of {SCHEMES}, got {scheme!r}")
    airframe = Airframe(airframe)  # ValueError names the bad value
    st = scenario.planner
    dt = st.slot_s
    K = scenario.slots if slots is None else int(slots)
    if scheme == "no-disguise":
        mu = (0.0, 0.0)
    seed = scenario.seed if seed is None else seed
    trajectory = TargetTrajectory(scenario.target, scenario.duration_s + 60.0)
    start = scenario.start
    battery = scenario.vehicle.battery
    q = np.array([start.x_m, start.y_m, start.z_m], dtype=float)
    v = np.array([start.vx_m_s, start.vy_m_s, start.vz_m_s], dtype=float)
    e0 = battery.capacity_j if start.battery_j is None else float(start.battery_j)

    notes: list[str] = []
    warning = reserve_outlook(scenario, K) if airframe == Airframe.FIXED_WING else None
    if warning:
        notes.append(warning)
    loop_q: list[np.ndarray] = []
    loop_e: list[float] = []

    results: list[PlanResult] = []
    if scheme == "offline":  # the paper's one program over the mission, uniform grid
        planner = MpcPlanner(dataclasses.replace(st, grid="uniform"), scenario.vehicle,
                             airframe=airframe, rotary=scenario.rotary, horizon=K, mu=mu)
        t_ahead = dt * np.arange(1, K + 1)
        forecast = TargetForecast(t_ahead, trajectory.position_m(t_ahead), np.zeros(K))
        # one plan for the whole mission: a cold start, which MpcPlanner converges
        result = planner.step(MonitorState(0.0, q, v, e0), forecast, max_iter=max_iter, tol=tol)
        results.append(result)
        accel = clip_accel(result.plan.accel_m_s2, planner.sca.a_max)
        if progress:
            progress(K, K)
    else:
        L = int(horizon or st.horizon)
        planner = MpcPlanner(st, scenario.vehicle, airframe=airframe, rotary=scenario.rotary,
                             horizon=L, mu=mu)
        accel = np.zeros((K, 3))
        for step in closed_loop(scenario, planner, K, seed=seed, airframe=airframe,
                                max_iter=max_iter, tol=tol, trajectory=trajectory):
            results.append(step.result)
            accel[step.k] = step.accel_m_s2
            loop_q.append(np.asarray(step.state.position_m, dtype=float))
            loop_e.append(float(step.state.battery_j))
            last_v = np.asarray(step.state.velocity_m_s, dtype=float)
            if progress:
                progress(step.k + 1, K)
    # the slot loop's own record, one ``advance`` per slot (for the offline plan too)
    if not loop_q:
        qk, vk, ek = q, v, e0
        for k in range(K):
            loop_q.append(qk)
            loop_e.append(ek)
            qk, vk, ek = advance(qk, vk, ek, accel[k], scenario, airframe)
        loop_q.append(qk)
        loop_e.append(ek)
    else:  # the end state after the last slot
        qk, _, ek = advance(loop_q[-1], last_v, loop_e[-1], accel[-1], scenario, airframe)
        loop_q.append(qk)
        loop_e.append(ek)

    needing = [k for k, r in enumerate(results) if r.slack_energy_j > 1e-3]
    reserve_unreachable = bool(warning) or bool(needing)
    if needing:
        k = needing[0]
        notes.append(f"reserve constraint infeasible in {len(needing)} of {len(results)} plans "
                     f"(first at t = {k * dt:.1f} s, needing {results[k].slack_energy_j:.0f} J "
                     f"of reserve): the planner flew the least-shortfall plan")
    executed = rollout(q, v, accel, dt)
    power_w = _exact_power(executed.velocity_m_s[:-1], accel, scenario, airframe)
    harvest_w = solar_power_w(executed.position_m[:-1, 2], scenario.vehicle.solar,
                              scenario.vehicle.home_alt_m)
    net = np.concatenate([[0.0], np.cumsum((harvest_w - power_w) * dt)])
    spent = np.concatenate([[0.0], np.cumsum(-power_w * dt)])
    t_s = dt * np.arange(K + 1)
    battery_j = e0 + net
    if np.any(battery_j < 0):
        k = int(np.argmax(battery_j < 0))
        notes.append(f"battery EMPTY at t = {t_s[k]:.1f} s (the planner-only mission flies "
                     f"on regardless; a real aircraft would have lost propulsion)")
    return MissionLog(
        slot_s=dt, t_s=t_s, position_m=executed.position_m, velocity_m_s=executed.velocity_m_s,
        accel_m_s2=np.vstack([accel, np.zeros((1, 3))]), target_m=trajectory.position_m(t_s),
        battery_j=battery_j, battery_no_harvest_j=e0 + spent, power_w=power_w,
        harvest_w=harvest_w, results=results, notes=notes,
        reserve_unreachable=reserve_unreachable, seed=int(seed),
        position_loop_m=np.array(loop_q), battery_loop_j=np.array(loop_e))


@dataclass(frozen=True)
class SlotStep:
    """One slot of a closed loop: what the planner saw, started from and returned."""

    k: int
    state: MonitorState
    forecast: TargetForecast
    warm_start: np.ndarray  # the initial guess the planner's SCA started from
    result: PlanResult
    accel_m_s2: np.ndarray  # the acceleration flown in the slot


def closed_loop(scenario: Scenario, planner: MpcPlanner, slots: int, seed: int | None = None,
                airframe: str = "fixed-wing", max_iter: int | None = None,
                tol: float | None = None, trajectory: TargetTrajectory | None = None
                ) -> Iterator[SlotStep]:
    """Algorithm 1 slot by slot on the exact world, keeping nothing: forecast, plan,
    fly the first acceleration (``advance``). Callers keep what they need."""
    dt = scenario.planner.slot_s
    if trajectory is None:
        trajectory = TargetTrajectory(scenario.target,
                                      max(scenario.duration_s, slots * dt) + 60.0)
    forecaster = TargetForecaster(scenario.forecast, trajectory,
                                  scenario.seed if seed is None else seed,
                                  FilterTuning(max_outliers=scenario.forecast.max_outliers,
                                               confirm_outliers=scenario.forecast.confirm_outliers,
                                               forecast_spread=False))
    start = scenario.start
    q = np.array([start.x_m, start.y_m, start.z_m], dtype=float)
    v = np.array([start.vx_m_s, start.vy_m_s, start.vz_m_s], dtype=float)
    battery = scenario.vehicle.battery
    e = battery.capacity_j if start.battery_j is None else float(start.battery_j)
    for k in range(slots):
        state = MonitorState(k * dt, q, v, e)
        forecast = forecaster.forecast(k * dt, dt, planner.horizon)
        init = planner.warm_start()
        result = planner.step(state, forecast, max_iter=max_iter, tol=tol)
        accel = clip_accel(result.plan.accel_m_s2[0], planner.sca.a_max)
        yield SlotStep(k, state, forecast, init, result, accel)
        q, v, e = advance(q, v, e, accel, scenario, airframe)


def advance(q: np.ndarray, v: np.ndarray, battery_j: float, accel: np.ndarray,
            scenario: Scenario, airframe: str = "fixed-wing"
            ) -> tuple[np.ndarray, np.ndarray, float]:
    """One slot of the exact world: dynamics (1a)-(1b) under ``accel`` and the battery
    booked with the exact power and harvest at the slot's start state."""
    dt = scenario.planner.slot_s
    power = float(_exact_power(v[None], accel[None], scenario, airframe)[0])
    harvest = float(solar_power_w(q[2], scenario.vehicle.solar, scenario.vehicle.home_alt_m))
    battery_j += (harvest - power) * dt
    return q + v * dt + 0.5 * accel * dt**2, v + accel * dt, battery_j


def _exact_power(v: np.ndarray, a: np.ndarray, scenario: Scenario, airframe: str) -> np.ndarray:
    mode = scenario.planner.power_mode
    if airframe == Airframe.FIXED_WING:
        return propulsion_power_w(v, a, scenario.vehicle.airframe, mode)
    return rotary_power_w(np.linalg.norm(v[:, :2], axis=1), v[:, 2], scenario.rotary, mode)
