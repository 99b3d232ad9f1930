"""What the vehicle sends, decoded: the few MAVLink messages the operations read.

The vehicle link decodes bytes with pymavlink
(:func:`wristlinkd.adapters.vehicle.decode.decode`) into these; everything
downstream (the telemetry tracker, the operations) reads only these, so a
test writes them as literals. Units as on the wire unless the name says so.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "Attitude",
    "BatteryStatus",
    "CommandAck",
    "EkfStatus",
    "ExtendedSysState",
    "GlobalPosition",
    "Heartbeat",
    "HomePosition",
    "LocalPosition",
    "PositionTarget",
    "StatusText",
    "SysStatus",
    "VehicleMessage",
]


@dataclass(frozen=True, slots=True)
class Heartbeat:
    """HEARTBEAT: who it is, its mode, whether it is armed."""

    autopilot: int
    mav_type: int
    custom_mode: int
    armed: bool
    system_status: int


@dataclass(frozen=True, slots=True)
class SysStatus:
    """SYS_STATUS: sensor health bits (PX4's pre-arm bit), battery percent."""

    sensors_health: int
    battery_remaining: int


@dataclass(frozen=True, slots=True)
class BatteryStatus:
    """BATTERY_STATUS: battery percent (-1 unknown)."""

    battery_remaining: int


@dataclass(frozen=True, slots=True)
class EkfStatus:
    """EKF_STATUS_REPORT (ArduPilot): the estimator's flags."""

    flags: int


@dataclass(frozen=True, slots=True)
class Attitude:
    """ATTITUDE: the yaw."""

    yaw_rad: float


@dataclass(frozen=True, slots=True)
class LocalPosition:
    """LOCAL_POSITION_NED: position (m) and velocity (m/s), north-east-down."""

    x_m: float
    y_m: float
    z_m: float
    vx_m_s: float
    vy_m_s: float
    vz_m_s: float


@dataclass(frozen=True, slots=True)
class GlobalPosition:
    """GLOBAL_POSITION_INT: altitude AMSL and above home, in millimetres."""

    alt_mm: int
    relative_alt_mm: int


@dataclass(frozen=True, slots=True)
class HomePosition:
    """HOME_POSITION: home's altitude AMSL (mm) and local position (m)."""

    altitude_mm: int
    x_m: float
    y_m: float
    z_m: float


@dataclass(frozen=True, slots=True)
class ExtendedSysState:
    """EXTENDED_SYS_STATE: the landed state (0 undefined, 1 ground, 2 air...)."""

    landed_state: int


@dataclass(frozen=True, slots=True)
class PositionTarget:
    """POSITION_TARGET_LOCAL_NED: what the autopilot says it follows."""

    frame: int
    type_mask: int
    vx_m_s: float
    vy_m_s: float
    vz_m_s: float


@dataclass(frozen=True, slots=True)
class CommandAck:
    """COMMAND_ACK: a command's result (MAV_RESULT) and progress."""

    command: int
    result: int
    progress: int


@dataclass(frozen=True, slots=True)
class StatusText:
    """STATUSTEXT: the autopilot's words (severity 0 emergency .. 7 debug)."""

    severity: int
    text: str


VehicleMessage = (
    Heartbeat
    | SysStatus
    | BatteryStatus
    | EkfStatus
    | Attitude
    | LocalPosition
    | GlobalPosition
    | HomePosition
    | ExtendedSysState
    | PositionTarget
    | CommandAck
    | StatusText
)
