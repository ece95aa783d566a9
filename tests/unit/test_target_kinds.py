"""The aircraft-like target kinds: patrol, loiter and multirotor (planner/target_flight.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.keys import SettingsError, build
from planner.target_flight import G_M_S2, turn_radius_m
from planner.targets import TargetSpec, TargetTrajectory

DT = 0.005
RECT = ((300.0, 0.0), (300.0, 200.0), (0.0, 200.0), (0.0, 0.0))


def _sample(spec: TargetSpec, t_end_s: float, dt: float = DT):
    t = np.arange(0.0, t_end_s, dt)
    traj = TargetTrajectory(spec, t_end_s)
    return t, traj.position_m(t), traj.velocity_m_s(t)


def _lateral_m_s2(vel: np.ndarray, dt: float) -> np.ndarray:
    """Horizontal acceleration across the track, from the sampled velocities."""
    acc = np.diff(vel[:, :2], axis=0) / dt
    v_mid = 0.5 * (vel[1:, :2] + vel[:-1, :2])
    speed = np.linalg.norm(v_mid, axis=1)
    cross = acc[:, 0] * v_mid[:, 1] - acc[:, 1] * v_mid[:, 0]
    return np.abs(cross) / np.maximum(speed, 1e-9)


def _continuity(t, pos, vel, accel_bound_m_s2):
    step = np.linalg.norm(np.diff(pos, axis=0), axis=1)
    top = np.linalg.norm(vel, axis=1).max()
    assert step.max() <= top * DT * (1 + 1e-6) + 1e-9, "position jumps"
    dv = np.linalg.norm(np.diff(vel, axis=0), axis=1)
    assert dv.max() <= accel_bound_m_s2 * DT * (1 + 1e-6) + 1e-9, "velocity jumps"
    # the published velocity is the derivative of the position
    fd = np.diff(pos, axis=0) / DT
    assert np.abs(fd - 0.5 * (vel[1:] + vel[:-1])).max() < 0.02


# -- patrol -----------------------------------------------------------------------------

def test_patrol_turns_at_the_bank_limit_and_never_beyond():
    spec = TargetSpec(kind="patrol", speed_m_s=14.0, waypoints=RECT, loop=True,
                      bank_max_deg=30.0)
    t, pos, vel = _sample(spec, 150.0)
    limit = G_M_S2 * math.tan(math.radians(30.0))
    lateral = _lateral_m_s2(vel, DT)
    assert lateral.max() <= limit * (1 + 1e-6)
    assert lateral.max() >= 0.99 * limit  # the corners are flown AT the limit
    turning = lateral > 0.5 * limit  # a sample across an arc's end sees part of the turn
    radius = (14.0 ** 2) / lateral[turning]
    assert np.median(radius) == pytest.approx(turn_radius_m(14.0, 30.0), rel=1e-4)
    # every corner a left turn; 150 s is more than two laps of 8 quarter turns
    heading = np.unwrap(np.arctan2(vel[:, 0], vel[:, 1]))
    assert np.all(np.diff(heading) <= 1e-12)
    assert heading[0] - heading[-1] >= 4 * math.pi - 1e-6
    _continuity(t, pos, vel, limit)


def test_patrol_passes_inside_each_corner_by_the_fillet():
    spec = TargetSpec(kind="patrol", speed_m_s=14.0, waypoints=RECT, loop=True)
    _, pos, _ = _sample(spec, 80.0)
    radius = turn_radius_m(14.0, 30.0)
    corner = np.array([300.0, 0.0])
    closest = np.linalg.norm(pos[:, :2] - corner, axis=1).min()
    # a quarter-circle fillet of radius R misses the corner by R (sqrt 2 - 1)
    assert closest == pytest.approx(radius * (math.sqrt(2) - 1), rel=1e-3)


def test_patrol_speed_and_altitude_schedule():
    wps = ((400.0, 0.0, 100.0), (400.0, 300.0, 112.0), (0.0, 300.0, 112.0), (0.0, 0.0, 100.0))
    spec = TargetSpec(kind="patrol", speed_m_s=14.0, waypoints=wps, loop=True,
                      leg_speeds_m_s=(14.0, 12.0, 16.0, 14.0), accel_max_m_s2=0.8,
                      climb_rate_max_m_s=1.5)
    t, pos, vel = _sample(spec, 140.0)
    speed = np.linalg.norm(vel[:, :2], axis=1)
    along = np.abs(np.diff(speed)) / DT
    assert along.max() <= 0.8 * (1 + 1e-6)
    assert speed.min() == pytest.approx(12.0, abs=1e-6)
    assert speed.max() == pytest.approx(16.0, abs=1e-6)
    climb = vel[:, 2]
    assert np.abs(climb).max() <= 1.5 + 1e-9
    assert np.abs(climb).max() == pytest.approx(1.5, abs=1e-6)  # the climb reaches its limit
    assert np.abs(np.diff(climb)).max() / DT <= 0.8 * (1 + 1e-6)
    # the end of the leg to the second waypoint, before its corner: 12 m/s and 112 m
    end = 300.0 - turn_radius_m(12.0, 30.0)
    near = (np.abs(pos[:, 0] - 400.0) < 1e-6) & (pos[:, 1] > end - 60.0) & (pos[:, 1] < end)
    assert near.sum() > 100
    assert np.allclose(speed[near], 12.0, atol=1e-6)
    assert np.allclose(pos[near, 2], 112.0, atol=0.05)
    limit = G_M_S2 * math.tan(math.radians(30.0))
    assert _lateral_m_s2(vel, DT).max() <= limit * (1 + 1e-6)


def test_a_patrol_that_does_not_loop_flies_on_straight():
    spec = TargetSpec(kind="patrol", speed_m_s=14.0, waypoints=((200.0, 0.0), (200.0, 200.0)))
    traj = TargetTrajectory(spec, 60.0)
    late = traj.velocity_m_s(np.array([40.0, 55.0]))
    assert np.allclose(late, [[0.0, 14.0, 0.0], [0.0, 14.0, 0.0]], atol=1e-9)
    assert traj.position_m(55.0)[0] == pytest.approx(200.0)


# -- loiter ----------------------------------------------------------------------------

@pytest.mark.parametrize("direction, sign", [("clockwise", -1.0), ("counter-clockwise", 1.0)])
def test_loiter_joins_its_circle_smoothly_in_its_direction(direction, sign):
    spec = TargetSpec(kind="loiter", speed_m_s=14.0, heading_deg=90.0, loiter_center_x_m=150.0,
                      loiter_center_y_m=90.0, loiter_radius_m=60.0, loiter_direction=direction)
    t, pos, vel = _sample(spec, 120.0)
    rel = pos[:, :2] - np.array([150.0, 90.0])
    dist = np.linalg.norm(rel, axis=1)
    assert dist[0] > 150.0
    assert np.abs(dist[t > 60.0] - 60.0).max() < 0.2
    spin = rel[:, 0] * vel[:, 1] - rel[:, 1] * vel[:, 0]  # > 0: counter-clockwise
    assert np.all(np.sign(spin[t > 60.0]) == sign)
    limit = G_M_S2 * math.tan(math.radians(spec.bank_max_deg))
    assert _lateral_m_s2(vel, DT).max() <= limit * (1 + 1e-6)
    assert np.allclose(np.linalg.norm(vel, axis=1), 14.0)
    _continuity(t, pos, vel, limit)


# -- multirotor ------------------------------------------------------------------------

def test_multirotor_stops_hovers_turns_on_the_spot_and_goes():
    spec = TargetSpec(kind="multirotor", speed_m_s=12.0, accel_max_m_s2=2.5, pause_s=4.0,
                      yaw_rate_deg_s=60.0, loop=True,
                      waypoints=((150.0, 0.0), (150.0, 100.0), (0.0, 100.0), (0.0, 0.0)))
    t, pos, vel = _sample(spec, 80.0)
    speed = np.linalg.norm(vel, axis=1)
    assert speed.max() == pytest.approx(12.0)
    assert np.abs(np.diff(speed)).max() / DT <= 2.5 * (1 + 1e-6)
    # accelerating and braking AT the limit
    slope = np.diff(speed) / DT
    assert slope.max() == pytest.approx(2.5, rel=1e-6)
    assert slope.min() == pytest.approx(-2.5, rel=1e-6)
    # hovers: at rest exactly on each waypoint for 4 s plus a 90 degree yaw at 60 deg/s
    still = speed < 1e-9
    starts = np.flatnonzero(~still[:-1] & still[1:]) + 1
    ends = np.flatnonzero(still[:-1] & ~still[1:])
    spans = [(t[a], t[b]) for a, b in zip(starts, ends[ends > starts[0]], strict=False)]
    assert spans, "the multirotor never stopped"
    for t0, t1 in spans:
        assert t1 - t0 == pytest.approx(4.0 + 90.0 / 60.0, abs=2 * DT)
        here = pos[(t >= t0) & (t <= t1)]
        assert np.ptp(here, axis=0).max() < 1e-9
    first = pos[(t >= spans[0][0]) & (t <= spans[0][1])][0]
    assert np.allclose(first, [150.0, 0.0, 100.0], atol=1e-6)
    _continuity(t, pos, vel, 2.5)


def test_multirotor_climb_rate_caps_the_leg_speed():
    spec = TargetSpec(kind="multirotor", speed_m_s=10.0, accel_max_m_s2=2.0,
                      climb_rate_max_m_s=1.0, waypoints=((40.0, 0.0, 130.0),))
    t, _, vel = _sample(spec, 60.0)
    assert vel[:, 2].max() == pytest.approx(1.0, rel=1e-6)
    traj = TargetTrajectory(spec, 60.0)
    assert np.allclose(traj.position_m(59.0), [40.0, 0.0, 130.0])  # stays at the last one


# -- determinism, extension, errors -----------------------------------------------------

@pytest.mark.parametrize("spec", [
    TargetSpec(kind="patrol", speed_m_s=14.0, waypoints=RECT, loop=True),
    TargetSpec(kind="loiter", speed_m_s=14.0),
    TargetSpec(kind="multirotor", speed_m_s=8.0, waypoints=RECT, loop=True, pause_s=1.0)])
def test_same_spec_same_motion_and_queries_past_the_duration_extend_it(spec):
    t = np.linspace(0.0, 50.0, 997)
    a, b = TargetTrajectory(spec, 20.0), TargetTrajectory(spec, 20.0)
    assert np.array_equal(a.position_m(t), b.position_m(t))
    assert np.array_equal(a.velocity_m_s(t), b.velocity_m_s(t))
    longer = TargetTrajectory(spec, 200.0)
    assert np.allclose(a.position_m(t), longer.position_m(t), atol=1e-9)


@pytest.mark.parametrize("table, key, words", [
    ({"kind": "patrol", "waypoints": [[300, 0]], "loop": True}, "target.waypoints",
     "at least 2"),
    ({"kind": "patrol", "waypoints": [[60, 0], [60, 60], [0, 60], [0, 0]], "loop": True,
      "speed_m_s": 14}, "target.waypoints", "too short for its turns"),
    ({"kind": "patrol", "waypoints": [[300, 0], [0, 1]], "speed_m_s": 14},
     "target.waypoints", "too sharp"),
    ({"kind": "patrol", "waypoints": [[0, 0], [100, 0]]}, "target.waypoints", "zero length"),
    ({"kind": "patrol", "waypoints": [[300, 0], [300, 300]], "leg_speeds_m_s": [14]},
     "target.leg_speeds_m_s", "one speed per waypoint"),
    ({"kind": "patrol", "waypoints": [[300, 0]], "leg_speeds_m_s": [0]},
     "target.leg_speeds_m_s", "[0] must be > 0"),
    ({"kind": "loiter", "speed_m_s": 0}, "target.speed_m_s", "> 0 for a loiter"),
    ({"kind": "loiter", "speed_m_s": 14, "loiter_radius_m": 20}, "target.loiter_radius_m",
     "tighter than a 30 deg bank"),
    ({"kind": "loiter", "loiter_direction": "left"}, "target.loiter_direction", "one of"),
    ({"bank_max_deg": 80}, "target.bank_max_deg", "<= 75"),
    ({"bank_max_deg": 0}, "target.bank_max_deg", "> 0"),
    ({"accel_max_m_s2": -1}, "target.accel_max_m_s2", "> 0"),
    ({"kind": "multirotor"}, "target.waypoints", "at least 1"),
    ({"kind": "multirotor", "waypoints": [[0, 0]]}, "target.waypoints", "zero length"),
    ({"track_source": "adsb"}, "target.track_source", "cooperative, remote-id"),
    ({"remote_id_horizontal_accuracy_m": 5}, "target.remote_id_horizontal_accuracy_m",
     "one of 1, 3, 10, 30"),
    ({"remote_id_speed_accuracy_m_s": 2}, "target.remote_id_speed_accuracy_m_s", "one of"),
    ({"cooperative_sigma_m": -0.5}, "target.cooperative_sigma_m", "in 0..100"),
])
def test_bad_values_fail_with_one_line_naming_the_key(table, key, words):
    with pytest.raises(SettingsError) as err:
        build(TargetSpec, table, "target")
    text = str(err.value)
    assert text.startswith(f"{key}: ") and "\n" not in text
    assert words in text
