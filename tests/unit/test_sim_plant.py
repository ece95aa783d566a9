"""The simulator's fixed-wing plant against physics: turns from lift, the stall and
thrust limits, exact energy bookkeeping, wind, ground roll, determinism."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from planner.power import solar_power_w, thrust_power_w
from planner.settings import BatterySettings, FixedWingSettings
from sim_bridge.airframes import AIRFRAMES, airframe
from sim_bridge.plant import FixedWingPlant, PlantCommand, PlantSettings


def with_airframe(settings: PlantSettings, **changes) -> PlantSettings:
    """A copy of ``settings`` with airframe fields changed."""
    return replace(settings, airframe=replace(settings.airframe, **changes))


def _airborne(settings: PlantSettings, speed: float = 22.0, battery_j: float | None = None,
              up_m: float = 120.0):
    return FixedWingPlant(settings, (0.0, 0.0, up_m), (0.0, speed, 0.0), battery_j=battery_j,
                          on_ground=False)


def _trim_thrust(settings: PlantSettings, speed: float, bank: float = 0.0) -> float:
    af = settings.airframe
    return af.drag_n(speed, 1.0 / math.cos(bank))


def _speed_hold(settings: PlantSettings, state, speed: float, bank: float) -> float:
    """Trim thrust plus a proportional term: below the minimum-drag speed (the paper's
    airframe at 20 m/s) constant thrust is unstable, so the tests hold the speed."""
    return _trim_thrust(settings, speed, bank) + 2.0 * (speed - state.airspeed_m_s)


@pytest.mark.parametrize("name", sorted(AIRFRAMES))
@pytest.mark.parametrize("bank_deg", [20.0, 45.0])
def test_steady_level_turn_radius_matches_bank(name, bank_deg):
    settings = PlantSettings(airframe=airframe(name))
    speed = 20.0
    bank = math.radians(bank_deg)
    plant = _airborne(settings, speed)
    states = [plant.step(PlantCommand(bank, 0.0, _speed_hold(settings, plant.state, speed,
                                                             bank)), 0.05)
              for _ in range(1200)]
    tail = states[-400:]
    # steady: same speed, same height, bank held, load factor 1 / cos(bank)
    s = tail[-1]
    assert s.roll_rad == pytest.approx(bank, abs=1e-6)
    assert s.airspeed_m_s == pytest.approx(speed, rel=1e-3)
    assert s.load_factor == pytest.approx(1.0 / math.cos(bank), rel=1e-6)
    assert np.ptp([x.up_m for x in tail]) < 0.01
    # the circle flown: a least-squares circle through the positions (x^2 + y^2 + D x
    # + E y + F = 0), from the track alone
    pts = np.array([[x.east_m, x.north_m] for x in tail])
    lhs = np.column_stack([pts, np.ones(len(pts))])
    d, e, f = np.linalg.lstsq(lhs, -(pts**2).sum(axis=1), rcond=None)[0]
    radius = math.sqrt(d * d / 4 + e * e / 4 - f)
    expected = speed**2 / (settings.airframe.gravity_m_s2 * math.tan(bank))
    assert radius == pytest.approx(expected, rel=5e-3)


def test_roll_follows_with_lag_and_rate_limit():
    settings = PlantSettings(airframe=with_airframe(PlantSettings(), roll_rate_max_deg_s=30.0,
                                                    roll_tau_s=0.5).airframe)
    plant = _airborne(settings)
    thrust = _trim_thrust(settings, 22.0)
    rolls = [plant.step(PlantCommand(math.radians(60), 0.0, thrust), 0.1).roll_rad
             for _ in range(40)]
    rates = np.diff([0.0] + rolls) / 0.1
    assert rates.max() <= math.radians(30.0) + 1e-9  # rate-limited
    assert rolls[9] == pytest.approx(math.radians(30.0), abs=1e-6)  # 1 s at 30 deg/s
    assert rolls[-1] == pytest.approx(math.radians(60), abs=math.radians(1))
    # the airframe's own bank limit caps a larger command
    plant = _airborne(PlantSettings())
    for _ in range(100):
        s = plant.step(PlantCommand(math.radians(89), 0.0, 28.0), 0.05)
    assert abs(s.roll_rad) <= math.radians(PlantSettings().airframe.bank_max_deg) + 1e-9


def test_stall_caps_the_load_factor_and_the_turn():
    settings = PlantSettings()
    af = settings.airframe
    speed = 11.0  # slow: (V / V_stall)^2 ~ 2.0 < 1 / cos(70 deg) = 2.9
    plant = _airborne(settings, speed)
    states = [plant.step(PlantCommand(math.radians(70), 0.0, 0.0), 0.02) for _ in range(100)]
    # past C_L,max the wing stalls: its lift breaks to post_stall_lift of the cap
    capped = [s for s in states
              if s.load_factor == pytest.approx(af.post_stall_lift
                                                * (s.airspeed_m_s / af.stall_speed_m_s) ** 2)]
    for s in states:
        assert s.load_factor <= (s.airspeed_m_s / af.stall_speed_m_s) ** 2 + 1e-9
    assert len(capped) > 10  # the stall limit did bind...
    # ...so the lift could not hold the height in that bank: the aircraft sinks, and
    # the turn radius is above the V^2 / (g tan(bank)) of an unlimited lift
    assert capped[-1].path_angle_rad < -0.05
    s = capped[-1]
    turn_rate = s.load_factor * af.gravity_m_s2 * math.sin(s.roll_rad) / (
        s.airspeed_m_s * math.cos(s.path_angle_rad))
    unlimited = af.gravity_m_s2 * math.tan(s.roll_rad) / s.airspeed_m_s
    assert turn_rate < 0.8 * unlimited


def test_thrust_limit_caps_the_climb():
    # a weak motor (10 N on the 2 kg airframe) asked for a 40 deg climb at full thrust
    settings = with_airframe(PlantSettings(), thrust_max_n=10.0)
    af = settings.airframe
    g, m = af.gravity_m_s2, af.mass_kg
    plant = _airborne(settings, 22.0)
    states = [plant.step(PlantCommand(0.0, math.radians(40), 1e6), 0.05) for _ in range(2400)]
    assert states[-1].thrust_n == pytest.approx(af.thrust_max_n, rel=1e-6)
    for x in states[::50]:  # m dV/dt = T - D - m g sin(gamma), along the path
        dv_dt = (x.thrust_n - x.drag_n) / m - g * math.sin(x.path_angle_rad)
        assert x.accel_m_s2 @ (x.air_velocity_m_s / x.airspeed_m_s) == pytest.approx(
            dv_dt, abs=1e-9)
    # over the last minute the climb rate is what the excess power allows (plus the
    # kinetic energy given up), far below the 40 deg asked
    speeds = np.linspace(af.stall_speed_m_s, af.v_max_m_s, 400)
    best = max((af.thrust_max_n - af.drag_n(v, 1.0)) * v / (m * g) for v in speeds)
    a, b = states[-1200], states[-1]
    climb = (b.up_m - a.up_m) / (b.t_s - a.t_s)
    ke = (a.airspeed_m_s**2 - b.airspeed_m_s**2) / (2 * g) / (b.t_s - a.t_s)
    assert 0.0 < climb <= best + ke + 1e-6
    assert climb < 0.5 * 22.0 * math.sin(math.radians(40))


@pytest.mark.parametrize("name", sorted(AIRFRAMES))
def test_thrust_power_equals_the_papers_exact_power(name):
    """T V == planner.power.thrust_power_w of the plant's own (v, a), any manoeuvre."""
    settings = PlantSettings(airframe=airframe(name))
    fw = FixedWingSettings(mass_kg=settings.airframe.mass_kg,
                           c1_kg_m=settings.airframe.c1_kg_m,
                           c2_kg_m3_s4=settings.airframe.c2_kg_m3_s4,
                           gravity_m_s2=settings.airframe.gravity_m_s2)
    plant = _airborne(settings, 18.0)
    rng = np.random.default_rng(2)
    checked = 0
    for k in range(600):
        if k % 40 == 0:
            cmd = PlantCommand(rng.uniform(-1.0, 1.0), rng.uniform(-0.3, 0.4),
                               rng.uniform(0.0, settings.airframe.thrust_max_n))
        s = plant.step(cmd, 0.05)
        fv = float(thrust_power_w(s.air_velocity_m_s, s.accel_m_s2, fw))
        assert fv == pytest.approx(s.thrust_n * s.airspeed_m_s, rel=1e-9, abs=1e-9)
        checked += s.load_factor > 1.2
    assert checked > 10  # real turns and pull-ups were among the samples


@pytest.mark.parametrize("solar", [True, False])
def test_battery_is_the_integral_of_harvest_minus_thrust_power(solar):
    """Compare the plant's battery with an independent, finer integration of the same
    trajectory: log T, V and z at every 1 ms of a second, denser plant."""
    base = PlantSettings(battery=BatterySettings(capacity_j=1e6))
    if not solar:
        from dataclasses import replace
        base = replace(base, solar=replace(base.solar, enabled=False))
    plant = _airborne(base, 20.0, battery_j=5e5)
    cmds = [PlantCommand(0.5, 0.1, 12.0), PlantCommand(-0.7, -0.05, 3.0),
            PlantCommand(0.0, 0.2, 28.0)]
    fine_dt = 0.001
    fine = FixedWingPlant(PlantSettings(battery=base.battery, solar=base.solar,
                                        internal_step_s=fine_dt),
                          (0.0, 0.0, 120.0), (0.0, 20.0, 0.0), battery_j=5e5,
                          on_ground=False)
    integral = 0.0
    for cmd in cmds:
        for _ in range(100):  # 10 s per command, 0.1 s steps
            plant.step(cmd, 0.1)
            for _ in range(100):
                s0 = fine.state
                s1 = fine.step(cmd, fine_dt)
                p = 0.5 * (s0.thrust_n * s0.airspeed_m_s + s1.thrust_n * s1.airspeed_m_s)
                h = 0.5 * float(solar_power_w(s0.up_m, base.solar)
                                + solar_power_w(s1.up_m, base.solar))
                integral += (h - p) * fine_dt
    drop = plant.state.battery_j - 5e5
    assert abs(integral) > 1000.0
    assert drop == pytest.approx(integral, rel=2e-3)
    assert fine.state.battery_j - 5e5 == pytest.approx(integral, rel=2e-4)
    if not solar:
        assert drop < 0


def test_battery_caps_floors_and_an_empty_battery_stops_the_motor():
    settings = PlantSettings(battery=BatterySettings(capacity_j=1000.0))
    plant = _airborne(settings, 22.0, battery_j=30.0)
    states = [plant.step(PlantCommand(0.0, 0.0, 20.0), 0.1) for _ in range(30)]
    assert min(s.battery_j for s in states) >= 0.0
    assert states[-1].battery_j < 1000.0
    # harvest only above what is drawn once empty... and the motor stopped
    settings = PlantSettings(battery=BatterySettings(capacity_j=1000.0),
                             solar=PlantSettings().solar.__class__(enabled=False))
    plant = _airborne(settings, 22.0, battery_j=5.0)
    states = [plant.step(PlantCommand(0.0, 0.0, 20.0), 0.1) for _ in range(30)]
    assert states[-1].battery_j == 0.0 and states[-1].thrust_n < 0.1
    # a full battery with surplus sun stays at the capacity
    full = _airborne(PlantSettings(battery=BatterySettings(capacity_j=1000.0)), 22.0)
    s = [full.step(PlantCommand(0.0, 0.0, 0.0), 0.1) for _ in range(10)][-1]
    assert s.battery_j == pytest.approx(1000.0)


def test_wind_makes_ground_speed_differ_from_airspeed():
    settings = PlantSettings(wind_east_m_s=6.0)
    plant = _airborne(settings, 20.0)  # heading north
    thrust = _trim_thrust(settings, 20.0)
    for _ in range(200):
        s = plant.step(PlantCommand(0.0, 0.0, thrust), 0.05)
    assert s.airspeed_m_s == pytest.approx(20.0, rel=1e-3)
    assert s.groundspeed_m_s == pytest.approx(math.hypot(20.0, 6.0), rel=1e-3)
    assert s.east_m == pytest.approx(6.0 * s.t_s, rel=1e-6)  # drifted with the air mass
    assert math.degrees(s.course_rad) == pytest.approx(math.degrees(math.atan2(6, 20)),
                                                       abs=0.1)


def test_nan_command_keeps_the_previous_command():
    plant = _airborne(PlantSettings())
    plant.step(PlantCommand(0.3, 0.0, 5.0), 1.0)
    state = plant.step(PlantCommand(math.nan, math.inf, math.nan), 0.5)
    assert math.isfinite(state.east_m) and state.roll_rad > 0.2


def _noisy_run(seed: int):
    settings = PlantSettings(gust_sigma_m_s=1.5, gps_sigma_m=2.0, wind_east_m_s=3.0, seed=seed)
    plant = _airborne(settings)
    return [plant.step(PlantCommand(0.2, 0.02, 6.0), 0.1) for _ in range(200)]


def test_deterministic_for_a_seed():
    a, b, c = _noisy_run(7), _noisy_run(7), _noisy_run(8)
    assert a == b
    assert a[-1].gps_east_m != c[-1].gps_east_m


def test_ground_roll_and_liftoff():
    settings = PlantSettings()
    af = settings.airframe
    plant = FixedWingPlant(settings, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), on_ground=True,
                           heading_deg=90.0)
    idle = plant.step(PlantCommand(0.0, 0.0, 0.0, motor_enabled=False), 1.0)
    assert idle.on_ground and idle.airspeed_m_s == 0.0
    # full thrust, no rotation: rolls but stays on the runway
    for _ in range(50):
        state = plant.step(PlantCommand(0.0, 0.0, af.thrust_max_n), 0.1)
    assert state.on_ground and state.airspeed_m_s > af.liftoff_m_s
    for _ in range(50):
        state = plant.step(PlantCommand(0.0, math.radians(10), af.thrust_max_n), 0.1)
    assert not state.on_ground and state.up_m > 5.0 and state.east_m > 0.0


def test_harvest_is_taken_at_the_altitude_above_sea_level() -> None:
    """The plant's up_m is the height above home; (5) wants metres above sea level."""
    from planner.power import solar_power_amsl_w

    harvests = {}
    for home_alt in (0.0, 584.0):
        settings = PlantSettings(home_alt_m=home_alt)
        plant = FixedWingPlant(settings, (0.0, 0.0, 100.0), (15.0, 0.0, 0.0), on_ground=False)
        state = plant.step(PlantCommand(0.0, 0.0, 5.0), 0.1)
        harvests[home_alt] = state.harvest_w
        expected = float(solar_power_amsl_w(state.up_m + home_alt, settings.solar))
        assert state.harvest_w == pytest.approx(expected, rel=1e-6)
    assert harvests[584.0] > harvests[0.0] + 1.0  # thinner air above a high home


@pytest.mark.parametrize("name", sorted(AIRFRAMES))
def test_a_climb_demand_beyond_the_thrust_never_settles_below_the_stall(name):
    # Full thrust and a 30 deg climb demand from just above the stall: the wing's lift is
    # C_L,max-bound, so too slow for the demand it stalls, drops and gains speed; it
    # neither stays below the stall speed nor sinks away while the motor runs.
    settings = PlantSettings(airframe=airframe(name))
    af = settings.airframe
    plant = _airborne(settings, speed=af.stall_speed_m_s, up_m=200.0)
    states = [plant.step(PlantCommand(0.0, math.radians(30.0), af.thrust_max_n), 0.05)
              for _ in range(1200)]
    run = longest = 0
    for s in states:
        run = run + 1 if s.airspeed_m_s < af.stall_speed_m_s else 0
        longest = max(longest, run)
    assert longest * 0.05 <= 3.0
    assert min(s.up_m for s in states) > 190.0
    assert states[-1].up_m > 200.0
    assert all(s.battery_j > 0 for s in states)
