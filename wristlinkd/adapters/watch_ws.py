"""WebSocket server for watches: ``ws[s]://HOST:PORT/v1/watch`` (watch-protocol.md 2.1).

Transport -> :func:`~wristlinkd.core.protocol.decode_packet` -> the shared
:class:`~wristlinkd.core.peers.PeerRegistry` -> the sink. Text frames carry
JSON, binary frames the binary encoding; downlink is JSON text.

* The first message must be a hello within ``hello_timeout_s``; a wrong one
  gets an error reply, then close 1008.
* A bad packet gets an error reply, is counted and logged (DEBUG), changes
  nothing; past the policy's error limit the peer is closed with 1008.
* Frames over the decoder's limit get ``too_large``; frames over
  ``hard_max_bytes`` are refused by websockets itself (close 1009).
* :meth:`close` says bye and closes every peer with 1001.
* A pilot that sends no valid data for ``peer_timeout_s`` gets ``bye``
  ``"timed out"`` and is closed with 1000, freeing the pilot role at once
  (UDP and HTTP pilots expire the same way): a page without motion sensors
  must not hold it for the life of its connection.
* Plain GETs of the configured ``pages`` (the browser watch page, ``/watch``)
  are answered on the same listener, so the page and its WebSocket share one
  origin and one TLS certificate (a phone browser needs a secure context for
  motion sensors); ``/`` redirects to ``/watch``. Anything else: 404.
* ``greeting``, when given, is sent to each watch right after its welcome
  (the daemon sends the current state, so a new screen is never blank).
* Guessing the token costs a connection per guess, and an address whose
  hellos had ``error_limit`` wrong tokens within ``error_window_s`` gets
  HTTP 429 before the upgrade for ``ban_s`` (a TCP source address cannot
  be spoofed the way a datagram's can; connections already admitted, such
  as the pilot's, are not touched).
* Memory is bounded whoever connects: at most ``max_pending`` connections
  may be waiting to say hello (more get HTTP 503 before the upgrade), and
  each connection queues at most ``max_queue`` frames; so the worst case is
  ``(max_peers + max_pending) * (max_queue + 1) * hard_max_bytes``.

Uses websockets' new asyncio API (``websockets.asyncio``), no compression
(a deflate bomb costs CPU before any limit applies).

Hot path: once a watch is admitted, each complete data frame is offered, on
arrival (in the connection's ``data_received``), to :meth:`_take`, which
decodes it (JSON samples with :func:`decode_samples_json`, which accepts
exactly what :func:`decode_packet` accepts, anything else with
:func:`decode_packet` itself), checks it with the same
registry and hands a pilot's samples to the sink, with no queue, future or
task switch per frame. It takes only what the session would have accepted
without a word: a valid sample message the registry accepts, while the
session task is idle waiting for a frame and nothing is queued for it (so
order is kept). Anything else (an invalid packet, a hello, a refusal,
invalid UTF-8, a fragmented message, a connection closing) goes the
library's way to the session task, which handles it exactly as before.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import ssl
import weakref
from collections import OrderedDict, deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from http import HTTPStatus
from typing import Literal

from websockets.asyncio.server import Server, ServerConnection, serve
from websockets.datastructures import Headers
from websockets.exceptions import ConnectionClosed
from websockets.frames import Frame, Opcode
from websockets.http11 import Request, Response
from websockets.protocol import Event, Protocol, State
from websockets.streams import StreamReader

try:  # websockets' C unmasking, as websockets.frames itself imports it
    from websockets.speedups import apply_mask
except ImportError:  # pragma: no cover - a build without its C extension
    from websockets.utils import apply_mask

from wristlinkd.adapters.pages import page_headers
from wristlinkd.core.clock import Clock
from wristlinkd.core.errors import PacketError, PacketErrorCode
from wristlinkd.core.inbox import PeerJoined, PeerLeft, SamplesReceived, WatchSink
from wristlinkd.core.peers import PeerRegistry, WatchTransport
from wristlinkd.core.protocol import (
    DEFAULT_LIMITS,
    Batch,
    BinaryImu,
    Bye,
    DecodeLimits,
    Haptic,
    Hello,
    Imu,
    Role,
    StateReport,
    Welcome,
    decode_packet,
    encode_json,
    error_reply,
    samples_of,
)
from wristlinkd.core.sample_decoder import decode_samples_json

__all__ = ["PATH", "Pages", "WatchWebSocketServer"]

log = logging.getLogger(__name__)

PATH = "/v1/watch"
#: Static pages by URL path: (body, Content-Type).
Pages = Mapping[str, tuple[bytes, str]]
CLOSE_NORMAL, CLOSE_GOING_AWAY, CLOSE_POLICY, CLOSE_ERROR = 1000, 1001, 1008, 1011


@dataclass(eq=False)
class _Peer:
    conn: ServerConnection
    peer: str
    watch_id: str = ""
    role: Role = Role.OBSERVER
    reason: str = "closed"
    pushes: asyncio.Queue[str] = field(default_factory=lambda: asyncio.Queue(16))
    wake: asyncio.Event = field(default_factory=asyncio.Event)


def _page_response(status: HTTPStatus, body: bytes, content_type: str) -> Response:
    headers = Headers(page_headers(content_type, len(body)))
    return Response(status.value, status.phrase, headers, body)


class _WatchConnection(ServerConnection):
    """A connection whose complete data frames may be taken on arrival.

    ``take`` (set once the watch is admitted) is offered each complete text
    or binary frame while the connection is open, the session task is
    waiting for the next message and no frame is queued for it; what it
    does not take is queued as usual. (``recv_messages`` is websockets'
    message assembler: ``get_in_progress`` and ``frames`` are how it says a
    reader is waiting on an empty queue; tests/adapters/test_watch_ws.py
    notices if a websockets release changes that.)

    Two ways in. :meth:`data_received` reads whole frames straight from the
    bytes when websockets' parser stands between frames with nothing
    buffered (the usual case: one TCP segment, one or a few whole frames):
    a final, masked, unextended text or binary frame within the size limit
    is unmasked (websockets' own ``apply_mask``) and offered; at the first
    byte it does not vouch for (a control frame, a fragment, a reserved bit,
    an unmasked or oversized frame, a partial frame, or a frame ``take``
    leaves), the rest of the bytes go to websockets, which parses and
    refuses exactly as it always did. Otherwise :meth:`process_event` offers
    the frames websockets parsed.
    """

    take: Callable[[Frame], bool] | None = None
    #: Frames read straight from the bytes and taken (the rest: websockets).
    frames_read = 0

    def data_received(self, data: bytes) -> None:
        if self.take is not None and _between_frames(self.protocol):
            data = self._take_frames(data)
            if not data:
                return
        super().data_received(data)

    def _take_frames(self, data: bytes) -> bytes:
        """Offer the whole data frames at the start of ``data``; return the rest."""
        take, protocol, assembler = self.take, self.protocol, self.recv_messages
        assert take is not None
        limit = protocol.max_message_size
        end, i = len(data), 0
        while i + 6 <= end:
            head, size = data[i], data[i + 1] ^ 0x80  # the mask bit must be set
            if head == 0x81:
                opcode = Opcode.TEXT
            elif head == 0x82:
                opcode = Opcode.BINARY
            else:
                break  # not final, reserved bits, or a control frame
            j = i + 2
            if size == 126:
                if i + 8 > end:
                    break
                size = int.from_bytes(data[j : j + 2], "big")
                j += 2
            elif size > 126:
                break  # unmasked, or a 64-bit length
            if (limit is not None and size > limit) or j + 4 + size > end:
                break
            if not (
                protocol.state is State.OPEN
                and assembler.get_in_progress
                and not len(assembler.frames)
            ):
                break
            payload = apply_mask(data[j + 4 : j + 4 + size], data[j : j + 4])
            if not take(Frame(opcode, payload)):
                break
            self.frames_read += 1
            i = j + 4 + size
        return data[i:] if i else data

    def process_event(self, event: Event) -> None:
        take = self.take
        if (
            take is not None
            and isinstance(event, Frame)
            and event.fin
            and (event.opcode is Opcode.TEXT or event.opcode is Opcode.BINARY)
            and self.protocol.state is State.OPEN
            and self.recv_messages.get_in_progress
            and not len(self.recv_messages.frames)
            and take(event)
        ):
            return
        super().process_event(event)


#: The code of websockets' ``StreamReader.at_eof``: where its parser waits
#: between frames (tests/adapters/test_watch_ws.py notices a change).
_AT_EOF = StreamReader.at_eof.__code__


def _between_frames(protocol: Protocol) -> bool:
    """Is websockets' parser waiting for a new frame, with nothing buffered?"""
    if protocol.reader.buffer or protocol.current_size is not None:
        return False
    # The parser is a chain of generators (ServerProtocol.parse yields from
    # Protocol.parse, which yields from at_eof or Frame.parse): the innermost.
    waiting = protocol.parser
    for _ in range(4):
        inner = getattr(waiting, "gi_yieldfrom", None)
        if inner is None:
            break
        waiting = inner
    return getattr(waiting, "gi_code", None) is _AT_EOF


async def _close(conn: ServerConnection, code: int, reason: str) -> None:
    """Close, draining what the peer still sends so its close frame is seen.

    websockets stops reading when its incoming queue is full; a flooding peer
    would otherwise make the closing handshake wait for ``close_timeout``.
    """
    closing = asyncio.create_task(conn.close(code, reason))
    with contextlib.suppress(ConnectionClosed):
        async for _ in conn:
            pass
    await closing


class WatchWebSocketServer:
    """The watch WebSocket listener (module docstring)."""

    def __init__(
        self,
        host: str,
        port: int,
        *,
        registry: PeerRegistry,
        sink: WatchSink,
        clock: Clock,
        ssl_context: ssl.SSLContext | None = None,
        limits: DecodeLimits = DEFAULT_LIMITS,
        hello_timeout_s: float = 5.0,
        hard_max_bytes: int = 1 << 20,
        pages: Pages | None = None,
        greeting: Callable[[], StateReport | None] | None = None,
        max_pending: int | None = None,
        max_queue: int = 4,
    ) -> None:
        self.host, self.port = host, port
        self._registry = registry
        self._sink = sink
        self._clock = clock
        self._ssl = ssl_context
        self._limits = limits
        self._hello_timeout_s = hello_timeout_s
        self._hard_max_bytes = max(hard_max_bytes, limits.max_text_bytes)
        self._pages = dict(pages or {})
        self._greeting = greeting
        self.page_requests = 0
        self._server: Server | None = None
        self._sweeper: asyncio.Task[None] | None = None
        self._peers: dict[str, _Peer] = {}
        self._closing = False
        #: Connections upgraded but not yet past their hello (weak: a
        #: connection that dies during its handshake is forgotten with it).
        self._pending: weakref.WeakSet[ServerConnection] = weakref.WeakSet()
        self._max_pending = (
            max_pending if max_pending is not None else 4 * registry.policy.max_peers
        )
        self._max_queue = max_queue
        self._busy_logged_at = -math.inf
        self.refused_busy = 0
        #: Wrong-token hellos by source address (bounded), and banned addresses.
        self._guesses: OrderedDict[str, deque[float]] = OrderedDict()
        self._banned: OrderedDict[str, float] = OrderedDict()
        self.refused_banned = 0
        #: Frames accepted on arrival (the hot path), not through the session.
        self.frames_taken = 0

    @property
    def frames_read(self) -> int:
        """Frames of the connected watches read straight from the bytes."""
        return sum(getattr(p.conn, "frames_read", 0) for p in self._peers.values())

    @property
    def bound_port(self) -> int:
        """Return the port actually bound (useful with port 0)."""
        assert self._server is not None, "start() first"
        return int(self._server.sockets[0].getsockname()[1])

    async def start(self) -> None:
        """Bind and serve (raises ``OSError`` if the address is unavailable)."""
        self._server = await serve(
            self._handle,
            self.host,
            self.port,
            ssl=self._ssl,
            process_request=self._check_path,
            max_size=self._hard_max_bytes,
            max_queue=self._max_queue,
            compression=None,
            server_header=None,
            create_connection=_WatchConnection,
        )
        self._sweeper = asyncio.create_task(self._sweep())
        log.info(
            "watch websocket listening on %s:%s%s", self.host, self.bound_port, PATH
        )

    def _check_path(self, conn: ServerConnection, request: Request) -> Response | None:
        path = request.path.split("?", 1)[0]
        if path != PATH:
            page = self._pages.get(path)
            if page is not None:
                self.page_requests += 1
                return _page_response(HTTPStatus.OK, *page)
            if path == "/" and "/watch" in self._pages:
                response = _page_response(HTTPStatus.FOUND, b"", "text/plain")
                response.headers["Location"] = "/watch"
                return response
            return conn.respond(HTTPStatus.NOT_FOUND, f"the watch endpoint is {PATH}\n")
        host = str(conn.remote_address[0])
        until = self._banned.get(host)
        if until is not None:
            if self._clock() < until:
                self.refused_banned += 1
                return conn.respond(
                    HTTPStatus.TOO_MANY_REQUESTS, "too many wrong tokens; wait\n"
                )
            del self._banned[host]
        if len(self._pending) >= self._max_pending:
            self.refused_busy += 1
            now = self._clock()
            if now >= self._busy_logged_at + 10.0:  # a flood logs once per 10 s
                self._busy_logged_at = now
                log.warning(
                    "ws:%s: %d connections have not said hello yet; refusing "
                    "new ones (%d so far)",
                    conn.remote_address[0],
                    len(self._pending),
                    self.refused_busy,
                )
            return conn.respond(HTTPStatus.SERVICE_UNAVAILABLE, "busy, try again\n")
        self._pending.add(conn)
        return None

    # -- downlink ----------------------------------------------------------------

    def push(self, message: Haptic | StateReport) -> None:
        """Queue a message: haptics to the pilot only, state to every watch."""
        text = encode_json(message)
        for p in list(self._peers.values()):
            if not p.watch_id:
                continue
            if isinstance(message, Haptic) and not self._registry.is_pilot(p.peer):
                continue
            if p.pushes.full():  # the newest cue wins over a stale one
                p.pushes.get_nowait()
            p.pushes.put_nowait(text)

    async def _writer(self, p: _Peer) -> None:
        while True:
            text = await p.pushes.get()
            await p.conn.send(text)

    async def close(self, reason: str = "daemon shutting down") -> None:
        """Say bye to every peer, close them with 1001, stop listening."""
        self._closing = True
        if self._sweeper is not None:
            self._sweeper.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._sweeper
        bye = encode_json(Bye(reason=reason))
        for p in list(self._peers.values()):
            with contextlib.suppress(ConnectionClosed):
                await p.conn.send(bye)
            await p.conn.close(CLOSE_GOING_AWAY, reason[:100])
        if self._server is not None:
            self._server.close()
            await self._server.wait_closed()

    async def _sweep(self) -> None:
        """Close a silent pilot (the registry decides who is silent)."""
        period_s = self._registry.policy.peer_timeout_s / 4
        while True:
            await asyncio.sleep(period_s)
            await self._close_silent_pilot(self._clock())

    async def _close_silent_pilot(self, now: float) -> None:
        peer = self._registry.silent_pilot(now, WatchTransport.WEBSOCKET)
        p = self._peers.get(peer) if peer is not None else None
        if p is None:
            return
        p.reason = "timed out"
        self._registry.leave(p.peer, now, p.reason)  # the role frees now
        log.info(
            "%s: %s sent no samples for %g s: closing it (pilot role free)",
            p.peer,
            p.watch_id,
            self._registry.policy.peer_timeout_s,
        )
        with contextlib.suppress(ConnectionClosed):
            await p.conn.send(encode_json(Bye(reason=p.reason)))
        await p.conn.close(CLOSE_NORMAL, p.reason)

    # -- one connection ----------------------------------------------------------

    async def _handle(self, conn: ServerConnection) -> None:
        host, port = conn.remote_address[:2]
        p = _Peer(conn, f"ws:{host}:{port}")
        writer = asyncio.create_task(self._writer(p))
        try:
            await self._session(p)
        except ConnectionClosed:
            pass
        except Exception:
            # STYLE section 6: one catch-all per connection; it closes this peer only.
            log.exception("%s: internal error; closing this connection", p.peer)
            await conn.close(CLOSE_ERROR, "internal error")
        finally:
            if isinstance(conn, _WatchConnection):
                conn.take = None
            self._pending.discard(conn)
            writer.cancel()
            with contextlib.suppress(asyncio.CancelledError, ConnectionClosed):
                await writer
            self._peers.pop(p.peer, None)
            if p.watch_id:  # admitted and not replaced: the control task must know
                self._registry.leave(p.peer, self._clock(), p.reason)
                self._sink.put_control(
                    PeerLeft(
                        p.peer,
                        p.watch_id,
                        p.role is Role.PILOT,
                        p.reason,
                        self._clock(),
                    )
                )
                log.info("%s: %s left (%s)", p.peer, p.watch_id, p.reason)

    async def _reply_error(self, p: _Peer, error: PacketError) -> bool:
        """Send the error, count it; return True when the peer was closed."""
        log.debug("%s: rejected %s: %s", p.peer, error.code.value, error.detail)
        await p.conn.send(encode_json(error_reply(error)))
        if self._registry.reject(
            p.peer, WatchTransport.WEBSOCKET, error, self._clock()
        ):
            log.warning("%s: too many bad packets; closing", p.peer)
            final = PacketError(
                PacketErrorCode.TOO_MANY_ERRORS, "too many bad packets; closing"
            )
            p.reason = PacketErrorCode.TOO_MANY_ERRORS.value
            await p.conn.send(encode_json(error_reply(final)))
            await _close(p.conn, CLOSE_POLICY, "too many bad packets")
            return True
        return False

    async def _refuse(self, p: _Peer, error: PacketError, count: bool = True) -> None:
        """Refuse a hello: error reply, count (admit() counts its own), close 1008."""
        log.info("%s: refused: %s", p.peer, error.code.value)
        if count:
            self._registry.reject(
                p.peer, WatchTransport.WEBSOCKET, error, self._clock()
            )
        if error.code is PacketErrorCode.BAD_TOKEN:
            self._guessed(str(p.conn.remote_address[0]))
        await p.conn.send(encode_json(error_reply(error)))
        await _close(p.conn, CLOSE_POLICY, error.code.value)

    def _guessed(self, host: str) -> None:
        """Count a wrong token from ``host``; ban it past the policy's error limit."""
        policy, now = self._registry.policy, self._clock()
        times = self._guesses.pop(host, None) or deque()
        self._guesses[host] = times  # the newest address last
        times.append(now)
        while times and times[0] <= now - policy.error_window_s:
            times.popleft()
        bound = 4 * policy.max_peers  # an address-spraying guesser costs no memory
        while len(self._guesses) > bound:
            self._guesses.popitem(last=False)
        if len(times) < policy.error_limit:
            return
        del self._guesses[host]
        self._banned[host] = now + policy.ban_s
        while len(self._banned) > bound:
            self._banned.popitem(last=False)
        log.warning(
            "ws:%s: %d wrong tokens within %g s; refusing its connections for %g s",
            host,
            len(times),
            policy.error_window_s,
            policy.ban_s,
        )

    def _decode(self, message: str | bytes) -> object:
        if isinstance(message, str):
            return decode_packet(message.encode("utf-8"), limits=self._limits)
        return decode_packet(message, binary=True, limits=self._limits)

    async def _session(self, p: _Peer) -> None:
        conn = p.conn
        if self._closing:
            await conn.close(CLOSE_GOING_AWAY, "daemon shutting down")
            return
        try:
            async with asyncio.timeout(self._hello_timeout_s):
                first = await conn.recv()
        except TimeoutError:
            await self._refuse(
                p, PacketError(PacketErrorCode.HELLO_TIMEOUT, "no hello in time")
            )
            return
        try:
            hello = self._decode(first)
            if not isinstance(hello, Hello):
                raise PacketError(PacketErrorCode.HELLO_REQUIRED, "send a hello first")
        except PacketError as e:
            await self._refuse(p, e)
            return
        try:
            admission = self._registry.admit(
                p.peer,
                hello.watch_id,
                WatchTransport.WEBSOCKET,
                hello.wanted_role,
                self._clock(),
                token=hello.token,
            )
        except PacketError as e:
            await self._refuse(p, e, count=False)
            return
        p.watch_id, p.role = hello.watch_id, admission.role
        self._peers[p.peer] = p
        self._pending.discard(conn)  # admitted: max_peers bounds it now
        if admission.replaced is not None:
            self._sink.put_control(
                PeerLeft(
                    admission.replaced,
                    hello.watch_id,
                    admission.role is Role.PILOT,
                    "replaced",
                    self._clock(),
                )
            )
            old = self._peers.get(admission.replaced)
            if old is not None:
                old.watch_id = ""  # its leave is recorded: no second PeerLeft
                with contextlib.suppress(ConnectionClosed):
                    await old.conn.send(encode_json(Bye(reason="replaced")))
                await old.conn.close(CLOSE_NORMAL, "replaced")
        policy = self._registry.policy
        role: Literal["pilot", "observer"] = (
            "pilot" if admission.role is Role.PILOT else "observer"
        )
        await conn.send(
            encode_json(
                Welcome(
                    role=role,
                    peer=p.peer,
                    max_sample_rate_hz=policy.max_sample_rate_hz,
                    max_batch_samples=self._limits.max_batch_samples,
                    message=admission.message,
                )
            )
        )
        self._sink.put_control(
            PeerJoined(p.peer, p.watch_id, "websocket", admission.role, self._clock())
        )
        log.info("%s: %s joined as %s (%s)", p.peer, p.watch_id, role, hello.device)
        if self._greeting is not None and (greeting := self._greeting()) is not None:
            await conn.send(encode_json(greeting))
        if isinstance(conn, _WatchConnection):
            conn.take = lambda frame: self._take(p, frame)
        async for message in conn:
            if not p.watch_id:  # replaced on this server
                return
            if self._registry.role_of(p.peer) is None:
                if p.reason == "timed out":  # the sweeper is closing it
                    return
                # Replaced by the same watch on another transport: say so, once.
                p.reason = "replaced"
                await conn.send(encode_json(Bye(reason="replaced")))
                await _close(conn, CLOSE_NORMAL, "replaced")
                return
            try:
                self._on_message(p, self._decode(message))
            except PacketError as e:
                if await self._reply_error(p, e):
                    return

    def _take(self, p: _Peer, frame: Frame) -> bool:
        """Accept a valid sample frame on arrival; False: the session handles it.

        Equal to the session's path for what it takes (same decoder, same
        registry call, same sink), and silent for what it leaves: nothing is
        counted or replied here, so the session's handling of those frames
        is unchanged (the decoder and ``accept`` change no state on refusal).
        """
        if not p.watch_id or self._registry.role_of(p.peer) is None:
            return False  # replaced: the session says so
        try:
            data = bytes(frame.data)
            fast = None
            if frame.opcode is Opcode.TEXT:
                fast = decode_samples_json(data, self._limits)  # UTF-8 checked
                if fast is None:
                    data.decode()  # the library refuses invalid UTF-8 (close 1007)
                    packet = decode_packet(data, limits=self._limits)
            else:
                packet = decode_packet(data, binary=True, limits=self._limits)
            if fast is not None:
                seq, samples = fast
            elif isinstance(packet, Imu | Batch | BinaryImu):
                seq, samples = packet.seq, samples_of(packet)
            else:
                return False
            now = self._clock()
            if self._registry.accept(p.peer, seq, len(samples), now):
                self._sink.put_samples(
                    SamplesReceived(p.peer, p.watch_id, samples, now)
                )
            self.frames_taken += 1
        except (PacketError, UnicodeDecodeError):
            return False
        except Exception:  # a bug: the session meets it again and closes this peer
            log.debug("%s: fast path failed; the session handles it", p.peer)
            return False
        return True

    def _on_message(self, p: _Peer, packet: object) -> None:
        if isinstance(packet, Hello):
            raise PacketError(PacketErrorCode.UNEXPECTED, "already said hello")
        if not isinstance(packet, Imu | Batch | BinaryImu):
            raise PacketError(PacketErrorCode.UNEXPECTED, "not a WebSocket message")
        samples = samples_of(packet)
        now = self._clock()
        if self._registry.accept(p.peer, packet.seq, len(samples), now):
            self._sink.put_samples(SamplesReceived(p.peer, p.watch_id, samples, now))
