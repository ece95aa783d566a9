"""The vertical channel against a real TECS: heights at the MAVLink edge, a plan start
inside the planner's bounds, replanning judged per channel, altitude commands inside the
floor with a rate, and no GUIDED-only command before GUIDED is confirmed."""

from __future__ import annotations

import math
import os
from dataclasses import replace

import numpy as np
import pymap3d
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mav  # noqa: E402

from planner.mpc import MpcPlanner  # noqa: E402
from planner.sca import rollout  # noqa: E402
from planner.settings import FixedWingSettings, PlannerSettings, VehicleModel  # noqa: E402
from planner.slotscore import score_plan  # noqa: E402
from planner.types import MonitorState, PlanResult, PlanStatus, TargetForecast  # noqa: E402
from service.daemon.adapters import make_adapter  # noqa: E402
from service.daemon.commands import (  # noqa: E402
    AttitudeTarget,
    ChangeAltitude,
    ChangeSpeed,
    CommandError,
    Reposition,
    SetMode,
)
from service.daemon.config import DaemonConfig  # noqa: E402
from service.daemon.control_loop import ControlLoop  # noqa: E402
from service.daemon.engagement import Decision, State  # noqa: E402
from service.daemon.limits import START_UP_MARGIN_M, start_state_in_bounds  # noqa: E402
from service.daemon.mavlink import MavlinkIO  # noqa: E402
from service.daemon.vehicle import Envelope, VehicleState  # noqa: E402
from wire.geodesy import Home, to_geodetic, to_local  # noqa: E402

HOME = Home(-35.3632610, 149.1652299, 584.09)
ENVELOPE = Envelope(airspeed_min_m_s=10.0, airspeed_max_m_s=30.0, airspeed_cruise_m_s=14.0,
                    bank_max_deg=55.0, pitch_max_deg=20.0, pitch_min_deg=-20.0,
                    loiter_radius_m=80.0, up_min_m=101.0, up_max_m=400.0)


# -- heights at the edge ---------------------------------------------------------------
def test_a_constant_altitude_ten_km_out_is_the_same_height_in_the_local_frame():
    """A point 10 km from home at 100 m above home (built with pymap3d on the ellipsoid,
    independently of wire.geodesy) reads as up = 100 m, not the tangent plane's 92.2 m;
    and what we send for a planned point 10 km out is its height above home."""
    # 10 km east on the tangent plane, d^2 / 2R below it: back at home's altitude
    lat, lon, _ = pymap3d.enu2geodetic(10_000.0, 0.0, -7.85, *HOME.as_tuple())
    alt = HOME.alt_m + 100.0
    east, north, up = to_local(HOME, lat, lon, alt)
    assert up == pytest.approx(100.0, abs=1e-9)
    assert east == pytest.approx(10_000.0, abs=0.01) and abs(north) < 0.01
    _, _, tangent_up = pymap3d.geodetic2enu(lat, lon, alt, *HOME.as_tuple())
    assert 100.0 - tangent_up == pytest.approx(10_000.0**2 / (2 * 6.371e6), rel=0.01)
    glat, glon, galt = to_geodetic(HOME, 10_000.0, 0.0, 101.0)
    assert galt == pytest.approx(HOME.alt_m + 101.0, abs=1e-9)
    assert to_local(HOME, glat, glon, galt) == pytest.approx((10_000.0, 0.0, 101.0), abs=1e-6)


class _Wire(MavlinkIO):
    """The MAVLink edge with its transport replaced by a list of what it would send."""

    def __init__(self) -> None:
        super().__init__("udpout:127.0.0.1:9", flavor="ardupilot", home=HOME)
        self.sent: list[tuple] = []

    def _emit(self, frame) -> bool:
        self.sent.append(tuple(frame))
        return True


def test_the_wire_carries_the_planned_points_height_above_home_ten_km_out():
    io = _Wire()
    io.set_envelope(ENVELOPE, up_min_m=101.0, up_max_m=400.0)
    assert io.send(Reposition(10_000.0, 0.0, 101.0))
    assert io.send(ChangeAltitude(104.0, rate_m_s=1.5))
    (rep, alt) = io.sent
    lat, lon, _ = pymap3d.enu2geodetic(10_000.0, 0.0, -7.85, *HOME.as_tuple())
    assert rep[1] == mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT and rep[8] == pytest.approx(101.0)
    assert abs(rep[6] * 1e-7 - lat) < 2e-7 and abs(rep[7] * 1e-7 - lon) < 2e-7
    assert alt[0] == mav.MAV_CMD_GUIDED_CHANGE_ALTITUDE
    assert alt[8] == pytest.approx(104.0) and alt[4] == pytest.approx(1.5)
    # the gate's floor is the planner's floor
    with pytest.raises(CommandError, match="above home outside"):
        io.send(ChangeAltitude(100.9, rate_m_s=1.0))


# -- the plan's start ------------------------------------------------------------------
def test_a_start_below_the_floor_while_diving_is_brought_inside_and_plans_feasibly():
    """TECS left the aircraft 3 m under the floor, sinking at 3 m/s: the start comes up to
    the floor with a sink it can stop before the floor, and the slot solved from it is
    feasible on the exact model (it was PrimalInfeasible from the raw state)."""
    horizon = 30
    st = PlannerSettings(horizon=horizon, z_min_m=101.0, d_min_m=3.0, d_max_m=20.0)
    af = replace(FixedWingSettings(), v_min_m_s=11.0, v_max_m_s=29.0)
    vehicle = replace(VehicleModel(), airframe=af)
    raw_pos, raw_vel = np.array([0.0, 0.0, 98.0]), np.array([14.0, 0.0, -3.0])
    pos, vel = start_state_in_bounds(raw_pos, raw_vel, af, st.z_min_m, st.z_max_m)
    assert pos[2] == pytest.approx(st.z_min_m + START_UP_MARGIN_M)
    assert -af.sin_dive_max * np.linalg.norm(vel) <= vel[2] < 0.0
    assert np.linalg.norm(vel) == pytest.approx(np.linalg.norm(raw_vel))
    # slow enough to stop above the floor with half the acceleration bound
    assert vel[2] ** 2 <= 2 * 0.5 * af.a_max_m_s2 * (pos[2] - st.z_min_m) + 1e-9
    t = st.slot_s * np.arange(1, horizon + 1)
    target = np.column_stack([12.0 + 14.0 * t, np.zeros(horizon), np.full(horizon, 100.0)])
    forecast = TargetForecast(t, target, np.full(horizon, 0.5))
    state = MonitorState(0.0, pos, vel, 4.0e5)
    result = MpcPlanner(st, vehicle).step(state, forecast)
    assert result.status is not PlanStatus.FALLBACK, result.message
    assert score_plan(result.plan, state, forecast, st, vehicle).feasible(1e-6)
    inside = np.array([5.0, 2.0, 150.0]), np.array([13.0, 1.0, 0.5])
    held = start_state_in_bounds(*inside, af, st.z_min_m, st.z_max_m)
    np.testing.assert_allclose(held[0], inside[0])
    np.testing.assert_allclose(held[1], inside[1])


def _loop(tmp_path, **adapter) -> ControlLoop:
    cfg = DaemonConfig()
    cfg = replace(cfg, adapter=replace(cfg.adapter, **adapter))
    loop = ControlLoop(cfg, mav=None, zen=None, worker=None, marker=tmp_path / "m")
    loop.slot_s = 0.2
    return loop


def _level_plan(status: PlanStatus = PlanStatus.CONVERGED, up: float = 102.0,
                n: int = 50) -> PlanResult:
    plan = rollout(np.array([0.0, 0.0, up]), np.array([14.0, 0.0, 0.0]), np.zeros((n, 3)), 0.2)
    return PlanResult(status=status, plan=plan, objective_j=1.0, energy_j=1.0,
                      disguise_m2=1.0, iterations=1, solve_time_s=0.01, solver_time_s=0.01,
                      slack_dist_m=0.0, slack_energy_j=0.0)


@pytest.mark.parametrize("dp, dv, expected", [
    ((1.0, 0.5, 4.0), (0.5, 0.3, 4.5), "plan"),  # a TECS vertical swing alone
    ((8.0, 0.0, 1.0), (0.0, 0.0, 0.5), "measured-horizontal"),
    ((0.0, 1.0, 14.0), (0.0, 0.0, 1.0), "measured-vertical"),
    ((9.0, 0.0, 14.0), (0.0, 4.0, 0.0), "measured"),
])
def test_replanning_compares_the_horizontal_and_vertical_channels_apart(
        tmp_path, dp, dv, expected):
    loop = _loop(tmp_path)
    loop.plan, loop.plan_t0_s = _level_plan(), 100.0
    prev_pos, prev_vel = np.array([2.8, 0.0, 102.0]), np.array([14.0, 0.0, 0.0])
    pos, vel = prev_pos + np.array(dp), prev_vel + np.array(dv)
    start_pos, start_vel = loop._anchor_on_plan(100.2, pos, vel)
    assert loop._start_from == expected
    horizontal = expected in ("plan", "measured-vertical")
    vertical = expected in ("plan", "measured-horizontal")
    np.testing.assert_allclose(start_pos[:2], (prev_pos if horizontal else pos)[:2], atol=1e-9)
    assert start_pos[2] == pytest.approx((prev_pos if vertical else pos)[2])
    assert start_vel[2] == pytest.approx((prev_vel if vertical else vel)[2])


# -- altitude commands -----------------------------------------------------------------
class _Ref:
    def __init__(self, up: float, vel_up: float = 0.0) -> None:
        self.up, self.vel_up = up, vel_up

    def __call__(self, t: float):
        from planner.setpoint import Setpoint
        return Setpoint(t, 14.0 * t, 0.0, self.up, 14.0, 0.0, self.vel_up, 0.0, 0.0, 0.0)


def _state(up: float, mode: str = "GUIDED") -> VehicleState:
    return VehicleState(0.0, 0.0, 0.0, up, 14.0, 0.0, 0.0, roll_rad=0.0, airspeed_m_s=14.0,
                        mode_name=mode, flavor="ardupilot", airborne=True, armed=True)



def test_altitude_commands_stay_on_the_floor_with_a_rate_tecs_can_follow():
    adapter = make_adapter("ardupilot", "attitude")
    adapter.start(0.0, _state(99.0), ENVELOPE)
    below = [c for c in adapter.step(0.0, _state(99.0), _Ref(97.5), ENVELOPE)
             if isinstance(c, ChangeAltitude)]
    assert below and below[0].up_m == pytest.approx(ENVELOPE.up_min_m)
    # never 0 (ArduPlane's 1000 m/s), and high enough that ArduPlane hands TECS a 5 m gap
    # in one 10 Hz update: a rate of TECS's own climb limit holds the height 2-3x worse
    # (tests/unit/test_sim_autopilot.py, the replay of docs/simulator.md)
    assert below[0].rate_m_s >= 50.0
    # a raised floor (the target climbed) raises the command; the ceiling bounds it
    raised = replace(ENVELOPE, up_min_m=130.0)
    adapter.start(1.0, _state(120.0), raised)
    up = [c.up_m for c in adapter.step(1.0, _state(120.0), _Ref(110.0), raised)
          if isinstance(c, ChangeAltitude)]
    assert up == [pytest.approx(130.0)]
    adapter.start(2.0, _state(120.0), ENVELOPE)
    up = [c.up_m for c in adapter.step(2.0, _state(120.0), _Ref(900.0), ENVELOPE)
          if isinstance(c, ChangeAltitude)]
    assert up == [pytest.approx(ENVELOPE.up_max_m)]
    # stop(): the loiter where the plane is, but not below the floor
    adapter.start(3.0, _state(95.0), ENVELOPE)
    adapter.step(3.0, _state(95.0), _Ref(102.0), ENVELOPE)
    assert all(c.up_m >= ENVELOPE.up_min_m for c in adapter.stop(3.1) if hasattr(c, "up_m"))


class _Mav:
    """A link that records what the loop sends and reports a mode we set."""

    def __init__(self) -> None:
        self.sent: list = []
        self.mode = "CRUISE"
        self.link_ok = True

    def state(self) -> VehicleState:
        return _state(102.0, self.mode)

    def send(self, cmd) -> bool:
        self.sent.append(cmd)
        return True


def test_guided_is_requested_before_any_guided_only_command_and_they_follow_it(tmp_path):
    mav_link = _Mav()
    loop = _loop(tmp_path)
    loop.mav, loop.flavor = mav_link, "ardupilot"
    loop.adapter = make_adapter("ardupilot", "attitude")
    loop.envelope = ENVELOPE
    loop.plan, loop.plan_t0_s = _level_plan(), loop.now()
    loop.decision = Decision(State.ENGAGED, command=True)
    loop._mode_request_pending = True
    for _ in range(3):  # the autopilot has not switched yet
        loop.command_step()
    assert [type(c) for c in mav_link.sent] == [SetMode], mav_link.sent
    mav_link.mode = "GUIDED"
    loop.command_step()
    kinds = [type(c) for c in mav_link.sent[1:]]
    assert AttitudeTarget in kinds and ChangeSpeed in kinds and ChangeAltitude in kinds
    assert all(c.up_m >= ENVELOPE.up_min_m for c in mav_link.sent if hasattr(c, "up_m"))
    assert all(math.isfinite(v) for c in mav_link.sent for v in vars(c).values()
               if isinstance(v, float))
