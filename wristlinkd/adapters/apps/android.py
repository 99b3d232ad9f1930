"""Android ``SensorEvent`` messages (SensorServer, SensaGram) -> :class:`ImuSample`.

Both apps send one JSON object per sensor event, as Android reports it
(developer.android.com ``SensorEvent``)::

    {"type": "android.sensor.accelerometer", "timestamp": 3925657519043709,
     "values": [0.31892395, -0.97802734, 10.049896], "accuracy": 2}

Conventions: Android's device frame *is* the watch frame of
:mod:`wristlinkd.core.signals` (x right, y up the screen, z out of it);
accelerometer m/s2 with gravity (+9.81 on z face up), gyroscope rad/s,
linear acceleration m/s2, magnetic field uT; the rotation vector
``[x, y, z, w?, accuracy?]`` rotates device vectors into ENU (x east, y north,
z up), the same as ours (``game_rotation_vector``: yaw has an arbitrary zero).
``timestamp`` is nanoseconds since boot; it is rebased to milliseconds since
the first event the combiner saw (watch time is data, only differences
matter). The base survives a reconnection (:meth:`~AndroidEventCombiner.forget`),
so a recording's ``t_ms`` runs on across it; it moves only when the phone's
clock goes back (it rebooted).

Samples are emitted on accelerometer events, carrying the latest reading of
every other sensor if it is fresh: no older than ``max_age_ms`` (100 ms) or
1.5 of that sensor's own period, whichever is longer. Android delivers each
sensor on its own schedule, so at SensorServer's default 200 ms delay the
latest gyroscope event is up to 200 ms older than the accelerometer's: a
fixed 100 ms limit dropped it every time.

Messages that are not one of the motion sensors used here (the apps' GPS
``{"type": "android.gps", "latitude": ...}``, light, steps...) are not
errors: :meth:`~AndroidEventCombiner.parse` returns ``None`` for them and
counts them by type. Malformed motion events raise :class:`PacketError`.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from wristlinkd.core.errors import PacketError, PacketErrorCode
from wristlinkd.core.protocol import (
    MAX_ACC_M_S2,
    MAX_GYRO_RAD_S,
    MAX_MAG_UT,
    Sample,
    packet_error,
)
from wristlinkd.core.signals import ImuSample

__all__ = [
    "ACCELEROMETER",
    "DEFAULT_TYPES",
    "GAME_ROTATION",
    "GYROSCOPE",
    "MAGNETIC",
    "ROTATION",
    "AndroidEvent",
    "AndroidEventCombiner",
]

ACCELEROMETER = "android.sensor.accelerometer"
GYROSCOPE = "android.sensor.gyroscope"
LINEAR = "android.sensor.linear_acceleration"
MAGNETIC = "android.sensor.magnetic_field"
ROTATION = "android.sensor.rotation_vector"
GAME_ROTATION = "android.sensor.game_rotation_vector"

#: The sensors to select in the app (watch-protocol.md section 8).
DEFAULT_TYPES: tuple[str, ...] = (ACCELEROMETER, GYROSCOPE, GAME_ROTATION)

_BOUNDS = {
    ACCELEROMETER: MAX_ACC_M_S2,
    LINEAR: MAX_ACC_M_S2,
    GYROSCOPE: MAX_GYRO_RAD_S,
    MAGNETIC: MAX_MAG_UT,
    ROTATION: 1.1,
    GAME_ROTATION: 1.1,
}


class AndroidEvent(BaseModel):
    """One event as the apps send it (unknown fields are the app's, ignored)."""

    model_config = ConfigDict(extra="ignore", frozen=True, allow_inf_nan=False)

    type: Annotated[str, Field(max_length=128)]
    timestamp: Annotated[int, Field(ge=0, le=2**63 - 1)]
    values: Annotated[list[float], Field(max_length=16)]


class AndroidEventCombiner:
    """Merges one phone's per-sensor events into samples (module docstring)."""

    def __init__(self, max_age_ms: float = 100.0, periods: float = 1.5) -> None:
        self.max_age_ms = max_age_ms
        self.periods = periods
        self._t0_ns: int | None = None
        self._latest: dict[str, tuple[float, tuple[float, ...]]] = {}
        self._period_ms: dict[str, float] = {}
        self.ignored: Counter[str] = Counter()

    def forget(self) -> None:
        """Forget the latest readings (a new connection); keep the time base."""
        self._latest.clear()
        self._period_ms.clear()

    def parse(self, data: bytes | str) -> AndroidEvent | None:
        """Validate one JSON message; ``None`` for a type that is not used here.

        Raises:
            PacketError: MALFORMED, SCHEMA, NOT_FINITE.
        """
        try:
            obj = json.loads(data)
        except (ValueError, RecursionError):
            raise PacketError(PacketErrorCode.MALFORMED, "not JSON") from None
        kind = obj.get("type") if isinstance(obj, dict) else None
        if not isinstance(kind, str):
            raise PacketError(PacketErrorCode.SCHEMA, "type: a string is required")
        if kind.lower() not in _BOUNDS:
            self.ignored[kind[:64]] += 1
            return None
        try:
            return AndroidEvent.model_validate(obj)
        except ValidationError as e:
            raise packet_error(e) from None

    def push(self, event: AndroidEvent) -> ImuSample | None:
        """Take one event; return a sample when it is an accelerometer event.

        Raises:
            PacketError: SCHEMA (too few values) or OUT_OF_RANGE.
        """
        kind = event.type.lower()
        bound = _BOUNDS.get(kind)
        if bound is None:
            self.ignored[kind[:64]] += 1
            return None  # a sensor we do not use (light, steps, ...)
        if len(event.values) < 3:
            raise PacketError(PacketErrorCode.SCHEMA, f"{kind} needs 3 values")
        values = tuple(event.values)
        if any(abs(v) > bound for v in values[:4]):
            raise PacketError(PacketErrorCode.OUT_OF_RANGE, f"{kind} out of range")
        if self._t0_ns is None or event.timestamp < self._t0_ns:
            self._t0_ns = event.timestamp  # first event, or the phone rebooted
        t_ms = (event.timestamp - self._t0_ns) / 1e6
        previous = self._latest.get(kind)
        if previous is not None and 0.0 < t_ms - previous[0] < 1000.0:
            step_ms = t_ms - previous[0]
            period = self._period_ms.get(kind, step_ms)
            self._period_ms[kind] = period + 0.2 * (step_ms - period)
        self._latest[kind] = (t_ms, values)
        if kind != ACCELEROMETER:
            return None
        try:
            return Sample(
                t_ms=t_ms,
                acc=(values[0], values[1], values[2]),
                gyro=self._fresh(GYROSCOPE, t_ms),
                lin=self._fresh(LINEAR, t_ms),
                quat=self._quat(t_ms),
                mag=self._fresh(MAGNETIC, t_ms),
            ).to_sample()
        except ValidationError:
            raise PacketError(
                PacketErrorCode.OUT_OF_RANGE, "values out of range"
            ) from None

    def _entry(self, kind: str, t_ms: float) -> tuple[float, ...] | None:
        entry = self._latest.get(kind)
        if entry is None:
            return None
        limit_ms = max(self.max_age_ms, self.periods * self._period_ms.get(kind, 0.0))
        return entry[1] if abs(t_ms - entry[0]) <= limit_ms else None

    def _fresh(self, kind: str, t_ms: float) -> tuple[float, float, float] | None:
        v = self._entry(kind, t_ms)
        return None if v is None else (v[0], v[1], v[2])

    def _quat(self, t_ms: float) -> tuple[float, float, float, float] | None:
        for kind in (ROTATION, GAME_ROTATION):
            v = self._entry(kind, t_ms)
            if v is None:
                continue
            x, y, z = v[0], v[1], v[2]
            # values[3] (w) is optional before Android 4.3: recover it.
            w = v[3] if len(v) > 3 else math.sqrt(max(0.0, 1.0 - x * x - y * y - z * z))
            n = math.sqrt(w * w + x * x + y * y + z * z)
            if n == 0.0:
                return None
            return (w / n, x / n, y / n, z / n)
        return None
