"""HTTP POST listener for JSON batches (watch-protocol.md section 2.3), on h11.

watchOS apps may only use HTTP, and Sensor Logger pushes HTTP: each POST is
self-contained (token, watch id, samples), and the response carries the
downlink due for that watch (the latest state, a haptic cue still within its
ttl), so a watch that posts every 100 ms gets its cues within 100 ms.

Routes:

* ``POST /v1/watch``: a native ``post`` message (section 4.5).
* ``POST <path>`` for each injected app decoder (the daemon passes
  ``{"/v1/apps/sensorlogger": SensorLoggerDecoder()}``); the token comes in
  the query (``?token=...``) or an ``Authorization: Bearer`` header.

An app route follows what its decoder says of the app
(:class:`~wristlinkd.core.inbox.PushDecoder`,
:class:`~wristlinkd.core.inbox.PushBatch`):

* a refusal is answered with the status whose plain-text body the app shows
  its user (``text_status``; Sensor Logger: 499), the line saying what to
  change; a refusal for an app setting (``problem``) is also an
  :class:`~wristlinkd.core.inbox.AppNotice` and never counts toward a ban;
* a body without motion readings that is not refused is answered 200 and
  admits nobody (a phone's location or battery is not a watch);
* a new ``session`` (a new recording, its counter from 0 again) is the
  watch reconnecting: it leaves and joins again, keeping its role;
* bodies the app may send out of order (``in_order`` False) are never
  refused for it: samples older than the newest taken are dropped (counted
  as ``late``) and the rest are used.

Bodies over the decoder's limit are refused from ``Content-Length`` before
they are read (413). At most ``max_connections`` (8 x max_peers) are open
at once; more are closed at once, so memory stays bounded. Status codes:
200 ok; 400 invalid; 401 bad token; 404 path; 405 method; 409 pilot taken;
411 no length; 413 too large; 429 rate limited or banned; 503 busy. Error
bodies are the JSON ``error`` message.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import ssl
import urllib.parse
from collections.abc import Mapping
from dataclasses import dataclass
from typing import NoReturn

import h11

from wristlinkd.adapters.connectionless import SessionTable
from wristlinkd.core.clock import Clock
from wristlinkd.core.errors import PacketError, PacketErrorCode
from wristlinkd.core.inbox import (
    AppNotice,
    AppProfile,
    PushBatch,
    PushDecoder,
    SamplesReceived,
    WatchSink,
)
from wristlinkd.core.peers import PeerRegistry, WatchTransport
from wristlinkd.core.protocol import (
    DEFAULT_LIMITS,
    Bye,
    DecodeLimits,
    Haptic,
    Post,
    Role,
    StateReport,
    Welcome,
    decode_packet,
    error_reply,
    samples_of,
)

__all__ = ["PATH", "WatchHttpServer"]

log = logging.getLogger(__name__)

PATH = "/v1/watch"

_STATUS = {
    PacketErrorCode.TOO_LARGE: 413,
    PacketErrorCode.BAD_TOKEN: 401,
    PacketErrorCode.PILOT_TAKEN: 409,
    PacketErrorCode.RATE_LIMITED: 429,
    PacketErrorCode.TOO_MANY_ERRORS: 429,
    PacketErrorCode.BUSY: 503,
}


@dataclass(slots=True)
class _Peer:
    watch_id: str
    role: Role
    welcomed: bool = False
    state: StateReport | None = None
    haptic: Haptic | None = None
    haptic_until: float = 0.0
    session: str = ""
    last_t_ms: float = float("-inf")
    note: str = ""


class _HttpError(Exception):
    def __init__(self, status: int, error: PacketError) -> None:
        self.status, self.error = status, error


#: Statuses answered as they are on an app route too (the request never
#: reached the decoder, or its body was not read).
_FRAMING = frozenset({404, 405, 411, 413})


def _app_text(error: PacketError) -> str:
    """Return the line an app shows its user for a refused push."""
    if error.code is PacketErrorCode.BAD_TOKEN:
        return (
            "wristlinkd refused the push: wrong token. The push URL must end "
            "with ?token= and the [watch] token of the daemon's configuration"
        )
    if error.code is PacketErrorCode.TOO_MANY_ERRORS:
        return (
            "wristlinkd ignores this phone for a while: too many pushes were "
            "refused (see the daemon's log)"
        )
    return f"wristlinkd refused the push ({error.code.value}): {error.detail}"


class WatchHttpServer:
    """The watch HTTP listener (module docstring)."""

    def __init__(
        self,
        host: str,
        port: int,
        *,
        registry: PeerRegistry,
        sink: WatchSink,
        clock: Clock,
        routes: Mapping[str, PushDecoder] | None = None,
        ssl_context: ssl.SSLContext | None = None,
        limits: DecodeLimits = DEFAULT_LIMITS,
        idle_timeout_s: float = 30.0,
        max_connections: int | None = None,
    ) -> None:
        self.host, self.port = host, port
        self._registry = registry
        self._sink = sink
        self._clock = clock
        self._routes = dict(routes or {})
        self._ssl = ssl_context
        self._limits = limits
        self._idle_timeout_s = idle_timeout_s
        self._server: asyncio.Server | None = None
        self._peers: SessionTable[_Peer] = SessionTable(
            registry=registry, sink=sink, clock=clock, transport=WatchTransport.HTTP
        )
        self._farewell: str | None = None
        self._counters: dict[str, int] = {}
        self.late_samples = 0
        self._connections = 0
        self._max_connections = (
            max_connections
            if max_connections is not None
            else 8 * registry.policy.max_peers
        )
        self.refused_busy = 0

    @property
    def bound_port(self) -> int:
        """Return the port actually bound (useful with port 0)."""
        assert self._server is not None, "start() first"
        return int(self._server.sockets[0].getsockname()[1])

    async def start(self) -> None:
        """Bind and serve (raises ``OSError`` if the address is unavailable)."""
        self._server = await asyncio.start_server(
            self._connection, self.host, self.port, ssl=self._ssl
        )
        self._peers.start()  # idle peers expire (the registry decides who)
        log.info("watch http listening on %s:%s", self.host, self.bound_port)

    def push(self, message: Haptic | StateReport) -> None:
        """Keep a message for the next response: haptics to the pilot, state to all."""
        now = self._clock()
        self._peers.prune(now)
        for peer, p in self._peers.items():
            if isinstance(message, StateReport):
                p.state = message
            elif self._registry.is_pilot(peer):
                p.haptic, p.haptic_until = message, now + message.ttl_s

    async def close(self, reason: str = "daemon shutting down") -> None:
        """Stop listening; POSTs still in flight get a bye; every peer leaves."""
        self._farewell = reason
        if self._server is not None:
            self._server.close()
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(1.0):
                    await self._server.wait_closed()
        await self._peers.close()  # every peer leaves

    # -- HTTP ------------------------------------------------------------------

    async def _connection(
        self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter
    ) -> None:
        if self._connections >= self._max_connections:
            # Memory is bounded whoever connects: each connection may hold a
            # request head and a body (16 KiB + max_message_bytes).
            self.refused_busy += 1
            writer.close()
            return
        self._connections += 1
        conn = h11.Connection(h11.SERVER, max_incomplete_event_size=16384)
        where = writer.get_extra_info("peername")
        try:
            while conn.our_state is not h11.MUST_CLOSE:
                async with asyncio.timeout(self._idle_timeout_s):
                    keep = await self._one_request(conn, reader, writer)
                if not keep or conn.our_state is h11.MUST_CLOSE:
                    break
                conn.start_next_cycle()
        except h11.RemoteProtocolError:
            # Not HTTP/1.1 we accept (bad header, oversize head...): say so, close.
            error = PacketError(PacketErrorCode.MALFORMED, "bad HTTP request")
            body = error_reply(error).model_dump(mode="json", exclude_none=True)
            with contextlib.suppress(h11.LocalProtocolError, ConnectionError):
                await self._respond(conn, writer, 400, body, close=True)
        except (TimeoutError, ConnectionError, h11.LocalProtocolError):
            pass
        except Exception:
            log.exception("http %s: internal error; closing this connection", where)
        finally:
            self._connections -= 1
            writer.close()
            with contextlib.suppress(ConnectionError, TimeoutError):
                async with asyncio.timeout(1.0):
                    await writer.wait_closed()

    async def _next_event(
        self, conn: h11.Connection, reader: asyncio.StreamReader
    ) -> h11.Event | type[h11.PAUSED] | type[h11.NEED_DATA]:
        while True:
            event = conn.next_event()
            if event is not h11.NEED_DATA:
                return event
            conn.receive_data(await reader.read(65536))

    async def _one_request(
        self,
        conn: h11.Connection,
        reader: asyncio.StreamReader,
        writer: asyncio.StreamWriter,
    ) -> bool:
        event = await self._next_event(conn, reader)
        if isinstance(event, h11.ConnectionClosed) or not isinstance(
            event, h11.Request
        ):
            return False
        target = event.target.decode("latin-1")
        path, _, query = target.partition("?")
        headers = {
            k.decode("latin-1").lower(): v.decode("latin-1") for k, v in event.headers
        }
        try:
            if event.method != b"POST":
                raise _HttpError(
                    405, PacketError(PacketErrorCode.UNEXPECTED, "use POST")
                )
            if path != PATH and path not in self._routes:
                raise _HttpError(
                    404, PacketError(PacketErrorCode.UNEXPECTED, f"POST to {PATH}")
                )
            length = headers.get("content-length")
            if length is None or not length.isdigit():
                raise _HttpError(
                    411, PacketError(PacketErrorCode.MALFORMED, "Content-Length needed")
                )
            if int(length) > self._limits.max_text_bytes:
                raise _HttpError(
                    413,
                    PacketError(
                        PacketErrorCode.TOO_LARGE,
                        f"bodies are limited to {self._limits.max_text_bytes} bytes",
                    ),
                )
            body = await self._body(conn, reader)
            peername = writer.get_extra_info("peername")
            remote = str(peername[0]) if peername else "?"
            status, reply = self._handle(path, query, headers, body, remote)
        except _HttpError as e:
            close = e.status in (411, 413)  # the body was not read: end here
            route = self._routes.get(path)
            if route is not None and route.text_status and e.status not in _FRAMING:
                await self._respond(
                    conn, writer, route.text_status, _app_text(e.error), close=False
                )
                return True
            body_json = error_reply(e.error).model_dump(mode="json", exclude_none=True)
            await self._respond(conn, writer, e.status, body_json, close=close)
            return not close
        await self._respond(conn, writer, status, reply, close=False)
        return True

    async def _body(self, conn: h11.Connection, reader: asyncio.StreamReader) -> bytes:
        parts: list[bytes] = []
        while True:
            event = await self._next_event(conn, reader)
            if isinstance(event, h11.Data):
                parts.append(bytes(event.data))
            elif isinstance(event, h11.EndOfMessage):
                return b"".join(parts)
            else:
                raise h11.RemoteProtocolError("unexpected event in a body")

    async def _respond(
        self,
        conn: h11.Connection,
        writer: asyncio.StreamWriter,
        status: int,
        body: Mapping[str, object] | str,
        close: bool,
    ) -> None:
        if isinstance(body, str):
            data, kind = body.encode(), b"text/plain; charset=utf-8"
        else:
            data = json.dumps(body, separators=(",", ":"), allow_nan=False).encode()
            kind = b"application/json"
        headers = [
            (b"content-type", kind),
            (b"content-length", str(len(data)).encode()),
        ]
        if close:
            headers.append((b"connection", b"close"))
        writer.write(conn.send(h11.Response(status_code=status, headers=headers)))
        writer.write(conn.send(h11.Data(data=data)))
        writer.write(conn.send(h11.EndOfMessage()))
        await writer.drain()

    # -- the watch logic -------------------------------------------------------

    def _handle(
        self,
        path: str,
        query: str,
        headers: Mapping[str, str],
        body: bytes,
        remote: str,
    ) -> tuple[int, Mapping[str, object] | str]:
        now = self._clock()
        # Anyone can name a watch in a post: a body that does not decode, or a
        # wrong token, is held against the sender's address (a TCP address
        # cannot be spoofed), never against the watch it names.
        source = f"http-addr:{remote}"
        if self._registry.is_banned(source, now):
            raise _HttpError(
                429, PacketError(PacketErrorCode.TOO_MANY_ERRORS, "ignored for a while")
            )
        if path == PATH:
            batch, token, role = self._native(body, source)
        else:
            token = _token(query, headers)
            if not self._registry.check_token(token):
                # Checked before decoding: a stranger's body costs no parsing.
                self._fail(
                    source, PacketError(PacketErrorCode.BAD_TOKEN, "wrong token"), now
                )
            route = self._routes[path]
            try:
                batch = route.decode(body)
            except PacketError as e:
                self._fail(source, e, now)
            return self._app(route, batch, token, now)
        if not self._registry.check_token(token):
            self._fail(
                source, PacketError(PacketErrorCode.BAD_TOKEN, "wrong token"), now
            )
        peer = f"http:{batch.watch_id}"
        if self._registry.is_banned(peer, now):
            raise _HttpError(
                429, PacketError(PacketErrorCode.TOO_MANY_ERRORS, "ignored for a while")
            )
        p = self._peers.get(peer)
        if p is None:
            p = self._join(peer, batch.watch_id, role, token, now)
        try:
            seq = batch.seq if batch.seq is not None else self._registry_next(peer)
            pilot = self._registry.accept(peer, seq, len(batch.samples), now)
        except PacketError as e:
            self._fail(peer, e, now)
        if pilot:
            self._sink.put_samples(
                SamplesReceived(peer, p.watch_id, batch.samples, now)
            )
        return 200, self._downlink(peer, p, now)

    def _app(
        self, route: PushDecoder, batch: PushBatch, token: str, now: float
    ) -> tuple[int, Mapping[str, object] | str]:
        """Take a decoded app push (module docstring: app routes)."""
        peer = f"http:{batch.watch_id}"
        if self._registry.is_banned(peer, now):
            raise _HttpError(
                429, PacketError(PacketErrorCode.TOO_MANY_ERRORS, "ignored for a while")
            )
        if batch.problem:
            log.warning("%s: %s", peer, batch.problem)
            self._sink.put_control(
                AppNotice(peer, batch.watch_id, batch.problem_code, batch.problem, now)
            )
            if route.text_status:
                return route.text_status, batch.problem
            raise _HttpError(
                400, PacketError(PacketErrorCode.SCHEMA, batch.problem[:120])
            )
        p = self._peers.get(peer)
        if p is not None and batch.session != p.session:
            log.info("%s: a new recording (%s)", peer, batch.session[:40] or "-")
            self._peers.leave(peer, "new recording", now)
            p = None
        if not batch.samples:
            if p is None:
                return 200, {"type": "reply", "messages": []}
            self._registry.touch(peer, now)
            return 200, self._downlink(peer, p, now)
        if p is None:
            p = self._join(peer, batch.watch_id, Role.PILOT, token, now, route.app)
            p.session = batch.session
        samples = batch.samples
        if not batch.in_order:
            samples = tuple(s for s in samples if s.watch_time_ms > p.last_t_ms)
            late = len(batch.samples) - len(samples)
            if late:
                self.late_samples += late
                log.debug("%s: %d late samples dropped", peer, late)
            if not samples:
                self._registry.touch(peer, now)
                return 200, self._downlink(peer, p, now)
        seq = (
            batch.seq
            if batch.in_order and batch.seq is not None
            else self._registry_next(peer)
        )
        try:
            pilot = self._registry.accept(peer, seq, len(samples), now)
        except PacketError as e:
            self._fail(peer, e, now)
        p.last_t_ms = samples[-1].watch_time_ms
        if batch.note and batch.note != p.note:
            p.note = batch.note
            log.info("%s: %s", peer, batch.note)
            self._sink.put_control(
                AppNotice(peer, batch.watch_id, "units", batch.note, now, False)
            )
        if pilot:
            self._sink.put_samples(SamplesReceived(peer, p.watch_id, samples, now))
        return 200, self._downlink(peer, p, now)

    def _native(self, body: bytes, source: str) -> tuple[PushBatch, str, Role]:
        try:
            packet = decode_packet(body, limits=self._limits)
            if not isinstance(packet, Post):
                raise PacketError(
                    PacketErrorCode.UNEXPECTED, "POST a 'post' message (section 4.5)"
                )
        except PacketError as e:
            self._fail(source, e, self._clock())
        batch = PushBatch(packet.watch_id, packet.seq, samples_of(packet))
        return batch, packet.token, packet.wanted_role

    def _registry_next(self, peer: str) -> int:
        # Apps without a counter: number their posts in arrival order.
        counter = self._counters.get(peer, -1) + 1
        self._counters[peer] = counter
        return counter

    def _join(
        self,
        peer: str,
        watch_id: str,
        role: Role,
        token: str,
        now: float,
        app: AppProfile | None = None,
    ) -> _Peer:
        try:
            admission = self._registry.admit(
                peer, watch_id, WatchTransport.HTTP, role, now, token=token
            )
        except PacketError as e:  # counted by admit()
            raise _HttpError(_STATUS.get(e.code, 400), e) from None
        self._counters[peer] = -1
        return self._peers.join(
            peer, _Peer(watch_id, admission.role), admission, now, app
        )

    def _fail(self, peer: str, error: PacketError, now: float) -> NoReturn:
        """Count, maybe ban, and answer with the error (raises _HttpError)."""
        log.debug("%s: rejected %s: %s", peer, error.code.value, error.detail)
        if self._registry.reject(peer, WatchTransport.HTTP, error, now):
            self._peers.gone(peer, PacketErrorCode.TOO_MANY_ERRORS.value, now)
        raise _HttpError(_STATUS.get(error.code, 400), error)

    def _downlink(self, peer: str, p: _Peer, now: float) -> dict[str, object]:
        messages: list[dict[str, object]] = []
        if not p.welcomed:
            p.welcomed = True
            messages.append(
                Welcome(
                    role="pilot" if p.role is Role.PILOT else "observer",
                    peer=peer,
                    max_sample_rate_hz=self._registry.policy.max_sample_rate_hz,
                    max_batch_samples=self._limits.max_batch_samples,
                ).model_dump(mode="json", exclude_none=True)
            )
        if p.state is not None:
            messages.append(p.state.model_dump(mode="json", exclude_none=True))
            p.state = None
        if p.haptic is not None and now < p.haptic_until:
            messages.append(p.haptic.model_dump(mode="json", exclude_none=True))
        p.haptic = None
        if self._farewell is not None:
            messages.append(Bye(reason=self._farewell).model_dump(mode="json"))
        return {"type": "reply", "messages": messages}


def _token(query: str, headers: Mapping[str, str]) -> str:
    """Return the token from ``?token=`` or ``Authorization: Bearer``."""
    values = urllib.parse.parse_qs(query).get("token")
    if values:
        return values[0]
    auth = headers.get("authorization", "")
    scheme, _, value = auth.partition(" ")
    return value.strip() if scheme.lower() == "bearer" else ""
