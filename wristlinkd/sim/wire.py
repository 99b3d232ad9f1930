"""The MAVLink numbers the emulated autopilots speak, by short names.

Aliases of pymavlink's ``ardupilotmega`` dialect (a superset of ``common``)
for what :mod:`wristlinkd.sim.emulator` and the firmware modules compare and
send: command results, STATUSTEXT severities, heartbeat flags and states,
landed states, SET_POSITION_TARGET_LOCAL_NED's type_mask bits and frames,
parameter types, and MAVLink's force code of ARM_DISARM.
"""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

__all__ = [
    "ACCEPTED",
    "ACC_BITS",
    "ACTIVE",
    "CRITICAL",
    "FAILED",
    "FLAG_ARMED",
    "FLAG_AUTO",
    "FLAG_CUSTOM",
    "FLAG_GUIDED",
    "FLAG_MANUAL",
    "FLAG_STABILIZE",
    "FORCE_ARM_DISARM",
    "FORCE_BIT",
    "FRAME_BODY_NED",
    "FRAME_BODY_OFFSET_NED",
    "FRAME_LOCAL_NED",
    "FRAME_LOCAL_OFFSET_NED",
    "INFO",
    "IN_AIR",
    "LANDING",
    "ON_GROUND",
    "PARAM_INT8",
    "PARAM_INT16",
    "PARAM_INT32",
    "PARAM_REAL32",
    "POS_BITS",
    "STANDBY",
    "STATE_CRITICAL",
    "TAKING_OFF",
    "TEMPORARILY_REJECTED",
    "UINT16_MAX",
    "UNSUPPORTED",
    "VEL_BITS",
    "WARNING",
    "YAW_BIT",
    "YAW_RATE_BIT",
    "Message",
]

#: A pymavlink message object (the library is untyped).
Message = Any

#: MAVLink's "no value" in a uint16 field (RC channels, cell voltages).
UINT16_MAX = 65535

# MAV_RESULT
ACCEPTED: int = mavlink.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED: int = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
UNSUPPORTED: int = mavlink.MAV_RESULT_UNSUPPORTED
FAILED: int = mavlink.MAV_RESULT_FAILED

# MAV_SEVERITY
CRITICAL: int = mavlink.MAV_SEVERITY_CRITICAL
WARNING: int = mavlink.MAV_SEVERITY_WARNING
INFO: int = mavlink.MAV_SEVERITY_INFO

# MAV_MODE_FLAG
FLAG_CUSTOM: int = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
FLAG_STABILIZE: int = mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
FLAG_GUIDED: int = mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
FLAG_AUTO: int = mavlink.MAV_MODE_FLAG_AUTO_ENABLED
FLAG_MANUAL: int = mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
FLAG_ARMED: int = mavlink.MAV_MODE_FLAG_SAFETY_ARMED

# MAV_STATE
STANDBY: int = mavlink.MAV_STATE_STANDBY
ACTIVE: int = mavlink.MAV_STATE_ACTIVE
STATE_CRITICAL: int = mavlink.MAV_STATE_CRITICAL

# MAV_LANDED_STATE
ON_GROUND: int = mavlink.MAV_LANDED_STATE_ON_GROUND
IN_AIR: int = mavlink.MAV_LANDED_STATE_IN_AIR
TAKING_OFF: int = mavlink.MAV_LANDED_STATE_TAKEOFF
LANDING: int = mavlink.MAV_LANDED_STATE_LANDING

# type_mask bits (POSITION_TARGET_TYPEMASK)
POS_BITS = 0b111
VEL_BITS = 0b111 << 3
ACC_BITS = 0b111 << 6
FORCE_BIT = 1 << 9
YAW_BIT = 1 << 10
YAW_RATE_BIT = 1 << 11

FRAME_LOCAL_NED: int = mavlink.MAV_FRAME_LOCAL_NED
FRAME_LOCAL_OFFSET_NED: int = mavlink.MAV_FRAME_LOCAL_OFFSET_NED
FRAME_BODY_NED: int = mavlink.MAV_FRAME_BODY_NED
FRAME_BODY_OFFSET_NED: int = mavlink.MAV_FRAME_BODY_OFFSET_NED

# MAV_PARAM_TYPE
PARAM_REAL32: int = mavlink.MAV_PARAM_TYPE_REAL32
PARAM_INT8: int = mavlink.MAV_PARAM_TYPE_INT8
PARAM_INT16: int = mavlink.MAV_PARAM_TYPE_INT16
PARAM_INT32: int = mavlink.MAV_PARAM_TYPE_INT32

#: MAV_CMD_COMPONENT_ARM_DISARM param2 that forces arming (past the pre-arm
#: checks) or disarming (in flight), as MAVLink defines it. ArduPilot has a
#: code of its own for forced arming (see :mod:`wristlinkd.sim.arducopter`).
FORCE_ARM_DISARM = 21196
