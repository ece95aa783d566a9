"""planner.summary on a synthetic mission flown with the paper's dynamics (1a)-(1b)."""

from __future__ import annotations

import csv
import dataclasses
import io
import json

import numpy as np
import pytest
from matplotlib.figure import Figure

from planner.mission import advance, run_mission
from planner.power import battery_trace_j, propulsion_power_w, solar_power_w
from planner.sca import rollout
from planner.scenarios import Scenario
from planner.settings import BatterySettings, VehicleModel
from planner.summary import (
    SUMMARY_SCHEMA_VERSION,
    TRAJECTORY_COLUMNS,
    per_slot,
    summarize,
    trajectory_rows,
)
from planner.targets import TargetTrajectory
from planner.types import MissionLog, Plan, PlanResult, PlanStatus
from service.outputs import write_json, write_trajectory_csv
from service.research import plots

SLOTS = 60
DT = 0.2


def _fly(accels: np.ndarray, q0, v0) -> tuple[np.ndarray, np.ndarray]:
    plan = rollout(np.asarray(q0, dtype=float), np.asarray(v0, dtype=float), accels, DT)
    return plan.position_m, plan.velocity_m_s


def _result(i: int, status=PlanStatus.CONVERGED, slack_d=0.0, slack_e=0.0) -> PlanResult:
    plan = Plan(np.zeros((6, 3)), np.zeros((6, 3)), np.zeros((5, 3)))
    return PlanResult(status=status, plan=plan, objective_j=1.0, energy_j=1.0, disguise_m2=1.0,
                      iterations=5 + i % 4, solve_time_s=0.01 * (1 + i % 10),
                      solver_time_s=0.005, slack_dist_m=slack_d, slack_energy_j=slack_e)


def make_log(scenario: Scenario, accels: np.ndarray | None = None) -> MissionLog:
    """A mission log built the way a mission runner must build it, from a known flight."""
    rng = np.random.default_rng(3)
    if accels is None:
        # gentle weave and climb/descent, inside every bound
        t = np.arange(SLOTS) * DT
        accels = np.column_stack([0.3 * np.sin(0.7 * t), 1.2 * np.cos(0.9 * t),
                                  0.8 * np.sin(1.3 * t)]) + 0.05 * rng.standard_normal((SLOTS, 3))
    s = scenario.start
    q, v = _fly(accels, (s.x_m, s.y_m, s.z_m), (s.vx_m_s, s.vy_m_s, s.vz_m_s))
    t_rows = np.arange(SLOTS + 1) * DT
    target = TargetTrajectory(scenario.target, SLOTS * DT).position_m(t_rows)
    power = propulsion_power_w(v[:-1], accels, scenario.vehicle.airframe)
    harvest = solar_power_w(q[:-1, 2], scenario.vehicle.solar)
    batt = scenario.vehicle.battery
    results = [_result(i) for i in range(SLOTS)]
    results[7] = _result(7, PlanStatus.FALLBACK)
    results[11] = _result(11, slack_d=0.4)
    results[12] = _result(12, slack_e=12.5)
    # the slot loop's own record: one planner.mission.advance per slot
    loop_q, loop_e = [q[0]], [batt.capacity_j]
    qk, vk, ek = q[0], v[0], batt.capacity_j
    for a in accels:
        qk, vk, ek = advance(qk, vk, ek, a, scenario)
        loop_q.append(qk)
        loop_e.append(ek)
    return MissionLog(
        slot_s=DT, t_s=t_rows, position_m=q, velocity_m_s=v,
        accel_m_s2=np.vstack([accels, np.zeros((1, 3))]), target_m=target,
        battery_j=battery_trace_j(power, harvest, DT, batt),
        battery_no_harvest_j=battery_trace_j(power, np.zeros_like(harvest), DT, batt),
        power_w=power, harvest_w=harvest, results=results,
        notes=["battery reserve cannot be kept: test note"], reserve_unreachable=True,
        seed=11, position_loop_m=np.array(loop_q), battery_loop_j=np.array(loop_e))


@pytest.fixture
def scenario() -> Scenario:
    return Scenario(duration_s=SLOTS * DT)


def _energy_from_csv(path, scenario: Scenario) -> float:
    with path.open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert tuple(rows[0]) == TRAJECTORY_COLUMNS
    t = np.array([float(r["t_s"]) for r in rows])
    v = np.array([[float(r[c]) for c in ("vx_m_s", "vy_m_s", "vz_m_s")] for r in rows])
    a = np.array([[float(r[c]) for c in ("ax_m_s2", "ay_m_s2", "az_m_s2")] for r in rows])
    dt = np.diff(t)
    # the last row is the end state: no slot, no energy
    power = propulsion_power_w(v[:-1], a[:-1], scenario.vehicle.airframe, "clip")
    return float(np.sum(power * dt))


def test_energy_matches_independent_recompute_from_csv(tmp_path, scenario):
    log = make_log(scenario)
    summary = summarize(log, scenario, "fixed-wing")
    path = tmp_path / "trajectory.csv"
    write_trajectory_csv(path, trajectory_rows(log))
    assert summary["energy_used_J"] == pytest.approx(_energy_from_csv(path, scenario), rel=1e-9)
    assert summary["slots"] == SLOTS
    assert len(trajectory_rows(log)) == SLOTS + 1
    # the summary is JSON-writable
    write_json(tmp_path / "summary.json", summary)
    assert json.loads((tmp_path / "summary.json").read_text())["slots"] == SLOTS


def test_model_check_compares_against_the_slot_loop():
    """A real mission agrees with its own slot loop; a log whose booking does not match
    what the loop flew (another home altitude in the harvest, another acceleration in
    one slot) is caught."""
    sc = dataclasses.replace(Scenario(duration_s=1.0),
                             planner=dataclasses.replace(Scenario().planner, horizon=8,
                                                         time_budget_s=None))
    log = run_mission(sc, max_iter=2)
    check = summarize(log, sc)["model_check"]
    assert check["agree"], check
    # the summary books the harvest at 1500 m AMSL, the loop flew at a sea-level home
    high = dataclasses.replace(sc, vehicle=dataclasses.replace(sc.vehicle, home_alt_m=1500.0))
    check = summarize(log, high)["model_check"]
    assert not check["agree"] and check["battery_max_abs_diff_J"] > 0.1
    # a log that records another acceleration than the loop flew in slot 2
    accel = log.accel_m_s2.copy()
    accel[2] += np.array([0.0, 0.5, 0.0])
    flown = rollout(log.position_m[0], log.velocity_m_s[0], accel[:-1], log.slot_s)
    lying = dataclasses.replace(log, accel_m_s2=accel, position_m=flown.position_m,
                                velocity_m_s=flown.velocity_m_s)
    check = summarize(lying, sc)["model_check"]
    assert not check["agree"] and check["position_max_abs_diff_m"] > 0.001
    # without a loop record there is nothing independent to compare: no check
    bare = dataclasses.replace(log, position_loop_m=None, battery_loop_j=None)
    assert summarize(bare, sc)["model_check"] is None


def test_energy_used_is_always_the_clipped_figure_beside_the_modes_own(scenario):
    """In signed mode a descent's negative F V is not energy saved: energy_used_J stays
    sum max(0, F V) delta and the mode's figure is reported beside it."""
    t = np.arange(SLOTS) * DT
    dive = np.where((t % 3.2) < 1.6, -3.5, 3.5)  # dive, then pull out while still sinking
    accels = np.column_stack([np.zeros(SLOTS), np.zeros(SLOTS), dive])
    signed = dataclasses.replace(scenario, planner=dataclasses.replace(
        scenario.planner, power_mode="signed"))
    log = make_log(signed, accels)
    s = summarize(log, signed)
    v, a = log.velocity_m_s[:-1], log.accel_m_s2[:-1]
    fv = propulsion_power_w(v, a, signed.vehicle.airframe, "signed")
    assert np.any(fv < 0)  # the flight has regenerating slots
    assert s["energy_used_J"] == pytest.approx(float(np.sum(np.maximum(fv, 0.0)) * DT))
    assert s["energy_mode_J"] == pytest.approx(float(np.sum(fv) * DT))
    assert s["energy_mode_J"] < s["energy_used_J"] and s["power_mode"] == "signed"
    assert summarize(log, scenario)["energy_mode_J"] is None  # clip: one figure


def test_mechanical_energy_change_seed_and_schema_version(scenario):
    log = make_log(scenario)
    s = summarize(log, scenario)
    m, g = scenario.vehicle.airframe.mass_kg, scenario.vehicle.airframe.gravity_m_s2
    q, v = log.position_m, log.velocity_m_s
    expected = m * g * (q[-1, 2] - q[0, 2]) + 0.5 * m * (v[-1] @ v[-1] - v[0] @ v[0])
    assert abs(expected) > 1.0
    assert s["mechanical_energy_change_J"] == pytest.approx(expected)
    assert s["seed"] == 11
    assert s["schema_version"] == SUMMARY_SCHEMA_VERSION


def test_disguise_and_objective_definitions(scenario):
    log = make_log(scenario)
    summary = summarize(log, scenario)
    mu1, mu2 = 0.4, 0.6
    total = 0.0
    for k in range(1, SLOTS + 1):  # eq. (3) on the true target, slot end rows
        dx = log.position_m[k, 0] - log.target_m[k, 0]
        dy = log.position_m[k, 1] - log.target_m[k, 1]
        dz = log.position_m[k, 2] - log.position_m[k - 1, 2]
        total += mu1 * (dx * dx + dy * dy) + mu2 * dz * dz
    assert summary["disguise_m2"] == pytest.approx(total, rel=1e-12)
    assert summary["objective_J"] == pytest.approx(summary["energy_used_J"] - DT * total)
    other = summarize(log, scenario, mu=(1.0, 0.0))
    assert other["disguise_m2"] == pytest.approx(summary["disguise_horizontal_m2"])
    harvested = float(np.sum(solar_power_w(log.position_m[:-1, 2], scenario.vehicle.solar))) * DT
    assert summary["harvested_J"] == pytest.approx(harvested)


def test_no_violation_on_a_clean_flight(scenario):
    summary = summarize(make_log(scenario), scenario)
    assert all(value == 0.0 for value in summary["violations"].values()), summary["violations"]
    assert 3.0 <= summary["dist3d_min_m"] <= summary["dist3d_max_m"] <= 20.0


def test_injected_violations_are_measured(scenario):
    log = make_log(scenario)
    af = scenario.vehicle.airframe
    # acceleration 1.5 m/s^2 above a_max in one slot
    bad = log.accel_m_s2.copy()
    bad[20] = (af.a_max_m_s2 + 1.5, 0.0, 0.0)
    assert summarize(dataclasses.replace(log, accel_m_s2=bad), scenario)["violations"][
        "accel_m_s2"] == pytest.approx(1.5)
    # a row 2 m below z_min and 4 m further than d_max from the target
    pos = log.position_m.copy()
    pos[30] = log.target_m[30] + (0.0, 0.0, -1.0)  # 1 m below the target: z_min - z = 2
    v = summarize(dataclasses.replace(log, position_m=pos), scenario)["violations"]
    assert v["alt_m"] == pytest.approx(scenario.planner.z_min_m - pos[30, 2])
    assert v["dist_m"] == pytest.approx(scenario.planner.d_min_m - 1.0)  # too close: 1 m
    pos[30] = log.target_m[30] + (24.0, 0.0, 1.5)
    v = summarize(dataclasses.replace(log, position_m=pos), scenario)["violations"]
    assert v["dist_m"] == pytest.approx(np.hypot(24.0, 1.5) - scenario.planner.d_max_m)
    # too fast, too slow, steep dive and steep climb
    vel = log.velocity_m_s.copy()
    vel[10] = (31.0, 0.0, 0.0)
    assert summarize(dataclasses.replace(log, velocity_m_s=vel), scenario)["violations"][
        "speed_m_s"] == pytest.approx(1.0)
    vel[10] = (3.0, 0.0, 0.0)
    assert summarize(dataclasses.replace(log, velocity_m_s=vel), scenario)["violations"][
        "speed_m_s"] == pytest.approx(1.0)
    vel[10] = (6.0, 0.0, -8.0)  # sin = -0.8, dive bound 0.7
    assert summarize(dataclasses.replace(log, velocity_m_s=vel), scenario)["violations"][
        "pitch"] == pytest.approx(0.1)
    vel[10] = (6.0, 0.0, 8.0)
    assert summarize(dataclasses.replace(log, velocity_m_s=vel), scenario)["violations"][
        "pitch"] == pytest.approx(0.1)


def test_reserve_violation(scenario):
    small = dataclasses.replace(
        scenario, vehicle=VehicleModel(battery=BatterySettings(capacity_j=1000.0)))
    log = make_log(small)
    summary = summarize(log, small)
    reserve = 500.0
    expected = max(0.0, reserve - float(np.min(log.battery_j)))
    assert expected > 0.0  # 12 s at ~200 W net drain empties most of 1000 J
    assert summary["reserve_J"] == reserve
    assert summary["reserve_violation_J"] == pytest.approx(expected)
    assert summary["battery_min_J"] == pytest.approx(float(np.min(log.battery_j)))
    assert summary["reserve_unreachable"] is True
    below = np.nonzero(log.battery_j < reserve)[0][0]
    assert summary["time_below_reserve_s"] == pytest.approx(log.t_s[below])
    full = make_log(scenario)  # E0 = 4000 J: 12 s of flight stays above the 2000 J reserve
    roomy = summarize(dataclasses.replace(full, reserve_unreachable=False), scenario)
    assert roomy["battery_min_J"] > 2000.0
    assert roomy["reserve_violation_J"] == 0.0 and roomy["reserve_unreachable"] is False
    assert roomy["time_below_reserve_s"] is None
    # the field decides, not the wording of the notes
    assert summarize(full, scenario)["reserve_unreachable"] is True
    worded = dataclasses.replace(full, reserve_unreachable=False,
                                 notes=["the reserve word in a note is not a flag"])
    assert summarize(worded, scenario)["reserve_unreachable"] is False


def test_planner_statistics(scenario):
    summary = summarize(make_log(scenario), scenario)
    assert summary["fallback_slots"] == 1
    assert summary["plan_status"]["converged"] == SLOTS - 1
    assert summary["slack_used"] == {"max_dist_m": 0.4, "max_energy_J": 12.5, "slots": 2}
    assert summary["plan_latency_ms"]["max"] == pytest.approx(100.0)
    assert summary["plan_latency_ms"]["min"] == pytest.approx(10.0)
    assert summary["plan_latency_ms"]["median"] == pytest.approx(55.0)
    assert summary["sca_iterations"]["max"] == 8
    assert summary["notes"] == ["battery reserve cannot be kept: test note"]


def test_per_slot_sums_to_the_summary(scenario):
    log = make_log(scenario)
    slots = per_slot(log, scenario)
    summary = summarize(log, scenario)
    assert slots["energy_j"].shape == (SLOTS,)
    assert float(np.sum(slots["objective_j"])) == pytest.approx(summary["objective_J"])


def test_rotary_wing_power_is_the_rotary_model(scenario):
    from planner.power import rotary_power_w

    log = make_log(scenario)
    summary = summarize(log, scenario, "rotary-wing")
    v = log.velocity_m_s[:-1]
    expected = rotary_power_w(np.hypot(v[:, 0], v[:, 1]), v[:, 2], scenario.rotary) * DT
    assert summary["energy_used_J"] == pytest.approx(float(np.sum(expected)))
    assert summary["violations"]["pitch"] is None


# --- service.research.plots: figures without pyplot and without touching files ---------

def _png_bytes(fig: Figure) -> int:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=50)
    return len(buf.getvalue())


def test_mission_figures_render():
    scenario = Scenario(duration_s=SLOTS * DT)
    log = make_log(scenario)
    figures = [
        plots.trajectory_3d({"a": log, "b": log}),
        plots.relative_2d(log, 3.0, 20.0),
        plots.battery(log, 2000.0, 4000.0),
        plots.per_slot_metrics(log, scenario),
        plots.convergence({"slot 1": [3.0, 2.0, 1.5]}, "conv"),
        plots.convergence_panels({"slot 1": {"objective": [3.0, 2.0]}}, "conv"),
        plots.grouped_bars({"proposed": {"energy": 1.0, "objective": -2.0}}, "bars", "J"),
        plots.pareto({"fixed-wing": ([1.0, 2.0], [3.0, 4.0], ["0.1", "0.9"])}),
        plots.batteries({"run": log}, 2000.0, "batteries"),
    ]
    for fig in figures:
        assert isinstance(fig, Figure)
        assert fig.axes, "figure has no axes"
        assert _png_bytes(fig) > 1000
    assert len(figures[0].axes[0].lines) == 3  # target + two monitors
