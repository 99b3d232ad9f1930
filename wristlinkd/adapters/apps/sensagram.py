"""SensaGram (Android, github.com/umer0586/SensaGram): JSON sensor events over UDP.

The app sends one datagram per sensor event, ``{"type", "timestamp",
"values"}`` (the Android shapes of :mod:`.android`), to the address set in
its settings, and, when its GPS switch is on, one per location fix with no
``timestamp`` or ``values`` at all: ``{"type": "android.gps", "longitude",
"latitude", "altitude", "bearing", "accuracy", "speed", "time", ...}``
(``data/streamer/SensorStreamer.kt``). Location, light and every other
sensor that is not motion are ignored and counted by type (status
``ignored_types``), never held against the phone.

App defaults (``data/repository/SettingsRepositoryImp.kt``): remote address
127.0.0.1, port 8080, sampling 20000 us (50 Hz), GPS off, **no sensor
selected**. A phone that sends only what is not motion is told so (an
:class:`~wristlinkd.core.inbox.AppNotice`: select the accelerometer,
gyroscope and game rotation vector).

SensaGram cannot authenticate, so datagrams are accepted only from the
configured phone addresses (``[watch] sensagram_peers``): an allowlist by
source IP, which anyone on the same network can spoof; use it on a network
you trust. Datagrams from another address are dropped and counted, and the
first from each address says which setting to change (a WARNING and a
notice), since a phone whose address changed is the usual cause. Nothing is
ever sent back.

Each phone is a peer (``app:sensagram:IP``) admitted as pilot on its first
valid motion sample; it leaves after the policy's ``peer_timeout_s`` of
silence.
"""

from __future__ import annotations

import asyncio
import logging
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass

from wristlinkd.adapters.apps.android import AndroidEventCombiner
from wristlinkd.adapters.connectionless import (
    SessionTable,
    bound_port,
    listen_datagrams,
)
from wristlinkd.core.clock import Clock
from wristlinkd.core.errors import PacketError, PacketErrorCode
from wristlinkd.core.inbox import (
    AppNotice,
    AppProfile,
    SamplesReceived,
    WatchSink,
)
from wristlinkd.core.peers import PeerRegistry, WatchTransport
from wristlinkd.core.protocol import Haptic, Role, StateReport

__all__ = ["PROFILE", "SensaGramServer"]

log = logging.getLogger(__name__)

MAX_DATAGRAM_BYTES = 2048
#: Datagrams of other types from a phone with no motion sample yet, before
#: it is told to select the motion sensors.
_BEFORE_NO_MOTION_NOTICE = 20

#: Where SensaGram's person changes what the stream check reports.
PROFILE = AppProfile(
    name="SensaGram",
    rate_fix=(
        "in SensaGram, Settings > Sampling Rate (Microseconds): 20000 (50 Hz, "
        "its default), then stop and start streaming"
    ),
    sensor_fix=(
        "select Gyroscope in SensaGram's sensor list (with Accelerometer and "
        "Game Rotation Vector)"
    ),
)


@dataclass(frozen=True, slots=True)
class _Phone:
    watch_id: str  # the peer id: SensaGram names no device
    role: Role


class SensaGramServer:
    """Receives SensaGram datagrams from allowlisted phones (module docstring)."""

    def __init__(
        self,
        host: str,
        port: int,
        *,
        allowed_hosts: Iterable[str],
        registry: PeerRegistry,
        sink: WatchSink,
        clock: Clock,
    ) -> None:
        self.host, self.port = host, port
        self._allowed = frozenset(allowed_hosts)
        self._registry = registry
        self._sink = sink
        self._clock = clock
        self._transport: asyncio.DatagramTransport | None = None
        self._combiners: dict[str, AndroidEventCombiner] = {}
        self._seq: dict[str, int] = {}
        self._phones: SessionTable[_Phone] = SessionTable(
            registry=registry,
            sink=sink,
            clock=clock,
            transport=WatchTransport.APP_UDP,
            on_gone=self._forget,
        )
        self.ignored = 0
        self.ignored_hosts: Counter[str] = Counter()
        self._no_motion: Counter[str] = Counter()

    @property
    def ignored_types(self) -> Counter[str]:
        """Return the datagrams that were not motion, by type, over every phone."""
        total: Counter[str] = Counter()
        for combiner in self._combiners.values():
            total.update(combiner.ignored)
        return total

    @property
    def bound_port(self) -> int:
        """Return the port actually bound."""
        return bound_port(self._transport)

    async def start(self) -> None:
        """Bind (raises ``OSError`` if the address is unavailable)."""
        self._transport = await listen_datagrams(
            self.host,
            self.port,
            lambda data, addr: self.on_datagram(data, addr[0]),
            log,
        )
        self._phones.start()  # silent phones leave (the registry decides who)

    def push(self, message: Haptic | StateReport) -> None:
        """SensaGram cannot receive: ignore downlink."""

    async def close(self, reason: str = "daemon shutting down") -> None:
        """Stop listening; every phone leaves."""
        if self._transport is not None:
            self._transport.close()
        await self._phones.close()

    def _forget(self, peer: str) -> None:
        """A phone left: its half-merged events go (its time base runs on)."""
        combiner = self._combiners.get(peer)
        if combiner is not None:
            combiner.forget()

    def _notice(self, peer: str, code: str, text: str, now: float) -> None:
        log.warning("%s: %s", peer, text)
        self._sink.put_control(AppNotice(peer, peer, code, text, now))

    def on_datagram(self, data: bytes, host: str) -> None:
        """Handle one datagram (public for tests)."""
        peer = f"app:sensagram:{host}"
        now = self._clock()
        if host not in self._allowed:
            self.ignored += 1
            self.ignored_hosts[host] += 1
            if self.ignored_hosts[host] == 1 and len(self.ignored_hosts) <= 64:
                self._notice(
                    peer,
                    "not_allowed",
                    f"SensaGram datagrams from {host} are ignored: add {host} to "
                    "[watch] sensagram_peers (and give the phone a fixed address)",
                    now,
                )
            return
        if self._registry.is_banned(peer, now):
            return
        try:
            if len(data) > MAX_DATAGRAM_BYTES:
                raise PacketError(PacketErrorCode.TOO_LARGE, "datagram too large")
            combiner = self._combiners.setdefault(peer, AndroidEventCombiner())
            event = combiner.parse(data)
            sample = None if event is None else combiner.push(event)
            if sample is None:
                if peer in self._phones:
                    return
                self._no_motion[peer] += 1
                if self._no_motion[peer] == _BEFORE_NO_MOTION_NOTICE:
                    self._notice(
                        peer,
                        "no_motion",
                        f"SensaGram on {host} sends no accelerometer events: select "
                        "Accelerometer, Gyroscope and Game Rotation Vector in its "
                        "sensor list (none is selected by default)",
                        now,
                    )
                return
            if peer not in self._phones:
                try:
                    admission = self._registry.admit(
                        peer, peer, WatchTransport.APP_UDP, Role.PILOT, now, token=None
                    )
                except PacketError:  # busy or pilot taken: admit() counted it
                    return
                self._seq[peer] = 0
                self._no_motion.pop(peer, None)
                phone = _Phone(peer, admission.role)
                self._phones.join(peer, phone, admission, now, PROFILE)
            self._seq[peer] += 1
            if self._registry.accept(peer, self._seq[peer], 1, now):
                self._sink.put_samples(SamplesReceived(peer, peer, (sample,), now))
        except PacketError as e:
            if self._registry.reject(peer, WatchTransport.APP_UDP, e, now):
                log.warning("%s: too many bad datagrams; ignoring it for a while", peer)
                self._phones.gone(peer, "too_many_errors", now)
