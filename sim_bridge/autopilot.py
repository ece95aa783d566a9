"""The simulated fixed-wing autopilot: modes, commands, failsafes. Pure state machine.

No sockets and no pymavlink: sim_bridge.mavlink_endpoint decodes the wire and calls
the ``on_*`` / ``command`` methods with plain numbers, positions already converted to
the local frame (x east, y north, z up, metres about home). Every call takes the sim
time ``t_s``. ``tick(t_s, state)`` runs the active mode and returns the plant command.

Two flavours (``flavor``):

* ``ardupilot`` (ArduPlane): every mode of wire.modes.ARDUPLANE_MODES is accepted; the
  stick modes fly as with centred sticks (course and entry altitude held at cruise;
  FBWB and CRUISE hold the entry altitude), CIRCLE banks at ROLL_LIMIT_DEG / 3 where it
  is. MISSION_ITEM_INT with current = 2 is a guided waypoint (GUIDED only). In GUIDED,
  SET_POSITION_TARGET_GLOBAL_INT changes only the altitude (only the Z_IGNORE bit is
  honoured; a non-global frame is dropped with a STATUSTEXT);
  SET_POSITION_TARGET_LOCAL_NED only offsets the altitude, only in LOCAL_OFFSET_NED;
  MAV_CMD_DO_REPOSITION flies to the point and circles it;
  GUIDED_CHANGE_SPEED/ALTITUDE/HEADING in GUIDED only (a speed outside
  AIRSPEED_MIN..MAX is DENIED, as ArduPlane does); SET_ATTITUDE_TARGET roll/pitch and
  thrust overrides lapse 3 s after the last message.
* ``px4``: custom_mode = main << 16 | sub << 24; OFFBOARD (main 6) is accepted with one
  setpoint newer than COM_OF_LOSS_T (offboardCheck.cpp); a position setpoint is flown
  straight at and through (no loiter about it), a position with a velocity along the
  line through it, attitude + thrust directly, always at FW_AIRSPD_TRIM (see
  ``_px4_setpoint``); velocity-only setpoints are ignored; when the stream stops for
  COM_OF_LOSS_T the COM_OBL_RC_ACT action runs (without RC in the sim, 0-2 end in Hold).
  MAV_CMD_DO_ORBIT loiters (AUTO.LOITER) as the navigator flies it.

Both: arming/disarming (no disarm in flight unless forced), takeoff, RTL (fly home and
circle), and RTL when the battery reaches the reserve if BATT_FS_LOW_ACT /
COM_LOW_BAT_ACT is set (the real defaults, 0, only warn); the failsafe latches until
disarm. Parameter defaults are the real autopilots' (``default_params``).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace

from planner.settings import BatterySettings, FixedWingSettings
from sim_bridge.guidance import (
    Guidance,
    GuidanceLimits,
    LateralTarget,
    LongitudinalTarget,
    eas2tas,
)
from sim_bridge.plant import PlantCommand, PlantState
from sim_bridge.tecs import TecsParams
from wire import mavlink_ids as ids
from wire.modes import ARDUPLANE_MODES, PX4_MODES, mode_name, px4_custom_mode

# MAVLink values (wire/mavlink_ids.py, checked against pymavlink there) by short names.
ACCEPTED, TEMPORARILY_REJECTED = ids.MAV_RESULT_ACCEPTED, ids.MAV_RESULT_TEMPORARILY_REJECTED
DENIED, UNSUPPORTED, FAILED = ids.MAV_RESULT_DENIED, ids.MAV_RESULT_UNSUPPORTED, \
    ids.MAV_RESULT_FAILED
SEV_CRITICAL, SEV_WARNING = ids.MAV_SEVERITY_CRITICAL, ids.MAV_SEVERITY_WARNING
SEV_INFO = ids.MAV_SEVERITY_INFO
FRAME_GLOBAL, FRAME_LOCAL_NED = ids.MAV_FRAME_GLOBAL, ids.MAV_FRAME_LOCAL_NED
FRAME_GLOBAL_REL, FRAME_GLOBAL_REL_INT = (ids.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                          ids.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
FRAME_LOCAL_OFFSET_NED = ids.MAV_FRAME_LOCAL_OFFSET_NED
GLOBAL_FRAMES = ids.GLOBAL_FRAMES
Z_IGNORE = ids.POSITION_TARGET_TYPEMASK_Z_IGNORE
POS_IGNORE = ids.POSITION_TARGET_POSITION_IGNORE
VEL_IGNORE = ids.POSITION_TARGET_VELOCITY_IGNORE
ATT_ROLL_RATE_IGNORE = ids.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
ATT_PITCH_RATE_IGNORE = ids.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
ATT_THROTTLE_IGNORE = ids.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
ATT_ATTITUDE_IGNORE = ids.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
# PX4 fixed-wing: NAV_FW_ALT_RAD default (navigator_params.c) and the NPFG switch
# distance, about NPFG_PERIOD (10 s) x NPFG_SW_DST_MLT (0.32) x ground speed.
PX4_NAV_FW_ALT_RAD_M = 10.0
PX4_SWITCH_DISTANCE_S = 3.2
CMD_NAV_LOITER_UNLIM, CMD_NAV_RTL = ids.MAV_CMD_NAV_LOITER_UNLIM, ids.MAV_CMD_NAV_RETURN_TO_LAUNCH
CMD_NAV_LAND, CMD_NAV_TAKEOFF = ids.MAV_CMD_NAV_LAND, ids.MAV_CMD_NAV_TAKEOFF
CMD_DO_SET_MODE, CMD_DO_CHANGE_SPEED = ids.MAV_CMD_DO_SET_MODE, ids.MAV_CMD_DO_CHANGE_SPEED
CMD_DO_REPOSITION, CMD_DO_ORBIT = ids.MAV_CMD_DO_REPOSITION, ids.MAV_CMD_DO_ORBIT
CMD_ARM_DISARM = ids.MAV_CMD_COMPONENT_ARM_DISARM
CMD_GUIDED_CHANGE_SPEED = ids.MAV_CMD_GUIDED_CHANGE_SPEED
CMD_GUIDED_CHANGE_ALTITUDE = ids.MAV_CMD_GUIDED_CHANGE_ALTITUDE
CMD_GUIDED_CHANGE_HEADING = ids.MAV_CMD_GUIDED_CHANGE_HEADING
FORCE_ARM_MAGIC = 21196  # COMPONENT_ARM_DISARM param2: force (common.xml)
# The mode tables are the wire's (wire/modes.py), shared with the daemon.
AP_MODES = ARDUPLANE_MODES
px4_mode = px4_custom_mode
ATTITUDE_LAPSE_S = 3.0
# ArduPlane/mode_circle.cpp: CIRCLE banks at a third of the roll limit.
CIRCLE_BANK_FRACTION = 1.0 / 3.0


@dataclass(frozen=True)
class Param:
    """One parameter: value and kind ('int' or 'float'); ints are whole numbers."""

    name: str
    value: float
    kind: str = "float"


def default_params(flavor: str, airframe: FixedWingSettings,
                   battery: BatterySettings) -> dict[str, Param]:
    """The parameters each flavour implements, with the real autopilots' defaults (read
    from their sources, cited per line). They do not depend on the airframe: a real
    autopilot does not know its airframe until someone tunes it, and neither does the
    sim (``airframe`` is accepted for the call signature only). ``SIM_BATT_CAP_J`` is the
    sim's own: the simulated battery capacity, J."""
    del airframe  # the defaults are the autopilots', not the airframe's
    common = [Param("SIM_BATT_CAP_J", battery.capacity_j)]
    if flavor == "ardupilot":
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
    else:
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
    return {p.name: p for p in items + common}


@dataclass(frozen=True)
class Nav:
    """What the active mode is flying: a lateral target, an altitude and a speed."""

    lateral: LateralTarget
    up_m: float
    airspeed_m_s: float
    climb_rate_m_s: float | None = None
    active_radius_m: int = 0  # ArduPlane GUIDED: DO_REPOSITION param3 until re-entry


class Autopilot:
    def __init__(self, flavor: str, airframe: FixedWingSettings,
                 battery: BatterySettings, params: dict[str, float] | None = None) -> None:
        if flavor not in ("ardupilot", "px4"):
            raise ValueError(f"flavor must be 'ardupilot' or 'px4', got {flavor!r}")
        self.flavor = flavor
        self.airframe = airframe
        self.battery = battery
        self.guidance = Guidance(airframe)
        self.home_alt_amsl_m = 0.0  # for EAS2TAS (airspeed demands are equivalent)
        self.params: dict[str, Param] = default_params(flavor, airframe, battery)
        for name, value in (params or {}).items():
            self.set_param(name, value)
        self.armed = False
        self.modes = AP_MODES if flavor == "ardupilot" else PX4_MODES
        self.custom_mode = self.modes["MANUAL"]
        self.statustexts: deque[tuple[int, str]] = deque(maxlen=64)
        self.battery_capacity_request_j: float | None = None
        self._state: PlantState | None = None
        self._nav: Nav | None = None
        self._setpoint_times: deque[float] = deque(maxlen=8)
        self._setpoint_t = -math.inf
        # PX4 offboard: (e, n, up, velocity_ned or None), attitude (roll, pitch, thrust)
        self._px4_goal: tuple[float, float, float, tuple | None] | None = None
        self._px4_att: tuple[float, float, float] | None = None
        self._px4_speed: float | None = None  # DO_CHANGE_SPEED until the next setpoint
        self._px4_loitering = False
        # SET_ATTITUDE_TARGET: (t_roll, roll, t_pitch, pitch)
        self._forced_att: tuple[float, float, float, float] | None = None
        self._forced_thr: tuple[float, float] | None = None  # t, throttle 0..1
        self._heading_hold: LateralTarget | None = None  # GUIDED_CHANGE_HEADING
        self._batt_fs_latched = False
        self._takeoff_alt: float | None = None

    # -- parameters -----------------------------------------------------------------
    def p(self, name: str) -> float:
        return self.params[name].value

    def set_param(self, name: str, value: float) -> Param | None:
        """Set a parameter; returns the stored Param or None if unknown / not finite."""
        param = self.params.get(name)
        if param is None or not math.isfinite(value):
            return None
        value = float(round(value)) if param.kind == "int" else float(value)
        self.params[name] = replace(param, value=value)
        if name == "SIM_BATT_CAP_J" and value > 0:
            self.battery = replace(self.battery, capacity_j=value)
            self.battery_capacity_request_j = value
            self._batt_fs_latched = False
        return self.params[name]

    # -- names and status -----------------------------------------------------------
    @property
    def mode_name(self) -> str:
        return mode_name(self.flavor, self.custom_mode)

    def _text(self, severity: int, text: str) -> None:
        self.statustexts.append((severity, text[:50]))

    def _is(self, *names: str) -> bool:
        return any(self.custom_mode == self.modes.get(n, -1) for n in names)

    @property
    def flying(self) -> bool:
        return self._state is not None and not self._state.on_ground

    def _speed_limits(self) -> tuple[float, float, float]:
        if self.flavor == "ardupilot":
            return self.p("AIRSPEED_MIN"), self.p("AIRSPEED_CRUISE"), self.p("AIRSPEED_MAX")
        return self.p("FW_AIRSPD_MIN"), self.p("FW_AIRSPD_TRIM"), self.p("FW_AIRSPD_MAX")

    def _loiter_radius(self) -> tuple[float, bool]:
        """(radius, clockwise) of the default loiter."""
        r = self.p("WP_LOITER_RAD" if self.flavor == "ardupilot" else "NAV_LOITER_RAD")
        return max(abs(r), 1.0), r >= 0

    # -- mode changes ---------------------------------------------------------------
    def set_mode(self, t_s: float, custom_mode: int) -> int:
        """Switch to ``custom_mode``; returns a MAV_RESULT."""
        if custom_mode not in self.modes.values():
            return DENIED
        if self.flavor == "px4" and custom_mode == self.modes["OFFBOARD"]:
            if not self.setpoint_stream_ok(t_s):
                self._text(SEV_WARNING, "Offboard: no setpoint stream, mode rejected")
                return TEMPORARILY_REJECTED
        if custom_mode == self.custom_mode:
            return ACCEPTED
        self.custom_mode = custom_mode
        self._enter_mode(t_s)
        self._text(SEV_INFO, f"Mode {self.mode_name}")
        return ACCEPTED

    def _here(self) -> tuple[float, float, float, float]:
        s = self._state
        if s is None:
            return 0.0, 0.0, 0.0, 0.0
        return s.east_m, s.north_m, s.up_m, s.yaw_rad

    def _loiter_here(self, up_m: float | None = None) -> Nav:
        e, n, z, _ = self._here()
        radius, cw = self._loiter_radius()
        return Nav(LateralTarget("loiter", e, n, radius, cw), z if up_m is None else up_m,
                   self._speed_limits()[1])

    def _enter_mode(self, t_s: float) -> None:
        e, n, z, yaw = self._here()
        cruise = self._speed_limits()[1]
        self._forced_att = self._forced_thr = None
        self._heading_hold = None
        self._px4_goal = None
        self._px4_att = self._px4_speed = None
        self._px4_loitering = False
        self._takeoff_alt = None
        if self._is("RTL", "AUTO.RTL"):
            self._nav = self._rtl_nav()
        elif self._is("TAKEOFF", "AUTO.TAKEOFF"):
            alt = self.p("TKOFF_ALT" if self.flavor == "ardupilot" else "MIS_TAKEOFF_ALT")
            self._takeoff_alt = alt
            self._nav = Nav(LateralTarget("course", course_rad=yaw), alt, cruise)
        elif self._is("MANUAL", "FBWA", "ALTCTL", "POSCTL", "ACRO", "STABILIZED",
                      "STABILIZE", "TRAINING", "AUTOTUNE", "FBWB", "CRUISE"):
            # Stick modes with the sticks centred: wings level, course and altitude held
            # at cruise. FBWB/CRUISE hold the entry altitude and CRUISE locks the heading
            # (ArduPlane/mode_cruise.cpp, mode_fbwb.cpp: set_target_altitude_current).
            self._nav = Nav(LateralTarget("course", course_rad=yaw), z, cruise)
        elif self._is("CIRCLE"):
            # ArduPlane/mode_circle.cpp: a constant bank of ROLL_LIMIT_DEG / 3 (right),
            # at the altitude where the mode was entered; no fixed centre.
            bank = math.radians(self.p("ROLL_LIMIT_DEG")) * CIRCLE_BANK_FRACTION
            self._nav = Nav(LateralTarget("bank", bank_rad=bank), z, cruise)
        elif self._is("AUTO.LAND"):
            radius, cw = self._loiter_radius()
            self._nav = Nav(LateralTarget("loiter", 0.0, 0.0, radius, cw), 0.0, cruise, 1.5)
        else:  # GUIDED, LOITER, AUTO (no mission), AUTO.LOITER, OFFBOARD, others
            if self._is("AUTO", "AUTO.MISSION"):
                self._text(SEV_WARNING, "No mission: loitering")
            self._nav = self._loiter_here()

    def _rtl_nav(self) -> Nav:
        if self.flavor == "ardupilot":
            alt, r = self.p("RTL_ALTITUDE"), self.p("RTL_RADIUS")
        else:
            alt, r = self.p("RTL_RETURN_ALT"), 0.0
        radius, cw = self._loiter_radius()
        if r != 0:
            radius, cw = abs(r), r > 0
        return Nav(LateralTarget("loiter", 0.0, 0.0, radius, cw), alt, self._speed_limits()[1])

    # -- arming ---------------------------------------------------------------------
    def arm(self, t_s: float, arm: bool, force: bool = False) -> int:
        if arm:
            if not self.armed:
                self.armed = True
                self._text(SEV_INFO, "Arming motors")
            return ACCEPTED
        if self.flying and not force:
            self._text(SEV_WARNING, "Disarm refused: flying")
            return DENIED if self.flavor == "px4" else FAILED
        if self.armed:
            self.armed = False
            self._text(SEV_INFO, "Disarming motors")
        return ACCEPTED

    # -- commands -------------------------------------------------------------------
    def command(self, t_s: float, command: int, params: tuple[float, ...],
                position: tuple[float, float, float] | None = None,
                frame: int | None = None) -> int:
        """A COMMAND_LONG / COMMAND_INT; ``params`` are param1..param4 (NaN allowed),
        ``position`` the command's point converted to (east, north, up). Returns a
        MAV_RESULT (UNSUPPORTED for commands this autopilot does not know)."""
        p = tuple(params) + (math.nan,) * (4 - len(params))
        if command == CMD_ARM_DISARM:
            return self.arm(t_s, p[0] == 1.0, force=abs(p[1] - FORCE_ARM_MAGIC) < 0.5)
        if command == CMD_DO_SET_MODE:
            if self.flavor == "px4":
                if int(p[0]) & ids.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED == 0:
                    return DENIED
                return self.set_mode(t_s, px4_mode(int(p[1]), int(p[2]) if p[2] == p[2]
                                                   else 0))
            return self.set_mode(t_s, int(p[1]))
        if command == CMD_NAV_RTL:
            return self.set_mode(t_s, self.modes["RTL" if self.flavor == "ardupilot"
                                                 else "AUTO.RTL"])
        if command == CMD_NAV_LOITER_UNLIM:
            return self.set_mode(t_s, self.modes["LOITER" if self.flavor == "ardupilot"
                                                 else "AUTO.LOITER"])
        if command == CMD_NAV_TAKEOFF:
            if self.flavor == "ardupilot":
                return FAILED  # NAV_TAKEOFF is a QuadPlane command in ArduPlane
            if position is not None and math.isfinite(position[2]) and position[2] > 0:
                self.set_param("MIS_TAKEOFF_ALT", position[2])
            return self.set_mode(t_s, self.modes["AUTO.TAKEOFF"])
        if command == CMD_NAV_LAND and self.flavor == "px4":
            return self.set_mode(t_s, self.modes["AUTO.LAND"])
        if command == CMD_DO_REPOSITION:
            return self._do_reposition(t_s, p, position)
        if command in (CMD_GUIDED_CHANGE_SPEED, CMD_GUIDED_CHANGE_ALTITUDE,
                       CMD_GUIDED_CHANGE_HEADING) and self.flavor == "ardupilot":
            return self._guided_slew(command, p, position, frame)
        if command == CMD_DO_ORBIT and self.flavor == "px4":
            return self._px4_orbit(t_s, p, position)
        if command == CMD_DO_CHANGE_SPEED and self.flavor == "px4":
            return self._px4_change_speed(p)
        if command == CMD_DO_CHANGE_SPEED:
            lo, _, hi = self._speed_limits()
            if self._nav is None or not (lo <= p[1] <= hi):
                return FAILED
            if self.flavor == "ardupilot" and not self._is("GUIDED", "AUTO"):
                return FAILED
            self._nav = replace(self._nav, airspeed_m_s=p[1])
            return ACCEPTED
        return UNSUPPORTED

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

    def _do_reposition(self, t_s: float, p: tuple[float, ...],
                       position: tuple[float, float, float] | None) -> int:
        if position is None or not all(math.isfinite(c) for c in position[:2]):
            return DENIED
        e, n, up = position
        if self.flavor == "px4":
            if not self.armed:
                return DENIED
            self.set_mode(t_s, self.modes["AUTO.LOITER"])
            radius, cw = self._loiter_radius()
            alt = up if math.isfinite(up) else self._here()[2]
            self._nav = Nav(LateralTarget("loiter", e, n, radius, cw), alt,
                            self._speed_limits()[1])
            return ACCEPTED
        change_mode = math.isfinite(p[1]) and (int(p[1])
                                                & ids.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE)
        if not (change_mode or self._is("GUIDED")):
            return FAILED
        self.set_mode(t_s, self.modes["GUIDED"])
        assert self._nav is not None
        # ArduPlane (GCS_MAVLink_Plane.cpp handle_command_int_do_reposition, mode_guided
        # set_radius_and_direction, Plane::update_loiter): param3 > 0 sets the guided
        # radius in whole metres, kept until GUIDED is re-entered; a radius <= 1 m means
        # WP_LOITER_RAD (its sign: direction) unless param4 asks for counter-clockwise.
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

    # -- setpoint messages ----------------------------------------------------------
    def _note_setpoint(self, t_s: float) -> None:
        self._setpoint_times.append(t_s)
        self._setpoint_t = t_s

    def setpoint_stream_ok(self, t_s: float) -> bool:
        """PX4's offboard availability (commander/HealthAndArmingChecks/checks/
        offboardCheck.cpp): one setpoint newer than COM_OF_LOSS_T is enough; no rate is
        demanded before the switch (the 2 Hz of the docs is what keeps it alive)."""
        return t_s - self._setpoint_t < self.p("COM_OF_LOSS_T")

    def on_position_target_global(self, t_s: float, frame: int, type_mask: int,
                                  position: tuple[float, float, float],
                                  velocity_ned: tuple[float, float, float] | None = None
                                  ) -> None:
        """SET_POSITION_TARGET_GLOBAL_INT, position already converted to (e, n, up);
        ``velocity_ned`` the message's (vx north, vy east, vz down), m/s."""
        if self.flavor == "px4":
            self._px4_setpoint(t_s, type_mask, position, frame in GLOBAL_FRAMES,
                               velocity_ned)
            return
        if not self._is("GUIDED") or self._nav is None:
            return
        if frame not in GLOBAL_FRAMES:
            self._text(SEV_WARNING, "Invalid coord frame in SET_POSTION_TARGET_GLOBAL_INT")
            return
        if not type_mask & Z_IGNORE and math.isfinite(position[2]):
            self._nav = replace(self._nav, up_m=position[2], climb_rate_m_s=None)
        # latitude, longitude, velocity, acceleration and yaw: ignored, as ArduPlane

    def on_position_target_local(self, t_s: float, frame: int, type_mask: int,
                                 north_m: float, east_m: float, down_m: float,
                                 velocity_ned: tuple[float, float, float] | None = None
                                 ) -> None:
        """SET_POSITION_TARGET_LOCAL_NED (x north, y east, z down, as on the wire)."""
        if self.flavor == "px4":
            ok = frame == FRAME_LOCAL_NED
            self._px4_setpoint(t_s, type_mask, (east_m, north_m, -down_m), ok, velocity_ned)
            return
        if not self._is("GUIDED") or self._nav is None or frame != FRAME_LOCAL_OFFSET_NED:
            return
        if math.isfinite(down_m):
            self._nav = replace(self._nav, up_m=self._nav.up_m - down_m)
            self._text(SEV_INFO, f"Change alt to {self._nav.up_m:.1f}")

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
        (PX4 issues 26312, 19078): the sim keeps the previous target. Each new setpoint
        resets the cruise speed to FW_AIRSPD_TRIM (cruising_speed = NAN there)."""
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

    def on_attitude_target(self, t_s: float, type_mask: int, roll_rad: float,
                           pitch_rad: float, thrust: float) -> None:
        if self.flavor == "px4":
            # src/modules/mavlink/mavlink_receiver.cpp: with the attitude bit clear a
            # fixed-wing gets vehicle_attitude_setpoint (thrust on body x) and the
            # offboard attitude mode; there is no lapse but COM_OF_LOSS_T.
            self._note_setpoint(t_s)
            if (not type_mask & ATT_ATTITUDE_IGNORE and math.isfinite(roll_rad)
                    and math.isfinite(pitch_rad) and math.isfinite(thrust)):
                self._px4_att = (roll_rad, pitch_rad, min(max(thrust, 0.0), 1.0))
            return
        if not self._is("GUIDED"):
            return
        # ArduPlane GCS_MAVLink_Plane.cpp (SET_ATTITUDE_TARGET): the angles come from the
        # quaternion; with the attitude bit (128) clear all of them are used, else the
        # body-rate ignore bits pick the angles: bit 1 clear -> roll, bit 2 clear ->
        # pitch (type_mask 198 = roll only). Bit 64 clear: throttle. Each lapses after 3 s.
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

    def _p_or(self, name: str, default: float) -> float:
        param = self.params.get(name)
        return default if param is None else param.value

    def guidance_limits(self, state: PlantState | None = None) -> GuidanceLimits:
        """The limits guidance flies with, read from the parameters (the real defaults
        where a parameter is not implemented)."""
        lo, _, hi = self._speed_limits()
        up = 0.0 if state is None else state.up_m
        if self.flavor == "ardupilot":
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
        else:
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
        d = TecsParams()
        tecs = replace(
            d, sink_min_m_s=self._p_or(prefix + "SINK_MIN", d.sink_min_m_s),
            thr_damp=self._p_or(prefix + "THR_DAMP", d.thr_damp),
            integ_gain=self._p_or(prefix + "INTEG_GAIN", d.integ_gain),
            vert_acc_m_s2=self._p_or(prefix + "VERT_ACC", d.vert_acc_m_s2),
            spd_omega=self._p_or(prefix + "SPD_OMEGA", d.spd_omega),
            roll_comp=self._p_or(prefix + "RLL2THR", d.roll_comp),
            spd_weight=self._p_or(prefix + "SPDWEIGHT", d.spd_weight),
            ptch_damp=self._p_or(prefix + "PTCH_DAMP", d.ptch_damp),
            hgt_dem_tconst_s=self._p_or(prefix + "HDEM_TCONST", d.hgt_dem_tconst_s),
            pitch_max_rad=math.radians(min(tecs_pitch[0], p_max)),
            pitch_min_rad=math.radians(max(tecs_pitch[1], p_min)),
            throttle_cruise=trim, throttle_min=thr_min, throttle_slew_per_s=slew,
            airspeed_cruise_m_s=self._speed_limits()[1])
        return GuidanceLimits(
            roll_limit_rad=math.radians(roll), pitch_max_rad=math.radians(p_max),
            pitch_min_rad=math.radians(p_min), airspeed_min_m_s=lo, airspeed_max_m_s=hi,
            l1_period_s=max(period, 1.0), l1_damping=damping, climb_max_m_s=max(climb, 0.1),
            sink_max_m_s=max(sink, 0.1), time_const_s=max(tconst, 0.5),
            throttle_max=min(max(thr_max, 0.0), 1.0), heading_p=heading_p,
            eas2tas=eas2tas(self.home_alt_amsl_m + up), tecs=tecs)

    # -- the loop -------------------------------------------------------------------
    def tick(self, t_s: float, state: PlantState) -> PlantCommand:
        first = self._state is None
        self._state = state
        if first or self._nav is None:
            self._enter_mode(t_s)
        self._failsafes(t_s, state)
        assert self._nav is not None
        nav = self._nav
        lateral = nav.lateral
        lon = LongitudinalTarget(nav.up_m, nav.airspeed_m_s, None, nav.climb_rate_m_s)
        if self._takeoff_alt is not None:
            lateral, lon = self._takeoff_step(t_s, state, nav)
        if self._is("OFFBOARD"):
            lateral, lon = self._offboard_targets(state, nav)
        if self._is("GUIDED"):
            # ArduPlane ModeGuided::update: a live forced roll wins, then the heading
            # hold of GUIDED_CHANGE_HEADING (held indefinitely), then navigation.
            if isinstance(self._heading_hold, LateralTarget):
                lateral = self._heading_hold
            forced = self._forced_att
            if forced is not None and t_s - forced[0] < ATTITUDE_LAPSE_S:
                lateral = LateralTarget("bank", bank_rad=forced[1])
            if forced is not None and t_s - forced[2] < ATTITUDE_LAPSE_S:
                lon = replace(lon, pitch_rad=forced[3])
            if self._forced_thr is not None and t_s - self._forced_thr[0] < ATTITUDE_LAPSE_S:
                lon = replace(lon, thrust_fraction=self._forced_thr[1])
        limits = self.guidance_limits(state)
        if state.on_ground:
            return self._ground_command(state, limits)
        return self.guidance.command(state, lateral, lon, limits, motor_enabled=self.armed)

    def _ground_command(self, state: PlantState, limits: GuidanceLimits) -> PlantCommand:
        """On the runway: full throttle along the heading in TAKEOFF (rotating to a
        10 deg climb, which lifts off at the airframe's liftoff speed), else idle."""
        if self.armed and self._takeoff_alt is not None:
            thrust = limits.throttle_max * self.guidance.af.thrust_max_n
            return PlantCommand(0.0, math.radians(10.0), thrust, True)
        return PlantCommand(0.0, 0.0, 0.0, False)  # idle on the ground, brakes on

    def _takeoff_step(self, t_s: float, state: PlantState,
                      nav: Nav) -> tuple[LateralTarget, LongitudinalTarget]:
        assert self._takeoff_alt is not None
        if not state.on_ground and state.up_m >= self._takeoff_alt - 2.0:
            alt = self._takeoff_alt
            self._text(SEV_INFO, "Takeoff complete")
            self.set_mode(t_s, self.modes["LOITER" if self.flavor == "ardupilot"
                                          else "AUTO.LOITER"])
            assert self._nav is not None
            self._nav = replace(self._nav, up_m=alt)
            return self._nav.lateral, LongitudinalTarget(alt, self._nav.airspeed_m_s)
        return nav.lateral, LongitudinalTarget(self._takeoff_alt, nav.airspeed_m_s,
                                               takeoff=True)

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

    def _failsafes(self, t_s: float, state: PlantState) -> None:
        if self.flavor == "px4" and self._is("OFFBOARD"):
            if t_s - self._setpoint_t > self.p("COM_OF_LOSS_T"):
                self._offboard_lost(t_s)
        reserve = self.battery.reserve_j
        # The failsafe only escalates in flight (AP_BattMonitor.cpp check_failsafes;
        # PX4 lib/battery): solar recharge does not re-arm it, disarming does.
        if not self.armed:
            self._batt_fs_latched = False
        action = self.p("BATT_FS_LOW_ACT" if self.flavor == "ardupilot" else "COM_LOW_BAT_ACT")
        if (self.armed and not state.on_ground and state.battery_j <= reserve
                and not self._batt_fs_latched):
            self._batt_fs_latched = True
            self._text(SEV_CRITICAL, f"Battery reserve reached: {state.battery_j:.0f} J")
            if action != 0:
                self.set_mode(t_s, self.modes["RTL" if self.flavor == "ardupilot"
                                              else "AUTO.RTL"])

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
