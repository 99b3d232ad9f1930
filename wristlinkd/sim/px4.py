"""PX4 1.14 with the SIH quadrotor as MAVLink behaviour, sans I/O.

:class:`EmulatedPx4` is the PX4 firmware on the shared
:class:`~wristlinkd.sim.emulator.EmulatedAutopilot`. Where the figures come
from: FIRMWARE-NOTES.md and PX4's commander and mavlink modules.

Heartbeat type 2, autopilot 12, custom_mode = main << 16 | sub << 24; mode
changes always accepted disarmed; OFFBOARD armed needs a live setpoint
stream; arming refused (result 1) until the pre-arm delay, in OFFBOARD
without a stream, in manual modes without RC, unless forced with 21196;
disarming in the air refused (1, "Disarming denied: not landed") unless
forced with 21196; setpoints in frames 1 and 8 (others refused with a
STATUSTEXT); COM_OF_LOSS_T then "Failsafe activated" and COM_OBL_RC_ACT (0:
POSCTL, which without RC descends at MPC_LAND_SPEED, lands and disarms);
NAV_TAKEOFF to MIS_TAKEOFF_ALT (param7 is AMSL) then AUTO.LOITER; AUTO.LAND
(MPC_LAND_*: interpolated between ALT1 and ALT2, MPC_LAND_CRWL below ALT3);
disarm COM_DISARM_LAND after landing, COM_DISARM_PRFLT without take-off;
SET_MESSAGE_INTERVAL refused for HEARTBEAT; SET_MODE acked as DO_SET_MODE
(176); integer parameters sent bytewise in PARAM_VALUE's float.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from enum import IntEnum
from typing import ClassVar

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from wristlinkd.sim.emulator import (
    POSITION_GAIN_PER_S,
    Autopilot,
    AutopilotSettings,
    EmulatedAutopilot,
    rotate,
)
from wristlinkd.sim.physics import (
    Demand,
    LandingProfile,
    Quadrotor,
    TakeoffProfile,
    VelocityDemand,
    wrap_pi,
)
from wristlinkd.sim.wire import (
    ACC_BITS,
    ACCEPTED,
    ACTIVE,
    CRITICAL,
    FLAG_ARMED,
    FLAG_AUTO,
    FLAG_CUSTOM,
    FLAG_GUIDED,
    FLAG_MANUAL,
    FLAG_STABILIZE,
    FORCE_ARM_DISARM,
    FORCE_BIT,
    FRAME_BODY_NED,
    FRAME_LOCAL_NED,
    INFO,
    PARAM_INT32,
    PARAM_REAL32,
    STANDBY,
    STATE_CRITICAL,
    TEMPORARILY_REJECTED,
    UNSUPPORTED,
    YAW_BIT,
    YAW_RATE_BIT,
    Message,
)

__all__ = ["EmulatedPx4", "Px4Mode"]

_AUTO_MAIN: int = mavutil.PX4_CUSTOM_MAIN_MODE_AUTO


def _custom_mode(main: int, sub: int = 0) -> int:
    """Return PX4's custom_mode of a (main, sub) mode (px4_custom_mode.h)."""
    return (main << 16) | (sub << 24)


class Px4Mode(IntEnum):
    """PX4 navigation states the simulator implements, as custom_mode values.

    The member names are PX4's with ``AUTO_`` for ``AUTO.`` (``mode_name``).
    """

    MANUAL = _custom_mode(mavutil.PX4_CUSTOM_MAIN_MODE_MANUAL)
    ALTCTL = _custom_mode(mavutil.PX4_CUSTOM_MAIN_MODE_ALTCTL)
    POSCTL = _custom_mode(mavutil.PX4_CUSTOM_MAIN_MODE_POSCTL)
    AUTO_TAKEOFF = _custom_mode(_AUTO_MAIN, mavutil.PX4_CUSTOM_SUB_MODE_AUTO_TAKEOFF)
    AUTO_LOITER = _custom_mode(_AUTO_MAIN, mavutil.PX4_CUSTOM_SUB_MODE_AUTO_LOITER)
    AUTO_LAND = _custom_mode(_AUTO_MAIN, mavutil.PX4_CUSTOM_SUB_MODE_AUTO_LAND)
    OFFBOARD = _custom_mode(mavutil.PX4_CUSTOM_MAIN_MODE_OFFBOARD)
    STABILIZED = _custom_mode(mavutil.PX4_CUSTOM_MAIN_MODE_STABILIZED)

    @classmethod
    def from_main_sub(cls, main: int, sub: int) -> Px4Mode | None:
        """Return the mode of DO_SET_MODE's (main, sub), or None if not simulated."""
        try:
            return cls(_custom_mode(main, sub if main == _AUTO_MAIN else 0))
        except ValueError:
            return None


_MANUAL_MODES = {Px4Mode.MANUAL, Px4Mode.ALTCTL, Px4Mode.POSCTL, Px4Mode.STABILIZED}
_AUTO_MODES = {Px4Mode.AUTO_TAKEOFF, Px4Mode.AUTO_LOITER, Px4Mode.AUTO_LAND}
#: After "Failsafe activated": PX4 notices the loss this long after COM_OF_LOSS_T.
_FAILSAFE_LATENCY_S = 0.06
#: After an offboard-loss failsafe, setpoints this long bring OFFBOARD back.
_RESTORE_S = 0.3
_NAN = float("nan")


@dataclass(slots=True)
class _Setpoint:
    """An offboard setpoint: NaN marks what the type_mask ignores."""

    x: float = _NAN
    y: float = _NAN
    z: float = _NAN
    vx: float = _NAN
    vy: float = _NAN
    vz: float = _NAN
    yaw: float = _NAN
    yaw_rate: float = _NAN


class EmulatedPx4(EmulatedAutopilot):
    """PX4 1.14 with the SIH quadrotor (FIRMWARE-NOTES.md)."""

    FLAVOUR = Autopilot.PX4
    BOOT_DELAY_S = 1.35
    READY_DELAY_S = 8.0
    HOME = (47.397742, 8.545594, 488.0)  # PX4's default (Zurich)
    AUTOPILOT_TYPE = mavlink.MAV_AUTOPILOT_PX4
    REFUSAL = TEMPORARILY_REJECTED
    FORCE_ARM_CODE = float(FORCE_ARM_DISARM)
    DISARM_IN_AIR_TEXT = "Disarming denied: not landed"
    SET_MODE_ACK = mavlink.MAV_CMD_DO_SET_MODE
    PARAM_INTS_BYTEWISE = True
    #: PX4 keeps HEARTBEAT at 1 Hz.
    FIXED_RATE = frozenset({mavlink.MAVLINK_MSG_ID_HEARTBEAT})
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
        "COM_OF_LOSS_T": (1.0, PARAM_REAL32),
        "COM_OBL_RC_ACT": (0.0, PARAM_INT32),
        "COM_DISARM_LAND": (2.0, PARAM_REAL32),
        "COM_DISARM_PRFLT": (10.0, PARAM_REAL32),
        "MIS_TAKEOFF_ALT": (2.5, PARAM_REAL32),
        "NAV_MC_ALT_RAD": (0.8, PARAM_REAL32),
        "MPC_TKO_SPEED": (1.5, PARAM_REAL32),
        "MPC_TKO_RAMP_T": (3.0, PARAM_REAL32),
        "MPC_LAND_SPEED": (0.7, PARAM_REAL32),
        "MPC_Z_VEL_MAX_DN": (1.0, PARAM_REAL32),
        "MPC_LAND_ALT1": (10.0, PARAM_REAL32),
        "MPC_LAND_ALT2": (5.0, PARAM_REAL32),
        # The crawl: SIH measures the distance to the ground (its flights
        # slow to 0.2-0.3 m/s for the last metre, FlightTaskAuto's
        # _prepareLandSetpoints).
        "MPC_LAND_ALT3": (1.0, PARAM_REAL32),
        "MPC_LAND_CRWL": (0.3, PARAM_REAL32),
        "MAV_SYS_ID": (1.0, PARAM_INT32),
    }

    def __init__(self, settings: AutopilotSettings, vehicle: Quadrotor, now: float):
        """Power on in AUTO.LOITER, disarmed."""
        super().__init__(settings, vehicle, now)
        self.params["MAV_SYS_ID"].value = float(settings.system_id)
        self.mode = Px4Mode.AUTO_LOITER
        self.failsafe = False
        self._setpoint_value = _Setpoint()
        self._last_setpoint_s = -math.inf
        self._stream_since_s = -math.inf
        self._offboard_failsafe = False
        self._hold_pos = (0.0, 0.0, 0.0)
        self._takeoff_height_m = 2.5
        self._landed_since_s: float | None = None

    @property
    def mode_name(self) -> str:
        """Return the navigation state as PX4 names it."""
        return self.mode.name.replace("AUTO_", "AUTO.", 1)

    @property
    def custom_mode(self) -> int:
        """Return main_mode << 16 | sub_mode << 24."""
        return int(self.mode)

    def _base_mode(self) -> int:
        base = FLAG_CUSTOM
        if self.armed:
            base |= FLAG_ARMED
        if self.mode in _AUTO_MODES or self.mode == Px4Mode.OFFBOARD:
            base |= FLAG_AUTO | FLAG_STABILIZE | FLAG_GUIDED
        elif self.mode == Px4Mode.POSCTL:
            base |= FLAG_MANUAL | FLAG_STABILIZE | FLAG_GUIDED
        else:
            base |= FLAG_MANUAL | FLAG_STABILIZE
        return base

    def _system_status(self) -> int:
        if self.failsafe:
            return STATE_CRITICAL
        return ACTIVE if self.armed else STANDBY

    def _prearm_present(self) -> int:
        return 0  # as measured: only "health" carries the pre-arm bit

    def _version(self) -> int:
        return (1 << 24) | (14 << 16) | (0 << 8) | 0xFF

    def _taking_off(self) -> bool:
        return self.mode == Px4Mode.AUTO_TAKEOFF

    def _landing(self) -> bool:
        return self.mode == Px4Mode.AUTO_LAND

    @property
    def offboard_signal(self) -> bool:
        """Return whether setpoints are streaming (within COM_OF_LOSS_T)."""
        return self._t - self._last_setpoint_s <= self.param("COM_OF_LOSS_T")

    # -- modes and commands ------------------------------------------------------

    def _do_set_mode(
        self, custom_mode: float, custom_sub_mode: float, now: float
    ) -> int:
        mode = Px4Mode.from_main_sub(int(custom_mode), int(custom_sub_mode))
        return UNSUPPORTED if mode is None else self.set_mode(mode, now)

    def _set_mode_message(self, base_mode: int, custom_mode: int, now: float) -> int:
        main = (custom_mode >> 16) & 0xFF
        sub = (custom_mode >> 24) & 0xFF
        mode = Px4Mode.from_main_sub(main, sub)
        return UNSUPPORTED if mode is None else self.set_mode(mode, now)

    def _land(self, now: float) -> int:
        return self.set_mode(Px4Mode.AUTO_LAND, now)

    def set_mode(self, mode: Px4Mode, now: float) -> int:
        """Switch the navigation state as the user asked; return a MAV_RESULT."""
        if mode == self.mode:
            return ACCEPTED
        # Disarmed, any mode may be selected; armed, its requirements apply.
        if self.armed:
            if mode == Px4Mode.OFFBOARD and not self.offboard_signal:
                self._text(CRITICAL, "Switching to Offboard is currently not possible")
                return TEMPORARILY_REJECTED
            if mode in _MANUAL_MODES:
                self._text(CRITICAL, "No manual control input")
                return TEMPORARILY_REJECTED
        self._enter(mode)
        return ACCEPTED

    def _enter(self, mode: Px4Mode) -> None:
        self.mode = mode
        self.failsafe = self.failsafe and mode in _MANUAL_MODES
        # AUTO.LOITER holds, AUTO.LAND lands, where the vehicle can stop
        # (PX4 SITL lands where it is, not at the take-off point).
        if mode in (Px4Mode.AUTO_LOITER, Px4Mode.AUTO_LAND):
            self._hold_pos = self._stopping_point()

    def _on_armed(self, now: float) -> None:
        s = self.vehicle.state
        self._hold_pos = (s.north_m, s.east_m, s.down_m)

    def _arm_refusal(self) -> str | None:
        if not self.ready:
            return "Arming denied: resolve system health failures"
        if self.mode == Px4Mode.OFFBOARD and not self.offboard_signal:
            return "Arming denied: no offboard setpoint stream"
        if self.mode in _MANUAL_MODES:
            return "Arming denied: No manual control input"
        if self.mode == Px4Mode.AUTO_LAND:
            return "Arming denied: mode does not allow arming"
        return None

    def _on_disarmed(self) -> None:
        self.failsafe = False

    def _takeoff(self, param7: float, now: float) -> int:
        """MAV_CMD_NAV_TAKEOFF: param7 AMSL, NaN for MIS_TAKEOFF_ALT above home."""
        altitude_amsl_m = param7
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

    def _takes_setpoint(self, msg: Message) -> bool:
        return bool(msg.target_system == self.system_id)  # not broadcast

    def _handle_setpoint(self, msg: Message, now: float) -> None:
        """MavlinkReceiver::handle_message_set_position_target_local_ned."""
        frame = msg.coordinate_frame
        if frame not in (FRAME_LOCAL_NED, FRAME_BODY_NED):
            self._text(
                CRITICAL,
                f"SET_POSITION_TARGET_LOCAL_NED coordinate frame {frame} unsupported",
            )
            return
        mask = msg.type_mask
        sp = _Setpoint()
        s = self.vehicle.state

        def pick(bit: int, value: float) -> float:
            return _NAN if mask & bit else float(value)

        sp.x, sp.y, sp.z = pick(1, msg.x), pick(2, msg.y), pick(4, msg.z)
        sp.vx, sp.vy, sp.vz = pick(8, msg.vx), pick(16, msg.vy), pick(32, msg.vz)
        sp.yaw = pick(YAW_BIT, msg.yaw)
        sp.yaw_rate = pick(YAW_RATE_BIT, msg.yaw_rate)
        if frame == FRAME_BODY_NED:
            if math.isfinite(sp.vx) or math.isfinite(sp.vy):
                sp.vx, sp.vy = rotate(sp.vx, sp.vy, s.yaw_rad)
            if math.isfinite(sp.x) or math.isfinite(sp.y):
                bx, by = rotate(sp.x, sp.y, s.yaw_rad)
                sp.x, sp.y = bx + s.north_m, by + s.east_m
            if math.isfinite(sp.z):
                sp.z += s.down_m
            if math.isfinite(sp.yaw):
                sp.yaw = wrap_pi(sp.yaw + s.yaw_rad)
        accel = (mask & ACC_BITS) != ACC_BITS
        if accel and mask & FORCE_BIT:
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
        k = POSITION_GAIN_PER_S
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
            > self.param("COM_OF_LOSS_T") + _FAILSAFE_LATENCY_S
        ):
            self._offboard_lost()
        elif (
            self._offboard_failsafe
            and self.failsafe
            and self.offboard_signal
            and now - self._stream_since_s >= _RESTORE_S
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
