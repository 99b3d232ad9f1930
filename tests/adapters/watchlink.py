"""Shared helpers of the watch-link adapter tests (not a test module).

:class:`WatchInbox` is a test sink: two asyncio queues, samples newest-wins,
control never dropped (the daemon's own inbox is ``wristlinkd.core.inbox.Inbox``).
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable

from tests.conftest import TICK_S
from wristlinkd.core.inbox import PeerJoined, PeerLeft, SamplesReceived, WatchControl
from wristlinkd.core.peers import PeerPolicy, PeerRegistry
from wristlinkd.core.signals import ImuSample

TOKEN = "test-pairing-token"


class WatchInbox:
    """Bounded queues from the watch servers to the control task."""

    def __init__(self, max_sample_batches: int = 64, max_control: int = 1024) -> None:
        self.samples: asyncio.Queue[SamplesReceived] = asyncio.Queue(max_sample_batches)
        self.control: asyncio.Queue[WatchControl] = asyncio.Queue(max_control)
        self.dropped_batches = 0
        self.dropped_samples = 0

    def put_samples(self, batch: SamplesReceived) -> None:
        """Queue samples; when full, drop the oldest batch (newest wins)."""
        while True:
            try:
                self.samples.put_nowait(batch)
                return
            except asyncio.QueueFull:
                old = self.samples.get_nowait()
                self.dropped_batches += 1
                self.dropped_samples += len(old.samples)

    def put_control(self, event: WatchControl) -> None:
        """Queue a control event (raises ``asyncio.QueueFull``; see module doc)."""
        self.control.put_nowait(event)


TIMEOUT_S = 100 * TICK_S


def registry(**kw: object) -> PeerRegistry:
    """Return a registry with the test token and the given policy overrides."""
    return PeerRegistry(PeerPolicy(token=TOKEN, **kw))  # type: ignore[arg-type]


def still(t_ms: float) -> ImuSample:
    """Return a sample of a watch lying still, face up."""
    return ImuSample(t_ms, (0.0, 0.0, 9.75), (0.0, 0.0, 0.0))


async def until(condition: Callable[[], bool], timeout_s: float = TIMEOUT_S) -> None:
    """Wait until ``condition()`` holds (polling each event-loop turn)."""
    async with asyncio.timeout(timeout_s):
        while not condition():  # noqa: ASYNC110 (no event to wait on: poll each turn)
            await asyncio.sleep(0)


async def http_request(
    port: int, method: str, path: str, body: bytes = b"", headers: str = ""
) -> tuple[int, bytes]:
    """Send one HTTP/1.1 request to 127.0.0.1:``port``; return (status, body)."""
    reader, writer = await asyncio.open_connection("127.0.0.1", port)
    try:
        length = f"content-length: {len(body)}\r\n" if method == "POST" else ""
        writer.write(
            f"{method} {path} HTTP/1.1\r\nhost: x\r\n{length}{headers}"
            "connection: close\r\n\r\n".encode()
            + body
        )
        await writer.drain()
        raw = await reader.read()
    finally:
        writer.close()
        await writer.wait_closed()
    head, _, payload = raw.partition(b"\r\n\r\n")
    return int(head.split()[1]), payload


async def next_samples(inbox: WatchInbox) -> SamplesReceived:
    """Return the next batch of samples from the inbox."""
    async with asyncio.timeout(TIMEOUT_S):
        return await inbox.samples.get()


async def next_control(inbox: WatchInbox) -> WatchControl:
    """Return the next control event from the inbox."""
    async with asyncio.timeout(TIMEOUT_S):
        return await inbox.control.get()


__all__ = [
    "TICK_S",
    "TIMEOUT_S",
    "TOKEN",
    "PeerJoined",
    "PeerLeft",
    "WatchInbox",
    "http_request",
    "next_control",
    "next_samples",
    "registry",
    "still",
    "until",
]
