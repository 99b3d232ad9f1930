"""Flight-mode numbers and names of ArduCopter and PX4, as both backends need them.

ArduCopter's HEARTBEAT ``custom_mode`` is its mode number (``Mode::Number``);
``MAV_CMD_DO_SET_MODE`` takes param1 = 1 (MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
and param2 = that number. PX4 packs a main mode and a sub mode:
``custom_mode = main << 16 | sub << 24`` (``px4_custom_mode.h``), and
DO_SET_MODE takes param1 = 1, param2 = main, param3 = sub.
FIRMWARE-NOTES.md lists the values measured on both SITLs.
"""

from __future__ import annotations

from dataclasses import dataclass

from wristlinkd.adapters.vehicle.base import Autopilot

__all__ = [
    "COPTER_ALT_HOLD",
    "COPTER_FLIP",
    "COPTER_GUIDED",
    "COPTER_LAND",
    "PX4_AUTO_LAND",
    "PX4_AUTO_LOITER",
    "PX4_AUTO_TAKEOFF",
    "PX4_OFFBOARD",
    "FlightMode",
    "guided_mode",
    "mode_name",
    "px4_custom_mode",
]


@dataclass(frozen=True, slots=True)
class FlightMode:
    """A mode to switch to.

    Attributes:
        name: as :func:`mode_name` prints it.
        custom_mode: the HEARTBEAT ``custom_mode`` once the vehicle is in it.
        params: DO_SET_MODE param1..param3.
    """

    name: str
    custom_mode: int
    params: tuple[float, float, float]


_COPTER_NAMES = {
    0: "STABILIZE",
    1: "ACRO",
    2: "ALT_HOLD",
    3: "AUTO",
    4: "GUIDED",
    5: "LOITER",
    6: "RTL",
    7: "CIRCLE",
    9: "LAND",
    11: "DRIFT",
    13: "SPORT",
    14: "FLIP",
    15: "AUTOTUNE",
    16: "POSHOLD",
    17: "BRAKE",
    18: "THROW",
    19: "AVOID_ADSB",
    20: "GUIDED_NOGPS",
    21: "SMART_RTL",
    22: "FLOWHOLD",
    23: "FOLLOW",
    24: "ZIGZAG",
    25: "SYSTEMID",
    26: "AUTOROTATE",
    27: "AUTO_RTL",
    28: "TURTLE",
}

_PX4_MAIN = {
    1: "MANUAL",
    2: "ALTCTL",
    3: "POSCTL",
    4: "AUTO",
    5: "ACRO",
    6: "OFFBOARD",
    7: "STABILIZED",
    8: "RATTITUDE",
    9: "SIMPLE",
    10: "TERMINATION",
}
_PX4_AUTO_SUB = {
    1: "READY",
    2: "TAKEOFF",
    3: "LOITER",
    4: "MISSION",
    5: "RTL",
    6: "LAND",
    8: "FOLLOW_TARGET",
    9: "PRECLAND",
    10: "VTOL_TAKEOFF",
}


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """Return PX4's HEARTBEAT ``custom_mode`` for a main and sub mode."""
    return (main << 16) | (sub << 24)


def _copter(number: int) -> FlightMode:
    return FlightMode(_COPTER_NAMES[number], number, (1.0, float(number), 0.0))


def _px4(main: int, sub: int = 0) -> FlightMode:
    custom = px4_custom_mode(main, sub)
    return FlightMode(mode_name(Autopilot.PX4, custom), custom, (1.0, main, sub))


def mode_name(autopilot: Autopilot, custom_mode: int) -> str:
    """Return a mode's name (``"GUIDED"``, ``"AUTO.LOITER"``, ``"MODE_77"``)."""
    if autopilot is Autopilot.ARDUPILOT:
        return _COPTER_NAMES.get(custom_mode, f"MODE_{custom_mode}")
    main = (custom_mode >> 16) & 0xFF
    sub = (custom_mode >> 24) & 0xFF
    name = _PX4_MAIN.get(main)
    if name is None:
        return f"MODE_{custom_mode}"
    if main == 4:
        return f"AUTO.{_PX4_AUTO_SUB.get(sub, str(sub))}"
    return name


COPTER_ALT_HOLD = _copter(2)
COPTER_GUIDED = _copter(4)
COPTER_LAND = _copter(9)
COPTER_FLIP = _copter(14)
PX4_OFFBOARD = _px4(6)
PX4_AUTO_TAKEOFF = _px4(4, 2)
PX4_AUTO_LOITER = _px4(4, 3)
PX4_AUTO_LAND = _px4(4, 6)


def guided_mode(autopilot: Autopilot) -> FlightMode:
    """Return the mode in which the autopilot follows our setpoints."""
    return COPTER_GUIDED if autopilot is Autopilot.ARDUPILOT else PX4_OFFBOARD
