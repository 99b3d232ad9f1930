"""The two flight stacks, and their flight-mode numbers and names.

ArduCopter's HEARTBEAT ``custom_mode`` is its mode number (``Mode::Number``);
``MAV_CMD_DO_SET_MODE`` takes param1 = 1 (MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
and param2 = that number. PX4 packs a main mode and a sub mode:
``custom_mode = main << 16 | sub << 24`` (``px4_custom_mode.h``), and
DO_SET_MODE takes param1 = 1, param2 = main, param3 = sub.
The names and numbers are pymavlink.mavutil's tables (``mode_mapping_acm``,
``PX4_CUSTOM_MAIN_MODE_*``, ``PX4_CUSTOM_SUB_MODE_AUTO_*``); FIRMWARE-NOTES.md
lists the values measured on both SITLs.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from pymavlink import mavutil

__all__ = [
    "COPTER_ALT_HOLD",
    "COPTER_FLIP",
    "COPTER_GUIDED",
    "COPTER_LAND",
    "PX4_AUTO_LAND",
    "PX4_AUTO_LOITER",
    "PX4_AUTO_TAKEOFF",
    "PX4_OFFBOARD",
    "Autopilot",
    "FlightMode",
    "guided_mode",
    "mode_name",
    "px4_custom_mode",
]


class Autopilot(StrEnum):
    """Which flight stack is on the other end."""

    ARDUPILOT = "ardupilot"
    PX4 = "px4"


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


#: ArduCopter's mode numbers and names: pymavlink's table.
_COPTER_NAMES: dict[int, str] = mavutil.mode_mapping_acm


def _px4_names(prefix: str) -> dict[int, str]:
    """Return pymavlink's ``PX4_CUSTOM_<prefix>_<NAME>`` constants by value."""
    return {
        int(getattr(mavutil, name)): name.removeprefix(prefix)
        for name in dir(mavutil)
        if name.startswith(prefix)
    }


#: PX4's main modes (``px4_custom_mode.h``): pymavlink's constants, and the
#: two it does not name.
_PX4_MAIN = {
    **_px4_names("PX4_CUSTOM_MAIN_MODE_"),
    9: "SIMPLE",
    10: "TERMINATION",
}
#: AUTO's sub modes: pymavlink's constants, and the two it does not name.
_PX4_AUTO_SUB = {
    **_px4_names("PX4_CUSTOM_SUB_MODE_AUTO_"),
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
