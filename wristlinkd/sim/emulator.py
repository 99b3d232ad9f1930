"""ArduCopter and PX4 as MAVLink behaviour, sans I/O.

An :class:`Autopilot` takes decoded MAVLink messages and the simulated time
(``receive(msg, now)``, ``advance(now)``), steps its :class:`Quadrotor`, and
queues the messages a real autopilot would send (``drain()``). It reads no
clock and opens no socket: the peer process (:mod:`wristlinkd.sim.peer`)
does that. Messages are pymavlink message objects of the ``ardupilotmega``
dialect (a superset of ``common``), which the peer packs with its codec.

What each flavour does, and where the figures come from
(FIRMWARE-NOTES.md, ArduPilot's ``GCS_MAVLink_Copter.cpp``,
``mode_guided.cpp``, ``mode_flip.cpp`` and PX4's commander/mavlink modules):

ArduCopter (:class:`ArduCopter`)
    heartbeat type 2, autopilot 3, custom_mode = mode number, base_mode
    STABILIZE|MANUAL_INPUT|CUSTOM (+GUIDED in position modes, +ARMED);
    DO_SET_MODE(1, mode) with GUIDED/LOITER/BRAKE refused ("requires
    position") until the EKF uses GPS (``EKF_STATUS_REPORT.flags`` 0xa7 ->
    0x33f after ``ready_delay_s``); arming refused before that ("Arm: Need
    Position Estimate"), in LAND/FLIP, or with the throttle up; NAV_TAKEOFF
    only armed and landed in GUIDED; SET_POSITION_TARGET_LOCAL_NED in frames
    1, 7, 8, 9 (8 and 9 alike), any ignore bit of a group ignores the group,
    an invalid combination or another frame stops and holds silently;
    POSITION_TARGET_LOCAL_NED echo (frame 1, mask 3079 for velocity, 3576
    for position); GUID_TIMEOUT zeroes a stale velocity and yaw rate and
    stays in GUIDED; FLIP only from ACRO/STABILIZE/ALT_HOLD, armed, flying,
    roll stick under 40 degrees (else "Mode change to FLIP failed: init
    failed"), 400 deg/s with FLIP_THR_INC/DEC, back to the previous mode when
    level; RC_CHANNELS_OVERRIDE from SYSID_MYGCS only, expiring after
    RC_OVERRIDE_TIME; ALT_HOLD climb rate from the throttle stick (SITL's idle
    throttle of 1000 descends at PILOT_SPEED_UP); LAND at LAND_SPEED below
    LAND_ALT_LOW; disarms by itself after landing (LAND: 2.6 s after
    touchdown as measured; elsewhere DISARM_DELAY with the throttle low).

PX4 (:class:`Px4`)
    heartbeat type 2, autopilot 12, custom_mode = main << 16 | sub << 24;
    mode changes always accepted disarmed; OFFBOARD armed needs a live
    setpoint stream; arming refused (result 1) until the pre-arm delay, in
    OFFBOARD without a stream, in manual modes without RC; setpoints in
    frames 1 and 8 (others refused with a STATUSTEXT); COM_OF_LOSS_T then
    "Failsafe activated" and COM_OBL_RC_ACT (0: POSCTL, which without RC
    descends at MPC_LAND_SPEED, lands and disarms); NAV_TAKEOFF to
    MIS_TAKEOFF_ALT (param7 is AMSL) then AUTO.LOITER; AUTO.LAND (MPC_LAND_*:
    interpolated between ALT1 and ALT2, MPC_LAND_CRWL below ALT3); disarm
    COM_DISARM_LAND after landing, COM_DISARM_PRFLT without take-off;
    SET_MESSAGE_INTERVAL refused for HEARTBEAT.

Both: COMMAND_ACK for every command (UNSUPPORTED for ones not simulated),
SET_MESSAGE_INTERVAL / REQUEST_MESSAGE, PARAM_* for the parameters above,
STATUSTEXT, and telemetry streams (HEARTBEAT, SYS_STATUS, GPS_RAW_INT,
ATTITUDE, LOCAL_POSITION_NED, GLOBAL_POSITION_INT, VFR_HUD,
BATTERY_STATUS, HOME_POSITION, EXTENDED_SYS_STATE, and for ArduCopter
EKF_STATUS_REPORT and POSITION_TARGET_LOCAL_NED).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from enum import IntEnum, StrEnum
from typing import Any, ClassVar

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from wristlinkd.sim.physics import (
    ARDUCOPTER_DYNAMICS,
    PX4_DYNAMICS,
    Demand,
    LandingProfile,
    LeanDemand,
    Observation,
    Quadrotor,
    RollDemand,
    TakeoffProfile,
    VelocityDemand,
    wrap_pi,
)

__all__ = [
    "ArduCopter",
    "Autopilot",
    "AutopilotSettings",
    "CopterMode",
    "Flavour",
    "Message",
    "Px4",
    "Px4Mode",
    "make_autopilot",
    "make_vehicle",
]

#: A pymavlink message object (the library is untyped).
Message = Any

_EARTH_RADIUS_M = 6_378_137.0
_UINT16_MAX = 65535

# MAV_RESULT
ACCEPTED: int = mavlink.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED: int = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
DENIED: int = mavlink.MAV_RESULT_DENIED
UNSUPPORTED: int = mavlink.MAV_RESULT_UNSUPPORTED
FAILED: int = mavlink.MAV_RESULT_FAILED

# MAV_SEVERITY
CRITICAL: int = mavlink.MAV_SEVERITY_CRITICAL
WARNING: int = mavlink.MAV_SEVERITY_WARNING
INFO: int = mavlink.MAV_SEVERITY_INFO

# MAV_MODE_FLAG
_CUSTOM: int = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
_STABILIZE: int = mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
_GUIDED: int = mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
_AUTO: int = mavlink.MAV_MODE_FLAG_AUTO_ENABLED
_MANUAL: int = mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
_ARMED: int = mavlink.MAV_MODE_FLAG_SAFETY_ARMED

# MAV_STATE
_STANDBY: int = mavlink.MAV_STATE_STANDBY
_ACTIVE: int = mavlink.MAV_STATE_ACTIVE
_STATE_CRITICAL: int = mavlink.MAV_STATE_CRITICAL

# MAV_LANDED_STATE
_ON_GROUND: int = mavlink.MAV_LANDED_STATE_ON_GROUND
_IN_AIR: int = mavlink.MAV_LANDED_STATE_IN_AIR
_TAKEOFF: int = mavlink.MAV_LANDED_STATE_TAKEOFF
_LANDING: int = mavlink.MAV_LANDED_STATE_LANDING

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
_PREARM: int = mavlink.MAV_SYS_STATUS_PREARM_CHECK

# type_mask bits (POSITION_TARGET_TYPEMASK)
_POS_BITS = 0b111
_VEL_BITS = 0b111 << 3
_ACC_BITS = 0b111 << 6
_FORCE_BIT = 1 << 9
_YAW_BIT = 1 << 10
_YAW_RATE_BIT = 1 << 11
#: ArduCopter's echo masks (GCS_MAVLINK_Copter::send_position_target_local_ned).
ECHO_MASK_VELOCITY = _POS_BITS | _YAW_BIT | _YAW_RATE_BIT  # 3079
ECHO_MASK_POSITION = _VEL_BITS | _ACC_BITS | _YAW_BIT | _YAW_RATE_BIT  # 3576

_FRAME_LOCAL_NED: int = mavlink.MAV_FRAME_LOCAL_NED
_FRAME_LOCAL_OFFSET_NED: int = mavlink.MAV_FRAME_LOCAL_OFFSET_NED
_FRAME_BODY_NED: int = mavlink.MAV_FRAME_BODY_NED
_FRAME_BODY_OFFSET_NED: int = mavlink.MAV_FRAME_BODY_OFFSET_NED

#: ArduPilot's magic numbers in MAV_CMD_COMPONENT_ARM_DISARM param2.
FORCE_ARM = 2989
FORCE_DISARM = 21196

_POSITION_GAIN_PER_S = 0.8
#: ArduCopter's vertical acceleration limit on a GUIDED velocity target.
_GUIDED_ACCEL_Z_M_S2 = 1.2
_YAW_GAIN_PER_S = 2.0
_PHYSICS_DT_S = 0.01


class Flavour(StrEnum):
    """Which flight stack the simulator impersonates."""

    ARDUPILOT = "ardupilot"
    PX4 = "px4"


class CopterMode(IntEnum):
    """ArduCopter flight modes the simulator implements (custom_mode values)."""

    STABILIZE = 0
    ACRO = 1
    ALT_HOLD = 2
    GUIDED = 4
    LOITER = 5
    LAND = 9
    FLIP = 14
    BRAKE = 17


class Px4Mode(IntEnum):
    """PX4 navigation states the simulator implements, as custom_mode values."""

    MANUAL = 1 << 16
    ALTCTL = 2 << 16
    POSCTL = 3 << 16
    AUTO_TAKEOFF = (4 << 16) | (2 << 24)
    AUTO_LOITER = (4 << 16) | (3 << 24)
    AUTO_LAND = (4 << 16) | (6 << 24)
    OFFBOARD = 6 << 16
    STABILIZED = 7 << 16

    @classmethod
    def from_main_sub(cls, main: int, sub: int) -> Px4Mode | None:
        """Return the mode of DO_SET_MODE's (main, sub), or None if not simulated."""
        value = main << 16
        if main == 4:
            value |= sub << 24
        try:
            return cls(value)
        except ValueError:
            return None


@dataclass(frozen=True, slots=True)
class AutopilotSettings:
    """What differs between simulated vehicles.

    Attributes:
        flavour: ArduPilot or PX4.
        system_id: the vehicle's MAVLink system id (component id is 1).
        boot_delay_s: silence after power-on before the first heartbeat
            (``None``: the flavour's measured value).
        ready_delay_s: ArduCopter: until the EKF uses GPS (GUIDED and arming
            refused before); PX4: until the pre-arm check passes (``None``:
            the flavour's measured value, 42 s and 8 s).
        home: latitude and longitude in degrees and altitude AMSL in metres
            (``None``: the SITL's default location).
        params: parameter overrides by name (``GUID_TIMEOUT``...).
    """

    flavour: Flavour
    system_id: int = 1
    boot_delay_s: float | None = None
    ready_delay_s: float | None = None
    home: tuple[float, float, float] | None = None
    params: Mapping[str, float] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class _Command:
    """COMMAND_LONG or COMMAND_INT, normalised (param5-7 as floats)."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    source_system: int
    source_component: int


@dataclass(slots=True)
class _Param:
    value: float
    type: int


@dataclass(slots=True)
class _Stream:
    interval_s: float | None
    default_s: float | None
    next_s: float = 0.0


def make_vehicle(flavour: Flavour, **kwargs: Any) -> Quadrotor:
    """Return a :class:`Quadrotor` with the flavour's dynamics.

    Keyword arguments go to :class:`Quadrotor` (``battery``, ``environment``).
    """
    dynamics = ARDUCOPTER_DYNAMICS if flavour is Flavour.ARDUPILOT else PX4_DYNAMICS
    return Quadrotor(dynamics, **kwargs)


def make_autopilot(
    settings: AutopilotSettings, vehicle: Quadrotor, now: float
) -> Autopilot:
    """Return the flavour's autopilot, powered on at ``now``."""
    cls: type[Autopilot] = ArduCopter if settings.flavour is Flavour.ARDUPILOT else Px4
    return cls(settings, vehicle, now)


class Autopilot:
    """The behaviour both flavours share; subclasses fill in the firmware."""

    FLAVOUR: ClassVar[Flavour]
    BOOT_DELAY_S: ClassVar[float]
    READY_DELAY_S: ClassVar[float]
    HOME: ClassVar[tuple[float, float, float]]
    AUTOPILOT_TYPE: ClassVar[int]
    #: Telemetry rates (Hz) before any SET_MESSAGE_INTERVAL; None: off.
    DEFAULT_RATES_HZ: ClassVar[Mapping[int, float | None]]
    PARAMS: ClassVar[Mapping[str, tuple[float, int]]]
    #: The result a refused command carries by default.
    REFUSAL: ClassVar[int]
    LAND_DETECT_S: ClassVar[float]

    def __init__(self, settings: AutopilotSettings, vehicle: Quadrotor, now: float):
        """Power on at ``now`` (simulated seconds): silent for the boot delay."""
        self.settings = settings
        self.vehicle = vehicle
        self.system_id = settings.system_id
        self.component_id = 1
        self.power_on_s = now
        self.boot_delay_s = (
            self.BOOT_DELAY_S
            if settings.boot_delay_s is None
            else settings.boot_delay_s
        )
        self.ready_delay_s = (
            self.READY_DELAY_S
            if settings.ready_delay_s is None
            else settings.ready_delay_s
        )
        self.home = settings.home or self.HOME
        self.params: dict[str, _Param] = {
            name: _Param(value, kind) for name, (value, kind) in self.PARAMS.items()
        }
        for name, value in settings.params.items():
            if name not in self.params:
                raise ValueError(f"unknown parameter {name!r} for {self.FLAVOUR}")
            self.params[name].value = float(value)
        self.booted = False
        self.reboot_requested = False
        self.armed = False
        self.armed_at_s = 0.0
        self.landed = True
        self.has_flown = False
        self._touchdown_s: float | None = None
        self.liftoff_s: float | None = None
        self._text_id = 0
        self._texts_sent: dict[str, float] = {}
        self._t = now
        self._outbox: list[Message] = []
        self._deny: int | None = None
        self._streams: dict[int, _Stream] = {}
        for msg_id, hz in self.DEFAULT_RATES_HZ.items():
            interval = None if hz is None else 1.0 / hz
            self._streams[msg_id] = _Stream(interval, interval)
        self._producers: dict[int, Callable[[Observation], Message | None]] = {
            mavlink.MAVLINK_MSG_ID_HEARTBEAT: self._heartbeat,
            mavlink.MAVLINK_MSG_ID_SYS_STATUS: self._sys_status,
            mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: self._gps_raw_int,
            mavlink.MAVLINK_MSG_ID_ATTITUDE: self._attitude,
            mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._local_position_ned,
            mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._global_position_int,
            mavlink.MAVLINK_MSG_ID_VFR_HUD: self._vfr_hud,
            mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: self._battery_status,
            mavlink.MAVLINK_MSG_ID_HOME_POSITION: self._home_position,
            mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._extended_sys_state,
        }
        self.stats = {"received": 0, "ignored": 0, "commands": 0, "setpoints": 0}

    # -- the public face ---------------------------------------------------

    @property
    def uptime_s(self) -> float:
        """Return the simulated seconds since power-on."""
        return self._t - self.power_on_s

    @property
    def time_boot_ms(self) -> int:
        """Return ``time_boot_ms`` as the autopilot stamps it (uint32)."""
        return int(self.uptime_s * 1000.0) & 0xFFFFFFFF

    @property
    def ready(self) -> bool:
        """Return whether the position estimate / pre-arm check is ready."""
        return self.uptime_s >= self.ready_delay_s

    @property
    def mode_name(self) -> str:
        """Return the present mode's name as the firmware spells it."""
        raise NotImplementedError

    def param(self, name: str) -> float:
        """Return a parameter's value."""
        return self.params[name].value

    def set_param(self, name: str, value: float) -> None:
        """Set a parameter (as PARAM_SET would).

        Raises:
            KeyError: no such parameter.
            ValueError: ``value`` is not finite.
        """
        if not math.isfinite(value):
            raise ValueError(f"{name} must be finite")
        self.params[name].value = float(value)

    def deny_next_command(self, result: int | None = None) -> None:
        """Refuse the next COMMAND_LONG/INT or SET_MODE with ``result``."""
        self._deny = self.REFUSAL if result is None else result

    def receive(self, msg: Message, now: float) -> None:
        """Handle one decoded message arriving at ``now``."""
        self.advance(now)
        if not self.booted:
            return
        self.stats["received"] += 1
        handler = self._handlers().get(msg.get_msgId())
        if handler is None:
            self.stats["ignored"] += 1
            return
        handler(msg, now)

    def advance(self, now: float) -> None:
        """Run the firmware and the physics up to ``now``; queue due telemetry."""
        if not self.booted:
            if now - self.power_on_s < self.boot_delay_s:
                return
            self.booted = True
            self._t = self.power_on_s + self.boot_delay_s
            for stream in self._streams.values():
                stream.next_s = self._t
            self._on_boot()
        dt = _PHYSICS_DT_S
        while self._t + dt <= now + 1e-9:
            self._t += dt
            demand = self._control(self._t) if self.armed else None
            self.vehicle.step(demand, dt)
            self._update_landed(self._t)
            self._timers(self._t)
            self._emit_due(self._t)

    def drain(self) -> list[Message]:
        """Return (and forget) the messages queued since the last call."""
        out, self._outbox = self._outbox, []
        return out

    def snapshot(self) -> dict[str, Any]:
        """Return the state as plain values (the control socket's ``status``)."""
        s = self.vehicle.state
        return {
            "autopilot": str(self.FLAVOUR),
            "booted": self.booted,
            "uptime_s": round(self.uptime_s, 3),
            "ready": self.ready,
            "mode": self.mode_name,
            "custom_mode": self.custom_mode,
            "armed": self.armed,
            "landed": self.landed,
            "north_m": round(s.north_m, 3),
            "east_m": round(s.east_m, 3),
            "down_m": round(s.down_m, 3),
            "height_m": round(s.height_m, 3),
            "v_north_m_s": round(s.v_north_m_s, 3),
            "v_east_m_s": round(s.v_east_m_s, 3),
            "v_down_m_s": round(s.v_down_m_s, 3),
            "roll_rad": round(s.roll_rad, 4),
            "yaw_rad": round(s.yaw_rad, 4),
            "battery_remaining": round(self.vehicle.remaining, 4),
            **self.stats,
        }

    # -- what the flavours provide -----------------------------------------

    @property
    def custom_mode(self) -> int:
        """Return the heartbeat's custom_mode."""
        raise NotImplementedError

    def _base_mode(self) -> int:
        raise NotImplementedError

    def _system_status(self) -> int:
        raise NotImplementedError

    def _control(self, now: float) -> Demand | None:
        """Return the physics demand for one step while armed."""
        raise NotImplementedError

    def _timers(self, now: float) -> None:
        """Run the firmware's time-based logic after each physics step."""

    def _on_boot(self) -> None:
        """Queue what the firmware says when it comes up."""

    def _flavour_command(self, cmd: _Command, now: float) -> int | None:
        """Handle a flavour-specific command; None if it is not one."""
        return None

    def _handle_setpoint(self, msg: Message, now: float) -> None:
        raise NotImplementedError

    def _handle_rc_override(self, msg: Message, now: float) -> None:
        """RC_CHANNELS_OVERRIDE (ignored unless the flavour implements it)."""

    def _handle_set_mode(self, msg: Message, now: float) -> None:
        raise NotImplementedError

    def _landed_state(self) -> int:
        return _ON_GROUND if self.landed else _IN_AIR

    def _prearm_healthy(self) -> bool:
        return self.ready

    def _encode_param(self, p: _Param) -> float:
        return p.value

    def _decode_param(self, p: _Param, wire: float) -> float:
        return wire

    # -- shared machinery --------------------------------------------------

    def _handlers(self) -> dict[int, Callable[[Message, float], None]]:
        return {
            mavlink.MAVLINK_MSG_ID_COMMAND_LONG: self._handle_command_long,
            mavlink.MAVLINK_MSG_ID_COMMAND_INT: self._handle_command_int,
            mavlink.MAVLINK_MSG_ID_SET_MODE: self._handle_set_mode,
            mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED: self._setpoint,
            mavlink.MAVLINK_MSG_ID_RC_CHANNELS_OVERRIDE: self._handle_rc_override,
            mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: self._handle_param_list,
            mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ: self._handle_param_read,
            mavlink.MAVLINK_MSG_ID_PARAM_SET: self._handle_param_set,
            mavlink.MAVLINK_MSG_ID_REQUEST_DATA_STREAM: self._handle_data_stream,
        }

    def _for_me(self, target_system: int, target_component: int) -> bool:
        return target_system in (0, self.system_id) and target_component in (
            0,
            self.component_id,
        )

    def _setpoint(self, msg: Message, now: float) -> None:
        if not self._for_me(msg.target_system, msg.target_component):
            self.stats["ignored"] += 1
            return
        self.stats["setpoints"] += 1
        self._handle_setpoint(msg, now)

    def _send(self, msg: Message) -> None:
        self._outbox.append(msg)

    def _text(self, severity: int, text: str) -> None:
        """Queue a STATUSTEXT; longer than 50 characters, in MAVLink 2 chunks.

        The same text is sent at most once a second (a setpoint stream in a
        refused frame would otherwise flood the link).
        """
        last = self._texts_sent.get(text)
        if last is not None and self._t - last < 1.0:
            return
        self._texts_sent[text] = self._t
        if len(self._texts_sent) > 64:
            self._texts_sent.clear()
        data = text.encode("ascii", errors="replace")
        if len(data) <= 50:
            self._send(mavlink.MAVLink_statustext_message(severity, data, 0, 0))
            return
        self._text_id = self._text_id % 65535 + 1
        chunks = [data[i : i + 50] for i in range(0, len(data), 50)]
        for seq, chunk in enumerate(chunks):
            self._send(
                mavlink.MAVLink_statustext_message(severity, chunk, self._text_id, seq)
            )

    def _ack(self, cmd: _Command, result: int) -> None:
        self._send(
            mavlink.MAVLink_command_ack_message(
                cmd.command, result, 0, 0, cmd.source_system, cmd.source_component
            )
        )

    def _handle_command_long(self, msg: Message, now: float) -> None:
        cmd = _Command(
            int(msg.command),
            (
                float(msg.param1),
                float(msg.param2),
                float(msg.param3),
                float(msg.param4),
                float(msg.param5),
                float(msg.param6),
                float(msg.param7),
            ),
            msg.get_srcSystem(),
            msg.get_srcComponent(),
        )
        self._dispatch(cmd, msg.target_system, msg.target_component, now)

    def _handle_command_int(self, msg: Message, now: float) -> None:
        cmd = _Command(
            int(msg.command),
            (
                float(msg.param1),
                float(msg.param2),
                float(msg.param3),
                float(msg.param4),
                msg.x / 1e7,
                msg.y / 1e7,
                float(msg.z),
            ),
            msg.get_srcSystem(),
            msg.get_srcComponent(),
        )
        self._dispatch(cmd, msg.target_system, msg.target_component, now)

    def _dispatch(
        self, cmd: _Command, target_system: int, target_component: int, now: float
    ) -> None:
        if not self._for_me(target_system, target_component):
            self.stats["ignored"] += 1
            return
        self.stats["commands"] += 1
        if self._deny is not None:
            result, self._deny = self._deny, None
            self._ack(cmd, result)
            return
        result = self._command(cmd, now)
        self._ack(cmd, result)

    def _command(self, cmd: _Command, now: float) -> int:
        p = cmd.params
        c = cmd.command
        flavour = self._flavour_command(cmd, now)
        if flavour is not None:
            return flavour
        if c == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._set_interval(int(p[0]), p[1])
        if c == mavlink.MAV_CMD_REQUEST_MESSAGE:
            return self._request_message(int(p[0]))
        if c == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._send(self._autopilot_version())
            return ACCEPTED
        if c == mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN:
            if int(p[0]) != 1:
                return UNSUPPORTED
            if self.armed:
                return self.REFUSAL
            self.reboot_requested = True
            return ACCEPTED
        return UNSUPPORTED

    def _set_interval(self, msg_id: int, interval_us: float) -> int:
        stream = self._streams.get(msg_id)
        if (
            stream is None
            or msg_id not in self._producers
            or not math.isfinite(interval_us)
        ):
            return FAILED
        if interval_us < 0:
            stream.interval_s = None
        elif interval_us == 0:
            stream.interval_s = stream.default_s
        else:
            stream.interval_s = max(_PHYSICS_DT_S, interval_us / 1e6)
        stream.next_s = self._t
        return ACCEPTED

    def _request_message(self, msg_id: int) -> int:
        producer = self._producers.get(msg_id)
        if producer is None:
            if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
                self._send(self._autopilot_version())
                return ACCEPTED
            return FAILED
        msg = producer(self.vehicle.observe())
        if msg is None:
            return FAILED
        self._send(msg)
        return ACCEPTED

    def _emit_due(self, now: float) -> None:
        obs: Observation | None = None
        for msg_id, stream in self._streams.items():
            interval = stream.interval_s
            if interval is None or now + 1e-9 < stream.next_s:
                continue
            stream.next_s += interval
            if stream.next_s <= now:
                stream.next_s = now + interval
            if obs is None:
                obs = self.vehicle.observe()
            msg = self._producers[msg_id](obs)
            if msg is not None:
                self._send(msg)

    def _update_landed(self, now: float) -> None:
        """The land detector: in the air at lift-off, landed a while after touchdown."""
        s = self.vehicle.state
        if not self.armed:
            self.landed = True
            self._touchdown_s = None
            return
        if not s.on_ground:
            if self.landed:
                self.has_flown = True
                self.liftoff_s = now
            self.landed = False
            self._touchdown_s = None
            return
        if self.landed:
            return
        if self._touchdown_s is None:
            self._touchdown_s = now
        if now - self._touchdown_s >= self.LAND_DETECT_S:
            self.landed = True

    def _arm_state(self, armed: bool, now: float) -> None:
        self.armed = armed
        if armed:
            self.armed_at_s = now
            self.has_flown = False
        self.landed = self.landed or not armed

    # -- params --------------------------------------------------------------

    def _param_value(self, name: str) -> Message:
        names = list(self.params)
        p = self.params[name]
        return mavlink.MAVLink_param_value_message(
            name.encode(), self._encode_param(p), p.type, len(names), names.index(name)
        )

    def _handle_param_list(self, msg: Message, now: float) -> None:
        if not self._for_me(msg.target_system, msg.target_component):
            return
        for name in self.params:
            self._send(self._param_value(name))

    def _handle_param_read(self, msg: Message, now: float) -> None:
        if not self._for_me(msg.target_system, msg.target_component):
            return
        names = list(self.params)
        name = _param_name(msg.param_id)
        if msg.param_index >= 0:
            if msg.param_index < len(names):
                self._send(self._param_value(names[msg.param_index]))
            return
        if name in self.params:
            self._send(self._param_value(name))

    def _handle_param_set(self, msg: Message, now: float) -> None:
        if not self._for_me(msg.target_system, msg.target_component):
            return
        name = _param_name(msg.param_id)
        p = self.params.get(name)
        if p is None:
            return
        value = self._decode_param(p, float(msg.param_value))
        if math.isfinite(value):
            p.value = value
        self._send(self._param_value(name))

    def _handle_data_stream(self, msg: Message, now: float) -> None:
        """REQUEST_DATA_STREAM: ArduPilot only (PX4 ignores it)."""

    # -- telemetry -----------------------------------------------------------

    def _heartbeat(self, obs: Observation) -> Message:
        return mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_QUADROTOR,
            self.AUTOPILOT_TYPE,
            self._base_mode(),
            self.custom_mode,
            self._system_status(),
            3,
        )

    def _sys_status(self, obs: Observation) -> Message:
        health = _SENSORS | (_PREARM if self._prearm_healthy() else 0)
        return mavlink.MAVLink_sys_status_message(
            _SENSORS | self._prearm_present(),
            _SENSORS | self._prearm_present(),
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

    def _prearm_present(self) -> int:
        return _PREARM

    def _has_fix(self) -> bool:
        return True

    def _gps_raw_int(self, obs: Observation) -> Message:
        lat, lon, alt = self._global(obs)
        fix = 3 if self._has_fix() else 1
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

    def _attitude(self, obs: Observation) -> Message:
        return mavlink.MAVLink_attitude_message(
            self.time_boot_ms,
            obs.roll_rad,
            obs.pitch_rad,
            obs.yaw_rad,
            obs.roll_rate_rad_s,
            obs.pitch_rate_rad_s,
            obs.yaw_rate_rad_s,
        )

    def _local_position_ned(self, obs: Observation) -> Message | None:
        return mavlink.MAVLink_local_position_ned_message(
            self.time_boot_ms,
            obs.north_m,
            obs.east_m,
            obs.down_m,
            obs.v_north_m_s,
            obs.v_east_m_s,
            obs.v_down_m_s,
        )

    def _global(self, obs: Observation) -> tuple[int, int, float]:
        """Return lat, lon (degE7) and altitude AMSL (m) of an observation."""
        lat0, lon0, alt0 = self.home
        lat = lat0 + math.degrees(obs.north_m / _EARTH_RADIUS_M)
        lon = lon0 + math.degrees(
            obs.east_m / (_EARTH_RADIUS_M * math.cos(math.radians(lat0)))
        )
        return round(lat * 1e7), round(lon * 1e7), alt0 - obs.down_m

    def _global_position_int(self, obs: Observation) -> Message | None:
        lat, lon, alt = self._global(obs)
        return mavlink.MAVLink_global_position_int_message(
            self.time_boot_ms,
            lat,
            lon,
            round(alt * 1000),
            round(-obs.down_m * 1000),
            _int16(obs.v_north_m_s * 100),
            _int16(obs.v_east_m_s * 100),
            _int16(obs.v_down_m_s * 100),
            round(math.degrees(obs.yaw_rad) * 100) % 36000,
        )

    def _vfr_hud(self, obs: Observation) -> Message:
        speed = math.hypot(obs.v_north_m_s, obs.v_east_m_s)
        heading = round(math.degrees(obs.yaw_rad)) % 360
        throttle = 0 if not self.armed else (10 if obs.on_ground else 35)
        _, _, alt = self._global(obs)
        return mavlink.MAVLink_vfr_hud_message(
            speed, speed, heading, throttle, alt, -obs.v_down_m_s
        )

    def _battery_status(self, obs: Observation) -> Message:
        cells = self.vehicle.battery.cells
        per_cell = int(obs.voltage_v * 1000 / cells)
        voltages = [per_cell] * cells + [_UINT16_MAX] * (10 - cells)
        return mavlink.MAVLink_battery_status_message(
            0,
            mavlink.MAV_BATTERY_FUNCTION_ALL,
            mavlink.MAV_BATTERY_TYPE_LIPO,
            _int16(2500),
            voltages,
            _int16(obs.current_a * 100),
            int(self.vehicle.state.used_mah),
            -1,
            round(obs.remaining * 100),
        )

    def _home_position(self, obs: Observation) -> Message:
        lat, lon, alt = self.home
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

    def _extended_sys_state(self, obs: Observation) -> Message:
        return mavlink.MAVLink_extended_sys_state_message(
            mavlink.MAV_VTOL_STATE_UNDEFINED, self._landed_state()
        )

    def _autopilot_version(self) -> Message:
        caps = (
            mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
            | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
        )
        return mavlink.MAVLink_autopilot_version_message(
            caps, self._version(), 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0
        )

    def _version(self) -> int:
        return 0

    # -- helpers the flavours share -----------------------------------------

    def _hold(self, north_m: float, east_m: float, down_m: float) -> VelocityDemand:
        """Return a demand that flies to (and holds) a local position."""
        s = self.vehicle.state
        k = _POSITION_GAIN_PER_S
        return VelocityDemand(
            k * (north_m - s.north_m),
            k * (east_m - s.east_m),
            k * (down_m - s.down_m),
            0.0,
        )

    def _stopping_point(self) -> tuple[float, float, float]:
        """Return where the vehicle can stop: ahead by its braking distance."""
        s = self.vehicle.state
        tau = self.vehicle.dynamics.brake_tau_s + self.vehicle.dynamics.velocity_lag_s
        return (
            s.north_m + s.v_north_m_s * tau,
            s.east_m + s.v_east_m_s * tau,
            min(0.0, s.down_m + s.v_down_m_s * self.vehicle.dynamics.climb_tau_s),
        )

    def _yaw_toward(self, yaw_rad: float) -> float:
        """Return the yaw rate that turns toward a heading."""
        limit = math.radians(90.0)
        error = wrap_pi(yaw_rad - self.vehicle.state.yaw_rad)
        return max(-limit, min(limit, _YAW_GAIN_PER_S * error))


# =============================================================================
# ArduCopter
# =============================================================================


class _Guided(StrEnum):
    IDLE = "idle"
    TAKEOFF = "takeoff"
    VELOCITY = "velocity"
    POSITION = "position"


class _FlipStage(StrEnum):
    START = "start"
    ROLL = "roll"
    RECOVER = "recover"
    ABANDON = "abandon"


_FLIP_RATE_RAD_S = math.radians(400.0)  # FLIP_ROTATION_RATE
_FLIP_THR_INC = 0.20
_FLIP_THR_DEC = 0.24
_FLIP_TIMEOUT_S = 2.5
_FLIP_RECOVERY_RAD = math.radians(5.0)
#: The attitude controller's roll acceleration limit while recovering.
_FLIP_ACCEL_RAD_S2 = math.radians(190.0)

_REAL32: int = mavlink.MAV_PARAM_TYPE_REAL32
_INT8: int = mavlink.MAV_PARAM_TYPE_INT8
_INT16: int = mavlink.MAV_PARAM_TYPE_INT16
_INT32: int = mavlink.MAV_PARAM_TYPE_INT32

#: The radio's idle input in SITL: sticks centred, throttle down.
_RC_IDLE = (1500, 1500, 1000, 1500, 1500, 1500, 1500, 1500)

_COPTER_NAMES = {
    CopterMode.STABILIZE: "STABILIZE",
    CopterMode.ACRO: "ACRO",
    CopterMode.ALT_HOLD: "ALT_HOLD",
    CopterMode.GUIDED: "GUIDED",
    CopterMode.LOITER: "LOITER",
    CopterMode.LAND: "LAND",
    CopterMode.FLIP: "FLIP",
    CopterMode.BRAKE: "BRAKE",
}
_NEEDS_POSITION = {CopterMode.GUIDED, CopterMode.LOITER, CopterMode.BRAKE}
_ARMABLE = {
    CopterMode.STABILIZE,
    CopterMode.ACRO,
    CopterMode.ALT_HOLD,
    CopterMode.GUIDED,
    CopterMode.LOITER,
}
_MANUAL_THROTTLE = {CopterMode.STABILIZE, CopterMode.ACRO}
_FLIP_FROM = {CopterMode.STABILIZE, CopterMode.ACRO, CopterMode.ALT_HOLD}
_POSITION_MODES = {CopterMode.GUIDED, CopterMode.LOITER, CopterMode.BRAKE}

_EKF_BEFORE_GPS = 0xA7
_EKF_USING_GPS = 0x33F


class ArduCopter(Autopilot):
    """ArduCopter 4.7 as the SITL behaves (FIRMWARE-NOTES.md)."""

    FLAVOUR = Flavour.ARDUPILOT
    BOOT_DELAY_S = 1.5
    READY_DELAY_S = 42.0
    HOME = (-35.363261, 149.165230, 584.0)  # SITL's CMAC
    AUTOPILOT_TYPE = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    REFUSAL = FAILED
    #: LAND: disarmed 2.6 s after touchdown (ArduCopter 4.7 SITL, measured by
    #: tests/firmware: landed after 2.1 s, disarmed 0.5 s later).
    LAND_DETECT_S = 2.6
    DEFAULT_RATES_HZ: ClassVar[Mapping[int, float | None]] = {
        mavlink.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
        mavlink.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
        mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0,
        mavlink.MAVLINK_MSG_ID_ATTITUDE: 4.0,
        mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 4.0,
        mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 4.0,
        mavlink.MAVLINK_MSG_ID_VFR_HUD: 2.0,
        mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
        mavlink.MAVLINK_MSG_ID_HOME_POSITION: None,
        mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
        mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT: 1.0,
        mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 4.0,
    }
    PARAMS: ClassVar[Mapping[str, tuple[float, int]]] = {
        "GUID_TIMEOUT": (3.0, _REAL32),
        "DISARM_DELAY": (10.0, _INT8),
        "LAND_SPEED": (50.0, _INT16),
        "LAND_ALT_LOW": (1000.0, _INT16),
        "WPNAV_SPEED_DN": (150.0, _REAL32),
        "WPNAV_SPEED_UP": (250.0, _REAL32),
        "PILOT_SPEED_UP": (250.0, _INT16),
        "PILOT_SPEED_DN": (0.0, _INT16),
        "THR_DZ": (100.0, _INT16),
        "ANGLE_MAX": (3000.0, _INT16),
        "RC_OVERRIDE_TIME": (3.0, _REAL32),
        "SYSID_MYGCS": (255.0, _INT16),
        "SYSID_THISMAV": (1.0, _INT16),
    }

    #: Take-off: a climb that decelerates onto the target (ArduCopter 4.7
    #: SITL, 2.5 m: up to 1.25 m/s, slowing from 1.3 m below at 0.6 m/s^2).
    TAKEOFF = TakeoffProfile(climb_m_s=1.25, decel_m_s2=0.6)

    def __init__(self, settings: AutopilotSettings, vehicle: Quadrotor, now: float):
        """Power on in STABILIZE, disarmed, EKF waiting for GPS."""
        super().__init__(settings, vehicle, now)
        self.params["SYSID_THISMAV"].value = float(settings.system_id)
        # 4.7 renamed SYSID_MYGCS to MAV_GCS_SYSID: both names, one value.
        self.params["MAV_GCS_SYSID"] = self.params["SYSID_MYGCS"]
        self._producers[mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT] = self._ekf_status
        self._producers[mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED] = (
            self._position_target
        )
        self.mode = CopterMode.STABILIZE
        self.guided = _Guided.IDLE
        self._holding = False
        self._target_vel = (0.0, 0.0, 0.0)
        self._shaped_down_m_s = 0.0
        self._shaped_at_s: float | None = None
        self._target_pos = (0.0, 0.0, 0.0)
        self._yaw_rate = 0.0
        self._yaw_target: float | None = None
        self._last_setpoint_s = -math.inf
        self._takeoff_height_m = 0.0
        self._rc_override: dict[int, tuple[int, float]] = {}
        self._thr_low_since_s: float | None = None
        self._flip_stage = _FlipStage.START
        self._flip_dir = 1.0
        self._flip_started_s = 0.0
        self._flip_from = CopterMode.ALT_HOLD

    # -- identity ------------------------------------------------------------

    @property
    def mode_name(self) -> str:
        """Return the mode as ArduCopter names it."""
        return _COPTER_NAMES[self.mode]

    @property
    def custom_mode(self) -> int:
        """Return the ArduCopter mode number."""
        return int(self.mode)

    def _base_mode(self) -> int:
        base = _STABILIZE | _MANUAL | _CUSTOM
        if self.mode in _POSITION_MODES:
            base |= _GUIDED
        if self.armed:
            base |= _ARMED
        return base

    def _system_status(self) -> int:
        return _STANDBY if self.landed else _ACTIVE

    def _version(self) -> int:
        return (4 << 24) | (7 << 16) | (0 << 8)  # 4.7.0, type "dev"

    def _on_boot(self) -> None:
        self._text(INFO, "ArduCopter V4.7.0-dev (wristlinkd sim)")
        self._text(INFO, "Frame: QUAD/PLUS")

    def _landed_state(self) -> int:
        if self.landed:
            return _ON_GROUND
        if self.mode == CopterMode.LAND:
            return _LANDING
        if self.mode == CopterMode.GUIDED and self.guided is _Guided.TAKEOFF:
            return _TAKEOFF
        return _IN_AIR

    def _prearm_healthy(self) -> bool:
        # As measured: the SYS_STATUS pre-arm bit flickers healthy well before
        # arming is allowed, so it is no readiness signal.
        flicker = 0.57 * self.ready_delay_s
        return self.ready or flicker <= self.uptime_s < flicker + 1.0

    def _has_fix(self) -> bool:
        return self.uptime_s >= min(10.0, self.ready_delay_s)

    # -- telemetry only ArduPilot sends ---------------------------------------

    def _ekf_status(self, obs: Observation) -> Message:
        flags = _EKF_USING_GPS if self.ready else _EKF_BEFORE_GPS
        return mavlink.MAVLink_ekf_status_report_message(
            flags, 0.02, 0.03, 0.02, 0.01, 0.0, 0.0
        )

    def _position_target(self, obs: Observation) -> Message | None:
        if self.mode != CopterMode.GUIDED:
            return None
        if self.guided is _Guided.VELOCITY:
            mask = ECHO_MASK_VELOCITY
            pos = (0.0, 0.0, 0.0)
            vel = self._effective_velocity(self._t)
        else:
            mask = ECHO_MASK_POSITION
            pos = self._target_pos
            vel = (0.0, 0.0, 0.0)
        return mavlink.MAVLink_position_target_local_ned_message(
            self.time_boot_ms,
            _FRAME_LOCAL_NED,
            mask,
            *pos,
            *vel,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
        )

    def _local_position_ned(self, obs: Observation) -> Message | None:
        # Only with a position estimate (AHRS relative position).
        return super()._local_position_ned(obs) if self.ready else None

    def _global_position_int(self, obs: Observation) -> Message | None:
        msg = super()._global_position_int(obs)
        if msg is not None and not self.ready:
            msg.lat = msg.lon = 0
        return msg

    # -- RC --------------------------------------------------------------------

    def rc(self, channel: int) -> int:
        """Return the effective PWM of an RC channel (1-based): override or radio."""
        timeout = self.param("RC_OVERRIDE_TIME")
        held = self._rc_override.get(channel)
        if held is not None and timeout != 0:
            value, since = held
            if timeout < 0 or self._t - since < timeout:
                return value
        return _RC_IDLE[channel - 1] if channel <= len(_RC_IDLE) else 0

    def _handle_rc_override(self, msg: Message, now: float) -> None:
        if msg.get_srcSystem() != int(self.param("SYSID_MYGCS")):
            self.stats["ignored"] += 1
            return
        if not self._for_me(msg.target_system, msg.target_component):
            return
        for ch in range(1, 19):
            value = getattr(msg, f"chan{ch}_raw", _UINT16_MAX)
            if ch <= 8:
                if value == _UINT16_MAX:
                    continue
                if value == 0:
                    self._rc_override.pop(ch, None)
                    continue
            else:
                if value in (0, _UINT16_MAX):
                    continue
                if value == _UINT16_MAX - 1:
                    self._rc_override.pop(ch, None)
                    continue
            self._rc_override[ch] = (int(value), now)

    def _stick(self, channel: int) -> float:
        """Return a centred stick in -1..1 after the 20 us dead zone."""
        offset = self.rc(channel) - 1500
        dz = 20
        if abs(offset) <= dz:
            return 0.0
        span = 500 - dz
        value = (offset - math.copysign(dz, offset)) / span
        return max(-1.0, min(1.0, value))

    def _throttle_in(self) -> float:
        """Return the throttle stick as ArduPilot's control_in, 0..1000."""
        return max(0.0, min(1000.0, float(self.rc(3) - 1000)))

    def _throttle_zero(self) -> bool:
        return self._throttle_in() <= 30.0

    def _pilot_climb_m_s(self) -> float:
        """Return get_pilot_desired_climb_rate (m/s, up positive)."""
        thr = self._throttle_in()
        mid = 500.0
        dz = self.param("THR_DZ")
        up = self.param("PILOT_SPEED_UP") / 100.0
        down = self.param("PILOT_SPEED_DN") / 100.0 or up
        if thr < mid - dz:
            return down * (thr - (mid - dz)) / (mid - dz)
        if thr > mid + dz:
            return up * (thr - (mid + dz)) / (1000.0 - (mid + dz))
        return 0.0

    def _pilot_throttle(self) -> float:
        """Return get_pilot_desired_throttle: mid stick is the hover throttle."""
        thr = self._throttle_in() / 1000.0
        hover = self.vehicle.dynamics.hover_throttle
        if thr <= 0.5:
            return thr / 0.5 * hover
        return hover + (thr - 0.5) / 0.5 * (1.0 - hover)

    def _pilot_lean(self) -> tuple[float, float, float]:
        """Return (roll, pitch, yaw rate) the sticks ask for."""
        angle_max = math.radians(self.param("ANGLE_MAX") / 100.0)
        yaw_rate = math.radians(202.5) * self._stick(4)
        return angle_max * self._stick(1), angle_max * self._stick(2), yaw_rate

    # -- commands --------------------------------------------------------------

    def _flavour_command(self, cmd: _Command, now: float) -> int | None:
        p = cmd.params
        c = cmd.command
        if c == mavlink.MAV_CMD_DO_SET_MODE:
            if not int(p[0]) & _CUSTOM:
                return UNSUPPORTED
            return ACCEPTED if self.set_mode(int(p[1]), now) else FAILED
        if c == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            return self._arm_disarm(p[0], p[1], now)
        if c == mavlink.MAV_CMD_NAV_TAKEOFF:
            return self._takeoff(p[6], p[2], now)
        if c == mavlink.MAV_CMD_NAV_LAND:
            return ACCEPTED if self.set_mode(CopterMode.LAND, now) else FAILED
        return None

    def _handle_set_mode(self, msg: Message, now: float) -> None:
        """SET_MODE: ArduPilot acks it with command = the message id (11)."""
        if msg.target_system != self.system_id:
            return
        cmd = _Command(
            mavlink.MAVLINK_MSG_ID_SET_MODE,
            (0.0,) * 7,
            msg.get_srcSystem(),
            msg.get_srcComponent(),
        )
        if self._deny is not None:
            result, self._deny = self._deny, None
        elif not msg.base_mode & _CUSTOM:
            result = UNSUPPORTED
        else:
            result = ACCEPTED if self.set_mode(int(msg.custom_mode), now) else FAILED
        self._ack(cmd, result)

    def set_mode(self, number: int, now: float) -> bool:
        """Change mode as Copter::set_mode does; say why on refusal."""
        if number == self.mode:
            return True
        try:
            mode = CopterMode(number)
        except ValueError:
            self._text(WARNING, f"No such mode {number}")
            return False
        name = _COPTER_NAMES[mode]
        if mode in _NEEDS_POSITION and not self.ready:
            self._text(WARNING, f"Mode change to {name} failed: requires position")
            return False
        if mode == CopterMode.FLIP and not self._flip_init(now):
            self._text(WARNING, f"Mode change to {name} failed: init failed")
            return False
        self._enter(mode, now)
        return True

    def _enter(self, mode: CopterMode, now: float) -> None:
        self.mode = mode
        if mode == CopterMode.GUIDED:
            self._guided_hold()
        elif mode == CopterMode.BRAKE:
            self._target_pos = self._stopping_point()

    def _guided_hold(self) -> None:
        """ModeGuided::init(true): hold at the stopping point (idle when landed)."""
        self._yaw_rate = 0.0
        self._yaw_target = None
        if self.landed:
            self.guided = _Guided.IDLE
            s = self.vehicle.state
            self._target_pos = (s.north_m, s.east_m, s.down_m)
            return
        if self.guided is _Guided.POSITION and self._holding:
            return  # already stopping: a repeated stop keeps the same point
        self.guided = _Guided.POSITION
        self._holding = True
        self._target_pos = self._stopping_point()

    def _arm_disarm(self, param1: float, param2: float, now: float) -> int:
        if param1 == 1.0:
            if self.armed:
                return ACCEPTED
            if param2 != FORCE_ARM:  # a float: MAVSDK sends NaN
                reason = self._arm_refusal()
                if reason is not None:
                    self._text(CRITICAL, reason)
                    return FAILED
            self._arm_state(True, now)
            self._thr_low_since_s = now
            if self.mode == CopterMode.GUIDED:
                self._guided_hold()
            return ACCEPTED
        if param1 == 0.0:
            if not self.armed:
                return ACCEPTED
            if param2 != FORCE_DISARM and not self.landed:
                return FAILED
            self._disarm()
            return ACCEPTED
        return UNSUPPORTED

    def _arm_refusal(self) -> str | None:
        if not self.ready:
            return "Arm: Need Position Estimate"
        if self.mode not in _ARMABLE:
            return "Arm: Mode not armable"
        if self.mode in _MANUAL_THROTTLE and not self._throttle_zero():
            return "Arm: Throttle too high"
        if self.mode not in _MANUAL_THROTTLE and self._pilot_climb_m_s() > 0.0:
            return "Arm: Throttle too high"
        return None

    def _disarm(self) -> None:
        self._arm_state(False, self._t)
        if self.mode == CopterMode.GUIDED:
            self.guided = _Guided.IDLE

    def _takeoff(self, height_m: float, param3: float, now: float) -> int:
        """MAV_CMD_NAV_TAKEOFF: param7 metres above home (do_user_takeoff)."""
        if not math.isfinite(height_m):
            return FAILED
        if not self.armed or not self.landed or self.mode != CopterMode.GUIDED:
            return FAILED
        if height_m <= self.vehicle.state.height_m:
            return FAILED
        s = self.vehicle.state
        self.guided = _Guided.TAKEOFF
        self._holding = False
        self._takeoff_height_m = height_m
        self._target_pos = (s.north_m, s.east_m, -height_m)
        self._yaw_rate = 0.0
        self._yaw_target = None
        return ACCEPTED

    # -- setpoints --------------------------------------------------------------

    def _handle_setpoint(self, msg: Message, now: float) -> None:
        """GCS_MAVLINK_Copter::handle_message_set_position_target_local_ned."""
        if self.mode != CopterMode.GUIDED:
            self.stats["ignored"] += 1
            return
        frame = msg.coordinate_frame
        if frame not in (
            _FRAME_LOCAL_NED,
            _FRAME_LOCAL_OFFSET_NED,
            _FRAME_BODY_NED,
            _FRAME_BODY_OFFSET_NED,
        ):
            self._guided_hold()
            return
        mask = msg.type_mask
        pos_ignore = bool(mask & _POS_BITS)
        vel_ignore = bool(mask & _VEL_BITS)
        acc_ignore = bool(mask & _ACC_BITS)
        yaw_ignore = bool(mask & _YAW_BIT)
        yaw_rate_ignore = bool(mask & _YAW_RATE_BIT)
        if mask & _FORCE_BIT and not acc_ignore:
            self._guided_hold()
            return
        body = frame in (_FRAME_BODY_NED, _FRAME_BODY_OFFSET_NED)
        s = self.vehicle.state
        yaw = s.yaw_rad
        pos = (0.0, 0.0, 0.0)
        if not pos_ignore:
            x, y, z = float(msg.x), float(msg.y), float(msg.z)
            if not all(map(math.isfinite, (x, y, z))):
                self._guided_hold()
                return
            if body:
                x, y = _rotate(x, y, yaw)
            if frame != _FRAME_LOCAL_NED:
                x, y, z = x + s.north_m, y + s.east_m, z + s.down_m
            pos = (x, y, z)
        vel = (0.0, 0.0, 0.0)
        if not vel_ignore:
            vx, vy, vz = float(msg.vx), float(msg.vy), float(msg.vz)
            if not all(math.isfinite(v) and abs(v) <= 1000.0 for v in (vx, vy, vz)):
                self._guided_hold()
                return
            if body:
                vx, vy = _rotate(vx, vy, yaw)
            vel = (vx, vy, vz)
        if not pos_ignore and not vel_ignore:
            self._set_position(pos, now)
        elif pos_ignore and not vel_ignore:
            self._set_velocity(vel, now)
        elif pos_ignore and vel_ignore and not acc_ignore:
            # Acceleration targets are accepted but flown as "no change".
            self._set_velocity(self._effective_velocity(now), now)
        elif not pos_ignore and vel_ignore and acc_ignore:
            self._set_position(pos, now)
        else:
            self._guided_hold()
            return
        yaw_value = float(msg.yaw)
        rate_value = float(msg.yaw_rate)
        self._yaw_target = None
        self._yaw_rate = 0.0
        if not yaw_ignore and math.isfinite(yaw_value):
            self._yaw_target = wrap_pi(yaw_value + (yaw if body else 0.0))
        elif not yaw_rate_ignore and math.isfinite(rate_value):
            self._yaw_rate = rate_value

    def _set_velocity(self, vel: tuple[float, float, float], now: float) -> None:
        self._holding = False
        self.guided = _Guided.VELOCITY
        self._target_vel = vel
        self._last_setpoint_s = now

    def _set_position(self, pos: tuple[float, float, float], now: float) -> None:
        self._holding = False
        self.guided = _Guided.POSITION
        self._target_pos = (pos[0], pos[1], min(0.0, pos[2]))
        self._last_setpoint_s = now

    def _timed_out(self, now: float) -> bool:
        return now - self._last_setpoint_s > self.param("GUID_TIMEOUT")

    def _effective_velocity(self, now: float) -> tuple[float, float, float]:
        if self._timed_out(now):
            return (0.0, 0.0, 0.0)
        return self._target_vel

    # -- the control loop --------------------------------------------------------

    def _control(self, now: float) -> Demand | None:
        mode = self.mode
        s = self.vehicle.state
        if mode == CopterMode.GUIDED:
            return self._guided_demand(now)
        if mode in (CopterMode.ALT_HOLD, CopterMode.STABILIZE, CopterMode.ACRO):
            roll, pitch, yaw_rate = self._pilot_lean()
            if mode == CopterMode.ALT_HOLD:
                return LeanDemand(roll, pitch, yaw_rate, -self._pilot_climb_m_s())
            return LeanDemand(roll, pitch, yaw_rate, throttle=self._pilot_throttle())
        if mode == CopterMode.LOITER:
            speed = 12.5
            fwd = -self._stick(2) * speed
            right = self._stick(1) * speed
            vn, ve = _rotate(fwd, right, s.yaw_rad)
            yaw_rate = math.radians(202.5) * self._stick(4)
            return VelocityDemand(vn, ve, -self._pilot_climb_m_s(), yaw_rate)
        if mode == CopterMode.LAND:
            if self.landed:
                return VelocityDemand(0.0, 0.0, 0.0, 0.0)
            return VelocityDemand(
                0.0, 0.0, self._land_profile().descent_rate_m_s(s.height_m)
            )
        if mode == CopterMode.BRAKE:
            return self._hold(*self._target_pos)
        return self._flip_demand(now)

    def _land_profile(self) -> LandingProfile:
        low = self.param("LAND_ALT_LOW") / 100.0
        return LandingProfile(
            slow_m_s=self.param("LAND_SPEED") / 100.0,
            fast_m_s=self.param("WPNAV_SPEED_DN") / 100.0,
            slow_below_m=low,
            fast_above_m=low,
        )

    def _guided_yaw_rate(self) -> float:
        if self._yaw_target is not None:
            return self._yaw_toward(self._yaw_target)
        return self._yaw_rate

    def _guided_demand(self, now: float) -> Demand:
        s = self.vehicle.state
        if self.guided is _Guided.TAKEOFF:
            n, e, _ = self._target_pos
            climb = self.TAKEOFF.climb_rate_m_s(s.height_m, self._takeoff_height_m)
            if self._takeoff_height_m - s.height_m < 0.05 and not self.landed:
                self.guided = _Guided.POSITION
                self._target_pos = (n, e, -self._takeoff_height_m)
            hold = self._hold(n, e, s.down_m)
            return VelocityDemand(hold.north_m_s, hold.east_m_s, -climb, 0.0)
        if self.landed:
            return VelocityDemand(0.0, 0.0, 0.0, 0.0)
        if self.guided is _Guided.VELOCITY:
            if self._timed_out(now):
                # GUID_TIMEOUT: velocity and yaw rate zeroed; stays in GUIDED.
                self._yaw_rate = 0.0
                return VelocityDemand(0.0, 0.0, self._shaped_down(0.0, now), 0.0)
            vn, ve, vd = self._target_vel
            return VelocityDemand(
                vn, ve, self._shaped_down(vd, now), self._guided_yaw_rate()
            )
        self._shaped_at_s = None
        n, e, d = self._target_pos
        hold = self._hold(n, e, d)
        return VelocityDemand(
            hold.north_m_s, hold.east_m_s, hold.down_m_s, self._guided_yaw_rate()
        )

    def _shaped_down(self, down_m_s: float, now: float) -> float:
        """Return the climb-rate target slewed at GUIDED_ACCEL_Z_M_S2.

        ArduCopter shapes a velocity target with its vertical acceleration
        limit before the controller flies it: 1 m/s up for 3 s gains 2.27 m,
        a zero setpoint then 0.72 m more, and a climb slowing onto a height
        does not overshoot (measured on ArduCopter 4.7 SITL by
        tests/firmware; 1.2 m/s^2 reproduces both).
        """
        if self._shaped_at_s is None:
            self._shaped_down_m_s = self.vehicle.state.v_down_m_s
            self._shaped_at_s = now
        step = _GUIDED_ACCEL_Z_M_S2 * max(0.0, now - self._shaped_at_s)
        self._shaped_at_s = now
        current = self._shaped_down_m_s
        self._shaped_down_m_s = max(current - step, min(current + step, down_m_s))
        return self._shaped_down_m_s

    # -- FLIP (mode_flip.cpp) --------------------------------------------------

    def _flip_init(self, now: float) -> bool:
        if self.mode not in _FLIP_FROM:
            return False
        if (
            self.mode in (CopterMode.ACRO, CopterMode.STABILIZE)
            and self._throttle_zero()
        ):
            return False
        if abs(self._stick(1)) * 4500 >= 4000:
            return False
        if not self.armed or self.landed:
            return False
        self._flip_from = self.mode
        self._flip_stage = _FlipStage.START
        self._flip_started_s = now
        self._flip_dir = 1.0 if self._stick(1) >= 0.0 else -1.0
        return True

    def _flip_demand(self, now: float) -> Demand:
        roll = self.vehicle.state.roll_rad
        if (
            not self.armed
            or abs(self._stick(1)) * 4500 >= 4000
            or now - self._flip_started_s > _FLIP_TIMEOUT_S
        ):
            self._flip_stage = _FlipStage.ABANDON
        throttle = self._pilot_throttle()
        angle = roll * self._flip_dir
        rate = _FLIP_RATE_RAD_S * self._flip_dir
        stage = self._flip_stage
        if stage is _FlipStage.START:
            if angle >= math.radians(45.0):
                self._flip_stage = _FlipStage.ROLL
            return RollDemand(throttle + _FLIP_THR_INC, roll_rate_rad_s=rate)
        if stage is _FlipStage.ROLL:
            if math.radians(-90.0) < angle < math.radians(45.0):
                self._flip_stage = _FlipStage.RECOVER
            return RollDemand(max(throttle - _FLIP_THR_DEC, 0.0), roll_rate_rad_s=rate)
        if stage is _FlipStage.RECOVER and abs(roll) > _FLIP_RECOVERY_RAD:
            return RollDemand(
                throttle + _FLIP_THR_INC,
                roll_rad=0.0,
                max_rate_rad_s=_FLIP_RATE_RAD_S,
                max_accel_rad_s2=_FLIP_ACCEL_RAD_S2,
            )
        # Recovered (or abandoned): back to the mode the flip started from.
        self.mode = self._flip_from
        return self._control(now) or LeanDemand(0.0, 0.0, 0.0)

    # -- timers ------------------------------------------------------------------

    def _timers(self, now: float) -> None:
        if not self.armed:
            return
        if self.mode == CopterMode.LAND:
            if self.landed:
                self._disarm()
            return
        # Copter::auto_disarm_check: landed with the throttle low for DISARM_DELAY.
        delay = self.param("DISARM_DELAY")
        thr_low = self._throttle_zero()
        if not (self.landed and thr_low) or delay <= 0:
            self._thr_low_since_s = now
            return
        if self._thr_low_since_s is None:
            self._thr_low_since_s = now
        if now - self._thr_low_since_s >= delay:
            self._disarm()

    def _handle_data_stream(self, msg: Message, now: float) -> None:
        """REQUEST_DATA_STREAM: set a stream group's rate (0 stops it)."""
        if not self._for_me(msg.target_system, msg.target_component):
            return
        groups = {
            mavlink.MAV_DATA_STREAM_EXTENDED_STATUS: (
                mavlink.MAVLINK_MSG_ID_SYS_STATUS,
                mavlink.MAVLINK_MSG_ID_GPS_RAW_INT,
                mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED,
            ),
            mavlink.MAV_DATA_STREAM_POSITION: (
                mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
            ),
            mavlink.MAV_DATA_STREAM_EXTRA1: (mavlink.MAVLINK_MSG_ID_ATTITUDE,),
            mavlink.MAV_DATA_STREAM_EXTRA2: (mavlink.MAVLINK_MSG_ID_VFR_HUD,),
            mavlink.MAV_DATA_STREAM_EXTRA3: (
                mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT,
                mavlink.MAVLINK_MSG_ID_BATTERY_STATUS,
            ),
        }
        if msg.req_stream_id == mavlink.MAV_DATA_STREAM_ALL:
            ids = tuple(i for group in groups.values() for i in group)
        else:
            ids = groups.get(msg.req_stream_id, ())
        rate = msg.req_message_rate if msg.start_stop else 0
        for msg_id in ids:
            self._set_interval(msg_id, 1e6 / rate if rate > 0 else -1)


# =============================================================================
# PX4
# =============================================================================

_PX4_NAMES = {
    Px4Mode.MANUAL: "MANUAL",
    Px4Mode.ALTCTL: "ALTCTL",
    Px4Mode.POSCTL: "POSCTL",
    Px4Mode.AUTO_TAKEOFF: "AUTO.TAKEOFF",
    Px4Mode.AUTO_LOITER: "AUTO.LOITER",
    Px4Mode.AUTO_LAND: "AUTO.LAND",
    Px4Mode.OFFBOARD: "OFFBOARD",
    Px4Mode.STABILIZED: "STABILIZED",
}
_PX4_MANUAL = {Px4Mode.MANUAL, Px4Mode.ALTCTL, Px4Mode.POSCTL, Px4Mode.STABILIZED}
_PX4_AUTO = {Px4Mode.AUTO_TAKEOFF, Px4Mode.AUTO_LOITER, Px4Mode.AUTO_LAND}
#: After "Failsafe activated": PX4 notices the loss this long after COM_OF_LOSS_T.
_PX4_FAILSAFE_LATENCY_S = 0.06
#: After an offboard-loss failsafe, setpoints this long bring OFFBOARD back.
_PX4_RESTORE_S = 0.3
_NAN = float("nan")


@dataclass(slots=True)
class _Px4Setpoint:
    """An offboard setpoint: NaN marks what the type_mask ignores."""

    x: float = _NAN
    y: float = _NAN
    z: float = _NAN
    vx: float = _NAN
    vy: float = _NAN
    vz: float = _NAN
    yaw: float = _NAN
    yaw_rate: float = _NAN


class Px4(Autopilot):
    """PX4 1.14 with the SIH quadrotor (FIRMWARE-NOTES.md)."""

    FLAVOUR = Flavour.PX4
    BOOT_DELAY_S = 1.35
    READY_DELAY_S = 8.0
    HOME = (47.397742, 8.545594, 488.0)  # PX4's default (Zurich)
    AUTOPILOT_TYPE = mavlink.MAV_AUTOPILOT_PX4
    REFUSAL = TEMPORARILY_REJECTED
    #: Touchdown to landed: LNDMC_TRIG_TIME (1 s) through the detector's
    #: three stages once they hold, which at the crawl's touchdown takes a
    #: while (PX4 SIH in tests/firmware: 1.7-2.6 s; landed to disarmed is
    #: COM_DISARM_LAND).
    LAND_DETECT_S = 2.0
    DEFAULT_RATES_HZ: ClassVar[Mapping[int, float | None]] = {
        mavlink.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
        mavlink.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
        mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0,
        mavlink.MAVLINK_MSG_ID_ATTITUDE: 10.0,
        mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0,
        mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
        mavlink.MAVLINK_MSG_ID_VFR_HUD: 4.0,
        mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
        mavlink.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
        mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    }
    PARAMS: ClassVar[Mapping[str, tuple[float, int]]] = {
        "COM_OF_LOSS_T": (1.0, _REAL32),
        "COM_OBL_RC_ACT": (0.0, _INT32),
        "COM_DISARM_LAND": (2.0, _REAL32),
        "COM_DISARM_PRFLT": (10.0, _REAL32),
        "MIS_TAKEOFF_ALT": (2.5, _REAL32),
        "NAV_MC_ALT_RAD": (0.8, _REAL32),
        "MPC_TKO_SPEED": (1.5, _REAL32),
        "MPC_TKO_RAMP_T": (3.0, _REAL32),
        "MPC_LAND_SPEED": (0.7, _REAL32),
        "MPC_Z_VEL_MAX_DN": (1.0, _REAL32),
        "MPC_LAND_ALT1": (10.0, _REAL32),
        "MPC_LAND_ALT2": (5.0, _REAL32),
        # The crawl: SIH measures the distance to the ground (its flights
        # slow to 0.2-0.3 m/s for the last metre, FlightTaskAuto's
        # _prepareLandSetpoints).
        "MPC_LAND_ALT3": (1.0, _REAL32),
        "MPC_LAND_CRWL": (0.3, _REAL32),
        "MAV_SYS_ID": (1.0, _INT32),
    }

    def __init__(self, settings: AutopilotSettings, vehicle: Quadrotor, now: float):
        """Power on in AUTO.LOITER, disarmed."""
        super().__init__(settings, vehicle, now)
        self.params["MAV_SYS_ID"].value = float(settings.system_id)
        self.mode = Px4Mode.AUTO_LOITER
        self.failsafe = False
        self._setpoint_value = _Px4Setpoint()
        self._last_setpoint_s = -math.inf
        self._stream_since_s = -math.inf
        self._offboard_failsafe = False
        self._hold_pos = (0.0, 0.0, 0.0)
        self._takeoff_height_m = 2.5
        self._landed_since_s: float | None = None

    @property
    def mode_name(self) -> str:
        """Return the navigation state as PX4 names it."""
        return _PX4_NAMES[self.mode]

    @property
    def custom_mode(self) -> int:
        """Return main_mode << 16 | sub_mode << 24."""
        return int(self.mode)

    def _base_mode(self) -> int:
        base = _CUSTOM
        if self.armed:
            base |= _ARMED
        if self.mode in _PX4_AUTO or self.mode == Px4Mode.OFFBOARD:
            base |= _AUTO | _STABILIZE | _GUIDED
        elif self.mode == Px4Mode.POSCTL:
            base |= _MANUAL | _STABILIZE | _GUIDED
        else:
            base |= _MANUAL | _STABILIZE
        return base

    def _system_status(self) -> int:
        if self.failsafe:
            return _STATE_CRITICAL
        return _ACTIVE if self.armed else _STANDBY

    def _prearm_present(self) -> int:
        return 0  # as measured: only "health" carries the pre-arm bit

    def _version(self) -> int:
        return (1 << 24) | (14 << 16) | (0 << 8) | 0xFF

    def _encode_param(self, p: _Param) -> float:
        if p.type == _INT32:  # PX4 sends integers bytewise in the float
            result: float = struct.unpack("<f", struct.pack("<i", int(p.value)))[0]
            return result
        return p.value

    def _decode_param(self, p: _Param, wire: float) -> float:
        if p.type == _INT32:
            result: int = struct.unpack("<i", struct.pack("<f", wire))[0]
            return float(result)
        return wire

    def _landed_state(self) -> int:
        if self.landed:
            return _ON_GROUND
        if self.mode == Px4Mode.AUTO_TAKEOFF:
            return _TAKEOFF
        if self.mode == Px4Mode.AUTO_LAND:
            return _LANDING
        return _IN_AIR

    @property
    def offboard_signal(self) -> bool:
        """Return whether setpoints are streaming (within COM_OF_LOSS_T)."""
        return self._t - self._last_setpoint_s <= self.param("COM_OF_LOSS_T")

    # -- modes and commands ------------------------------------------------------

    def _flavour_command(self, cmd: _Command, now: float) -> int | None:
        p = cmd.params
        c = cmd.command
        if c == mavlink.MAV_CMD_DO_SET_MODE:
            if not int(p[0]) & _CUSTOM:
                return UNSUPPORTED
            mode = Px4Mode.from_main_sub(int(p[1]), int(p[2]))
            if mode is None:
                return UNSUPPORTED
            return self.set_mode(mode, now)
        if c == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            return self._arm_disarm(p[0], p[1], now)
        if c == mavlink.MAV_CMD_NAV_TAKEOFF:
            return self._takeoff(p[6], now)
        if c == mavlink.MAV_CMD_NAV_LAND:
            return self.set_mode(Px4Mode.AUTO_LAND, now)
        if c == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL and int(p[0]) == 0:
            return FAILED  # PX4 keeps HEARTBEAT at 1 Hz
        return None

    def _handle_set_mode(self, msg: Message, now: float) -> None:
        """SET_MODE: PX4 turns it into DO_SET_MODE (acked as 176)."""
        if msg.target_system != self.system_id:
            return
        cmd = _Command(
            mavlink.MAV_CMD_DO_SET_MODE,
            (float(msg.base_mode), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
            msg.get_srcSystem(),
            msg.get_srcComponent(),
        )
        if self._deny is not None:
            result, self._deny = self._deny, None
            self._ack(cmd, result)
            return
        main = (int(msg.custom_mode) >> 16) & 0xFF
        sub = (int(msg.custom_mode) >> 24) & 0xFF
        mode = Px4Mode.from_main_sub(main, sub)
        result = UNSUPPORTED if mode is None else self.set_mode(mode, now)
        self._ack(cmd, result)

    def set_mode(self, mode: Px4Mode, now: float) -> int:
        """Switch the navigation state as the user asked; return a MAV_RESULT."""
        if mode == self.mode:
            return ACCEPTED
        # Disarmed, any mode may be selected; armed, its requirements apply.
        if self.armed:
            if mode == Px4Mode.OFFBOARD and not self.offboard_signal:
                self._text(CRITICAL, "Switching to Offboard is currently not possible")
                return TEMPORARILY_REJECTED
            if mode in _PX4_MANUAL:
                self._text(CRITICAL, "No manual control input")
                return TEMPORARILY_REJECTED
        self._enter(mode)
        return ACCEPTED

    def _enter(self, mode: Px4Mode) -> None:
        self.mode = mode
        self.failsafe = self.failsafe and mode in _PX4_MANUAL
        # AUTO.LOITER holds, AUTO.LAND lands, where the vehicle can stop
        # (PX4 SITL lands where it is, not at the take-off point).
        if mode in (Px4Mode.AUTO_LOITER, Px4Mode.AUTO_LAND):
            self._hold_pos = self._stopping_point()

    def _arm_disarm(self, param1: float, param2: float, now: float) -> int:
        if param1 == 1.0:
            if self.armed:
                return ACCEPTED
            if param2 != FORCE_DISARM:  # a float: MAVSDK sends NaN
                reason = self._arm_refusal()
                if reason is not None:
                    self._text(CRITICAL, reason)
                    return TEMPORARILY_REJECTED
            self._arm_state(True, now)
            s = self.vehicle.state
            self._hold_pos = (s.north_m, s.east_m, s.down_m)
            return ACCEPTED
        if param1 == 0.0:
            if not self.armed:
                return ACCEPTED
            if param2 != FORCE_DISARM and not self.landed:
                self._text(CRITICAL, "Disarming denied: not landed")
                return TEMPORARILY_REJECTED
            self._disarm()
            return ACCEPTED
        return UNSUPPORTED

    def _arm_refusal(self) -> str | None:
        if not self.ready:
            return "Arming denied: resolve system health failures"
        if self.mode == Px4Mode.OFFBOARD and not self.offboard_signal:
            return "Arming denied: no offboard setpoint stream"
        if self.mode in _PX4_MANUAL:
            return "Arming denied: No manual control input"
        if self.mode == Px4Mode.AUTO_LAND:
            return "Arming denied: mode does not allow arming"
        return None

    def _disarm(self) -> None:
        self._arm_state(False, self._t)
        self.failsafe = False

    def _takeoff(self, altitude_amsl_m: float, now: float) -> int:
        """MAV_CMD_NAV_TAKEOFF: param7 AMSL, NaN for MIS_TAKEOFF_ALT above home."""
        minimum = self.param("MIS_TAKEOFF_ALT")
        height = minimum
        if math.isfinite(altitude_amsl_m):
            height = altitude_amsl_m - self.home[2]
            if height < minimum:
                self._text(INFO, f"Using minimum takeoff altitude: {minimum:.2f} m")
                height = minimum
        self._takeoff_height_m = height
        s = self.vehicle.state
        self._hold_pos = (s.north_m, s.east_m, -height)
        self.mode = Px4Mode.AUTO_TAKEOFF
        self.failsafe = False
        return ACCEPTED

    # -- setpoints -------------------------------------------------------------

    def _handle_setpoint(self, msg: Message, now: float) -> None:
        """MavlinkReceiver::handle_message_set_position_target_local_ned."""
        if msg.target_system != self.system_id:
            self.stats["ignored"] += 1
            return
        frame = msg.coordinate_frame
        if frame not in (_FRAME_LOCAL_NED, _FRAME_BODY_NED):
            self._text(
                CRITICAL,
                f"SET_POSITION_TARGET_LOCAL_NED coordinate frame {frame} unsupported",
            )
            return
        mask = msg.type_mask
        sp = _Px4Setpoint()
        s = self.vehicle.state

        def pick(bit: int, value: float) -> float:
            return _NAN if mask & bit else float(value)

        sp.x, sp.y, sp.z = pick(1, msg.x), pick(2, msg.y), pick(4, msg.z)
        sp.vx, sp.vy, sp.vz = pick(8, msg.vx), pick(16, msg.vy), pick(32, msg.vz)
        sp.yaw = pick(_YAW_BIT, msg.yaw)
        sp.yaw_rate = pick(_YAW_RATE_BIT, msg.yaw_rate)
        if frame == _FRAME_BODY_NED:
            if math.isfinite(sp.vx) or math.isfinite(sp.vy):
                sp.vx, sp.vy = _rotate(sp.vx, sp.vy, s.yaw_rad)
            if math.isfinite(sp.x) or math.isfinite(sp.y):
                bx, by = _rotate(sp.x, sp.y, s.yaw_rad)
                sp.x, sp.y = bx + s.north_m, by + s.east_m
            if math.isfinite(sp.z):
                sp.z += s.down_m
            if math.isfinite(sp.yaw):
                sp.yaw = wrap_pi(sp.yaw + s.yaw_rad)
        accel = (mask & _ACC_BITS) != _ACC_BITS
        if accel and mask & _FORCE_BIT:
            self._text(CRITICAL, "SET_POSITION_TARGET_LOCAL_NED force not supported")
            return
        has_pos = any(math.isfinite(v) for v in (sp.x, sp.y, sp.z))
        has_vel = any(math.isfinite(v) for v in (sp.vx, sp.vy, sp.vz))
        if not (has_pos or has_vel or accel):
            return
        self._setpoint_value = sp
        if now - self._last_setpoint_s > self.param("COM_OF_LOSS_T"):
            self._stream_since_s = now
        self._last_setpoint_s = now

    def _offboard_demand(self) -> VelocityDemand:
        sp = self._setpoint_value
        s = self.vehicle.state
        k = _POSITION_GAIN_PER_S
        axes = []
        for pos, vel, now_pos in (
            (sp.x, sp.vx, s.north_m),
            (sp.y, sp.vy, s.east_m),
            (sp.z, sp.vz, s.down_m),
        ):
            if math.isfinite(pos):
                axes.append(k * (pos - now_pos) + (vel if math.isfinite(vel) else 0.0))
            elif math.isfinite(vel):
                axes.append(vel)
            else:
                # PositionControl input invalid: the failsafe stops and waits.
                return VelocityDemand(0.0, 0.0, 0.0, 0.0)
        if math.isfinite(sp.yaw):
            yaw_rate = self._yaw_toward(sp.yaw)
        elif math.isfinite(sp.yaw_rate):
            yaw_rate = sp.yaw_rate
        else:
            yaw_rate = 0.0
        return VelocityDemand(axes[0], axes[1], axes[2], yaw_rate)

    # -- control and timers -----------------------------------------------------

    def _control(self, now: float) -> Demand | None:
        demand = self._mode_demand(now)
        if not isinstance(demand, VelocityDemand):
            return demand
        # MPC_TKO_RAMP_T: the climb ramps up over the first seconds aloft.
        ramp = self.param("MPC_TKO_RAMP_T")
        if self.landed or self.liftoff_s is None:
            share = 0.0 if ramp > 0 else 1.0
        else:
            share = 1.0 if ramp <= 0 else min(1.0, (now - self.liftoff_s) / ramp)
        if demand.down_m_s >= 0.0 or share >= 1.0:
            return demand
        limit = -max(0.5, share * -demand.down_m_s)
        return VelocityDemand(
            demand.north_m_s,
            demand.east_m_s,
            max(demand.down_m_s, limit),
            demand.yaw_rate_rad_s,
        )

    def _mode_demand(self, now: float) -> Demand | None:
        s = self.vehicle.state
        mode = self.mode
        if mode == Px4Mode.OFFBOARD:
            return self._offboard_demand()
        if mode == Px4Mode.AUTO_TAKEOFF:
            profile = TakeoffProfile(
                climb_m_s=self.param("MPC_TKO_SPEED"), decel_m_s2=0.6
            )
            climb = profile.climb_rate_m_s(s.height_m, self._takeoff_height_m)
            n, e, _ = self._hold_pos
            # The take-off is over within NAV_MC_ALT_RAD of the altitude; the
            # loiter then holds where the vehicle stops (as measured on PX4
            # SITL: 0.4-0.6 m below the altitude asked for).
            reached = self._takeoff_height_m - self.param("NAV_MC_ALT_RAD")
            if s.height_m >= reached and not self.landed:
                self._enter(Px4Mode.AUTO_LOITER)
                hn, he, hd = self._hold_pos
                self._hold_pos = (hn, he, max(hd, -self._takeoff_height_m))
                return self._hold(*self._hold_pos)
            hold = self._hold(n, e, s.down_m)
            return VelocityDemand(hold.north_m_s, hold.east_m_s, -climb, 0.0)
        if mode == Px4Mode.AUTO_LOITER:
            return self._hold(*self._hold_pos)
        if mode == Px4Mode.AUTO_LAND:
            landing = LandingProfile(
                slow_m_s=self.param("MPC_LAND_SPEED"),
                fast_m_s=self.param("MPC_Z_VEL_MAX_DN"),
                slow_below_m=self.param("MPC_LAND_ALT2"),
                fast_above_m=self.param("MPC_LAND_ALT1"),
                crawl_m_s=self.param("MPC_LAND_CRWL"),
                crawl_below_m=self.param("MPC_LAND_ALT3"),
            )
            n, e, _ = self._hold_pos
            hold = self._hold(n, e, s.down_m)
            return VelocityDemand(
                hold.north_m_s, hold.east_m_s, landing.descent_rate_m_s(s.height_m), 0.0
            )
        # Manual modes with no RC: hold still and descend.
        return VelocityDemand(0.0, 0.0, self.param("MPC_LAND_SPEED"), 0.0)

    def _timers(self, now: float) -> None:
        if not self.armed:
            return
        if self.landed:
            since = self._landed_since_s
            if self.has_flown and since is not None:
                if now - since >= self.param("COM_DISARM_LAND"):
                    self._disarm()
                    return
            elif now - self.armed_at_s >= self.param("COM_DISARM_PRFLT"):
                self._disarm()
                return
        if (
            self.mode == Px4Mode.OFFBOARD
            and not self.failsafe
            and now - self._last_setpoint_s
            > self.param("COM_OF_LOSS_T") + _PX4_FAILSAFE_LATENCY_S
        ):
            self._offboard_lost()
        elif (
            self._offboard_failsafe
            and self.failsafe
            and self.offboard_signal
            and now - self._stream_since_s >= _PX4_RESTORE_S
        ):
            # The failsafe clears once setpoints stream again and PX4 goes
            # back to OFFBOARD by itself (measured on PX4 v1.14 SITL: in
            # OFFBOARD 0.8-0.9 s after the stream resumed).
            self._text(INFO, "Failsafe cleared")
            self.mode = Px4Mode.OFFBOARD
            self.failsafe = False
            self._offboard_failsafe = False

    def _update_landed(self, now: float) -> None:
        was = self.landed
        super()._update_landed(now)
        if self.landed and not was:
            self._landed_since_s = now
        elif not self.landed:
            self._landed_since_s = None

    def _offboard_lost(self) -> None:
        self._text(CRITICAL, "Failsafe activated")
        action = int(self.param("COM_OBL_RC_ACT"))
        if action == 4:
            self._enter(Px4Mode.AUTO_LAND)
            s = self.vehicle.state
            self._hold_pos = (s.north_m, s.east_m, s.down_m)
        elif action == 5:
            self._enter(Px4Mode.AUTO_LOITER)
        else:
            # Position (the default), Altitude or Manual: no RC, so it descends.
            self.mode = Px4Mode.POSCTL if action == 0 else Px4Mode.ALTCTL
        self.failsafe = True
        self._offboard_failsafe = action != 4


def _rotate(forward: float, right: float, yaw_rad: float) -> tuple[float, float]:
    """Rotate a body (forward, right) vector by the yaw into (north, east)."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return forward * c - right * s, forward * s + right * c


def _int16(value: float) -> int:
    return int(max(-32768, min(32767, round(value))))


def _param_name(raw: str | bytes) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", errors="replace")
    return raw.split("\x00", 1)[0]
