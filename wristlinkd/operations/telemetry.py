"""Decoded vehicle messages -> :class:`VehicleTelemetry`, shared by both backends.

Readiness (issue 5, FIRMWARE-NOTES.md):

* ArduCopter refuses GUIDED and arming ("Need Position Estimate") for about
  40 s after boot. The reliable signal is ``EKF_STATUS_REPORT.flags`` with
  EKF_POS_HORIZ_ABS set and EKF_CONST_POS_MODE clear (0xa7 -> 0x33f); the
  SYS_STATUS pre-arm bit flickers healthy too early and is not used.
* PX4 sets MAV_SYS_STATUS_PREARM_CHECK in SYS_STATUS
  ``onboard_control_sensors_health`` once it can arm (7.6-9 s on SIH).

Height above home comes from GLOBAL_POSITION_INT.relative_alt while it is
fresh, else from LOCAL_POSITION_NED (minus HOME_POSITION's local z when
known). Airborne comes from EXTENDED_SYS_STATE.landed_state when the
autopilot sends it, else "armed and above 0.3 m".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from wristlinkd.core.telemetry import VehicleTelemetry
from wristlinkd.operations.messages import (
    Attitude,
    BatteryStatus,
    EkfStatus,
    ExtendedSysState,
    GlobalPosition,
    Heartbeat,
    HomePosition,
    LocalPosition,
    PositionTarget,
    SysStatus,
    VehicleMessage,
)
from wristlinkd.operations.modes import Autopilot, mode_name

__all__ = [
    "MAV_LANDED_STATE_IN_AIR",
    "MAV_LANDED_STATE_ON_GROUND",
    "PositionTargetEcho",
    "TelemetryTracker",
]

EKF_POS_HORIZ_ABS = 16
EKF_CONST_POS_MODE = 128
MAV_SYS_STATUS_PREARM_CHECK = 0x10000000
MAV_LANDED_STATE_ON_GROUND = 1
MAV_LANDED_STATE_IN_AIR = 2
#: GLOBAL_POSITION_INT older than this no longer gives the height.
_GLOBAL_FRESH_S = 3.0
#: Without EXTENDED_SYS_STATE, armed and above this height counts as airborne.
_AIRBORNE_HEIGHT_M = 0.3


@dataclass(frozen=True, slots=True)
class PositionTargetEcho:
    """What the autopilot says it is following (POSITION_TARGET_LOCAL_NED)."""

    time_s: float
    frame: int
    type_mask: int
    velocity_ned_m_s: tuple[float, float, float]


class TelemetryTracker:
    """Keep the latest value of everything :class:`VehicleTelemetry` holds."""

    def __init__(self, autopilot: Autopilot) -> None:
        self.autopilot = autopilot
        self.custom_mode: int | None = None
        self.armed = False
        self.system_status = 0
        self.ekf_flags: int | None = None
        self.sensors_health: int | None = None
        self.landed_state: int | None = None
        self.battery_fraction: float | None = None
        self.yaw_rad: float | None = None
        self.local_ned_m: tuple[float, float, float] | None = None
        self.velocity_ned_m_s: tuple[float, float, float] | None = None
        self.relative_alt_m: float | None = None
        #: Home AMSL as the latest GLOBAL_POSITION_INT implies (alt minus
        #: relative_alt), and when it arrived: PX4 moves its home while it
        #: sits disarmed and sets it again where it arms.
        self.global_home_amsl_m: float | None = None
        self.global_time_s = -math.inf
        self.home_amsl_m: float | None = None
        self._home_from_home_position = False
        self.home_local_ned_m: tuple[float, float, float] | None = None
        self.echo: PositionTargetEcho | None = None

    @property
    def mode(self) -> str:
        """Return the current flight mode's name (``""`` before a heartbeat)."""
        if self.custom_mode is None:
            return ""
        return mode_name(self.autopilot, self.custom_mode)

    def update(self, msg: VehicleMessage, now: float) -> bool:
        """Apply one decoded message; return whether a state flag changed.

        State flags (armed, mode, readiness, airborne) go to the core at once;
        the rest waits for the telemetry rate.
        """
        before = self._flags()
        match msg:
            case Heartbeat():
                self.custom_mode = msg.custom_mode
                self.armed = msg.armed
                self.system_status = msg.system_status
            case SysStatus():
                self.sensors_health = msg.sensors_health
                if msg.battery_remaining >= 0:
                    self.battery_fraction = min(1.0, msg.battery_remaining / 100.0)
            case BatteryStatus():
                if msg.battery_remaining >= 0:
                    self.battery_fraction = min(1.0, msg.battery_remaining / 100.0)
            case EkfStatus():
                self.ekf_flags = msg.flags
            case Attitude():
                if math.isfinite(msg.yaw_rad):
                    self.yaw_rad = math.remainder(msg.yaw_rad, math.tau)
            case LocalPosition():
                position = (msg.x_m, msg.y_m, msg.z_m)
                velocity = (msg.vx_m_s, msg.vy_m_s, msg.vz_m_s)
                if all(math.isfinite(v) for v in (*position, *velocity)):
                    self.local_ned_m = position
                    self.velocity_ned_m_s = velocity
            case GlobalPosition():
                self.relative_alt_m = msg.relative_alt_mm / 1000.0
                self.global_time_s = now
                self.global_home_amsl_m = (msg.alt_mm - msg.relative_alt_mm) / 1000.0
                if not self._home_from_home_position:
                    self.home_amsl_m = self.global_home_amsl_m
            case HomePosition():
                self.home_amsl_m = msg.altitude_mm / 1000.0
                self._home_from_home_position = True
                home = (msg.x_m, msg.y_m, msg.z_m)
                if all(math.isfinite(v) for v in home):
                    self.home_local_ned_m = home
            case ExtendedSysState():
                self.landed_state = msg.landed_state or None
            case PositionTarget():
                velocity = (msg.vx_m_s, msg.vy_m_s, msg.vz_m_s)
                if all(math.isfinite(v) for v in velocity):
                    self.echo = PositionTargetEcho(
                        now, msg.frame, msg.type_mask, velocity
                    )
            case _:
                return False
        return self._flags() != before

    def forget_readiness(self) -> None:
        """Drop what readiness rests on (the link was lost: the autopilot may
        reboot and need its position estimate again, ~40 s on ArduCopter)."""
        self.ekf_flags = None
        self.sensors_health = None
        self.echo = None

    def height_m(self, now: float) -> float | None:
        """Return the height above home, positive up."""
        if self.relative_alt_m is not None and now - self.global_time_s <= (
            _GLOBAL_FRESH_S
        ):
            return self.relative_alt_m
        if self.local_ned_m is None:
            return self.relative_alt_m
        home_down = self.home_local_ned_m[2] if self.home_local_ned_m else 0.0
        return home_down - self.local_ned_m[2]

    def airborne(self, now: float) -> bool:
        """Return whether the vehicle flies."""
        if self.landed_state is not None:
            return self.landed_state != MAV_LANDED_STATE_ON_GROUND
        height = self.height_m(now)
        return self.armed and height is not None and height > _AIRBORNE_HEIGHT_M

    def readiness(self) -> tuple[bool, str]:
        """Return whether the autopilot would arm now, and why not."""
        if self.autopilot is Autopilot.ARDUPILOT:
            flags = self.ekf_flags
            if (
                flags is not None
                and flags & EKF_POS_HORIZ_ABS
                and not flags & EKF_CONST_POS_MODE
            ):
                return True, ""
            return False, "waiting for position"
        health = self.sensors_health
        if health is not None and health & MAV_SYS_STATUS_PREARM_CHECK:
            return True, ""
        return False, "waiting for pre-arm checks"

    def snapshot(self, now: float, link_ok: bool, heard: bool) -> VehicleTelemetry:
        """Return the telemetry as the core sees it."""
        if not heard:
            ready, reason = False, "no heartbeat yet"
        elif not link_ok:
            ready, reason = False, "vehicle link lost"
        else:
            ready, reason = self.readiness()
        position = self.local_ned_m
        if position is not None and self.home_local_ned_m is not None:
            home = self.home_local_ned_m
            position = (
                position[0] - home[0],
                position[1] - home[1],
                position[2] - home[2],
            )
        return VehicleTelemetry(
            position_ned_m=position,
            height_m=self.height_m(now),
            yaw_rad=self.yaw_rad,
            velocity_ned_m_s=self.velocity_ned_m_s,
            armed=self.armed,
            airborne=self.airborne(now),
            mode=self.mode,
            battery_fraction=self.battery_fraction,
            link_ok=link_ok,
            ready=ready,
            ready_reason=reason,
        )

    def _flags(self) -> tuple[object, ...]:
        return (
            self.custom_mode,
            self.armed,
            self.readiness(),
            self.landed_state,
        )
