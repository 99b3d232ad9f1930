"""Fake phone apps, written from each app's own public source or documentation.

Each fake behaves as the app does **at its installed defaults**, unless a
test changes a setting the way a person would in the app. Sources (the
repositories' files, as found with the project's search tool):

* **SensorServer** (github.com/umer0586/SensorServer):
  ``app/src/main/java/github/umer0586/sensorserver/websocketserver/SensorWebSocketServer.kt``
  (paths ``/sensors/connect?types=[...]``; one JSON object per event with
  ``values``, ``timestamp`` (SensorEvent ns), ``accuracy`` and ``type``;
  close codes 4001 ``sensor of type TYPE not found``, 4003 parameter
  missing, 4006 invalid JSON array, 4007 fewer than two types, 4008 none;
  ``var samplingRate = 200000 //default value normal rate``) and
  ``.../setting/AppSettings.kt`` (``DEFAULT_SAMPLING_RATE = 200000``,
  ``DEFAULT_PORT_NO = 8080``); ``.../fragments/SettingsFragment.kt`` (the
  setting "Sampling Rate (Microseconds)": "Normal Rate 200000us, Fastest
  Rate 0us", "only a suggested delay").
* **SensaGram** (github.com/umer0586/SensaGram):
  ``app/src/main/java/com/github/umer0586/sensagram/data/streamer/SensorStreamer.kt``
  (one datagram per event ``{"timestamp", "values", "type"}``, no
  ``accuracy``; GPS as ``{"type": "android.gps", "longitude", "latitude",
  "altitude", "bearing", "accuracy", "speed", "time", ...}``) and
  ``.../data/repository/SettingsRepositoryImp.kt`` (defaults: address
  127.0.0.1, port 8080, ``DEFAULT_SAMPLING_RATE = 20000``, GPS off, no
  sensor selected).
* **Sensor Logger** (github.com/tszheichoi/awesome-sensor-logger):
  ``PUSHING.md`` and the README's "Live Data Streaming" (body
  ``{messageId, sessionId, deviceId, payload: [{name, time, values...}]}``;
  "The ``messageId`` is incremented for each message sent [...] the
  messages can be received out-of-order"; "The ``sessionId`` is the same
  for all messages in a single recording"; "on Android only, some sensors
  report accuracy alongside ``name`` and ``time``"; "If the server
  responds with HTTP code 499 and the body contains text, then this
  message will be shown to the user (once per recording)"; the sample
  server reads ``d["values"]["x"]``); ``UNITS.md`` (Accelerometer m/s2,
  on Android without gravity, with gravity in TotalAcceleration; Gravity
  m/s2; Gyroscope rad/s; WristMotion ``accelerationX..``, ``gravityX..`` in
  g while "Standardise Units & Frames" is off (default),
  ``rotationRateX..`` rad/s); ``COORDINATES.md`` and ``CROSSPLATFORM.md``
  (the setting is off by default; iOS acceleration and gravity have the
  opposite sign of Android's, the Apple Watch the iPhone's convention;
  gyroscope rates agree). Not found in the public documentation: the
  default HTTP Push batch period (an older README said "streamed every
  200ms"; the current PUSHING.md "once every configurable batch period"),
  so :data:`SENSOR_LOGGER_PERIOD_S` is that old figure, not a verified
  default; and Wear OS's Wrist Motion signs with the setting off.

Motion comes from the project's generated forearm (:class:`WatchMotion`),
sampled on each sensor's own schedule, the way Android delivers events.
"""

from __future__ import annotations

import asyncio
import bisect
import json
import urllib.parse
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from websockets.asyncio.server import Server, ServerConnection, serve

from wristlinkd.core.signals import GRAVITY_M_S2, ImuSample

__all__ = [
    "SENSORSERVER_DEFAULT_US",
    "SENSOR_LOGGER_PERIOD_S",
    "Motion",
    "SensorServerPhone",
    "logger_body",
    "logger_readings",
    "sensagram_datagrams",
]

#: SensorServer's default sampling delay (AppSettings.kt), microseconds.
SENSORSERVER_DEFAULT_US = 200_000
#: SensaGram's default sampling delay (SettingsRepositoryImp.kt), microseconds.
SENSAGRAM_DEFAULT_US = 20_000
#: Sensor Logger's push period in the older README ("every 200ms"); the
#: current default is not documented (module docstring).
SENSOR_LOGGER_PERIOD_S = 0.2
#: The boot-clock time of the first event (the README's snapshot).
BOOT_NS = 3925657519043709

ACC = "android.sensor.accelerometer"
GYRO = "android.sensor.gyroscope"
GAME_RV = "android.sensor.game_rotation_vector"
ROT_RV = "android.sensor.rotation_vector"
MAG = "android.sensor.magnetic_field"
LIGHT = "android.sensor.light"
#: What a typical phone offers (its "Available Sensors").
PHONE_SENSORS = frozenset({ACC, GYRO, GAME_RV, ROT_RV, MAG, LIGHT})


class Motion:
    """A forearm's motion as a function of time (nearest generated sample)."""

    def __init__(self, samples: Sequence[ImuSample]) -> None:
        self.samples = list(samples)
        self._t = [s.watch_time_ms for s in self.samples]

    @property
    def duration_ms(self) -> float:
        """Return the time of the last sample."""
        return self._t[-1]

    def at(self, t_ms: float) -> ImuSample:
        """Return the sample nearest ``t_ms``."""
        i = bisect.bisect_left(self._t, t_ms)
        if i >= len(self._t):
            return self.samples[-1]
        if i > 0 and t_ms - self._t[i - 1] < self._t[i] - t_ms:
            i -= 1
        return self.samples[i]


def android_values(kind: str, s: ImuSample) -> list[float]:
    """Return an Android ``SensorEvent.values`` of ``kind`` for sample ``s``."""
    if kind == ACC:
        return list(s.acc_m_s2)
    if kind == GYRO:
        assert s.gyro_rad_s is not None
        return list(s.gyro_rad_s)
    if kind in (GAME_RV, ROT_RV):
        assert s.quat_wxyz is not None
        w, x, y, z = s.quat_wxyz
        return [x, y, z, w] + ([0.0] if kind == ROT_RV else [])
    if kind == MAG:
        return [20.0, 0.0, -40.0]
    return [300.0]  # light, lux


def android_events(
    motion: Motion,
    kinds: Sequence[str],
    period_us: int,
    *,
    offset_ms: float = 0.0,
    accuracy: bool = True,
) -> list[tuple[float, dict[str, Any]]]:
    """Return ``(t_ms, event)`` for every sensor on its own schedule, in time order.

    Each sensor ticks every ``period_us`` (Android honours the suggested
    delay roughly; 0 means its fastest, taken here as 5 ms) from its own
    phase, so their events interleave as a phone's do. ``offset_ms`` moves
    the boot clock on (a later connection).
    """
    period_ms = max(period_us, 5000) / 1000.0
    out: list[tuple[float, dict[str, Any]]] = []
    for k, kind in enumerate(kinds):
        t = (k + 1) * period_ms / (len(kinds) + 1)
        while t <= motion.duration_ms:
            event: dict[str, Any] = {
                "values": android_values(kind, motion.at(t)),
                "timestamp": BOOT_NS + int((t + offset_ms) * 1e6),
                "type": kind,
            }
            if accuracy:
                event["accuracy"] = 3
            out.append((t, event))
            t += period_ms
    out.sort(key=lambda pair: pair[0])
    return out


@dataclass
class SensorServerPhone:
    """SensorServer's WebSocket server at its defaults (module docstring).

    Attributes:
        motion: what the phone's sensors measure.
        sensors: the types the phone has.
        period_us: the app's "Sampling Rate (Microseconds)" setting.
        speed: how much faster than real time events are sent (0: at once).
        requests: the paths clients asked for.
        closes: the close codes sent, in order.
        clock_ms: where the phone's boot clock is when the next connection
            starts streaming (a test moves it on).
        connections: the connections open now.
        done: set when a connection has sent all its events.
    """

    motion: Motion
    sensors: frozenset[str] = PHONE_SENSORS
    period_us: int = SENSORSERVER_DEFAULT_US
    speed: float = 0.0
    requests: list[str] = field(default_factory=list)
    closes: list[int] = field(default_factory=list)
    clock_ms: float = 0.0
    connections: list[ServerConnection] = field(default_factory=list)
    sent: int = 0
    done: asyncio.Event = field(default_factory=asyncio.Event)
    _server: Server | None = None

    async def __aenter__(self) -> SensorServerPhone:
        self._server = await serve(self._connection, "127.0.0.1", 0)
        return self

    async def __aexit__(self, *exc: object) -> None:
        assert self._server is not None
        self._server.close()
        await self._server.wait_closed()

    @property
    def url(self) -> str:
        """Return ``ws://127.0.0.1:PORT`` as the app shows it."""
        assert self._server is not None
        return f"ws://127.0.0.1:{self._server.sockets[0].getsockname()[1]}"

    async def _close(self, conn: ServerConnection, code: int, reason: str) -> None:
        self.closes.append(code)
        await conn.close(code, reason)

    async def _connection(self, conn: ServerConnection) -> None:
        assert conn.request is not None
        self.requests.append(conn.request.path)
        path, _, query = conn.request.path.partition("?")
        if path.lower() != "/sensors/connect":
            await self._close(conn, 4002, "unsupported request")
            return
        values = urllib.parse.parse_qs(query).get("types")
        if not values:
            await self._close(conn, 4003, "<Types> parameter required")
            return
        try:
            types = json.loads(values[0])
            assert isinstance(types, list)
        except (ValueError, AssertionError):
            await self._close(conn, 4006, "Syntax error : not valid JSON array")
            return
        if len(types) == 1:
            await self._close(conn, 4007, "At least two sensor types must be specified")
            return
        if not types:
            await self._close(conn, 4008, " No sensor specified")
            return
        for kind in types:
            if str(kind).lower() not in self.sensors:
                await self._close(conn, 4001, f"sensor of type {kind} not found")
                return
        events = android_events(
            self.motion,
            [str(t).lower() for t in types],
            self.period_us,
            offset_ms=self.clock_ms,
        )
        loop = asyncio.get_running_loop()
        started = loop.time()
        self.connections.append(conn)
        try:
            for t_ms, event in events:
                if self.speed > 0.0:
                    delay = started + t_ms / 1000.0 / self.speed - loop.time()
                    if delay > 0:
                        await asyncio.sleep(delay)
                await conn.send(json.dumps(event))
                self.sent += 1
            self.done.set()
            await conn.wait_closed()
        finally:
            self.connections.remove(conn)


def sensagram_datagrams(
    motion: Motion,
    kinds: Sequence[str],
    period_us: int = SENSAGRAM_DEFAULT_US,
    gps: bool = True,
) -> list[tuple[float, bytes]]:
    """Return SensaGram's datagrams ``(t_ms, bytes)``: events, light, GPS fixes."""
    out = [
        (t, json.dumps(e).encode())
        for t, e in android_events(motion, kinds, period_us, accuracy=False)
    ]
    if gps:
        t = 500.0
        while t <= motion.duration_ms:
            fix = {
                "type": "android.gps",
                "longitude": -0.1276,
                "latitude": 51.5072,
                "altitude": 35.0,
                "bearing": 0.0,
                "accuracy": 4.5,
                "speed": 0.0,
                "time": 1766300000000 + int(t),
                "speedAccuracyMetersPerSecond": 0.5,
                "bearingAccuracyDegrees": 10.0,
                "elapsedRealtimeNanos": BOOT_NS + int(t * 1e6),
                "verticalAccuracyMeters": 3.0,
            }
            out.append((t, json.dumps(fix).encode()))
            t += 1000.0
    out.sort(key=lambda pair: pair[0])
    return out


#: Epoch ns of the first reading (PUSHING.md's example time).
EPOCH_NS = 1698501144401773000


def logger_readings(
    motion: Motion,
    platform: str,
    *,
    standardised: bool = False,
    rate_hz: float = 100.0,
) -> list[tuple[float, dict[str, Any]]]:
    """Return Sensor Logger's readings ``(t_ms, reading)`` as its pushes carry them.

    Args:
        motion: the forearm's motion (the phone's or the watch's).
        platform: ``android`` (Accelerometer without gravity, Gravity,
            TotalAcceleration, Gyroscope, each with ``accuracy``), ``ios``
            (Accelerometer = user acceleration, Gravity, Gyroscope, no
            ``accuracy``) or ``watch`` (an Apple Watch's WristMotion through
            an iPhone).
        standardised: the app's "Standardise Units & Frames" (off by default).
        rate_hz: the sensors' rate (about 100 Hz on iPhones, SAMPLING.md).
    """
    out: list[tuple[float, dict[str, Any]]] = []
    step_ms = 1000.0 / rate_hz
    t = step_ms
    while t <= motion.duration_ms:
        s = motion.at(t)
        assert s.lin_m_s2 is not None
        assert s.gyro_rad_s is not None
        lin, gyro = s.lin_m_s2, s.gyro_rad_s
        gravity = tuple(a - b for a, b in zip(s.acc_m_s2, lin, strict=True))
        time_ns = EPOCH_NS + int(t * 1e6)

        def xyz(v: Sequence[float], k: float = 1.0) -> dict[str, float]:
            return {"x": v[0] * k, "y": v[1] * k, "z": v[2] * k}

        if platform == "android":
            for name, v in (
                ("accelerometer", lin),
                ("gravity", gravity),
                ("totalacceleration", s.acc_m_s2),
                ("gyroscope", gyro),
            ):
                out.append(
                    (
                        t,
                        {
                            "name": name,
                            "time": time_ns,
                            "values": xyz(v),
                            "accuracy": 3,
                        },
                    )
                )
        elif platform == "ios":
            k = 1.0 if standardised else -1.0  # COORDINATES.md: iOS flips every axis
            for name, v, kk in (
                ("accelerometer", lin, k),
                ("gravity", gravity, k),
                ("gyroscope", gyro, 1.0),
            ):
                out.append((t, {"name": name, "time": time_ns, "values": xyz(v, kk)}))
        elif platform == "watch":
            # UNITS.md: g while the setting is off; the iPhone's signs.
            k = 1.0 if standardised else -1.0 / GRAVITY_M_S2
            values = {
                "rotationRateX": gyro[0],
                "rotationRateY": gyro[1],
                "rotationRateZ": gyro[2],
                "gravityX": gravity[0] * k,
                "gravityY": gravity[1] * k,
                "gravityZ": gravity[2] * k,
                "accelerationX": lin[0] * k,
                "accelerationY": lin[1] * k,
                "accelerationZ": lin[2] * k,
                "quaternionW": 1.0,
                "quaternionX": 0.0,
                "quaternionY": 0.0,
                "quaternionZ": 0.0,
                "pitch": 0.0,
                "roll": 0.0,
                "yaw": 0.0,
            }
            out.append((t, {"name": "wristmotion", "time": time_ns, "values": values}))
        else:
            raise ValueError(platform)
        t += step_ms
    return out


def logger_body(
    message_id: int, session: str, device: str, payload: list[dict[str, Any]]
) -> bytes:
    """Return one push body (PUSHING.md)."""
    return json.dumps(
        {
            "messageId": message_id,
            "sessionId": session,
            "deviceId": device,
            "payload": payload,
        }
    ).encode()


def logger_batches(
    readings: list[tuple[float, dict[str, Any]]],
    period_s: float = SENSOR_LOGGER_PERIOD_S,
) -> list[tuple[float, list[dict[str, Any]]]]:
    """Group readings into pushes ``(t_ms of the push, payload)``, one per period."""
    out: list[tuple[float, list[dict[str, Any]]]] = []
    period_ms = period_s * 1000.0
    for t, reading in readings:
        slot = (int(t // period_ms) + 1) * period_ms
        if out and out[-1][0] == slot:
            out[-1][1].append(reading)
        else:
            out.append((slot, [reading]))
    return out
