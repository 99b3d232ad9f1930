"""pymavlink's decoded messages -> :mod:`wristlinkd.operations.messages`.

The one place that reads pymavlink message objects' fields; what it does not
list (RADIO_STATUS, PARAM_VALUE, ...) is only logged to the .tlog.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from wristlinkd.operations.messages import (
    Attitude,
    BatteryStatus,
    CommandAck,
    EkfStatus,
    ExtendedSysState,
    GlobalPosition,
    Heartbeat,
    HomePosition,
    LocalPosition,
    PositionTarget,
    StatusText,
    SysStatus,
    VehicleMessage,
)

__all__ = ["MAV_MODE_FLAG_SAFETY_ARMED", "decode"]

MAV_MODE_FLAG_SAFETY_ARMED = 128


def _text(raw: Any) -> str:
    text = raw if isinstance(raw, str) else bytes(raw).decode()
    return text.rstrip("\x00").strip()


_DECODERS: dict[str, Callable[[Any], VehicleMessage]] = {
    "HEARTBEAT": lambda m: Heartbeat(
        int(m.autopilot),
        int(m.type),
        int(m.custom_mode),
        bool(m.base_mode & MAV_MODE_FLAG_SAFETY_ARMED),
        int(m.system_status),
    ),
    "SYS_STATUS": lambda m: SysStatus(
        int(m.onboard_control_sensors_health), int(m.battery_remaining)
    ),
    "BATTERY_STATUS": lambda m: BatteryStatus(int(m.battery_remaining)),
    "EKF_STATUS_REPORT": lambda m: EkfStatus(int(m.flags)),
    "ATTITUDE": lambda m: Attitude(float(m.yaw)),
    "LOCAL_POSITION_NED": lambda m: LocalPosition(
        float(m.x), float(m.y), float(m.z), float(m.vx), float(m.vy), float(m.vz)
    ),
    "GLOBAL_POSITION_INT": lambda m: GlobalPosition(int(m.alt), int(m.relative_alt)),
    "HOME_POSITION": lambda m: HomePosition(
        int(m.altitude), float(m.x), float(m.y), float(m.z)
    ),
    "EXTENDED_SYS_STATE": lambda m: ExtendedSysState(int(m.landed_state)),
    "POSITION_TARGET_LOCAL_NED": lambda m: PositionTarget(
        int(m.coordinate_frame),
        int(m.type_mask),
        float(m.vx),
        float(m.vy),
        float(m.vz),
    ),
    "COMMAND_ACK": lambda m: CommandAck(int(m.command), int(m.result), int(m.progress)),
    "STATUSTEXT": lambda m: StatusText(int(m.severity), _text(m.text)),
}


def decode(msg: Any) -> VehicleMessage | None:
    """Return ``msg`` (a pymavlink message) as an operations message, or ``None``."""
    decoder = _DECODERS.get(msg.get_type())
    return None if decoder is None else decoder(msg)
