"""ArduCopter 4.7 as MAVLink behaviour, sans I/O (the SITL, as measured).

:class:`EmulatedArduCopter` is the ArduCopter firmware on the shared
:class:`~wristlinkd.sim.emulator.EmulatedAutopilot`. Where the figures come
from: FIRMWARE-NOTES.md and ArduPilot's ``GCS_MAVLink_Copter.cpp``,
``mode_guided.cpp`` and ``mode_flip.cpp``.

Heartbeat type 2, autopilot 3, custom_mode = mode number, base_mode
STABILIZE|MANUAL_INPUT|CUSTOM (+GUIDED in position modes, +ARMED);
DO_SET_MODE(1, mode) with GUIDED/LOITER/BRAKE refused ("requires position")
until the EKF uses GPS (``EKF_STATUS_REPORT.flags`` 0xa7 -> 0x33f after
``ready_delay_s``); arming refused (result 4) before that ("Arm: Need
Position Estimate"), in LAND/FLIP, or with the throttle up, unless forced
with 2989; disarming in the air refused (4, silently) unless forced with
21196; NAV_TAKEOFF only armed and landed in GUIDED;
SET_POSITION_TARGET_LOCAL_NED in frames 1, 7, 8, 9 (8 and 9 alike), any
ignore bit of a group ignores the group, an invalid combination or another
frame stops and holds silently; POSITION_TARGET_LOCAL_NED echo (frame 1,
mask 3079 for velocity, 3576 for position); GUID_TIMEOUT zeroes a stale
velocity and yaw rate and stays in GUIDED; FLIP only from
ACRO/STABILIZE/ALT_HOLD, armed, flying, roll stick under 40 degrees (else
"Mode change to FLIP failed: init failed"), 400 deg/s with FLIP_THR_INC/DEC,
back to the previous mode when level; RC_CHANNELS_OVERRIDE from SYSID_MYGCS
only, expiring after RC_OVERRIDE_TIME; ALT_HOLD climb rate from the throttle
stick (SITL's idle throttle of 1000 descends at PILOT_SPEED_UP); LAND at
LAND_SPEED below LAND_ALT_LOW; disarms by itself after landing (LAND: 2.6 s
after touchdown as measured; elsewhere DISARM_DELAY with the throttle low);
REQUEST_DATA_STREAM sets a stream group's rate; SET_MODE acked as command 11.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from enum import IntEnum, StrEnum
from typing import ClassVar

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from wristlinkd.sim.emulator import (
    Autopilot,
    AutopilotSettings,
    EmulatedAutopilot,
    rotate,
)
from wristlinkd.sim.physics import (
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
from wristlinkd.sim.radio import Radio
from wristlinkd.sim.wire import (
    ACC_BITS,
    ACCEPTED,
    ACTIVE,
    FAILED,
    FLAG_ARMED,
    FLAG_CUSTOM,
    FLAG_GUIDED,
    FLAG_MANUAL,
    FLAG_STABILIZE,
    FORCE_BIT,
    FRAME_BODY_NED,
    FRAME_BODY_OFFSET_NED,
    FRAME_LOCAL_NED,
    FRAME_LOCAL_OFFSET_NED,
    INFO,
    PARAM_INT8,
    PARAM_INT16,
    PARAM_REAL32,
    POS_BITS,
    STANDBY,
    UNSUPPORTED,
    VEL_BITS,
    WARNING,
    YAW_BIT,
    YAW_RATE_BIT,
    Message,
)

__all__ = [
    "ARDUPILOT_FORCE_ARM",
    "ECHO_MASK_POSITION",
    "ECHO_MASK_VELOCITY",
    "CopterMode",
    "EmulatedArduCopter",
]

#: ArduPilot's own ARM_DISARM param2 that arms past the pre-arm checks
#: (``magic_force_arm_value``); it forces disarming with MAVLink's 21196.
ARDUPILOT_FORCE_ARM = 2989.0

#: ArduCopter's echo masks (GCS_MAVLINK_Copter::send_position_target_local_ned).
ECHO_MASK_VELOCITY = POS_BITS | YAW_BIT | YAW_RATE_BIT  # 3079
ECHO_MASK_POSITION = VEL_BITS | ACC_BITS | YAW_BIT | YAW_RATE_BIT  # 3576

#: ArduCopter's vertical acceleration limit on a GUIDED velocity target.
_GUIDED_ACCEL_Z_M_S2 = 1.2

#: ArduCopter's mode numbers by name (pymavlink's table).
_ACM: dict[str, int] = {
    name: number for number, name in mavutil.mode_mapping_acm.items()
}


class CopterMode(IntEnum):
    """ArduCopter flight modes the simulator implements (custom_mode values).

    The member names are ArduCopter's mode names (``mode_name``).
    """

    STABILIZE = _ACM["STABILIZE"]
    ACRO = _ACM["ACRO"]
    ALT_HOLD = _ACM["ALT_HOLD"]
    GUIDED = _ACM["GUIDED"]
    LOITER = _ACM["LOITER"]
    LAND = _ACM["LAND"]
    FLIP = _ACM["FLIP"]
    BRAKE = _ACM["BRAKE"]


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


class EmulatedArduCopter(EmulatedAutopilot):
    """ArduCopter 4.7 as the SITL behaves (FIRMWARE-NOTES.md)."""

    FLAVOUR = Autopilot.ARDUPILOT
    BOOT_DELAY_S = 1.5
    READY_DELAY_S = 42.0
    HOME = (-35.363261, 149.165230, 584.0)  # SITL's CMAC
    AUTOPILOT_TYPE = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    REFUSAL = FAILED
    FORCE_ARM_CODE = ARDUPILOT_FORCE_ARM
    DISARM_IN_AIR_TEXT = None
    SET_MODE_ACK = mavlink.MAVLINK_MSG_ID_SET_MODE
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
        "GUID_TIMEOUT": (3.0, PARAM_REAL32),
        "DISARM_DELAY": (10.0, PARAM_INT8),
        "LAND_SPEED": (50.0, PARAM_INT16),
        "LAND_ALT_LOW": (1000.0, PARAM_INT16),
        "WPNAV_SPEED_DN": (150.0, PARAM_REAL32),
        "WPNAV_SPEED_UP": (250.0, PARAM_REAL32),
        "PILOT_SPEED_UP": (250.0, PARAM_INT16),
        "PILOT_SPEED_DN": (0.0, PARAM_INT16),
        "THR_DZ": (100.0, PARAM_INT16),
        "ANGLE_MAX": (3000.0, PARAM_INT16),
        "RC_OVERRIDE_TIME": (3.0, PARAM_REAL32),
        "SYSID_MYGCS": (255.0, PARAM_INT16),
        "SYSID_THISMAV": (1.0, PARAM_INT16),
    }

    #: Take-off: a climb that decelerates onto the target (ArduCopter 4.7
    #: SITL, 2.5 m: up to 1.25 m/s, slowing from 1.3 m below at 0.6 m/s^2).
    TAKEOFF = TakeoffProfile(climb_m_s=1.25, decel_m_s2=0.6)

    def __init__(self, settings: AutopilotSettings, vehicle: Quadrotor, now: float):
        """Power on in STABILIZE, disarmed, EKF waiting for GPS."""
        super().__init__(settings, vehicle, now)
        self.params["SYSID_THISMAV"].value = float(settings.system_id)
        # 4.7 renamed SYSID_MYGCS to MAV_GCS_SYSID: both names, one value.
        self.params.alias("MAV_GCS_SYSID", of="SYSID_MYGCS")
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
        self.radio = Radio(self.param, lambda: self._t, vehicle.dynamics.hover_throttle)
        self._thr_low_since_s: float | None = None
        self._flip_stage = _FlipStage.START
        self._flip_dir = 1.0
        self._flip_started_s = 0.0
        self._flip_from = CopterMode.ALT_HOLD

    # -- identity ------------------------------------------------------------

    @property
    def mode_name(self) -> str:
        """Return the mode as ArduCopter names it."""
        return self.mode.name

    @property
    def custom_mode(self) -> int:
        """Return the ArduCopter mode number."""
        return int(self.mode)

    def _base_mode(self) -> int:
        base = FLAG_STABILIZE | FLAG_MANUAL | FLAG_CUSTOM
        if self.mode in _POSITION_MODES:
            base |= FLAG_GUIDED
        if self.armed:
            base |= FLAG_ARMED
        return base

    def _system_status(self) -> int:
        return STANDBY if self.landed else ACTIVE

    def _version(self) -> int:
        return (4 << 24) | (7 << 16) | (0 << 8)  # 4.7.0, type "dev"

    def _on_boot(self) -> None:
        self._text(INFO, "ArduCopter V4.7.0-dev (wristlinkd sim)")
        self._text(INFO, "Frame: QUAD/PLUS")

    def _landing(self) -> bool:
        return self.mode == CopterMode.LAND

    def _taking_off(self) -> bool:
        return self.mode == CopterMode.GUIDED and self.guided is _Guided.TAKEOFF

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
            FRAME_LOCAL_NED,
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

    def _handle_rc_override(self, msg: Message, now: float) -> None:
        if msg.get_srcSystem() != int(self.param("SYSID_MYGCS")):
            self.stats["ignored"] += 1
            return
        if not self._for_me(msg.target_system, msg.target_component):
            return
        self.radio.override(msg, now)

    # -- commands --------------------------------------------------------------

    def _do_set_mode(
        self, custom_mode: float, custom_sub_mode: float, now: float
    ) -> int:
        return ACCEPTED if self.set_mode(int(custom_mode), now) else FAILED

    def _set_mode_message(self, base_mode: int, custom_mode: int, now: float) -> int:
        if not base_mode & FLAG_CUSTOM:
            return UNSUPPORTED
        return ACCEPTED if self.set_mode(custom_mode, now) else FAILED

    def _land(self, now: float) -> int:
        return ACCEPTED if self.set_mode(CopterMode.LAND, now) else FAILED

    def set_mode(self, number: int, now: float) -> bool:
        """Change mode as Copter::set_mode does; say why on refusal."""
        if number == self.mode:
            return True
        try:
            mode = CopterMode(number)
        except ValueError:
            self._text(WARNING, f"No such mode {number}")
            return False
        name = mode.name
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

    def _on_armed(self, now: float) -> None:
        self._thr_low_since_s = now
        if self.mode == CopterMode.GUIDED:
            self._guided_hold()

    def _arm_refusal(self) -> str | None:
        if not self.ready:
            return "Arm: Need Position Estimate"
        if self.mode not in _ARMABLE:
            return "Arm: Mode not armable"
        if self.mode in _MANUAL_THROTTLE and not self.radio.throttle_zero():
            return "Arm: Throttle too high"
        if self.mode not in _MANUAL_THROTTLE and self.radio.climb_rate_m_s() > 0.0:
            return "Arm: Throttle too high"
        return None

    def _on_disarmed(self) -> None:
        if self.mode == CopterMode.GUIDED:
            self.guided = _Guided.IDLE

    def _takeoff(self, param7: float, now: float) -> int:
        """MAV_CMD_NAV_TAKEOFF: param7 metres above home (do_user_takeoff)."""
        height_m = param7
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

    def _takes_setpoint(self, msg: Message) -> bool:
        return self.mode == CopterMode.GUIDED

    def _handle_setpoint(self, msg: Message, now: float) -> None:
        """GCS_MAVLINK_Copter::handle_message_set_position_target_local_ned."""
        frame = msg.coordinate_frame
        if frame not in (
            FRAME_LOCAL_NED,
            FRAME_LOCAL_OFFSET_NED,
            FRAME_BODY_NED,
            FRAME_BODY_OFFSET_NED,
        ):
            self._guided_hold()
            return
        mask = msg.type_mask
        pos_ignore = bool(mask & POS_BITS)
        vel_ignore = bool(mask & VEL_BITS)
        acc_ignore = bool(mask & ACC_BITS)
        yaw_ignore = bool(mask & YAW_BIT)
        yaw_rate_ignore = bool(mask & YAW_RATE_BIT)
        if mask & FORCE_BIT and not acc_ignore:
            self._guided_hold()
            return
        body = frame in (FRAME_BODY_NED, FRAME_BODY_OFFSET_NED)
        s = self.vehicle.state
        yaw = s.yaw_rad
        pos = (0.0, 0.0, 0.0)
        if not pos_ignore:
            x, y, z = float(msg.x), float(msg.y), float(msg.z)
            if not all(map(math.isfinite, (x, y, z))):
                self._guided_hold()
                return
            if body:
                x, y = rotate(x, y, yaw)
            if frame != FRAME_LOCAL_NED:
                x, y, z = x + s.north_m, y + s.east_m, z + s.down_m
            pos = (x, y, z)
        vel = (0.0, 0.0, 0.0)
        if not vel_ignore:
            vx, vy, vz = float(msg.vx), float(msg.vy), float(msg.vz)
            if not all(math.isfinite(v) and abs(v) <= 1000.0 for v in (vx, vy, vz)):
                self._guided_hold()
                return
            if body:
                vx, vy = rotate(vx, vy, yaw)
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
            roll, pitch, yaw_rate = self.radio.lean()
            if mode == CopterMode.ALT_HOLD:
                return LeanDemand(roll, pitch, yaw_rate, -self.radio.climb_rate_m_s())
            return LeanDemand(roll, pitch, yaw_rate, throttle=self.radio.throttle())
        if mode == CopterMode.LOITER:
            speed = 12.5
            fwd = -self.radio.stick(2) * speed
            right = self.radio.stick(1) * speed
            vn, ve = rotate(fwd, right, s.yaw_rad)
            yaw_rate = self.radio.yaw_rate_rad_s()
            return VelocityDemand(vn, ve, -self.radio.climb_rate_m_s(), yaw_rate)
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
            and self.radio.throttle_zero()
        ):
            return False
        if abs(self.radio.stick(1)) * 4500 >= 4000:
            return False
        if not self.armed or self.landed:
            return False
        self._flip_from = self.mode
        self._flip_stage = _FlipStage.START
        self._flip_started_s = now
        self._flip_dir = 1.0 if self.radio.stick(1) >= 0.0 else -1.0
        return True

    def _flip_demand(self, now: float) -> Demand:
        roll = self.vehicle.state.roll_rad
        if (
            not self.armed
            or abs(self.radio.stick(1)) * 4500 >= 4000
            or now - self._flip_started_s > _FLIP_TIMEOUT_S
        ):
            self._flip_stage = _FlipStage.ABANDON
        throttle = self.radio.throttle()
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
        thr_low = self.radio.throttle_zero()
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
