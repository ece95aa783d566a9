"""Manoeuvring targets: the reachable-set bound, the robust bands, stop-and-go
waypoints and the manoeuvre-* built-ins (planner/reachable.py, docs/manoeuvres.md)."""

from __future__ import annotations

import dataclasses
import tomllib
from importlib import resources

import numpy as np
import pytest

from planner.contingency import (
    BRANCH_COUNT,
    BRANCH_REACH,
    HOVER_SET_OFF_LEAD_S,
    HOVER_TURNS_DEG,
    MANOEUVRE_HOLD_SLOTS,
    MOVING_TURNS_DEG,
    ManoeuvreDetector,
    branch_targets,
    longest_chord_m,
    recovery_displacement_m,
    shared_slots,
    stop_displacement_m,
)
from planner.mission import run_mission
from planner.problem import EDGE, SubProblem
from planner.reachable import (
    BAND_SHARE,
    TARGET_TYPES,
    TargetLimits,
    reach_margin_m,
    reach_radius_m,
    simulate_target,
    trail_band,
)
from planner.settings import (
    PlannerSettings,
    RobustBand,
    SettingsError,
    VehicleModel,
    file_key,
    from_mapping,
)
from planner.slotscore import band_margin_m
from planner.subproblem_data import Linearisation
from planner.targets import TargetSpec, TargetTrajectory
from planner.types import TargetForecast
from service.research.manoeuvre_report import band_figures
from service.scenario_files import builtin_names, load_scenario

MANOEUVRES = ("manoeuvre-corners", "manoeuvre-stop-go", "manoeuvre-reverse")


@pytest.mark.parametrize("kind", sorted(TARGET_TYPES))
def test_reach_disc_holds_every_admissible_motion(kind: str) -> None:
    """Random bang-bang and smooth accelerations within the limits never leave the disc
    about the constant-velocity extrapolation."""
    limits = TARGET_TYPES[kind]
    rng = np.random.default_rng(4)
    dt, steps = 0.05, 120  # 6 s
    tau = dt * np.arange(steps + 1)
    v0 = np.array([11.0, 0.0]) if limits.speed_max_m_s >= 11.0 else np.array([8.0, 0.0])
    worst = 0.0
    for trial in range(200):
        if trial % 2:
            accel = rng.normal(size=(steps, 2)) * limits.accel_max_m_s2 * 3.0  # clipped
        else:  # one direction held: the extreme of the bound
            direction = rng.normal(size=2)
            accel = np.tile(direction / np.linalg.norm(direction) * 1e3, (steps, 1))
        path = simulate_target(np.zeros(2), v0, accel, dt, limits)
        deviation = np.linalg.norm(path - tau[:, None] * v0[None, :], axis=1)
        radius = reach_radius_m(tau, float(np.linalg.norm(v0)), limits)
        assert np.all(deviation <= radius + 1e-9)
        worst = max(worst, float(np.max(deviation / np.maximum(radius, 1e-9))))
    assert worst > 0.5  # the bound is not vacuous: some motions come close to it


def test_reach_radius_is_the_smaller_of_the_two_bounds() -> None:
    limits = TargetLimits(0.0, 12.0, 4.0)
    r = reach_radius_m(np.array([0.0, 1.0, 20.0]), 10.0, limits)
    assert r[0] == 0.0
    assert r[1] == pytest.approx(2.0)  # a tau^2 / 2
    assert r[2] == pytest.approx(22.0 * 20.0)  # (|v| + v_max) tau
    with pytest.raises(SettingsError):
        TargetLimits(5.0, 4.0, 1.0)


def _straight_forecast(steps: int, slot_s: float, speed: float, sigma: float = 0.0):
    t = slot_s * np.arange(1, steps + 1)
    pos = np.column_stack([speed * t, np.zeros(steps), np.full(steps, 100.0)])
    return TargetForecast(t_s=t, position_m=pos, sigma_m=np.full(steps, sigma))


def test_default_band_is_todays() -> None:
    """robust_band defaults to off and the margin is the sigma margin, capped as before."""
    st = PlannerSettings()
    assert st.robust_band is RobustBand.OFF
    fc = _straight_forecast(st.horizon, st.slot_s, 9.0, sigma=np.nan)
    fc = dataclasses.replace(fc, sigma_m=np.linspace(0.0, 30.0, st.horizon))
    old = np.minimum(np.minimum(st.margin_sigmas * fc.sigma_m, st.margin_max_m),
                     0.45 * (st.d_max_m - st.d_min_m))
    np.testing.assert_array_equal(band_margin_m(st, fc), old)
    assert np.all(reach_margin_m(st, fc) == 0.0)


def test_reach_band_keeps_every_target_in_the_disc_inside_the_band() -> None:
    st = PlannerSettings(d_min_m=8.0, d_max_m=30.0, horizon=40, robust_band="reach",
                         robust_lead_s=2.0, target_accel_max_m_s2=5.0)
    fc = _straight_forecast(st.horizon, st.slot_s, 11.0)
    margin = band_margin_m(st, fc)
    lead = st.slot_s * np.arange(1, st.horizon + 1)
    radius = reach_radius_m(lead, 11.0, TARGET_TYPES["rotary-wing"])
    near = lead <= 2.0 + 1e-9
    np.testing.assert_allclose(margin[near], np.minimum(radius[near], 0.45 * 22.0))
    assert np.all(margin[~near] == 0.0)  # relaxed beyond the lead (sigma 0 here)
    rng = np.random.default_rng(1)
    for k in np.nonzero(near & (radius <= 0.45 * 22.0))[0]:
        b = fc.position_m[k]
        for _ in range(50):  # a monitor point inside the tightened band ...
            d = rng.uniform(st.d_min_m + margin[k], st.d_max_m - margin[k])
            u = rng.normal(size=3)
            q = b + d * u / np.linalg.norm(u)
            for _ in range(20):  # ... is inside the band of every target in the disc
                w = rng.normal(size=3)
                b2 = b + rng.uniform(0, radius[k]) * w / np.linalg.norm(w)
                assert st.d_min_m - 1e-9 <= np.linalg.norm(q - b2) <= st.d_max_m + 1e-9


def test_trail_discs_lie_inside_the_band_behind_the_target() -> None:
    st = PlannerSettings(d_min_m=10.0, d_max_m=40.0, horizon=30, robust_band="trail",
                         robust_lead_s=3.0)
    fc = _straight_forecast(st.horizon, st.slot_s, 12.0)
    centre, active, radius, trail = trail_band(st, fc.position_m)
    assert radius == pytest.approx(BAND_SHARE * 30.0) and trail == pytest.approx(25.0)
    assert active.sum() == 15 and np.all(active[:15])
    rng = np.random.default_rng(2)
    for k in np.nonzero(active)[0]:
        assert centre[k, 0] == pytest.approx(fc.position_m[k, 0] - trail)  # behind (east)
        for _ in range(200):
            w = rng.normal(size=3)
            q = centre[k] + rng.uniform(0, radius) * w / np.linalg.norm(w)
            assert st.d_min_m <= np.linalg.norm(q - fc.position_m[k]) <= st.d_max_m
    np.testing.assert_array_equal(centre[~active], fc.position_m[~active])
    hover = np.tile([5.0, 5.0, 100.0], (st.horizon, 1))  # no heading: ordinary band
    _, active_hover, _, _ = trail_band(st, hover)
    assert not active_hover.any()


def test_trail_sets_the_program_band() -> None:
    st = PlannerSettings(d_min_m=8.0, d_max_m=30.0, horizon=20, robust_band="trail",
                         robust_lead_s=1.0, grid="uniform")  # the band per slot, as read below
    sub = SubProblem(st, VehicleModel(), horizon=20)
    fc = _straight_forecast(20, st.slot_s, 11.0)
    q0, v0 = np.array([-20.0, 0.0, 102.0]), np.array([11.0, 0.0, 0.0])
    ref = np.vstack([q0, fc.position_m + np.array([-20.0, 0.0, 2.0])])
    lin = Linearisation(q0=q0, v0=v0, battery_above_reserve_j=1e5, target_m=fc.position_m,
                        margin_m=np.zeros(20), ref_position_m=ref,
                        ref_velocity_m_s=np.tile(v0, (21, 1)),
                        ref_accel_m_s2=np.zeros((20, 3)), solar_slope_w_m=0.0,
                        solar_intercept_w=0.0)
    sub.set_linearisation(lin)
    centre, active, radius, _ = trail_band(st, fc.position_m - q0)
    assert active.sum() == 5
    np.testing.assert_allclose(sub.B.value[:5], centre[:5])
    np.testing.assert_allclose(sub.dmax.value[:5], radius - EDGE)
    np.testing.assert_allclose(sub.dmax.value[5:], st.d_max_m - EDGE)
    np.testing.assert_allclose(sub.B.value[5:], (fc.position_m - q0)[5:])


def test_robust_settings_are_checked() -> None:
    with pytest.raises(SettingsError, match="planner.robust_band"):
        from_mapping(PlannerSettings, {"robust_band": "maybe"}, "planner")
    with pytest.raises(SettingsError, match="robust_lead_s"):
        PlannerSettings(robust_lead_s=0.0)
    with pytest.raises(SettingsError, match="target_accel_max_m_s2"):
        PlannerSettings(target_accel_max_m_s2=-1.0)
    assert from_mapping(PlannerSettings, {"robust_band": "trail"}, "planner").robust_band \
        is RobustBand.TRAIL


def test_waypoint_pause_is_stop_and_go() -> None:
    spec = TargetSpec(kind="waypoints", speed_m_s=10.0, waypoints=((20.0, 0.0), (20.0, 20.0)),
                      pause_s=1.5)
    traj = TargetTrajectory(spec, 10.0)
    t = np.arange(0.0, 6.0, 0.05)
    pos = traj.position_m(t)
    at_corner = np.all(np.abs(pos[:, :2] - [20.0, 0.0]) < 1e-9, axis=1)
    assert t[at_corner][0] == pytest.approx(2.0)
    assert t[at_corner][-1] == pytest.approx(3.5)  # hovered pause_s
    np.testing.assert_allclose(traj.position_m(5.5)[:2], [20.0, 20.0])
    assert np.max(np.linalg.norm(np.diff(pos[:, :2], axis=0), axis=1)) <= 10.0 * 0.05 + 1e-9
    with pytest.raises(SettingsError, match="pause_s"):
        TargetSpec(kind="waypoints", waypoints=((1.0, 0.0),), pause_s=-1.0)


@pytest.mark.parametrize("name", MANOEUVRES)
def test_manoeuvre_builtins(name: str) -> None:
    assert name in builtin_names()
    sc = load_scenario(name)
    assert sc.target.kind == "waypoints" and 10.0 <= sc.target.speed_m_s <= 12.0
    assert (sc.planner.d_min_m, sc.planner.d_max_m) in ((8.0, 30.0), (10.0, 40.0))
    assert sc.forecast.kind.value == "imm"
    text = (resources.files("service.scenarios") / f"{name}.toml").read_text()
    data = tomllib.loads(text)
    for section, cls in (("planner", PlannerSettings), ("target", TargetSpec)):
        keys = {file_key(f.name) for f in dataclasses.fields(cls)}
        assert keys == set(data[section]), section  # every key listed
    # the path has corners of 90 degrees or sharper
    pts = np.array([[sc.target.start_x_m, sc.target.start_y_m]]
                   + [list(w[:2]) for w in sc.target.waypoints])
    legs = np.diff(pts, axis=0)
    cos = np.sum(legs[1:] * legs[:-1], axis=1) / np.prod(
        np.linalg.norm(legs[1:], axis=1) * np.linalg.norm(legs[:-1], axis=1))
    assert np.all(cos <= 1e-9)


def test_band_figures() -> None:
    target = np.zeros((4, 3))
    pos = np.array([[9.0, 0, 0], [10.0, 0, 0], [45.0, 0, 0], [5.0, 0, 0]])
    fig = band_figures(pos, target, 8.0, 30.0)
    assert fig["in_band"] == pytest.approx(1 / 3)
    assert fig["worst_m"] == 45.0 and fig["closest_m"] == 5.0
    assert fig["worst_over_d_max"] == pytest.approx(1.5)


def test_trail_mission_short() -> None:
    """A few seconds of the corners built-in with the trail band: it plans every slot
    and the monitor stays in the band before the first corner."""
    sc = load_scenario("manoeuvre-corners")
    sc = dataclasses.replace(sc, duration_s=3.0,
                             planner=dataclasses.replace(sc.planner, horizon=30,
                                                         robust_band="trail",
                                                         robust_lead_s=3.0))
    log = run_mission(sc)
    fig = band_figures(log.position_m, log.target_m, sc.planner.d_min_m, sc.planner.d_max_m)
    assert fig["in_band"] == 1.0
    assert all(np.all(np.isfinite(r.plan.position_m)) for r in log.results)


# ---- contingency MPC (planner/contingency.py) ----------------------------------------

def test_recovery_displacement_formula_and_chord() -> None:
    # 90 degrees at 11 m/s: dv = 11 sqrt(2), dv^2 / (2 a) = 242 / 8
    assert recovery_displacement_m(90.0, 11.0, 4.0) == pytest.approx(30.25)
    assert recovery_displacement_m(180.0, 12.0, 4.0, 0.5) == pytest.approx(12.0 + 72.0)
    assert recovery_displacement_m(0.0, 12.0, 4.0, 0.5) == pytest.approx(0.0)
    assert stop_displacement_m(10.0, 4.0, 0.2) == pytest.approx(2.0 + 12.5)
    assert longest_chord_m(8.0, 30.0) == pytest.approx(2.0 * np.sqrt(900.0 - 64.0))
    assert longest_chord_m(10.0, 40.0, 48.0) == pytest.approx(2.0 * np.sqrt(48.0**2 - 100.0))


@pytest.mark.parametrize("turn_deg", [90.0, 135.0, 180.0])
def test_recovery_displacement_is_a_lower_bound(turn_deg: float) -> None:
    """Whatever a monitor with |a| <= a_max does after the turn, its position relative
    to the target moves at least the bound along dv before that relative velocity is
    cancelled; the straight braking attains it."""
    speed, a_max, dt = 11.0, 4.0, 0.01
    v_before = np.array([speed, 0.0])
    v_after = speed * np.array([np.cos(np.radians(turn_deg)), np.sin(np.radians(turn_deg))])
    dv = v_before - v_after  # the monitor's velocity relative to the turned target
    u = dv / np.linalg.norm(dv)
    bound = recovery_displacement_m(turn_deg, speed, a_max)
    rng = np.random.default_rng(5)
    attained = []
    for trial in range(60):
        rel_v, rel_p = dv.copy(), np.zeros(2)
        brake = trial == 0
        for _ in range(4000):
            if rel_v @ u <= 0.0:
                break
            a = -u * a_max if brake else rng.normal(size=2)
            a = a * min(1.0, a_max / max(np.linalg.norm(a), 1e-12))
            if not brake and rng.random() < 0.5:
                a = -u * a_max * rng.uniform(0.5, 1.0) + 0.1 * a
                a = a * min(1.0, a_max / max(np.linalg.norm(a), 1e-12))
            rel_p = rel_p + rel_v * dt + 0.5 * a * dt**2
            rel_v = rel_v + a * dt
        else:
            continue
        attained.append(float(rel_p @ u))
    assert attained and min(attained) >= bound - 0.2
    assert attained[0] == pytest.approx(bound, abs=0.2)  # the straight braking


def test_branch_targets_turn_stop_and_hover() -> None:
    slot = 0.2
    fc = _straight_forecast(30, slot, 11.0)
    out, v = branch_targets(fc.position_m, slot, 10)
    assert out.shape == (BRANCH_COUNT, 10, 3)
    np.testing.assert_allclose(v, [11.0, 0.0])
    tau = slot * np.arange(1, 11)
    for j, deg in enumerate(MOVING_TURNS_DEG):
        step = out[j, :, :2]  # p0 is the origin
        np.testing.assert_allclose(np.linalg.norm(step, axis=1), 11.0 * tau)
        heading = np.degrees(np.arctan2(step[:, 1], step[:, 0]))
        np.testing.assert_allclose(np.cos(np.radians(heading - deg)), 1.0, atol=1e-9)
    np.testing.assert_allclose(out[len(MOVING_TURNS_DEG), :, :2], 0.0, atol=1e-9)  # stops
    np.testing.assert_allclose(out[:, :, 2], 100.0)
    hover = np.tile([5.0, 5.0, 100.0], (30, 1))
    out_h, v_h = branch_targets(hover, slot, 10, last_velocity_m_s=np.array([0.0, 10.0]))
    assert np.linalg.norm(v_h) == pytest.approx(0.0)
    for j, deg in enumerate(HOVER_TURNS_DEG):  # sets off at the last speed seen,
        step = out_h[j, -1, :2] - [5.0, 5.0]  # HOVER_SET_OFF_LEAD_S into its set-off
        assert np.linalg.norm(step) == pytest.approx(10.0 * (2.0 + HOVER_SET_OFF_LEAD_S))
        assert np.arctan2(step[1], step[0]) == pytest.approx(
            np.arctan2(np.sin(np.radians(90.0 + deg)), np.cos(np.radians(90.0 + deg))),
            abs=1e-9)
    now, _ = branch_targets(hover, slot, 10, last_velocity_m_s=np.array([0.0, 10.0]),
                            hover_lead_s=0.0)
    np.testing.assert_allclose(np.linalg.norm(now[:, -1, :2] - [5.0, 5.0], axis=1), 20.0)
    moving, _ = branch_targets(fc.position_m, slot, 10, hover_lead_s=5.0)
    np.testing.assert_allclose(moving, out)  # a moving target's branches start now


def _contingency_lin(st: PlannerSettings, fc: TargetForecast, q0: np.ndarray,
                     v0: np.ndarray) -> Linearisation:
    L = st.horizon
    t = st.slot_s * np.arange(L + 1)
    ref = q0 + t[:, None] * v0
    return Linearisation(q0=q0, v0=v0, battery_above_reserve_j=1e5, target_m=fc.position_m,
                         margin_m=np.zeros(L), ref_position_m=ref,
                         ref_velocity_m_s=np.tile(v0, (L + 1, 1)),
                         ref_accel_m_s2=np.zeros((L, 3)), solar_slope_w_m=0.0,
                         solar_intercept_w=0.0)


def test_contingency_branches_start_from_the_main_plan() -> None:
    """Each branch starts where the main plan is after the shared slots (so it flies
    the main plan's first accelerations), keeps its dynamics and the band about its
    own target path; the targets are the turned / stopped extrapolations."""
    st = PlannerSettings(d_min_m=10.0, d_max_m=40.0, horizon=25, robust_band="contingency",
                         robust_lead_s=3.0, time_budget_s=0)
    sub = SubProblem(st, VehicleModel(), horizon=25)
    br = sub.branches
    assert br is not None and br.H == 15 and br.n_shared == shared_slots(st, 15)
    assert br.lead_slots[-1] >= br.H and len(br.lead_slots) == br.n_shared + br.n_coarse
    fc = _straight_forecast(25, st.slot_s, 10.0)
    q0, v0 = np.array([-25.0, -8.0, 104.0]), np.array([10.0, 0.0, 0.0])
    out = sub.solve(_contingency_lin(st, fc, q0, v0))
    assert out.ok
    main_q = sub._direct.value(sub.Q)
    main_v = sub._direct.value(sub.V)
    n_s, dtc = br.n_shared, br.dtc
    for j, b in enumerate(br.branches):
        a, v, q = (sub._direct.value(x) for x in (b.A, b.V, b.Q))
        v_prev = np.vstack([main_v[n_s - 1], v[:-1]])
        q_prev = np.vstack([main_q[n_s - 1], q[:-1]])
        np.testing.assert_allclose(v, v_prev + dtc * a, atol=1e-6)
        np.testing.assert_allclose(q, q_prev + dtc * v_prev + 0.5 * dtc**2 * a, atol=1e-6)
        assert np.all(np.linalg.norm(a, axis=1) <= 4.0 + 1e-6)
        # the band about the branch's own target (slack counted)
        pos = np.vstack([main_q[:n_s], q]) + q0
        dist = np.linalg.norm(pos - br.targets_m[j], axis=1)
        over, under = sub._direct.value(b.s), sub._direct.value(b.s_lo)
        assert np.all(over >= -1e-7) and np.all(under >= -1e-7)
        assert np.all(dist <= BRANCH_REACH * st.d_max_m + over + 1e-4)
        assert np.all(dist >= st.d_min_m - under - 1e-4)
    # branch 0: the target turned left (north) at its speed
    p0 = fc.position_m[0, :2] - np.array([10.0, 0.0]) * st.slot_s
    lead = st.slot_s * br.lead_slots
    np.testing.assert_allclose(br.targets_m[0, :, :2], p0 + lead[:, None] * [0.0, 10.0],
                               atol=1e-9)
    assert br._ref_accel.shape == (BRANCH_COUNT, br.n_coarse, 3)


def test_off_has_no_branches() -> None:
    sub = SubProblem(PlannerSettings(horizon=10), VehicleModel(), horizon=10)
    assert sub.branches is None
    assert from_mapping(PlannerSettings, {"robust_band": "contingency"},
                        "planner").robust_band is RobustBand.CONTINGENCY


def test_manoeuvre_detector_flags_a_turn_for_the_hold() -> None:
    slot = 0.2
    det = ManoeuvreDetector(slot)
    straight = _straight_forecast(10, slot, 11.0).position_m
    assert not det.update(straight) and not det.update(straight + [2.2, 0.0, 0.0])
    t = slot * np.arange(1, 11)
    north = np.column_stack([np.full(10, 4.4), 11.0 * t, np.full(10, 100.0)])
    flags = [det.update(north + [0.0, 2.2 * i, 0.0]) for i in range(MANOEUVRE_HOLD_SLOTS + 2)]
    assert flags == [True] * MANOEUVRE_HOLD_SLOTS + [False, False]
    det.reset()
    assert not det.update(north)


def _one_corner(band: str):
    """A target at 11 m/s that turns 90 degrees left after 40 m without warning (the
    IMM forecast), band 8-30 m, L = 30, 9 s, no deadline (the same plans on any load)."""
    sc = load_scenario("manoeuvre-corners")
    target = dataclasses.replace(sc.target, waypoints=((40.0, 0.0), (40.0, 200.0)))
    planner = dataclasses.replace(sc.planner, horizon=30, robust_band=band,
                                  robust_lead_s=4.0, time_budget_s=None)
    sc = dataclasses.replace(sc, planner=planner, target=target, duration_s=9.0)
    log = run_mission(sc)
    return band_figures(log.position_m, log.target_m, 8.0, 30.0)


def test_contingency_recovers_from_an_unannounced_corner() -> None:
    """With the branches the monitor is where it can recover when the target turns:
    it never gets further than 1.2 d_max (off: see the slow test below)."""
    fig = _one_corner("contingency")
    assert fig["worst_over_d_max"] <= 1.2
    assert fig["closest_m"] >= 8.0 - 1e-6


@pytest.mark.slow
def test_off_loses_the_unannounced_corner() -> None:
    """The same corner with the band about the mean forecast: measured 51 m (1.7 d_max)
    on 2026-12-16; the contingency test's bound is not met without the branches."""
    assert _one_corner("off")["worst_over_d_max"] > 1.2


def test_contingency_planner_steps_late_and_resets() -> None:
    """The daemon's use: steps whose plan arrives late (shift > 1) and a reset."""
    from planner.mpc import MpcPlanner
    from planner.types import MonitorState

    st = PlannerSettings(d_min_m=8.0, d_max_m=30.0, horizon=20, robust_band="contingency",
                         robust_lead_s=2.0, time_budget_s=0)
    planner = MpcPlanner(st, VehicleModel())
    assert planner.detector is not None
    fc = _straight_forecast(20, st.slot_s, 11.0)
    q0, v0 = np.array([-20.0, -4.0, 102.0]), np.array([11.0, 0.0, 0.0])
    first = planner.step(MonitorState(0.0, q0, v0, 1e5), fc)
    assert first.ok and planner.sub.branches._ref_accel is not None
    late = planner.step(MonitorState(0.6, q0 + 3 * st.slot_s * v0, v0, 1e5),
                        dataclasses.replace(fc, position_m=fc.position_m + [6.6, 0.0, 0.0]),
                        shift=3)
    assert late.ok and np.all(np.isfinite(late.plan.position_m))
    planner.reset()
    assert planner.sub.branches._ref_accel is None


def test_seed_spread_verdict_needs_every_seed(monkeypatch) -> None:
    """The bar's verdict of ``--seeds`` is computed from the per-seed rows: one seed
    under 98 % in band, or one beyond 1.2 d_max, and it is "not met"."""
    from service.research import manoeuvre_report as report

    def rows_of(values):
        it = iter(values)

        def fake_fly(scenario):
            in_band, worst = next(it)
            return {"in_band": in_band, "worst_over_d_max": worst, "closest_m": 12.0,
                    "energy_J": 100.0, "disguise_m2": 10.0}
        return fake_fly

    monkeypatch.setattr(report, "fly", rows_of([(0.99, 1.0), (1.0, 1.1)]))
    good = report.seed_spread("manoeuvre-stop-go", 2)
    assert good["bar"] == "met" and good["in_band_min"] == 0.99
    monkeypatch.setattr(report, "fly", rows_of([(0.99, 1.0), (0.97, 1.1)]))
    assert report.seed_spread("manoeuvre-stop-go", 2)["bar"] == "not met"
    monkeypatch.setattr(report, "fly", rows_of([(0.99, 1.0), (1.0, 1.21)]))
    row = report.seed_spread("manoeuvre-stop-go", 2)
    assert row["bar"] == "not met" and "99.0, 100.0" in report.seed_markdown(row)


def test_seed_spread_counts_failed_slots_and_overrides_the_iterations(monkeypatch) -> None:
    """``--seeds --sca-max-iter N`` flies the built-in with N SCA iterations per slot, and
    each seed's failed or fallback slots are counted from its mission's rows."""
    from service.research import manoeuvre_report as report

    flown = []

    def fake_fly(scenario):
        flown.append(scenario.planner.sca_max_iter)
        k = len(flown)
        return {"in_band": 1.0, "worst_over_d_max": 1.0, "closest_m": 12.0, "energy_J": 1.0,
                "disguise_m2": 1.0, "fallbacks": k, "solver_failed": 10 * k}

    monkeypatch.setattr(report, "fly", fake_fly)
    row = report.seed_spread("manoeuvre-stop-go", 2, sca_max_iter=3)
    assert flown == [3, 3] and row["sca_max_iter"] == 3
    assert row["failed_slots"] == [11, 22] and "| 11, 22 |" in report.seed_markdown(row)
    with pytest.raises(SystemExit):
        report.main(["--sca-max-iter", "3"])  # without --seeds: refused


def test_seed_spread_refuses_a_gentle_scenario() -> None:
    """``--seeds`` with ``--only`` a gentle built-in would print an empty table: refused."""
    from service.research import manoeuvre_report as report

    with pytest.raises(SystemExit) as exc:
        report.main(["--seeds", "2", "--only", "paper-linear"])
    assert exc.value.code == 2
