"""What ArduCopter and PX4 share as MAVLink behaviour, sans I/O.

An :class:`EmulatedAutopilot` takes decoded MAVLink messages and the
simulated time (``receive(msg, now)``, ``advance(now)``), steps its
:class:`~wristlinkd.sim.physics.Quadrotor`, and queues the messages a real
autopilot would send (``drain()``). It reads no clock and opens no socket:
the peer process (:mod:`wristlinkd.sim.peer`) does that. Messages are
pymavlink message objects of the ``ardupilotmega`` dialect (a superset of
``common``), which the peer packs with its codec.

This module is the part both firmwares share; each firmware is a subclass
in its own module, which says what it does and where the figures come from:
:mod:`wristlinkd.sim.arducopter` (:class:`EmulatedArduCopter`) and
:mod:`wristlinkd.sim.px4` (:class:`EmulatedPx4`).

Shared here: power-on, boot and readiness delays; COMMAND_LONG /
COMMAND_INT with a COMMAND_ACK for every command (UNSUPPORTED for ones not
simulated); DO_SET_MODE and SET_MODE, ARM_DISARM, NAV_TAKEOFF and NAV_LAND
dispatched to the firmware; arming and disarming (the checks, the force
code, the refusal's result and message are the firmware's); SET_MESSAGE_INTERVAL
/ REQUEST_MESSAGE, PARAM_* for the firmware's parameters, STATUSTEXT, the
land detector, and the telemetry streams (HEARTBEAT, SYS_STATUS,
GPS_RAW_INT, ATTITUDE, LOCAL_POSITION_NED, GLOBAL_POSITION_INT, VFR_HUD,
BATTERY_STATUS, HOME_POSITION, EXTENDED_SYS_STATE; ArduCopter adds
EKF_STATUS_REPORT and POSITION_TARGET_LOCAL_NED). The messages are built by
:mod:`wristlinkd.sim.telemetry`, the parameters kept by
:mod:`wristlinkd.sim.params`, the MAVLink numbers named in
:mod:`wristlinkd.sim.wire`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from wristlinkd.operations.modes import Autopilot
from wristlinkd.sim import telemetry
from wristlinkd.sim.params import Parameters
from wristlinkd.sim.physics import (
    Demand,
    Observation,
    Quadrotor,
    VelocityDemand,
    wrap_pi,
)
from wristlinkd.sim.wire import (
    ACCEPTED,
    CRITICAL,
    FAILED,
    FLAG_CUSTOM,
    FORCE_ARM_DISARM,
    IN_AIR,
    LANDING,
    ON_GROUND,
    TAKING_OFF,
    UNSUPPORTED,
    Message,
)

__all__ = [
    "POSITION_GAIN_PER_S",
    "Autopilot",
    "AutopilotSettings",
    "Command",
    "EmulatedAutopilot",
    "rotate",
]

POSITION_GAIN_PER_S = 0.8
_YAW_GAIN_PER_S = 2.0
_PHYSICS_DT_S = 0.01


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

    flavour: Autopilot
    system_id: int = 1
    boot_delay_s: float | None = None
    ready_delay_s: float | None = None
    home: tuple[float, float, float] | None = None
    params: Mapping[str, float] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class Command:
    """COMMAND_LONG or COMMAND_INT, normalised (param5-7 as floats)."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    source_system: int
    source_component: int


class EmulatedAutopilot:
    """The behaviour both flavours share; subclasses fill in the firmware."""

    FLAVOUR: ClassVar[Autopilot]
    BOOT_DELAY_S: ClassVar[float]
    READY_DELAY_S: ClassVar[float]
    HOME: ClassVar[tuple[float, float, float]]
    AUTOPILOT_TYPE: ClassVar[int]
    #: Telemetry rates (Hz) before any SET_MESSAGE_INTERVAL; None: off.
    DEFAULT_RATES_HZ: ClassVar[Mapping[int, float | None]]
    PARAMS: ClassVar[Mapping[str, tuple[float, int]]]
    #: Integer parameters bytewise in PARAM_VALUE's float (PX4), else converted.
    PARAM_INTS_BYTEWISE: ClassVar[bool] = False
    #: The result a refused command carries by default (arming and
    #: disarming refused too).
    REFUSAL: ClassVar[int]
    LAND_DETECT_S: ClassVar[float]
    #: ARM_DISARM param2 that arms past the pre-arm checks.
    FORCE_ARM_CODE: ClassVar[float]
    #: The STATUSTEXT (CRITICAL) when a disarm in the air is refused; None: silent.
    DISARM_IN_AIR_TEXT: ClassVar[str | None]
    #: The command id a SET_MODE message is acked as.
    SET_MODE_ACK: ClassVar[int]
    #: Messages whose rate SET_MESSAGE_INTERVAL may not change.
    FIXED_RATE: ClassVar[frozenset[int]] = frozenset()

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
        self.params = Parameters(self.PARAMS, bytewise_ints=self.PARAM_INTS_BYTEWISE)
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
        self._streams = telemetry.Streams(self.DEFAULT_RATES_HZ, _PHYSICS_DT_S)
        self._producers: dict[int, Callable[[Observation], Message | None]] = {
            mavlink.MAVLINK_MSG_ID_HEARTBEAT: self._heartbeat,
            mavlink.MAVLINK_MSG_ID_SYS_STATUS: lambda obs: telemetry.sys_status(
                obs, self._prearm_present(), self._prearm_healthy()
            ),
            mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: lambda obs: telemetry.gps_raw_int(
                obs, self.home, self._has_fix()
            ),
            mavlink.MAVLINK_MSG_ID_ATTITUDE: lambda obs: telemetry.attitude(
                obs, self.time_boot_ms
            ),
            mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._local_position_ned,
            mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._global_position_int,
            mavlink.MAVLINK_MSG_ID_VFR_HUD: lambda obs: telemetry.vfr_hud(
                obs, self.home, self.armed
            ),
            mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: lambda obs: telemetry.battery_status(
                obs, self.vehicle.battery.cells, self.vehicle.state.used_mah
            ),
            mavlink.MAVLINK_MSG_ID_HOME_POSITION: lambda _: telemetry.home_position(
                self.home
            ),
            mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: lambda _: (
                telemetry.extended_sys_state(self._landed_state())
            ),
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
            self._streams.start(self._t)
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

    def _do_set_mode(
        self, custom_mode: float, custom_sub_mode: float, now: float
    ) -> int:
        """DO_SET_MODE with the custom-mode flag set: return a MAV_RESULT."""
        raise NotImplementedError

    def _set_mode_message(self, base_mode: int, custom_mode: int, now: float) -> int:
        """SET_MODE (not denied): return the MAV_RESULT its ack carries."""
        raise NotImplementedError

    def _arm_refusal(self) -> str | None:
        """Return why the pre-arm checks refuse arming now (None: they pass)."""
        raise NotImplementedError

    def _on_armed(self, now: float) -> None:
        """What the firmware does the moment it arms."""

    def _on_disarmed(self) -> None:
        """What the firmware does the moment it disarms."""

    def _takeoff(self, param7: float, now: float) -> int:
        """MAV_CMD_NAV_TAKEOFF (param7: the altitude): return a MAV_RESULT."""
        raise NotImplementedError

    def _land(self, now: float) -> int:
        """MAV_CMD_NAV_LAND: return a MAV_RESULT."""
        raise NotImplementedError

    def _takes_setpoint(self, msg: Message) -> bool:
        """Return whether SET_POSITION_TARGET_LOCAL_NED is taken now (else ignored)."""
        return True

    def _handle_setpoint(self, msg: Message, now: float) -> None:
        raise NotImplementedError

    def _handle_rc_override(self, msg: Message, now: float) -> None:
        """RC_CHANNELS_OVERRIDE (ignored unless the flavour implements it)."""

    def _taking_off(self) -> bool:
        """Return whether the firmware says it is taking off (flying)."""
        return False

    def _landing(self) -> bool:
        """Return whether the firmware says it is landing (flying)."""
        return False

    def _landed_state(self) -> int:
        if self.landed:
            return ON_GROUND
        if self._landing():
            return LANDING
        if self._taking_off():
            return TAKING_OFF
        return IN_AIR

    def _prearm_healthy(self) -> bool:
        return self.ready

    # -- shared machinery --------------------------------------------------

    def _handlers(self) -> dict[int, Callable[[Message, float], None]]:
        return {
            mavlink.MAVLINK_MSG_ID_COMMAND_LONG: self._handle_command,
            mavlink.MAVLINK_MSG_ID_COMMAND_INT: self._handle_command,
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
        if not self._takes_setpoint(msg):
            self.stats["ignored"] += 1
            return
        self._handle_setpoint(msg, now)

    def _send(self, msg: Message) -> None:
        self._outbox.append(msg)

    def _send_if(self, msg: Message | None) -> None:
        if msg is not None:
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

    def _ack(self, cmd: Command, result: int) -> None:
        self._send(
            mavlink.MAVLink_command_ack_message(
                cmd.command, result, 0, 0, cmd.source_system, cmd.source_component
            )
        )

    def _handle_command(self, msg: Message, now: float) -> None:
        """COMMAND_LONG, or COMMAND_INT with x, y in degE7 (as degrees) and z."""
        if msg.get_msgId() == mavlink.MAVLINK_MSG_ID_COMMAND_INT:
            tail = (msg.x / 1e7, msg.y / 1e7, float(msg.z))
        else:
            tail = (float(msg.param5), float(msg.param6), float(msg.param7))
        head = (float(msg.param1), float(msg.param2), float(msg.param3))
        cmd = Command(
            int(msg.command),
            (*head, float(msg.param4), *tail),
            msg.get_srcSystem(),
            msg.get_srcComponent(),
        )
        self._dispatch(cmd, msg.target_system, msg.target_component, now)

    def _dispatch(
        self, cmd: Command, target_system: int, target_component: int, now: float
    ) -> None:
        if not self._for_me(target_system, target_component):
            self.stats["ignored"] += 1
            return
        self.stats["commands"] += 1
        denied = self._take_denial()
        self._ack(cmd, self._command(cmd, now) if denied is None else denied)

    def _take_denial(self) -> int | None:
        """Return (and forget) the result :meth:`deny_next_command` asked for."""
        denied, self._deny = self._deny, None
        return denied

    def _handle_set_mode(self, msg: Message, now: float) -> None:
        """SET_MODE: ArduPilot acks it as command 11, PX4 as DO_SET_MODE (176)."""
        if msg.target_system != self.system_id:
            return
        cmd = Command(
            self.SET_MODE_ACK, (0.0,) * 7, msg.get_srcSystem(), msg.get_srcComponent()
        )
        denied = self._take_denial()
        if denied is None:
            denied = self._set_mode_message(
                int(msg.base_mode), int(msg.custom_mode), now
            )
        self._ack(cmd, denied)

    def _command(self, cmd: Command, now: float) -> int:
        p = cmd.params
        c = cmd.command
        if c == mavlink.MAV_CMD_DO_SET_MODE:
            if not int(p[0]) & FLAG_CUSTOM:
                return UNSUPPORTED
            return self._do_set_mode(p[1], p[2], now)
        if c == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            return self._arm_disarm(p[0], p[1], now)
        if c == mavlink.MAV_CMD_NAV_TAKEOFF:
            return self._takeoff(p[6], now)
        if c == mavlink.MAV_CMD_NAV_LAND:
            return self._land(now)
        if c == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._set_interval(int(p[0]), p[1])
        if c == mavlink.MAV_CMD_REQUEST_MESSAGE:
            return self._request_message(int(p[0]))
        if c == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._send(telemetry.autopilot_version(self._version()))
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
        if msg_id in self.FIXED_RATE or msg_id not in self._producers:
            return FAILED
        changed = self._streams.set_interval(msg_id, interval_us, self._t)
        return ACCEPTED if changed else FAILED

    def _request_message(self, msg_id: int) -> int:
        producer = self._producers.get(msg_id)
        if producer is None:
            if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
                self._send(telemetry.autopilot_version(self._version()))
                return ACCEPTED
            return FAILED
        msg = producer(self.vehicle.observe())
        if msg is None:
            return FAILED
        self._send(msg)
        return ACCEPTED

    def _emit_due(self, now: float) -> None:
        due = self._streams.due(now)
        if not due:
            return
        obs = self.vehicle.observe()
        for msg_id in due:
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

    # -- arming ----------------------------------------------------------------

    def _arm_disarm(self, param1: float, param2: float, now: float) -> int:
        """MAV_CMD_COMPONENT_ARM_DISARM as the firmware checks, forces, refuses it."""
        if param1 == 1.0:
            if self.armed:
                return ACCEPTED
            if param2 != self.FORCE_ARM_CODE:  # a float: MAVSDK sends NaN
                reason = self._arm_refusal()
                if reason is not None:
                    self._text(CRITICAL, reason)
                    return self.REFUSAL
            self._arm_state(True, now)
            self._on_armed(now)
            return ACCEPTED
        if param1 == 0.0:
            if not self.armed:
                return ACCEPTED
            if param2 != FORCE_ARM_DISARM and not self.landed:
                if self.DISARM_IN_AIR_TEXT is not None:
                    self._text(CRITICAL, self.DISARM_IN_AIR_TEXT)
                return self.REFUSAL
            self._disarm()
            return ACCEPTED
        return UNSUPPORTED

    def _disarm(self) -> None:
        self._arm_state(False, self._t)
        self._on_disarmed()

    # -- params --------------------------------------------------------------

    def _handle_param_list(self, msg: Message, now: float) -> None:
        if self._for_me(msg.target_system, msg.target_component):
            for name in self.params:
                self._send(self.params.value_message(name))

    def _handle_param_read(self, msg: Message, now: float) -> None:
        if self._for_me(msg.target_system, msg.target_component):
            self._send_if(self.params.read(msg.param_id, msg.param_index))

    def _handle_param_set(self, msg: Message, now: float) -> None:
        if self._for_me(msg.target_system, msg.target_component):
            self._send_if(self.params.write(msg.param_id, float(msg.param_value)))

    def _handle_data_stream(self, msg: Message, now: float) -> None:
        """REQUEST_DATA_STREAM: ArduPilot only (PX4 ignores it)."""

    # -- telemetry (what the flavours change) -------------------------------

    def _heartbeat(self, obs: Observation) -> Message:
        return telemetry.heartbeat(
            self.AUTOPILOT_TYPE,
            self._base_mode(),
            self.custom_mode,
            self._system_status(),
        )

    def _prearm_present(self) -> int:
        return telemetry.PREARM

    def _has_fix(self) -> bool:
        return True

    def _local_position_ned(self, obs: Observation) -> Message | None:
        return telemetry.local_position_ned(obs, self.time_boot_ms)

    def _global_position_int(self, obs: Observation) -> Message | None:
        return telemetry.global_position_int(obs, self.home, self.time_boot_ms)

    def _version(self) -> int:
        return 0

    # -- helpers the flavours share -----------------------------------------

    def _hold(self, north_m: float, east_m: float, down_m: float) -> VelocityDemand:
        """Return a demand that flies to (and holds) a local position."""
        s = self.vehicle.state
        k = POSITION_GAIN_PER_S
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


def rotate(forward: float, right: float, yaw_rad: float) -> tuple[float, float]:
    """Rotate a body (forward, right) vector by the yaw into (north, east)."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return forward * c - right * s, forward * s + right * c
