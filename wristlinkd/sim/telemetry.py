"""The telemetry an emulated autopilot sends, and when it is due, sans I/O.

The builders take an :class:`~wristlinkd.sim.physics.Observation` (what the
autopilot's estimator sees) and the few facts of the firmware they need, and
return pymavlink messages of the ``ardupilotmega`` dialect; they keep no
state. :class:`Streams` is the schedule: each message's default rate, what
SET_MESSAGE_INTERVAL made of it, and which are due at a time.
:class:`~wristlinkd.sim.emulator.EmulatedAutopilot` wires both together.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from wristlinkd.sim.physics import Observation
from wristlinkd.sim.wire import UINT16_MAX, Message

__all__ = [
    "PREARM",
    "Home",
    "Streams",
    "attitude",
    "autopilot_version",
    "battery_status",
    "extended_sys_state",
    "global_position",
    "global_position_int",
    "gps_raw_int",
    "heartbeat",
    "home_position",
    "local_position_ned",
    "sys_status",
    "vfr_hud",
]

#: Latitude and longitude in degrees, altitude AMSL in metres.
Home = tuple[float, float, float]

_EARTH_RADIUS_M = 6_378_137.0

# SYS_STATUS sensor bits we report.
_SENSORS = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink.MAV_SYS_STATUS_SENSOR_GPS
    | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mavlink.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mavlink.MAV_SYS_STATUS_AHRS
    | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
)
#: The pre-arm check's bit in SYS_STATUS.
PREARM: int = mavlink.MAV_SYS_STATUS_PREARM_CHECK


def heartbeat(
    autopilot_type: int, base_mode: int, custom_mode: int, system_status: int
) -> Message:
    """Return a quadrotor's HEARTBEAT."""
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_QUADROTOR,
        autopilot_type,
        base_mode,
        custom_mode,
        system_status,
        3,
    )


def sys_status(obs: Observation, prearm_present: int, prearm_healthy: bool) -> Message:
    """Return SYS_STATUS: all sensors healthy, the pre-arm bit as the firmware says."""
    health = _SENSORS | (PREARM if prearm_healthy else 0)
    return mavlink.MAVLink_sys_status_message(
        _SENSORS | prearm_present,
        _SENSORS | prearm_present,
        health,
        150,
        int(obs.voltage_v * 1000),
        int(min(32767.0, obs.current_a * 100)),
        round(obs.remaining * 100),
        0,
        0,
        0,
        0,
        0,
        0,
    )


def global_position(obs: Observation, home: Home) -> tuple[int, int, float]:
    """Return lat, lon (degE7) and altitude AMSL (m) of an observation."""
    lat0, lon0, alt0 = home
    lat = lat0 + math.degrees(obs.north_m / _EARTH_RADIUS_M)
    lon = lon0 + math.degrees(
        obs.east_m / (_EARTH_RADIUS_M * math.cos(math.radians(lat0)))
    )
    return round(lat * 1e7), round(lon * 1e7), alt0 - obs.down_m


def gps_raw_int(obs: Observation, home: Home, has_fix: bool) -> Message:
    """Return GPS_RAW_INT: a 3D fix, or no fix (position zeroed)."""
    lat, lon, alt = global_position(obs, home)
    fix = 3 if has_fix else 1
    cog = int(math.degrees(math.atan2(obs.v_east_m_s, obs.v_north_m_s)) % 360 * 100)
    speed = math.hypot(obs.v_north_m_s, obs.v_east_m_s)
    return mavlink.MAVLink_gps_raw_int_message(
        int(obs.time_s * 1e6),
        fix,
        lat if fix == 3 else 0,
        lon if fix == 3 else 0,
        int(alt * 1000) if fix == 3 else 0,
        80,
        120,
        int(speed * 100),
        cog,
        10 if fix == 3 else 0,
    )


def attitude(obs: Observation, time_boot_ms: int) -> Message:
    """Return ATTITUDE."""
    return mavlink.MAVLink_attitude_message(
        time_boot_ms,
        obs.roll_rad,
        obs.pitch_rad,
        obs.yaw_rad,
        obs.roll_rate_rad_s,
        obs.pitch_rate_rad_s,
        obs.yaw_rate_rad_s,
    )


def local_position_ned(obs: Observation, time_boot_ms: int) -> Message:
    """Return LOCAL_POSITION_NED."""
    return mavlink.MAVLink_local_position_ned_message(
        time_boot_ms,
        obs.north_m,
        obs.east_m,
        obs.down_m,
        obs.v_north_m_s,
        obs.v_east_m_s,
        obs.v_down_m_s,
    )


def global_position_int(obs: Observation, home: Home, time_boot_ms: int) -> Message:
    """Return GLOBAL_POSITION_INT."""
    lat, lon, alt = global_position(obs, home)
    return mavlink.MAVLink_global_position_int_message(
        time_boot_ms,
        lat,
        lon,
        round(alt * 1000),
        round(-obs.down_m * 1000),
        _int16(obs.v_north_m_s * 100),
        _int16(obs.v_east_m_s * 100),
        _int16(obs.v_down_m_s * 100),
        round(math.degrees(obs.yaw_rad) * 100) % 36000,
    )


def vfr_hud(obs: Observation, home: Home, armed: bool) -> Message:
    """Return VFR_HUD (throttle 0 disarmed, 10 on the ground, 35 flying)."""
    speed = math.hypot(obs.v_north_m_s, obs.v_east_m_s)
    heading = round(math.degrees(obs.yaw_rad)) % 360
    throttle = 0 if not armed else (10 if obs.on_ground else 35)
    _, _, alt = global_position(obs, home)
    return mavlink.MAVLink_vfr_hud_message(
        speed, speed, heading, throttle, alt, -obs.v_down_m_s
    )


def battery_status(obs: Observation, cells: int, used_mah: float) -> Message:
    """Return BATTERY_STATUS: a LiPo of ``cells`` equal cells."""
    per_cell = int(obs.voltage_v * 1000 / cells)
    voltages = [per_cell] * cells + [UINT16_MAX] * (10 - cells)
    return mavlink.MAVLink_battery_status_message(
        0,
        mavlink.MAV_BATTERY_FUNCTION_ALL,
        mavlink.MAV_BATTERY_TYPE_LIPO,
        _int16(2500),
        voltages,
        _int16(obs.current_a * 100),
        int(used_mah),
        -1,
        round(obs.remaining * 100),
    )


def home_position(home: Home) -> Message:
    """Return HOME_POSITION."""
    lat, lon, alt = home
    return mavlink.MAVLink_home_position_message(
        round(lat * 1e7),
        round(lon * 1e7),
        round(alt * 1000),
        0.0,
        0.0,
        0.0,
        [1.0, 0.0, 0.0, 0.0],
        0.0,
        0.0,
        0.0,
    )


def extended_sys_state(landed_state: int) -> Message:
    """Return EXTENDED_SYS_STATE (a multicopter: no VTOL state)."""
    return mavlink.MAVLink_extended_sys_state_message(
        mavlink.MAV_VTOL_STATE_UNDEFINED, landed_state
    )


def autopilot_version(version: int) -> Message:
    """Return AUTOPILOT_VERSION with the capabilities the simulator has."""
    caps = (
        mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
        | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    )
    return mavlink.MAVLink_autopilot_version_message(
        caps, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0
    )


@dataclass(slots=True)
class _Stream:
    interval_s: float | None
    default_s: float | None
    next_s: float = 0.0


class Streams:
    """Which telemetry messages are due when (simulated seconds)."""

    def __init__(self, rates_hz: Mapping[int, float | None], min_interval_s: float):
        """Start each message at its default rate (Hz; None: off)."""
        self._min_interval_s = min_interval_s
        self._streams: dict[int, _Stream] = {}
        for msg_id, hz in rates_hz.items():
            interval = None if hz is None else 1.0 / hz
            self._streams[msg_id] = _Stream(interval, interval)

    def __contains__(self, msg_id: object) -> bool:
        """Return whether ``msg_id`` is a stream."""
        return msg_id in self._streams

    def start(self, now: float) -> None:
        """Make every stream due at ``now`` (the first heartbeat at boot)."""
        for stream in self._streams.values():
            stream.next_s = now

    def set_interval(self, msg_id: int, interval_us: float, now: float) -> bool:
        """SET_MESSAGE_INTERVAL: < 0 off, 0 the default; False if not possible."""
        stream = self._streams.get(msg_id)
        if stream is None or not math.isfinite(interval_us):
            return False
        if interval_us < 0:
            stream.interval_s = None
        elif interval_us == 0:
            stream.interval_s = stream.default_s
        else:
            stream.interval_s = max(self._min_interval_s, interval_us / 1e6)
        stream.next_s = now
        return True

    def due(self, now: float) -> list[int]:
        """Return the messages due at ``now`` and schedule their next time."""
        out: list[int] = []
        for msg_id, stream in self._streams.items():
            interval = stream.interval_s
            if interval is None or now + 1e-9 < stream.next_s:
                continue
            stream.next_s += interval
            if stream.next_s <= now:
                stream.next_s = now + interval
            out.append(msg_id)
        return out


def _int16(value: float) -> int:
    return int(max(-32768, min(32767, round(value))))
