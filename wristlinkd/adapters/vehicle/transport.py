"""Bytes to and from a MAVLink peer over asyncio, for every endpoint kind.

This module knows nothing of MAVLink: it moves bytes. The vehicle backend and
the built-in simulator put pymavlink's codec on top (STYLE.md section 11).

=========  ===============================================================
udpin      bind HOST:PORT; send to whoever sent last (as MAVSDK's udpin)
udpout     send to HOST:PORT from an ephemeral port; receive the replies
tcpin      listen on HOST:PORT; one client at a time (a new one replaces it)
tcpout     connect to HOST:PORT; reconnect every ``retry_s`` when it drops
serial     a tty in raw mode at BAUD, read with ``loop.add_reader``;
           reopened every ``retry_s`` after it fails (a USB radio replugged)
=========  ===============================================================

``send`` never blocks and never raises: with no peer (yet), or with the
outgoing buffer over ``max_buffer_bytes`` (a stalled serial radio), the data
is dropped and counted in :attr:`ByteTransport.stats`; MAVLink streams are
periodic, so the next message supersedes it.
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import logging
import os
import termios
import tty
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Protocol, SupportsIndex, cast

from wristlinkd.core.endpoints import Endpoint, Scheme

__all__ = [
    "ByteTransport",
    "OnConnection",
    "OnData",
    "TransportStats",
    "TransportUnavailable",
    "open_transport",
]

log = logging.getLogger(__name__)

#: How long closing a tcpin endpoint waits for its client handler to end.
_CLOSE_GRACE_S = 1.0

OnData = Callable[[bytes], None]
OnConnection = Callable[[bool], None]

_BAUD_CONSTANTS = {
    9600: termios.B9600,
    19200: termios.B19200,
    38400: termios.B38400,
    57600: termios.B57600,
    115200: termios.B115200,
    230400: termios.B230400,
    460800: getattr(termios, "B460800", termios.B230400),
    500000: getattr(termios, "B500000", termios.B230400),
    921600: getattr(termios, "B921600", termios.B230400),
    1500000: getattr(termios, "B1500000", termios.B230400),
}


class TransportUnavailable(OSError):
    """The endpoint cannot be opened (port in use, no such device...)."""


@dataclass(slots=True)
class TransportStats:
    """Counters of one transport."""

    bytes_in: int = 0
    bytes_out: int = 0
    dropped_out: int = 0
    connects: int = 0
    disconnects: int = 0


class ByteTransport(Protocol):
    """A byte pipe to one MAVLink peer."""

    stats: TransportStats

    @property
    def connected(self) -> bool:
        """Return whether there is a peer to send to."""
        ...

    @property
    def local_port(self) -> int | None:
        """Return the bound local port (listening schemes and UDP), if any."""
        ...

    def send(self, data: bytes) -> None:
        """Queue ``data`` for the peer; never blocks or raises."""
        ...

    async def close(self) -> None:
        """Close the endpoint and stop any reconnect loop."""
        ...


class _Base:
    def __init__(self, on_data: OnData, on_connection: OnConnection | None) -> None:
        self.stats = TransportStats()
        self._on_data = on_data
        self._on_connection = on_connection
        self._connected = False

    @property
    def connected(self) -> bool:
        return self._connected

    @property
    def local_port(self) -> int | None:
        return None

    def _set_connected(self, value: bool) -> None:
        if value == self._connected:
            return
        self._connected = value
        if value:
            self.stats.connects += 1
        else:
            self.stats.disconnects += 1
        if self._on_connection is not None:
            self._on_connection(value)

    def _deliver(self, data: bytes) -> None:
        self.stats.bytes_in += len(data)
        self._on_data(data)


class _Datagram(_Base, asyncio.DatagramProtocol):
    """udpin (reply to the last sender) and udpout (a fixed remote)."""

    def __init__(
        self, on_data: OnData, on_connection: OnConnection | None, fixed_remote: bool
    ) -> None:
        super().__init__(on_data, on_connection)
        self._fixed_remote = fixed_remote
        self._transport: asyncio.DatagramTransport | None = None
        self._peer: tuple[str, int] | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        # CPython 3.11's selector datagram transport does not subclass
        # asyncio.DatagramTransport, though it implements it.
        self._transport = cast(asyncio.DatagramTransport, transport)
        if self._fixed_remote:
            self._set_connected(True)

    @property
    def local_port(self) -> int | None:
        if self._transport is None:
            return None
        port: int = self._transport.get_extra_info("sockname")[1]
        return port

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        if not self._fixed_remote:
            if self._peer != addr:
                log.debug("udpin peer is now %s", addr)
            self._peer = addr
            self._set_connected(True)
        self._deliver(data)

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable on a connected socket: the peer is not up yet.
        log.debug("datagram error: %s", exc)

    def send(self, data: bytes) -> None:
        t = self._transport
        if (
            t is None
            or t.is_closing()
            or (not self._fixed_remote and self._peer is None)
        ):
            self.stats.dropped_out += 1
            return
        if self._fixed_remote:
            t.sendto(data)
        else:
            t.sendto(data, self._peer)
        self.stats.bytes_out += len(data)

    async def close(self) -> None:
        if self._transport is not None:
            self._transport.close()
        self._set_connected(False)


class _DirectReader(asyncio.StreamReader):
    """A stream reader that hands each chunk on as it arrives.

    asyncio's own reader buffers a chunk and wakes the task awaiting
    ``read``, which then delivers it: a task step per TCP segment, many a
    second from an autopilot's telemetry. This one delivers in the
    protocol's ``data_received``; the task awaiting :meth:`read` only
    learns of the stream's end (or its error). A receiver that raises is a
    bug: logged, and the stream goes on.
    """

    def __init__(self, deliver: OnData) -> None:
        super().__init__()
        self._direct = deliver

    def feed_data(self, data: Iterable[SupportsIndex]) -> None:
        chunk = bytes(data)
        try:
            self._direct(chunk)
        except Exception:
            log.exception("the MAVLink receiver failed on %d bytes", len(chunk))


class _Stream(_Base):
    """tcpin and tcpout: one stream at a time."""

    def __init__(
        self,
        on_data: OnData,
        on_connection: OnConnection | None,
        max_buffer_bytes: int,
    ) -> None:
        super().__init__(on_data, on_connection)
        self._writer: asyncio.StreamWriter | None = None
        self._reader_task: asyncio.Task[None] | None = None
        self._max_buffer = max_buffer_bytes

    def send(self, data: bytes) -> None:
        w = self._writer
        if (
            w is None
            or w.is_closing()
            or w.transport.get_write_buffer_size() > self._max_buffer
        ):
            self.stats.dropped_out += 1
            return
        w.write(data)
        self.stats.bytes_out += len(data)

    async def _pump(
        self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter
    ) -> None:
        """Deliver everything one stream sends until it ends (a
        :class:`_DirectReader` delivers on arrival; :meth:`read` returns at
        the end)."""
        self._writer = writer
        self._set_connected(True)
        try:
            while chunk := await reader.read(65536):
                self._deliver(chunk)  # (a reader that buffers: not ours)
        except (ConnectionError, OSError) as e:
            log.debug("stream ended: %s", e)
        finally:
            if self._writer is writer:
                self._writer = None
                self._set_connected(False)
            writer.close()
            with contextlib.suppress(ConnectionError, OSError):
                await writer.wait_closed()


class _TcpIn(_Stream):
    def __init__(
        self, on_data: OnData, on_connection: OnConnection | None, max_buffer_bytes: int
    ) -> None:
        super().__init__(on_data, on_connection, max_buffer_bytes)
        self._server: asyncio.Server | None = None
        self._tasks: set[asyncio.Task[None]] = set()

    async def start(self, host: str, port: int) -> None:
        loop = asyncio.get_running_loop()

        def protocol() -> asyncio.StreamReaderProtocol:
            reader = _DirectReader(self._deliver)
            return asyncio.StreamReaderProtocol(reader, self._client, loop=loop)

        self._server = await loop.create_server(protocol, host, port)

    @property
    def local_port(self) -> int | None:
        if self._server is None or not self._server.sockets:
            return None
        port: int = self._server.sockets[0].getsockname()[1]
        return port

    async def _client(
        self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter
    ) -> None:
        old = self._writer
        if old is not None:
            log.info("tcpin: a new client replaces the previous one")
            old.close()
        task = asyncio.current_task()
        assert task is not None
        self._tasks.add(task)
        try:
            await self._pump(reader, writer)
        finally:
            self._tasks.discard(task)

    async def close(self) -> None:
        if self._server is not None:
            self._server.close()
        if self._writer is not None:
            self._writer.close()
        # Closing the stream ends each client handler's read loop. Cancelling
        # a handler instead makes asyncio's start_server callback log
        # "Exception in callback" (3.11 calls task.exception() on it), so
        # cancel only a handler that did not finish.
        if self._tasks:
            await asyncio.wait(list(self._tasks), timeout=_CLOSE_GRACE_S)
        for task in list(self._tasks):
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
        if self._server is not None:
            await self._server.wait_closed()
        self._set_connected(False)


class _TcpOut(_Stream):
    def __init__(
        self,
        on_data: OnData,
        on_connection: OnConnection | None,
        max_buffer_bytes: int,
        retry_s: float,
    ) -> None:
        super().__init__(on_data, on_connection, max_buffer_bytes)
        self._retry_s = retry_s
        self._task: asyncio.Task[None] | None = None
        self._closing = False

    def start(self, host: str, port: int) -> None:
        self._task = asyncio.get_running_loop().create_task(self._run(host, port))

    async def _run(self, host: str, port: int) -> None:
        while not self._closing:
            try:
                reader, writer = await self._connect(host, port)
            except OSError as e:
                log.debug("tcpout %s:%s: %s; retrying", host, port, e)
            else:
                await self._pump(reader, writer)
            if not self._closing:
                await asyncio.sleep(self._retry_s)

    async def _connect(
        self, host: str, port: int
    ) -> tuple[asyncio.StreamReader, asyncio.StreamWriter]:
        """``asyncio.open_connection`` with a :class:`_DirectReader`."""
        loop = asyncio.get_running_loop()
        reader = _DirectReader(self._deliver)
        protocol = asyncio.StreamReaderProtocol(reader, loop=loop)
        transport, _ = await loop.create_connection(lambda: protocol, host, port)
        return reader, asyncio.StreamWriter(transport, protocol, reader, loop)

    async def close(self) -> None:
        self._closing = True
        if self._writer is not None:
            self._writer.close()
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        self._set_connected(False)


class _Serial(_Base):
    """A tty in raw mode; reads via ``add_reader``, writes via a bounded buffer.

    After a read or write fails (the device went away) it tries to open the
    same path again every ``retry_s`` until :meth:`close`.
    """

    def __init__(
        self,
        on_data: OnData,
        on_connection: OnConnection | None,
        max_buffer_bytes: int,
        retry_s: float,
    ) -> None:
        super().__init__(on_data, on_connection)
        self._fd: int | None = None
        self._out = bytearray()
        self._max_buffer = max_buffer_bytes
        self._loop = asyncio.get_running_loop()
        self._retry_s = retry_s
        self._device = ""
        self._baud = 0
        self._reopen_task: asyncio.Task[None] | None = None
        self._closing = False

    def start(self, device: str, baud: int) -> None:
        self._device, self._baud = device, baud
        self._open()

    def _open(self) -> None:
        device, baud = self._device, self._baud
        try:
            fd = os.open(device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError as e:
            raise TransportUnavailable(
                e.errno, f"cannot open {device}: {e.strerror}"
            ) from None
        try:
            tty.setraw(fd)
            attrs = termios.tcgetattr(fd)
            speed = _BAUD_CONSTANTS[baud]
            attrs[4] = attrs[5] = speed  # ispeed, ospeed
            termios.tcsetattr(fd, termios.TCSANOW, attrs)
        except termios.error:
            log.debug("%s is not a tty with settable speed; using it as is", device)
        self._fd = fd
        self._loop.add_reader(fd, self._readable)
        self._set_connected(True)

    def _readable(self) -> None:
        assert self._fd is not None
        try:
            data = os.read(self._fd, 65536)
        except BlockingIOError:
            return
        except OSError as e:
            log.warning("serial read failed: %s", e)
            self._lost()
            return
        if not data:  # raw mode reads block for a byte: 0 is a hang-up
            log.warning("serial %s hung up", self._device)
            self._lost()
            return
        self._deliver(data)

    def _writable(self) -> None:
        assert self._fd is not None
        try:
            n = os.write(self._fd, self._out)
        except BlockingIOError:
            return
        except OSError as e:
            log.warning("serial write failed: %s", e)
            self._lost()
            return
        del self._out[:n]
        if not self._out:
            self._loop.remove_writer(self._fd)

    def send(self, data: bytes) -> None:
        if self._fd is None or len(self._out) + len(data) > self._max_buffer:
            self.stats.dropped_out += 1
            return
        was_empty = not self._out
        self._out += data
        self.stats.bytes_out += len(data)
        if was_empty:
            self._loop.add_writer(self._fd, self._writable)

    def _shutdown_fd(self) -> None:
        if self._fd is None:
            return
        self._loop.remove_reader(self._fd)
        self._loop.remove_writer(self._fd)
        with contextlib.suppress(OSError):
            os.close(self._fd)
        self._fd = None
        self._out.clear()
        self._set_connected(False)

    def _lost(self) -> None:
        self._shutdown_fd()
        if not self._closing and self._reopen_task is None:
            self._reopen_task = self._loop.create_task(self._reopen())

    async def _reopen(self) -> None:
        try:
            while not self._closing:
                await asyncio.sleep(self._retry_s)
                try:
                    self._open()
                except TransportUnavailable as e:
                    log.debug("serial %s still unavailable: %s", self._device, e)
                    continue
                log.info("serial %s reopened", self._device)
                return
        finally:
            self._reopen_task = None

    async def close(self) -> None:
        self._closing = True
        task = self._reopen_task
        if task is not None:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
        self._shutdown_fd()


async def open_transport(
    endpoint: Endpoint,
    on_data: OnData,
    on_connection: OnConnection | None = None,
    *,
    max_buffer_bytes: int = 64 * 1024,
    retry_s: float = 1.0,
) -> ByteTransport:
    """Open ``endpoint`` and start delivering what arrives to ``on_data``.

    Args:
        endpoint: where the peer is.
        on_data: called with each chunk of bytes received (not framed).
        on_connection: called with True / False as a peer appears or goes.
        max_buffer_bytes: outgoing data beyond this is dropped, not queued.
        retry_s: tcpout's reconnect interval, and serial's reopen interval.

    Raises:
        TransportUnavailable: the port is in use, the address cannot be bound,
            or the serial device cannot be opened.
    """
    loop = asyncio.get_running_loop()
    scheme = endpoint.scheme
    try:
        if scheme in (Scheme.UDPIN, Scheme.UDPOUT):
            assert endpoint.address is not None
            addr = (endpoint.address.host, endpoint.address.port)
            fixed = scheme is Scheme.UDPOUT
            factory = lambda: _Datagram(on_data, on_connection, fixed)  # noqa: E731
            if fixed:
                _, proto = await loop.create_datagram_endpoint(
                    factory, remote_addr=addr
                )
            else:
                _, proto = await loop.create_datagram_endpoint(factory, local_addr=addr)
            return proto
        if scheme is Scheme.TCPIN:
            assert endpoint.address is not None
            server = _TcpIn(on_data, on_connection, max_buffer_bytes)
            await server.start(endpoint.address.host, endpoint.address.port)
            return server
        if scheme is Scheme.TCPOUT:
            assert endpoint.address is not None
            client = _TcpOut(on_data, on_connection, max_buffer_bytes, retry_s)
            client.start(endpoint.address.host, endpoint.address.port)
            return client
        assert endpoint.device is not None
        assert endpoint.baud is not None
        serial = _Serial(on_data, on_connection, max_buffer_bytes, retry_s)
        serial.start(endpoint.device, endpoint.baud)
        return serial
    except OSError as e:
        if isinstance(e, TransportUnavailable):
            raise
        code = e.errno or errno.EIO
        raise TransportUnavailable(
            code, f"cannot open {endpoint}: {e.strerror or e}"
        ) from None
