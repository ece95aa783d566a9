"""The simulator's point-mass plant: envelope limits, exact energy bookkeeping,
determinism."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from planner.power import propulsion_power_w, solar_power_w
from planner.settings import BatterySettings
from sim_bridge.plant import FixedWingPlant, PlantCommand, PlantSettings

TOL = 1e-6


def _airborne(settings: PlantSettings, speed: float = 12.0, battery_j: float | None = None):
    return FixedWingPlant(settings, (0.0, 0.0, 120.0), (speed, 0.0, 0.0), battery_j=battery_j,
                          on_ground=False)


def test_limits_hold_under_extreme_commands():
    settings = PlantSettings()
    af = settings.airframe
    plant = _airborne(settings)
    rng = np.random.default_rng(3)
    bank_max = math.radians(af.bank_max_deg)
    states = []
    for k in range(3000):
        if k % 50 == 0:
            cmd = rng.choice([-1e3, -50.0, 0.0, 50.0, 1e3], size=3)
        states.append(plant.step(PlantCommand(*cmd), 0.1))
    speeds = np.array([s.airspeed_m_s for s in states])
    accels = np.array([np.linalg.norm(s.accel_m_s2) for s in states])
    sin_path = np.array([s.air_vel_up_m_s / s.airspeed_m_s for s in states])
    rolls = np.array([abs(s.roll_rad) for s in states])
    assert speeds.min() >= af.v_min_m_s - TOL and speeds.max() <= af.v_max_m_s + TOL
    assert accels.max() <= af.a_max_m_s2 + TOL
    assert sin_path.max() <= af.sin_climb_max + TOL
    assert sin_path.min() >= -af.sin_dive_max - TOL
    assert rolls.max() <= bank_max + 1e-3
    # the extreme commands did drive the aircraft to the edges of the envelope
    assert speeds.max() > af.v_max_m_s - 0.5 and sin_path.max() > af.sin_climb_max - 0.05
    assert all(s.battery_j >= 0.0 and math.isfinite(s.east_m) for s in states)


def test_bank_limit_binds_when_acceleration_allows_it():
    settings = PlantSettings()
    settings = replace(settings, airframe=replace(settings.airframe, a_max_m_s2=30.0,
                                                  bank_max_deg=30.0))
    plant = _airborne(settings, speed=20.0)
    rolls = [plant.step(PlantCommand(0.0, -25.0, 0.0), 0.1).roll_rad for _ in range(100)]
    assert max(abs(r) for r in rolls) <= math.radians(30.0) + 1e-3
    assert max(abs(r) for r in rolls) > math.radians(29.0)


def test_nan_command_is_ignored():
    plant = _airborne(PlantSettings())
    state = plant.step(PlantCommand(math.nan, math.inf, 0.0), 0.5)
    assert math.isfinite(state.east_m) and state.airspeed_m_s == pytest.approx(12.0)


@pytest.mark.parametrize("lateral", [0.0, 1.5])
def test_battery_drain_equals_integral_of_exact_power_minus_harvest(lateral):
    settings = PlantSettings(battery=BatterySettings(capacity_j=4000.0))
    af = settings.airframe
    plant = _airborne(settings, speed=14.0, battery_j=3500.0)
    # A 15 s level leg, straight (power exactly constant) or a level turn, commanded
    # perpendicular to the velocity at every internal step (power constant up to the
    # O(dt) rotation of the velocity within a step, hence the looser tolerance).
    dt = 0.1 if lateral == 0.0 else settings.internal_step_s
    rel = 1e-9 if lateral == 0.0 else 1e-3
    states = [plant.state]
    for _ in range(int(round(15.0 / dt))):
        v = plant.state.air_velocity_m_s
        right = np.array([v[1], -v[0], 0.0]) / np.linalg.norm(v)
        a = lateral * right
        states.append(plant.step(PlantCommand(*a), dt))
    v = np.array([s.air_velocity_m_s for s in states[1:]])
    a = np.array([s.accel_m_s2 for s in states[1:]])
    z = np.array([s.up_m for s in states[1:]])
    net = propulsion_power_w(v, a, af, "clip") - solar_power_w(z, settings.solar)
    # independent integral: trapezoid over the logged states
    integral = float(np.sum(0.5 * (net[1:] + net[:-1]) * dt)) + net[0] * dt
    drain = states[0].battery_j - states[-1].battery_j
    assert abs(np.ptp(z)) < 1e-9 and drain > 0
    gross = float(np.sum(propulsion_power_w(v, a, af, "clip")) * dt)  # error scale
    assert drain == pytest.approx(integral, abs=rel * gross)
    if lateral:
        assert abs(states[-1].roll_rad) > math.radians(5)


def test_no_regeneration_in_a_dive():
    settings = PlantSettings()
    plant = _airborne(settings, speed=14.0, battery_j=3000.0)
    states = [plant.step(PlantCommand(0.0, 0.0, -4.0), 0.1) for _ in range(50)]
    assert min(s.propulsion_power_w for s in states) >= 0.0
    gains = [b.battery_j - a.battery_j for a, b in zip(states, states[1:], strict=False)]
    harvest = [0.1 * a.harvest_w for a in states[:-1]]  # harvest falls as it descends
    assert all(g <= h + 1e-6 for g, h in zip(gains, harvest, strict=True))
    assert states[-1].air_vel_up_m_s < 0


def _noisy_run(seed: int):
    settings = PlantSettings(gust_sigma_m_s=1.5, gps_sigma_m=2.0, wind_east_m_s=3.0, seed=seed)
    plant = _airborne(settings)
    return [plant.step(PlantCommand(0.3, 0.5, 0.1), 0.1) for _ in range(200)]


def test_deterministic_for_a_seed():
    a, b, c = _noisy_run(7), _noisy_run(7), _noisy_run(8)
    assert a == b
    assert a[-1].gps_east_m != c[-1].gps_east_m
    # wind drifts the ground track east of the air track
    assert a[-1].ground_vel_east_m_s != pytest.approx(a[-1].air_vel_east_m_s)


def test_ground_roll_and_liftoff():
    settings = PlantSettings()
    plant = FixedWingPlant(settings, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), on_ground=True,
                           heading_deg=90.0)
    idle = plant.step(PlantCommand(0.0, 0.0, 0.0, motor_enabled=False), 1.0)
    assert idle.on_ground and idle.airspeed_m_s == 0.0
    for _ in range(100):
        state = plant.step(PlantCommand(4.0, 0.0, 1.0), 0.1)
    assert not state.on_ground and state.up_m > 0.0 and state.east_m > 0.0
