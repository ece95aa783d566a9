"""`shadowwing plan` as a subprocess: files written, energy re-derivable from the CSV."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from importlib import resources

import numpy as np
import pytest

from planner.power import propulsion_power_w
from planner.summary import (
    SUMMARY_SCHEMA_VERSION,
    TRAJECTORY_COLUMNS,
    TRAJECTORY_SCHEMA_VERSION,
)
from service.scenario_files import load_scenario

CLI = [sys.executable, "-m", "service.cli"]


def _short_toml(tmp_path):
    text = resources.files("service.scenarios").joinpath("paper-linear.toml").read_text()
    for old, new in (("duration_s = 30.0", "duration_s = 3.0"), ("horizon = 100", "horizon = 20"),
                     ('name = "paper-linear"', 'name = "short"')):
        assert old in text
        text = text.replace(old, new, 1)
    path = tmp_path / "short.toml"
    path.write_text(text)
    return path


def _run(*args, timeout=300):
    return subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("plan")
    scenario = _short_toml(tmp)
    out = tmp / "out"
    proc = _run("plan", "--scenario", str(scenario), "--out", str(out), "--quiet")
    return scenario, out, proc


def test_plan_writes_all_files(planned):
    _, out, proc = planned
    assert proc.returncode == 0, proc.stderr
    for name in ("trajectory.csv", "trajectory.meta.json", "summary.json", "trajectory_3d.png",
                 "relative_2d.png", "battery.png", "per_slot.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert "energy used" in proc.stdout


def test_summary_energy_matches_csv(planned):
    scenario_path, out, proc = planned
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    with (out / "trajectory.csv").open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert tuple(rows[0]) == TRAJECTORY_COLUMNS
    assert len(rows) == summary["slots"] + 1 == 16
    scenario = load_scenario(str(scenario_path))
    t = np.array([float(r["t_s"]) for r in rows])
    v = np.array([[float(r[c]) for c in ("vx_m_s", "vy_m_s", "vz_m_s")] for r in rows])
    a = np.array([[float(r[c]) for c in ("ax_m_s2", "ay_m_s2", "az_m_s2")] for r in rows])
    energy = float(np.sum(propulsion_power_w(v[:-1], a[:-1], scenario.vehicle.airframe,
                                             "clip") * np.diff(t)))
    assert summary["energy_used_J"] == pytest.approx(energy, rel=1e-9)
    battery = np.array([float(r["battery_J"]) for r in rows])
    assert summary["battery_min_J"] == pytest.approx(float(battery.min()))
    assert summary["model_check"]["agree"] is True
    # the seed actually used (the scenario's: no --seed given), versioned files
    assert summary["seed"] == scenario.seed and summary["seed_given"] is None
    assert summary["schema_version"] == SUMMARY_SCHEMA_VERSION
    meta = json.loads((out / "trajectory.meta.json").read_text())
    assert meta["schema_version"] == TRAJECTORY_SCHEMA_VERSION
    assert tuple(meta["columns"]) == TRAJECTORY_COLUMNS == tuple(meta["units"])
    for key in ("violations", "plan_latency_ms", "sca_iterations", "slack_used", "notes",
                "reserve_unreachable", "objective_J", "disguise_m2"):
        assert key in summary
    assert summary["horizon"] == 20 and summary["scenario"] == "short"


def test_unknown_scenario_exits_2(tmp_path):
    proc = _run("plan", "--scenario", "no-such-mission", "--out", str(tmp_path / "o"))
    assert proc.returncode == 2
    assert "unknown scenario" in proc.stderr and "paper-linear" in proc.stderr
    assert not (tmp_path / "o").exists()


def test_bad_toml_and_bad_mu_exit_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[planner]\nhorizonn = 20\n")
    proc = _run("plan", "--scenario", str(bad), "--out", str(tmp_path / "o"))
    assert proc.returncode == 2 and "horizonn" in proc.stderr and "bad.toml" in proc.stderr
    proc = _run("plan", "--mu", "0.4", "--out", str(tmp_path / "o"))
    assert proc.returncode == 2 and "--mu" in proc.stderr
