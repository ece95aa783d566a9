"""planner.predictor: filters, screening of bad observations, noise models."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.predictor import (
    CvKalmanPredictor,
    FilterTuning,
    ImmPredictor,
    PredictorError,
    TargetForecaster,
    UpdateStatus,
    make_predictor,
)
from planner.settings import ForecastSettings, SettingsError
from planner.targets import TargetSpec, TargetTrajectory
from planner.types import TargetObservation

SLOT_S = 0.2


class Circle:
    """A target in a steady coordinated turn (duck-types TargetTrajectory)."""

    def __init__(self, radius_m: float = 60.0, speed_m_s: float = 9.0) -> None:
        self.radius_m = radius_m
        self.rate = speed_m_s / radius_m

    def position_m(self, t_s):
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        p = np.column_stack([self.radius_m * np.sin(self.rate * t),
                             self.radius_m * (1.0 - np.cos(self.rate * t)),
                             np.full(t.shape, 100.0)])
        return p if np.ndim(t_s) else p[0]


def _feed(predictor, trajectory, slots: int, sigma_m: float = 0.5, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    for k in range(slots):
        t = k * SLOT_S
        z = trajectory.position_m(t) + rng.normal(0.0, sigma_m, 3)
        assert predictor.update(TargetObservation(t_s=t, position_m=z, sigma_m=sigma_m)).used


def _obs(t_s, pos=(0.0, 0.0, 100.0), sigma_m=0.5, vel=None):
    return TargetObservation(t_s=t_s, position_m=np.asarray(pos, dtype=float), sigma_m=sigma_m,
                             velocity_m_s=None if vel is None else np.asarray(vel, dtype=float))


@pytest.mark.parametrize("kind", ["cv-kalman", "imm"])
def test_linear_target_small_error_and_growing_sigma(kind):
    traj = TargetTrajectory(TargetSpec(kind="linear", speed_m_s=9.0, heading_deg=90.0), 40.0)
    p = make_predictor(kind)
    _feed(p, traj, 100)
    t_now = 99 * SLOT_S
    fc = p.forecast(t_now, SLOT_S, 25)
    assert fc.position_m.shape == (25, 3) and fc.sigma_m.shape == (25,)
    np.testing.assert_allclose(fc.t_s, t_now + SLOT_S * np.arange(1, 26))
    err = np.linalg.norm(fc.position_m - traj.position_m(fc.t_s), axis=1)
    assert err[0] < 1.5 and err[-1] < 6.0  # 5 s ahead of a 9 m/s target, 0.5 m noise
    assert abs(fc.position_m[-1, 2] - 100.0) < 2.0
    assert fc.sigma_m[-1] > 3 * fc.sigma_m[0]
    _, vel = p.estimate()
    np.testing.assert_allclose(vel[:2], [9.0, 0.0], atol=0.5)


def test_imm_tracks_turning_target_better_than_cv():
    circle = Circle()
    rmse = {}
    for kind in ("cv-kalman", "imm"):
        p = make_predictor(kind)
        rng = np.random.default_rng(4)
        sq = []
        for k in range(250):
            t = k * SLOT_S
            p.update(_obs(t, circle.position_m(t) + rng.normal(0.0, 0.5, 3)))
            if k >= 50:
                fc = p.forecast(t, SLOT_S, 10)
                sq.append(np.sum((fc.position_m - circle.position_m(fc.t_s))[:, :2] ** 2, axis=1))
        rmse[kind] = np.sqrt(np.mean(sq, axis=0))
    # Lead 1 s and 2 s: the turn model must clearly win.
    assert rmse["imm"][4] < 0.8 * rmse["cv-kalman"][4]
    assert rmse["imm"][9] < 0.8 * rmse["cv-kalman"][9]


@pytest.mark.parametrize("kind", ["imm", "cv-kalman", "truth-noise", "growing-noise"])
def test_forecaster_deterministic_for_seed(kind):
    traj = TargetTrajectory(TargetSpec(kind="random", seed=5), 30.0)

    def run(seed):
        f = TargetForecaster(ForecastSettings(kind=kind), traj, seed=seed)
        return [f.forecast(k * SLOT_S, SLOT_S, 20).position_m for k in range(10, 40, 3)]

    a, b, c = run(1), run(1), run(2)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not all(np.array_equal(x, z) for x, z in zip(a, c, strict=True))


def test_noise_models_follow_the_paper():
    traj = TargetTrajectory(TargetSpec(kind="linear"), 30.0)
    perfect = TargetForecaster(ForecastSettings(kind="perfect"), traj, seed=0)
    fc = perfect.forecast(2.0, SLOT_S, 50)
    np.testing.assert_allclose(fc.position_m, traj.position_m(fc.t_s))
    assert np.all(fc.sigma_m == 0)

    sigma = 0.5
    flat = TargetForecaster(ForecastSettings(kind="truth-noise", noise_sigma_m=sigma), traj, 0)
    grow = TargetForecaster(ForecastSettings(kind="growing-noise", noise_sigma_m=sigma), traj, 0)
    flat_err, grow_err = [], []
    for k in range(200):
        t = k * SLOT_S
        for f, sink in ((flat, flat_err), (grow, grow_err)):
            fc = f.forecast(t, SLOT_S, 50)
            d = fc.position_m - traj.position_m(fc.t_s)
            assert np.all(d[:, 2] == 0)  # altitude is not perturbed
            sink.append(d[:, :2])
    flat_std = np.std(np.array(flat_err), axis=(0, 2))
    grow_std = np.std(np.array(grow_err), axis=(0, 2))
    np.testing.assert_allclose(flat_std, sigma, rtol=0.15)
    lead = SLOT_S * np.arange(1, 51)
    np.testing.assert_allclose(grow_std, 0.5 * lead * sigma, rtol=0.15)
    np.testing.assert_allclose(grow.forecast(0.0, SLOT_S, 50).sigma_m, 0.5 * lead * sigma)


@pytest.mark.parametrize("kind", ["cv-kalman", "imm"])
def test_bad_observations_are_rejected_without_corrupting(kind):
    traj = TargetTrajectory(TargetSpec(kind="linear"), 30.0)
    clean, dirty = make_predictor(kind), make_predictor(kind)
    _feed(clean, traj, 30)
    _feed(dirty, traj, 30)
    last = 29 * SLOT_S
    bad = [
        (_obs(last + 0.1, (math.nan, 0.0, 100.0)), UpdateStatus.INVALID),
        (_obs(math.inf, (0.0, 0.0, 100.0)), UpdateStatus.INVALID),
        (_obs(last + 0.1, sigma_m=-1.0), UpdateStatus.INVALID),
        (_obs(last + 0.1, vel=(1.0, math.nan, 0.0)), UpdateStatus.INVALID),
        (TargetObservation(t_s=last + 0.1, position_m=np.zeros(2)), UpdateStatus.INVALID),
        (_obs(last - 1.0, (5.0, 5.0, 100.0)), UpdateStatus.OUT_OF_ORDER),
        (_obs(last, (500.0, 0.0, 100.0)), UpdateStatus.DUPLICATE),
        (_obs(last + 0.1, (1e4, -1e4, 100.0)), UpdateStatus.OUTLIER),
    ]
    for obs, status in bad:
        result = dirty.update(obs)
        assert result.status is status and not result.used and result.reason
    stale = dirty.update(_obs(last + 0.1, traj.position_m(last + 0.1)), now_s=last + 10.0)
    assert stale.status is UpdateStatus.STALE
    assert dirty.last_t_s == clean.last_t_s
    a, b = clean.forecast(last, SLOT_S, 10), dirty.forecast(last, SLOT_S, 10)
    np.testing.assert_array_equal(a.position_m, b.position_m)
    np.testing.assert_array_equal(a.sigma_m, b.sigma_m)


def test_repeated_outliers_and_gaps_reset_the_filter():
    p = ImmPredictor(FilterTuning(confirm_outliers=0))  # max_outliers alone
    traj = TargetTrajectory(TargetSpec(kind="linear"), 30.0)
    _feed(p, traj, 20)
    t = 19 * SLOT_S
    statuses = [p.update(_obs(t + SLOT_S * (i + 1), (3000.0, 0.0, 100.0))).status
                for i in range(p.tuning.max_outliers)]
    assert statuses[:-1] == [UpdateStatus.OUTLIER] * (p.tuning.max_outliers - 1)
    assert statuses[-1] is UpdateStatus.RESET
    pos, _ = p.estimate()
    np.testing.assert_allclose(pos, [3000.0, 0.0, 100.0], atol=1.0)
    gap = p.update(_obs(p.last_t_s + 60.0, (0.0, 0.0, 90.0)))
    assert gap.status is UpdateStatus.RESET and "gap" in gap.reason
    fc = p.forecast(p.last_t_s, SLOT_S, 30)
    assert np.all(np.isfinite(fc.position_m)) and np.all(np.isfinite(fc.sigma_m))


def test_velocity_observations_and_errors():
    p = CvKalmanPredictor()
    with pytest.raises(PredictorError):
        p.forecast(0.0, SLOT_S, 5)
    for k in range(5):
        t = k * SLOT_S
        assert p.update(_obs(t, (9.0 * t, 0.0, 100.0), vel=(9.0, 0.0, 0.0))).used
    _, vel = p.estimate()
    np.testing.assert_allclose(vel, [9.0, 0.0, 0.0], atol=0.5)
    with pytest.raises(PredictorError):
        p.forecast(1.0, 0.0, 5)
    with pytest.raises(PredictorError):
        p.forecast(1.0, SLOT_S, 0)


@settings(max_examples=40, deadline=None)
@given(kind=st.sampled_from(["cv-kalman", "imm"]),
       speed=st.floats(0.0, 30.0), heading=st.floats(0.0, 360.0),
       sigma=st.floats(0.01, 5.0), slots=st.integers(1, 40),
       lead_slot=st.floats(0.05, 1.0), steps=st.integers(1, 60),
       ahead=st.floats(0.0, 3.0), seed=st.integers(0, 2**16))
def test_sigma_is_read_from_the_filters_own_covariance(kind, speed, heading, sigma, slots,
                                                       lead_slot, steps, ahead, seed):
    """sigma_m is the largest horizontal standard deviation of the propagated covariance
    (made non-decreasing); the covariance itself is finite, symmetric, PSD."""
    traj = TargetTrajectory(TargetSpec(kind="linear", speed_m_s=speed, heading_deg=heading),
                            20.0)
    p = make_predictor(kind)
    rng = np.random.default_rng(seed)
    for k in range(slots):
        t = k * SLOT_S
        p.update(_obs(t, traj.position_m(t) + rng.normal(0.0, sigma, 3), sigma_m=sigma))
    t0 = p.last_t_s + ahead
    fc = p.forecast(t0, lead_slot, steps)
    cov = p.forecast_covariance(t0, lead_slot, steps)
    assert np.all(np.isfinite(fc.position_m)) and np.all(np.isfinite(cov))
    np.testing.assert_allclose(cov, np.transpose(cov, (0, 2, 1)), atol=1e-9)
    assert np.all(np.linalg.eigvalsh(cov) >= -1e-9 * np.max(np.abs(cov)))
    raw = np.sqrt(np.linalg.eigvalsh(cov[:, :2, :2])[:, -1])
    np.testing.assert_allclose(fc.sigma_m, np.maximum.accumulate(raw), rtol=1e-12)


def _cv_propagation(tau: float, q_h: float, q_z: float, q_w: float):
    """Exact transition and process noise of a constant-velocity model over ``tau``
    under continuous white acceleration of spectral density q (per axis)."""
    f = np.eye(7)
    q = np.zeros((7, 7))
    for axis, psd in ((0, q_h), (1, q_h), (2, q_z)):
        f[axis, axis + 3] = tau
        q[axis, axis] = psd * tau**3 / 3
        q[axis, axis + 3] = q[axis + 3, axis] = psd * tau**2 / 2
        q[axis + 3, axis + 3] = psd * tau
    q[6, 6] = q_w * tau
    return f, q


def test_cv_forecast_covariance_is_the_closed_form_propagation():
    """Propagated slot by slot, the filter's covariance equals F(tau) P F(tau)^T + Q(tau)
    in one step (white-noise acceleration composes exactly)."""
    p = CvKalmanPredictor()
    traj = TargetTrajectory(TargetSpec(kind="linear", speed_m_s=9.0, heading_deg=60.0), 20.0)
    _feed(p, traj, 30)
    t = p.tuning
    p0 = p.covariance()
    cov = p.forecast_covariance(p.last_t_s, SLOT_S, 20)
    for k in (1, 7, 20):
        f, q = _cv_propagation(k * SLOT_S, t.cv_accel_psd_h, t.accel_psd_z, t.cv_turn_rate_psd)
        np.testing.assert_allclose(cov[k - 1], f @ p0 @ f.T + q, rtol=1e-9, atol=1e-12)


def test_cv_covariance_is_consistent_with_its_errors():
    """Monte Carlo on a target that really is a constant-velocity model with the
    filter's process noise: the normalised estimation error squared (NEES) of the
    filtered position and of a 2 s forecast average to their dimensions (3 and 2),
    i.e. the covariance is neither optimistic nor pessimistic."""
    p_ref = CvKalmanPredictor()
    tun = p_ref.tuning
    rng = np.random.default_rng(7)
    sigma, slots, lead = 0.5, 40, 10
    f, q = _cv_propagation(SLOT_S, tun.cv_accel_psd_h, tun.accel_psd_z, 0.0)
    f, q = f[:6, :6], q[:6, :6]
    filtered, forecast = [], []
    for _ in range(150):
        x = np.concatenate([[0.0, 0.0, 100.0], rng.normal(0.0, tun.init_velocity_sigma_m_s, 3)])
        p = CvKalmanPredictor()
        truth = []
        for k in range(slots + lead):
            truth.append(x[:3].copy())
            if k < slots:
                z = x[:3] + rng.normal(0.0, sigma, 3)
                assert p.update(TargetObservation(k * SLOT_S, z, sigma)).used
            x = f @ x + rng.multivariate_normal(np.zeros(6), q)
        err = truth[slots - 1] - p.estimate()[0]
        filtered.append(err @ np.linalg.solve(p.covariance()[:3, :3], err))
        t_now = (slots - 1) * SLOT_S
        fc = p.forecast(t_now, SLOT_S, lead)
        cov = p.forecast_covariance(t_now, SLOT_S, lead)[-1, :2, :2]
        e2 = truth[slots - 1 + lead][:2] - fc.position_m[-1, :2]
        forecast.append(e2 @ np.linalg.solve(cov, e2))
    # mean of 150 chi-square draws: 3 +- 0.4 and 2 +- 0.33 at two standard deviations
    assert 2.5 < np.mean(filtered) < 3.5, np.mean(filtered)
    assert 1.6 < np.mean(forecast) < 2.4, np.mean(forecast)


class Teleport:
    """A straight target that jumps 500 m north at t = 3 s (duck-types TargetTrajectory)."""

    def position_m(self, t_s):
        t = float(t_s)
        return np.array([9.0 * t, 500.0 if t >= 3.0 else 0.0, 100.0])


def test_forecaster_counts_rejections_without_keeping_them():
    fc = TargetForecaster(ForecastSettings(kind="cv-kalman", measurement_sigma_m=0.5),
                          Teleport(), 0)
    for k in range(40):
        fc.forecast(k * SLOT_S, SLOT_S, 5)
    # the jump is gated as an outlier once; the second fix there confirms it (same way,
    # not shrinking) and the filter restarts on it
    assert fc.rejected == {UpdateStatus.OUTLIER: fc.predictor.tuning.confirm_outliers - 1}


def _settled_cv(confirm: int) -> tuple[CvKalmanPredictor, float]:
    p = CvKalmanPredictor(FilterTuning(confirm_outliers=confirm))
    traj = TargetTrajectory(TargetSpec(kind="linear", speed_m_s=10.0, heading_deg=90.0), 30.0)
    _feed(p, traj, 25)
    return p, 24 * SLOT_S


def test_a_confirmed_manoeuvre_resets_at_the_second_outlier():
    """The target stops dead and reverses (10 m/s east to 10 m/s west): the second
    outlier growing the same way restarts the filter; with the check off it takes
    max_outliers fixes."""
    for confirm, expected in ((2, 2), (0, FilterTuning().max_outliers)):
        p, t = _settled_cv(confirm)
        x0 = 10.0 * t
        statuses = []
        for i in range(1, 8):
            statuses.append(p.update(_obs(t + i * SLOT_S, (x0 - 10.0 * i * SLOT_S - 8.0,
                                                          0.0, 100.0))).status)
            if statuses[-1] is UpdateStatus.RESET:
                break
        assert statuses[-1] is UpdateStatus.RESET, statuses
        assert len(statuses) == expected, statuses


def test_a_lone_bad_fix_or_scattered_ones_do_not_reset():
    p, t = _settled_cv(2)
    x = lambda i: 10.0 * (t + i * SLOT_S)  # noqa: E731 - the true east position
    lone = [p.update(_obs(t + SLOT_S, (x(1), 40.0, 100.0))).status,
            p.update(_obs(t + 2 * SLOT_S, (x(2), 0.0, 100.0))).status]
    assert lone == [UpdateStatus.OUTLIER, UpdateStatus.ACCEPTED]
    scattered = [p.update(_obs(t + 3 * SLOT_S, (x(3), 40.0, 100.0))).status,
                 p.update(_obs(t + 4 * SLOT_S, (x(4), -40.0, 100.0))).status]
    assert scattered == [UpdateStatus.OUTLIER, UpdateStatus.OUTLIER]  # opposite ways
    with pytest.raises(SettingsError, match="confirm_outliers"):
        FilterTuning(confirm_outliers=1)


def test_the_confirmed_gate_learns_of_the_built_in_manoeuvres_sooner():
    """service/research/forecast_delay.py's measurement on the reversal: the confirmed gate's worst
    lead-1 error is well below max_outliers alone and above the trust-every-fix gate."""
    from service.research.forecast_delay import measure

    alone = measure("manoeuvre-reverse", 5, 0)
    confirmed = measure("manoeuvre-reverse", 5, 2)
    eager = measure("manoeuvre-reverse", 1, 0)
    assert confirmed["worst_m"]["1"] < 0.6 * alone["worst_m"]["1"], (alone, confirmed)
    assert eager["worst_m"]["1"] <= confirmed["worst_m"]["1"]
    assert confirmed["slots_lead1_over_2m"] < alone["slots_lead1_over_2m"]


def test_the_set_off_delay_the_branches_assume_is_the_forecasts_measured_one():
    """service/research/forecast_delay.py's velocity delays on stop-and-go: every stop and set-off
    of the path is found and followed within two seconds, and the delay the contingency
    branches assume for a set-off from a hover (shared slots plus the head start) lies
    inside the measured span."""
    from planner.contingency import DETECTION_DELAY_S, HOVER_SET_OFF_LEAD_S
    from service.research.forecast_delay import velocity_delays

    found = velocity_delays("manoeuvre-stop-go", 0)
    kinds = [m["kind"] for m in found]
    assert kinds.count("set-off") == 3 and kinds.count("stop") == 3, found
    delays = [m["delay_s"] for m in found if m["kind"] == "set-off"]
    assert all(d is not None and 0.0 < d <= 2.0 for d in delays), found
    assumed = DETECTION_DELAY_S + HOVER_SET_OFF_LEAD_S
    assert min(delays) - 1e-9 <= assumed <= max(delays) + 1e-9, (assumed, delays)
