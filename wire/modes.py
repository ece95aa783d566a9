"""Flight-mode numbers as they appear on the wire, for ArduPlane and PX4.

HEARTBEAT.custom_mode and MAV_CMD_DO_SET_MODE encodings of both flavours
(docs/formats.md, *Flight modes on the wire*)."""

from __future__ import annotations

import enum


class Flavor(enum.StrEnum):
    """The autopilot flavour, parsed once where it enters (the daemon's config and link,
    the simulator's options); a StrEnum, so it compares and hashes as its text."""

    ARDUPILOT = "ardupilot"
    PX4 = "px4"

    @classmethod
    def parse(cls, value: object, what: str = "flavor") -> Flavor:
        try:
            return cls(value)
        except ValueError:
            raise ValueError(f"{what} must be one of {', '.join(f.value for f in cls)}, "
                             f"got {value!r}") from None


FLAVORS: tuple[str, ...] = tuple(f.value for f in Flavor)

ARDUPLANE_MODES: dict[str, int] = {
    "MANUAL": 0, "CIRCLE": 1, "STABILIZE": 2, "TRAINING": 3, "ACRO": 4, "FBWA": 5,
    "FBWB": 6, "CRUISE": 7, "AUTOTUNE": 8, "AUTO": 10, "RTL": 11, "LOITER": 12,
    "TAKEOFF": 13, "AVOID_ADSB": 14, "GUIDED": 15, "THERMAL": 24,
}

PX4_MAIN_MODES: dict[str, int] = {
    "MANUAL": 1, "ALTCTL": 2, "POSCTL": 3, "AUTO": 4, "ACRO": 5, "OFFBOARD": 6,
    "STABILIZED": 7,
}
PX4_AUTO_SUB_MODES: dict[str, int] = {
    "READY": 1, "TAKEOFF": 2, "LOITER": 3, "MISSION": 4, "RTL": 5, "LAND": 6,
}


def px4_custom_mode(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


PX4_MODES: dict[str, int] = {name: px4_custom_mode(m) for name, m in PX4_MAIN_MODES.items()
                             if name != "AUTO"}
PX4_MODES.update({f"AUTO.{name}": px4_custom_mode(4, s)
                  for name, s in PX4_AUTO_SUB_MODES.items()})

# The mode a companion commands in, per flavour.
COMMAND_MODE = {"ardupilot": "GUIDED", "px4": "OFFBOARD"}
RTL_MODE = {"ardupilot": "RTL", "px4": "AUTO.RTL"}
LOITER_MODE = {"ardupilot": "LOITER", "px4": "AUTO.LOITER"}


def mode_table(flavor: str) -> dict[str, int]:
    if flavor == "ardupilot":
        return ARDUPLANE_MODES
    if flavor == "px4":
        return PX4_MODES
    raise ValueError(f"flavor must be 'ardupilot' or 'px4', got {flavor!r}")


def mode_name(flavor: str, custom_mode: int) -> str:
    """The name of ``custom_mode`` (PX4: main and sub mode), or MODE(n) if unknown."""
    table = mode_table(flavor)
    for name, number in table.items():
        if number == custom_mode:
            return name
    if flavor == "px4":
        main = (custom_mode >> 16) & 0xFF
        for name, number in PX4_MAIN_MODES.items():
            if number == main and name != "AUTO":
                return name
    return f"MODE({custom_mode})"


def set_mode_params(flavor: str, name: str) -> tuple[float, float, float]:
    """(param1, param2, param3) of MAV_CMD_DO_SET_MODE for mode ``name``."""
    number = mode_table(flavor).get(name)
    if number is None:
        raise ValueError(f"unknown {flavor} mode {name!r}")
    if flavor == "ardupilot":
        return 1.0, float(number), 0.0
    return 1.0, float((number >> 16) & 0xFF), float((number >> 24) & 0xFF)
