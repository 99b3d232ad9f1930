"""UDP server for the compact binary protocol (watch-protocol.md section 2.2 and 5).

Every datagram carries an HMAC-SHA256 tag keyed with the pairing token, so
the decoder authenticates it before parsing its body. A watch opens a session
with a (padded) hello; the welcome returns a random 64-bit session id that
every later datagram carries, and a per-session replay window rejects repeats.

* Replies go only to a **paired** peer (an address with a live session, or
  the sender of a valid hello) and are never larger than the datagram they
  answer: no amplification, no reflection to strangers.
* Datagrams from elsewhere that fail are counted and dropped silently; an
  unpaired address that keeps sending junk is ignored for the policy's
  ``ban_s``. A source address is trivially spoofed on a LAN, and UDP
  duplicates datagrams: junk "from" a paired address, replays, duplicates
  and stale sessions are counted but never held against the address, so
  nobody without the token can get the pilot closed or banned.
* A hello's nonce is remembered: a replayed hello is refused (``replay``),
  a retransmitted one (same address, its session still current) gets the
  same welcome again, so a captured hello cannot take a session over.
* Peers with no valid datagram for ``peer_timeout_s`` leave (pilot freed).
* Downlink (haptic, state, bye) goes to the peer's last address, at most as
  large as its last datagram.
"""

from __future__ import annotations

import asyncio
import logging
import secrets
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass

from wristlinkd.adapters.connectionless import (
    Address,
    SessionTable,
    bound_port,
    listen_datagrams,
)
from wristlinkd.core.clock import Clock
from wristlinkd.core.errors import PacketError, PacketErrorCode, UsageError
from wristlinkd.core.inbox import SamplesReceived, WatchSink
from wristlinkd.core.peers import PeerRegistry, WatchTransport
from wristlinkd.core.protocol import (
    DEFAULT_LIMITS,
    BinaryImu,
    Bye,
    DecodeLimits,
    ErrorReply,
    Haptic,
    Role,
    StateReport,
    UdpHello,
    UdpWelcome,
    decode_packet,
    encode_binary,
    error_reply,
)

__all__ = ["WatchUdpServer"]

log = logging.getLogger(__name__)


#: Rejections raised before the tag is verified: the sender is unproven.
_BEFORE_TAG = frozenset(
    {PacketErrorCode.TOO_LARGE, PacketErrorCode.BAD_TAG, PacketErrorCode.MALFORMED}
)
#: Rejections of authentic but stale datagrams: the network duplicated one,
#: an eavesdropper replayed one, or the daemon restarted and forgot the
#: session. They prove nothing about the sender either.
_STALE = frozenset({PacketErrorCode.REPLAY, PacketErrorCode.BAD_SESSION})
#: Hello nonces remembered, so a captured hello cannot be replayed.
_NONCES_KEPT = 1024


def _random_session() -> int:
    return secrets.randbits(64) or 1


@dataclass(slots=True)
class _Peer:
    peer: str
    watch_id: str
    address: Address
    last_size: int
    role: Role


class WatchUdpServer:
    """The watch UDP listener (module docstring)."""

    def __init__(
        self,
        host: str,
        port: int,
        *,
        registry: PeerRegistry,
        sink: WatchSink,
        clock: Clock,
        limits: DecodeLimits = DEFAULT_LIMITS,
        new_session: Callable[[], int] = _random_session,
    ) -> None:
        self.host, self.port = host, port
        self._registry = registry
        self._sink = sink
        self._clock = clock
        self._limits = limits
        self._new_session = new_session
        self._transport: asyncio.DatagramTransport | None = None
        self._peers: SessionTable[_Peer] = SessionTable(
            registry=registry, sink=sink, clock=clock, transport=WatchTransport.UDP
        )
        self._seq = 0
        self._nonces: OrderedDict[bytes, tuple[str, int]] = OrderedDict()
        self.dropped_replies = 0

    @property
    def bound_port(self) -> int:
        """Return the port actually bound (useful with port 0)."""
        return bound_port(self._transport)

    async def start(self) -> None:
        """Bind and serve (raises ``OSError`` if the address is unavailable)."""
        self._transport = await listen_datagrams(
            self.host, self.port, self.on_datagram, log
        )
        self._peers.start()  # idle peers expire (the registry decides who)
        log.info("watch udp listening on %s:%s", self.host, self.bound_port)

    # -- uplink ----------------------------------------------------------------

    def on_datagram(self, data: bytes, addr: Address) -> None:
        """Handle one datagram (called by the protocol; public for tests)."""
        peer = f"udp:{addr[0]}:{addr[1]}"
        now = self._clock()
        if self._registry.is_banned(peer, now):
            return
        try:
            packet = decode_packet(data, key=self._registry.key, limits=self._limits)
            if isinstance(packet, UdpHello):
                self._on_hello(peer, addr, packet, now)
            else:
                assert isinstance(packet, BinaryImu)
                self._on_imu(addr, len(data), packet, now)
        except PacketError as e:
            log.debug("%s: rejected %s: %s", peer, e.code.value, e.detail)
            if e.code in _STALE or (e.code in _BEFORE_TAG and peer in self._peers):
                self._registry.count(WatchTransport.UDP, e.code)  # unproven: see above
                closed = False
            else:
                closed = self._registry.reject(peer, WatchTransport.UDP, e, now)
            # Reply only to a paired address, or to a sender whose tag verified
            # (it holds the token); never larger than the datagram.
            if peer in self._peers or e.code not in _BEFORE_TAG:
                self._send(error_reply(e), addr, len(data))
            if closed:
                log.warning("%s: too many bad datagrams; ignoring it for a while", peer)
                self._peers.gone(peer, PacketErrorCode.TOO_MANY_ERRORS.value, now)

    def _on_hello(self, peer: str, addr: Address, hello: UdpHello, now: float) -> None:
        seen = self._nonces.get(hello.nonce)
        if seen is not None:
            owner, session = seen
            if owner == peer and self._registry.session_of(peer) == session:
                # A retransmission (the welcome was lost): the same welcome.
                p = self._peers[peer]
                self._send(UdpWelcome(session, hello.nonce, p.role), addr, hello.size)
                return
            raise PacketError(PacketErrorCode.REPLAY, "hello already used")
        if peer in self._peers:  # a watch restarting: a fresh session
            self._peers.leave(peer, "new hello", now)
        try:
            admission = self._registry.admit(
                peer, hello.watch_id, WatchTransport.UDP, hello.role, now, token=None
            )
        except PacketError as e:  # counted by admit(); the sender proved the token
            log.info("%s: refused: %s", peer, e.code.value)
            self._send(error_reply(e), addr, hello.size)
            return
        session = self._new_session()
        while self._registry.peer_of_session(session) is not None:
            session = self._new_session()
        self._registry.open_session(peer, session)
        self._nonces[hello.nonce] = (peer, session)
        if len(self._nonces) > _NONCES_KEPT:
            self._nonces.popitem(last=False)
        self._peers.join(
            peer,
            _Peer(peer, hello.watch_id, addr, hello.size, admission.role),
            admission,
            now,
        )
        self._send(UdpWelcome(session, hello.nonce, admission.role), addr, hello.size)

    def _on_imu(self, addr: Address, size: int, packet: BinaryImu, now: float) -> None:
        owner = self._registry.peer_of_session(packet.session)
        if owner is None:
            raise PacketError(
                PacketErrorCode.BAD_SESSION, "unknown session: send a hello", packet.seq
            )
        pilot = self._registry.accept(owner, packet.seq, len(packet.samples), now)
        p = self._peers[owner]
        # A valid tag and a fresh seq prove it is the watch: follow it if it
        # roamed to another address (the peer id keeps the first one).
        p.address, p.last_size = addr, size
        if pilot:
            self._sink.put_samples(
                SamplesReceived(owner, p.watch_id, packet.samples, now)
            )

    # -- downlink --------------------------------------------------------------

    def _send(
        self,
        message: Haptic | StateReport | ErrorReply | Bye | UdpWelcome,
        addr: Address,
        max_bytes: int,
        session: int = 0,
    ) -> None:
        assert self._transport is not None
        self._seq = (self._seq + 1) & 0xFFFFFFFF
        try:
            data = encode_binary(
                message,
                session=session,
                seq=self._seq,
                key=self._registry.key,
                max_bytes=max_bytes,
            )
        except UsageError:
            self.dropped_replies += 1  # it cannot fit the peer's datagram size
            return
        self._transport.sendto(data, addr)

    def _session(self, peer: str) -> int:
        return self._registry.session_of(peer) or 0

    def push(self, message: Haptic | StateReport) -> None:
        """Send a message: haptics to the pilot only, state to every UDP watch."""
        if self._transport is None:
            return
        self._peers.prune(self._clock())
        for p in list(self._peers.values()):
            if isinstance(message, Haptic) and not self._registry.is_pilot(p.peer):
                continue
            self._send(message, p.address, p.last_size, self._session(p.peer))

    async def close(self, reason: str = "daemon shutting down") -> None:
        """Say bye to every UDP peer, forget them, stop listening."""
        for p in self._peers.values():
            self._send(
                Bye(reason=reason), p.address, p.last_size, self._session(p.peer)
            )
        await self._peers.close()  # every peer leaves
        if self._transport is not None:
            self._transport.close()
            self._transport = None
