"""Sensor Logger's HTTP push (github.com/tszheichoi/awesome-sensor-logger).

A decoder for the HTTP listener's app route (``POST
/v1/apps/sensorlogger?token=TOKEN``). Every push body is (PUSHING.md)::

    {"messageId": 0, "sessionId": "...", "deviceId": "...",
     "payload": [{"name": "accelerometer", "time": 1698501144401773000,
                  "values": {"x": ..., "y": ..., "z": ...}, "accuracy": 3}, ...]}

``time`` is UTC epoch nanoseconds; it becomes ``t_ms`` (epoch ms).

What the app documents, and what this decoder does with it:

* "The ``messageId`` is useful because the messages can be received
  out-of-order"; the ``sessionId`` "is the same for all messages in a single
  recording" (README, Live Data Streaming). So a body is never refused for
  its order (:attr:`PushBatch.in_order` is False: the listener drops only
  samples older than those it already took), and a new ``sessionId`` is a
  new recording, its ``messageId`` counting from 0 again (the listener
  takes the watch as reconnected).
* "If the server responds with HTTP code 499 and the body contains text,
  then this message will be shown to the user (once per recording)"; a
  server is "recommended (but not required)" to answer 200. So every
  refusal on this route is a 499 with one plain line saying what to change
  (:attr:`text_status`): Sensor Logger shows nothing else of a response.
* **Standardise Units & Frames** (Settings > Sensor Configuration) is
  **off by default** (CROSSPLATFORM.md). With it off, iOS reports
  acceleration and gravity with the opposite sign of Android's, in m/s2 on
  the phone (COORDINATES.md), and the watch's **Wrist Motion** acceleration
  and gravity in **g** (UNITS.md), with the iPhone's signs ("Acceleration
  data from the Apple Watch follows the same convention as the iPhone").
  Gyroscope rates agree on both platforms. With it on, every platform uses
  Android's definitions, which are ours (m/s2, gravity +z face up, rad/s,
  uT). The decoder tells them apart where the numbers can:

  - Wrist Motion whose gravity is about 1 long is in g: the setting is
    off. From an iPhone (a push whose readings carry no Android
    ``accuracy`` field and no Android-only TotalAcceleration) it is an Apple
    Watch and is converted (times -9.80665), said once as a note; from an
    Android phone (Wear OS) the signs are not documented, so the push is
    refused with the setting to turn on.
  - iPhone readings are in m/s2 either way, so the sign cannot be read
    from their size: the first push of a recording whose gravity points
    out of the back of the phone (the screen facing the floor, against
    the README's "screen up") is refused, naming both causes (the phone is
    upside down, or the setting is off). Android readings need no check.

Samples are built from:

* **wrist motion** (``wristmotion``, the Apple Watch / Wear OS companion) when
  the push has any: ``acc = acceleration + gravity``, ``lin = acceleration``,
  ``gyro = rotationRate``; the wrist is what flies, so phone sensors in the
  same push are then ignored;
* otherwise the phone: one sample per ``totalacceleration`` reading
  (Android, gravity included), or per ``accelerometer`` reading plus the
  latest ``gravity`` (iOS, or Android without TotalAcceleration); ``lin`` is
  ``accelerometer`` (user acceleration), ``gyro`` the latest ``gyroscope``,
  ``mag`` the latest ``magnetometer``.

Sensor Logger's own orientation is not used: its frame and angle signs
differ between platforms (COORDINATES.md), so the daemon fuses orientation
itself (:mod:`wristlinkd.core.fusion`). Names are matched case- and
space-insensitively (``WristMotion``, ``wrist motion``). Other readings
(location, battery, ...) are ignored; a push with no motion reading at all
is refused with the sensors to enable.
"""

from __future__ import annotations

import math
import re
from statistics import median
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from wristlinkd.core.errors import PacketError, PacketErrorCode
from wristlinkd.core.inbox import AppProfile, PushBatch
from wristlinkd.core.protocol import Sample, packet_error
from wristlinkd.core.signals import GRAVITY_M_S2, ImuSample, Vec3

__all__ = ["PROFILE", "ROUTE", "TEXT_STATUS", "SensorLoggerDecoder"]

ROUTE = "/v1/apps/sensorlogger"
MAX_READINGS = 2000
#: The status whose text body Sensor Logger shows its user (README).
TEXT_STATUS = 499
_SETTING = "Standardise Units & Frames (Settings > Sensor Configuration)"
_MOTION = frozenset(
    {"accelerometer", "totalacceleration", "gravity", "gyroscope", "wristmotion"}
)

#: Where Sensor Logger's person changes what the stream check reports.
PROFILE = AppProfile(
    name="Sensor Logger",
    rate_fix=(
        "raise the sampling rate of the motion sensors in Sensor Logger's "
        "Settings > Sensor Configuration"
    ),
    sensor_fix=("enable Gyroscope (phone) or Wrist Motion (watch) in Sensor Logger"),
    period_fix=(
        "set the HTTP Push batch period to 100 ms or less in Sensor Logger "
        "(the gear icon on the Logger page)"
    ),
)


class _Lax(BaseModel):
    # The app's message: we do not own it, so unknown fields are ignored; every
    # number we use must still be finite.
    model_config = ConfigDict(extra="ignore", frozen=True, allow_inf_nan=False)


class _Reading(_Lax):
    name: Annotated[str, Field(max_length=64)]
    time: Annotated[int, Field(ge=0, le=10**19)]
    values: dict[Annotated[str, Field(max_length=32)], float | str | bool | None] = (
        Field(default_factory=dict, max_length=64)
    )
    accuracy: float | None = None


class _Push(_Lax):
    messageId: Annotated[int, Field(ge=0, le=2**32 - 1)] | None = None
    sessionId: Annotated[str, Field(max_length=128)] = ""
    deviceId: Annotated[str, Field(max_length=128)] = ""
    payload: Annotated[list[_Reading], Field(max_length=MAX_READINGS)]


class _Refusal(Exception):
    """A push refused for an app setting (not the peer's fault)."""

    def __init__(self, code: str, text: str) -> None:
        super().__init__(text)
        self.code, self.text = code, text


def _norm(name: str) -> str:
    return re.sub(r"[^a-z]", "", name.lower())


def _vec(values: dict[str, float | str | bool | None], *keys: str) -> Vec3 | None:
    out: list[float] = []
    for key in keys:
        v = values.get(key)
        if not isinstance(v, float | int) or isinstance(v, bool):
            return None
        out.append(float(v))
    return (out[0], out[1], out[2])


def _primary(names: set[str]) -> str:
    """Return the reading a sample is made on."""
    if "wristmotion" in names:
        return "wristmotion"
    return "totalacceleration" if "totalacceleration" in names else "accelerometer"


def _add(a: Vec3, b: Vec3) -> Vec3:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def _scale(a: Vec3, k: float) -> Vec3:
    return (a[0] * k, a[1] * k, a[2] * k)


def _norm3(a: Vec3) -> float:
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


class SensorLoggerDecoder:
    """Decodes Sensor Logger push bodies (module docstring); one per route."""

    app = PROFILE
    text_status = TEXT_STATUS

    def __init__(self) -> None:
        # Latest readings per device, carried across pushes.
        self._latest: dict[str, dict[str, Vec3]] = {}
        # Recordings whose phone readings passed the upside-down check.
        self._checked: dict[str, str] = {}

    def decode(self, body: bytes) -> PushBatch:
        """Decode one push body.

        Raises:
            PacketError: MALFORMED, SCHEMA, NOT_FINITE or OUT_OF_RANGE.
        """
        try:
            push = _Push.model_validate_json(body)
        except ValidationError as e:
            raise packet_error(e) from None
        device = re.sub(r"[^A-Za-z0-9._-]", "", push.deviceId)[:40] or "device"
        watch_id = f"sensorlogger-{device}"
        latest = self._latest.setdefault(device, {})
        names = {_norm(r.name) for r in push.payload}
        primary = _primary(names)
        # By time; at one time the primary reading last, so the readings it
        # is paired with (gravity, gyroscope...) of that instant come first.
        readings = sorted(
            push.payload, key=lambda r: (r.time, _norm(r.name) == primary)
        )
        android = "totalacceleration" in names or any(
            r.accuracy is not None for r in readings
        )
        note = ""
        try:
            if not names & _MOTION:
                raise _Refusal(
                    "no_motion",
                    "wristlinkd: this push has no motion readings: enable "
                    "Accelerometer, Gravity and Gyroscope (phone) or Wrist Motion "
                    "(watch) in Sensor Logger",
                )
            if "wristmotion" in names:
                samples, note = self._wrist(readings, android)
            else:
                samples = self._phone(readings, primary, latest)
                if not android and samples:
                    self._check_upright(device, push.sessionId, samples)
        except _Refusal as r:
            return PushBatch(
                watch_id,
                push.messageId,
                (),
                session=push.sessionId,
                in_order=False,
                problem=r.text,
                problem_code=r.code,
            )
        except ValidationError:
            raise PacketError(
                PacketErrorCode.OUT_OF_RANGE, "a reading is out of range"
            ) from None
        # Keep watch times strictly increasing (two readings may share a time).
        unique: list[ImuSample] = []
        for s in samples:
            if not unique or s.watch_time_ms > unique[-1].watch_time_ms:
                unique.append(s)
        return PushBatch(
            watch_id,
            push.messageId,
            tuple(unique),
            session=push.sessionId,
            in_order=False,
            note=note,
        )

    def _wrist(
        self, readings: list[_Reading], android: bool
    ) -> tuple[list[ImuSample], str]:
        rows: list[tuple[int, Vec3, Vec3, Vec3 | None]] = []
        for r in readings:
            if _norm(r.name) != "wristmotion":
                continue
            user = _vec(r.values, "accelerationX", "accelerationY", "accelerationZ")
            gravity = _vec(r.values, "gravityX", "gravityY", "gravityZ")
            gyro = _vec(r.values, "rotationRateX", "rotationRateY", "rotationRateZ")
            if user is None or gravity is None:
                raise PacketError(
                    PacketErrorCode.SCHEMA,
                    "wrist motion needs acceleration and gravity",
                )
            rows.append((r.time, user, gravity, gyro))
        size = median(_norm3(g) for _, _, g, _ in rows)
        note = ""
        k = 1.0
        if 0.5 < size < 1.5:  # in g: the setting is off (UNITS.md, WristMotion)
            if android:
                raise _Refusal(
                    "units",
                    "wristlinkd: Wrist Motion arrives in g, with signs Sensor "
                    f"Logger does not document for Wear OS: turn on {_SETTING}",
                )
            k = -GRAVITY_M_S2
            note = (
                "Apple Watch Wrist Motion arrives in g with iOS signs "
                f"({_SETTING} is off): converted to m/s2 with Android's signs"
            )
        out = [
            Sample(
                t_ms=t / 1e6,
                acc=_scale(_add(user, gravity), k),
                lin=_scale(user, k),
                gyro=gyro,
            ).to_sample()
            for t, user, gravity, gyro in rows
        ]
        return out, note

    def _phone(
        self, readings: list[_Reading], primary: str, latest: dict[str, Vec3]
    ) -> list[ImuSample]:
        out = []
        for r in readings:
            name = _norm(r.name)
            v = _vec(r.values, "x", "y", "z")
            if v is None:
                if name in _MOTION or name == "magnetometer":
                    raise PacketError(
                        PacketErrorCode.SCHEMA, f"{name} needs x, y and z"
                    )
                continue
            latest[name] = v
            if name != primary:
                continue
            if primary == "totalacceleration":
                acc, lin = v, latest.get("accelerometer")
            else:
                gravity = latest.get("gravity")
                if gravity is None:
                    continue  # no gravity yet: cannot rebuild the raw acceleration
                acc, lin = _add(v, gravity), v
            out.append(
                Sample(
                    t_ms=r.time / 1e6,
                    acc=acc,
                    lin=lin,
                    gyro=latest.get("gyroscope"),
                    mag=latest.get("magnetometer"),
                ).to_sample()
            )
        if not out and primary == "accelerometer" and "gravity" not in latest:
            raise _Refusal(
                "no_gravity",
                "wristlinkd: Accelerometer arrives without Gravity: enable Gravity "
                "in Sensor Logger (the iPhone has no Total Acceleration)",
            )
        return out

    def _check_upright(
        self, device: str, session: str, samples: list[ImuSample]
    ) -> None:
        """Refuse a recording's first push when the phone reads screen down."""
        if self._checked.get(device) == session:
            return
        z = median(s.acc_m_s2[2] for s in samples)
        if z < -0.7 * GRAVITY_M_S2:
            raise _Refusal(
                "upside_down",
                "wristlinkd: gravity points out of the phone's back: strap it "
                f"screen up, or, if it is, turn on {_SETTING} (iOS flips every "
                "acceleration while it is off)",
            )
        self._checked[device] = session
