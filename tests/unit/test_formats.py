"""Versioned formats (docs/formats.md): tracks carry schema_version, a decoder rejects a
version it does not know, and the documented unit convention holds for every key."""

from __future__ import annotations

import dataclasses
import json
import re

import pytest

from planner.scenarios import MonitorStart, ScenarioHead, ScenarioHome
from planner.settings import (
    BatterySettings,
    FixedWingSettings,
    ForecastSettings,
    PlannerSettings,
    RotaryWingSettings,
    SolarSettings,
    file_key,
)
from planner.summary import TRAJECTORY_COLUMNS
from planner.targets import TargetSpec
from wire.tracks import TRACK_SCHEMA_VERSION, TrackSchemaError, decode_track, encode_track


def test_track_payload_carries_its_version_and_unknown_versions_are_rejected():
    payload = encode_track("t1", 100.0, -35.0, 149.0, 600.0)
    assert json.loads(payload)["schema_version"] == TRACK_SCHEMA_VERSION == 1
    obj = json.loads(payload)
    del obj["schema_version"]  # a version-1 publisher that predates the key
    assert decode_track(json.dumps(obj).encode()).alt_m == 600.0
    for bad in (2, 0, "1", 1.0, True):
        obj["schema_version"] = bad
        with pytest.raises(TrackSchemaError, match="schema_version"):
            decode_track(json.dumps(obj).encode())


_LOWER_UNIT = re.compile(r"(^|_)(j|w)(_|$)")
_UPPER_UNIT = re.compile(r"(^|_)(J|W)(_|$)")


@pytest.mark.parametrize("cls", [PlannerSettings, FixedWingSettings, SolarSettings,
                                 BatterySettings, RotaryWingSettings, MonitorStart,
                                 TargetSpec, ForecastSettings, ScenarioHead, ScenarioHome])
def test_every_scenario_key_follows_the_unit_convention(cls):
    for f in dataclasses.fields(cls):
        key = file_key(f.name)
        assert not _LOWER_UNIT.search(key), key


def test_output_columns_follow_the_unit_convention():
    assert not any(_LOWER_UNIT.search(c) for c in TRAJECTORY_COLUMNS)
    assert any(_UPPER_UNIT.search(c) for c in TRAJECTORY_COLUMNS)  # battery_J
