"""The daemon's TOML config: every error names its key in one line, the examples load,
the dict form round-trips, docs/deploy.md lists every key, and a property test over
generated documents never sees anything but a DaemonConfig or a ConfigError."""

from __future__ import annotations

import dataclasses
import json
import math
import re
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from service.daemon.config import (
    SECTIONS,
    ConfigError,
    DaemonConfig,
    MavlinkConfig,
    check_config_main,
    config_from_mapping,
    config_to_dict,
    documented_keys,
    explain,
    load_config,
)

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
LINE = re.compile(r"^(?P<src>[^\n]+?): (?P<key>[^\s:]+): (?P<why>[^\n]+)$")


def _error(doc: dict, source: str = "t.toml") -> ConfigError:
    with pytest.raises(ConfigError) as info:
        config_from_mapping(doc, source)
    message = str(info.value)
    m = LINE.match(message)
    assert m, f"not one line '<file>: <key>: <why>': {message!r}"
    assert m.group("src") == source
    return info.value


def _write(tmp_path: Path, text: str, name: str = "c.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


# -------------------------------------------------------------------- error classes


@pytest.mark.parametrize("doc, key, fragment", [
    ({"mavlnk": {}}, "mavlnk", "unknown section; allowed: ids, mavlink"),
    ({"mavlink": {"bauds": 1}}, "mavlink.bauds", "unknown key; allowed in [mavlink]: url"),
    ({"fixed_wing": {"mass": 4}}, "fixed_wing.mass", "unknown key"),
    ({"mavlink": {"baud": "57600"}}, "mavlink.baud", "must be an integer"),
    ({"mavlink": {"baud": True}}, "mavlink.baud", "must be an integer, got true"),
    ({"mavlink": {"baud": 57600.0}}, "mavlink.baud", "must be an integer"),
    ({"planner": {"horizon": False}}, "planner.horizon", "must be an integer"),
    ({"mavlink": {"url": 14550}}, "mavlink.url", "must be a string"),
    ({"ids": {"vehicle_id": 7}}, "ids.vehicle_id", "must be a string"),
    ({"log": {"json": 1}}, "log.json", "must be true or false"),
    ({"solar": {"enabled": "yes"}}, "solar.enabled", "must be true or false"),
    ({"tracks": {"max_age_s": True}}, "tracks.max_age_s", "must be a number, got true"),
    ({"tracks": {"max_age_s": "1.5"}}, "tracks.max_age_s", "must be a number"),
    ({"planner": {"mu_horizontal": math.nan}}, "planner.mu_horizontal", "finite"),
    ({"planner": {"z_min_m": math.nan}}, "planner.z_min_m", "finite"),
    ({"tracks": {"max_speed_m_s": math.inf}}, "tracks.max_speed_m_s", "finite"),
    ({"solar": {"paper_c4_W": -math.inf}}, "solar.paper_c4_W", "finite"),
    ({"solar": {"paper_c4_w": 1.0}}, "solar.paper_c4_w", "write paper_c4_W"),
    ({"fixed_wing": {"mass_kg": 10**400}}, "fixed_wing.mass_kg", "too large"),
    # None-default (float | None) fields are type-checked too
    ({"mavlink": {"battery_capacity_J": "full"}}, "mavlink.battery_capacity_J",
     "must be a number"),
    ({"mavlink": {"battery_capacity_J": math.nan}}, "mavlink.battery_capacity_J", "finite"),
    ({"planner": {"time_budget_s": "fast"}}, "planner.time_budget_s", "must be a number"),
    ({"planner": {"time_budget_s": True}}, "planner.time_budget_s", "must be a number"),
    ({"home": {"source": "config", "lat_deg": "north", "lon_deg": 1.0, "alt_m": 0.0}},
     "home.lat_deg", "must be a number"),
    ({"zenoh": {"connect": "tcp/127.0.0.1:7447"}}, "zenoh.connect", "array of strings"),
    ({"zenoh": {"listen": ["tcp/127.0.0.1:7447", 7]}}, "zenoh.listen", "[1] must be a string"),
    # enumerations
    ({"mavlink": {"flavor": "inav"}}, "mavlink.flavor", "one of auto, ardupilot, px4"),
    ({"predictor": {"kind": "ukf"}}, "predictor.kind", "one of cv-kalman, imm"),
    ({"engagement": {"reserve_action": "land"}}, "engagement.reserve_action", "one of rtl"),
    ({"adapter": {"ardupilot_strategy": "pid"}}, "adapter.ardupilot_strategy", "one of"),
    ({"adapter": {"px4_strategy": "carrot"}}, "adapter.px4_strategy", "one of"),
    ({"home": {"source": "gps"}}, "home.source", "one of autopilot, config"),
    ({"log": {"level": "verbose"}}, "log.level", "one of debug"),
    ({"planner": {"power_mode": "max"}}, "planner.power_mode", "one of clip"),
    ({"solar": {"bound": "chord"}}, "solar.bound", "one of tangent, paper"),
    # ranges
    ({"mavlink": {"source_system": 0}}, "mavlink.source_system", "in 1..255"),
    ({"mavlink": {"target_component": 256}}, "mavlink.target_component", "in 1..255"),
    ({"mavlink": {"telemetry_rate_hz": 0}}, "mavlink.telemetry_rate_hz", "> 0"),
    ({"mavlink": {"link_timeout_s": -1.0}}, "mavlink.link_timeout_s", "> 0"),
    ({"mavlink": {"baud": 0}}, "mavlink.baud", "in 1200..4000000"),
    ({"zenoh": {"status_rate_hz": 0.0}}, "zenoh.status_rate_hz", "> 0"),
    ({"adapter": {"command_rate_hz": 2.0}}, "adapter.command_rate_hz", "> 2"),
    ({"tracks": {"stale_s": 0}}, "tracks.stale_s", "> 0"),
    ({"engagement": {"cold_start_timeout_s": 0}}, "engagement.cold_start_timeout_s", "> 0"),
    ({"predictor": {"measurement_sigma_m": 0.0}}, "predictor.measurement_sigma_m", "> 0"),
    ({"planner": {"horizon": 1}}, "planner.horizon", "in 2..2000"),
    ({"planner": {"mu_vertical": -0.1}}, "planner.mu_vertical", ">= 0"),
    ({"battery": {"consumable_fraction": 1.0}}, "battery.consumable_fraction", "< 1"),
    ({"fixed_wing": {"bank_max_deg": 90}}, "fixed_wing.bank_max_deg", "< 90"),
    # formats and rules between keys
    ({"mavlink": {"url": "udp:localhost"}}, "mavlink.url", "HOST:PORT"),
    ({"mavlink": {"url": "udpin:127.0.0.1:70000"}}, "mavlink.url", "1..65535"),
    ({"mavlink": {"url": "ttyAMA0"}}, "mavlink.url", "serial device path"),
    ({"zenoh": {"connect": ["127.0.0.1:7447"]}}, "zenoh.connect", "tcp/HOST:PORT"),
    ({"zenoh": {"listen": ["tcp/127.0.0.1"]}}, "zenoh.listen", "HOST:PORT"),
    ({"ids": {"target_id": "a/b"}}, "ids.target_id", "Zenoh key expression"),
    ({"ids": {"vehicle_id": "x", "target_id": "x"}}, "ids.target_id", "must differ"),
    ({"home": {"source": "config", "lat_deg": 47.0, "lon_deg": 8.0}}, "home.alt_m",
     "required"),
    ({"home": {"lat_deg": 47.0}}, "home.lat_deg", 'only used when home.source = "config"'),
    ({"home": {"source": "config", "lat_deg": 91.0, "lon_deg": 8.0, "alt_m": 0.0}},
     "home.lat_deg", "-90..90"),
    ({"tracks": {"min_alt_m": 500.0, "max_alt_m": 100.0}}, "tracks.min_alt_m", "below"),
    ({"planner": {"d_min_m": 30.0}}, "planner.d_min_m", "below planner.d_max_m"),
    ({"planner": {"z_min_m": 500.0}}, "planner.z_min_m", "below planner.z_max_m"),
    ({"fixed_wing": {"v_min_m_s": 40.0}}, "fixed_wing.v_min_m_s", "below"),
    # section shape
    ({"ids": "monitor-1"}, "ids", "must be a table [ids]"),
    ({"planner": [1, 2]}, "planner", "must be a table [planner]"),
])
def test_every_error_names_its_key(doc, key, fragment):
    err = _error(doc)
    assert err.key == key
    assert fragment in err.reason, err.reason


def test_int_for_float_is_converted_and_zero_budget_means_none():
    cfg = config_from_mapping({"tracks": {"max_age_s": 2}, "planner": {"time_budget_s": 0},
                               "fixed_wing": {"mass_kg": 5}})
    assert cfg.tracks.max_age_s == 2.0 and isinstance(cfg.tracks.max_age_s, float)
    assert cfg.vehicle.airframe.mass_kg == 5.0 and isinstance(cfg.vehicle.airframe.mass_kg,
                                                              float)
    assert cfg.planner.time_budget_s is None


def test_sections_map_onto_the_dataclasses():
    cfg = config_from_mapping({
        "zenoh": {"connect": ["tcp/127.0.0.1:7447", "tcp/[::1]:7448"]},
        "home": {"source": "config", "lat_deg": -35.36, "lon_deg": 149.17, "alt_m": 584},
        "solar": {"enabled": False}, "battery": {"capacity_J": 5000},
        "planner": {"horizon": 50}})
    assert cfg.zenoh.connect == ("tcp/127.0.0.1:7447", "tcp/[::1]:7448")
    assert (cfg.home.lat_deg, cfg.home.alt_m) == (-35.36, 584.0)
    assert cfg.vehicle.solar.enabled is False
    assert cfg.vehicle.battery.capacity_j == 5000.0
    assert cfg.planner.horizon == 50
    assert cfg.mavlink == MavlinkConfig()  # untouched sections keep their defaults


def test_sections_validate_when_built_from_code():
    with pytest.raises(ConfigError, match=r"mavlink\.baud: must be an integer"):
        MavlinkConfig(baud=True)
    with pytest.raises(ConfigError, match=r"mavlink\.telemetry_rate_hz: must be a finite"):
        MavlinkConfig(telemetry_rate_hz=math.nan)


def test_toml_nan_and_inf_literals_are_rejected(tmp_path):
    for text, key in (("[planner]\nmu_horizontal = nan\n", "planner.mu_horizontal"),
                      ("[tracks]\nmax_age_s = inf\n", "tracks.max_age_s"),
                      ("[fixed_wing]\nmass_kg = -nan\n", "fixed_wing.mass_kg")):
        path = _write(tmp_path, text)
        with pytest.raises(ConfigError) as info:
            load_config(path)
        assert info.value.key == key
        assert str(info.value).startswith(f"{path}: {key}: must be a finite number")


# -------------------------------------------------------------------- files and check-config


def test_file_errors_are_one_line(tmp_path):
    cases = {
        "missing": (tmp_path / "nope.toml", "cannot read"),
        "directory": (tmp_path, "cannot read"),
        "invalid TOML": (_write(tmp_path, "[mavlink\nurl = 1\n", "bad.toml"), "not valid TOML"),
        "duplicate key": (_write(tmp_path, "[ids]\nvehicle_id='a'\nvehicle_id='b'\n", "d.toml"),
                          "not valid TOML"),
        "not UTF-8": (tmp_path / "latin1.toml", "not UTF-8"),
    }
    (tmp_path / "latin1.toml").write_bytes(b"[ids]\nvehicle_id = '\xe9'\n")
    for name, (path, fragment) in cases.items():
        with pytest.raises(ConfigError) as info:
            load_config(path)
        message = str(info.value)
        assert "\n" not in message, name
        assert message.startswith(f"{path}: <file>: {fragment}"), (name, message)


def test_check_config_main_exit_codes(tmp_path, capsys):
    good = _write(tmp_path, '[ids]\nvehicle_id = "m2"\n[planner]\nhorizon = 40\n')
    assert check_config_main(good) == 0
    out, err = capsys.readouterr()
    assert out.startswith(f"ok: {good}: m2 tails target-1") and "horizon 40" in out
    assert err == ""
    bad = _write(tmp_path, "[mavlink]\nbaud = true\n", "bad.toml")
    for path in (bad, tmp_path / "missing.toml", _write(tmp_path, "x = [", "t.toml"),
                 _write(tmp_path, '[zenoh]\nconfig_file = "absent.json5"\n', "z.toml")):
        assert check_config_main(path) == 2
        out, err = capsys.readouterr()
        assert out == ""
        assert err.count("\n") == 1 and err.startswith(f"{path}: "), err
    # the file named by zenoh.config_file is looked for beside the config
    assert "zenoh.config_file: cannot read" in (check_config_main(tmp_path / "z.toml"),
                                                capsys.readouterr().err)[1]


def test_check_config_as_a_user_runs_it(tmp_path):
    """Through a fresh interpreter, as the CLI will: status 2, one line, no traceback."""
    bad = _write(tmp_path, "[planner]\nhorizon = 1.5\n")
    code = "import sys; from service.daemon.config import check_config_main as m; " \
           "sys.exit(m(sys.argv[1]))"
    proc = subprocess.run([sys.executable, "-c", code, str(bad)], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert proc.stderr == f"{bad}: planner.horizon: must be an integer, got 1.5\n"


# -------------------------------------------------------------------- examples


@pytest.mark.parametrize("name", ["vehicle-ardupilot.toml", "sim-loopback.toml"])
def test_examples_load(name, capsys):
    path = EXAMPLES / name
    cfg = load_config(path)
    assert check_config_main(path) == 0
    assert capsys.readouterr().out.startswith("ok: ")
    if name == "vehicle-ardupilot.toml":
        assert cfg.mavlink.url.startswith("/dev/") and cfg.mavlink.flavor == "ardupilot"
        assert cfg.zenoh.config_file == str(EXAMPLES / "zenoh-client.json5")
        assert not cfg.engagement.auto_engage
    else:
        assert cfg.zenoh.connect == ("tcp/127.0.0.1:7447",)
        assert cfg.mavlink.url == "udpin:127.0.0.1:14550"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _zenoh_open_timed(zenoh, cfg):
    t0 = time.monotonic()
    return zenoh.open(cfg), time.monotonic() - t0


def test_zenoh_example_opens_without_router_and_joins_when_it_appears():
    """The shipped aircraft config (router endpoint replaced by a loopback port) opens
    with nothing listening, then reaches a listener that appears later (a router's
    stand-in). A plain client config is refused in the same situation: that is why the
    example is a peer that listens nowhere."""
    import zenoh

    port = _free_port()
    endpoint = json.dumps([f"tcp/127.0.0.1:{port}"])
    client_mode = zenoh.Config.from_json5(json.dumps({
        "mode": "client", "connect": {"endpoints": [f"tcp/127.0.0.1:{port}"],
                                      "exit_on_failure": False},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}}}))
    with pytest.raises(zenoh.ZError, match="Unable to connect"):
        zenoh.open(client_mode).close()

    aircraft_cfg = zenoh.Config.from_file(str(EXAMPLES / "zenoh-client.json5"))
    aircraft_cfg.insert_json5("connect/endpoints", endpoint)
    received: list[bytes] = []
    aircraft, open_s = _zenoh_open_timed(zenoh, aircraft_cfg)
    try:
        assert open_s < 5.0  # did not wait for the router
        router_cfg = zenoh.Config.from_json5(json.dumps({
            "mode": "peer", "listen": {"endpoints": [f"tcp/127.0.0.1:{port}"]},
            "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}}}))
        router = zenoh.open(router_cfg)
        try:
            sub = router.declare_subscriber("shadowwing/test/cfg",
                                            lambda s: received.append(s.payload.to_bytes()))
            deadline = time.monotonic() + 15.0
            while not received and time.monotonic() < deadline:
                aircraft.put("shadowwing/test/cfg", b"hello")
                time.sleep(0.1)
            sub.undeclare()
        finally:
            router.close()
    finally:
        aircraft.close()
    assert received and received[0] == b"hello"


# -------------------------------------------------------------------- dict form and docs


def test_config_to_dict_round_trips():
    for cfg in (DaemonConfig(), load_config(EXAMPLES / "vehicle-ardupilot.toml"),
                config_from_mapping({"home": {"source": "config", "lat_deg": 1.5,
                                              "lon_deg": -2.5, "alt_m": 10},
                                     "zenoh": {"listen": ["tcp/127.0.0.1:0"]},
                                     "planner": {"time_budget_s": 0.1}})):
        data = config_to_dict(cfg)
        text = json.dumps(data, allow_nan=False)  # JSON-able, no NaN
        assert config_from_mapping(json.loads(text)) == cfg
        assert list(data) == list(SECTIONS)


def test_every_key_is_documented_and_in_deploy_md():
    docs = documented_keys()
    assert list(docs) == list(SECTIONS)
    cfg = config_to_dict(DaemonConfig())
    for section, keys in cfg.items():
        assert set(docs[section]) == set(keys)
        assert all(len(d) > 10 for d in docs[section].values())
    text = (ROOT / "docs" / "deploy.md").read_text(encoding="utf-8")
    begin, end = "<!-- config-keys:begin -->\n", "<!-- config-keys:end -->"
    assert begin in text and end in text
    embedded = text.split(begin, 1)[1].split(end, 1)[0]
    assert embedded.strip() == explain().strip(), (
        "docs/deploy.md's key reference is out of date; regenerate it with\n  python -c "
        "'from service.daemon.config import explain; print(explain())'")


# -------------------------------------------------------------------- property test

_ALL_KEYS = {s: list(k) for s, k in config_to_dict(DaemonConfig()).items()}
_scalars = st.one_of(
    st.none(), st.booleans(), st.integers(min_value=-10**6, max_value=10**6),
    st.integers(), st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12), st.sampled_from(["auto", "px4", "imm", "rtl", "config", "attitude",
                                           "tcp/127.0.0.1:7447", "udpin:127.0.0.1:14550",
                                           "/dev/ttyAMA0", "paper", "debug", "x\ny"]))
_values = st.one_of(_scalars, st.lists(_scalars, max_size=3),
                    st.dictionaries(st.text(max_size=4), _scalars, max_size=2))


@st.composite
def _documents(draw):
    doc = {}
    for section in draw(st.lists(st.sampled_from([*SECTIONS, "bogus", "x y"]), max_size=4,
                                 unique=True)):
        if draw(st.integers(0, 9)) == 0:
            doc[section] = draw(_scalars)
            continue
        keys = _ALL_KEYS.get(section, []) + ["nope", ""]
        doc[section] = {k: draw(_values)
                        for k in draw(st.lists(st.sampled_from(keys), max_size=4, unique=True))}
    return doc


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_documents())
def test_any_document_loads_or_names_a_key(doc):
    try:
        cfg = config_from_mapping(doc, "gen.toml")
    except ConfigError as exc:
        message = str(exc)
        assert "\n" not in message and message.startswith(f"gen.toml: {exc.key}: "), message
        assert exc.reason.strip()
        shown = {(s if re.fullmatch(r"[A-Za-z0-9_-]+", s) else json.dumps(s)): s for s in doc}
        section = next(name for name in shown if exc.key == name
                       or exc.key.startswith(name + "."))
        if exc.key != section:  # a key inside the section: the section is a table
            assert isinstance(doc[shown[section]], dict)
    else:
        assert isinstance(cfg, DaemonConfig)
        assert config_from_mapping(config_to_dict(cfg)) == cfg
        for section in config_to_dict(cfg).values():
            for value in section.values():
                assert not (isinstance(value, float) and not math.isfinite(value))


def test_dataclasses_are_frozen():
    cfg = DaemonConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.mavlink.baud = 9600  # type: ignore[misc]


def test_check_config_explain_prints_the_key_reference(capsys):
    from service import cli

    assert cli.main(["check-config", "--explain"]) == 0
    out, err = capsys.readouterr()
    assert out == explain() and err == ""
    assert "### [planner]" in out and "| `horizon` | integer | `100` | in 2..2000 |" in out
    assert cli.main(["check-config"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1 and "--explain" in err
