"""planner.mean_course: the forecast of a target weaving faster than the monitor follows."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.mean_course import (
    CourseFit,
    MeanCoursePredictor,
    MeanCourseTuning,
    monitor_lateral_m_s2,
)
from planner.predictor import FilterTuning, UpdateStatus, make_predictor
from planner.settings import FixedWingSettings
from planner.types import TargetObservation

OMEGA = 2.0 * math.pi / 10.0  # demo-sinusoid: 10 m amplitude, 10 s period, 14 m/s


def weave(t, amplitude=10.0, omega=OMEGA):
    return (np.array([14.0 * t, amplitude * math.sin(omega * t), 100.0]),
            np.array([14.0, amplitude * omega * math.cos(omega * t), 0.0]))


def slow_weave(t):  # 30 m / 60 s: 0.33 m/s^2 at its peak, a 2 m/s^2 monitor follows it
    return weave(t, 30.0, 2.0 * math.pi / 60.0)


def corner(t, radius=30.0):
    """East at 14 m/s, a 90 degree left turn at t = 20 s (radius 30 m), then north."""
    w, t_turn = 14.0 / radius, 0.5 * math.pi * radius / 14.0
    if t < 20.0:
        return np.array([14.0 * t, 0.0, 100.0]), np.array([14.0, 0.0, 0.0])
    if t < 20.0 + t_turn:
        a = w * (t - 20.0)
        return (np.array([280.0 + radius * math.sin(a), radius * (1 - math.cos(a)), 100.0]),
                np.array([14.0 * math.cos(a), 14.0 * math.sin(a), 0.0]))
    return (np.array([280.0 + radius, radius + 14.0 * (t - 20.0 - t_turn), 100.0]),
            np.array([0.0, 14.0, 0.0]))


def straight(t):
    return np.array([14.0 * t, 3.0 * t, 100.0]), np.array([14.0, 3.0, 0.0])


def orbit(t, radius=80.0):
    w = 14.0 / radius
    return (np.array([radius * math.sin(w * t), radius * (1 - math.cos(w * t)), 100.0]),
            np.array([14.0 * math.cos(w * t), 14.0 * math.sin(w * t), 0.0]))


def fly(path, reversion_s, seconds=90.0, seed=0):
    """10 Hz tracks of ``path`` (1 m position noise) into the predictor; after 30 s the
    median horizontal forecast error and sigma at leads 1, 5, 10 and 20 s."""
    pred = MeanCoursePredictor(make_predictor("cv-kalman", FilterTuning(forecast_spread=False)),
                               MeanCourseTuning(reversion_s=reversion_s, monitor_accel_m_s2=2.0))
    rng = np.random.default_rng(seed)
    errs, sigmas = [], []
    for k in range(int(seconds / 0.1)):
        t = 0.1 * k
        pos, _ = path(t)
        pred.update(TargetObservation(t_s=t, position_m=pos + rng.normal(0, 1.0, 3), sigma_m=1.0))
        if t > 30.0 and k % 5 == 0:
            fc = pred.forecast(t, 0.2, 100)
            true = np.array([path(s)[0] for s in fc.t_s])
            errs.append(np.linalg.norm((fc.position_m - true)[:, :2], axis=1))
            sigmas.append(fc.sigma_m)
    e, s = np.median(np.array(errs), axis=0), np.median(np.array(sigmas), axis=0)
    at = {lead: int(round(lead / 0.2)) - 1 for lead in (1, 5, 10, 20)}
    return {k: float(e[i]) for k, i in at.items()}, {k: float(s[i]) for k, i in at.items()}, pred


def test_the_fit_recovers_a_line_and_a_weave_about_it():
    fit = CourseFit(10.0)
    for k in range(300):
        fit.add(0.0 if k == 0 else 0.1, np.array([5.0 + 14.0 * 0.1 * k, -2.0 + 3.0 * 0.1 * k]))
    a, b = fit.line()
    np.testing.assert_allclose(b, [14.0, 3.0], atol=1e-9)
    np.testing.assert_allclose(a, [5.0 + 14.0 * 29.9, -2.0 + 3.0 * 29.9], atol=1e-7)
    assert fit.residual_rms_m() == pytest.approx(0.0, abs=1e-5)
    fit = CourseFit(10.0)
    for k in range(1200):
        fit.add(0.0 if k == 0 else 0.1, weave(0.1 * k)[0][:2])
    a, b = fit.line()
    assert abs(b[1]) < 0.3 and b[0] == pytest.approx(14.0, abs=0.3)
    assert fit.residual_rms_m() == pytest.approx(10.0 / math.sqrt(2.0), rel=0.15)


def test_a_weave_the_monitor_cannot_follow_is_forecast_on_its_course():
    plain, plain_sigma, _ = fly(weave, 0.0)
    course, sigma, pred = fly(weave, 1.6)
    assert pred.weight() == pytest.approx(1.0)
    assert pred.weave_accel_m_s2() == pytest.approx(10.0 * OMEGA**2, rel=0.25)
    assert course[10] < 0.5 * plain[10] and course[20] < 0.2 * plain[20]
    assert course[20] < 12.0  # the weave's amplitude, not growing with the lead
    assert course[1] < plain[1] + 1.0
    assert pred.spread_m() == pytest.approx(10.0 / math.sqrt(2.0), rel=0.25)
    assert sigma == plain_sigma  # the filter's uncertainty, not the weave's


@pytest.mark.parametrize("path", [straight, slow_weave, orbit, corner],
                         ids=lambda p: p.__name__)
def test_what_the_monitor_can_follow_keeps_the_filters_forecast(path):
    plain, plain_sigma, _ = fly(path, 0.0)
    course, sigma, pred = fly(path, 1.6)
    assert pred.weight() < 0.05
    for lead, e in course.items():
        assert e <= plain[lead] + 0.5, lead
        assert sigma[lead] <= plain_sigma[lead] + 0.5, lead
    if path is orbit:
        assert pred.straightness() < 0.85


def test_a_turn_is_not_taken_for_a_weave():
    """Through a 90 degree corner the velocity leaves the course to one side only."""
    pred = MeanCoursePredictor(make_predictor("cv-kalman"), MeanCourseTuning(reversion_s=1.6))
    weights = []
    for k in range(600):
        pos, _ = corner(0.1 * k)
        pred.update(TargetObservation(t_s=0.1 * k, position_m=pos, sigma_m=1.0))
        weights.append(pred.weight())
        if 0.1 * k > 20.0:
            assert not pred.weaving()
    assert max(weights) == 0.0


def test_off_returns_the_filters_forecast_unchanged():
    inner = make_predictor("cv-kalman", FilterTuning(forecast_spread=False))
    twin = make_predictor("cv-kalman", FilterTuning(forecast_spread=False))
    pred = MeanCoursePredictor(inner, MeanCourseTuning())
    for k in range(300):
        pos, vel = weave(0.1 * k)
        obs = TargetObservation(t_s=0.1 * k, position_m=pos, sigma_m=1.0, velocity_m_s=vel)
        assert pred.update(obs).status is twin.update(obs).status
    a, b = pred.forecast(29.9, 0.2, 20), twin.forecast(29.9, 0.2, 20)
    np.testing.assert_array_equal(a.position_m, b.position_m)
    np.testing.assert_array_equal(a.sigma_m, b.sigma_m)


def test_disabled_it_fits_the_course_and_forecasts_as_the_filter():
    pred = MeanCoursePredictor(make_predictor("cv-kalman"), MeanCourseTuning(reversion_s=1.6))
    twin = make_predictor("cv-kalman")
    for k in range(600):
        pos, _ = weave(0.1 * k)
        obs = TargetObservation(t_s=0.1 * k, position_m=pos, sigma_m=1.0)
        pred.update(obs)
        twin.update(obs)
    assert pred.weight() > 0.9
    moved = pred.forecast(59.9, 0.2, 50).position_m
    pred.enabled = False
    np.testing.assert_array_equal(pred.forecast(59.9, 0.2, 50).position_m,
                                  twin.forecast(59.9, 0.2, 50).position_m)
    assert np.max(np.abs(moved - twin.forecast(59.9, 0.2, 50).position_m)) > 1.0


def test_a_filter_restart_restarts_the_course():
    pred = MeanCoursePredictor(make_predictor("cv-kalman"), MeanCourseTuning(reversion_s=1.6))
    for k in range(600):
        pos, _ = weave(0.1 * k)
        pred.update(TargetObservation(t_s=0.1 * k, position_m=pos, sigma_m=1.0))
    assert pred.weight() > 0.9
    # after a silence longer than max_gap_s the filter restarts, heading the other way
    obs = TargetObservation(t_s=70.0, position_m=np.array([0.0, 0.0, 100.0]), sigma_m=1.0,
                            velocity_m_s=np.array([-14.0, 0.0, 0.0]))
    assert pred.update(obs).status is UpdateStatus.RESET
    assert pred.weight() == 0.0
    fc = pred.forecast(70.0, 0.2, 50)
    _, vel = pred.estimate()
    np.testing.assert_allclose(fc.position_m[-1, :2], vel[:2] * 10.0, atol=1.0)


def test_the_monitors_lateral_acceleration_follows_the_planners_model():
    assert monitor_lateral_m_s2(FixedWingSettings(a_max_m_s2=2.0)) == 2.0
    envelope = FixedWingSettings(a_max_m_s2=15.0, accel_model="fixed-wing", bank_max_deg=55.0)
    assert monitor_lateral_m_s2(envelope) == pytest.approx(
        envelope.gravity_m_s2 * math.tan(math.radians(55.0)), rel=1e-6)


@pytest.mark.parametrize("bad", [dict(reversion_s=-1.0), dict(mean_tau_s=0.0),
                                 dict(straight_lo=0.9, straight_hi=0.9),
                                 dict(reversion_s=math.nan), dict(monitor_accel_m_s2=0.0)])
def test_bad_tuning_is_refused(bad):
    with pytest.raises(ValueError):
        MeanCourseTuning(**bad)
