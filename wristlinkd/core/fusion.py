"""Orientation fusion per watch: :class:`ImuSample` -> :class:`SignalFrame`.

Which source gives the orientation, in order of preference
(watch-protocol.md section 4.3):

1. the watch's own fused quaternion ``quat`` (Android rotation vector, W3C
   ``AbsoluteOrientationSensor``, Core Motion attitude...);
2. otherwise x-io Fusion (``imufusion`` 1.3, the maintained AHRS the SPEC
   asks for) on gyroscope + accelerometer (+ magnetometer when sent), in the
   ENU earth convention of :mod:`wristlinkd.core.signals`;
3. with no gyroscope at all, tilt from the accelerometer (roll and pitch
   only, yaw 0), the best an accelerometer alone can do.

Linear acceleration is the watch's ``lin`` when sent, else ``acc`` minus the
gravity reaction of the chosen orientation (Fusion's own estimate on path 2,
a low-pass gravity estimate on path 3).

Yaw without a magnetometer drifts and has an arbitrary zero: it is relative,
and the control law re-zeroes it when teleoperation starts
(``ControlLaw.engage``); :meth:`WatchFusion.zero_yaw` does the same here for
callers who want the frame's yaw to start at 0.

Fusion's start-up (its first 3 s) converges the tilt fast and holds the
heading at 0, so a fresh watch reads yaw 0 for its first 3 s of samples.

Time step: from the watch's timestamps (data, not a clock). A non-positive
step (a repeat or a clock jump back) or one longer than ``max_gap_s`` (lost
samples, a paused watch) is replaced by the running nominal period, so one
bad timestamp never spins the estimate; the nominal period follows the
median-ish average of good steps.

Hot path: the input vectors are preallocated ``float64`` arrays filled
with scalars, imufusion's two results read back as lists: no numpy
operation runs per sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import imufusion
import numpy as np

from wristlinkd.core.errors import UsageError
from wristlinkd.core.signals import (
    GRAVITY_M_S2,
    Euler,
    ImuSample,
    SignalFrame,
    Vec3,
    euler_from_quaternion,
)

__all__ = ["FusionSettings", "WatchFusion", "gravity_in_watch_frame"]

_RAD_TO_DEG = 180.0 / math.pi


@dataclass(frozen=True, slots=True)
class FusionSettings:
    """Settings of :class:`WatchFusion`.

    Attributes:
        nominal_rate_hz: the rate assumed until the watch's own steps are seen.
        max_gap_s: a step longer than this is a gap, not integrated as such.
        gain: Fusion's accelerometer/magnetometer correction gain (x-io: 0.5).
        gyroscope_range_rad_s: the gyroscope's range (overrange -> recovery).
        acceleration_rejection_deg: Fusion's acceleration rejection threshold.
        magnetic_rejection_deg: Fusion's magnetic rejection threshold.
        recovery_s: Fusion's rejection timeout.
        tilt_time_constant_s: low-pass of the gravity estimate (no gyroscope).
    """

    nominal_rate_hz: float = 50.0
    max_gap_s: float = 0.25
    gain: float = 0.5
    gyroscope_range_rad_s: float = 34.9
    acceleration_rejection_deg: float = 10.0
    magnetic_rejection_deg: float = 10.0
    recovery_s: float = 5.0
    tilt_time_constant_s: float = 0.5

    def __post_init__(self) -> None:
        for name in (
            "nominal_rate_hz",
            "max_gap_s",
            "gain",
            "gyroscope_range_rad_s",
            "acceleration_rejection_deg",
            "magnetic_rejection_deg",
            "recovery_s",
            "tilt_time_constant_s",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise UsageError(f"{name} must be finite and > 0")


def gravity_in_watch_frame(quat_wxyz: tuple[float, float, float, float]) -> Vec3:
    """Return the gravity reaction (+g up, as an accelerometer at rest reads it).

    In the watch frame, for a watch->earth (ENU) quaternion: the third row of
    the rotation matrix times g.

    Raises:
        ValueError: if the quaternion has zero length.
    """
    w, x, y, z = quat_wxyz
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if n == 0.0 or not math.isfinite(n):
        raise ValueError("quaternion must have a finite, non-zero length")
    w, x, y, z = w / n, x / n, y / n, z / n
    g = GRAVITY_M_S2
    return (
        2.0 * (x * z - w * y) * g,
        2.0 * (y * z + w * x) * g,
        (1.0 - 2.0 * (x * x + y * y)) * g,
    )


def _sub(a: Vec3, b: Vec3) -> Vec3:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


class WatchFusion:
    """The fusion state of one watch (module docstring). Not thread-safe."""

    def __init__(self, settings: FusionSettings | None = None) -> None:
        self.settings = settings or FusionSettings()
        self._ahrs = imufusion.Ahrs()
        s = self.settings
        # imufusion 1.3.3's AhrsSettings constructor ignores its ``convention``
        # keyword (it stays NWU); attribute assignment is honoured, so use it.
        ahrs_settings = imufusion.AhrsSettings()
        ahrs_settings.convention = imufusion.CONVENTION_ENU
        ahrs_settings.sample_rate = s.nominal_rate_hz
        ahrs_settings.gain = s.gain
        ahrs_settings.gyroscope_range = s.gyroscope_range_rad_s * _RAD_TO_DEG
        ahrs_settings.acceleration_rejection = s.acceleration_rejection_deg
        ahrs_settings.magnetic_rejection = s.magnetic_rejection_deg
        ahrs_settings.rejection_timeout = s.recovery_s * s.nominal_rate_hz
        self._ahrs.set_settings(ahrs_settings)
        self._gyro_dps = np.zeros(3, dtype=np.float64)
        self._acc_g = np.zeros(3, dtype=np.float64)
        self._mag = np.zeros(3, dtype=np.float64)
        self._period_s = 1.0 / s.nominal_rate_hz
        self._last_t_ms: float | None = None
        self._yaw_offset_rad = 0.0
        self._gravity: Vec3 | None = None
        self.gaps = 0

    def reset(self) -> None:
        """Forget the orientation (a new watch session)."""
        self._ahrs.restart()
        self._last_t_ms = None
        self._gravity = None
        self._period_s = 1.0 / self.settings.nominal_rate_hz
        self._yaw_offset_rad = 0.0

    def zero_yaw(self, yaw_rad: float) -> None:
        """Make the current yaw ``yaw_rad`` read 0 from now on."""
        self._yaw_offset_rad += yaw_rad

    def _step_s(self, t_ms: float) -> float:
        """Return the integration step for a sample at watch time ``t_ms``."""
        last, self._last_t_ms = self._last_t_ms, t_ms
        if last is None:
            return self._period_s
        dt = (t_ms - last) / 1000.0
        if not 0.0 < dt <= self.settings.max_gap_s:
            self.gaps += 1
            return self._period_s
        # Follow the watch's real period slowly (an exponential average).
        self._period_s += 0.05 * (dt - self._period_s)
        return dt

    def update(self, sample: ImuSample) -> SignalFrame:
        """Fuse one sample; return its signal frame."""
        dt = self._step_s(sample.watch_time_ms)
        if sample.quat_wxyz is not None:
            o = euler_from_quaternion(sample.quat_wxyz)
            lin = sample.lin_m_s2 or _sub(
                sample.acc_m_s2, gravity_in_watch_frame(sample.quat_wxyz)
            )
        elif sample.gyro_rad_s is not None:
            o, lin = self._ahrs_update(sample, dt)
        else:
            o, lin = self._tilt(sample, dt)
        if self._yaw_offset_rad:
            o = Euler(o.roll_rad, o.pitch_rad, _wrap(o.yaw_rad - self._yaw_offset_rad))
        return SignalFrame(
            watch_time_ms=sample.watch_time_ms,
            orientation=o,
            acc_m_s2=sample.acc_m_s2,
            lin_m_s2=sample.lin_m_s2 or lin,
            gyro_rad_s=sample.gyro_rad_s,
        )

    def _ahrs_update(self, sample: ImuSample, dt: float) -> tuple[Euler, Vec3]:
        gyro = sample.gyro_rad_s
        assert gyro is not None
        # Scalars into the preallocated arrays, lists out: no numpy operation
        # runs per sample (each costs microseconds with the caches cold).
        k, acc, g, a = _RAD_TO_DEG, sample.acc_m_s2, self._gyro_dps, self._acc_g
        g[0], g[1], g[2] = gyro[0] * k, gyro[1] * k, gyro[2] * k
        a[0], a[1], a[2] = (
            acc[0] / GRAVITY_M_S2,
            acc[1] / GRAVITY_M_S2,
            acc[2] / GRAVITY_M_S2,
        )
        ahrs = self._ahrs
        ahrs.set_sample_period(dt)
        if sample.mag_ut is not None:
            m = self._mag
            m[0], m[1], m[2] = sample.mag_ut
            ahrs.update(g, a, m)
        else:
            ahrs.update_no_magnetometer(g, a)
        w, x, y, z = ahrs.get_quaternion().tolist()
        o = euler_from_quaternion((w, x, y, z))
        lx, ly, lz = ahrs.get_linear_acceleration().tolist()
        return o, (lx * GRAVITY_M_S2, ly * GRAVITY_M_S2, lz * GRAVITY_M_S2)

    def _tilt(self, sample: ImuSample, dt: float) -> tuple[Euler, Vec3]:
        acc = sample.acc_m_s2
        g = self._gravity
        if g is None:
            g = acc
        else:
            k = dt / (self.settings.tilt_time_constant_s + dt)
            g = (
                g[0] + k * (acc[0] - g[0]),
                g[1] + k * (acc[1] - g[1]),
                g[2] + k * (acc[2] - g[2]),
            )
        self._gravity = g
        roll = math.atan2(g[1], g[2])
        pitch = math.atan2(-g[0], math.hypot(g[1], g[2]))
        return Euler(roll, pitch, 0.0), _sub(acc, g)


def _wrap(angle_rad: float) -> float:
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi
