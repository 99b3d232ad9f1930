"""The teleoperation control law: watch pose to body velocity and yaw rate.

SPEC "Teleoperation control law": ``vx = Kr * theta_r``, ``vy = Kp * theta_p``
(eq. 1) in the paper's body frame (x forward, y left), and ``yaw_rate =
Ky * (theta_y - phi)`` (eq. 2) with the angle difference wrapped to [-pi, pi].

On top of the paper:

* a deadband around the neutral pose, with the gain chosen so the comfortable
  maximum forearm angle still gives the maximum speed:
  ``K = max_speed_m_s / (max_forearm_angle_rad - deadband_rad)``;
* clamps to the configured maxima, which are themselves under hard ceilings;
* slew limits (maximum acceleration) while a motion state is active. Leaving a
  motion state outputs exactly zero at once: the autopilot brakes the vehicle
  itself, and a hold must never wait on a ramp (STYLE.md section 5).
* a yaw "zero": the watch's yaw is relative, so the offset between the watch's
  yaw and the vehicle's heading is captured when teleoperation starts;
* a tilt "zero" (``zero_tilt_on_engage``, on by default): the roll and pitch
  the forearm has when teleoperation starts are its neutral pose, so a watch
  worn a little rotated does not fly the vehicle off at once. Off, eq. 1 uses
  the absolute angles as the paper does.
* the altitude envelope ``[hm, hM]``: vertical commands never push further out
  of it (:func:`vertical_speed_m_s`), and Fly up / Fly down stop
  :data:`ENVELOPE_MARGIN_M` inside it, so that the height the autopilot
  reports stays inside it too (measured on ArduCopter and PX4 SITL).

Yaw sign: the watch's yaw is counter-clockwise positive (ENU), MAVLink's
vehicle yaw is clockwise positive (NED). The law works counter-clockwise
positive throughout and converts the vehicle's yaw on the way in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from wristlinkd.core.effects import ZERO_SETPOINT, SetpointFlu
from wristlinkd.core.errors import UsageError
from wristlinkd.core.signals import Euler

__all__ = [
    "ENVELOPE_MARGIN_M",
    "HARD_MAX_ACCEL_M_S2",
    "HARD_MAX_SPEED_M_S",
    "HARD_MAX_VERTICAL_SPEED_M_S",
    "HARD_MAX_YAW_ACCEL_RAD_S2",
    "HARD_MAX_YAW_RATE_RAD_S",
    "ControlLaw",
    "ControlSettings",
    "EnvelopeSettings",
    "Motion",
    "slew",
    "tilt_speed_m_s",
    "vertical_speed_m_s",
    "wrap_angle_rad",
    "yaw_rate_rad_s",
]

#: Ceilings no configuration may exceed (checked at load, here and in config).
HARD_MAX_SPEED_M_S = 15.0
HARD_MAX_VERTICAL_SPEED_M_S = 5.0
HARD_MAX_YAW_RATE_RAD_S = math.pi
HARD_MAX_ACCEL_M_S2 = 20.0
HARD_MAX_YAW_ACCEL_RAD_S2 = 20.0
#: Fly up aims this far below hM, Fly down this far above hm (at most a
#: quarter of the envelope). A climb commanded to stop exactly at hM peaked
#: 0.1-0.3 m above it on real firmware (ArduCopter 4.7, PX4 v1.14 SITL: the
#: vehicle's response lag, and PX4's height estimate wandering by tenths of a
#: metre in a velocity hold); tests/firmware checks the peak stays below hM.
ENVELOPE_MARGIN_M = 0.4


class Motion(Enum):
    """What a state asks of the vehicle: a column of the transition table."""

    NONE = "none"  # exactly zero; the vehicle holds or stays landed
    POSE = "pose"  # teleoperation: velocity and yaw rate from the watch pose
    CLIMB = "climb"  # constant climb, stopping at hM
    DESCEND = "descend"  # constant descent, stopping at hm
    MANOEUVRE = "manoeuvre"  # the vehicle flies a manoeuvre itself (a flip)


def _positive(name: str, value: float, ceiling: float = math.inf) -> None:
    if not (math.isfinite(value) and 0.0 < value <= ceiling):
        raise UsageError(f"{name} must be finite, > 0 and <= {ceiling}; got {value}")


@dataclass(frozen=True, slots=True)
class ControlSettings:
    """Gains and limits of the control law (validated on construction).

    Attributes:
        max_forearm_angle_rad: the largest comfortable roll / pitch; it gives
            ``max_speed_m_s``.
        deadband_rad: roll / pitch below this command nothing.
        max_speed_m_s: clamp on each horizontal velocity component.
        k_yaw: Ky of eq. 2, 1/s.
        max_yaw_rate_rad_s: clamp on the yaw rate.
        climb_speed_m_s: Fly up's constant vertical speed.
        descent_speed_m_s: Fly down's constant vertical speed.
        max_accel_m_s2: slew limit on each velocity component.
        max_yaw_accel_rad_s2: slew limit on the yaw rate.
        k_height: 1/s; the vertical speed is limited to ``k_height`` times the
            distance to where Fly up / Fly down stop (ENVELOPE_MARGIN_M
            inside the envelope), so they stop smoothly.
        zero_tilt_on_engage: take the roll / pitch at engagement as neutral.
    """

    max_forearm_angle_rad: float = 0.6
    deadband_rad: float = 0.08
    max_speed_m_s: float = 2.0
    k_yaw: float = 1.2
    max_yaw_rate_rad_s: float = 0.8
    climb_speed_m_s: float = 0.6
    descent_speed_m_s: float = 0.6
    max_accel_m_s2: float = 3.0
    max_yaw_accel_rad_s2: float = 3.0
    k_height: float = 1.0
    zero_tilt_on_engage: bool = True

    def __post_init__(self) -> None:
        _positive("max_forearm_angle_rad", self.max_forearm_angle_rad, math.pi / 2)
        if not (math.isfinite(self.deadband_rad) and self.deadband_rad >= 0.0):
            raise UsageError("deadband_rad must be finite and >= 0")
        if self.deadband_rad >= self.max_forearm_angle_rad:
            raise UsageError("deadband_rad must be below max_forearm_angle_rad")
        _positive("max_speed_m_s", self.max_speed_m_s, HARD_MAX_SPEED_M_S)
        _positive("k_yaw", self.k_yaw, 20.0)
        _positive(
            "max_yaw_rate_rad_s", self.max_yaw_rate_rad_s, HARD_MAX_YAW_RATE_RAD_S
        )
        _positive("climb_speed_m_s", self.climb_speed_m_s, HARD_MAX_VERTICAL_SPEED_M_S)
        _positive(
            "descent_speed_m_s", self.descent_speed_m_s, HARD_MAX_VERTICAL_SPEED_M_S
        )
        _positive("max_accel_m_s2", self.max_accel_m_s2, HARD_MAX_ACCEL_M_S2)
        _positive(
            "max_yaw_accel_rad_s2", self.max_yaw_accel_rad_s2, HARD_MAX_YAW_ACCEL_RAD_S2
        )
        _positive("k_height", self.k_height, 20.0)

    @property
    def k_tilt(self) -> float:
        """Return Kr = Kp of eq. 1 (m/s per rad beyond the deadband)."""
        return self.max_speed_m_s / (self.max_forearm_angle_rad - self.deadband_rad)


@dataclass(frozen=True, slots=True)
class EnvelopeSettings:
    """The altitude envelope hm < h < hM (SPEC "Haptic feedback").

    Attributes:
        min_height_m: hm, kept in every state while airborne.
        max_height_m: hM.
        bounded_above: indoors both bounds hold; outdoors only ``h >= hm`` may
            be kept (then Fly up climbs without stopping at hM).
    """

    min_height_m: float = 1.0
    max_height_m: float = 10.0
    bounded_above: bool = True

    def __post_init__(self) -> None:
        if not (math.isfinite(self.min_height_m) and self.min_height_m >= 0.0):
            raise UsageError("min_height_m must be finite and >= 0")
        if not (
            math.isfinite(self.max_height_m) and self.max_height_m > self.min_height_m
        ):
            raise UsageError("max_height_m must be finite and above min_height_m")


def wrap_angle_rad(angle_rad: float) -> float:
    """Return ``angle_rad`` wrapped into [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def tilt_speed_m_s(angle_rad: float, settings: ControlSettings) -> float:
    """Return one horizontal component of SPEC eq. 1, with deadband and clamp.

    The angle is first limited to [-pi/2, pi/2] (the paper's range). A
    non-finite angle commands nothing: ``min(pi/2, nan)`` is ``pi/2``, so the
    clamp alone would turn a NaN into full speed.
    """
    if not math.isfinite(angle_rad):
        return 0.0
    angle = max(-math.pi / 2, min(math.pi / 2, angle_rad))
    beyond = abs(angle) - settings.deadband_rad
    if beyond <= 0.0:
        return 0.0
    speed = min(settings.k_tilt * beyond, settings.max_speed_m_s)
    return math.copysign(speed, angle)


def yaw_rate_rad_s(watch_yaw_rad: float, vehicle_yaw_rad: float, k_yaw: float) -> float:
    """Return the yaw-rate command of SPEC eq. 2, error wrapped to [-pi, pi].

    Both yaws are counter-clockwise positive; the result is unclamped.
    """
    return k_yaw * wrap_angle_rad(watch_yaw_rad - vehicle_yaw_rad)


def vertical_speed_m_s(
    motion: Motion,
    height_m: float | None,
    envelope: EnvelopeSettings,
    settings: ControlSettings,
) -> float:
    """Return the vertical speed (positive up) that a motion asks for.

    The envelope holds in every motion: the result is never positive at or
    above hM (when bounded above) and never negative at or below hm. Fly up
    slows to a stop at hM - margin, Fly down at hm + margin (margin =
    :data:`ENVELOPE_MARGIN_M`, at most a quarter of the envelope); outside
    the envelope every motion heads back in. With the height unknown,
    nothing vertical is commanded.
    """
    if height_m is None or not math.isfinite(height_m):
        return 0.0
    k = settings.k_height
    top = envelope.max_height_m if envelope.bounded_above else math.inf
    bottom = envelope.min_height_m
    up_limit = settings.climb_speed_m_s
    down_limit = settings.descent_speed_m_s
    margin = min(ENVELOPE_MARGIN_M, 0.25 * (envelope.max_height_m - bottom))
    if motion is Motion.CLIMB:
        if top == math.inf:
            speed = up_limit
        elif height_m > top:
            speed = k * (top - height_m)
        else:
            speed = k * max(0.0, top - margin - height_m)
    elif motion is Motion.DESCEND:
        if height_m < bottom:
            speed = k * (bottom - height_m)
        else:
            speed = -k * max(0.0, height_m - bottom - margin)
    elif motion is Motion.POSE:
        # Teleoperation commands no vertical motion, except back into the envelope.
        if height_m > top:
            speed = k * (top - height_m)
        elif height_m < bottom:
            speed = k * (bottom - height_m)
        else:
            speed = 0.0
    else:
        return 0.0
    speed = max(-down_limit, min(up_limit, speed))
    if height_m >= top:
        speed = min(speed, 0.0)
    if height_m <= bottom:
        speed = max(speed, 0.0)
    return speed


def slew(previous: float, target: float, max_step: float) -> float:
    """Return ``target`` moved no more than ``max_step`` away from ``previous``."""
    return max(previous - max_step, min(previous + max_step, target))


class ControlLaw:
    """The stateful control law: eq. 1-2 plus slew limits and the yaw zero.

    One instance per pilot session; only the control task calls it.
    """

    def __init__(self, settings: ControlSettings, envelope: EnvelopeSettings) -> None:
        self.settings = settings
        self.envelope = envelope
        self._last = ZERO_SETPOINT
        self._yaw_offset_rad: float | None = None
        self._tilt_zero_rad = (0.0, 0.0)
        self._references_ok = True

    def engage(
        self,
        watch_yaw_rad: float | None,
        vehicle_yaw_ned_rad: float | None,
        tilt_rad: tuple[float, float] | None = None,
    ) -> None:
        """Capture the yaw zero (and the tilt zero) as teleoperation starts.

        The yaw zero makes the watch's yaw now equal the vehicle's heading
        (SPEC: "a calibration / zero step"); without either yaw it stays
        unset and no yaw rate is given. With ``zero_tilt_on_engage``, the
        forearm's ``(roll, pitch)`` now becomes the neutral pose.
        """
        self._last = ZERO_SETPOINT
        zero = self.settings.zero_tilt_on_engage and tilt_rad is not None
        self._tilt_zero_rad = tilt_rad if zero and tilt_rad is not None else (0.0, 0.0)
        # A reference that is not finite would poison every later command:
        # command nothing until the next engagement brings finite ones.
        self._references_ok = _finite(
            watch_yaw_rad, vehicle_yaw_ned_rad, *tilt_rad or ()
        )
        if watch_yaw_rad is None or vehicle_yaw_ned_rad is None:
            self._yaw_offset_rad = None
            return
        self._yaw_offset_rad = wrap_angle_rad(watch_yaw_rad + vehicle_yaw_ned_rad)

    def reset(self) -> None:
        """Forget the previous output (the next motion starts from rest)."""
        self._last = ZERO_SETPOINT

    def command(
        self,
        motion: Motion,
        pose: Euler | None,
        height_m: float | None,
        vehicle_yaw_ned_rad: float | None,
        dt_s: float,
    ) -> SetpointFlu:
        """Return the setpoint for one control tick.

        Args:
            motion: what the current state asks for.
            pose: the latest fresh watch orientation (``None`` if there is none).
            height_m: the vehicle's height above home, if known.
            vehicle_yaw_ned_rad: the vehicle's yaw as MAVLink reports it
                (clockwise positive), if known.
            dt_s: time since the previous tick, for the slew limits.

        Returns:
            Exactly zero for :attr:`Motion.NONE` and :attr:`Motion.MANOEUVRE`,
            and whenever an input (or a reference captured by :meth:`engage`)
            is NaN or infinite: it fails closed; otherwise a clamped,
            slew-limited setpoint.

        Raises:
            UsageError: if ``dt_s`` is negative or not finite.
        """
        if not (math.isfinite(dt_s) and dt_s >= 0.0):
            raise UsageError(f"dt_s must be finite and >= 0, got {dt_s}")
        inputs_ok = self._references_ok and _finite(
            height_m,
            vehicle_yaw_ned_rad,
            *((pose.roll_rad, pose.pitch_rad, pose.yaw_rad) if pose else ()),
        )
        if motion in (Motion.NONE, Motion.MANOEUVRE) or not inputs_ok:
            self._last = ZERO_SETPOINT
            return ZERO_SETPOINT
        s = self.settings
        forward = left = yaw_rate = 0.0
        if motion is Motion.POSE and pose is not None:
            roll0, pitch0 = self._tilt_zero_rad
            forward = tilt_speed_m_s(wrap_angle_rad(pose.roll_rad - roll0), s)
            left = tilt_speed_m_s(pose.pitch_rad - pitch0, s)
            if self._yaw_offset_rad is not None and vehicle_yaw_ned_rad is not None:
                watch_yaw = wrap_angle_rad(pose.yaw_rad - self._yaw_offset_rad)
                raw = yaw_rate_rad_s(watch_yaw, -vehicle_yaw_ned_rad, s.k_yaw)
                yaw_rate = max(-s.max_yaw_rate_rad_s, min(s.max_yaw_rate_rad_s, raw))
        up = vertical_speed_m_s(motion, height_m, self.envelope, s)
        step = s.max_accel_m_s2 * dt_s
        out = SetpointFlu(
            forward_m_s=slew(self._last.forward_m_s, forward, step),
            left_m_s=slew(self._last.left_m_s, left, step),
            up_m_s=_slew_vertical(self._last.up_m_s, up, step),
            yaw_rate_rad_s=slew(
                self._last.yaw_rate_rad_s, yaw_rate, s.max_yaw_accel_rad_s2 * dt_s
            ),
        )
        self._last = out
        return out


def _finite(*values: float | None) -> bool:
    """Return whether every value is ``None`` (unknown) or finite."""
    return all(v is None or math.isfinite(v) for v in values)


def _slew_vertical(previous: float, target: float, max_step: float) -> float:
    """Slew-limit a vertical command without ever crossing the envelope's sign.

    :func:`vertical_speed_m_s` forbids climbing at hM (target <= 0) and
    descending at hm (target >= 0); a ramp from the previous value must not
    undo that, so the sign rule wins over the ramp.
    """
    value = slew(previous, target, max_step)
    if target <= 0.0 < value or target >= 0.0 > value:
        return target if target != 0.0 else 0.0
    return value
