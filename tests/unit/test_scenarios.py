"""Built-in scenario files and the scenario loader."""

from __future__ import annotations

import dataclasses
import tomllib
from importlib import resources
from pathlib import Path

import pytest

from planner.scenarios import MonitorStart, ScenarioHome, key_reference
from planner.settings import (
    BatterySettings,
    FixedWingSettings,
    ForecastSettings,
    PlannerSettings,
    RotaryWingSettings,
    SolarSettings,
    file_key,
)
from planner.targets import TargetSpec
from service.daemon.config import ConfigError, config_from_mapping
from service.scenario_files import (
    ScenarioError,
    builtin_names,
    load_scenario,
    scenario_from_document,
)

ROOT = Path(__file__).resolve().parents[2]

SECTIONS = {"planner": PlannerSettings, "fixed_wing": FixedWingSettings,
            "solar": SolarSettings, "battery": BatterySettings,
            "rotary_wing": RotaryWingSettings, "home": ScenarioHome, "start": MonitorStart,
            "target": TargetSpec, "forecast": ForecastSettings}
OPTIONAL_NONE = {("planner", "time_budget_s"), ("start", "battery_J")}  # TOML has no null


def _raw(name: str) -> dict:
    text = resources.files("service.scenarios").joinpath(f"{name}.toml").read_text()
    return tomllib.loads(text)


def test_builtin_names_are_the_paper_missions():
    assert set(builtin_names()) >= {"paper-linear", "paper-sinusoid", "paper-random",
                                    "paper-linear-90s"}


@pytest.mark.parametrize("name", builtin_names())
def test_every_builtin_loads_and_lists_every_field(name):
    scenario = load_scenario(name)
    assert scenario.name == name
    assert scenario.description
    raw = _raw(name)
    assert set(raw["scenario"]) == {"name", "description", "duration_s", "seed"}
    for section, cls in SECTIONS.items():
        listed = set(raw[section])
        expected = {file_key(f.name) for f in dataclasses.fields(cls)}
        missing = expected - listed - {key for sec, key in OPTIONAL_NONE if sec == section}
        assert not missing, f"{name}: [{section}] does not list {sorted(missing)}"
    # start inside the distance band and above the floor (a feasible first slot)
    target = scenario.target
    start = scenario.start
    dist = ((start.x_m - target.start_x_m) ** 2 + (start.y_m - target.start_y_m) ** 2
            + (start.z_m - target.altitude_m) ** 2) ** 0.5
    assert scenario.planner.d_min_m <= dist <= scenario.planner.d_max_m
    assert start.z_m >= scenario.planner.z_min_m


def test_paper_linear_matches_section_v():
    s = load_scenario("paper-linear")
    assert s.duration_s == 30.0 and s.planner.slot_s == 0.2 and s.slots == 150
    assert s.planner.horizon == 100
    assert (s.planner.d_min_m, s.planner.d_max_m) == (3.0, 20.0)
    assert (s.planner.mu_horizontal, s.planner.mu_vertical) == (0.4, 0.6)
    assert (s.target.kind, s.target.speed_m_s, s.target.heading_deg) == ("linear", 9.0, 90.0)
    assert s.target.altitude_m == 100.0 and s.planner.z_min_m == 101.0
    assert (s.start.x_m, s.start.y_m, s.start.z_m) == (-3.0, 0.0, 102.0)
    assert (s.start.vx_m_s, s.start.vy_m_s, s.start.vz_m_s) == (9.0, 0.0, 0.0)


def test_paper_linear_90s_matches_fig_22():
    s = load_scenario("paper-linear-90s")
    assert s.duration_s == 90.0 and s.slots == 450
    assert (s.planner.d_min_m, s.planner.d_max_m) == (20.0, 100.0)


def test_unknown_name_lists_builtins():
    with pytest.raises(ScenarioError) as info:
        load_scenario("paper-lnear")
    message = str(info.value)
    assert "paper-lnear" in message
    for name in builtin_names():
        assert name in message


def test_missing_file_is_named(tmp_path):
    path = tmp_path / "absent.toml"
    with pytest.raises(ScenarioError, match="absent.toml"):
        load_scenario(str(path))


def _copy_with(tmp_path, old: str, new: str, file_name: str = "mine.toml"):
    text = resources.files("service.scenarios").joinpath("paper-linear.toml").read_text()
    assert old in text
    path = tmp_path / file_name
    path.write_text(text.replace(old, new, 1))
    return path


def test_unknown_key_names_file_section_and_key(tmp_path):
    path = _copy_with(tmp_path, "d_max_m = 20.0", "d_max_m = 20.0\nd_maxx_m = 5.0")
    with pytest.raises(ScenarioError) as info:
        load_scenario(str(path))
    message = str(info.value)
    assert "mine.toml" in message and "d_maxx_m" in message and "[planner]" in message


def test_unknown_section_is_named(tmp_path):
    path = _copy_with(tmp_path, "[battery]", "[batery]\nx = 1\n\n[battery]")
    with pytest.raises(ScenarioError, match="batery"):
        load_scenario(str(path))


def test_unknown_scenario_key_is_named(tmp_path):
    path = _copy_with(tmp_path, "seed = 0 ", "seeed = 0 ")
    with pytest.raises(ScenarioError, match="seeed"):
        load_scenario(str(path))


def test_bad_value_names_key(tmp_path):
    path = _copy_with(tmp_path, "a_max_m_s2 = 4.0", "a_max_m_s2 = -4.0")
    with pytest.raises(ScenarioError, match="a_max_m_s2"):
        load_scenario(str(path))
    path = _copy_with(tmp_path, 'kind = "linear"', 'kind = "zigzag"')
    with pytest.raises(ScenarioError, match="target.kind"):
        load_scenario(str(path))
    path = _copy_with(tmp_path, "horizon = 100", 'horizon = "long"')
    with pytest.raises(ScenarioError, match="planner.horizon"):
        load_scenario(str(path))


def test_bad_toml_names_file_and_line(tmp_path):
    path = _copy_with(tmp_path, "horizon = 100", "horizon = = 100")
    with pytest.raises(ScenarioError) as info:
        load_scenario(str(path))
    assert "mine.toml" in str(info.value) and "line" in str(info.value)


def test_user_file_round_trips(tmp_path):
    path = _copy_with(tmp_path, "horizon = 100", "horizon = 40", file_name="short.toml")
    text = path.read_text().replace("duration_s = 30.0", "duration_s = 4.0")
    text = text.replace('name = "paper-linear"', 'name = "short-test"')
    text = text.replace("# battery_J = 4000.0", "battery_J = 3500.0")
    path.write_text(text)
    user = load_scenario(str(path))
    builtin = load_scenario("paper-linear")
    assert user.name == "short-test"
    assert user.planner.horizon == 40 and user.duration_s == 4.0 and user.slots == 20
    assert user.start.battery_j == 3500.0
    # every other value equals the built-in it was copied from
    assert dataclasses.replace(user.planner, horizon=100) == builtin.planner
    assert user.vehicle == builtin.vehicle and user.target == builtin.target
    assert user.forecast == builtin.forecast and user.rotary == builtin.rotary


def test_forecast_max_outliers_is_checked_and_reaches_the_missions_filter(tmp_path,
                                                                          monkeypatch):
    for bad in ("0", "1.5", "true", "101"):
        path = _copy_with(tmp_path, "max_outliers = 5", f"max_outliers = {bad}")
        with pytest.raises(ScenarioError, match="max_outliers"):
            load_scenario(str(path))
    path = _copy_with(tmp_path, "max_outliers = 5", "max_outliers = 2")
    scenario = load_scenario(str(path))
    assert scenario.forecast.max_outliers == 2
    import planner.mission as mission

    seen = {}

    class Built(Exception):
        pass

    def forecaster(settings, trajectory, seed, tuning=None):
        seen["tuning"] = tuning
        raise Built

    monkeypatch.setattr(mission, "TargetForecaster", forecaster)
    with pytest.raises(Built):
        next(mission.closed_loop(scenario, planner=None, slots=1))
    assert seen["tuning"].max_outliers == 2


def test_scenarios_md_key_reference_is_generated_from_the_code():
    text = (ROOT / "docs" / "scenarios.md").read_text(encoding="utf-8")
    begin, end = "<!-- scenario-keys:begin -->\n", "<!-- scenario-keys:end -->"
    assert begin in text and end in text
    embedded = text.split(begin, 1)[1].split(end, 1)[0]
    assert embedded.strip() == key_reference().strip(), (
        "docs/scenarios.md's key reference is out of date; regenerate it with\n  python -c "
        "'from planner.scenarios import key_reference; print(key_reference())'")
    for section, cls in SECTIONS.items():
        table = embedded.split(f"### [{section}]\n", 1)[1].split("### [", 1)[0]
        for f in dataclasses.fields(cls):
            assert f"| `{file_key(f.name)}` |" in table, (section, f.name)


@pytest.mark.parametrize("table", [
    {"planner": {"horizon": 1}},
    {"planner": {"horizon": 3000}},
    {"planner": {"horizon": 10.0}},
    {"planner": {"d_min_m": 30.0}},
    {"planner": {"rejoin_enter_m": 3.0}},
    {"planner": {"method": "ipopt"}},
    {"planner": {"slack_penalty_energy_per_j": 1.0}},
    {"planner": {"margin_sigmas": float("nan")}},
    {"fixed_wing": {"bank_max_deg": 90}},
    {"fixed_wing": {"v_min_m_s": 40.0}},
    {"solar": {"bound": "chord"}},
    {"battery": {"consumable_fraction": True}},
    {"battery": {"capacity_Wh": 5.0}},
])
def test_a_shared_table_fails_alike_in_a_scenario_and_a_daemon_config(table):
    """One loader behind both files: the same [planner] / [fixed_wing] / [solar] /
    [battery] table is refused by both with the same `section.key: reason`."""
    with pytest.raises(ScenarioError) as scenario_err:
        scenario_from_document(table, "s.toml")
    with pytest.raises(ConfigError) as config_err:
        config_from_mapping(table, "d.toml")
    reason = str(config_err.value).removeprefix("d.toml: ")
    assert str(scenario_err.value) == f"s.toml: {reason}"
    section, key = next(iter(table.items()))
    assert config_err.value.key == f"{section}.{next(iter(key))}"
