"""Reliability: faults injected into closed-loop flights (sim + daemon as separate
processes on loopback, the demo's Zenoh router held by the test), each asserting the
behaviour issue 12 requires. The fault schedule is the simulator's own
(``shadowwing sim --fault``, sim_bridge/faults.py), counted from the autopilot's first
GUIDED / OFFBOARD, so the timing does not depend on how long the daemon's start-up
takes; solver faults are the daemon's test-only ``[planner_faults]`` section.

Pilot takeover is not repeated here: tests/flights/test_daemon_e2e.py
(test_pilot_takeover_stops_commanding_and_is_not_fought) flies it.

One flight per fixture, 30-52 s engaged, ArduPlane flavour unless said; flights run
one at a time (the machine's two cores are shared; this module is in the suite's
real-time xdist group, tests/conftest.py). New faults ride on an existing
flight where they can (the peer loss on the track-fault flight, the track load on the
flood flight) to keep the suite short.
"""

from __future__ import annotations

import json
import math
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from support.flight import (  # noqa: E402
    Flight,
    TrackBus,
)
from support.flight_checks import assert_deadline_ok, assert_slot_gaps_ok
from support.loopback import child_env, wait_until

from service.daemon.record import read_record
from service.demo.config import free_port
from service.demo.processes import stop_child
from service.demo.summary import analyse, setpoint_checks
from service.scenario_files import load_scenario
from sim_bridge.faults import (
    FAULT_KINDS,
    Fault,
    FaultError,
    FaultInjector,
    FaultSchedule,
    parse_fault,
    random_schedule,
    schedule_from_mapping,
)
from wire.geodesy import Home, to_geodetic
from wire.tracks import Track, decode_track, track_key

# ---------------------------------------------------------------------------------------
# the fault schedule, pure
# ---------------------------------------------------------------------------------------


def test_fault_specs_parse_and_round_trip():
    f = parse_fault("mavlink-loss@20+5:prob=0.3")
    assert (f.kind, f.at_s, f.for_s, f.params["prob"]) == ("mavlink-loss", 20.0, 5.0, 0.3)
    assert parse_fault(f.spec()) == f
    g = parse_fault("mode-change@30:mode=FBWA")
    assert g.for_s == 0.0 and g.params == {"mode": "FBWA"}
    for kind in FAULT_KINDS:  # every kind has a spelling that parses
        spec = f"{kind}@1" + ("" if kind in ("mode-change", "battery-sag") else "+2")
        assert parse_fault(spec).kind == kind


@pytest.mark.parametrize("spec, words", [
    ("track-dropout", "KIND@AT"), ("nosuch@1+2", "unknown fault kind"),
    ("track-dropout@1", "needs a duration"), ("track-dropout@x+1", "numbers"),
    ("mavlink-loss@1+1:prob=2", "prob must be in"), ("mavlink-loss@1+1:p=0.1", "unknown param"),
    ("track-delay@-1+1", ">= 0"), ("track-reorder@1+1:window=2.5", "integer"),
    ("mavlink-loss@1+1:prob=nan", "finite"), ("mavlink-loss@1+1:prob", "key=value"),
])
def test_bad_fault_specs_name_the_problem(spec, words):
    with pytest.raises(FaultError, match=words):
        parse_fault(spec)


def test_fault_file_mapping():
    s = schedule_from_mapping({"anchor": "command-mode", "seed": 3, "fault": [
        {"kind": "track-dropout", "at_s": 10, "for_s": 6},
        {"kind": "battery-sag", "at_s": 2, "remaining": 0.4}]})
    assert s.anchor == "command-mode" and s.seed == 3
    assert [f.kind for f in s.faults] == ["battery-sag", "track-dropout"]  # sorted by time
    with pytest.raises(FaultError, match=r"fault\[0\] needs at_s"):
        schedule_from_mapping({"fault": [{"kind": "track-dropout"}]})
    with pytest.raises(FaultError, match="unknown key"):
        schedule_from_mapping({"faults": []})
    with pytest.raises(FaultError, match="anchor"):
        schedule_from_mapping({"anchor": "later"})


def test_random_schedule_is_seeded_and_does_not_overlap():
    a, b = random_schedule(5, 600.0), random_schedule(5, 600.0)
    assert a == b and len(a.faults) > 10
    for f, g in zip(a.faults, a.faults[1:], strict=False):
        assert f.end_s <= g.at_s
    assert a.faults[-1].end_s <= 600.0


def _track(stamp: float, lat: float = 47.0) -> Track:
    return Track("target-1", stamp, lat, 8.0, 500.0, 0.0, 9.0, 0.0, 0.0)


def test_injector_track_hooks():
    sched = FaultSchedule((Fault("track-dropout", 1.0, 1.0), Fault("track-teleport", 3.0, 1.0),
                           Fault("track-delay", 5.0, 1.0, {"delay_s": 0.5}),
                           Fault("track-reorder", 7.0, 1.0, {"window": 3})),
                          anchor="command-mode")
    inj = FaultInjector(sched)
    assert len(inj.tracks(1.5, _track(1.5))) == 1  # not armed yet: no fault
    inj.observe_mode(0.0, "FBWA")
    assert inj.anchor_s is None
    inj.observe_mode(0.0, "GUIDED")
    assert inj.anchor_s == 0.0
    assert inj.tracks(1.5, _track(1.5)) == []  # dropout
    moved = decode_track(inj.tracks(3.5, _track(3.5))[0])  # 2 km east
    assert moved.lat_deg == pytest.approx(47.0, abs=1e-4) and moved.lon_deg > 8.02
    assert inj.tracks(5.2, _track(5.2)) == []  # held
    assert [decode_track(p).stamp_s for p in inj.tracks(5.8, None)] == [5.2]  # released
    out = [inj.tracks(7.0 + 0.1 * i, _track(7.0 + 0.1 * i)) for i in range(3)]
    assert out[0] == out[1] == [] and [decode_track(p).stamp_s for p in out[2]] == \
        pytest.approx([7.2, 7.1, 7.0])
    counts = inj.counts()
    assert counts["track-dropout:tracks"] == 1 and counts["track-teleport:tracks"] == 1
    assert {e["kind"] for e in inj.events if e.get("event") == "start"} >= {
        "track-dropout", "track-teleport", "track-delay", "track-reorder"}


def test_injector_mavlink_hooks_are_seeded():
    sched = FaultSchedule((Fault("mavlink-loss", 0.0, 10.0, {"prob": 0.5}),
                           Fault("mavlink-corrupt", 10.0, 10.0, {"prob": 1.0}),
                           Fault("mavlink-cut", 20.0, 1.0)), seed=9)
    drops = [FaultInjector(sched).drop_frame(1.0, "out") for _ in range(1)]
    a, b = FaultInjector(sched), FaultInjector(sched)
    seq_a = [a.drop_frame(1.0, "in") for _ in range(200)]
    assert seq_a == [b.drop_frame(1.0, "in") for _ in range(200)]
    assert 60 < sum(seq_a) < 140 and drops
    frame = bytes(range(20))
    bad = a.corrupt_frame(11.0, frame)
    assert len(bad) == len(frame) and bad != frame and bad[0] == frame[0]
    assert a.garbage(11.0) and a.link_cut(20.5) and a.drop_frame(20.5, "out")
    assert not a.link_cut(21.5)


# ---------------------------------------------------------------------------------------
# closed-loop flights
# ---------------------------------------------------------------------------------------


def test_demo_refuses_a_bad_fault_schedule_before_starting(tmp_path):
    bad = tmp_path / "faults.toml"
    bad.write_text('[[fault]]\nkind = "track-dropout"\nat_s = 1\n')
    for args, words in ((["--fault", "nosuch@1+2"], "unknown fault kind 'nosuch'"),
                        (["--fault-file", str(bad)], "needs a duration"),
                        (["--fault-file", str(tmp_path / "none.toml")], "No such file")):
        proc = subprocess.run([sys.executable, "-m", "service.cli", "demo", "--out",
                               str(tmp_path / "out"), *args], capture_output=True, text=True,
                              env=child_env(), timeout=60)
        assert proc.returncode == 2 and words in proc.stderr, (args, proc.stderr)
        assert not (tmp_path / "out" / "sim.log").exists()  # nothing was started


def test_demo_flies_the_faults_it_is_given(tmp_path):
    """``shadowwing demo --fault-file FILE --fault SPEC``: the schedule reaches the
    simulator, counted from the engagement; the summary says what was injected."""
    sched = tmp_path / "faults.toml"
    sched.write_text('seed = 4\n[[fault]]\nkind = "track-dropout"\nat_s = 4\nfor_s = 4\n')
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "service.cli", "demo", "--duration", "14",
                           "--out", str(out), "--quiet", "--no-plots", "--fault-file",
                           str(sched), "--fault", "track-teleport@11+1"],
                          capture_output=True, text=True, env=child_env(), timeout=240)
    summary = json.loads((out / "summary.json").read_text())
    context = f"{proc.stdout[-1500:]}\n{proc.stderr[-1500:]}\n{json.dumps(summary)[:2000]}"
    assert proc.returncode == 0 and summary["ok"], context
    faults = summary["faults"]
    assert faults["track-dropout:injected"] == 1 and faults["track-dropout:tracks"] >= 35, faults
    assert faults["track-teleport:tracks"] >= 8, faults
    assert summary["tracks_rejected"]["speed"] >= faults["track-teleport:tracks"] - 1, context
    log = json.loads((out / "faults.json").read_text())
    assert log["anchor"] == "command-mode" and log["seed"] == 4, log["schedule"]
    tr = [(t["from"], t["to"], t["why"]) for t in summary["transitions"]]
    i = next(i for i, t in enumerate(tr) if t[1] == "fallback" and "track stale" in t[2])
    assert ("fallback", "engaged") in [t[:2] for t in tr[i:]], tr




def _transitions(footer: dict) -> list[tuple[float, str, str, str]]:
    return [(t["t_s"], t["from"], t["to"], t["why"]) for t in footer["transitions"]]


def _finite_status(s: dict) -> bool:
    for key in ("stamp_s", "track_age_s", "dist3d_m", "plan_latency_ms", "battery_J",
                "engaged_s"):
        v = s.get(key)
        if v is not None and not (isinstance(v, int | float) and math.isfinite(v)):
            return False
    return True


def _safe_commands(f: Flight) -> dict:
    lines = f.record()
    checks = setpoint_checks(lines, f.footer().get("limits"))
    assert checks["commands"] > 50, checks
    assert checks["nonfinite"] == 0 and checks["out_of_envelope"] == 0, checks
    return checks


PEER_LOSS_AT_S, PEER_LOSS_FOR_S = 37.0, 6.0


@pytest.fixture(scope="module")
def track_flight(tmp_path_factory):
    """Dropout (stale -> fallback -> standoff -> re-engage), then implausible tracks:
    a teleport, an overspeed run, reordering and jitter; then the target's Zenoh peer
    goes away (its session closed) and comes back (a new session, a new publisher)."""
    f = Flight(tmp_path_factory.mktemp("track-faults"), faults=(
        "track-dropout@6+8", "track-teleport@20+1.5", "track-overspeed@24+1.5",
        "track-reorder@28+2", "track-jitter@31+3:jitter_s=0.4",
        f"zenoh-peer-loss@{PEER_LOSS_AT_S:g}+{PEER_LOSS_FOR_S:g}"))
    try:
        f.start()
        assert f.wait_state(("engaged",), 90.0), f.logs()
        f.fly(30.0)
        anchor = f.anchor_unix_s()
        f.fly(max(0.0, anchor + PEER_LOSS_AT_S + PEER_LOSS_FOR_S + 8.0 - time.time()))
        stop_child(f.daemon)
        stop_child(f.sim)
        yield f
    finally:
        f.stop()


def test_track_dropout_falls_back_then_standoff_then_reengages(track_flight):
    f = track_flight
    anchor = f.anchor_unix_s()
    tr = _transitions(f.footer())
    stale = [t for t in tr if t[2] == "fallback" and "track stale" in t[3]]
    assert stale, tr
    t_stale = stale[0][0] - anchor
    # the last track came at 6 s; stale after tracks.stale_s = 2 s (+ a slot, + delivery)
    assert 7.5 <= t_stale <= 9.0, (t_stale, tr)
    back = [t for t in tr if t[1] == "fallback" and t[2] == "engaged" and t[0] > stale[0][0]]
    assert back, tr
    assert 14.0 <= back[0][0] - anchor <= 16.0, (back[0][0] - anchor, tr)
    # standoff loiter after engagement.fallback_hold_s = 3 s: DO_REPOSITION at 80 m radius
    repos = [(ln["t_s"] - anchor, c) for ln in f.slots() for c in ln["commands"]
             if c["type"] == "Reposition"]
    standoff = [t for t, c in repos if c["radius_m"] == pytest.approx(80.0)
                and t < PEER_LOSS_AT_S]
    assert standoff and t_stale + 2.5 <= standoff[0] <= t_stale + 4.0, repos[:5]
    assert all(t < back[0][0] - anchor + 0.5 for t in standoff)
    # the standoff point is the last prediction: near where the target really was
    truth = f.truth()
    for ln in f.slots():
        for c in ln["commands"]:
            if c["type"] == "Reposition" and c["radius_m"] == pytest.approx(80.0):
                tx = np.interp(ln["t_s"], truth["unix_s"], truth["target_x_m"])
                ty = np.interp(ln["t_s"], truth["unix_s"], truth["target_y_m"])
                assert math.hypot(c["east_m"] - tx, c["north_m"] - ty) < 120.0
    assert_deadline_ok(f.footer())


def test_zenoh_peer_loss_falls_back_then_reengages_on_the_new_session(track_flight):
    """The target's session is closed for PEER_LOSS_FOR_S and a new one opened: the
    daemon's subscription outlives the peer (no restart, no new declaration on its side),
    it falls back on the stale track and engages again on the new publisher's tracks."""
    f = track_flight
    anchor = f.anchor_unix_s()
    log = f.fault_log()
    assert log["counts"]["zenoh-peer-loss:injected"] == 1, log["counts"]
    ev = {e["event"]: e["unix_s"] for e in log["events"] if e.get("kind") == "zenoh-peer-loss"}
    gone, back_at = ev["start"] - anchor, ev["end"] - anchor
    assert PEER_LOSS_AT_S - 0.2 <= gone <= PEER_LOSS_AT_S + 0.5, ev
    assert PEER_LOSS_AT_S + PEER_LOSS_FOR_S - 0.2 <= back_at <= \
        PEER_LOSS_AT_S + PEER_LOSS_FOR_S + 0.5, ev
    tr = _transitions(f.footer())
    stale = [t for t in tr if t[2] == "fallback" and "track stale" in t[3]
             and t[0] - anchor > PEER_LOSS_AT_S]
    assert stale, tr
    t_stale = stale[0][0] - anchor
    # no track after the session closed: stale after tracks.stale_s = 2 s (+ a slot)
    assert gone + 1.5 <= t_stale <= gone + 3.0, (gone, t_stale, tr)
    again = [t for t in tr if t[1] == "fallback" and t[2] == "engaged" and t[0] > stale[0][0]]
    assert again, tr
    t_again = again[0][0] - anchor
    # re-engaged once the new session's tracks arrive (a Zenoh open takes < 2 s here)
    assert back_at <= t_again <= back_at + 3.0, (back_at, t_again, tr)
    # the standoff loiter came in between (fallback_hold_s = 3 s after stale)
    repos = [ln["t_s"] - anchor for ln in f.slots() for c in ln["commands"]
             if c["type"] == "Reposition" and c["radius_m"] == pytest.approx(80.0)
             and ln["t_s"] - anchor > PEER_LOSS_AT_S]
    assert repos and t_stale + 2.5 <= repos[0] and repos[-1] < t_again + 0.5, repos[:3]
    # the tracks the loop used: none stamped while the peer was gone, fresh ones after
    used = sorted({ln["track"]["stamp_s"] - anchor for ln in f.slots() if "track" in ln})
    assert not [t for t in used if gone + 0.05 < t < back_at - 0.05], used
    after = [t for t in used if t > back_at]
    assert len(after) >= 20 and after[0] < back_at + 2.0, after[:3]
    # the peer's going and coming costs no more than the flight's miss allowance (the
    # slot's running count)
    window = [ln["timings"]["deadline_misses"] for ln in f.slots()
              if gone - 1.0 <= ln["t_s"] - anchor <= t_again + 3.0]
    assert len(window) > 30, window[::10]
    assert_deadline_ok(f.footer(), misses=window[-1] - window[0])
    f.peer_loss = {"gone_s": gone, "back_s": back_at, "stale_s": t_stale,
                   "engaged_again_s": t_again, "standoff_s": repos[0]}
    print("peer loss:", f.peer_loss)


def test_implausible_tracks_rejected_by_reason_and_filter_not_corrupted(track_flight):
    f = track_flight
    rejected = f.footer()["tracks_rejected"]
    counts = f.fault_log()["counts"]
    assert counts["track-teleport:tracks"] >= 10 and counts["track-overspeed:tracks"] >= 10
    # every teleported and overspeeding sample is refused for its speed
    assert rejected["speed"] >= counts["track-teleport:tracks"] + \
        counts["track-overspeed:tracks"] - 2, (rejected, counts)
    assert rejected["stale_or_reordered"] >= 5, rejected  # reorder + jitter
    # the filter was never fed a bad fix: every track the loop used is the true target
    truth = f.truth()
    worst = 0.0
    for ln in f.slots():
        if "track" in ln:
            t = ln["track"]["stamp_s"]
            tx = np.interp(t, truth["unix_s"], truth["target_x_m"])
            ty = np.interp(t, truth["unix_s"], truth["target_y_m"])
            worst = max(worst, math.hypot(ln["track"]["x_m"] - tx, ln["track"]["y_m"] - ty))
    assert worst < 3.0, worst
    # and the status stayed finite, the flight engaged at the end
    assert f.statuses and all(_finite_status(s) for s in f.statuses)
    assert f.statuses[-1]["state"] == "engaged", f.statuses[-1]
    _safe_commands(f)


@pytest.fixture(scope="module")
def link_flight(tmp_path_factory):
    """MAVLink cut (link lost -> disengaged), restore, an engage command; then packet
    loss, corruption and a GPS glitch while engaged."""
    f = Flight(tmp_path_factory.mktemp("link-faults"), faults=(
        "mavlink-cut@6+6", "mavlink-loss@34+5:prob=0.1", "mavlink-corrupt@40+6:prob=0.1",
        "gps-glitch@47+3:offset_m=30"), auto_engage=False)
    facts: dict = {}
    try:
        f.start()
        assert f.wait_state(("ready",), 90.0), f.logs()
        f.engage()
        assert f.wait_state(("engaged",), 60.0), f.logs()
        facts["disengaged"] = f.wait_state(("disengaged",), 20.0)
        facts["link_back"] = bool(wait_until(lambda: f.status().get("link_ok") is True, 20.0))
        f.fly(2.0)
        facts["reengage_unix_s"] = time.time()
        facts["state_before_reengage"] = f.status().get("state")
        f.engage()
        facts["reengaged"] = f.wait_state(("engaged",), 40.0)
        anchor = f.anchor_unix_s()
        f.fly(max(0.0, anchor + 52.0 - time.time()))
        stop_child(f.daemon)
        stop_child(f.sim)
        facts["flight"] = f
        yield facts
    finally:
        f.stop()


def test_mavlink_loss_stops_commanding_and_resumes_only_on_engage(link_flight):
    f: Flight = link_flight["flight"]
    anchor = f.anchor_unix_s()
    assert link_flight["disengaged"] and link_flight["link_back"], f.logs()
    assert link_flight["state_before_reengage"] == "disengaged"
    tr = _transitions(f.footer())
    lost = [t for t in tr if t[2] == "disengaged" and "link lost" in t[3]]
    assert lost, tr
    # the cut starts at 6 s; lost mavlink.link_timeout_s = 3 s after the last HEARTBEAT
    # (1 Hz, so the last one came in [5, 6] s)
    assert 7.8 <= lost[0][0] - anchor <= 10.5, (lost[0][0] - anchor, tr)
    slots = f.slots()
    reengage = link_flight["reengage_unix_s"]
    silent = [c for ln in slots if lost[0][0] < ln["t_s"] < reengage for c in ln["commands"]]
    assert silent == [], silent[:3]
    # after the new engage: a fresh cold start (planning), commands only on fresh state
    assert link_flight["reengaged"]
    after = [ln for ln in slots if ln["t_s"] >= reengage and ln["commands"]]
    assert after, "never commanded again"
    first = after[0]
    assert first["t_s"] - first["vehicle"]["t_s"] < 0.5  # the state is fresh
    assert any(t[1] == "planning" and t[2] == "engaged" and t[0] > reengage for t in tr), tr
    # the cold start is bounded (engagement.cold_start_budget_s = 1 s): planning ends within
    # a few seconds, not after a converged SCA (10-16 s before 2026-12-16's fix, while the
    # aircraft flew uncommanded)
    began = next(t[0] for t in tr if t[2] == "planning" and t[0] > reengage)
    ended = next(t[0] for t in tr if t[1] == "planning" and t[2] == "engaged" and t[0] > began)
    assert ended - began <= 4.0, (began, ended, tr)
    # the companion heartbeat told the truth: the loop was healthy all along
    mav = f.footer()["mavlink"]
    assert mav["heartbeats_withheld"] <= 3, mav
    assert mav["link_losses"] == 1 and mav["reconnects"] == 1, mav


def test_packet_loss_corruption_and_gps_glitch_keep_the_flight_safe(link_flight):
    f: Flight = link_flight["flight"]
    anchor = f.anchor_unix_s()
    mav = f.footer()["mavlink"]
    counts = f.fault_log()["counts"]
    # 10 % of the frames lost, 10 % corrupted, line noise at 20 Hz: the link rides
    # through (any frame from the autopilot within link_timeout_s, a HEARTBEAT within
    # twice that; the parser resynchronises behind false starts)
    assert counts["mavlink-loss:frames_out"] > 10 and counts["mavlink-corrupt:frames"] > 10
    assert mav["bad_data"] >= counts["mavlink-corrupt:frames"] // 2, (mav, counts)
    # engaged through loss, corruption and the glitch (one link loss only: the cut)
    tr = _transitions(f.footer())
    late = [t for t in tr if t[0] > anchor + 33.0]
    assert not any(t[2] == "disengaged" for t in late), late
    assert f.statuses[-1]["state"] in ("engaged", "fallback") and \
        f.statuses[-1]["link_ok"], f.statuses[-1]
    assert all(_finite_status(s) for s in f.statuses)
    _safe_commands(f)


SOLVER_FAULTS = """
[planner_faults]
fail_after_s = 5.0
fail_for_s = 3.0
nan_after_s = 12.0
nan_for_s = 2.0
overrun_after_s = 18.0
overrun_for_s = 5.0
overrun_s = 4.0
"""


@pytest.fixture(scope="module")
def solver_flight(tmp_path_factory):
    """Solver failures, NaN plans and overruns ([planner_faults]), then a battery sag to
    just above the planner's reserve (a projected breach)."""
    scenario = load_scenario("demo")
    eta0 = scenario.vehicle.battery.consumable_fraction
    remaining = (1.0 - eta0) + 0.001  # 400 J above the reserve: a 20 s horizon breaches
    f = Flight(tmp_path_factory.mktemp("solver-faults"), extra_toml=SOLVER_FAULTS,
               faults=(f"battery-sag@34:remaining={remaining}",))
    try:
        f.start()
        assert f.wait_state(("engaged",), 90.0), f.logs()
        f.fly(30.0)
        f.wait_state(("disengaged",), 15.0)
        f.fly(3.0)
        stop_child(f.daemon)
        stop_child(f.sim)
        yield f
    finally:
        f.stop()


def test_solver_failure_and_overrun_fly_the_previous_plan_then_fall_back(solver_flight):
    f = solver_flight
    foot = f.footer()
    tr = _transitions(foot)
    failing = [t for t in tr if t[2] == "fallback" and "solver failing" in t[3]]
    assert len(failing) >= 2, tr  # the failure window and the NaN / overrun windows
    recovered = [t for t in tr if t[1] == "fallback" and t[2] == "engaged"]
    assert len(recovered) >= 2, tr
    assert foot["plan_failures"] >= 10, foot
    assert foot["deadline_misses"] >= 5, foot  # the 4 s overruns
    slots = f.slots()
    injected = slots[-1].get("faults_injected", {})
    assert injected.get("fail", 0) >= 3 and injected.get("nan", 0) >= 1 and \
        injected.get("overrun", 0) >= 1, injected
    # commands kept flowing from the previous plan in the failure windows (no gap > 1 s
    # while engaged / fallback), and the standoff came only after fallback_hold_s
    active = [ln for ln in slots if ln["state"] in ("engaged", "fallback")]
    times = [ln["t_s"] for ln in active if ln["commands"]]
    gaps = np.diff(times)
    assert len(times) > 100 and gaps.max() < 1.0, gaps.max()
    _safe_commands(f)


def test_battery_reserve_breach_takes_the_configured_action_and_says_so(solver_flight):
    f = solver_flight
    tr = _transitions(f.footer())
    breach = [t for t in tr if t[2] == "disengaged" and "battery reserve" in t[3]]
    assert breach, tr
    assert "rtl" in breach[0][3]
    sag = next(e for e in f.fault_log()["events"] if e.get("kind") == "battery-sag")
    # A projection acts before the reserve is reached: the true battery at the breach is
    # still above it. How soon after the sag depends on the flight: a monitor faster than
    # its cheapest speed can slow down and ride on the harvest for a while (2026-12-17:
    # from 16.3 to 14.4 m/s over 8.4 s, 56 J used, 143 J left; docs/reliability.md).
    truth = f.truth()
    at = min(int(np.searchsorted(truth["unix_s"], breach[0][0])), len(truth["unix_s"]) - 1)
    reserve_j = f.capacity_j * (1.0 - f.scenario.vehicle.battery.consumable_fraction)
    assert 0.0 <= breach[0][0] - sag["unix_s"] < 15.0, (breach, sag)
    assert truth["battery_j"][at] > reserve_j, (truth["battery_j"][at], reserve_j)
    announced = [s for s in f.statuses if s.get("state") == "disengaged"]
    assert announced and "battery reserve breach projected" in announced[-1]["message"]
    # the aircraft is in RTL: the daemon asked for it (ArduPlane's own battery failsafe
    # is off in the sim, BATT_FS_LOW_ACT = 0)
    after = truth["mode"][truth["unix_s"] > breach[0][0] + 1.5]
    assert len(after) and set(after) == {"RTL"}, set(after)
    # a slot line holds the commands sent since the previous slot: RTL is in the
    # breach's own slot, and no setpoint follows it
    t_b = breach[0][0]
    rtl = [c for ln in f.slots() if t_b <= ln["t_s"] < t_b + 0.3 for c in ln["commands"]
           if c["type"] == "SetMode"]
    assert rtl and rtl[0]["mode"] == "RTL", rtl
    later = [c for ln in f.slots() if ln["t_s"] >= t_b + 0.3 for c in ln["commands"]]
    assert not any(c["type"] in ("AttitudeTarget", "PositionTarget") for c in later), later[:3]


@pytest.fixture(scope="module")
def killed_flight(tmp_path_factory):
    """kill -9 mid-flight, then a restart (as systemd's Restart=on-failure does)."""
    # auto_engage on: the restart must still not engage on its own (the engagement
    # marker the killed run left next to its record turns auto_engage off)
    f = Flight(tmp_path_factory.mktemp("kill-9"), auto_engage=True)
    facts: dict = {"flight": f}
    try:
        f.start()
        assert f.wait_state(("engaged",), 120.0), f.logs()
        f.fly(8.0)
        import psutil

        workers = psutil.Process(f.daemon.pid).children(recursive=True)
        facts["workers"] = len(workers)
        facts["killed_unix_s"] = time.time()
        f.daemon.send_signal(signal.SIGKILL)
        f.daemon.wait(5.0)
        facts["rc"] = f.daemon.returncode
        facts["after_kill"] = (f.out / "record" / "record.jsonl").read_bytes()
        # the planner worker notices its daemon is gone and exits (no orphan)
        _gone, alive = psutil.wait_procs(workers, timeout=5.0)
        facts["orphans"] = [p.pid for p in alive]
        for p in alive:
            p.kill()
        facts["restart_unix_s"] = time.time()
        f.start_daemon()
        facts["ready_again"] = f.wait_state(("ready",), 60.0)
        f.fly(12.0)
        facts["final_status"] = f.status()
        stop_child(f.daemon)
        stop_child(f.sim)
        yield facts
    finally:
        f.stop()


def test_the_flight_record_survives_kill_9(killed_flight, tmp_path):
    assert killed_flight["rc"] == -signal.SIGKILL
    assert killed_flight["workers"] >= 1 and killed_flight["orphans"] == []
    raw = killed_flight["after_kill"]
    lines = raw.decode().splitlines()
    docs = [json.loads(ln) for ln in lines]  # flushed per slot: every line whole
    assert docs[0]["kind"] == "header" and all(d["kind"] == "slot" for d in docs[1:])
    slots = docs[1:]
    assert len(slots) > 40 and sum(1 for d in slots if d["state"] == "engaged") > 30
    # the last slot written is within two slots of the kill
    assert killed_flight["killed_unix_s"] - slots[-1]["t_s"] < 0.5
    # a torn last line (a kill inside a write) is skipped by the reader
    torn = tmp_path / "record.jsonl"
    torn.write_bytes(raw + raw.splitlines()[-1][:37])
    assert read_record(torn) == docs


def test_restart_mid_flight_comes_back_safe_not_engaged(killed_flight):
    f: Flight = killed_flight["flight"]
    assert killed_flight["ready_again"], f.logs()
    assert killed_flight["final_status"]["state"] == "ready", killed_flight["final_status"]
    restart = killed_flight["restart_unix_s"]
    lines = f.record()
    headers = [i for i, ln in enumerate(lines) if ln.get("kind") == "header"]
    assert len(headers) == 2  # appended: the first run's record is kept
    second = [ln for ln in lines[headers[1]:] if ln.get("kind") == "slot"]
    assert len(second) > 50 and all(ln["t_s"] > restart for ln in second)
    assert not any(ln["state"] in ("planning", "engaged", "fallback") for ln in second)
    assert [c for ln in second for c in ln["commands"]] == []
    # the aircraft is still in GUIDED, as the killed daemon left it: nobody commands it
    assert second[-1]["vehicle"]["mode"] == "GUIDED"


def _hostile_payloads(now: float, rng) -> list[bytes]:
    """Malformed and implausible samples for the daemon's track key, freshly stamped."""
    good = {"schema_version": 1, "target_id": "target-1", "stamp_s": now,
            "lat_deg": -35.363261, "lon_deg": 149.16523, "alt_m": 684.0}
    out = [bytes(rng.integers(0, 256, int(rng.integers(1, 300)), dtype=np.uint8)),
           b"[" * 2000 + b"]" * 2000, b'{"target_id": "target-1", "stamp_s": NaN}',
           b"null", json.dumps({**good, "stamp_s": "now"}).encode(),
           json.dumps({**good, "target_id": "target-2"}).encode(),
           json.dumps({**good, "lat_deg": good["lat_deg"] + 0.5}).encode(),  # 55 km jump
           json.dumps({**good, "vn_m_s": 900.0, "ve_m_s": 0.0, "vd_m_s": 0.0}).encode(),
           json.dumps({**good, "stamp_s": now + 30.0}).encode(),
           json.dumps({**good, "stamp_s": now - 30.0}).encode(),
           json.dumps({**good, "alt_m": 1e7}).encode(), b"\xff" * 64]
    return out




def _ahead(track: Track, lead_s: float, north_m: float = 0.0, target_id: str | None = None
           ) -> Track:
    """``track`` flown ``lead_s`` on at its reported velocity (stamp moved with it),
    shifted ``north_m``, optionally under another target id."""
    ref = Home(track.lat_deg, track.lon_deg, track.alt_m)
    lat, lon, alt = to_geodetic(ref, track.ve_m_s * lead_s,
                                track.vn_m_s * lead_s + north_m, -track.vd_m_s * lead_s)
    return Track(target_id or track.target_id, track.stamp_s + lead_s, float(lat),
                 float(lon), float(alt), vn_m_s=track.vn_m_s, ve_m_s=track.ve_m_s,
                 vd_m_s=track.vd_m_s, pos_sigma_m=track.pos_sigma_m)


LOAD_OTHERS = ("target-2", "target-3", "target-4")
LOAD_RATE_HZ = 100.0  # 10x the target's 10 Hz, on the daemon's key and on each other key


def _track_load(f: Flight, bus: TrackBus, seconds: float) -> dict:
    """Valid tracks at 10x the normal rate on the daemon's key (the simulator's 10 Hz plus
    9 in between each: its latest track flown on at its velocity) and, on the keys of
    three other targets, plausible tracks 300 / 600 / 900 m north of the real one at
    LOAD_RATE_HZ each. Returns what was sent, and when."""
    session = f.hub.session
    own = session.declare_publisher(track_key("target-1"))
    others = {name: session.declare_publisher(track_key(name)) for name in LOAD_OTHERS}
    sent = {"own": 0, "others": 0}
    base_seen, k, ticks = None, 0, 0
    t_from, t0 = time.time(), time.monotonic()
    while (elapsed := time.monotonic() - t0) < seconds:
        latest = bus.latest
        if latest is not None:
            base, arrived = latest
            if base is not base_seen:
                base_seen, k = base, 0
            while k < 9 and time.monotonic() >= arrived + (k + 1) / LOAD_RATE_HZ:
                k += 1
                extra = _ahead(base, k / LOAD_RATE_HZ)
                with bus._lock:
                    bus.own_stamps.add(extra.stamp_s)
                own.put(extra.to_bytes())
                sent["own"] += 1
            while ticks < int(elapsed * LOAD_RATE_HZ):
                ticks += 1
                lead = time.monotonic() - arrived
                for i, (name, pub) in enumerate(others.items(), start=1):
                    pub.put(_ahead(base, lead, 300.0 * i, name).to_bytes())
                    sent["others"] += 1
        f.status()
        time.sleep(0.002)
    own.undeclare()
    for pub in others.values():
        pub.undeclare()
    return {**sent, "from": t_from, "to": time.time()}


@pytest.fixture(scope="module")
def flood_flight(tmp_path_factory, request):
    """PX4 flavour; first 15 s of track load (10x the rate on the daemon's key, three
    other targets on theirs: only when the slow set runs, whose test judges it), then a
    hostile peer floods the track key (about 600 bad samples/s, 60x the target's rate)
    for 20 s of engaged flight."""
    f = Flight(tmp_path_factory.mktemp("flood"), flavor="px4")
    facts: dict = {"flight": f}
    bus = TrackBus(f.hub.session)
    try:
        f.start()
        assert f.wait_state(("engaged",), 90.0), f.logs()
        f.fly(5.0)
        if any(i.name.startswith("test_track_load_10x") for i in request.session.items):
            facts["load"] = _track_load(f, bus, 15.0)
            f.fly(2.0)
        facts["bus"] = bus
        rng = np.random.default_rng(3)
        facts["flood_from"] = time.time()
        sent = 0
        end = time.monotonic() + 20.0
        pub = f.hub.session.declare_publisher("shadowwing/tracks/target-1")
        while time.monotonic() < end:
            for p in _hostile_payloads(time.time(), rng):
                pub.put(p)
                sent += 1
            f.status()
            time.sleep(0.02)
        pub.undeclare()
        facts["flood_to"] = time.time()
        facts["sent"] = sent
        f.fly(5.0)
        stop_child(f.daemon)
        stop_child(f.sim)
        yield facts
    finally:
        bus.close()
        f.stop()


def _in_band(f: Flight, t0: float, t1: float,
             states: tuple[str, ...] = ("engaged", "fallback")) -> tuple[float, int]:
    """Share of the slots in [t0, t1] in ``states`` whose true distance is in
    [d_min, d_max]."""
    truth = f.truth()
    p = f.scenario.planner
    ts = [ln["t_s"] for ln in f.slots() if t0 <= ln["t_s"] <= t1
          and ln["state"] in states]
    d = [math.dist([np.interp(t, truth["unix_s"], truth[k]) for k in ("x_m", "y_m", "z_m")],
                   [np.interp(t, truth["unix_s"], truth[k])
                    for k in ("target_x_m", "target_y_m", "target_z_m")]) for t in ts]
    return (float(np.mean([p.d_min_m <= x <= p.d_max_m for x in d])) if d else 0.0), len(d)


# In the slow set: on a loaded 2-core machine the test's own bus subscriber (the
# reference for which fixes were relayed) fell behind once (1 of 75 relayed fixes seen,
# 2026-12-15, full suite beside other jobs) although the daemon kept its deadline; the
# figures in docs/reliability.md come from a quiet run. The flood test keeps the default
# suite's load coverage.
@pytest.mark.slow
def test_track_load_10x_and_other_targets_keep_the_deadline_and_are_not_used(flood_flight):
    f: Flight = flood_flight["flight"]
    load, bus = flood_flight["load"], flood_flight["bus"]
    t0, t1 = load["from"], load["to"]
    span = t1 - t0
    own_key = track_key("target-1")
    # the load was on the bus: 10x on the daemon's key, 100 Hz on each other key
    own_rate = bus.count(own_key, t0, t1) / span
    other_rate = {n: bus.count(track_key(n), t0, t1) / span for n in LOAD_OTHERS}
    assert own_rate >= 8.0 * 10.0, own_rate
    assert all(r >= 0.8 * LOAD_RATE_HZ for r in other_rate.values()), other_rate
    # the daemon took in what came on its own key and nothing from the others: its
    # received count over the load (two statuses) matches the own key's arrivals
    during = [s for s in f.statuses if t0 <= s["stamp_s"] <= t1]
    assert len(during) > 40, len(during)
    a, b = during[0], during[-1]
    received = b["tracks_received"] - a["tracks_received"]
    on_own = bus.count(own_key, a["stamp_s"], b["stamp_s"])
    on_others = sum(bus.count(track_key(n), a["stamp_s"], b["stamp_s"]) for n in LOAD_OTHERS)
    assert on_others > 2 * on_own  # the other keys carried more than the daemon's
    assert abs(received - on_own) <= 0.03 * on_own + 10, (received, on_own, on_others)
    rejected = {k: b["tracks_rejected"][k] - a["tracks_rejected"][k]
                for k in b["tracks_rejected"]}
    assert rejected["wrong_target"] == 0, rejected  # not even delivered to the gate
    accepted = received - sum(rejected.values())
    assert accepted >= 0.8 * received, (accepted, received, rejected)
    # the loop kept its deadline (the allowance), slot lines 0.2 s apart, status finite,
    # engaged
    assert_deadline_ok(f.footer(), misses=b["deadline_misses"] - a["deadline_misses"])
    assert_deadline_ok(f.footer())
    slots = [ln for ln in f.slots() if t0 <= ln["t_s"] <= t1]
    assert_slot_gaps_ok([ln["t_s"] for ln in slots])
    assert all(_finite_status(s) for s in during)
    assert all(s["state"] == "engaged" for s in during), {s["state"] for s in during}
    # the fixes the loop used were target-1's (the others are 300 m or more away), and
    # the relayed ones between the simulator's were among them
    truth = f.truth()
    worst = 0.0
    for ln in slots:
        if "track" in ln:
            t = ln["track"]["stamp_s"]
            worst = max(worst, math.hypot(
                ln["track"]["x_m"] - np.interp(t, truth["unix_s"], truth["target_x_m"]),
                ln["track"]["y_m"] - np.interp(t, truth["unix_s"], truth["target_y_m"])))
    assert worst < 5.0, worst
    used = {ln["track"]["stamp_s"] for ln in slots if "track" in ln}
    relayed = used & bus.own_stamps
    assert len(relayed) >= 0.5 * len(used), (len(relayed), len(used))
    band, n = _in_band(f, t0, t1)
    assert n > 60 and band >= 0.95, (band, n)
    f.load_figures = {"span_s": round(span, 1), "own_rate_hz": round(own_rate, 1),
                      "other_rate_hz": {k: round(v, 1) for k, v in other_rate.items()},
                      "received": received, "on_own_key": on_own, "on_other_keys": on_others,
                      "accepted": accepted, "rejected": {k: v for k, v in rejected.items() if v},
                      "used_relayed": f"{len(relayed)}/{len(used)}", "worst_fix_m": worst,
                      "in_band": band, "slots": n, "sent": {k: load[k] for k in
                                                            ("own", "others")}}
    print("load:", f.load_figures)


def test_hostile_flood_keeps_the_deadline_the_band_and_counts_every_reject(flood_flight):
    f: Flight = flood_flight["flight"]
    foot = f.footer()
    rejected = foot["tracks_rejected"]
    sent = flood_flight["sent"]
    assert sent > 5000
    for reason in ("decode_error", "schema", "wrong_target", "future", "too_old",
                   "speed"):
        assert rejected[reason] > 0, rejected
    # every hostile sample was received and rejected (the target's own are all accepted)
    assert sum(rejected.values()) >= 0.99 * sent, (sum(rejected.values()), sent)
    assert_deadline_ok(foot)
    during = [s for s in f.statuses if flood_flight["flood_from"] <= s["stamp_s"]
              <= flood_flight["flood_to"]]
    assert len(during) > 50 and all(_finite_status(s) for s in during)
    assert all(s["state"] == "engaged" for s in during), {s["state"] for s in during}
    # the loop kept its period during the flood (a stall the flood caused lasts seconds)
    assert_slot_gaps_ok([ln["t_s"] for ln in f.slots()
                         if flood_flight["flood_from"] <= ln["t_s"] <= flood_flight["flood_to"]])
    summary, _ = analyse(f.scenario, f.out / "truth.csv", f.out / "record")
    f.flood_in_band = summary["in_band_fraction"]
    assert summary["in_band_fraction"] >= 0.95, summary["in_band_fraction"]
    _safe_commands(f)


def test_the_last_gate_refuses_out_of_envelope_setpoints_and_counts_them():
    """MavlinkIO.send checks every command against the envelope in force (the control
    loop sets it once the autopilot's limits are read): nothing outside goes out."""
    from service.daemon.commands import (
        AttitudeTarget,
        ChangeSpeed,
        CommandError,
        PositionTarget,
        Reposition,
    )
    from service.daemon.mavlink import MavlinkIO
    from service.daemon.vehicle import Envelope

    io = MavlinkIO(f"udpout:127.0.0.1:{free_port(socket.SOCK_DGRAM)}")  # never started
    env = Envelope(airspeed_min_m_s=10.0, airspeed_max_m_s=30.0, airspeed_cruise_m_s=14.0,
                   bank_max_deg=55.0, pitch_max_deg=25.0, pitch_min_deg=-20.0,
                   loiter_radius_m=80.0)
    io.set_envelope(env, up_min_m=20.0, up_max_m=230.0)
    bad = {"airspeed": ChangeSpeed(31.0), "bank": AttitudeTarget(math.radians(60), 0.0),
           "pitch": AttitudeTarget(0.0, math.radians(30), use_pitch=True),
           "altitude": Reposition(0.0, 0.0, 400.0),
           "distance": Reposition(600_000.0, 0.0, 100.0),
           "speed": PositionTarget(0.0, 0.0, 100.0, 60.0, 0.0, 0.0)}
    for reason, cmd in bad.items():
        assert io.envelope_violation(cmd)[0] == reason, cmd
        with pytest.raises(CommandError, match="outside the envelope"):
            io.send(cmd)
    stats = io.stats()
    assert stats["refused_envelope"] == len(bad) and stats["sent"] == 0
    assert stats["refused_reasons"] == dict.fromkeys(bad, 1)
    for ok in (ChangeSpeed(14.0), AttitudeTarget(math.radians(54), 0.0),
               Reposition(100.0, 0.0, 100.0, radius_m=80.0)):
        assert io.envelope_violation(ok) is None


def _soak(out: Path, duration_s: float, seed: int) -> dict:
    """Fly ``duration_s`` engaged under a random fault schedule; sample the daemon's RSS."""
    import psutil

    sched = random_schedule(seed, duration_s, mean_gap_s=15.0)
    specs = [f.spec() + (":prob=0.1" if f.kind in ("mavlink-loss", "mavlink-corrupt")
                         else "") for f in sched.faults]
    f = Flight(out, faults=tuple(specs), seed=seed)
    rss: list[tuple[float, float]] = []
    reengaged = 0
    try:
        f.start()
        assert f.wait_state(("engaged",), 90.0), f.logs()
        t0 = time.monotonic()
        proc = psutil.Process(f.daemon.pid)
        while time.monotonic() - t0 < duration_s:
            f.fly(5.0)
            mem = proc.memory_info().rss + sum(c.memory_info().rss for c in
                                               proc.children(recursive=True))
            rss.append((round(time.monotonic() - t0, 1), mem / 2**20))
            if f.status().get("state") == "disengaged":  # a lost link: the operator
                f.engage()
                reengaged += 1
        stop_child(f.daemon)
        stop_child(f.sim)
    finally:
        f.stop()
    lines = f.record()
    foot = f.footer()
    # the engaged state only: in fallback (a stale track) the standoff loiter leaves the
    # band by design
    in_band, band_slots = _in_band(f, -math.inf, math.inf, states=("engaged",))
    report = {"date": time.strftime("%Y-%m-%d"), "duration_s": duration_s, "seed": seed,
              "in_band_true": round(in_band, 4), "in_band_slots": band_slots,
              "schedule": specs, "slots": foot["slots"],
              "deadline_misses": foot["deadline_misses"], "engaged_s": foot["engaged_s"],
              "transitions": foot["transitions"][-30:],
              "states": foot["states"], "rss_mib": rss, "reengaged": reengaged,
              "faults": f.fault_log()["counts"], "tracks_rejected": foot["tracks_rejected"],
              "record": {"lines": len(lines), "header": lines[0]["kind"] == "header",
                         "footer": lines[-1]["kind"] == "footer"},
              "setpoint_checks": {k: v for k, v in setpoint_checks(lines, foot["limits"])
                                  .items() if k != "examples"}}
    (out / "soak.json").write_text(json.dumps(report, indent=1))
    return report


def _check_soak(r: dict) -> None:
    assert r["record"]["header"] and r["record"]["footer"], r["record"]
    slot_lines = r["record"]["lines"] - 2
    assert slot_lines == r["slots"], r  # one line per slot, none lost
    assert_deadline_ok(r)
    assert r["setpoint_checks"]["nonfinite"] == 0 and \
        r["setpoint_checks"]["out_of_envelope"] == 0, r["setpoint_checks"]
    assert sum(v for k, v in r["faults"].items() if k.endswith(":injected")) >= 3, r["faults"]
    assert r["engaged_s"] >= 0.9 * r["duration_s"], (r["engaged_s"], r["states"],
                                                     r["transitions"])
    # engaged_s counts the fallback state too: the planner must actually be flying the
    # target most of the time (the 2026-12-16 soak sat 1,148 s of 1,800 in fallback with
    # a solver whose time limit had eroded, and this line is what says so)
    assert r["states"].get("engaged", 0.0) >= 0.85 * r["duration_s"], (r["states"],
                                                                        r["transitions"])
    # and while engaged the aircraft must actually tail the target (true distance in the
    # band):
    # the 2026-12-16 soaks stayed "engaged" while a re-engagement after a link loss left
    # the monitor hundreds of metres behind for the rest of the flight
    assert r["in_band_true"] >= 0.9, (r["in_band_true"], r["in_band_slots"], r["transitions"])
    first = np.median([m for _, m in r["rss_mib"][:3]])
    last = np.median([m for _, m in r["rss_mib"][-3:]])
    assert last < first * 1.2 + 20, r["rss_mib"]  # bounded memory


def test_soak_short_with_random_faults(tmp_path):
    """1 minute engaged under a random fault schedule (default suite: two GPS glitches, a
    track dropout, MAVLink corruption; the 30 min soak is in the slow set). Not shorter:
    the dropout's 6 s of fallback must stay within the 15 % the check allows."""
    _check_soak(_soak(tmp_path, 60.0, seed=12))


@pytest.mark.slow
def test_soak_30_min_with_random_faults(tmp_path):
    """30 minutes engaged, real time (the daemon runs on the wall clock: a sped-up sim
    would starve its planner), under a random fault schedule: ~35 min of wall time."""
    _check_soak(_soak(tmp_path, 1800.0, seed=30))


@pytest.mark.slow
def test_a_reengagement_far_from_the_target_rejoins_the_band(tmp_path):
    """A 6 s MAVLink cut mid-flight: ArduPlane's GUIDED loiters away while the daemon is
    disengaged; after the engage command the plan is the rejoin guidance, then the SCA,
    and the true distance is back in the band and stays there (~3 min of wall time; the
    default suite checks the pieces: tests/unit/test_rejoin.py and the link flight above)."""
    f = Flight(tmp_path, faults=("mavlink-cut@20+6",))
    try:
        f.start()
        assert f.wait_state(("engaged",), 90.0), f.logs()
        assert f.wait_state(("disengaged",), 60.0), f.logs()
        assert wait_until(lambda: f.status().get("link_ok") is True, 20.0), f.logs()
        f.fly(1.0)
        reengage = time.time()
        f.engage()
        assert f.wait_state(("engaged",), 30.0), f.logs()
        f.fly(150.0)
        stop_child(f.daemon)
        stop_child(f.sim)
    finally:
        f.stop()
    slots = [ln for ln in f.slots() if ln["t_s"] > reengage and ln["state"] == "engaged"]
    statuses = [ln["plan"]["status"] for ln in slots if "plan" in ln]
    assert "rejoin" in statuses, sorted(set(statuses))
    last_rejoin = max(ln["t_s"] for ln in slots if ln.get("plan", {}).get("status") == "rejoin")
    assert last_rejoin - reengage <= 120.0, last_rejoin - reengage
    # from 10 s after the hand-back to the SCA on: in the band (true distances)
    share, n = _in_band(f, last_rejoin + 10.0, math.inf, states=("engaged",))
    assert n >= 50 and share >= 0.9, (share, n)
