"""The PX4 side of the simulated autopilot: its parameter defaults, OFFBOARD setpoints
and their loss, DO_ORBIT / DO_REPOSITION / DO_CHANGE_SPEED, and the parameter names
guidance and TECS read. A mixin of sim_bridge.autopilot.Autopilot (which holds the
state these methods use)."""

from __future__ import annotations

import math
from dataclasses import replace

from sim_bridge.autopilot_common import (
    ACCEPTED,
    ATT_ATTITUDE_IGNORE,
    DENIED,
    POS_IGNORE,
    SEV_CRITICAL,
    VEL_IGNORE,
    FirmwareLimits,
    Nav,
    Param,
)
from sim_bridge.guidance import LateralTarget, LongitudinalTarget
from sim_bridge.plant import PlantState

# PX4 fixed-wing: NAV_FW_ALT_RAD default (navigator_params.c) and the NPFG switch
# distance, about NPFG_PERIOD (10 s) x NPFG_SW_DST_MLT (0.32) x ground speed.
PX4_NAV_FW_ALT_RAD_M = 10.0
PX4_SWITCH_DISTANCE_S = 3.2


def px4_params() -> list[Param]:
    """PX4's parameters the sim implements, with their defaults."""
    # PX4 main (2025): fixed-wing defaults, rc.fw_defaults where it overrides.
    items = [Param("NAV_LOITER_RAD", 80.0),  # src/modules/navigator/navigator_params.c
             # src/modules/fw_pos_control/performance_model/performance_model_params.c
             Param("FW_AIRSPD_MIN", 10.0), Param("FW_AIRSPD_TRIM", 15.0),
             Param("FW_AIRSPD_MAX", 20.0),
             Param("FW_R_LIM", 50.0),  # src/modules/fw_pos_control/fw_path_navigation_params.c
             Param("FW_P_LIM_MAX", 30.0), Param("FW_P_LIM_MIN", -30.0),  # same file
             # ROMFS/px4fmu_common/init.d/rc.fw_defaults
             Param("MIS_TAKEOFF_ALT", 25.0), Param("RTL_RETURN_ALT", 100.0),
             # src/modules/commander/commander_params.c
             Param("COM_OF_LOSS_T", 1.0),
             Param("COM_OBL_RC_ACT", 0, "int"),  # 0 = Position mode
             Param("COM_LOW_BAT_ACT", 0, "int"),  # 0 = warning only
             Param("MAV_SYS_ID", 1, "int")]
    return items


class Px4Mixin:
    """PX4 fixed-wing: offboard setpoints, orbit, reposition, change speed."""

    def _px4_change_speed(self, p: tuple[float, ...]) -> int:
        """MAV_CMD_DO_CHANGE_SPEED on PX4 (navigator_main.cpp): param2 > 0 sets the cruise
        airspeed, otherwise it resets to FW_AIRSPD_TRIM; always ACCEPTED; the position
        controller clamps to FW_AIRSPD_MIN..MAX. In OFFBOARD it holds only until the next
        setpoint (FixedwingPositionControl.cpp resets cruising_speed with each one)."""
        lo, trim, hi = self._speed_limits()
        speed = min(max(p[1], lo), hi) if math.isfinite(p[1]) and p[1] > 0 else trim
        if self._is("OFFBOARD"):
            self._px4_speed = speed
        elif self._nav is not None:
            self._nav = replace(self._nav, airspeed_m_s=speed)
        return ACCEPTED

    def _px4_orbit(self, t_s: float, p: tuple[float, ...],
                   position: tuple[float, float, float] | None) -> int:
        """MAV_CMD_DO_ORBIT on PX4 fixed-wing: commander switches to AUTO.LOITER and the
        navigator (navigator_main.cpp) loiters about param5/6 (NaN: here) at param7
        (NaN: current altitude) with radius |param1| (NaN: NAV_LOITER_RAD),
        counter-clockwise when param1 < 0. Velocity (param2) and yaw behaviour (param3)
        are not used by fixed-wing; the cruise speed resets to trim on entering loiter."""
        if not self.armed:
            return DENIED
        e, n, up, _ = self._here()
        if position is not None:
            if math.isfinite(position[0]) and math.isfinite(position[1]):
                e, n = position[0], position[1]
            if math.isfinite(position[2]):
                up = position[2]
        radius, cw = self._loiter_radius()
        if math.isfinite(p[0]) and abs(p[0]) > 0:
            radius, cw = abs(p[0]), p[0] > 0
        was_loiter = self._is("AUTO.LOITER")
        speed = self._nav.airspeed_m_s if (was_loiter and self._nav) else \
            self._speed_limits()[1]
        self.set_mode(t_s, self.modes["AUTO.LOITER"])
        self._nav = Nav(LateralTarget("loiter", e, n, radius, cw), up, speed)
        return ACCEPTED

    def _px4_reposition(self, t_s: float, position: tuple[float, float, float]) -> int:
        """MAV_CMD_DO_REPOSITION on PX4: loiter about the point (AUTO.LOITER)."""
        e, n, up = position
        if not self.armed:
            return DENIED
        self.set_mode(t_s, self.modes["AUTO.LOITER"])
        radius, cw = self._loiter_radius()
        alt = up if math.isfinite(up) else self._here()[2]
        self._nav = Nav(LateralTarget("loiter", e, n, radius, cw), alt,
                        self._speed_limits()[1])
        return ACCEPTED

    def _note_setpoint(self, t_s: float) -> None:
        self._setpoint_times.append(t_s)
        self._setpoint_t = t_s

    def setpoint_stream_ok(self, t_s: float) -> bool:
        """PX4's offboard availability (commander/HealthAndArmingChecks/checks/
        offboardCheck.cpp): one setpoint newer than COM_OF_LOSS_T is enough; no rate is
        demanded before the switch (the 2 Hz of the docs is what keeps it alive)."""
        return t_s - self._setpoint_t < self.p("COM_OF_LOSS_T")

    def _px4_setpoint(self, t_s: float, type_mask: int, pos: tuple[float, float, float],
                      frame_ok: bool,
                      velocity_ned: tuple[float, float, float] | None = None) -> None:
        """An offboard position setpoint as PX4 fixed-wing takes it.

        PX4's mavlink receiver drops the whole position when any of the X/Y/Z ignore
        bits is set, and the whole velocity when any VX/VY/VZ bit is; every setpoint
        message still counts as offboard proof of life. The fixed-wing position
        controller (src/modules/fw_pos_control/FixedwingPositionControl.cpp) then flies
        a position alone straight at the point (navigateWaypoint), and a position with
        a full velocity along the line through the point in the velocity's direction
        (navigatePathTangent); a velocity without a position does not fly a fixed-wing
        (github.com/PX4/PX4-Autopilot/issues/26312 and /19078): the sim keeps the
        previous target. Each new setpoint resets the cruise speed to FW_AIRSPD_TRIM
        (cruising_speed = NAN there)."""
        if not frame_ok:
            return
        self._note_setpoint(t_s)  # any setpoint is proof of life for offboard
        self._px4_att = None
        self._px4_speed = None
        if type_mask & POS_IGNORE or not all(math.isfinite(c) for c in pos):
            return
        vel = None
        if (velocity_ned is not None and not type_mask & VEL_IGNORE
                and all(math.isfinite(c) for c in velocity_ned)
                and math.hypot(velocity_ned[0], velocity_ned[1]) > 1e-3):
            vel = velocity_ned
        self._px4_goal = (pos[0], pos[1], pos[2], vel)

    def _px4_attitude_target(self, t_s: float, type_mask: int, roll_rad: float,
                             pitch_rad: float, thrust: float) -> None:
        # src/modules/mavlink/mavlink_receiver.cpp: with the attitude bit clear a
        # fixed-wing gets vehicle_attitude_setpoint (thrust on body x) and the
        # offboard attitude mode; there is no lapse but COM_OF_LOSS_T.
        self._note_setpoint(t_s)
        if (not type_mask & ATT_ATTITUDE_IGNORE and math.isfinite(roll_rad)
                and math.isfinite(pitch_rad) and math.isfinite(thrust)):
            self._px4_att = (roll_rad, pitch_rad, min(max(thrust, 0.0), 1.0))

    def _offboard_targets(self, state: PlantState,
                          nav: Nav) -> tuple[LateralTarget, LongitudinalTarget]:
        """What PX4 fixed-wing flies in OFFBOARD (FixedwingPositionControl.cpp)."""
        trim = self._speed_limits()[1]
        if self._px4_att is not None:  # attitude + thrust: no altitude or speed loop
            roll, pitch, thrust = self._px4_att
            return (LateralTarget("bank", bank_rad=roll),
                    LongitudinalTarget(state.up_m, trim, pitch_rad=pitch,
                                       thrust_fraction=thrust))
        if self._px4_goal is None:
            return nav.lateral, LongitudinalTarget(nav.up_m, nav.airspeed_m_s)
        e, n, up, vel = self._px4_goal
        speed = trim if self._px4_speed is None else self._px4_speed
        lon = LongitudinalTarget(up, speed)
        if vel is not None:  # AUTO_PATH: the line through the point along the velocity
            d = math.hypot(vel[0], vel[1])
            ahead = (e + 1000.0 * vel[1] / d, n + 1000.0 * vel[0] / d)
            return LateralTarget("line", ahead[0], ahead[1], origin_east_m=e,
                                 origin_north_m=n), lon
        de, dn = e - state.east_m, n - state.north_m
        # handle_setpoint_type: laterally at the point but off in height by more than
        # NAV_FW_ALT_RAD (10 m), it loiters at NAV_LOITER_RAD until the height is made.
        accept = PX4_SWITCH_DISTANCE_S * max(math.hypot(state.ground_vel_east_m_s,
                                                        state.ground_vel_north_m_s), 1.0)
        if abs(up - state.up_m) > PX4_NAV_FW_ALT_RAD_M and (
                math.hypot(de, dn) < accept or self._px4_loitering):
            self._px4_loitering = True
            radius, cw = self._loiter_radius()
            return LateralTarget("loiter", e, n, radius, cw), lon
        self._px4_loitering = False
        if math.hypot(de, dn) < 1e-3:
            return LateralTarget("course", course_rad=state.yaw_rad), lon
        # navigateWaypoint: the path tangent points from the aircraft to the point, so
        # it flies at it, over it, and turns back to it (no loiter about a reached point)
        return LateralTarget("course", course_rad=math.atan2(de, dn)), lon

    def _offboard_lost(self, t_s: float) -> None:
        """COM_OBL_RC_ACT, through PX4's fallback chain (commander/failsafe/
        framework.cpp): Position, Altitude and Stabilized can only run with manual
        control input, which the sim never has, so actions 0-2 fall through to Hold
        (AUTO.LOITER), as a real PX4 without RC does."""
        action = int(self.p("COM_OBL_RC_ACT"))
        names = {0: "AUTO.LOITER", 1: "AUTO.LOITER", 2: "AUTO.LOITER", 3: "AUTO.RTL",
                 4: "AUTO.LAND", 5: "AUTO.LOITER"}
        self._text(SEV_CRITICAL, "Failsafe: offboard signal lost")
        if action in names:
            self.set_mode(t_s, self.modes[names[action]])
        else:  # 6 terminate, 7 disarm
            self.set_mode(t_s, self.modes["AUTO.LOITER"])
            self.arm(t_s, False, force=True)

    def _px4_limits(self) -> FirmwareLimits:
        """PX4's names for what guidance reads; see FirmwareLimits."""
        roll = self._p_or("FW_R_LIM", 50.0)
        p_max = self._p_or("FW_P_LIM_MAX", 30.0)
        p_min = self._p_or("FW_P_LIM_MIN", -30.0)
        period = self._p_or("NPFG_PERIOD", 10.0)
        damping = self._p_or("NPFG_DAMPING", 0.7)
        climb = self._p_or("FW_T_CLMB_MAX", 5.0)
        sink = self._p_or("FW_T_SINK_MAX", 5.0)
        tconst = self._p_or("FW_T_ALT_TC", 5.0)
        thr_max = self._p_or("FW_THR_MAX", 1.0)
        heading_p = math.radians(50.0)
        # PX4's TECS has the same energy split; its FW_T_* gains are taken as
        # ArduPlane's where not given (FW_THR_TRIM, FW_THR_MIN, FW_THR_SLEW_MAX).
        prefix, trim = "FW_T_", self._p_or("FW_THR_TRIM", 0.6)
        thr_min, slew = self._p_or("FW_THR_MIN", 0.0), self._p_or("FW_THR_SLEW_MAX", 0.0)
        tecs_pitch = (p_max, p_min)
        return FirmwareLimits(roll, p_max, p_min, period, damping, climb, sink, tconst,
                              thr_max, heading_p, prefix, trim, thr_min, slew, tecs_pitch)
