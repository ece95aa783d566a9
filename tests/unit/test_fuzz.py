"""Bad input, fuzzed: the track decoder + gate (wire/tracks.py, service/daemon/track_gate.py)
and the daemon's config loader (service/daemon/config.py) never crash, take bounded time
per input, and give a reason for every reject. Hypothesis drives the inputs (arbitrary
bytes, JSON of any shape, deep nesting, huge numbers, NaN/Inf, wrong types); an atheris
run (coverage-guided, libFuzzer) is in the slow set when atheris is installed.
"""

from __future__ import annotations

import json
import math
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
    config_from_mapping,
    config_to_dict,
    load_config,
)
from service.daemon.track_gate import TrackGate, TrackGateSettings
from wire.telemetry import REJECT_REASONS
from wire.tracks import MAX_PAYLOAD_BYTES, TrackError, decode_track, encode_track

NOW = 1_800_000_000.0
# a hang check, not a speed target: no input may stall the decoder or the loader (a
# quadratic parse, a decompression bomb). It counts this process's CPU time, which the
# suite's flights on the other core do not inflate; a decode takes about 2 ms.
PER_INPUT_S = 1.0
FUZZ = settings(max_examples=400, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

json_scalars = st.one_of(st.none(), st.booleans(), st.integers(), st.floats(allow_nan=True),
                         st.text(max_size=20),
                         st.sampled_from([10**400, -(10**400), 1e308, -1e308, 2**64]))
json_values = st.recursive(json_scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=5), st.dictionaries(st.text(max_size=10), inner, max_size=5)),
    max_leaves=30)
TRACK_KEYS = ("schema_version", "target_id", "stamp_s", "lat_deg", "lon_deg", "alt_m",
              "vn_m_s", "ve_m_s", "vd_m_s", "pos_sigma_m")
# mostly track-shaped objects, each field of any type: reaches the gate's later checks
track_like = st.fixed_dictionaries({}, optional={k: st.one_of(
    json_scalars, st.just(1), st.just("target-1"), st.floats(-1e3, 1e3),
    st.just(NOW), st.floats(NOW - 5, NOW + 5)) for k in TRACK_KEYS})


def _gate() -> TrackGate:
    return TrackGate("target-1", TrackGateSettings())


def _admit_checked(gate: TrackGate, payload: bytes) -> None:
    before = gate.received
    t0 = time.process_time()
    track, verdict = gate.admit(payload, NOW)
    took = time.process_time() - t0
    assert took < PER_INPUT_S, (took, payload[:80])
    assert gate.received == before + 1  # every sample counted, once
    if verdict.accepted:
        assert track is not None
        for v in (track.stamp_s, track.lat_deg, track.lon_deg, track.alt_m):
            assert math.isfinite(v)
    else:
        assert verdict.reason in REJECT_REASONS and verdict.detail, verdict


@FUZZ
@given(st.binary(max_size=MAX_PAYLOAD_BYTES + 64))
def test_arbitrary_bytes_never_crash_the_gate(payload):
    _admit_checked(_gate(), payload)


@FUZZ
@given(json_values)
def test_any_json_value_never_crashes_the_gate(value):
    payload = json.dumps(value, allow_nan=True).encode()
    _admit_checked(_gate(), payload[:MAX_PAYLOAD_BYTES * 2])


@FUZZ
@given(st.lists(track_like, min_size=1, max_size=6))
def test_track_shaped_objects_sequence(objs):
    gate = _gate()
    for obj in objs:
        _admit_checked(gate, json.dumps(obj, allow_nan=True).encode())


@pytest.mark.parametrize("payload, reason", [
    (b"[" * 3000 + b"]" * 3000, "decode_error"),  # too large
    (b"[" * 2000 + b"]" * 2000, "decode_error"),  # deep: not an object (no RecursionError)
    (b'{"a":' * 600 + b"1" + b"}" * 600, "schema"),
    (b'{"target_id":"target-1","stamp_s":NaN,"lat_deg":1,"lon_deg":1,"alt_m":1}',
     "decode_error"),
    (b'{"target_id":"target-1","stamp_s":1e400,"lat_deg":1,"lon_deg":1,"alt_m":1}',
     "schema"),
    (b'{"target_id":"target-1","stamp_s":"1","lat_deg":1,"lon_deg":1,"alt_m":1}', "schema"),
    (b"\xff\xfe{}", "decode_error"),
])
def test_hostile_payloads_have_a_reason(payload, reason):
    gate = _gate()
    track, verdict = gate.admit(payload, NOW)
    assert track is None and verdict.reason == reason, verdict
    assert gate.rejected[reason] == 1


def test_a_good_track_still_passes_after_garbage():
    """The gate's state (its last accepted fix) is not disturbed by rejects."""
    gate = _gate()
    good = encode_track("target-1", NOW - 0.2, 47.0, 8.0, 500.0, vn_m_s=0.0, ve_m_s=9.0,
                        vd_m_s=0.0)
    assert gate.admit(good, NOW)[1].accepted
    for junk in (b"", b"{}", b"null", b'{"target_id": 5}', b"\x00" * 100):
        assert not gate.admit(junk, NOW)[1].accepted
    jump = encode_track("target-1", NOW - 0.1, 47.1, 8.0, 500.0)  # 11 km in 0.1 s
    assert gate.admit(jump, NOW)[1].reason == "speed"
    nxt = encode_track("target-1", NOW, 47.0, 8.0 + 1.2e-5, 500.0)
    assert gate.admit(nxt, NOW)[1].accepted
    assert gate.accepted == 2 and gate.last.stamp_s == NOW


def test_decoder_time_is_bounded_at_the_size_limit():
    worst = 0.0
    for payload in (b'{"x_' + b"a" * (MAX_PAYLOAD_BYTES - 10) + b'":1}',
                    b"[" * (MAX_PAYLOAD_BYTES // 2) + b"]" * (MAX_PAYLOAD_BYTES // 2),
                    b'{"target_id":"' + b"\\u0000" * 600 + b'"}',
                    b"1" * MAX_PAYLOAD_BYTES):
        t0 = time.process_time()
        with pytest.raises(TrackError):
            decode_track(payload)
        worst = max(worst, time.process_time() - t0)
    assert worst < PER_INPUT_S, worst


# -- the config loader ------------------------------------------------------------------

section_names = st.sampled_from(SECTIONS + ("nosuch",))
config_docs = st.dictionaries(section_names, st.one_of(
    json_values, st.dictionaries(st.sampled_from(
        ["vehicle_id", "url", "max_age_s", "stale_s", "horizon", "slot_s", "d_min_m", "kind",
         "auto_engage", "listen", "fail_for_s", "capacity_j", "level", "mass_kg", "x"]),
        json_values, max_size=4)), max_size=4)


@FUZZ
@given(config_docs)
def test_config_mappings_load_or_name_the_key(doc):
    t0 = time.process_time()
    try:
        cfg = config_from_mapping(doc, "fuzz.toml")
    except ConfigError as exc:
        text = str(exc)
        assert text.startswith("fuzz.toml: ") and "\n" not in text, text
        assert exc.key and exc.reason
    else:
        assert isinstance(cfg, DaemonConfig)
        json.dumps(config_to_dict(cfg), allow_nan=False)  # loaded = finite, JSON-able
    assert time.process_time() - t0 < PER_INPUT_S * 4


@FUZZ
@given(st.binary(max_size=2000))
def test_config_files_of_arbitrary_bytes(tmp_path_factory, raw):
    path = tmp_path_factory.getbasetemp() / "fuzz-config.toml"
    path.write_bytes(raw)
    try:
        load_config(path)
    except ConfigError as exc:
        assert "\n" not in str(exc) and str(exc).startswith(str(path))


@FUZZ
@given(st.text(alphabet=st.characters(codec="utf-8"), max_size=400))
def test_config_files_of_arbitrary_text(tmp_path_factory, text):
    path = tmp_path_factory.getbasetemp() / "fuzz-config-text.toml"
    path.write_text(text, encoding="utf-8")
    try:
        load_config(path)
    except ConfigError as exc:
        assert "\n" not in str(exc)


def test_check_config_cli_on_hostile_files(tmp_path):
    """Exit 2 and one line on stderr, never a traceback, for the nastiest documents."""
    cases = {"deep.toml": "a = " + "[" * 5000 + "]" * 5000,
             "huge.toml": "[tracks]\nmax_age_s = 1" + "0" * 400,
             "nan.toml": "[tracks]\nmax_age_s = nan",
             "type.toml": '[planner]\nhorizon = "100"',
             "binary.toml": "\x00\x01[ids]"}
    for name, text in cases.items():
        p = tmp_path / name
        p.write_text(text)
        proc = subprocess.run([sys.executable, "-m", "service.cli", "check-config", str(p)],
                              capture_output=True, text=True, timeout=60)
        assert proc.returncode == 2, (name, proc.stdout, proc.stderr)
        assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in \
            proc.stderr, (name, proc.stderr)


ATHERIS_HARNESS = r"""
import sys, atheris
with atheris.instrument_imports():
    from service.daemon.track_gate import TrackGate, TrackGateSettings
    from wire.telemetry import REJECT_REASONS
gate = TrackGate("target-1", TrackGateSettings())
def one(data):
    track, verdict = gate.admit(bytes(data), 1.8e9)
    assert verdict.accepted or verdict.reason in REJECT_REASONS
atheris.Setup(sys.argv, one)
atheris.Fuzz()
"""


@pytest.mark.slow
def test_atheris_fuzzes_the_track_gate(tmp_path):
    pytest.importorskip("atheris")
    harness = tmp_path / "fuzz_track.py"
    harness.write_text(ATHERIS_HARNESS)
    proc = subprocess.run([sys.executable, str(harness), "-runs=200000", "-max_len=4200"],
                          capture_output=True, text=True, timeout=900,
                          cwd=Path(__file__).resolve().parents[2])
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "Done 200000 runs" in proc.stderr, proc.stderr[-2000:]
