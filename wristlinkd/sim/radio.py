"""The pilot's radio as ArduCopter reads it, sans I/O.

SITL's radio input idles with the sticks centred and the throttle down
(1000 us); RC_CHANNELS_OVERRIDE replaces channels until RC_OVERRIDE_TIME
has passed without a refresh (0: overrides off, < 0: no expiry), as ArduPilot's
``RC_Channels::set_override`` does: on channels 1-8, 0 releases and 65535
leaves alone; on 9-18, 0 and 65535 leave alone and 65534 releases. The sticks
then read as ArduCopter's ``RC_Channel`` and ``get_pilot_desired_*`` read
them (a 20 us dead zone, THR_DZ, PILOT_SPEED_UP/DN, ANGLE_MAX). PX4 ignores
RC_CHANNELS_OVERRIDE, so only :mod:`wristlinkd.sim.arducopter` has one.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from wristlinkd.core.clock import Clock
from wristlinkd.sim.wire import UINT16_MAX, Message

__all__ = ["Radio"]

#: The radio's idle input in SITL: sticks centred, throttle down.
_IDLE_US = (1500, 1500, 1000, 1500, 1500, 1500, 1500, 1500)
#: ArduCopter's pilot yaw rate at full stick (ACRO_Y_RATE's default).
_YAW_RATE_RAD_S = math.radians(202.5)


class Radio:
    """Eighteen RC channels: the idle input, overridden by the GCS."""

    def __init__(
        self, param: Callable[[str], float], clock: Clock, hover_throttle: float
    ) -> None:
        """Read parameters with ``param`` and the time (simulated s) from ``clock``."""
        self._param = param
        self._clock = clock
        self._hover_throttle = hover_throttle
        self._override: dict[int, tuple[int, float]] = {}

    def override(self, msg: Message, now: float) -> None:
        """Take the channels of an (accepted) RC_CHANNELS_OVERRIDE."""
        for ch in range(1, 19):
            value = getattr(msg, f"chan{ch}_raw", UINT16_MAX)
            if ch <= 8:
                if value == UINT16_MAX:
                    continue
                if value == 0:
                    self._override.pop(ch, None)
                    continue
            else:
                if value in (0, UINT16_MAX):
                    continue
                if value == UINT16_MAX - 1:
                    self._override.pop(ch, None)
                    continue
            self._override[ch] = (int(value), now)

    def pwm(self, channel: int) -> int:
        """Return the effective PWM of an RC channel (1-based): override or radio."""
        timeout = self._param("RC_OVERRIDE_TIME")
        held = self._override.get(channel)
        if held is not None and timeout != 0:
            value, since = held
            if timeout < 0 or self._clock() - since < timeout:
                return value
        return _IDLE_US[channel - 1] if channel <= len(_IDLE_US) else 0

    def stick(self, channel: int) -> float:
        """Return a centred stick in -1..1 after the 20 us dead zone."""
        offset = self.pwm(channel) - 1500
        dz = 20
        if abs(offset) <= dz:
            return 0.0
        span = 500 - dz
        value = (offset - math.copysign(dz, offset)) / span
        return max(-1.0, min(1.0, value))

    def throttle_in(self) -> float:
        """Return the throttle stick as ArduPilot's control_in, 0..1000."""
        return max(0.0, min(1000.0, float(self.pwm(3) - 1000)))

    def throttle_zero(self) -> bool:
        """Return whether the throttle stick is down."""
        return self.throttle_in() <= 30.0

    def climb_rate_m_s(self) -> float:
        """Return get_pilot_desired_climb_rate (m/s, up positive)."""
        thr = self.throttle_in()
        mid = 500.0
        dz = self._param("THR_DZ")
        up = self._param("PILOT_SPEED_UP") / 100.0
        down = self._param("PILOT_SPEED_DN") / 100.0 or up
        if thr < mid - dz:
            return down * (thr - (mid - dz)) / (mid - dz)
        if thr > mid + dz:
            return up * (thr - (mid + dz)) / (1000.0 - (mid + dz))
        return 0.0

    def throttle(self) -> float:
        """Return get_pilot_desired_throttle: mid stick is the hover throttle."""
        thr = self.throttle_in() / 1000.0
        hover = self._hover_throttle
        if thr <= 0.5:
            return thr / 0.5 * hover
        return hover + (thr - 0.5) / 0.5 * (1.0 - hover)

    def lean(self) -> tuple[float, float, float]:
        """Return (roll, pitch, yaw rate) the sticks ask for (radians, rad/s)."""
        angle_max = math.radians(self._param("ANGLE_MAX") / 100.0)
        return (
            angle_max * self.stick(1),
            angle_max * self.stick(2),
            self.yaw_rate_rad_s(),
        )

    def yaw_rate_rad_s(self) -> float:
        """Return the yaw rate the yaw stick asks for."""
        return _YAW_RATE_RAD_S * self.stick(4)
