"""The engagement state machine (service/daemon/engagement.py), transition by transition."""

from __future__ import annotations

from dataclasses import replace

import pytest

from service.daemon.engagement import EngagementMachine, Inputs, State

GOOD = Inputs(now_s=0.0, link_ok=True, track_fresh=True, airborne=True, in_command_mode=True,
              plan_ready=True, plan_ok=True)


def run(machine: EngagementMachine, steps: list[Inputs]):
    return [machine.step(i) for i in steps]


def at(t: float, **changes) -> Inputs:
    return replace(GOOD, now_s=t, **changes)


def test_idle_until_everything_is_there_and_ready_until_enabled() -> None:
    m = EngagementMachine(auto_engage=False)
    d = m.step(at(0.0, track_fresh=False))
    assert d.state is State.IDLE and not d.command and "track" in d.reason
    d = m.step(at(0.2, airborne=False))
    assert d.state is State.IDLE and "airborne" in d.reason
    d = m.step(at(0.4, in_command_mode=False))  # not allowed to request the mode
    assert d.state is State.IDLE and "command mode" in d.reason
    d = m.step(at(0.6))
    assert d.state is State.READY and not d.command
    d = m.step(at(0.8, engage_requested=True, plan_ready=False))
    assert d.state is State.PLANNING and not d.command


def test_planning_waits_for_the_cold_start_then_engages() -> None:
    m = EngagementMachine(auto_engage=True)
    d = m.step(at(0.0))  # even with a plan at hand: a fresh cold start first
    assert d.state is State.PLANNING and not d.command
    d = m.step(at(5.0, plan_ready=False, plan_ok=False))
    assert d.state is State.PLANNING and not d.command
    d = m.step(at(5.2))
    assert d.state is State.ENGAGED and d.command


def test_pilot_mode_change_disengages_at_once_and_auto_engage_does_not_fight_back() -> None:
    m = EngagementMachine(auto_engage=True)
    run(m, [at(0.0), at(0.2)])
    assert m.state is State.ENGAGED
    d = m.step(at(0.4, in_command_mode=False))
    assert d.state is State.DISENGAGED and not d.command and "left the command mode" in d.reason
    # the pilot puts it back in GUIDED: still no command without an engage command
    for t in (0.6, 0.8, 1.0):
        d = m.step(at(t))
        assert d.state is State.DISENGAGED and not d.command
    d = m.step(at(1.2, engage_requested=True))
    assert d.state is State.PLANNING and not d.command
    assert m.step(at(1.4, plan_ready=False)).state is State.PLANNING
    assert m.step(at(1.6)).state is State.ENGAGED


def test_request_mode_is_asked_once_and_times_out() -> None:
    m = EngagementMachine(auto_engage=True, request_mode=True, mode_timeout_s=2.0)
    assert m.step(at(-0.2, in_command_mode=False)).state is State.PLANNING
    d = m.step(at(0.0, in_command_mode=False))
    assert d.state is State.ENGAGED and d.command and d.request_mode
    d = m.step(at(0.2, in_command_mode=False))
    assert d.command and not d.request_mode  # asked once
    d = m.step(at(2.5, in_command_mode=False))
    assert d.state is State.DISENGAGED and "did not enter" in d.reason


def test_request_mode_then_mode_seen_then_left() -> None:
    m = EngagementMachine(auto_engage=True, request_mode=True)
    run(m, [at(-0.2, in_command_mode=False), at(0.0, in_command_mode=False), at(0.2)])
    assert m.state is State.ENGAGED
    d = m.step(at(0.4, in_command_mode=False))
    assert d.state is State.DISENGAGED


def test_fallback_holds_the_plan_then_stands_off_then_recovers() -> None:
    m = EngagementMachine(auto_engage=True, fallback_hold_s=3.0)
    run(m, [at(-0.2), at(0.0)])
    d = m.step(at(1.0, track_fresh=False))
    assert d.state is State.FALLBACK and d.command and not d.standoff
    d = m.step(at(3.9, track_fresh=False))
    assert d.state is State.FALLBACK and not d.standoff
    d = m.step(at(4.1, track_fresh=False))
    assert d.state is State.FALLBACK and d.standoff
    d = m.step(at(5.0))
    assert d.state is State.ENGAGED and not d.standoff
    d = m.step(at(6.0, plan_ok=False))
    assert d.state is State.FALLBACK and "solver" in d.reason


def test_reserve_breach_disengages_with_the_configured_action() -> None:
    m = EngagementMachine(auto_engage=True, reserve_action="rtl")
    run(m, [at(-0.2), at(0.0)])
    d = m.step(at(0.2, reserve_breach_projected=True))
    assert d.state is State.DISENGAGED and d.reserve_action == "rtl" and not d.command
    m2 = EngagementMachine(auto_engage=True, reserve_action="none")
    run(m2, [at(-0.2), at(0.0)])
    d = m2.step(at(0.2, reserve_breach_projected=True))
    assert d.state is State.ENGAGED and d.reserve_action is None


def test_link_loss_and_disengage_command() -> None:
    m = EngagementMachine(auto_engage=True)
    run(m, [at(-0.2), at(0.0)])
    d = m.step(at(0.2, link_ok=False))
    assert d.state is State.DISENGAGED and "link" in d.reason
    m = EngagementMachine(auto_engage=True)
    run(m, [at(-0.2), at(0.0)])
    d = m.step(at(0.2, disengage_requested=True))
    assert d.state is State.DISENGAGED and not d.command


def test_transitions_are_logged_in_order() -> None:
    m = EngagementMachine(auto_engage=True)
    run(m, [at(0.0, track_fresh=False), at(0.2), at(0.4), at(0.6, in_command_mode=False)])
    path = [(a, b) for _, a, b, _ in m.transitions]
    assert path == [("idle", "planning"), ("planning", "engaged"), ("engaged", "disengaged")]


def test_bad_reserve_action_is_rejected() -> None:
    with pytest.raises(ValueError, match="reserve_action"):
        EngagementMachine(reserve_action="land")


def test_planning_gives_up_after_the_cold_start_timeout() -> None:
    m = EngagementMachine(auto_engage=True, planning_timeout_s=10.0)
    assert m.step(at(0.0)).state is State.PLANNING
    assert m.step(at(9.0, plan_ready=False)).state is State.PLANNING
    d = m.step(at(10.5, plan_ready=False))
    assert d.state is State.DISENGAGED and "cold start" in d.reason and not d.command
