"""Control-loop pieces that need no link: the restart marker, the planned band."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from planner.settings import PlannerSettings
from service.daemon.config import DaemonConfig, EngagementConfig
from service.daemon.control_loop import ControlLoop
from service.daemon.engagement import Decision, State
from service.daemon.loop_setup import planning_settings
from service.daemon.loop_stats import LatencyHistogram


def _loop(tmp_path, auto_engage: bool = True) -> ControlLoop:
    cfg = replace(DaemonConfig(), engagement=EngagementConfig(auto_engage=auto_engage))
    return ControlLoop(cfg, mav=None, zen=None, worker=None,
                       marker=tmp_path / "engaged.marker")


def test_a_marker_left_by_a_run_that_stopped_engaged_turns_auto_engage_off(tmp_path) -> None:
    first = _loop(tmp_path)
    assert first.machine.enabled and not first.restarted_while_engaged
    first.decision = Decision(State.ENGAGED, command=True)
    first._update_marker()
    assert (tmp_path / "engaged.marker").exists()
    # the process dies here (kill -9, watchdog restart, power loss): the marker stays
    second = _loop(tmp_path)
    assert second.restarted_while_engaged and not second.machine.enabled
    # a disengage the daemon saw clears it, and the run after that may auto-engage again
    second.decision = Decision(State.DISENGAGED, command=False)
    second._update_marker()
    assert not (tmp_path / "engaged.marker").exists()
    assert _loop(tmp_path).machine.enabled


def test_the_planned_band_is_tightened_but_never_inverted() -> None:
    st = PlannerSettings(d_min_m=3.0, d_max_m=20.0)
    tight = planning_settings(st, 5.0)
    assert (tight.d_min_m, tight.d_max_m) == (8.0, 15.0)
    narrow = planning_settings(PlannerSettings(d_min_m=3.0, d_max_m=8.0), 5.0)
    assert 3.0 < narrow.d_min_m < narrow.d_max_m < 8.0
    assert planning_settings(st, 0.0) == st


def test_latency_histogram_quantiles_match_the_samples_in_bounded_memory():
    rng = np.random.default_rng(3)
    samples = np.concatenate([rng.gamma(4.0, 10.0, 50_000), [7000.0, 0.0]])
    h = LatencyHistogram()
    for ms in samples:
        h.add(float(ms))
    h.add(math.nan)  # not counted
    assert h.n == samples.size and len(h.counts) == LatencyHistogram.BINS + 1
    for q in (0.5, 0.95, 0.99):
        exact = float(np.quantile(samples, q, method="inverted_cdf"))
        assert exact <= h.quantile(q) <= exact + LatencyHistogram.BIN_MS
    assert h.max_ms == 7000.0 and h.quantile(1.0) == 7000.0
    assert LatencyHistogram().quantile(0.5) is None


def test_predictor_max_outliers_reaches_the_daemons_filter(tmp_path):
    from service.daemon.config import PredictorConfig

    cfg = replace(DaemonConfig(), predictor=PredictorConfig(kind="imm", max_outliers=1))
    loop = ControlLoop(cfg, mav=None, zen=None, worker=None, marker=tmp_path / "m")
    assert loop.predictor.tuning.max_outliers == 1
    assert _loop(tmp_path).predictor.tuning.max_outliers == 5


def test_a_track_the_predictor_rejects_is_logged_and_the_tick_goes_on(tmp_path, caplog):
    """A fix the filter's gate rejects (a manoeuvre's first outliers) is not used and is
    logged with its status; ingesting it raises nothing (it used to raise in the log
    call, which failed the whole tick: found flying manoeuvre-stop-go in the demo)."""
    import logging

    from service.daemon import control_loop as cl
    from wire.geodesy import Home, to_geodetic
    from wire.tracks import Track

    home = Home(47.0, 8.0, 500.0)

    class Zen:
        track = None

        def latest_track(self):
            return (self.track, 0.0) if self.track is not None else None

    loop = ControlLoop(DaemonConfig(), mav=None, zen=Zen(), worker=None,
                       marker=tmp_path / "m")
    loop.home = home

    def feed(t, east, north):
        lat, lon, alt = to_geodetic(home, east, north, 100.0)
        loop.zen.track = Track("target", t, lat, lon, alt, pos_sigma_m=0.5)
        loop._ingest_track(t)

    t0 = 1.8e9
    for k in range(10):  # a straight line at 10 m/s east
        feed(t0 + 0.2 * k, 2.0 * k, 0.0)
    assert loop.predictor.ready
    with caplog.at_level(logging.DEBUG, logger=cl.log.name):
        feed(t0 + 2.0, 20.0, 60.0)  # 60 m off the line: outside the gate
    assert loop._last_track_stamp == t0 + 2.0
    assert any("not used by the predictor: outlier" in r.getMessage() for r in caplog.records)


def test_the_plan_starts_inside_the_planners_speed_range():
    """An aircraft at its AIRSPEED_MIN is below the planner's floor (AIRSPEED_MIN plus
    its margin): the plan starts from the nearest speed in range, same direction; a
    speed in range, a zero or a non-finite velocity is left as it is."""
    from planner.settings import FixedWingSettings
    from service.daemon.limits import START_SPEED_MARGIN_M_S, start_velocity_in_range

    af = replace(FixedWingSettings(), v_min_m_s=11.0, v_max_m_s=29.0)
    slow = np.array([10.2, 0.0, 0.0])
    held = start_velocity_in_range(slow, af)
    assert np.linalg.norm(held) == pytest.approx(11.0 + START_SPEED_MARGIN_M_S)
    assert held[0] > 0 and held[1] == 0.0 and held[2] == 0.0
    fast = np.array([0.0, 30.0, 4.0])
    held = start_velocity_in_range(fast, af)
    assert np.linalg.norm(held) == pytest.approx(29.0 - START_SPEED_MARGIN_M_S)
    np.testing.assert_allclose(held / np.linalg.norm(held), fast / np.linalg.norm(fast))
    ok = np.array([12.0, 5.0, 0.0])
    assert start_velocity_in_range(ok, af) is ok
    zero = np.zeros(3)
    assert start_velocity_in_range(zero, af) is zero
    bad = np.array([math.nan, 0.0, 0.0])
    assert start_velocity_in_range(bad, af) is bad
