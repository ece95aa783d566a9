"""The forecast's spread under an unknown turn (planner/forecast_spread.py), the track's
velocity as a measurement, and the additive TargetForecast fields."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.stats import chi2

from planner.forecast_spread import band_trust_weights, trusted_slots, turn_spread
from planner.predictor import FilterTuning, ImmPredictor, TargetForecaster, UpdateStatus
from planner.targets import TargetTrajectory
from planner.types import TargetForecast, TargetObservation
from service.research.forecast_delay import velocity_delays
from service.scenario_files import load_scenario

SLOT_S = 0.2
LEVEL = 0.95  # the stated coverage of the spread's ellipse


def _weave(kind: str, rate: float) -> tuple[float, float]:
    """Pooled coverage of the LEVEL ellipse of covariance_m2 and of the circle of sigma_m
    (the filter's own sigma) on demo-sinusoid's weaving target, leads 1..100."""
    sc = load_scenario("demo-sinusoid")
    trajectory = TargetTrajectory(sc.target, sc.duration_s + 60.0)
    settings = dataclasses.replace(sc.forecast, kind=kind)
    fc = TargetForecaster(settings, trajectory, 0,
                          FilterTuning(forecast_turn_rate_sigma_rad_s=rate),
                          velocity_sigma_m_s=1.0, velocity_noise_m_s=0.5)
    gate = chi2.ppf(LEVEL, 2)
    inside = inside_sigma = total = 0
    for k in range(10, 260, 5):
        f = fc.forecast(k * SLOT_S, SLOT_S, 100)
        d = (np.asarray(trajectory.position_m(f.t_s)) - f.position_m)[:, :2]
        m = np.einsum("li,lik,lk->l", d, np.linalg.inv(f.covariance_m2), d)
        inside += int(np.sum(m <= gate))
        inside_sigma += int(np.sum(np.linalg.norm(d, axis=1) <= np.sqrt(gate) * f.sigma_m))
        total += d.shape[0]
    return inside / total, inside_sigma / total


def test_the_spread_covers_a_weaving_target_at_the_stated_level():
    covered, covered_sigma = _weave("cv-kalman", FilterTuning().forecast_turn_rate_sigma_rad_s)
    # the filter's own sigma does not know the target turns; the spread does
    assert covered >= LEVEL - 0.05, covered
    assert covered_sigma < covered - 0.2, (covered_sigma, covered)


def test_the_spread_grows_with_the_turn_rate_uncertainty():
    pred = ImmPredictor()
    for k in range(40):  # a straight target at 12 m/s
        pred.update(TargetObservation(t_s=k * SLOT_S, position_m=np.array([12.0 * k * SLOT_S,
                                                                           0.0, 100.0]),
                                      sigma_m=0.5))
    spreads = []
    for rate in (0.0, 0.05, 0.1, 0.2):
        pred.tuning = dataclasses.replace(pred.tuning, forecast_turn_rate_sigma_rad_s=rate)
        f = pred.forecast(pred.last_t_s, SLOT_S, 50)
        assert np.all(f.spread_m >= f.sigma_m - 1e-9)  # the filter's sigma is inside it
        assert np.all(np.diff(f.spread_m) >= 0)
        spreads.append(f.spread_m)
    ends = [s[-1] for s in spreads]
    assert all(b > a for a, b in zip(ends, ends[1:], strict=False)), ends
    # 10 s at 12 m/s and 0.2 rad/s: the turns alone reach about 50 m aside
    assert ends[-1] > ends[0] + 10.0


def test_turn_points_fly_the_exact_circle():
    lead = np.array([1.0, np.pi / 0.2])  # half a circle at 0.2 rad/s
    mean, cov = turn_spread(np.zeros(3), np.array([10.0, 0.0, 0.0]), 0.2, 0.0, lead)
    radius = 10.0 / 0.2
    assert mean[1, 0] == pytest.approx(0.0, abs=1e-9)
    assert mean[1, 1] == pytest.approx(2 * radius)
    assert np.allclose(cov, 0.0)


def test_the_track_velocity_shortens_the_detection_delay_and_the_error():
    """On the corners' target path (seeds 0-1): delay until the forecast's velocity is
    within 2 m/s of the truth after each turn, and the lead-1 error, with and without
    the velocity fused (the same position fixes)."""
    without, with_v, err_without, err_with = [], [], [], []
    for seed in (0, 1):
        e0: dict = {}
        e1: dict = {}
        without += [m["delay_s"] for m in velocity_delays("manoeuvre-corners", seed,
                                                          errors=e0)]
        with_v += [m["delay_s"] for m in velocity_delays("manoeuvre-corners", seed, 1.0,
                                                         0.5, errors=e1)]
        err_without += e0[1]
        err_with += e1[1]
    assert None not in without and None not in with_v and len(with_v) == len(without) > 0
    assert np.median(with_v) < np.median(without), (with_v, without)
    assert np.mean(err_with) < np.mean(err_without)


def test_an_observation_states_its_velocity_sigma():
    def fused(vsig: float | None, use: bool = True) -> float:
        pred = ImmPredictor(FilterTuning(use_velocity=use))
        pred.update(TargetObservation(t_s=0.0, position_m=np.zeros(3), sigma_m=1.0,
                                      velocity_m_s=np.zeros(3), velocity_sigma_m_s=vsig))
        pred.update(TargetObservation(t_s=SLOT_S, position_m=np.zeros(3), sigma_m=1.0,
                                      velocity_m_s=np.array([2.0, 0.0, 0.0]),
                                      velocity_sigma_m_s=vsig))
        return float(pred.estimate()[1][0])

    # a more certain velocity pulls the estimate closer to the measured 2 m/s
    assert fused(0.3) > fused(None) > fused(3.0) > 0.0
    assert fused(0.3, use=False) == pytest.approx(0.0, abs=1e-9)
    bad = ImmPredictor().update(TargetObservation(t_s=0.0, position_m=np.zeros(3),
                                                  velocity_m_s=np.zeros(3),
                                                  velocity_sigma_m_s=float("nan")))
    assert bad.status is UpdateStatus.INVALID


def test_forecast_fields_are_additive():
    t = SLOT_S * np.arange(1, 6)
    plain = TargetForecast(t_s=t, position_m=np.zeros((5, 3)),
                           sigma_m=np.array([1.0, 2.0, 3.0, 4.0, 5.0]))
    assert plain.spread_m is None and plain.covariance_m2 is None
    assert plain.turn_mean_m is None
    assert trusted_slots(plain, 6.0) == 3  # 2 sigma within 6 m: leads 1-3
    assert trusted_slots(plain, 100.0) == 5
    wide = dataclasses.replace(plain, spread_m=np.array([1.0, 5.0, 9.0, 9.0, 9.0]))
    assert trusted_slots(wide, 6.0) == 1
    with pytest.raises(ValueError):
        trusted_slots(plain, float("nan"))
    sc = load_scenario("paper-linear")  # a noise model states no spread
    trajectory = TargetTrajectory(sc.target, sc.duration_s + 60.0)
    noisy = TargetForecaster(sc.forecast, trajectory, 0).forecast(1.0, SLOT_S, 5)
    assert noisy.spread_m is None


def test_band_weights_drop_where_the_spread_passes_the_tolerance():
    f = TargetForecast(t_s=SLOT_S * np.arange(1, 5), position_m=np.zeros((4, 3)),
                       sigma_m=np.ones(4), spread_m=np.array([1.0, 3.0, 6.0, 100.0]))
    w = band_trust_weights(f, 6.0, sigmas=2.0)
    assert w[:2] == pytest.approx([1.0, 1.0])  # 2 and 6 m: within the tolerance
    assert w[2] == pytest.approx(0.25)  # 12 m of spread against 6 m
    assert w[3] == pytest.approx(0.05)  # the floor
    assert trusted_slots(f, 6.0) == int(np.sum(w == 1.0))
