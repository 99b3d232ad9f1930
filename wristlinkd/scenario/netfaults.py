"""Fault-injecting proxies between a watch and the daemon (STYLE.md section 8).

Faults are injected by wrapping the transport, never by patching the daemon:
the watch talks to the proxy, the proxy to the daemon, and
:class:`LinkFaults` says what goes wrong on the way up (watch -> daemon):

* ``loss``: drop that share of messages;
* ``jitter_s``: delay each message by a uniform 0..jitter_s. Over UDP that
  also reorders them; over a WebSocket (TCP) order is kept, so messages
  bunch up behind a slow one, as on a real congested link;
* ``reorder``: hold back that share of datagrams until ``reorder_depth``
  later ones have passed (UDP only: TCP cannot reorder);
* ``duplicate``: send that share twice (UDP only, for the same reason);
* ``cut``: forward nothing at all (the watch's samples stop; the socket,
  and the downlink, stay open; new WebSocket connections are refused).

:meth:`WsFaultProxy.disconnect` drops every connection at once (the watch's
Wi-Fi went away). Each proxy keeps the wall time of the last IMU message it
forwarded (``last_imu_wall_s``): the "last good sample" of the hold figures.
All coin flips come from ``LinkFaults.rng``: a seed reproduces a run.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import random
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

from websockets.asyncio.client import ClientConnection, connect
from websockets.asyncio.server import Server, ServerConnection, serve
from websockets.exceptions import ConnectionClosed, InvalidHandshake

__all__ = ["LinkFaults", "ProxyCounters", "UdpFaultProxy", "WsFaultProxy"]

log = logging.getLogger(__name__)

Address = tuple[str, int]
#: The UDP binary header's type byte for an IMU packet (watch-protocol.md 5.1).
_UDP_IMU = 0x01


@dataclass
class LinkFaults:
    """What the proxy does to the uplink (change it at any time)."""

    loss: float = 0.0
    jitter_s: float = 0.0
    reorder: float = 0.0
    reorder_depth: int = 3
    duplicate: float = 0.0
    cut: bool = False
    rng: random.Random = field(default_factory=lambda: random.Random(0))

    def clear(self) -> None:
        """Make the link perfect again."""
        self.loss = self.jitter_s = self.reorder = self.duplicate = 0.0
        self.cut = False


@dataclass
class ProxyCounters:
    """What a proxy did."""

    forwarded: int = 0
    dropped: int = 0
    delayed: int = 0
    reordered: int = 0
    duplicated: int = 0
    downlink: int = 0


class _Relay(asyncio.DatagramProtocol):
    def __init__(self, on_datagram: Callable[[bytes, Address], None]) -> None:
        self._on_datagram = on_datagram

    def datagram_received(self, data: bytes, addr: tuple[str | int, ...]) -> None:
        self._on_datagram(data, (str(addr[0]), int(addr[1])))

    def error_received(self, exc: Exception) -> None:
        log.debug("proxy: %s", exc)


class UdpFaultProxy:
    """A UDP proxy: one upstream socket per watch address, faults on the uplink."""

    def __init__(
        self,
        target: Address,
        faults: LinkFaults | None = None,
        *,
        wall: Callable[[], float] = time.time,
    ) -> None:
        self.target = target
        self.faults = faults or LinkFaults()
        self.counters = ProxyCounters()
        self.last_imu_wall_s: float | None = None
        #: Wall times of the newest IMU messages forwarded (gaps, for analysis).
        self.imu_times: deque[float] = deque(maxlen=20_000)
        self._wall = wall
        self._listen: asyncio.DatagramTransport | None = None
        self._upstream: dict[Address, asyncio.DatagramTransport] = {}
        self._held: list[tuple[int, bytes, Address]] = []
        self._timers: set[asyncio.TimerHandle] = set()

    @property
    def url(self) -> str:
        """Return the ``udp://`` URL watches should use."""
        assert self._listen is not None, "start() first"
        host, port = self._listen.get_extra_info("sockname")[:2]
        return f"udp://{host}:{port}"

    async def start(self) -> None:
        """Listen on a free loopback port."""
        loop = asyncio.get_running_loop()
        self._listen, _ = await loop.create_datagram_endpoint(
            lambda: _Relay(self._from_watch), local_addr=("127.0.0.1", 0)
        )

    async def close(self) -> None:
        """Stop forwarding; close every socket."""
        for timer in self._timers:
            timer.cancel()
        for t in self._upstream.values():
            t.close()
        if self._listen is not None:
            self._listen.close()

    async def _upstream_for(self, watch: Address) -> asyncio.DatagramTransport:
        t = self._upstream.get(watch)
        if t is None:
            loop = asyncio.get_running_loop()

            def back(data: bytes, _addr: Address) -> None:
                self.counters.downlink += 1
                if self._listen is not None:
                    self._listen.sendto(data, watch)

            t, _ = await loop.create_datagram_endpoint(
                lambda: _Relay(back), remote_addr=self.target
            )
            self._upstream[watch] = t
        return t

    def _from_watch(self, data: bytes, watch: Address) -> None:
        t = self._upstream.get(watch)
        if t is None:
            task = asyncio.ensure_future(self._upstream_for(watch))
            task.add_done_callback(lambda f: self._uplink(data, watch, f.result()))
            return
        self._uplink(data, watch, t)

    def _uplink(
        self, data: bytes, watch: Address, t: asyncio.DatagramTransport
    ) -> None:
        f, c = self.faults, self.counters
        if f.cut or (f.loss and f.rng.random() < f.loss):
            c.dropped += 1
            return
        copies = 2 if f.duplicate and f.rng.random() < f.duplicate else 1
        c.duplicated += copies - 1
        if f.reorder and f.rng.random() < f.reorder:
            c.reordered += 1
            self._held.append((f.reorder_depth, data, watch))
            return
        for _ in range(copies):
            self._later(data, t)
        self._release_held()

    def _release_held(self) -> None:
        still: list[tuple[int, bytes, Address]] = []
        for left, data, watch in self._held:
            t = self._upstream.get(watch)
            if left <= 1 and t is not None:
                self._later(data, t)
            else:
                still.append((left - 1, data, watch))
        self._held = still

    def _later(self, data: bytes, t: asyncio.DatagramTransport) -> None:
        f = self.faults
        delay = f.rng.uniform(0.0, f.jitter_s) if f.jitter_s > 0 else 0.0
        if delay <= 0.0:
            self._send(data, t)
            return
        self.counters.delayed += 1
        loop = asyncio.get_running_loop()
        timer: asyncio.TimerHandle

        def fire() -> None:
            self._timers.discard(timer)
            self._send(data, t)

        timer = loop.call_later(delay, fire)
        self._timers.add(timer)

    def _send(self, data: bytes, t: asyncio.DatagramTransport) -> None:
        if t.is_closing():
            return
        t.sendto(data)
        self.counters.forwarded += 1
        if len(data) > 3 and data[3] == _UDP_IMU:
            self.last_imu_wall_s = self._wall()
            self.imu_times.append(self.last_imu_wall_s)


@dataclass(eq=False)
class _Pair:
    watch: ServerConnection
    daemon: ClientConnection
    release_at: float = 0.0
    queue: asyncio.Queue[tuple[float, str | bytes]] = field(
        default_factory=asyncio.Queue
    )


class WsFaultProxy:
    """A WebSocket proxy: a server for watches, a client of the daemon per watch."""

    def __init__(
        self,
        target_url: str,
        faults: LinkFaults | None = None,
        *,
        wall: Callable[[], float] = time.time,
    ) -> None:
        self.target_url = target_url
        self.faults = faults or LinkFaults()
        self.counters = ProxyCounters()
        self.last_imu_wall_s: float | None = None
        #: Wall times of the newest IMU messages forwarded (gaps, for analysis).
        self.imu_times: deque[float] = deque(maxlen=20_000)
        self._wall = wall
        self._server: Server | None = None
        self._pairs: set[_Pair] = set()

    @property
    def url(self) -> str:
        """Return the ``ws://`` URL watches should use."""
        assert self._server is not None, "start() first"
        port = self._server.sockets[0].getsockname()[1]
        return f"ws://127.0.0.1:{port}/v1/watch"

    async def start(self) -> None:
        """Listen on a free loopback port."""
        self._server = await serve(
            self._handle, "127.0.0.1", 0, compression=None, max_size=1 << 20
        )

    async def close(self) -> None:
        """Drop every connection and stop listening."""
        self.disconnect()
        if self._server is not None:
            self._server.close()
            await self._server.wait_closed()

    def disconnect(self) -> None:
        """Drop every proxied connection at once, without a closing handshake."""
        for pair in list(self._pairs):
            for conn in (pair.watch, pair.daemon):
                conn.transport.abort()

    async def _handle(self, watch: ServerConnection) -> None:
        if self.faults.cut:  # the network is down: nobody gets through
            await watch.close(1013, "link cut")
            return
        try:
            daemon = await connect(
                self.target_url, compression=None, open_timeout=10, close_timeout=1
            )
        except (OSError, InvalidHandshake, TimeoutError):
            await watch.close(1011, "daemon unreachable")
            return
        pair = _Pair(watch, daemon)
        self._pairs.add(pair)
        try:
            async with asyncio.TaskGroup() as tg:
                tg.create_task(self._up(pair))
                tg.create_task(self._deliver(pair))
                tg.create_task(self._down(pair))
        except* ConnectionClosed:
            pass
        finally:
            self._pairs.discard(pair)
            for conn in (pair.watch, pair.daemon):
                with contextlib.suppress(Exception):
                    conn.transport.abort()

    async def _up(self, pair: _Pair) -> None:
        f, c = self.faults, self.counters
        loop = asyncio.get_running_loop()
        async for message in pair.watch:
            if f.cut or (f.loss and f.rng.random() < f.loss):
                c.dropped += 1
                continue
            now = loop.time()
            delay = f.rng.uniform(0.0, f.jitter_s) if f.jitter_s > 0 else 0.0
            if delay > 0:
                c.delayed += 1
            # TCP keeps order: a message cannot overtake the one before it.
            pair.release_at = max(pair.release_at, now + delay)
            pair.queue.put_nowait((pair.release_at, message))
        raise ConnectionClosed(None, None)

    async def _deliver(self, pair: _Pair) -> None:
        loop = asyncio.get_running_loop()
        while True:
            at, message = await pair.queue.get()
            wait = at - loop.time()
            if wait > 0:
                await asyncio.sleep(wait)
            await pair.daemon.send(message)
            self.counters.forwarded += 1
            if _is_imu(message):
                self.last_imu_wall_s = self._wall()
                self.imu_times.append(self.last_imu_wall_s)

    async def _down(self, pair: _Pair) -> None:
        async for message in pair.daemon:
            self.counters.downlink += 1
            await pair.watch.send(message)
        raise ConnectionClosed(None, None)


def _is_imu(message: str | bytes) -> bool:
    if isinstance(message, bytes):
        return len(message) > 3 and message[3] == _UDP_IMU
    return '"type":"imu"' in message or '"type":"batch"' in message
