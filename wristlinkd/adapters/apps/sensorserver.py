"""SensorServer (Android, github.com/umer0586/SensorServer): the daemon dials the phone.

The app is a WebSocket *server*; the daemon connects to
``ws://PHONE:PORT/sensors/connect?types=["android.sensor.accelerometer",...]``
and receives one JSON object per sensor event (``values``, ``timestamp``,
``accuracy``, ``type``), merged into samples by
:class:`~wristlinkd.adapters.apps.android.AndroidEventCombiner`.

What the app does, from its source (``SensorWebSocketServer.kt``,
``setting/AppSettings.kt``):

* every sensor is registered with the one server-wide sampling delay, the
  setting *Sampling Rate (Microseconds)*, default **200000 us** (Android's
  "normal" delay, about 5 events per second per sensor); the app tells its
  user "Change this value before starting a Server";
* a requested type the phone lacks closes the connection with **4001**
  ``sensor of type TYPE not found``; fewer than two types close it with
  4007; stopping the server in the app closes every connection with 4004.

So the client asks for the accelerometer, the gyroscope and the game
rotation vector, and when the phone lacks one (4001) it asks again without
it, down a fixed list of sets, the daemon then fusing orientation itself
(imufusion) from what the phone has. Connecting, every close (with its code
and reason) and every fallback are logged at INFO or WARNING, and the
fallbacks and their consequences go to the status page as
:class:`~wristlinkd.core.inbox.AppNotice`. The stream's rate is judged by the
daemon's stream check (:data:`PROFILE` names the app's setting).

The phone cannot vibrate for us, so :meth:`push` is a no-op. The phone is
admitted as a pilot without a token on its first sample (the operator
configured its address, ``[watch] sensorserver_url``); it leaves when the
connection drops (or it sends too many bad events) and the client redials
every ``retry_s``. The time base of ``t_ms`` (the phone's boot clock) is
kept across redials, so a session recording runs on.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import re
import urllib.parse
from collections.abc import Sequence

from websockets.asyncio.client import ClientConnection, connect
from websockets.exceptions import ConnectionClosed, InvalidHandshake, InvalidURI

from wristlinkd.adapters.apps.android import (
    ACCELEROMETER,
    DEFAULT_TYPES,
    GAME_ROTATION,
    GYROSCOPE,
    MAGNETIC,
    ROTATION,
    AndroidEventCombiner,
)
from wristlinkd.core.clock import Clock
from wristlinkd.core.errors import PacketError
from wristlinkd.core.inbox import (
    AppNotice,
    AppProfile,
    PeerJoined,
    PeerLeft,
    SamplesReceived,
    WatchSink,
)
from wristlinkd.core.peers import PeerRegistry, WatchTransport
from wristlinkd.core.protocol import Haptic, Role, StateReport

__all__ = ["FALLBACK_TYPES", "PROFILE", "SensorServerClient", "connect_url"]

log = logging.getLogger(__name__)


#: Where SensorServer's person changes what the stream check reports.
PROFILE = AppProfile(
    name="SensorServer",
    rate_fix=(
        "in SensorServer, Settings > Sampling Rate (Microseconds): 20000 "
        "(50 Hz; the default 200000 is 5 Hz), then stop and start its server"
    ),
    sensor_fix=(
        "this phone has no gyroscope SensorServer can stream "
        "(see the app's Available Sensors); use a phone that has one"
    ),
)

#: The sensor sets asked for, best first: each later set drops what a phone
#: may lack (SensorServer wants at least two types in one request).
FALLBACK_TYPES: tuple[tuple[str, ...], ...] = (
    DEFAULT_TYPES,
    (ACCELEROMETER, GYROSCOPE, ROTATION),
    (ACCELEROMETER, GYROSCOPE),
    (ACCELEROMETER, GAME_ROTATION),
    (ACCELEROMETER, ROTATION),
    (ACCELEROMETER, MAGNETIC),
)

_NOT_FOUND = re.compile(r"type (\S+) not found", re.IGNORECASE)
#: SensorServer's own close codes (SensorWebSocketServer.kt).
_SENSOR_NOT_FOUND = 4001
_SERVER_STOPPED = 4004
_CLOSED_BY_USER = 4005
#: The retry period when the phone has no usable sensor set at all.
_HOPELESS_RETRY_S = 30.0


def connect_url(base: str, types: Sequence[str] = DEFAULT_TYPES) -> str:
    """Return SensorServer's multi-sensor URL for ``base`` (``ws://PHONE:PORT``)."""
    query = urllib.parse.urlencode({"types": json.dumps(list(types))})
    return f"{base.rstrip('/')}/sensors/connect?{query}"


def _short(name: str) -> str:
    return name.removeprefix("android.sensor.").replace("_", " ")


class SensorServerClient:
    """Keeps a connection to one SensorServer phone (module docstring)."""

    def __init__(
        self,
        url: str,
        *,
        registry: PeerRegistry,
        sink: WatchSink,
        clock: Clock,
        watch_id: str = "sensorserver",
        types: Sequence[str] = DEFAULT_TYPES,
        retry_s: float = 2.0,
    ) -> None:
        self.base_url = url
        self._registry = registry
        self._sink = sink
        self._clock = clock
        self.watch_id = watch_id
        self._retry_s = retry_s
        self._choices = (
            tuple(types),
            *(s for s in FALLBACK_TYPES if s != tuple(types)),
        )
        self.missing: set[str] = set()
        self._task: asyncio.Task[None] | None = None
        self.peer = f"app:sensorserver:{urllib.parse.urlsplit(url).netloc}"
        self.connected = asyncio.Event()
        self._combiner = AndroidEventCombiner()
        self._last_failure = ""

    @property
    def types(self) -> tuple[str, ...] | None:
        """Return the sensor set asked for now (None: the phone has none usable)."""
        return next(
            (s for s in self._choices if not self.missing.intersection(s)), None
        )

    @property
    def url(self) -> str:
        """Return the URL dialled now."""
        return connect_url(self.base_url, self.types or DEFAULT_TYPES)

    async def start(self) -> None:
        """Start dialling (never raises: an absent phone is retried)."""
        self._task = asyncio.create_task(self._run())

    def push(self, message: Haptic | StateReport) -> None:
        """SensorServer cannot render anything: ignore downlink."""

    async def close(self, reason: str = "daemon shutting down") -> None:
        """Stop dialling and close the connection."""
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task

    def _notice(self, code: str, text: str, warning: bool = True) -> None:
        log.log(logging.WARNING if warning else logging.INFO, "%s: %s", self.peer, text)
        self._sink.put_control(
            AppNotice(self.peer, self.watch_id, code, text, self._clock(), warning)
        )

    def _failed(self, text: str) -> None:
        """Log a failure to connect at INFO once, then at DEBUG while it repeats."""
        level = logging.DEBUG if text == self._last_failure else logging.INFO
        self._last_failure = text
        log.log(level, "%s: %s; retrying every %g s", self.peer, text, self._retry_s)

    async def _run(self) -> None:
        while True:
            types = self.types
            if types is None:
                await asyncio.sleep(_HOPELESS_RETRY_S)
                self.missing.clear()  # the app may have been moved to another phone
                continue
            delay_s = self._retry_s
            try:
                async with connect(
                    connect_url(self.base_url, types),
                    proxy=None,
                    compression=None,
                    max_size=65536,
                ) as ws:
                    self._last_failure = ""
                    log.info(
                        "%s: connected to SensorServer at %s for %s",
                        self.peer,
                        self.base_url,
                        ", ".join(_short(t) for t in types),
                    )
                    if await self._session(ws, types):
                        delay_s = 0.0  # ask again at once, for fewer sensors
            except (OSError, InvalidHandshake, InvalidURI, TimeoutError) as e:
                self._failed(
                    f"cannot connect to {self.base_url} ({e}): is SensorServer's "
                    "server started, on this network?"
                )
            except Exception:
                log.exception("%s: internal error; reconnecting", self.peer)
            await asyncio.sleep(delay_s)

    async def _session(self, ws: ClientConnection, types: tuple[str, ...]) -> bool:
        """Stream until the connection ends; return True to redial at once."""
        self._combiner.forget()
        admission_role: Role | None = None
        seq = 0
        reason = "closed"
        try:
            async for message in ws:
                now = self._clock()
                try:
                    event = self._combiner.parse(message)
                    sample = None if event is None else self._combiner.push(event)
                except PacketError as e:
                    log.debug("%s: rejected %s", self.peer, e.code.value)
                    if admission_role is not None and self._registry.reject(
                        self.peer, WatchTransport.APP, e, now
                    ):
                        reason = "too_many_errors"
                        log.warning("%s: too many bad events; reconnecting", self.peer)
                        return False
                    continue
                if sample is None:
                    continue
                if admission_role is None:
                    admission_role = self._admit(now)
                    if admission_role is None:
                        return False
                seq += 1
                if self._registry.accept(self.peer, seq, 1, now):
                    self._sink.put_samples(
                        SamplesReceived(self.peer, self.watch_id, (sample,), now)
                    )
        except ConnectionClosed:
            pass
        finally:
            if admission_role is not None:
                self.connected.clear()
                now = self._clock()
                self._registry.leave(self.peer, now, reason)
                self._sink.put_control(
                    PeerLeft(
                        self.peer,
                        self.watch_id,
                        admission_role is Role.PILOT,
                        reason,
                        now,
                    )
                )
        return self._closed(ws, types)

    def _admit(self, now: float) -> Role | None:
        try:
            admission = self._registry.admit(
                self.peer,
                self.watch_id,
                WatchTransport.APP,
                Role.PILOT,
                now,
                token=None,
            )
        except PacketError as e:
            log.warning("%s: refused: %s", self.peer, e.detail)
            return None
        self._sink.put_control(
            PeerJoined(
                self.peer, self.watch_id, "app", admission.role, now, app=PROFILE
            )
        )
        log.info(
            "%s: %s joined as %s",
            self.peer,
            self.watch_id,
            admission.role.name.lower(),
        )
        self.connected.set()
        return admission.role

    def _closed(self, ws: ClientConnection, types: tuple[str, ...]) -> bool:
        """Say why the phone closed; return True when a smaller set should follow."""
        code, why = ws.close_code, ws.close_reason or ""
        if code == _SENSOR_NOT_FOUND:
            match = _NOT_FOUND.search(why)
            lacking = match.group(1).lower() if match else ""
            if lacking not in types:
                log.warning("%s: SensorServer closed with 4001 %r", self.peer, why)
                return False
            self.missing.add(lacking)
            following = self.types
            if following is None:
                self._notice(
                    "missing_sensor",
                    f"the phone has no {_short(lacking)}; with "
                    f"{', '.join(_short(t) for t in sorted(self.missing))} missing "
                    "SensorServer cannot stream the accelerometer with a second "
                    "sensor, which it requires: use another phone",
                )
                return False
            fused = (
                ""
                if GAME_ROTATION in following or ROTATION in following
                else ("; the daemon fuses orientation itself (imufusion)")
            )
            self._notice(
                "missing_sensor",
                f"the phone has no {_short(lacking)}: asking SensorServer for "
                f"{', '.join(_short(t) for t in following)} instead{fused}",
                warning=GYROSCOPE not in following,
            )
            return True
        text = f"SensorServer closed the connection ({code} {why!r})"
        if code == _SERVER_STOPPED:
            text += ": its server was stopped in the app"
        elif code == _CLOSED_BY_USER:
            text += ": its user closed this connection in the app"
        log.info("%s: %s", self.peer, text)
        return False
