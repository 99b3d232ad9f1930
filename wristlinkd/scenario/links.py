"""The scripted pilot's watch links: WebSocket (JSON) and UDP (tagged binary).

A link opens a session (hello -> welcome), sends one sample per message and
hands every downlink message to a callback. Both reconnect the way a real
watch app does, so a daemon restart or a dropped connection is survivable:

* WebSocket: a send on a closed connection drops that sample and dials
  again (at most every ``retry_s``) with the same ``watch_id``, which keeps
  the pilot role (watch-protocol.md section 3);
* UDP: a ``bad_session`` reply, or no welcome, sends a new hello
  (section 2.2); samples sent meanwhile are lost, as they would be.

Neither link ever raises from :meth:`WatchLink.send`: what the daemon does
with a lost watch is what the fault tests look at.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import secrets
import time
import urllib.parse
from collections.abc import Callable
from typing import Protocol

from websockets.asyncio.client import ClientConnection, connect
from websockets.exceptions import ConnectionClosed, InvalidHandshake

from wristlinkd.core.errors import PacketError
from wristlinkd.core.protocol import (
    PROTOCOL_VERSION,
    ErrorReply,
    Hello,
    Imu,
    Role,
    UdpWelcome,
    decode_downlink_binary,
    decode_downlink_json,
    encode_binary_imu,
    encode_json,
    encode_udp_hello,
)
from wristlinkd.core.signals import ImuSample

__all__ = ["LinkError", "OnDownlink", "UdpLink", "WatchLink", "WsLink", "open_link"]

log = logging.getLogger(__name__)

OnDownlink = Callable[[object], None]


class LinkError(RuntimeError):
    """The daemon refused the hello (wrong token, busy...) or never answered."""


class WatchLink(Protocol):
    """What a scripted pilot needs of a transport."""

    reconnects: int

    async def open(self) -> None:
        """Say hello and wait for the welcome.

        Raises:
            LinkError: refused, or no welcome in time.
        """
        ...

    async def send(self, seq: int, sample: ImuSample) -> None:
        """Send one sample (dropped, never raised, while the link is down)."""
        ...

    async def close(self) -> None:
        """Close the link."""
        ...


class WsLink:
    """``ws://HOST:PORT/v1/watch``: JSON ``imu`` text frames, JSON downlink."""

    def __init__(
        self,
        url: str,
        token: str,
        watch_id: str,
        rate_hz: float,
        on_message: OnDownlink,
        *,
        role: str = "pilot",
        retry_s: float = 0.5,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.url, self.token, self.watch_id = url, token, watch_id
        self.rate_hz = rate_hz
        self.role = role
        self.retry_s = retry_s
        self.reconnects = 0
        self._on_message = on_message
        self._clock = clock
        self._ws: ClientConnection | None = None
        self._reader: asyncio.Task[None] | None = None
        self._dialing: asyncio.Task[None] | None = None
        self._last_dial = -float("inf")

    async def open(self) -> None:
        """Connect, say hello, wait for the welcome."""
        self._last_dial = self._clock()
        try:
            ws = await connect(self.url, open_timeout=10, close_timeout=2)
        except (OSError, InvalidHandshake, TimeoutError) as e:
            raise LinkError(f"cannot connect to {self.url}: {e}") from e
        hello = Hello(
            type="hello",
            protocol=PROTOCOL_VERSION,
            watch_id=self.watch_id,
            token=self.token,
            role="observer" if self.role == "observer" else "pilot",
            device="wristlinkd scripted pilot",
            rate_hz=self.rate_hz,
        )
        try:
            await ws.send(encode_json(hello))
            welcome = json.loads(await asyncio.wait_for(ws.recv(), 10))
        except (ConnectionClosed, TimeoutError) as e:
            await ws.close()
            raise LinkError(f"no welcome from {self.url}: {e}") from e
        if welcome.get("type") != "welcome":
            await ws.close()
            raise LinkError(f"the daemon refused the hello: {welcome}")
        self._ws = ws
        self._reader = asyncio.create_task(self._read(ws))

    async def _read(self, ws: ClientConnection) -> None:
        with contextlib.suppress(ConnectionClosed):
            async for raw in ws:
                try:
                    message = decode_downlink_json(raw)
                except PacketError:  # a malformed message: keep reading
                    continue
                self._on_message(message)

    async def send(self, seq: int, sample: ImuSample) -> None:
        """Send one ``imu``; on a closed connection, drop it and redial."""
        ws = self._ws
        if ws is not None:
            imu = Imu(
                type="imu",
                seq=seq,
                t_ms=sample.watch_time_ms,
                acc=sample.acc_m_s2,
                gyro=sample.gyro_rad_s,
                lin=sample.lin_m_s2,
                quat=sample.quat_wxyz,
            )
            try:
                await ws.send(encode_json(imu))
                return
            except ConnectionClosed:
                self._ws = None
        self._redial()

    def _redial(self) -> None:
        if self._dialing is not None and not self._dialing.done():
            return
        if self._clock() - self._last_dial < self.retry_s:
            return
        self._dialing = asyncio.create_task(self._reopen())

    async def _reopen(self) -> None:
        await self._stop_reader()
        try:
            await self.open()
        except LinkError as e:
            log.info("watch link: %s", e)
            return
        self.reconnects += 1

    async def _stop_reader(self) -> None:
        if self._reader is not None:
            self._reader.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._reader
            self._reader = None

    async def close(self) -> None:
        """Close the connection and stop reading."""
        if self._dialing is not None:
            self._dialing.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._dialing
        if self._ws is not None:
            await self._ws.close()
            self._ws = None
        await self._stop_reader()


class _Datagrams(asyncio.DatagramProtocol):
    def __init__(self, on_datagram: Callable[[bytes], None]) -> None:
        self._on_datagram = on_datagram

    def datagram_received(self, data: bytes, addr: object) -> None:
        self._on_datagram(data)

    def error_received(self, exc: Exception) -> None:
        log.debug("watch link udp: %s", exc)


class UdpLink:
    """``udp://HOST:PORT``: tagged binary datagrams, one sample each."""

    def __init__(
        self,
        url: str,
        token: str,
        watch_id: str,
        on_message: OnDownlink,
        *,
        role: str = "pilot",
        hello_timeout_s: float = 0.5,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        parts = urllib.parse.urlsplit(url)
        if parts.hostname is None or parts.port is None:
            raise LinkError("udp URLs need a host and a port: udp://HOST:PORT")
        self.address = (parts.hostname, parts.port)
        self.key = token.encode("utf-8")
        self.watch_id = watch_id
        self.role = Role.OBSERVER if role == "observer" else Role.PILOT
        self.hello_timeout_s = hello_timeout_s
        self.reconnects = 0
        self.session = 0
        self._on_message = on_message
        self._clock = clock
        self._transport: asyncio.DatagramTransport | None = None
        self._nonce = b""
        self._hello_at = -float("inf")
        self._welcomed = asyncio.Event()
        self._refused: str | None = None

    @property
    def local_address(self) -> tuple[str, int]:
        """Return the link's own address (the daemon's name for this watch)."""
        assert self._transport is not None, "open() first"
        host, port = self._transport.get_extra_info("sockname")[:2]
        return str(host), int(port)

    def sendto(self, data: bytes) -> None:
        """Send raw bytes from this link's socket (a spoofing attacker's view)."""
        if self._transport is not None:
            self._transport.sendto(data)

    async def open(self) -> None:
        """Send hellos until a welcome with our nonce comes back."""
        loop = asyncio.get_running_loop()
        self._transport, _ = await loop.create_datagram_endpoint(
            lambda: _Datagrams(self._received), remote_addr=self.address
        )
        for _attempt in range(10):
            self._hello()
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(self.hello_timeout_s):
                    await self._welcomed.wait()
                    return
            if self._refused is not None:
                raise LinkError(f"refused: {self._refused}")
        raise LinkError("no welcome from the daemon (is the token right?)")

    def _hello(self) -> None:
        assert self._transport is not None
        self._nonce = secrets.token_bytes(8)
        self._hello_at = self._clock()
        self._welcomed.clear()
        self._transport.sendto(
            encode_udp_hello(
                self.watch_id, nonce=self._nonce, key=self.key, role=self.role
            )
        )

    def _received(self, data: bytes) -> None:
        try:
            message = decode_downlink_binary(data, key=self.key)
        except PacketError:
            return
        if isinstance(message, UdpWelcome):
            if message.nonce == self._nonce:
                if self.session:
                    self.reconnects += 1
                self.session = message.session
                self._welcomed.set()
            return
        if isinstance(message, ErrorReply):
            if message.code == "bad_session":
                self._rehello()
            elif not self._welcomed.is_set():
                self._refused = f"{message.code}: {message.message}"
        self._on_message(message)

    def _rehello(self) -> None:
        if self._clock() - self._hello_at >= self.hello_timeout_s:
            self._hello()

    async def send(self, seq: int, sample: ImuSample) -> None:
        """Send one tagged IMU datagram (a new hello when the session is gone)."""
        if self._transport is None:
            return
        if not self._welcomed.is_set():
            self._rehello()
            return
        self._transport.sendto(
            encode_binary_imu([sample], seq=seq, session=self.session, key=self.key)
        )

    async def close(self) -> None:
        """Close the socket."""
        if self._transport is not None:
            self._transport.close()
            self._transport = None


def open_link(
    url: str,
    token: str,
    watch_id: str,
    rate_hz: float,
    on_message: OnDownlink,
    *,
    role: str = "pilot",
) -> WatchLink:
    """Return the link for ``url``'s scheme (``ws``/``wss`` or ``udp``).

    Raises:
        LinkError: for another scheme.
    """
    scheme = url.partition("://")[0]
    if scheme in ("ws", "wss"):
        return WsLink(url, token, watch_id, rate_hz, on_message, role=role)
    if scheme == "udp":
        return UdpLink(url, token, watch_id, on_message, role=role)
    raise LinkError(f"the scripted pilot speaks ws://, wss:// or udp://, not {url!r}")
