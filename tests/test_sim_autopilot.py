"""The simulated autopilot as a pure state machine, flown closed loop with the plant."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_bridge import autopilot as apm
from sim_bridge.autopilot import Autopilot
from sim_bridge.plant import FixedWingPlant, PlantSettings

DT = 0.05
BIG_BATTERY = {"SIM_BATT_CAP_J": 1e7}


class Rig:
    """Autopilot + plant in sim time, starting airborne at 100 m flying east."""

    def __init__(self, flavor: str, params: dict | None = None, airborne: bool = True,
                 mode: str | None = None) -> None:
        settings = PlantSettings()
        merged = dict(BIG_BATTERY)
        merged.update(params or {})
        self.ap = Autopilot(flavor, settings.airframe, settings.battery, merged)
        cap = self.ap.battery.capacity_j
        if airborne:
            self.plant = FixedWingPlant(settings, (0.0, 0.0, 100.0), (12.0, 0.0, 0.0),
                                        on_ground=False)
            self.ap.armed = True
        else:
            self.plant = FixedWingPlant(settings, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                                        on_ground=True, heading_deg=90.0)
        self.plant.set_battery_capacity_j(cap)
        self.t = 0.0
        self.log: list = []
        if mode:
            self.ap.custom_mode = self.ap.modes[mode]
        self.run(0.1)

    def run(self, seconds: float, each=None) -> list:
        out = []
        for _ in range(int(round(seconds / DT))):
            if each is not None:
                each(self)
            cmd = self.ap.tick(self.t, self.plant.state)
            state = self.plant.step(cmd, DT)
            self.t += DT
            out.append(state)
        self.log.extend(out)
        return out

    def mode(self, name: str) -> int:
        return self.ap.set_mode(self.t, self.ap.modes[name])


def _dist(states, e, n) -> np.ndarray:
    return np.array([math.hypot(s.east_m - e, s.north_m - n) for s in states])


def test_ardupilot_takeoff_climbs_to_tkoff_alt_then_loiters():
    rig = Rig("ardupilot", {"TKOFF_ALT": 40.0}, airborne=False)
    assert rig.run(2.0)[-1].on_ground  # armable, idle on the ground
    assert rig.mode("TAKEOFF") == apm.ACCEPTED
    assert rig.ap.command(rig.t, apm.CMD_ARM_DISARM, (1, 0, 0, 0)) == apm.ACCEPTED
    states = rig.run(40.0)
    assert not states[-1].on_ground and states[-1].up_m == pytest.approx(40.0, abs=3.0)
    assert rig.ap.mode_name == "LOITER"
    # no disarm in flight unless forced
    assert rig.ap.command(rig.t, apm.CMD_ARM_DISARM, (0, 0, 0, 0)) == apm.FAILED
    assert rig.ap.armed


def test_guided_global_int_changes_only_altitude():
    rig = Rig("ardupilot", mode="LOITER")
    assert rig.mode("GUIDED") == apm.ACCEPTED
    here = rig.plant.state
    far = (8000.0, 8000.0, 160.0)  # lat/lon far away, alt 160 m above home
    rig.ap.on_position_target_global(rig.t, apm.FRAME_GLOBAL_REL_INT, 0, far)
    states = rig.run(60.0)
    assert states[-1].up_m == pytest.approx(160.0, abs=2.0)
    # it kept circling where GUIDED began instead of heading for the far point
    assert _dist(states, here.east_m, here.north_m).max() < 2 * 80.0 + 10.0
    assert _dist(states, 8000.0, 8000.0).min() > 11000.0
    # Z_IGNORE set: the altitude is kept
    rig.ap.on_position_target_global(rig.t, apm.FRAME_GLOBAL_REL_INT, apm.Z_IGNORE,
                                     (0.0, 0.0, 300.0))
    assert rig.run(10.0)[-1].up_m == pytest.approx(160.0, abs=2.0)
    # a non-global frame is dropped with a STATUSTEXT
    rig.ap.statustexts.clear()
    rig.ap.on_position_target_global(rig.t, apm.FRAME_LOCAL_NED, 0, (0.0, 0.0, 300.0))
    assert any("frame" in text for _, text in rig.ap.statustexts)
    assert rig.run(10.0)[-1].up_m == pytest.approx(160.0, abs=2.0)


def test_guided_local_ned_offsets_altitude_only_in_local_offset_frame():
    rig = Rig("ardupilot", mode="GUIDED")
    rig.ap.on_position_target_local(rig.t, apm.FRAME_LOCAL_NED, 0, 500.0, 500.0, -50.0)
    assert rig.run(20.0)[-1].up_m == pytest.approx(100.0, abs=2.0)
    rig.ap.on_position_target_local(rig.t, apm.FRAME_LOCAL_OFFSET_NED, 0, 500.0, 500.0, -30.0)
    assert rig.run(30.0)[-1].up_m == pytest.approx(130.0, abs=2.0)


@pytest.mark.parametrize("ccw", [False, True])
def test_do_reposition_flies_there_then_loiters_at_radius(ccw):
    rig = Rig("ardupilot", mode="LOITER")
    point = (500.0, 300.0, 120.0)
    # from LOITER without the change-mode bit: refused
    assert rig.ap.command(rig.t, apm.CMD_DO_REPOSITION, (-1, 0, 60, 0), point) == apm.FAILED
    result = rig.ap.command(rig.t, apm.CMD_DO_REPOSITION, (-1, 1, 60, 1 if ccw else 0), point)
    assert result == apm.ACCEPTED and rig.ap.mode_name == "GUIDED"
    rig.run(90.0)
    tail = rig.run(40.0)
    d = _dist(tail, 500.0, 300.0)
    assert np.all(np.abs(d - 60.0) < 5.0)
    assert tail[-1].up_m == pytest.approx(120.0, abs=2.0)
    # direction: sign of the angular momentum about the point (z up: > 0 is CCW)
    h = [(s.east_m - 500.0) * s.ground_vel_north_m_s - (s.north_m - 300.0)
         * s.ground_vel_east_m_s for s in tail]
    assert (np.mean(h) > 0) == ccw
    # without param3 the radius stays; WP_LOITER_RAD applies on a fresh GUIDED entry
    rig.mode("LOITER")
    rig.mode("GUIDED")
    assert rig.ap.command(rig.t, apm.CMD_DO_REPOSITION, (-1, 0, 0, 0),
                          (0.0, 0.0, 120.0)) == apm.ACCEPTED
    rig.run(120.0)
    assert np.all(np.abs(_dist(rig.run(30.0), 0.0, 0.0) - 80.0) < 6.0)


def test_guided_change_speed_heading_altitude():
    rig = Rig("ardupilot", mode="LOITER")
    cmd = rig.ap.command
    assert cmd(rig.t, apm.CMD_GUIDED_CHANGE_SPEED, (0, 18, 0, 0)) == apm.FAILED  # not GUIDED
    rig.mode("GUIDED")
    assert cmd(rig.t, apm.CMD_GUIDED_CHANGE_SPEED, (0, 99, 0, 0)) == apm.DENIED  # > MAX
    assert cmd(rig.t, apm.CMD_GUIDED_CHANGE_SPEED, (1, 18, 0, 0)) == apm.DENIED  # ground
    assert cmd(rig.t, apm.CMD_GUIDED_CHANGE_SPEED, (0, 18, 0, 0)) == apm.ACCEPTED
    assert cmd(rig.t, apm.CMD_GUIDED_CHANGE_HEADING, (0, 180, 0, 0)) == apm.ACCEPTED
    assert cmd(rig.t, apm.CMD_GUIDED_CHANGE_ALTITUDE, (0, 0, 0, 0), (math.nan, math.nan, 140),
               apm.FRAME_GLOBAL_REL) == apm.ACCEPTED
    s = rig.run(40.0)[-1]
    assert s.airspeed_m_s == pytest.approx(18.0, abs=0.3)
    assert s.up_m == pytest.approx(140.0, abs=2.0)
    course = math.degrees(math.atan2(s.ground_vel_east_m_s, s.ground_vel_north_m_s)) % 360
    assert course == pytest.approx(180.0, abs=3.0)


def test_set_attitude_target_lapses_after_3_s():
    rig = Rig("ardupilot", mode="GUIDED")
    centre = (rig.plant.state.east_m, rig.plant.state.north_m)
    bank = math.radians(-20.0)  # a steady left bank; the GUIDED loiter turns right

    def send(r):
        rig.ap.on_attitude_target(r.t, 0b00000111, bank, 0.0, 0.5)

    forced = rig.run(8.0, each=send)
    assert forced[-1].roll_rad == pytest.approx(bank, abs=math.radians(2))
    t_last = rig.t - DT
    within = rig.run(2.5)
    assert within[-1].roll_rad == pytest.approx(bank, abs=math.radians(2))
    assert rig.ap.attitude_override_active(t_last + 2.9)
    assert not rig.ap.attitude_override_active(t_last + 3.1)
    rig.run(60.0)
    after = rig.run(20.0)  # back on the GUIDED circle (clockwise, right bank)
    assert np.all(np.abs(_dist(after, *centre) - 80.0) < 6.0)
    assert np.all([s.roll_rad > 0.0 for s in after])
    # outside GUIDED the message is ignored
    rig.mode("LOITER")
    rig.ap.on_attitude_target(rig.t, 0, bank, 0.0, 0.5)
    assert not rig.ap.attitude_override_active(rig.t)


def test_battery_reserve_triggers_rtl():
    rig = Rig("ardupilot", {"SIM_BATT_CAP_J": 4000.0}, mode="GUIDED")
    rig.plant.set_battery_j(2100.0)  # reserve = 2000 J
    rig.run(20.0)
    assert rig.ap.mode_name == "RTL"
    assert any("reserve" in text for _, text in rig.ap.statustexts)
    rig.run(120.0)
    tail = rig.run(30.0)
    assert np.all(_dist(tail, 0.0, 0.0) < 80.0 + 10.0)


def test_px4_mode_numbers():
    assert apm.PX4_MODES["OFFBOARD"] == 6 << 16
    assert apm.PX4_MODES["AUTO.LOITER"] == (4 << 16) | (3 << 24)
    assert apm.PX4_MODES["AUTO.RTL"] == (4 << 16) | (5 << 24)


def _stream(point):
    def each(r):
        r.ap.on_position_target_local(r.t, apm.FRAME_LOCAL_NED, 0b0000111111111000, *point)
    return each


@pytest.mark.parametrize("action,expected", [(5, "AUTO.LOITER"), (3, "AUTO.RTL")])
def test_px4_offboard_needs_stream_and_fails_safe_on_loss(action, expected):
    rig = Rig("px4", {"COM_OBL_RC_ACT": action}, mode="AUTO.LOITER")
    offboard = rig.ap.modes["OFFBOARD"]
    assert rig.ap.command(rig.t, apm.CMD_DO_SET_MODE, (1, 6, 0, 0)) == apm.TEMPORARILY_REJECTED
    rig.ap.on_position_target_local(rig.t, apm.FRAME_LOCAL_NED, 0, 0.0, 600.0, -100.0)
    assert rig.ap.set_mode(rig.t, offboard) == apm.TEMPORARILY_REJECTED  # one is no stream
    point = (0.0, 600.0, -130.0)  # north, east, down
    rig.run(1.0, each=_stream(point))  # 20 Hz
    assert rig.ap.command(rig.t, apm.CMD_DO_SET_MODE, (1, 6, 0, 0)) == apm.ACCEPTED
    flown = rig.run(40.0, each=_stream(point))
    assert rig.ap.mode_name == "OFFBOARD"
    d = _dist(flown, 600.0, 0.0)
    assert d[-1] < d[0] - 300.0 and flown[-1].up_m == pytest.approx(130.0, abs=3.0)
    rig.run(rig.ap.p("COM_OF_LOSS_T") - 0.2)  # stream stopped, still within the timeout
    assert rig.ap.mode_name == "OFFBOARD"
    rig.run(0.5)
    assert rig.ap.mode_name == expected
    assert any("offboard" in text.lower() for _, text in rig.ap.statustexts)


def test_px4_velocity_only_setpoints_do_not_steer():
    rig = Rig("px4", mode="AUTO.LOITER")
    vel_only = 0b0000110111000111  # position and acceleration ignored

    def each(r):
        r.ap.on_position_target_local(r.t, apm.FRAME_LOCAL_NED, vel_only, math.nan, math.nan,
                                      math.nan)

    rig.run(1.0, each=each)
    assert rig.ap.command(rig.t, apm.CMD_DO_SET_MODE, (1, 6, 0, 0)) == apm.ACCEPTED
    states = rig.run(30.0, each=each)
    assert rig.ap.mode_name == "OFFBOARD"  # the stream is proof of life...
    assert _dist(states, states[0].east_m, states[0].north_m).max() < 2 * 80.0 + 10.0  # ...only


def test_params_are_typed_and_validated():
    ap = Autopilot("ardupilot", PlantSettings().airframe, PlantSettings().battery)
    assert ap.set_param("WP_LOITER_RAD", 61.6).value == 62.0
    assert ap.set_param("NOPE", 1.0) is None
    assert ap.set_param("AIRSPEED_CRUISE", math.nan) is None
    with pytest.raises(ValueError):
        Autopilot("inav", PlantSettings().airframe, PlantSettings().battery)
