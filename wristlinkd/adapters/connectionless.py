"""Shared by the connectionless watch servers: session table, datagram listener.

The UDP, HTTP and SensaGram servers have no connection to tell them that a
watch is gone: the shared :class:`~wristlinkd.core.peers.PeerRegistry`
decides (idle past ``peer_timeout_s``, taken over by the same watch on
another transport, closed for errors) and each server keeps the peers it
serves in a :class:`SessionTable`, which

* tells the sink when a peer joins (:class:`~wristlinkd.core.inbox.PeerJoined`,
  after the :class:`~wristlinkd.core.inbox.PeerLeft` of a peer it replaces)
  and when it leaves, exactly once;
* sweeps every ``peer_timeout_s / 4`` (and whenever the server calls
  :meth:`SessionTable.prune`, before a downlink) for the peers the registry
  says are gone;
* on :meth:`SessionTable.close`, makes every peer leave ("daemon closing").

What a server keeps per peer is its own (an address, the downlink due...):
anything with a ``watch_id`` and a ``role``.

The two datagram servers (UDP, SensaGram) bind with :func:`listen_datagrams`:
each datagram goes to the server's handler, and an exception it raises (a
bug) is logged and the datagram dropped, never the listener (STYLE section 6).

This module is shared by the watch servers (pyproject's import-linter
contracts) and imports none of them.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Callable, ItemsView, Iterator, ValuesView
from typing import Generic, Protocol, TypeVar

from wristlinkd.core.clock import Clock
from wristlinkd.core.inbox import AppProfile, PeerJoined, PeerLeft, WatchSink
from wristlinkd.core.peers import Admission, PeerRegistry, WatchTransport
from wristlinkd.core.protocol import Role

__all__ = ["Address", "Session", "SessionTable", "bound_port", "listen_datagrams"]

log = logging.getLogger(__name__)

#: A datagram's source: (host, port).
Address = tuple[str, int]


class Session(Protocol):
    """What a server keeps of a peer, as far as joining and leaving go."""

    @property
    def watch_id(self) -> str:
        """Return the watch's name."""
        ...

    @property
    def role(self) -> Role:
        """Return the role it was admitted with."""
        ...


S = TypeVar("S", bound=Session)


class SessionTable(Generic[S]):
    """One connectionless server's peers, by peer id (module docstring).

    Args:
        registry: the shared peer policy.
        sink: where joins and leaves go.
        clock: monotonic seconds (the sweeper's).
        transport: the server's transport (which peers the registry expires).
        on_gone: called with the peer id whenever a peer is made to leave,
            held or not (the server forgets per-address state).
    """

    def __init__(
        self,
        *,
        registry: PeerRegistry,
        sink: WatchSink,
        clock: Clock,
        transport: WatchTransport,
        on_gone: Callable[[str], None] | None = None,
    ) -> None:
        self._registry = registry
        self._sink = sink
        self._clock = clock
        self._transport = transport
        self._on_gone = on_gone
        self._peers: dict[str, S] = {}
        self._sweeper: asyncio.Task[None] | None = None

    # -- the table -------------------------------------------------------------

    def __contains__(self, peer: object) -> bool:
        return peer in self._peers

    def __getitem__(self, peer: str) -> S:
        return self._peers[peer]

    def __iter__(self) -> Iterator[str]:
        return iter(self._peers)

    def __len__(self) -> int:
        return len(self._peers)

    def get(self, peer: str) -> S | None:
        """Return a held peer's session, if it is held."""
        return self._peers.get(peer)

    def items(self) -> ItemsView[str, S]:
        """Return (peer id, session) of every held peer."""
        return self._peers.items()

    def values(self) -> ValuesView[S]:
        """Return every held peer's session."""
        return self._peers.values()

    # -- joining and leaving ---------------------------------------------------

    def join(
        self,
        peer: str,
        session: S,
        admission: Admission,
        now: float,
        app: AppProfile | None = None,
    ) -> S:
        """Hold an admitted peer; the one it replaces leaves; tell the sink."""
        self._peers[peer] = session
        if admission.replaced is not None:
            self.gone(admission.replaced, "replaced", now)
        self._sink.put_control(
            PeerJoined(
                peer, session.watch_id, self._transport.value, admission.role, now, app
            )
        )
        log.info(
            "%s: %s joined as %s", peer, session.watch_id, admission.role.name.lower()
        )
        return session

    def gone(self, peer: str, reason: str, now: float) -> None:
        """Forget a peer the registry no longer has; tell the sink if it was held."""
        if self._on_gone is not None:
            self._on_gone(peer)
        session = self._peers.pop(peer, None)
        if session is not None:
            log.info("%s: %s left (%s)", peer, session.watch_id, reason)
            self._sink.put_control(
                PeerLeft(
                    peer, session.watch_id, session.role is Role.PILOT, reason, now
                )
            )

    def leave(self, peer: str, reason: str, now: float) -> None:
        """Make a peer leave the registry and this table (a new hello, a restart)."""
        self._registry.leave(peer, now, reason)
        self.gone(peer, reason, now)

    def prune(self, now: float) -> None:
        """Forget the peers that timed out or that the registry dropped meanwhile."""
        for peer, reason in self._registry.departures(now, self._transport, self):
            self.gone(peer, reason, now)

    # -- the sweeper -----------------------------------------------------------

    def start(self) -> None:
        """Start sweeping every ``peer_timeout_s / 4`` (in the running loop)."""
        self._sweeper = asyncio.create_task(self._sweep())

    async def _sweep(self) -> None:
        period_s = self._registry.policy.peer_timeout_s / 4
        while True:
            await asyncio.sleep(period_s)
            self.prune(self._clock())

    async def close(self) -> None:
        """Stop sweeping; every held peer leaves ("daemon closing")."""
        if self._sweeper is not None:
            self._sweeper.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._sweeper
            self._sweeper = None
        now = self._clock()
        for peer in list(self._peers):
            self.leave(peer, "daemon closing", now)


# -- the datagram listener -----------------------------------------------------


class _Datagrams(asyncio.DatagramProtocol):
    def __init__(
        self, on_datagram: Callable[[bytes, Address], None], log: logging.Logger
    ) -> None:
        self._on_datagram = on_datagram
        self._log = log

    def datagram_received(self, data: bytes, addr: tuple[str | int, ...]) -> None:
        try:
            self._on_datagram(data, (str(addr[0]), int(addr[1])))
        except Exception:
            # STYLE section 6: nothing a peer sends crashes the server.
            self._log.exception("%s: internal error on a datagram", addr[:2])

    def error_received(self, exc: Exception) -> None:
        self._log.debug("socket error %s", exc)


async def listen_datagrams(
    host: str,
    port: int,
    on_datagram: Callable[[bytes, Address], None],
    log: logging.Logger,
) -> asyncio.DatagramTransport:
    """Bind a UDP socket whose datagrams go to ``on_datagram`` (module docstring).

    Args:
        log: the server's logger (for the bugs it meets and socket errors).

    Raises:
        OSError: if the address is unavailable.
    """
    transport, _ = await asyncio.get_running_loop().create_datagram_endpoint(
        lambda: _Datagrams(on_datagram, log), local_addr=(host, port)
    )
    return transport


def bound_port(transport: asyncio.DatagramTransport | None) -> int:
    """Return the port a listener actually bound (useful with port 0)."""
    assert transport is not None, "start() first"
    return int(transport.get_extra_info("sockname")[1])
