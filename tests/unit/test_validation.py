"""Strict input validation: every scenario value is checked against its annotated type,
non-finite numbers are rejected, the unit-suffix convention is enforced, and bad input
reaches the user as exit code 2 with one line naming the key (never a traceback)."""

from __future__ import annotations

import copy
import enum
import json
import math
import pickle
import re
import tomllib
import types
from importlib import resources

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from planner.scenarios import MonitorStart, Scenario
from planner.settings import (
    PlannerSettings,
    PowerMode,
    SettingsError,
    SolarSettings,
    VehicleModel,
    file_key,
)
from planner.targets import TargetSpec
from service import cli
from service.scenario_files import ScenarioError, load_scenario_text, scenario_from_document


def _base() -> dict:
    text = resources.files("service.scenarios").joinpath("paper-linear.toml").read_text()
    return tomllib.loads(text)


BASE = _base()


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {_toml_value(v)}"
                               for k, v in value.items()) + "}"
    raise TypeError(value)


def to_toml(doc: dict) -> str:
    lines = []
    for section, table in doc.items():
        if not isinstance(table, dict):
            lines.insert(0, f"{json.dumps(section)} = {_toml_value(table)}")
            continue
        lines.append(f"[{json.dumps(section)}]")
        lines += [f"{json.dumps(k)} = {_toml_value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


def _load(doc: dict) -> Scenario:
    return load_scenario_text(to_toml(doc), "doc.toml")


# ---- the reported cases, each of which was accepted before ------------------------------

@pytest.mark.parametrize("section, key, value, named", [
    ("start", "battery_J", "full", "start.battery_J"),
    ("scenario", "seed", 1.7, "scenario.seed"),
    ("scenario", "duration_s", "30", "scenario.duration_s"),
    ("scenario", "name", 3, "scenario.name"),
    ("planner", "mu_horizontal", math.nan, "planner.mu_horizontal"),
    ("planner", "z_min_m", math.nan, "planner.z_min_m"),
    ("planner", "time_budget_s", math.nan, "planner.time_budget_s"),
    ("planner", "time_budget_s", "soon", "planner.time_budget_s"),
    ("planner", "horizon", True, "planner.horizon"),
    ("planner", "horizon", 100.0, "planner.horizon"),
    ("target", "heading_deg", math.nan, "target.heading_deg"),
    ("target", "speed_m_s", math.inf, "target.speed_m_s"),
    ("target", "waypoints", [[0.0, "a"]], "target.waypoints: [0][1]"),
    ("target", "waypoints", 5, "target.waypoints"),
    ("home", "alt_m", math.nan, "home.alt_m"),
    ("home", "alt_m", 1e5, "home.alt_m"),
    ("battery", "capacity_J", -math.inf, "battery.capacity_J"),
    ("planner", "power_mode", "regen", "planner.power_mode"),
])
def test_bad_value_is_one_line_naming_the_key(section, key, value, named):
    doc = copy.deepcopy(BASE)
    doc[section][key] = value
    with pytest.raises(ScenarioError) as info:
        _load(doc)
    message = str(info.value)
    assert named in message and "\n" not in message


def test_unit_suffix_in_the_other_case_names_the_right_spelling():
    doc = copy.deepcopy(BASE)
    doc["battery"]["capacity_j"] = doc["battery"].pop("capacity_J")
    with pytest.raises(ScenarioError, match="write capacity_J"):
        _load(doc)
    assert file_key("irradiance_w_m2") == "irradiance_W_m2"
    assert file_key("slack_penalty_energy_per_j") == "slack_penalty_energy_per_J"
    assert file_key("d_min_m") == "d_min_m"


def test_none_default_fields_are_type_checked_and_enums_parsed_once():
    doc = copy.deepcopy(BASE)
    doc["start"]["battery_J"] = 3500
    doc["planner"]["time_budget_s"] = 1
    s = _load(doc)
    assert s.start.battery_j == 3500.0 and isinstance(s.start.battery_j, float)
    assert s.planner.time_budget_s == 1.0
    assert s.planner.power_mode is PowerMode.CLIP
    assert s.seed == 0 and isinstance(s.seed, int)


def test_direct_construction_rejects_nan():
    with pytest.raises(SettingsError, match="mu_vertical"):
        PlannerSettings(mu_vertical=math.nan)
    with pytest.raises(SettingsError, match="home.alt_m"):
        VehicleModel(home_alt_m=math.nan)
    with pytest.raises(SettingsError, match="efficiency"):
        SolarSettings(efficiency=math.nan)


def test_sections_built_from_code_are_checked_with_the_file_rules():
    """check_fields applies each key's declared type and range to a section built in
    code, with the same one-line `section.key: reason` a file gets."""
    with pytest.raises(SettingsError) as info:
        MonitorStart(battery_j=-1.0)
    assert str(info.value) == "start.battery_J: must be >= 0, got -1.0"
    assert (info.value.key, info.value.reason) == ("start.battery_J", "must be >= 0, got -1.0")
    with pytest.raises(SettingsError, match=r"^target\.kind: must be one of linear, "):
        TargetSpec(kind="zigzag")
    with pytest.raises(SettingsError, match=r"^planner\.horizon: must be an integer, got 1\.5"):
        PlannerSettings(horizon=1.5)
    assert PlannerSettings(slot_s=1).slot_s == 1.0 and isinstance(PlannerSettings(slot_s=1)
                                                                  .slot_s, float)
    assert PlannerSettings(power_mode="abs").power_mode is PowerMode.ABS
    # the errors survive a process boundary (the planner worker's)
    err = pickle.loads(pickle.dumps(SettingsError("planner.horizon", "must be in 2..2000")))
    assert str(err) == "planner.horizon: must be in 2..2000"


# ---- the property: load, or one line naming a key ---------------------------------------

_SCALARS = st.one_of(
    st.booleans(), st.integers(-10**6, 10**6), st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8), st.sampled_from(["clip", "imm", "linear", "paper", "tangent"]))
_VALUES = st.one_of(_SCALARS, st.lists(_SCALARS, max_size=3),
                    st.lists(st.lists(_SCALARS, max_size=4), max_size=3),
                    st.dictionaries(st.text(min_size=1, max_size=4), _SCALARS, max_size=2))
_KEYS = [(sec, key) for sec, table in BASE.items() for key in table]
_SECS = "|".join(BASE)
NAMED = re.compile(rf"\b({_SECS})\.[A-Za-z_]|\[({_SECS})\]|unknown section|line \d+")


@st.composite
def documents(draw):
    doc = copy.deepcopy(BASE)
    changed = []
    for _ in range(draw(st.integers(1, 3))):
        choice = draw(st.integers(0, 9))
        if choice < 7:  # change a known key's value
            sec, key = draw(st.sampled_from(_KEYS))
            if isinstance(doc[sec], dict):
                doc[sec][key] = draw(_VALUES)
        elif choice < 8:  # drop a key
            sec, key = draw(st.sampled_from(_KEYS))
            if isinstance(doc[sec], dict):
                doc[sec].pop(key, None)
        elif choice < 9:  # an unknown or mis-cased key
            sec = draw(st.sampled_from(sorted(BASE)))
            key = draw(st.one_of(st.text(min_size=1, max_size=6),
                                 st.sampled_from(["capacity_j", "battery_j", "Seed"])))
            if isinstance(doc[sec], dict):
                doc[sec][key] = draw(_VALUES)
        else:  # a section replaced by a value
            sec = draw(st.sampled_from(sorted(BASE)))
            doc[sec] = draw(_SCALARS)
        changed.append(sec)
    return doc, changed


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(documents())
def test_every_document_loads_or_fails_with_one_line_naming_a_key(case):
    doc, changed = case
    text = to_toml(doc)
    try:
        scenario = load_scenario_text(text, "doc.toml")
    except ScenarioError as exc:
        message = str(exc)
        assert "\n" not in message and message.startswith("doc.toml: ")
        # names a key (section.key), a section ([section]), or the TOML line
        assert NAMED.search(message.removeprefix("doc.toml: ")), message
        return
    assert isinstance(scenario, Scenario)
    # what loaded is exactly what the document says, with its type (nothing coerced)
    objects = {"scenario": scenario, "planner": scenario.planner,
               "fixed_wing": scenario.vehicle.airframe, "solar": scenario.vehicle.solar,
               "battery": scenario.vehicle.battery, "rotary_wing": scenario.rotary,
               "home": types.SimpleNamespace(alt_m=scenario.vehicle.home_alt_m),
               "start": scenario.start, "target": scenario.target,
               "forecast": scenario.forecast}
    for sec, table in doc.items():
        for key, value in table.items():
            loaded = getattr(objects[sec], key.lower())
            if (sec, key) == ("planner", "time_budget_s") and value == 0:
                assert loaded is None
                continue
            plain = _plain(loaded)
            assert plain == value, (sec, key, plain, value)
            assert type(plain) is type(value) or (type(plain) is float and type(value) is int)


def _plain(value):
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    if isinstance(value, enum.Enum):
        return value.value
    return value


@settings(max_examples=100, deadline=None)
@given(documents())
def test_mapping_level_never_raises_anything_else(case):
    doc, _ = case
    try:
        scenario_from_document(doc, "doc")
    except ScenarioError as exc:
        assert "\n" not in str(exc)


# ---- exit 2 from the command line --------------------------------------------------------

def _bad_file(tmp_path) -> str:
    doc = copy.deepcopy(BASE)
    doc["start"]["battery_J"] = "full"
    path = tmp_path / "bad.toml"
    path.write_text(to_toml(doc))
    return str(path)


@pytest.mark.parametrize("argv", [
    ["plan", "--out", "{out}", "--quiet", "--no-plots", "--scenario", "{bad}"],
    ["plan", "--out", "{out}", "--quiet", "--no-plots", "--scenario", "no-such-scenario"],
    ["bench", "--horizons", "8", "--slots", "2", "--scenario", "{bad}"],
    ["bench", "--horizons", "8", "--slots", "2", "--scenario", "no-such-scenario"],
    ["bench", "--horizons", "8", "--slots", "2", "--sca-tol", "nan"],
    ["bench", "--horizons", "8", "--slots", "2", "--time-budget", "inf"],
    ["bench", "--horizons", "8", "--slots", "0"],
])
def test_cli_exits_2_with_one_line(tmp_path, capsys, argv):
    bad = _bad_file(tmp_path)
    argv = [a.format(out=tmp_path / "out", bad=bad) for a in argv]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err and "\n" not in err and "Traceback" not in err
    if "{bad}" in " ".join(argv) or bad in argv:
        assert "start.battery_J" in err
