"""The ArduPlane side of the simulated autopilot: its parameter defaults, GUIDED's
commands and setpoint messages, and the parameter names guidance and TECS read. A mixin
of sim_bridge.autopilot.Autopilot (which holds the state these methods use)."""

from __future__ import annotations

import math
from dataclasses import replace

from sim_bridge.autopilot_common import (
    ACCEPTED,
    ATT_ATTITUDE_IGNORE,
    ATT_PITCH_RATE_IGNORE,
    ATT_ROLL_RATE_IGNORE,
    ATT_THROTTLE_IGNORE,
    ATTITUDE_LAPSE_S,
    CMD_GUIDED_CHANGE_ALTITUDE,
    CMD_GUIDED_CHANGE_SPEED,
    DENIED,
    FAILED,
    FRAME_GLOBAL,
    FRAME_GLOBAL_REL,
    FRAME_LOCAL_OFFSET_NED,
    GLOBAL_FRAMES,
    SEV_INFO,
    SEV_WARNING,
    Z_IGNORE,
    FirmwareLimits,
    Param,
)
from sim_bridge.guidance import LateralTarget
from wire import mavlink_ids as ids


def ardupilot_params() -> list[Param]:
    """ArduPlane's parameters the sim implements, with their defaults."""
    # ArduPlane 4.7 as its SITL starts it: Tools/autotest/models/plane.parm overrides
    # the firmware defaults (ArduPlane/Parameters.cpp) of WP_LOITER_RAD, the
    # airspeeds and the roll and pitch limits (firmware: 45 / 20 / -25 deg).
    items = [Param("WP_LOITER_RAD", 80, "int"),  # plane.parm (firmware default 60)
             Param("AIRSPEED_MIN", 10.0),  # plane.parm AIRSPEED_MIN 10
             Param("AIRSPEED_CRUISE", 22.0),  # plane.parm AIRSPEED_CRUISE 22
             Param("AIRSPEED_MAX", 30.0),  # plane.parm AIRSPEED_MAX 30
             Param("ROLL_LIMIT_DEG", 65.0),  # plane.parm (LIM_ROLL_CD 6500)
             Param("PTCH_LIM_MAX_DEG", 25.0),  # plane.parm (LIM_PITCH_MAX 2500)
             Param("PTCH_LIM_MIN_DEG", -20.0),  # plane.parm (LIM_PITCH_MIN -2000)
             Param("TKOFF_ALT", 50.0),  # ArduPlane/mode_takeoff.cpp var_info
             Param("RTL_ALTITUDE", 100.0),  # ArduPlane/Parameters.cpp, ALT_HOLD_HOME
             Param("RTL_RADIUS", 0, "int"),  # ArduPlane/Parameters.cpp (0: WP_LOITER_RAD)
             # libraries/AP_BattMonitor/AP_BattMonitor_Params.cpp: 0 = no action
             Param("BATT_FS_LOW_ACT", 0, "int"),
             Param("SYSID_THISMAV", 1, "int")]
    return items


class ArduPlaneMixin:
    """ArduPlane GUIDED: guided waypoints, slews, position and attitude targets."""

    def guided_waypoint(self, t_s: float, position: tuple[float, float, float]) -> bool:
        """MISSION_ITEM_INT with current = 2, the classic guided waypoint (GCS_Common.cpp
        handle_mission_item -> ArduPlane ModeGuided::handle_guided_request): accepted
        only in GUIDED, where the plane flies to the point and loiters about it with the
        present guided radius and direction. Returns False (MAV_MISSION_ERROR) else."""
        if (self.flavor != "ardupilot" or not self._is("GUIDED") or self._nav is None
                or not all(math.isfinite(c) for c in position[:2])):
            return False
        e, n, up = position
        lat = replace(self._nav.lateral, kind="loiter", east_m=e, north_m=n)
        self._heading_hold = None
        self._nav = replace(self._nav, lateral=lat,
                            up_m=up if math.isfinite(up) else self._nav.up_m)
        return True

    def change_altitude(self, t_s: float, up_m: float) -> bool:
        """MISSION_ITEM_INT with current = 3 (ArduPlane handle_change_alt_request): the
        altitude of whatever the plane is flying to; always ACCEPTED by ArduPlane."""
        if self.flavor == "ardupilot" and self._nav is not None and math.isfinite(up_m):
            self._nav = replace(self._nav, up_m=up_m, climb_rate_m_s=None)
        return self.flavor == "ardupilot"

    def _ap_reposition(self, t_s: float, p: tuple[float, ...],
                       position: tuple[float, float, float]) -> int:
        e, n, up = position
        change_mode = math.isfinite(p[1]) and (int(p[1])
                                                & ids.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE)
        if not (change_mode or self._is("GUIDED")):
            return FAILED
        self.set_mode(t_s, self.modes["GUIDED"])
        assert self._nav is not None
        # As ArduPlane's handle_command_int_do_reposition and set_radius_and_direction:
        # param3 > 0 is the guided radius in whole metres until GUIDED is re-entered
        # (<= 1 m: WP_LOITER_RAD); param4 != 0 counter-clockwise (docs/simulator.md).
        active = self._nav.active_radius_m
        if math.isfinite(p[2]) and p[2] > 0:
            active = int(min(p[2], 65535.0))
        ccw = math.isfinite(p[3]) and p[3] != 0
        if active > 1:
            radius, cw = float(active), not ccw
        else:
            radius, cw = self._loiter_radius()
            cw = cw and not ccw
        alt = up if math.isfinite(up) else self._nav.up_m
        self._heading_hold = None  # DO_REPOSITION cancels heading control
        self._nav = replace(self._nav, lateral=LateralTarget("loiter", e, n, radius, cw),
                            up_m=alt, active_radius_m=active)
        return ACCEPTED

    def _guided_slew(self, command: int, p: tuple[float, ...],
                     position: tuple[float, float, float] | None, frame: int | None) -> int:
        if not self._is("GUIDED") or self._nav is None:
            return FAILED
        # ArduPlane GCS_MAVLink_Plane.cpp handle_command_int_guided_slew_commands and
        # mode_guided.cpp handle_change_airspeed.
        if command == CMD_GUIDED_CHANGE_SPEED:
            lo, _, hi = self._speed_limits()
            if int(p[0]) != 0:
                return DENIED  # SPEED_TYPE_AIRSPEED only
            if not (math.isfinite(p[1]) and lo <= p[1] <= hi):
                return FAILED  # outside AIRSPEED_MIN..MAX: handle_change_airspeed fails
            self._nav = replace(self._nav, airspeed_m_s=p[1])
            return ACCEPTED
        if command == CMD_GUIDED_CHANGE_ALTITUDE:
            if position is None or frame not in (FRAME_GLOBAL, FRAME_GLOBAL_REL):
                return DENIED
            up = position[2]
            raw_z = up if frame == FRAME_GLOBAL_REL else up + self.home_alt_amsl_m
            if not math.isfinite(up) or abs(raw_z) < 1e-6:
                return DENIED  # z = 0 is refused
            rate = abs(p[2]) if math.isfinite(p[2]) and p[2] != 0 else None
            self._nav = replace(self._nav, up_m=up, climb_rate_m_s=rate)
            return ACCEPTED
        if not (math.isfinite(p[1]) and 0.0 <= p[1] < 360.0):
            return DENIED
        kind = int(p[0]) if math.isfinite(p[0]) else -1
        if kind == 2:  # HEADING_TYPE_DEFAULT: back to the autopilot's own navigation
            self._heading_hold = None
            return ACCEPTED
        if kind not in (0, 1):
            return DENIED
        limit = max(p[2], 0.05) if math.isfinite(p[2]) else 0.05
        course = math.radians(p[1])
        self._heading_hold = LateralTarget("course_p", course_rad=course,
                                           accel_limit_m_s2=limit, use_heading=kind == 1)
        return ACCEPTED

    def _ap_position_target_global(self, frame: int, type_mask: int,
                                   position: tuple[float, float, float]) -> None:
        """ArduPlane GUIDED: SET_POSITION_TARGET_GLOBAL_INT moves only the altitude."""
        if not self._is("GUIDED") or self._nav is None:
            return
        if frame not in GLOBAL_FRAMES:
            self._text(SEV_WARNING, "Invalid coord frame in SET_POSTION_TARGET_GLOBAL_INT")
            return
        if not type_mask & Z_IGNORE and math.isfinite(position[2]):
            self._nav = replace(self._nav, up_m=position[2], climb_rate_m_s=None)
        # latitude, longitude, velocity, acceleration and yaw: ignored, as ArduPlane

    def _ap_position_target_local(self, frame: int, down_m: float) -> None:
        """ArduPlane GUIDED: SET_POSITION_TARGET_LOCAL_NED offsets only the altitude."""
        if not self._is("GUIDED") or self._nav is None or frame != FRAME_LOCAL_OFFSET_NED:
            return
        if math.isfinite(down_m):
            self._nav = replace(self._nav, up_m=self._nav.up_m - down_m)
            self._text(SEV_INFO, f"Change alt to {self._nav.up_m:.1f}")

    def _ap_attitude_target(self, t_s: float, type_mask: int, roll_rad: float,
                            pitch_rad: float, thrust: float) -> None:
        if not self._is("GUIDED"):
            return
        # As ArduPlane's GCS_MAVLink_Plane.cpp: attitude bit (128) clear uses every angle,
        # else bit 1 / bit 2 clear pick roll / pitch (type_mask 198 = roll only), bit 64
        # clear the throttle; each lapses after 3 s (docs/simulator.md).
        t_roll, roll, t_pitch, pitch = self._forced_att or (-math.inf, 0.0, -math.inf, 0.0)
        all_angles = not type_mask & ATT_ATTITUDE_IGNORE
        if (all_angles or not type_mask & ATT_ROLL_RATE_IGNORE) and math.isfinite(roll_rad):
            t_roll, roll = t_s, roll_rad
        if (all_angles or not type_mask & ATT_PITCH_RATE_IGNORE) and math.isfinite(pitch_rad):
            t_pitch, pitch = t_s, pitch_rad
        self._forced_att = (t_roll, roll, t_pitch, pitch)
        if not type_mask & ATT_THROTTLE_IGNORE and math.isfinite(thrust):
            self._forced_thr = (t_s, min(max(thrust, 0.0), 1.0))

    def attitude_override_active(self, t_s: float) -> bool:
        """True while a SET_ATTITUDE_TARGET roll is in force (3 s after the last one)."""
        return self._forced_att is not None and t_s - self._forced_att[0] < ATTITUDE_LAPSE_S

    def _ap_limits(self) -> FirmwareLimits:
        """ArduPlane's names for what guidance reads (plane.parm / firmware defaults);
        see FirmwareLimits."""
        roll = self._p_or("ROLL_LIMIT_DEG", 65.0)
        p_max = self._p_or("PTCH_LIM_MAX_DEG", 25.0)
        p_min = self._p_or("PTCH_LIM_MIN_DEG", -20.0)
        period = self._p_or("NAVL1_PERIOD", 15.0)  # SITL plane.parm
        damping = self._p_or("NAVL1_DAMPING", 0.75)
        climb = self._p_or("TECS_CLMB_MAX", 5.0)
        sink = self._p_or("TECS_SINK_MAX", 5.0)
        tconst = self._p_or("TECS_TIME_CONST", 5.0)
        thr_max = self._p_or("THR_MAX", 100.0) / 100.0
        heading_p = math.radians(self._p_or("GUIDED_P", 5000.0) / 100.0)  # cd per rad
        prefix, trim, thr_min = "TECS_", self._p_or("TRIM_THROTTLE", 50.0) / 100.0, \
            self._p_or("THR_MIN", 0.0) / 100.0
        slew = self._p_or("THR_SLEWRATE", 100.0) / 100.0
        # AP_TECS _update_pitch_limits: TECS_PITCH_MAX 15 (0: PTCH_LIM_MAX_DEG)
        tecs_pitch = (self._p_or("TECS_PITCH_MAX", 15.0) or p_max,
                      self._p_or("TECS_PITCH_MIN", 0.0) or p_min)
        return FirmwareLimits(roll, p_max, p_min, period, damping, climb, sink, tconst,
                              thr_max, heading_p, prefix, trim, thr_min, slew, tecs_pitch)
