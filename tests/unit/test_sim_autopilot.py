"""The simulated autopilot as a pure state machine, flown closed loop with the plant."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_bridge import autopilot as apm
from sim_bridge.airframes import AIRFRAMES, airframe
from sim_bridge.autopilot import Autopilot
from sim_bridge.plant import FixedWingPlant, PlantSettings
from sim_bridge.tecs import Tecs, TecsInput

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
            self.plant = FixedWingPlant(settings, (0.0, 0.0, 100.0), (15.0, 0.0, 0.0),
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
    assert cmd(rig.t, apm.CMD_GUIDED_CHANGE_SPEED, (0, 99, 0, 0)) == apm.FAILED  # > MAX
    assert cmd(rig.t, apm.CMD_GUIDED_CHANGE_SPEED, (1, 18, 0, 0)) == apm.DENIED  # ground
    assert cmd(rig.t, apm.CMD_GUIDED_CHANGE_SPEED, (0, 18, 0, 0)) == apm.ACCEPTED
    # param3: the lateral-acceleration limit (ArduPlane floors it at 0.05 m/s^2)
    assert cmd(rig.t, apm.CMD_GUIDED_CHANGE_HEADING, (0, 180, 5, 0)) == apm.ACCEPTED
    assert cmd(rig.t, apm.CMD_GUIDED_CHANGE_ALTITUDE, (0, 0, 0, 0), (math.nan, math.nan, 140),
               apm.FRAME_GLOBAL_REL) == apm.ACCEPTED
    s = rig.run(40.0)[-1]
    assert s.airspeed_m_s == pytest.approx(18.0, abs=0.3)
    assert s.up_m == pytest.approx(140.0, abs=2.0)
    course = math.degrees(math.atan2(s.ground_vel_east_m_s, s.ground_vel_north_m_s)) % 360
    assert course == pytest.approx(180.0, abs=3.0)


def test_guided_change_altitude_rate_bounds_the_demand_about_the_current_height():
    """ArduPlane 4.7 (ModeGuided::update_target_altitude, 10 Hz) moves the interim height
    target at most rate x 0.1 s from the aircraft's current height; rate 0 is 1000 m/s.
    So a small rate caps the height error TECS sees and the climb is slow; a large one
    hands TECS the whole step, which TECS slews at TECS_CLMB_MAX."""
    climbed = {}
    for rate in (0.0, 1.0):
        rig = Rig("ardupilot", mode="GUIDED")
        start = rig.plant.state.up_m
        assert rig.ap.command(rig.t, apm.CMD_GUIDED_CHANGE_ALTITUDE, (0, 0, rate, 0),
                              (math.nan, math.nan, start + 20.0),
                              apm.FRAME_GLOBAL_REL) == apm.ACCEPTED
        s = rig.run(8.0)[-1]
        demand = rig.ap.guidance._h_cmd
        if rate:  # one 10 Hz step from where the aircraft was at the last update
            assert abs(demand - s.up_m) <= (rate + abs(s.ground_vel_up_m_s)) * 0.1 + 0.05
        else:
            assert demand == pytest.approx(start + 20.0)
        climbed[rate] = s.up_m - start
    assert climbed[0.0] > 10.0 and climbed[1.0] < 0.25 * climbed[0.0], climbed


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
    rig = Rig("ardupilot", {"SIM_BATT_CAP_J": 4000.0, "BATT_FS_LOW_ACT": 1}, mode="GUIDED")
    rig.plant.set_battery_j(rig.ap.battery.reserve_j - 10.0)
    rig.run(2.0)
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


# 0 (Position, the default) needs manual control, which the sim has not: Hold, as PX4's
# failsafe fallback chain does (commander/failsafe/framework.cpp)
@pytest.mark.parametrize("action,expected", [(0, "AUTO.LOITER"), (5, "AUTO.LOITER"),
                                             (3, "AUTO.RTL")])
def test_px4_offboard_needs_stream_and_fails_safe_on_loss(action, expected):
    rig = Rig("px4", {"COM_OBL_RC_ACT": action}, mode="AUTO.LOITER")
    assert rig.ap.command(rig.t, apm.CMD_DO_SET_MODE, (1, 6, 0, 0)) == apm.TEMPORARILY_REJECTED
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


# -- real defaults, modes, PX4 offboard as PX4 fixed-wing flies it ------------------------
def _fresh(flavor: str, **params) -> Autopilot:
    settings = PlantSettings()
    return Autopilot(flavor, settings.airframe, settings.battery, params)


REAL_DEFAULTS = {
    # ArduPlane 4.7 SITL (Tools/autotest/models/plane.parm over ArduPlane/Parameters.cpp)
    "ardupilot": {"BATT_FS_LOW_ACT": 0, "AIRSPEED_MIN": 10, "AIRSPEED_CRUISE": 22,
                  "AIRSPEED_MAX": 30, "WP_LOITER_RAD": 80, "ROLL_LIMIT_DEG": 65,
                  "PTCH_LIM_MAX_DEG": 25, "PTCH_LIM_MIN_DEG": -20, "TKOFF_ALT": 50,
                  "RTL_ALTITUDE": 100, "RTL_RADIUS": 0},
    # PX4 main (performance_model_params.c, fw_path_navigation_params.c, commander,
    # navigator, rc.fw_defaults)
    "px4": {"COM_LOW_BAT_ACT": 0, "FW_AIRSPD_MIN": 10, "FW_AIRSPD_TRIM": 15,
            "FW_AIRSPD_MAX": 20, "FW_R_LIM": 50, "FW_P_LIM_MAX": 30, "FW_P_LIM_MIN": -30,
            "NAV_LOITER_RAD": 80, "COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 0,
            "MIS_TAKEOFF_ALT": 25, "RTL_RETURN_ALT": 100},
}


@pytest.mark.parametrize("flavor", ["ardupilot", "px4"])
def test_parameter_defaults_are_the_real_autopilots(flavor):
    ap = _fresh(flavor)
    assert {name: ap.p(name) for name in REAL_DEFAULTS[flavor]} == REAL_DEFAULTS[flavor]
    assert ap.p("SIM_BATT_CAP_J") == PlantSettings().battery.capacity_j


def test_mode_tables_are_the_wire_tables():
    from wire import modes

    assert _fresh("ardupilot").modes is modes.ARDUPLANE_MODES
    assert _fresh("px4").modes is modes.PX4_MODES


@pytest.mark.parametrize("name", ["FBWB", "CRUISE", "CIRCLE", "STABILIZE", "TRAINING",
                                  "ACRO", "AUTOTUNE", "AVOID_ADSB", "THERMAL"])
def test_every_arduplane_mode_a_ground_station_shows_is_accepted(name):
    ap = _fresh("ardupilot")
    assert ap.command(0.0, apm.CMD_DO_SET_MODE, (1, ap.modes[name], 0, 0)) == apm.ACCEPTED
    assert ap.mode_name == name


def test_px4_offboard_one_fresh_setpoint_is_enough():
    """MAVSDK's set_position_ned then start(): one setpoint, then the switch at once."""
    ap = _fresh("px4")
    ap.armed = True
    assert ap.set_mode(0.0, ap.modes["OFFBOARD"]) == apm.TEMPORARILY_REJECTED  # none yet
    ap.on_position_target_local(10.0, apm.FRAME_LOCAL_NED, 0b0000111111111000,
                                100.0, 0.0, -100.0)
    assert ap.set_mode(10.02, ap.modes["OFFBOARD"]) == apm.ACCEPTED
    ap.set_mode(10.1, ap.modes["AUTO.LOITER"])
    # older than COM_OF_LOSS_T (1 s): rejected again
    assert ap.set_mode(11.05, ap.modes["OFFBOARD"]) == apm.TEMPORARILY_REJECTED
    ap.on_attitude_target(12.0, 0b00000111, 0.2, 0.0, 0.5)  # an attitude setpoint counts
    assert ap.set_mode(12.5, ap.modes["OFFBOARD"]) == apm.ACCEPTED


def test_battery_failsafe_fires_once_and_solar_recharge_does_not_rearm_it():
    rig = Rig("ardupilot", {"SIM_BATT_CAP_J": 40000.0, "BATT_FS_LOW_ACT": 1}, mode="GUIDED")
    reserve = rig.ap.battery.reserve_j
    rig.plant.set_battery_j(reserve - 10.0)
    rig.run(1.0)
    assert rig.ap.mode_name == "RTL"
    texts = sum("reserve" in text for _, text in rig.ap.statustexts)
    assert texts == 1
    rig.mode("GUIDED")  # the operator takes it back
    rig.plant.set_battery_j(reserve + 0.2 * rig.ap.battery.capacity_j)  # sun came out
    rig.run(1.0)
    rig.plant.set_battery_j(reserve - 10.0)
    rig.run(2.0)
    assert rig.ap.mode_name == "GUIDED"
    assert sum("reserve" in text for _, text in rig.ap.statustexts) == texts


def test_battery_failsafe_default_only_warns():
    rig = Rig("px4", {"SIM_BATT_CAP_J": 40000.0}, mode="AUTO.LOITER")
    rig.plant.set_battery_j(rig.ap.battery.reserve_j - 10.0)
    rig.run(2.0)
    assert rig.ap.mode_name == "AUTO.LOITER"
    assert any("reserve" in text for _, text in rig.ap.statustexts)


POS_ONLY = 0b0000111111111000
POS_VEL = 0b0000111111000000


def _px4_offboard(rig, point, mask=POS_ONLY, velocity=None):
    def each(r):
        r.ap.on_position_target_local(r.t, apm.FRAME_LOCAL_NED, mask, *point,
                                      velocity_ned=velocity)
    each(rig)
    assert rig.ap.set_mode(rig.t, rig.ap.modes["OFFBOARD"]) == apm.ACCEPTED
    return each


def test_px4_offboard_position_is_flown_through_not_circled():
    """FixedwingPositionControl::navigateWaypoint: straight at the point, over it, back."""
    rig = Rig("px4", mode="AUTO.LOITER")
    start = rig.plant.state
    point = (start.north_m, start.east_m + 400.0, -start.up_m)  # 400 m east, same height
    states = rig.run(90.0, each=_px4_offboard(rig, point))
    d = _dist(states, point[1], point[0])
    first = int(np.argmax(d < 15.0))
    assert d[first] < 15.0, f"never passed over the point (closest {d.min():.0f} m)"
    after = d[first:]
    # it overshoots by about a minimum-radius turn (V^2 / g tan FW_R_LIM = 19 m at 15 m/s)
    # and turns back: no 80 m loiter about the reached point
    assert after.max() > 25.0
    assert np.sum((after[1:] < 15.0) & (after[:-1] >= 15.0)) >= 2  # ...over it again
    speeds = np.array([s.airspeed_m_s for s in states[200:]])
    level = np.array([abs(s.roll_rad) < 0.1 for s in states[200:]])
    trim = rig.ap.p("FW_AIRSPD_TRIM")
    assert np.median(speeds[level]) == pytest.approx(trim, abs=1.0)
    # TECS's roll compensation (RLL2THR) adds throttle in the turns, which this light
    # airframe turns partly into speed: faster than trim while banked, not slower
    assert trim - 0.5 < np.median(speeds) < trim + 2.0


def test_px4_offboard_position_with_velocity_follows_the_line_through_it():
    rig = Rig("px4", mode="AUTO.LOITER")
    s0 = rig.plant.state
    point = (s0.north_m + 300.0, s0.east_m + 300.0, -s0.up_m)  # north-east, line heads north
    states = rig.run(60.0, each=_px4_offboard(rig, point, POS_VEL, (15.0, 0.0, 0.0)))
    tail = states[-200:]
    cross = [abs(s.east_m - point[1]) for s in tail]
    assert max(cross) < 5.0
    assert all(s.ground_vel_north_m_s > 10.0 for s in tail)


def test_px4_do_change_speed_in_offboard_lapses_with_the_next_setpoint():
    rig = Rig("px4", mode="AUTO.LOITER")
    s0 = rig.plant.state
    each = _px4_offboard(rig, (s0.north_m + 3000.0, s0.east_m, -s0.up_m))
    assert rig.ap.command(rig.t, apm.CMD_DO_CHANGE_SPEED, (0, 19, -1, 0)) == apm.ACCEPTED
    states = rig.run(30.0, each=each)  # 20 Hz stream: the speed is back to trim at once
    assert states[-1].airspeed_m_s == pytest.approx(rig.ap.p("FW_AIRSPD_TRIM"), abs=1.0)
    rig.mode("AUTO.LOITER")  # outside offboard the navigator keeps it
    assert rig.ap.command(rig.t, apm.CMD_DO_CHANGE_SPEED, (0, 19, -1, 0)) == apm.ACCEPTED
    assert rig.run(30.0)[-1].airspeed_m_s == pytest.approx(19.0, abs=1.0)


def test_px4_offboard_attitude_and_thrust():
    rig = Rig("px4", mode="AUTO.LOITER")
    bank = math.radians(-30.0)

    def each(r):
        r.ap.on_attitude_target(r.t, 0b00000111, bank, 0.0, 0.6)

    each(rig)
    assert rig.ap.set_mode(rig.t, rig.ap.modes["OFFBOARD"]) == apm.ACCEPTED
    states = rig.run(10.0, each=each)
    assert rig.ap.mode_name == "OFFBOARD"
    assert states[-1].roll_rad == pytest.approx(bank, abs=math.radians(3))
    rig.run(rig.ap.p("COM_OF_LOSS_T") + 0.2)  # stream stops: COM_OBL_RC_ACT 0 -> Hold
    assert rig.ap.mode_name == "AUTO.LOITER"


@pytest.mark.parametrize("radius", [120.0, -120.0])
def test_px4_do_orbit_loiters_about_the_point(radius):
    rig = Rig("px4", mode="AUTO.LOITER")
    centre = (300.0, 200.0, 110.0)
    result = rig.ap.command(rig.t, apm.CMD_DO_ORBIT, (radius, 5.0, 0, math.nan), centre,
                            apm.FRAME_GLOBAL_REL_INT)
    assert result == apm.ACCEPTED and rig.ap.mode_name == "AUTO.LOITER"
    rig.run(100.0)
    tail = rig.run(40.0)
    assert np.all(np.abs(_dist(tail, 300.0, 200.0) - abs(radius)) < 8.0)
    assert tail[-1].up_m == pytest.approx(110.0, abs=3.0)
    h = np.mean([(s.east_m - 300.0) * s.ground_vel_north_m_s
                 - (s.north_m - 200.0) * s.ground_vel_east_m_s for s in tail])
    assert (h > 0) == (radius < 0)  # counter-clockwise for a negative radius
    assert _fresh("ardupilot").command(0.0, apm.CMD_DO_ORBIT, (100, 0, 0, 0),
                                       centre) == apm.UNSUPPORTED


def test_arduplane_circle_banks_at_a_third_of_the_roll_limit_where_it_is():
    rig = Rig("ardupilot", mode="LOITER")
    up = rig.plant.state.up_m
    assert rig.mode("CIRCLE") == apm.ACCEPTED
    tail = rig.run(40.0)[-200:]
    bank = math.radians(rig.ap.p("ROLL_LIMIT_DEG") / 3.0)
    assert np.median([s.roll_rad for s in tail]) == pytest.approx(bank, abs=math.radians(2))
    assert all(abs(s.up_m - up) < 3.0 for s in tail)


@pytest.mark.parametrize("name", ["FBWB", "CRUISE"])
def test_arduplane_fbwb_cruise_hold_course_and_altitude_at_cruise(name):
    rig = Rig("ardupilot", mode="LOITER")
    rig.run(5.0)
    s0 = rig.plant.state
    course0 = math.atan2(s0.ground_vel_east_m_s, s0.ground_vel_north_m_s)
    assert rig.mode(name) == apm.ACCEPTED
    tail = rig.run(40.0)[-100:]
    for s in tail:
        course = math.atan2(s.ground_vel_east_m_s, s.ground_vel_north_m_s)
        assert abs((course - course0 + math.pi) % (2 * math.pi) - math.pi) < math.radians(15)
        assert abs(s.up_m - s0.up_m) < 4.0
    assert tail[-1].airspeed_m_s == pytest.approx(rig.ap.p("AIRSPEED_CRUISE"), abs=1.0)


def test_arduplane_guided_waypoint_only_in_guided():
    rig = Rig("ardupilot", mode="LOITER")
    assert not rig.ap.guided_waypoint(rig.t, (600.0, 0.0, 120.0))
    rig.mode("GUIDED")
    assert rig.ap.guided_waypoint(rig.t, (600.0, 0.0, 120.0))
    rig.run(90.0)
    tail = rig.run(30.0)
    assert np.all(np.abs(_dist(tail, 600.0, 0.0) - rig.ap.p("WP_LOITER_RAD")) < 8.0)
    assert tail[-1].up_m == pytest.approx(120.0, abs=3.0)


def _longest_run_s(flags, dt: float) -> float:
    best = run = 0
    for f in flags:
        run = run + 1 if f else 0
        best = max(best, run)
    return best * dt


@pytest.mark.parametrize("name", sorted(AIRFRAMES))
def test_climb_demand_far_above_at_the_minimum_speed_never_stalls_into_the_ground(name):
    # GUIDED asked to climb 400 m at AIRSPEED_MIN: underspeed protection and a wing whose
    # lift is C_L,max-bound keep the aircraft out of a steady stalled descent.
    settings = PlantSettings(airframe=airframe(name), pitot_model="sitl", home_alt_m=584.0)
    stall = settings.airframe.stall_speed_m_s
    ap = Autopilot("ardupilot", settings.airframe, settings.battery, dict(BIG_BATTERY))
    ap.home_alt_amsl_m = settings.home_alt_m
    plant = FixedWingPlant(settings, (0.0, 0.0, 100.0), (20.0, 0.0, 0.0), on_ground=False)
    plant.set_battery_capacity_j(ap.battery.capacity_j)
    ap.armed = True
    ap.custom_mode = ap.modes["GUIDED"]
    t, states = 0.0, []
    for step in range(int(90.0 / DT)):
        if step == 2:
            speed = ap.params["AIRSPEED_MIN"].value
            assert ap.command(t, apm.CMD_GUIDED_CHANGE_SPEED, (0, speed, 0, 0)) \
                == apm.ACCEPTED
            assert ap.command(t, apm.CMD_GUIDED_CHANGE_ALTITUDE, (0, 0, 0, 0),
                              (math.nan, math.nan, 500.0), apm.FRAME_GLOBAL_REL) \
                == apm.ACCEPTED
        states.append(plant.step(ap.tick(t, plant.state), DT))
        t += DT
    assert all(s.battery_j > 0 for s in states)
    assert not any(s.on_ground for s in states)
    assert min(s.up_m for s in states) > 50.0
    below = [s.airspeed_m_s < stall for s in states]
    assert _longest_run_s(below, DT) <= 3.0
    assert states[-1].up_m > 100.0  # it climbed, and is not stuck sinking


@pytest.mark.parametrize("climb_m_s", [-1.0, 1.0])
def test_tecs_bad_descent_drops_an_unreachable_speed_demand_to_the_minimum(climb_m_s):
    # AP_TECS _detect_bad_descent: at >= 90 % throttle, 200 J/kg short of the demand and
    # losing energy, the speed demand is taken down toward TAS_min (rate-limited);
    # gaining energy, it stays.
    tecs = Tecs()
    x = TecsInput(height_m=100.0, climb_rate_m_s=climb_m_s, eas_m_s=15.0, eas2tas=1.0,
                  vel_dot_m_s2=0.0, roll_rad=0.0, load_factor=1.0, hgt_dem_m=100.0,
                  eas_dem_m_s=30.0)
    tecs.trim(x, 0.0, 1.0)
    flags, demands = [], []
    for _ in range(100):  # 10 s at 10 Hz
        tecs.update(x, 0.1, 0.0)
        flags.append(tecs.bad_descent)
        demands.append(tecs.speed_demand_tas_m_s)
    assert not tecs.underspeed
    if climb_m_s < 0:
        assert any(flags)
        assert demands[-1] < max(demands) - 3.0
    else:
        assert not any(flags)
        assert max(demands) - demands[-1] < 1.0
        assert demands[-1] > 25.0
