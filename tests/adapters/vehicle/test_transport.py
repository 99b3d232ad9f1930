"""Byte transports over real loopback sockets and a pseudo-terminal."""

from __future__ import annotations

import asyncio
import logging
import os
import socket
import tty
from collections.abc import Callable
from pathlib import Path

import pytest

from tests.conftest import TICK_S, WAIT_S
from wristlinkd.adapters.vehicle.transport import (
    ByteTransport,
    TransportUnavailable,
    open_transport,
)
from wristlinkd.core.endpoints import parse_endpoint


class Inbox:
    """Collects bytes and connection changes, with awaitable conditions."""

    def __init__(self) -> None:
        self.data = bytearray()
        self.states: list[bool] = []
        self._changed = asyncio.Event()

    def on_data(self, chunk: bytes) -> None:
        self.data += chunk
        self._changed.set()

    def on_connection(self, up: bool) -> None:
        self.states.append(up)
        self._changed.set()

    async def until(self, condition: Callable[[], bool]) -> None:
        async with asyncio.timeout(WAIT_S):
            while not condition():
                self._changed.clear()
                await self._changed.wait()


def _grown_by(inbox: Inbox, n: int) -> Callable[[], bool]:
    """Return a condition: the inbox holds n more bytes than now."""
    target = len(inbox.data) + n
    return lambda: len(inbox.data) == target


@pytest.fixture
async def inbox() -> Inbox:
    """An empty inbox."""
    return Inbox()


async def test_udpin_replies_to_the_last_sender(inbox: Inbox) -> None:
    """udpin delivers datagrams and sends back to whoever sent last."""
    t = await open_transport(
        parse_endpoint("udpin://127.0.0.1:0"), inbox.on_data, inbox.on_connection
    )
    try:
        t.send(b"nobody yet")
        assert t.stats.dropped_out == 1
        port = t.local_port
        assert port
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as peer:
            peer.bind(("127.0.0.1", 0))
            peer.setblocking(False)
            peer.sendto(b"hello", ("127.0.0.1", port))
            await inbox.until(lambda: bytes(inbox.data) == b"hello")
            assert t.connected
            t.send(b"reply")
            loop = asyncio.get_running_loop()
            async with asyncio.timeout(WAIT_S):
                assert await loop.sock_recv(peer, 100) == b"reply"
    finally:
        await t.close()
    assert inbox.states == [True, False]


async def test_udpout_sends_to_its_remote(inbox: Inbox) -> None:
    """udpout sends to a fixed address and receives the replies."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as peer:
        peer.bind(("127.0.0.1", 0))
        peer.setblocking(False)
        port = peer.getsockname()[1]
        t = await open_transport(
            parse_endpoint(f"udpout://127.0.0.1:{port}"), inbox.on_data
        )
        try:
            assert t.connected
            t.send(b"ping")
            loop = asyncio.get_running_loop()
            async with asyncio.timeout(WAIT_S):
                data, addr = await loop.sock_recvfrom(peer, 100)
            assert data == b"ping"
            await loop.sock_sendto(peer, b"pong", addr)
            await inbox.until(lambda: bytes(inbox.data) == b"pong")
            assert t.stats.bytes_out == 4
            assert t.stats.bytes_in == 4
        finally:
            await t.close()


async def test_tcpin_one_client_at_a_time(inbox: Inbox) -> None:
    """tcpin serves one client; a new one replaces it; close ends everything."""
    t = await open_transport(
        parse_endpoint("tcpin://127.0.0.1:0"), inbox.on_data, inbox.on_connection
    )
    try:
        port = t.local_port
        assert port
        r1, w1 = await asyncio.open_connection("127.0.0.1", port)
        w1.write(b"one")
        await inbox.until(lambda: bytes(inbox.data) == b"one")
        t.send(b"to-one")
        async with asyncio.timeout(WAIT_S):
            assert await r1.readexactly(6) == b"to-one"
        r2, w2 = await asyncio.open_connection("127.0.0.1", port)
        w2.write(b"two")
        await inbox.until(lambda: bytes(inbox.data) == b"onetwo")
        async with asyncio.timeout(WAIT_S):
            assert await r1.read() == b""  # the first client was dropped
        t.send(b"to-two")
        async with asyncio.timeout(WAIT_S):
            assert await r2.readexactly(6) == b"to-two"
        w1.close()
        w2.close()
    finally:
        await t.close()
    assert inbox.states[-1] is False


async def test_tcpin_close_with_a_client_logs_no_error(
    inbox: Inbox, caplog: pytest.LogCaptureFixture
) -> None:
    """Closing tcpin while a client is connected ends it without asyncio errors."""
    t = await open_transport(
        parse_endpoint("tcpin://127.0.0.1:0"), inbox.on_data, inbox.on_connection
    )
    port = t.local_port
    assert port
    reader, writer = await asyncio.open_connection("127.0.0.1", port)
    writer.write(b"hi")
    await inbox.until(lambda: bytes(inbox.data) == b"hi")
    await t.close()
    async with asyncio.timeout(WAIT_S):
        assert await reader.read() == b""
    writer.close()
    await asyncio.sleep(0)  # let asyncio run the server's done-callbacks
    assert inbox.states == [True, False]
    assert not [r for r in caplog.records if r.levelno >= logging.ERROR]


async def test_tcpout_reconnects(inbox: Inbox) -> None:
    """tcpout keeps retrying until the server is up, and again after it drops."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    t = await open_transport(
        parse_endpoint(f"tcpout://127.0.0.1:{port}"),
        inbox.on_data,
        inbox.on_connection,
        retry_s=0.05,
    )
    accepted: asyncio.Queue[tuple[asyncio.StreamReader, asyncio.StreamWriter]] = (
        asyncio.Queue()
    )

    async def on_client(r: asyncio.StreamReader, w: asyncio.StreamWriter) -> None:
        await accepted.put((r, w))

    try:
        assert not t.connected
        t.send(b"lost")
        assert t.stats.dropped_out == 1
        for _round in range(2):
            server = await asyncio.start_server(on_client, "127.0.0.1", port)
            async with asyncio.timeout(WAIT_S):
                r, w = await accepted.get()
            await inbox.until(lambda: t.connected)
            t.send(b"hi")
            async with asyncio.timeout(WAIT_S):
                assert await r.readexactly(2) == b"hi"
            w.write(b"back")
            await inbox.until(_grown_by(inbox, 4))
            w.close()
            server.close()
            await server.wait_closed()
            await inbox.until(lambda: not t.connected)
        assert t.stats.connects == 2
    finally:
        await t.close()


async def test_serial_over_a_pty(inbox: Inbox) -> None:
    """serial:// reads and writes a tty in raw mode (a pty stands in)."""
    controller, device = os.openpty()
    tty.setraw(controller)
    os.set_blocking(controller, False)
    name = os.ttyname(device)
    try:
        t = await open_transport(
            parse_endpoint(f"serial://{name}:57600"), inbox.on_data
        )
        try:
            assert t.connected
            os.write(controller, b"\xfd\x09frame")
            await inbox.until(lambda: bytes(inbox.data) == b"\xfd\x09frame")
            t.send(b"setpoint")
            got = bytearray()
            loop = asyncio.get_running_loop()
            readable = asyncio.Event()
            loop.add_reader(controller, readable.set)
            try:
                async with asyncio.timeout(WAIT_S):
                    while len(got) < 8:
                        readable.clear()
                        await readable.wait()
                        try:
                            got += os.read(controller, 100)
                        except BlockingIOError:
                            continue
            finally:
                loop.remove_reader(controller)
            assert bytes(got) == b"setpoint"
        finally:
            await t.close()
        assert not t.connected
    finally:
        os.close(controller)
        os.close(device)


async def test_serial_reopens_after_the_device_goes_away(
    inbox: Inbox, tmp_path: Path
) -> None:
    """A serial device that fails is reopened on the same path when it returns."""
    link = tmp_path / "ttyRADIO"
    first_controller, first_device = os.openpty()
    link.symlink_to(os.ttyname(first_device))
    os.close(first_device)
    t = await open_transport(
        parse_endpoint(f"serial://{link}:57600"),
        inbox.on_data,
        inbox.on_connection,
        retry_s=TICK_S,
    )
    second: tuple[int, int] | None = None
    try:
        assert t.connected
        os.close(first_controller)  # unplugged: reads now fail
        await inbox.until(lambda: not t.connected)
        second = os.openpty()
        tty.setraw(second[0])
        link.unlink()
        link.symlink_to(os.ttyname(second[1]))  # plugged in again
        await inbox.until(lambda: t.connected)
        os.write(second[0], b"back")
        await inbox.until(lambda: bytes(inbox.data).endswith(b"back"))
        assert inbox.states == [True, False, True]
    finally:
        await t.close()
        if second is not None:
            os.close(second[0])
            os.close(second[1])
    assert not t.connected


async def test_serial_buffer_is_bounded(inbox: Inbox) -> None:
    """A stalled serial link drops data beyond the buffer instead of queueing it."""
    controller, device = os.openpty()
    tty.setraw(controller)
    try:
        t = await open_transport(
            parse_endpoint(f"serial://{os.ttyname(device)}:57600"),
            inbox.on_data,
            max_buffer_bytes=100,
        )
        try:
            for _ in range(10):
                t.send(b"x" * 60)
            assert t.stats.dropped_out > 0
        finally:
            await t.close()
    finally:
        os.close(controller)
        os.close(device)


@pytest.mark.parametrize("url", ["serial:///dev/does-not-exist:57600"])
async def test_unavailable_endpoint_raises(url: str, inbox: Inbox) -> None:
    """A device that cannot be opened raises TransportUnavailable."""
    with pytest.raises(TransportUnavailable, match="cannot open"):
        await open_transport(parse_endpoint(url), inbox.on_data)


async def test_port_in_use_raises(inbox: Inbox) -> None:
    """Binding a port in use raises TransportUnavailable (startup exits 69)."""
    first: ByteTransport = await open_transport(
        parse_endpoint("tcpin://127.0.0.1:0"), inbox.on_data
    )
    try:
        port = first.local_port
        with pytest.raises(TransportUnavailable):
            await open_transport(
                parse_endpoint(f"tcpin://127.0.0.1:{port}"), inbox.on_data
            )
    finally:
        await first.close()


@pytest.mark.parametrize("kind", ["tcpin", "tcpout"])
async def test_a_receiver_that_raises_is_logged_and_the_stream_goes_on(
    inbox: Inbox, kind: str, caplog: pytest.LogCaptureFixture
) -> None:
    """Stream chunks are delivered on arrival; a receiver bug on one chunk is
    logged, and the next chunk of the same connection still arrives."""

    def on_data(chunk: bytes) -> None:
        if chunk == b"boom":
            raise RuntimeError("a receiver bug")
        inbox.on_data(chunk)

    async def accept(r: asyncio.StreamReader, w: asyncio.StreamWriter) -> None:
        peers.append(w)

    peers: list[asyncio.StreamWriter] = []
    server = None
    if kind == "tcpin":
        t = await open_transport(
            parse_endpoint("tcpin://127.0.0.1:0"), on_data, inbox.on_connection
        )
        assert t.local_port
        _, writer = await asyncio.open_connection("127.0.0.1", t.local_port)
    else:
        server = await asyncio.start_server(accept, "127.0.0.1", 0)
        port = server.sockets[0].getsockname()[1]
        t = await open_transport(
            parse_endpoint(f"tcpout://127.0.0.1:{port}"), on_data, inbox.on_connection
        )
        await inbox.until(lambda: bool(peers))
        writer = peers[0]
    try:
        await inbox.until(lambda: inbox.states == [True])
        writer.write(b"boom")
        await writer.drain()
        await asyncio.sleep(0.05)  # two writes, two segments: boom first
        writer.write(b"after")
        await inbox.until(lambda: bytes(inbox.data) == b"after")
        assert "the MAVLink receiver failed on 4 bytes" in caplog.text
        assert inbox.states == [True]  # the same connection
        writer.close()
    finally:
        await t.close()
        if server is not None:
            server.close()
            await server.wait_closed()
