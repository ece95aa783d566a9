"""wire.mavlink_ids against pymavlink: every MAVLink-named constant equals the generated
dialect's value, and the sets are made of what their names say."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mav

from wire import mavlink_ids as ids

PREFIXES = ("MAV_", "POSITION_TARGET_TYPEMASK_", "ATTITUDE_TARGET_TYPEMASK_")


def test_every_named_value_is_pymavlinks():
    names = [n for n in dir(ids) if n.startswith(PREFIXES)]
    assert len(names) >= 40
    for name in names:
        assert getattr(ids, name) == getattr(mav, name), name


def test_frame_sets():
    global_frames = {v for n, v in vars(mav).items()
                     if n.startswith("MAV_FRAME_GLOBAL") and isinstance(v, int)}
    assert ids.GLOBAL_FRAMES == global_frames
    assert ids.RELATIVE_ALT_FRAMES == {mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                       mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}
    assert ids.POSITION_TARGET_VELOCITY_IGNORE == 8 | 16 | 32
    assert ids.POSITION_TARGET_POSITION_IGNORE == 1 | 2 | 4
    assert ids.POSITION_TARGET_YAW_IGNORE == 1024 | 2048


def test_sim_and_daemon_use_the_shared_values():
    from service.daemon.mavlink import encode
    from sim_bridge import autopilot

    assert autopilot.ACCEPTED == mav.MAV_RESULT_ACCEPTED
    assert autopilot.CMD_DO_REPOSITION == mav.MAV_CMD_DO_REPOSITION
    assert autopilot.FRAME_GLOBAL_REL_INT == mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    assert autopilot.GLOBAL_FRAMES is ids.GLOBAL_FRAMES
    assert encode.ATT_ATTITUDE_IGNORE == mav.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
    assert encode.POS_VEL_IGNORE == ids.POSITION_TARGET_VELOCITY_IGNORE
