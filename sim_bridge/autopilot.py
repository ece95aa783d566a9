"""The simulated fixed-wing autopilot: modes, commands, failsafes. Pure state machine.

Shared logic here, each firmware's in autopilot_ardupilot.py / autopilot_px4.py
(behaviour and sources: docs/simulator.md, *Protocol behaviour*)."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import replace

from planner.settings import BatterySettings, FixedWingSettings
from sim_bridge.autopilot_ardupilot import ArduPlaneMixin, ardupilot_params
from sim_bridge.autopilot_common import (  # noqa: F401 (the module's public names)
    ACCEPTED,
    AP_MODES,
    ATT_ATTITUDE_IGNORE,
    ATT_PITCH_RATE_IGNORE,
    ATT_ROLL_RATE_IGNORE,
    ATT_THROTTLE_IGNORE,
    ATTITUDE_LAPSE_S,
    CIRCLE_BANK_FRACTION,
    CMD_ARM_DISARM,
    CMD_DO_CHANGE_SPEED,
    CMD_DO_ORBIT,
    CMD_DO_REPOSITION,
    CMD_DO_SET_MODE,
    CMD_GUIDED_CHANGE_ALTITUDE,
    CMD_GUIDED_CHANGE_HEADING,
    CMD_GUIDED_CHANGE_SPEED,
    CMD_NAV_LAND,
    CMD_NAV_LOITER_UNLIM,
    CMD_NAV_RTL,
    CMD_NAV_TAKEOFF,
    DENIED,
    FAILED,
    FORCE_ARM_MAGIC,
    FRAME_GLOBAL,
    FRAME_GLOBAL_REL,
    FRAME_GLOBAL_REL_INT,
    FRAME_LOCAL_NED,
    FRAME_LOCAL_OFFSET_NED,
    GLOBAL_FRAMES,
    POS_IGNORE,
    PX4_MODES,
    SEV_CRITICAL,
    SEV_INFO,
    SEV_WARNING,
    TEMPORARILY_REJECTED,
    UNSUPPORTED,
    VEL_IGNORE,
    Z_IGNORE,
    FirmwareLimits,
    Nav,
    Param,
    px4_mode,
)
from sim_bridge.autopilot_px4 import (  # noqa: F401
    PX4_NAV_FW_ALT_RAD_M,
    PX4_SWITCH_DISTANCE_S,
    Px4Mixin,
    px4_params,
)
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
from wire.modes import mode_name


def default_params(flavor: str, airframe: FixedWingSettings,
                   battery: BatterySettings) -> dict[str, Param]:
    """The parameters each flavour implements, with the real autopilots' defaults (read
    from their sources, cited per line in the firmware modules). They do not depend on
    the airframe: a real autopilot does not know its airframe until someone tunes it,
    and neither does the sim (``airframe`` is accepted for the call signature only).
    ``SIM_BATT_CAP_J`` is the sim's own: the simulated battery capacity, J."""
    del airframe  # the defaults are the autopilots', not the airframe's
    items = ardupilot_params() if flavor == "ardupilot" else px4_params()
    return {p.name: p for p in items + [Param("SIM_BATT_CAP_J", battery.capacity_j)]}


class Autopilot(ArduPlaneMixin, Px4Mixin):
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

    def _do_reposition(self, t_s: float, p: tuple[float, ...],
                       position: tuple[float, float, float] | None) -> int:
        if position is None or not all(math.isfinite(c) for c in position[:2]):
            return DENIED
        if self.flavor == "px4":
            return self._px4_reposition(t_s, position)
        return self._ap_reposition(t_s, p, position)

    # -- setpoint messages ----------------------------------------------------------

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
        self._ap_position_target_global(frame, type_mask, position)

    def on_position_target_local(self, t_s: float, frame: int, type_mask: int,
                                 north_m: float, east_m: float, down_m: float,
                                 velocity_ned: tuple[float, float, float] | None = None
                                 ) -> None:
        """SET_POSITION_TARGET_LOCAL_NED (x north, y east, z down, as on the wire)."""
        if self.flavor == "px4":
            ok = frame == FRAME_LOCAL_NED
            self._px4_setpoint(t_s, type_mask, (east_m, north_m, -down_m), ok, velocity_ned)
            return
        self._ap_position_target_local(frame, down_m)

    def on_attitude_target(self, t_s: float, type_mask: int, roll_rad: float,
                           pitch_rad: float, thrust: float) -> None:
        if self.flavor == "px4":
            self._px4_attitude_target(t_s, type_mask, roll_rad, pitch_rad, thrust)
            return
        self._ap_attitude_target(t_s, type_mask, roll_rad, pitch_rad, thrust)

    def _p_or(self, name: str, default: float) -> float:
        param = self.params.get(name)
        return default if param is None else param.value

    def guidance_limits(self, state: PlantState | None = None) -> GuidanceLimits:
        """The limits guidance flies with, read from the parameters (the real defaults
        where a parameter is not implemented)."""
        lo, _, hi = self._speed_limits()
        up = 0.0 if state is None else state.up_m
        (roll, p_max, p_min, period, damping, climb, sink, tconst, thr_max, heading_p,
         prefix, trim, thr_min, slew, tecs_pitch) = (
            self._ap_limits() if self.flavor == "ardupilot" else self._px4_limits())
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
