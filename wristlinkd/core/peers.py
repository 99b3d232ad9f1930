"""Peer policy shared by every watch transport: who may fly, how fast, how often wrong.

One :class:`PeerRegistry` is built by the daemon and handed to every server
(WebSocket, UDP, HTTP, the app adapters), so the rules hold across transports
(watch-protocol.md section 3):

* **Authentication**: the pairing token, compared in constant time. UDP
  datagrams prove it with their HMAC tag instead (checked by the decoder).
* **Pilot arbitration**: one pilot watch per vehicle. The first watch that
  asks to be pilot gets the role; while it is connected, a second watch is
  admitted as an *observer* (it sees state, its samples are ignored) or, with
  ``second_pilot="refuse"``, refused with ``pilot_taken``. A watch that
  reconnects under the same ``watch_id`` replaces its old connection and
  keeps its role. The pilot slot frees when the pilot leaves (closes, or
  sends nothing valid for ``peer_timeout_s``: connectionless peers expire,
  a WebSocket pilot is closed by its server).
* **Sequence**: on ordered transports ``seq`` must increase; on UDP a sliding
  replay window (RFC 4303 style, ``replay_window`` packets) accepts
  reordering and rejects repeats.
* **Rate limits**: per-peer token buckets on samples and on messages.
* **Bad peers**: ``error_limit`` rejections within ``error_window_s`` and the
  peer is closed (WebSocket 1008); connectionless peers are then ignored for
  ``ban_s``.

Everything takes ``now`` (monotonic seconds); nothing here reads a clock.
A rejected packet changes no state but the counters and the error window.
"""

from __future__ import annotations

import hmac
import math
from collections import Counter, deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Literal

from wristlinkd.core.errors import PacketError, PacketErrorCode, UsageError
from wristlinkd.core.protocol import Role

__all__ = [
    "Admission",
    "PeerEvent",
    "PeerInfo",
    "PeerPolicy",
    "PeerRegistry",
    "ReplayWindow",
    "TokenBucket",
    "WatchLinkStatus",
    "WatchTransport",
]


class WatchTransport(StrEnum):
    """How a peer reaches the daemon."""

    WEBSOCKET = "websocket"
    UDP = "udp"
    HTTP = "http"
    APP = "app"  # a third-party app the daemon dials (SensorServer)
    APP_UDP = "app_udp"  # a third-party app sending datagrams (SensaGram)


#: Transports without a connection: peers expire when idle.
CONNECTIONLESS = frozenset(
    {WatchTransport.UDP, WatchTransport.HTTP, WatchTransport.APP_UDP}
)


@dataclass(frozen=True, slots=True)
class PeerPolicy:
    """The limits of :class:`PeerRegistry` (config ``[watch]``).

    Attributes:
        token: the pairing token.
        second_pilot: what a second would-be pilot gets: ``"observer"`` or
            ``"refuse"`` (error ``pilot_taken``).
        max_peers: connected peers at most (then ``busy``).
        max_sample_rate_hz: sustained samples per second per peer.
        sample_burst: samples a peer may send at once above that rate.
        max_message_rate_hz: sustained messages per second per peer.
        message_burst: messages a peer may send at once above that rate.
        error_limit: this many rejections ...
        error_window_s: ... within this window close the peer.
        peer_timeout_s: a UDP or HTTP peer with no valid packet this long
            leaves (and frees the pilot slot); a WebSocket pilot with no
            samples this long is closed.
        ban_s: a connectionless peer closed for errors is ignored this long.
        replay_window: UDP packets accepted out of order behind the newest.
    """

    token: str
    second_pilot: Literal["observer", "refuse"] = "observer"
    max_peers: int = 8
    max_sample_rate_hz: float = 250.0
    sample_burst: int = 128
    max_message_rate_hz: float = 100.0
    message_burst: int = 50
    error_limit: int = 10
    error_window_s: float = 10.0
    peer_timeout_s: float = 5.0
    ban_s: float = 10.0
    replay_window: int = 64

    def __post_init__(self) -> None:
        if not 8 <= len(self.token) <= 256:
            raise UsageError("the pairing token must have 8..256 characters")
        if self.second_pilot not in ("observer", "refuse"):
            raise UsageError("second_pilot must be 'observer' or 'refuse'")
        for name in ("max_peers", "sample_burst", "message_burst", "error_limit"):
            if getattr(self, name) < 1:
                raise UsageError(f"{name} must be at least 1")
        if not 1 <= self.replay_window <= 1024:
            raise UsageError("replay_window must be in 1..1024")
        for name in (
            "max_sample_rate_hz",
            "max_message_rate_hz",
            "error_window_s",
            "peer_timeout_s",
            "ban_s",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise UsageError(f"{name} must be finite and > 0")


class TokenBucket:
    """A token bucket: ``rate_hz`` tokens per second, at most ``capacity``."""

    __slots__ = ("_at", "_level", "capacity", "rate_hz")

    def __init__(self, rate_hz: float, capacity: float, now: float) -> None:
        self.rate_hz = rate_hz
        self.capacity = capacity
        self._level = capacity
        self._at = now

    def take(self, n: float, now: float) -> bool:
        """Take ``n`` tokens if there are enough; return whether it did."""
        if now > self._at:
            self._level = min(
                self.capacity, self._level + (now - self._at) * self.rate_hz
            )
            self._at = now
        if n > self._level:
            return False
        self._level -= n
        return True

    def refund(self, n: float) -> None:
        """Give back ``n`` tokens taken for something that was then refused."""
        self._level = min(self.capacity, self._level + n)


class ReplayWindow:
    """Sliding-window replay check on sequence numbers (RFC 4303 section 3.4.3)."""

    __slots__ = ("_bits", "highest", "size")

    def __init__(self, size: int) -> None:
        self.size = size
        self.highest = -1
        self._bits = 0  # bit i set: highest - i was seen

    def seen(self, seq: int) -> bool:
        """Return whether ``seq`` is a repeat or older than the window."""
        if seq > self.highest:
            return False
        offset = self.highest - seq
        return offset >= self.size or bool(self._bits >> offset & 1)

    def mark(self, seq: int) -> None:
        """Record ``seq`` as received (call only when :meth:`seen` is False)."""
        if seq > self.highest:
            shift = seq - self.highest
            self._bits = ((self._bits << shift) | 1) & ((1 << self.size) - 1)
            self.highest = seq
        else:
            self._bits |= 1 << (self.highest - seq)


@dataclass(frozen=True, slots=True)
class Admission:
    """The result of a successful hello.

    Attributes:
        role: the role granted.
        message: why it differs from the one asked for, if it does.
        replaced: a peer with the same ``watch_id`` that this one replaces;
            its transport must close it (reason "replaced").
    """

    role: Role
    message: str = ""
    replaced: str | None = None


@dataclass(frozen=True, slots=True)
class PeerEvent:
    """Something that happened to a peer, for the status page.

    Attributes:
        at_s: monotonic time.
        peer: the peer id (transport and address).
        watch_id: the watch's name, if known.
        kind: ``joined``, ``left``, ``refused``, ``closed`` or ``promoted``.
        detail: role, reason or error code.
    """

    at_s: float
    peer: str
    watch_id: str
    kind: str
    detail: str


@dataclass(frozen=True, slots=True)
class PeerInfo:
    """A connected peer, as the status page shows it."""

    peer: str
    watch_id: str
    transport: WatchTransport
    role: Role
    joined_at_s: float
    last_valid_at_s: float
    samples: int
    rejected: int


@dataclass(frozen=True, slots=True)
class WatchLinkStatus:
    """A snapshot of the watch link for the status page and metrics.

    Attributes:
        pilot: the pilot's peer id, if any.
        peers: the connected peers.
        rejected: rejected packets by (transport, error code).
        samples_accepted: samples from the pilot accepted.
        samples_ignored: valid samples from observers, not used.
        events: the most recent peer events, oldest first.
    """

    pilot: str | None
    peers: tuple[PeerInfo, ...]
    rejected: Mapping[tuple[str, str], int]
    samples_accepted: int
    samples_ignored: int
    events: tuple[PeerEvent, ...]


@dataclass(slots=True)
class _Peer:
    peer: str
    watch_id: str
    transport: WatchTransport
    role: Role
    joined_at: float
    last_valid_at: float
    samples: TokenBucket
    messages: TokenBucket
    replay: ReplayWindow | None
    errors: deque[float] = field(default_factory=deque)
    last_seq: int = -1
    session: int | None = None
    sample_count: int = 0
    rejected: int = 0


class PeerRegistry:
    """The one shared peer policy object (module docstring)."""

    def __init__(self, policy: PeerPolicy, max_events: int = 200) -> None:
        self.policy = policy
        self.key = policy.token.encode("utf-8")
        self._peers: dict[str, _Peer] = {}
        self._pilot: str | None = None
        self._sessions: dict[int, str] = {}
        self._banned: dict[str, float] = {}
        self._loose_errors: dict[str, deque[float]] = {}
        self._rejected: Counter[tuple[str, str]] = Counter()
        self._accepted = 0
        self._ignored = 0
        self._events: deque[PeerEvent] = deque(maxlen=max_events)

    # -- views ---------------------------------------------------------------

    @property
    def pilot(self) -> str | None:
        """Return the pilot's peer id, if a pilot is connected."""
        return self._pilot

    def is_pilot(self, peer: str) -> bool:
        """Return whether ``peer`` is the pilot."""
        return peer == self._pilot

    def role_of(self, peer: str) -> Role | None:
        """Return a connected peer's role, or ``None`` when not connected."""
        p = self._peers.get(peer)
        return None if p is None else p.role

    def watch_id_of(self, peer: str) -> str | None:
        """Return a connected peer's watch id."""
        p = self._peers.get(peer)
        return None if p is None else p.watch_id

    def peers(self, transport: WatchTransport | None = None) -> tuple[str, ...]:
        """Return the connected peer ids (of one transport)."""
        return tuple(
            p.peer
            for p in self._peers.values()
            if transport is None or p.transport is transport
        )

    def status(self) -> WatchLinkStatus:
        """Return a snapshot for the status page."""
        return WatchLinkStatus(
            pilot=self._pilot,
            peers=tuple(
                PeerInfo(
                    p.peer,
                    p.watch_id,
                    p.transport,
                    p.role,
                    p.joined_at,
                    p.last_valid_at,
                    p.sample_count,
                    p.rejected,
                )
                for p in self._peers.values()
            ),
            rejected=dict(self._rejected),
            samples_accepted=self._accepted,
            samples_ignored=self._ignored,
            events=tuple(self._events),
        )

    # -- lifecycle -------------------------------------------------------------

    def check_token(self, token: str) -> bool:
        """Return whether ``token`` is the pairing token (constant time)."""
        return hmac.compare_digest(token.encode("utf-8"), self.key)

    def admit(
        self,
        peer: str,
        watch_id: str,
        transport: WatchTransport,
        wanted: Role,
        now: float,
        *,
        token: str | None,
    ) -> Admission:
        """Admit a peer after its hello.

        Args:
            peer: the transport's id for this connection (unique, stable).
            watch_id: the name the watch gave.
            transport: how it connects.
            wanted: the role it asks for.
            now: monotonic time.
            token: the token it presented; ``None`` when the transport has
                already authenticated it (a valid UDP HMAC tag) or the
                operator configured it (an app adapter the daemon dials).

        Raises:
            PacketError: BAD_TOKEN, UNEXPECTED (already admitted), BUSY or
                PILOT_TAKEN. The refusal is counted and recorded.
        """
        try:
            role, message, replaced = self._grant(peer, watch_id, wanted, token)
        except PacketError as e:
            self._rejected[(transport.value, e.code.value)] += 1
            self._events.append(PeerEvent(now, peer, watch_id, "refused", e.code.value))
            raise
        if replaced is not None:
            self._drop(replaced, now, "replaced")
        p = self.policy
        self._peers[peer] = _Peer(
            peer=peer,
            watch_id=watch_id,
            transport=transport,
            role=role,
            joined_at=now,
            last_valid_at=now,
            samples=TokenBucket(p.max_sample_rate_hz, p.sample_burst, now),
            messages=TokenBucket(p.max_message_rate_hz, p.message_burst, now),
            replay=ReplayWindow(p.replay_window)
            if transport is WatchTransport.UDP
            else None,
        )
        if role is Role.PILOT:
            self._pilot = peer
        self._events.append(PeerEvent(now, peer, watch_id, "joined", role.name.lower()))
        return Admission(role, message, replaced)

    def _grant(
        self, peer: str, watch_id: str, wanted: Role, token: str | None
    ) -> tuple[Role, str, str | None]:
        """Return the role, why it differs, and the peer replaced; change nothing.

        Raises:
            PacketError: the refusals :meth:`admit` lists.
        """
        if token is not None and not self.check_token(token):
            raise PacketError(PacketErrorCode.BAD_TOKEN, "wrong pairing token")
        if peer in self._peers:
            raise PacketError(PacketErrorCode.UNEXPECTED, "already said hello")
        replaced = next(
            (p for p in self._peers.values() if p.watch_id == watch_id), None
        )
        if replaced is not None:  # the same watch again: it keeps a pilot's role
            role = replaced.role if wanted is Role.PILOT else Role.OBSERVER
            message = (
                ""
                if role is wanted
                else "the pilot is another watch; you are observing"
            )
            return role, message, replaced.peer
        if len(self._peers) >= self.policy.max_peers:
            raise PacketError(PacketErrorCode.BUSY, "too many watches connected")
        if wanted is Role.PILOT and self._pilot is not None:
            if self.policy.second_pilot == "refuse":
                pilot_id = self._peers[self._pilot].watch_id
                raise PacketError(
                    PacketErrorCode.PILOT_TAKEN, f"{pilot_id} is flying this vehicle"
                )
            return Role.OBSERVER, "another watch is the pilot; you are observing", None
        return wanted, "", None

    def open_session(self, peer: str, session: int) -> None:
        """Bind a UDP session id (from the welcome) to an admitted peer.

        Raises:
            UsageError: if the peer is not admitted or the id is in use.
        """
        p = self._peers.get(peer)
        if p is None or session in self._sessions:
            raise UsageError("open_session needs an admitted peer and a fresh id")
        if p.session is not None:
            self._sessions.pop(p.session, None)
        p.session = session
        self._sessions[session] = peer

    def session_of(self, peer: str) -> int | None:
        """Return a UDP peer's session id."""
        p = self._peers.get(peer)
        return None if p is None else p.session

    def peer_of_session(self, session: int) -> str | None:
        """Return the peer that owns a UDP session id."""
        return self._sessions.get(session)

    def leave(self, peer: str, now: float, reason: str = "closed") -> bool:
        """Forget a peer (closed, timed out...); return whether it was connected."""
        if peer not in self._peers:
            return False
        self._drop(peer, now, reason)
        return True

    def _drop(self, peer: str, now: float, reason: str) -> None:
        p = self._peers.pop(peer)
        if p.session is not None:
            self._sessions.pop(p.session, None)
        if self._pilot == peer:
            self._pilot = None
        self._events.append(PeerEvent(now, peer, p.watch_id, "left", reason))

    def expire(self, now: float, transport: WatchTransport) -> list[str]:
        """Remove ``transport``'s peers idle for ``peer_timeout_s``; return them.

        Only connectionless transports expire (a WebSocket peer leaves when
        its connection closes); each server sweeps its own.
        """
        limit = now - self.policy.peer_timeout_s
        gone = [
            p.peer
            for p in self._peers.values()
            if p.transport is transport
            and transport in CONNECTIONLESS
            and p.last_valid_at < limit
        ]
        for peer in gone:
            self._drop(peer, now, "timed out")
        for key in [k for k, until in self._banned.items() if until <= now]:
            del self._banned[key]
        return gone

    def silent_pilot(self, now: float, transport: WatchTransport) -> str | None:
        """Return the pilot if it is on ``transport`` and silent too long.

        Silent: no valid data for ``peer_timeout_s`` (since it joined, if it
        never sent any). Connectionless pilots expire by themselves
        (:meth:`expire`); a connected one would otherwise keep the role for
        as long as its connection lives, so its server closes it.
        """
        p = self._peers.get(self._pilot) if self._pilot is not None else None
        if p is None or p.transport is not transport:
            return None
        if p.last_valid_at >= now - self.policy.peer_timeout_s:
            return None
        return p.peer

    def departures(
        self, now: float, transport: WatchTransport, known: Iterable[str]
    ) -> list[tuple[str, str]]:
        """Return ``(peer, reason)`` for a server's peers that are gone.

        ``known`` are the peers the server still holds. Gone are those idle
        past ``peer_timeout_s`` (removed now, "timed out") and those the
        registry no longer has: taken over by the same watch on another
        transport, or closed for errors ("replaced").
        """
        gone = [(peer, "timed out") for peer in self.expire(now, transport)]
        expired = {peer for peer, _ in gone}
        gone += [
            (peer, "replaced")
            for peer in known
            if peer not in self._peers and peer not in expired
        ]
        return gone

    def is_banned(self, key: str, now: float) -> bool:
        """Return whether a connectionless address is being ignored."""
        until = self._banned.get(key)
        return until is not None and now < until

    # -- per packet ------------------------------------------------------------

    def accept(self, peer: str, seq: int, n_samples: int, now: float) -> bool:
        """Check a decoded data message from ``peer`` against the stateful rules.

        Returns:
            True when its samples are the pilot's and go to the control task;
            False for an observer (valid, counted, not used).

        Raises:
            PacketError: HELLO_REQUIRED (not admitted), OUT_OF_ORDER (ordered
                transports) or REPLAY (UDP), RATE_LIMITED. Nothing changes then.
        """
        p = self._peers.get(peer)
        if p is None:
            raise PacketError(PacketErrorCode.HELLO_REQUIRED, "send a hello first", seq)
        if p.replay is not None:
            if p.replay.seen(seq):
                raise PacketError(
                    PacketErrorCode.REPLAY, "sequence number already used", seq
                )
        elif seq <= p.last_seq:
            raise PacketError(
                PacketErrorCode.OUT_OF_ORDER,
                f"seq must increase (last was {p.last_seq})",
                seq,
            )
        # Check both buckets before taking from either, so a refusal takes nothing.
        if not p.messages.take(1, now):
            raise PacketError(
                PacketErrorCode.RATE_LIMITED,
                f"more than {self.policy.max_message_rate_hz:g} messages/s",
                seq,
            )
        if not p.samples.take(n_samples, now):
            p.messages.refund(1)
            raise PacketError(
                PacketErrorCode.RATE_LIMITED,
                f"more than {self.policy.max_sample_rate_hz:g} samples/s",
                seq,
            )
        if p.replay is not None:
            p.replay.mark(seq)
        p.last_seq = max(p.last_seq, seq)
        p.last_valid_at = now
        p.sample_count += n_samples
        if p.role is Role.PILOT:
            self._accepted += n_samples
            return True
        self._ignored += n_samples
        return False

    def touch(self, peer: str, now: float) -> None:
        """Note a valid packet without samples (keeps a UDP/HTTP peer alive)."""
        p = self._peers.get(peer)
        if p is not None:
            p.last_valid_at = now

    def reject(
        self, peer: str, transport: WatchTransport, error: PacketError, now: float
    ) -> bool:
        """Count a rejected packet; return True when the peer must now be closed.

        Unadmitted peers are tracked by ``peer`` as well, so a flood of junk
        from one address is closed (and, connectionless, banned) the same way.
        """
        self._rejected[(transport.value, error.code.value)] += 1
        p = self._peers.get(peer)
        if p is not None:
            p.rejected += 1
            errors = p.errors
        else:
            errors = self._loose_errors.setdefault(peer, deque())
            if len(self._loose_errors) > 4 * self.policy.max_peers:
                # Bound the memory an address-spraying flood can take (the
                # newest entry is this peer's, so the oldest is another's).
                del self._loose_errors[next(iter(self._loose_errors))]
        errors.append(now)
        while errors and errors[0] <= now - self.policy.error_window_s:
            errors.popleft()
        if len(errors) < self.policy.error_limit:
            return False
        self._loose_errors.pop(peer, None)
        watch_id = p.watch_id if p is not None else ""
        self._events.append(
            PeerEvent(now, peer, watch_id, "closed", PacketErrorCode.TOO_MANY_ERRORS)
        )
        if p is not None:
            self._drop(peer, now, PacketErrorCode.TOO_MANY_ERRORS.value)
        if transport in CONNECTIONLESS:
            self._banned[peer] = now + self.policy.ban_s
        return True

    def count(self, transport: WatchTransport, code: PacketErrorCode) -> None:
        """Count a rejection that belongs to no peer (e.g. a forged datagram)."""
        self._rejected[(transport.value, code.value)] += 1
