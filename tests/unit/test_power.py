"""Power, solar and battery models against physics and the paper's numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.power import (
    battery_trace_j,
    level_flight_power_w,
    load_factor_sq,
    paper_solar_line,
    program_solar_line,
    projection_lambda,
    propulsion_power_w,
    rotary_power_w,
    solar_lower_line,
    solar_power_amsl_w,
    solar_power_w,
    surrogate_thrust_power_w,
    thrust_power_w,
)
from planner.settings import (
    BatterySettings,
    FixedWingSettings,
    RotaryWingSettings,
    SolarSettings,
)

AF = FixedWingSettings()
SOLAR = SolarSettings()
G = AF.gravity_m_s2


def velocity(speed, heading, pitch_sin):
    cos_p = math.sqrt(1 - pitch_sin**2)
    return np.array([speed * cos_p * math.cos(heading), speed * cos_p * math.sin(heading),
                     speed * pitch_sin])


def accel(mag, az, el):
    return mag * np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])


speeds = st.floats(AF.v_min_m_s, AF.v_max_m_s)
angles = st.floats(-math.pi, math.pi)
pitches = st.floats(-AF.sin_dive_max, AF.sin_climb_max)
accels = st.floats(0.0, AF.a_max_m_s2)
elev = st.floats(-math.pi / 2, math.pi / 2)


def test_load_factor_special_cases():
    v = np.array([10.0, 0.0, 0.0])
    assert load_factor_sq(v, np.zeros(3), G) == pytest.approx(1.0)
    climb = velocity(10.0, 0.0, 0.5)
    assert load_factor_sq(climb, np.zeros(3), G) == pytest.approx(1 - 0.25)  # cos^2
    turn = np.array([0.0, 3.0, 0.0])  # level turn, centripetal acceleration 3 m/s^2
    assert load_factor_sq(v, turn, G) == pytest.approx(1 + 9 / G**2)
    pull_up = np.array([0.0, 0.0, 3.0])
    assert load_factor_sq(v, pull_up, G) == pytest.approx((1 + 3 / G) ** 2)
    along = np.array([2.0, 0.0, 0.0])  # thrust, not lift, accelerates along v
    assert load_factor_sq(v, along, G) == pytest.approx(1.0)


def test_level_flight_power_matches_model_notes():
    # model-notes: ~228 W at 9 m/s, minimum ~93 W near 29.3 m/s
    assert level_flight_power_w(9.0, AF) == pytest.approx(228.45, abs=0.1)
    grid = np.linspace(AF.v_min_m_s, AF.v_max_m_s, 2601)
    power = level_flight_power_w(grid, AF)
    assert grid[np.argmin(power)] == pytest.approx(29.3, abs=0.05)
    assert power.min() == pytest.approx(93.26, abs=0.05)
    v = np.array([9.0, 0.0, 0.0])
    assert thrust_power_w(v, np.zeros(3), AF) == pytest.approx(level_flight_power_w(9.0, AF))


def test_power_counting_modes():
    dive = velocity(20.0, 0.0, -0.6)  # steep dive: F V < 0
    signed = float(thrust_power_w(dive, np.zeros(3), AF))
    assert signed < 0
    assert propulsion_power_w(dive, np.zeros(3), AF, "clip") == 0.0
    assert propulsion_power_w(dive, np.zeros(3), AF, "abs") == pytest.approx(-signed)
    assert propulsion_power_w(dive, np.zeros(3), AF, "signed") == pytest.approx(signed)


@settings(max_examples=400, deadline=None)
@given(speeds, angles, pitches, accels, angles, elev, speeds, angles, pitches, accels, angles,
       elev)
def test_surrogate_bounds_exact_power_everywhere(s, h, p, am, aa, ae, rs, rh, rp, ram, raa, rae):
    v, a = velocity(s, h, p), accel(am, aa, ae)
    v_ref, a_ref = velocity(rs, rh, rp), accel(ram, raa, rae)
    exact = float(thrust_power_w(v, a, AF))
    bound = float(surrogate_thrust_power_w(v, a, AF, v_ref=v_ref, a_ref=a_ref))
    assert bound >= exact - 1e-9 * max(1.0, abs(exact))
    assert max(bound, 0.0) >= max(exact, 0.0) - 1e-9  # the clipped program power too


@settings(max_examples=200, deadline=None)
@given(speeds, angles, pitches, accels, angles, elev)
def test_surrogate_is_tight_at_its_linearisation_point(s, h, p, am, aa, ae):
    v, a = velocity(s, h, p), accel(am, aa, ae)
    assert float(surrogate_thrust_power_w(v, a, AF)) == pytest.approx(
        float(thrust_power_w(v, a, AF)), rel=1e-9, abs=1e-9)
    lam = projection_lambda(v, a, G)
    assert np.isfinite(lam)


def test_paper_load_factor_bound_fails_in_a_pull_up():
    """Documented choice: (9)'s cos^2 + a^2/g^2 underestimates a pull-up's power."""
    v = np.array([10.0, 0.0, 0.0])
    a = np.array([0.0, 0.0, 4.0])
    exact = float(thrust_power_w(v, a, AF))
    paper = float(surrogate_thrust_power_w(v, a, AF, bound="paper"))
    ours = float(surrogate_thrust_power_w(v, a, AF, v_ref=v, a_ref=np.zeros(3)))
    assert paper < exact - 50.0  # off by more than 50 W
    assert ours >= exact


def test_solar_model_values_of_model_notes():
    assert float(solar_power_w(102.0, SOLAR)) == pytest.approx(112.61, abs=0.01)
    c3, c4 = paper_solar_line(SOLAR)
    # Table I's line lies ABOVE (5): it is not a lower bound (model-notes item 5)
    z = np.linspace(0.0, 20000.0, 401)
    assert np.all(c3 * z + c4 > solar_power_w(z, SOLAR))


@settings(max_examples=200, deadline=None)
@given(st.floats(101.0, 400.0))
def test_solar_tangent_is_a_lower_bound_on_the_range(z_ref):
    slope, intercept, shift = solar_lower_line(z_ref, 101.0, 400.0, SOLAR)
    z = np.linspace(101.0, 400.0, 1001)
    assert np.all(slope * z + intercept <= solar_power_w(z, SOLAR) + 1e-9)
    # (5) is convex below ~860 m: the tangent needs no correction beyond the round-off
    # of evaluating it at its own point of contact (hypothesis found 2.8e-14 W there)
    assert shift <= 1e-9
    assert slope * z_ref + intercept == pytest.approx(float(solar_power_w(z_ref, SOLAR)))


def test_solar_line_is_shifted_where_the_model_is_concave():
    slope, intercept, shift = solar_lower_line(5000.0, 100.0, 12000.0, SOLAR)
    z = np.linspace(100.0, 12000.0, 4001)
    assert shift > 0
    assert np.all(slope * z + intercept <= solar_power_w(z, SOLAR) + 1e-6)


def _eq5(altitude_amsl_m, solar=SOLAR):
    """The paper's (5) written out: eta S P_i exp(-alpha (1 - 2.2556e-5 h)^5.2561)."""
    return (solar.efficiency * solar.panel_area_m2 * solar.irradiance_w_m2
            * np.exp(-solar.extinction * (1.0 - 2.2556e-5 * np.asarray(altitude_amsl_m)) ** 5.2561))


@pytest.mark.parametrize("home_alt_m", [0.0, 584.0, 2500.0])
def test_harvest_is_evaluated_above_sea_level_not_above_home(home_alt_m):
    """The planner's z is height above home; (5) takes the altitude AMSL."""
    z = np.linspace(101.0, 400.0, 31)
    np.testing.assert_allclose(solar_power_w(z, SOLAR, home_alt_m), _eq5(z + home_alt_m))
    np.testing.assert_allclose(solar_power_amsl_w(z + home_alt_m, SOLAR), _eq5(z + home_alt_m))
    # the program's line, in the planner's frame, stays below the true harvest there
    slope, intercept = program_solar_line(150.0, 101.0, 400.0, SOLAR, home_alt_m)
    assert np.all(slope * z + intercept <= _eq5(z + home_alt_m) + 1e-9)
    assert slope * 150.0 + intercept == pytest.approx(float(_eq5(150.0 + home_alt_m)), abs=0.05)


def test_two_homes_of_different_elevation_harvest_differently():
    low = solar_power_w(120.0, SOLAR, 0.0)
    high = solar_power_w(120.0, SOLAR, 584.0)
    assert float(high) > float(low) + 1.0  # thinner air above a 584 m AMSL home


def test_battery_trace_books_power_minus_harvest():
    power = np.array([200.0, 150.0, 0.0])
    harvest = np.array([100.0, 100.0, 100.0])
    trace = battery_trace_j(power, harvest, 0.2, BatterySettings())
    assert trace.tolist() == pytest.approx([4000.0, 3980.0, 3970.0, 3990.0])
    assert BatterySettings().reserve_j == 2000.0


def test_telescoping_of_the_bilinear_term():
    """sum m a.v delta = m/2 (|v_L|^2 - |v_0|^2) - m delta^2/2 sum |a|^2 (model-notes 3)."""
    rng = np.random.default_rng(3)
    dt, m = 0.2, AF.mass_kg
    a = rng.normal(size=(50, 3))
    v = np.vstack([[9.0, 0.0, 0.0], [9.0, 0.0, 0.0] + np.cumsum(a * dt, axis=0)])
    lhs = np.sum(m * np.sum(a * v[:-1], axis=1) * dt)
    rhs = m / 2 * (v[-1] @ v[-1] - v[0] @ v[0]) - m * dt**2 / 2 * np.sum(a * a)
    assert lhs == pytest.approx(rhs)


def test_rotary_wing_hover_and_climb():
    rw = RotaryWingSettings()
    assert float(rotary_power_w(0.0, 0.0, rw)) == pytest.approx(3.4 + 118.0)
    climb = float(rotary_power_w(0.0, 1.0, rw))
    assert climb == pytest.approx(3.4 + 118.0 + 4.0 * 9.8)
    assert float(rotary_power_w(0.0, -100.0, rw, "clip")) == 0.0
