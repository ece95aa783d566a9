"""service.research.experiments: a tiny real subset by default, the whole quick set behind
-m slow."""

from __future__ import annotations

import numpy as np
import pytest
from support.sizes import (  # noqa: E402
    TINY,
)

from service.research import catalogue, metrics, verdicts
from service.research import experiments as ex
from service.scenario_files import load_scenario


@pytest.fixture(scope="module")
def base():
    return {name: load_scenario(name) for name in catalogue.SCENARIOS_NEEDED}


def test_specs_share_identical_missions(base):
    sets = catalogue.mission_specs(base, catalogue.FULL)
    assert set(sets) == set(catalogue.EXPERIMENTS)
    keys = [s.key for specs in sets.values() for s in specs]
    unique = set(keys)
    assert len(unique) < len(keys)  # e.g. the L = 100 default mission is reused
    # the specs follow the sizes they were built from
    horizon = {s.horizon for s in sets["horizon"]}
    assert horizon == set(catalogue.FULL.horizons)
    pareto = sets["pareto"]
    assert all(s.scenario.duration_s == catalogue.FULL.pareto_duration_s for s in pareto)
    assert {s.mu[0] for s in pareto} == set(catalogue.FULL.pareto_mu1)
    assert all(abs(sum(s.mu) - 1.0) < 1e-12 for s in pareto)
    assert {s.airframe for s in pareto} == {"fixed-wing", "rotary-wing"}
    assert sets["battery"][1].scenario.duration_s == catalogue.FULL.battery_duration_s
    small = catalogue.mission_specs(base, TINY)
    assert {s.horizon for s in small["horizon"]} == set(TINY.horizons)
    assert {s.scenario.forecast.kind for s in sets["estimation"]} >= {"growing-noise"}


def test_shape_metrics_on_a_known_path():
    from planner.types import MissionLog

    t = np.arange(11) * 0.2
    target = np.column_stack([9 * t, np.zeros_like(t), np.full_like(t, 100.0)])
    pos = target + (-5.0, 2.0, 3.0)  # 5 m behind, 2 m to the left (north of an eastbound)
    vel = np.tile((9.0, 0.0, 0.0), (11, 1))
    log = MissionLog(0.2, t, pos, vel, np.zeros((11, 3)), target, np.full(11, 4000.0),
                     np.full(11, 4000.0), np.zeros(10), np.zeros(10))
    m = metrics.shape_metrics(log)
    assert m["behind_fraction"] == 1.0 and m["left_fraction"] == 1.0
    assert m["horizontal_dist_mean_m"] == pytest.approx(np.hypot(5.0, 2.0))
    assert m["heading_change_deg"] == pytest.approx(0.0, abs=1e-9)
    assert m["altitude_range_m"] == pytest.approx(0.0)


def test_tiny_subset_runs_in_the_pool(base):
    report = ex.run_all(base, sizes=TINY, only=("horizon", "battery", "airframe"), workers=2)
    assert {"horizon", "battery", "airframe"} <= set(report.results)
    runs = list(report.results["horizon"]["as configured"].values())
    assert [r["horizon"] for r in runs] == [4, 6, 8]
    for r in runs:
        assert r["slots"] == 5 and r["energy_J"] > 0 and r["model_check_agree"]
    # the second setup: the same missions on a battery whose reserve does not bind
    nb = list(report.results["horizon"]["reserve non-binding"].values())
    assert [r["horizon"] for r in nb] == [4, 6, 8]
    for a, b in zip(runs, nb, strict=True):
        assert b["battery_capacity_J"] == pytest.approx(
            catalogue.NONBINDING_BATTERY_FACTOR * a["battery_capacity_J"])
        assert b["plan_terms"]["reserve_binding_fraction"] == 0.0
    setups = {c.setup.split(",")[0] for c in report.claims if c.figure == "Figs. 6, 8"}
    assert setups == set(catalogue.SETUPS)
    assert report.results["airframe"]["rotary-wing"]["airframe"] == "rotary-wing"
    assert "fig10_battery" in report.figures and "fig18_rotary_trajectories" in report.figures
    assert report.claims and all(c.verdict in ("agree", "disagree", "partly", "not tested")
                                 for c in report.claims)
    assert "| Figure |" in report.markdown
    for c in report.claims:
        assert c.figure in report.markdown
    # a 1 s mission cannot test the 30 s / 90 s battery claims
    battery = [c for c in report.claims if c.figure in ("Fig. 10", "Fig. 22")]
    assert battery and all(c.verdict == "not tested" for c in battery)


def test_unknown_experiment_is_rejected(base):
    with pytest.raises(ValueError, match="unknown experiment"):
        ex.run_all(base, sizes=TINY, only=("nope",))


@pytest.mark.slow
def test_quick_set_runs_everything(base):
    report = ex.run_all(base, quick=True, workers=2)
    assert set(catalogue.EXPERIMENTS) <= set(report.results)
    assert len(report.claims) >= 12
    assert len(report.figures) >= 14


@pytest.mark.slow
def test_full_set_runs_everything(base):
    report = ex.run_all(base, quick=False, workers=2)
    assert set(catalogue.EXPERIMENTS) <= set(report.results)
    battery = report.results["battery"]["90s"]
    assert battery["slots"] == 450


# --- the verdict rules, each driven to agree and to disagree ------------------------------

def test_convergence_verdict_reads_the_cap_as_not_converged():
    cap = 15
    verdict, stats = verdicts.convergence_verdict([cap] * 8 + [6, 7], [False] * 8 + [True] * 2, cap)
    assert verdict == "disagree" and stats["cap_fraction"] == pytest.approx(0.8)
    verdict, _ = verdicts.convergence_verdict([6, 7, 8, 9, 5, 6, 7, 8, 9, 10],
                                        [True] * 10, cap)
    assert verdict == "agree"
    # converged but slowly: neither
    verdict, _ = verdicts.convergence_verdict([12, 13, 14, 12], [True] * 4, cap)
    assert verdict == "partly"
    # a slot that converged exactly at the cap is converged, one at the cap is not
    assert verdicts.convergence_verdict([cap], [True], cap)[0] == "partly"
    assert verdicts.convergence_verdict([cap], [False], cap)[0] == "disagree"


def test_iterations_to_within_and_settle_slot():
    hist = [100.0, 50.0, 20.0, 10.5, 10.05, 10.0]
    assert verdicts.iterations_to_within(hist) == 5  # |10.05 - 10| <= 0.01 * 10
    assert verdicts.iterations_to_within(hist, rel=0.1) == 4
    assert verdicts.iterations_to_within([]) is None
    assert verdicts.settle_slot([100, 50, 30, 29.5, 29.4, 29.6, 29.5]) == 2
    assert verdicts.settle_slot([10, 10.1, 10.0, 10.2]) == 0
    assert verdicts.settle_slot([10, 20, 10, 20, 10]) is None


def test_closeness_and_spread():
    assert verdicts.closeness_verdict(102.0, 100.0) == "agree"
    assert verdicts.closeness_verdict(110.0, 100.0) == "partly"
    assert verdicts.closeness_verdict(130.0, 100.0) == "disagree"
    assert verdicts.beyond_spread([10.0, 11.0, 12.0], 5.0) == 1
    assert verdicts.beyond_spread([10.0, 11.0, 12.0], 20.0) == -1
    assert verdicts.beyond_spread([10.0, 11.0, 12.0], 11.5) == 0
    assert verdicts.beyond_spread([10.0], 10.0) == 0


def test_online_offline_verdict_both_ways():
    on_obj, on_e, on_d = [105.0, 106.0, 104.0], [210.0, 212.0, 211.0], [90.0, 91.0, 89.0]
    assert verdicts.online_offline_verdict(on_obj, 100.0, on_e, 200.0, on_d, 100.0) == "agree"
    # the offline plan scores worse than online: broken, not "partly"
    assert verdicts.online_offline_verdict(on_obj, 120.0, on_e, 200.0, on_d, 100.0) == "disagree"
    # inside the online spread: not better beyond it
    assert verdicts.online_offline_verdict([100.0, 110.0], 104.0, on_e, 200.0, on_d, 100.0) \
        == "disagree"
    # better, but the disguise goes the other way
    assert verdicts.online_offline_verdict(on_obj, 100.0, on_e, 200.0, on_d, 50.0) == "partly"
    # better by far more than "nearly as good"
    assert verdicts.online_offline_verdict(on_obj, 10.0, on_e, 200.0, on_d, 100.0) == "partly"


def test_trend_verdict_uses_amplitude_frequency_and_baseline():
    assert verdicts.trend_verdict([1, 2, 3], [0.5, 1.0, 2.0], 2.0, 1.0) == "agree"
    assert verdicts.trend_verdict([3, 2, 1], [2.0, 1.0, 0.5], 0.5, 0.1) == "disagree"
    # the no-disguise run varies more than the top weight, in both: disagree
    assert verdicts.trend_verdict([1, 2, 3], [0.5, 1.0, 2.0], 4.0, 3.0) == "disagree"
    # amplitude rises, frequency does not: partly
    assert verdicts.trend_verdict([1, 2, 3], [1.0, 1.0, 1.0], 0.5, 0.5) == "partly"


def test_plateau_verdict():
    d = [1000.0, 5000.0, 15000.0, 16000.0, 17000.0]
    v, info = verdicts.plateau_verdict(d, [100.0, 150.0, 200.0, 201.0, 200.5], 14000.0)
    assert v == "agree" and info["points_past"] == 3 and not info["monotone"]
    v, _ = verdicts.plateau_verdict(d, [100.0, 150.0, 200.0, 250.0, 300.0], 14000.0)
    assert v == "disagree"
    v, info = verdicts.plateau_verdict([1000.0, 2000.0], [1.0, 2.0], 14000.0)
    assert v == "not tested" and info["monotone"]


def test_altitude_reversals_and_path_distance():
    z = [100, 101, 102, 101, 100, 101, 101.01, 101.02]  # up, down, up (jitter ignored)
    assert metrics.altitude_reversals(z) == 2
    assert metrics.altitude_reversals([100.0] * 5) == 0


def test_plan_terms_penalty_share():
    from dataclasses import dataclass

    @dataclass
    class R:
        slack_energy_j: float
        objective_j: float

    terms = metrics.plan_terms([R(0.0, 100.0), R(5.0, 300.0)], penalty_per_j=20.0)
    assert terms["reserve_binding_fraction"] == pytest.approx(0.5)
    assert terms["penalty_share"] == pytest.approx(100.0 / 400.0)
    assert metrics.plan_terms([], 20.0)["penalty_share"] == 0.0


def test_nonbinding_battery_changes_only_the_battery(base):
    scn = base["paper-linear"]
    nb = catalogue.nonbinding(scn)
    f = catalogue.NONBINDING_BATTERY_FACTOR
    assert nb.vehicle.battery.capacity_j == pytest.approx(f * scn.vehicle.battery.capacity_j)
    assert nb.vehicle.battery.consumable_fraction == scn.vehicle.battery.consumable_fraction
    assert nb.vehicle.airframe == scn.vehicle.airframe and nb.planner == scn.planner
    assert nb.target == scn.target and nb.forecast == scn.forecast


def test_cheapest_tailing_power_orbits_in_a_wide_band(base):
    from planner.mission import cheapest_tailing_power_w
    from planner.power import level_flight_power_w

    narrow = base["paper-linear"]
    wide = base["paper-linear-90s"]
    af = narrow.vehicle.airframe
    level = float(level_flight_power_w(max(af.v_min_m_s, narrow.target.speed_m_s), af))
    w_narrow, how_narrow = cheapest_tailing_power_w(narrow)
    w_wide, how_wide = cheapest_tailing_power_w(wide)
    assert w_narrow <= level + 1e-9
    # in [20, 100] m an orbit about the target is much cheaper than level flight at U,
    # but never below the airframe's minimum level-flight power
    v = np.linspace(af.v_min_m_s, af.v_max_m_s, 2000)
    floor = float(np.min(level_flight_power_w(v, af)))
    assert floor < w_wide < 0.8 * level and "orbit" in how_wide


def test_tiny_verdicts_follow_the_runs(base):
    """Every analysis on 1 s missions; the verdicts are recomputed from the data."""
    sizes = TINY
    report = ex.run_all(base, sizes=sizes, only=("convergence", "weights", "offline"),
                        workers=2)
    conv = report.results["convergence"]
    cap = conv["cap"]
    warm_i = conv["iterations_per_slot"][1:]
    warm_c = conv["converged_per_slot"][1:]
    expected, _ = verdicts.convergence_verdict(warm_i, warm_c, cap)
    fig4 = next(c for c in report.claims if c.figure == "Fig. 4")
    assert fig4.verdict == expected and f"cap {cap}" in fig4.measured
    # the replay reproduces the flown slot's objective when it ran to the same tolerance
    replay = conv["replay"]
    assert set(replay) == {str(k) for k in sizes.convergence_slots}
    for curves in replay.values():
        n = len(curves["objective (J)"])
        assert n >= 1 and len(curves["energy (J)"]) == n == len(curves["disguise f (m^2)"])
        assert all(np.isfinite(curves["objective (J)"]))
    assert "fig04_convergence_terms" in report.figures
    assert "fig05_iterations_trajectories" in report.figures
    # the offline comparison is run twice, and the non-binding one does not bind
    off = report.results["offline"]
    assert off["reserve non-binding"]["offline (0.4, 0.6)"]["plan_terms"][
        "reserve_binding_fraction"] == 0.0
    seeds = {r["seed"] for k, r in off["reserve non-binding"].items() if k.startswith("online #")}
    assert len(seeds) == sizes.seeds
    for name in ("fig14_offline_convergence", "fig15_offline_iterations",
                 "fig16_offline_trajectories_nonbinding", "fig17_offline_objectives"):
        assert name in report.figures
    fig11 = [c for c in report.claims if c.figure == "Fig. 11" and "more often" in c.claim]
    for c, setup in zip(fig11, catalogue.SETUPS, strict=True):
        w = report.results["weights"][setup]
        order = ("(1, 0)", "(0.4, 0.6)", "(0, 1)")
        expected = verdicts.trend_verdict(
            [w[k]["disguise_vertical_m2"] for k in order],
            [w[k]["shape"]["altitude_reversals_per_10s"] for k in order],
            w["No Disguise"]["disguise_vertical_m2"],
            w["No Disguise"]["shape"]["altitude_reversals_per_10s"])
        assert c.verdict == expected and c.setup.startswith(setup)
