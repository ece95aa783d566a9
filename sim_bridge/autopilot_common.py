"""What the simulated autopilot's firmware modules share: the MAVLink values by short
names, the parameter record and the navigation target. Pure data, no I/O."""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

from sim_bridge.guidance import LateralTarget
from wire import mavlink_ids as ids
from wire.modes import ARDUPLANE_MODES, PX4_MODES, px4_custom_mode

__all__ = ["PX4_MODES"]  # re-exported for sim_bridge.autopilot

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

@dataclass(frozen=True)
class Nav:
    """What the active mode is flying: a lateral target, an altitude and a speed."""

    lateral: LateralTarget
    up_m: float
    airspeed_m_s: float
    climb_rate_m_s: float | None = None
    active_radius_m: int = 0  # ArduPlane GUIDED: DO_REPOSITION param3 until re-entry


class FirmwareLimits(NamedTuple):
    """What guidance and TECS read, in each firmware's parameter names (degrees, m/s,
    s, throttle 0..1); sim_bridge.autopilot.Autopilot.guidance_limits converts it."""

    roll_deg: float
    pitch_max_deg: float
    pitch_min_deg: float
    nav_period_s: float
    nav_damping: float
    climb_max_m_s: float
    sink_max_m_s: float
    time_const_s: float
    throttle_max: float
    heading_p: float  # bank (rad) per rad of course error
    tecs_prefix: str  # the prefix of the TECS gains' names
    throttle_trim: float
    throttle_min: float
    throttle_slew_per_s: float
    tecs_pitch_deg: tuple[float, float]  # TECS's own pitch limits (max, min)
