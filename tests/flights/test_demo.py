"""`shadowwing demo` end to end for both flavours (the README's first command, shortened):
the simulator flown through the daemon over loopback MAVLink and Zenoh, judged on the
flown trajectory against the true target."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from support.flight_checks import assert_deadline_ok

DURATION_S = 20
STRATEGY = {"ardupilot": None, "px4": None}  # the defaults the docs table chose


def _shadowwing() -> list[str]:
    exe = Path(sys.executable).parent / "shadowwing"
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "service.cli"]


@pytest.mark.parametrize("flavor", ["ardupilot", "px4"])
def test_demo_tails_in_band(flavor: str, tmp_path: Path) -> None:
    out = tmp_path / flavor
    proc = subprocess.run([*_shadowwing(), "demo", "--flavor", flavor, "--duration",
                           str(DURATION_S), "--out", str(out), "--quiet", "--no-plots"],
                          capture_output=True, text=True, timeout=300)
    summary = json.loads((out / "summary.json").read_text())
    context = f"{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}\n{json.dumps(summary)[:3000]}"
    assert proc.returncode == 0, context
    assert summary["ok"] and summary["problems"] == [], context
    # engaged for most of the flight, inside the band on the true target
    assert summary["engaged_s"] >= 0.9 * DURATION_S, context
    assert summary["in_band_fraction"] >= 0.95, context
    # never a NaN or out-of-envelope setpoint; the checks saw the commands
    checks = summary["setpoint_checks"]
    assert checks["commands"] > 100 and checks["nonfinite"] == 0, context
    assert checks["out_of_envelope"] == 0, context
    assert_deadline_ok(summary)
    # the plans' CPU time is counted over the same plans as their wall time, and a
    # thread's CPU time never exceeds its wall time (0.5 ms: the histograms' bin)
    cpu, wall = summary["plan_cpu_ms"], summary["plan_latency_ms"]
    assert 0.0 < cpu["median"] <= wall["median"] + 0.5 and cpu["max"] <= wall["max"], context
    assert summary["tracks_received"] > 10 * DURATION_S * 0.9, context
    assert sum(summary["tracks_rejected"].values()) == 0, context
    assert summary["daemon_exit"] == 0 and summary["daemon_stop_s"] < 2.0, context
    assert summary["limits"]["sources"]["airspeed_min"].startswith("autopilot"), context


@pytest.mark.parametrize("value, code, words", [
    ("planner.method=nlp", 2, "the value is not TOML"),  # unquoted string
    ('planner.method="nlp"', 2, "is set by the demo itself"),
    ("nosection=1", 2, "SECTION.KEY=VALUE"),
    ("engagement.nosuch=1", 1, "engagement.nosuch: unknown key"),  # the daemon's loader
], ids=["not-toml", "demo-owned", "no-section", "unknown-key"])
def test_demo_refuses_a_bad_set_and_exits(value: str, code: int, words: str,
                                          tmp_path: Path) -> None:
    """A bad ``--set`` ends the demo at once with the reason on the terminal. The first
    three are refused before anything starts (a refusal once the Zenoh router was open
    used to leave the process hanging on its session); an unknown key reaches the daemon,
    whose strict loader refuses it, and the demo says what the daemon said."""
    proc = subprocess.run([*_shadowwing(), "demo", "--duration", "5", "--set", value,
                           "--out", str(tmp_path), "--quiet", "--no-plots"],
                          capture_output=True, text=True, timeout=120)
    text = proc.stdout + proc.stderr
    assert proc.returncode == code and words in text, text[-2000:]
    assert (tmp_path / "sim.log").exists() == (code == 1), text[-2000:]


def test_deadline_allowance_is_five_percent_of_the_flights_slots_at_least_eight() -> None:
    """The real-time flights' allowance (tests/support/flight_checks.py) counts from the
    flight: 5 % of its slots rounded up, never fewer than eight."""
    from support.flight_checks import deadline_allowance

    assert [deadline_allowance(n) for n in (0, 99, 117, 171, 303, 1000)] == [0, 8, 8, 9, 16,
                                                                            50]
    assert_deadline_ok({"slots": 303, "deadline_misses": 16})
    for bad in ({"slots": 303, "deadline_misses": 17}, {"slots": 99, "deadline_misses": 9},
                {"slots": 0, "deadline_misses": 0}):
        with pytest.raises(AssertionError):
            assert_deadline_ok(bad)
