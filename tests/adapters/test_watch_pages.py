"""The watch WebSocket listener also serves the browser watch page, and greets."""

from __future__ import annotations

import asyncio
import json
from collections.abc import AsyncIterator

import pytest
from websockets.asyncio.client import connect

from tests.adapters.watchlink import TOKEN, WatchInbox, registry
from tests.conftest import WAIT_S
from wristlinkd.adapters.pages import PAGE_POLICY
from wristlinkd.adapters.watch_ws import WatchWebSocketServer
from wristlinkd.core.protocol import StateReport, encode_json

PAGE = b"<!doctype html><title>watch</title>"
GREETING = StateReport(
    state="hovering", phase="idle", gesture=None, accepted=True, message=""
)


@pytest.fixture
async def server() -> AsyncIterator[WatchWebSocketServer]:
    """A watch listener with one page and a greeting, on a free port."""
    s = WatchWebSocketServer(
        "127.0.0.1",
        0,
        registry=registry(),
        sink=WatchInbox(),
        clock=asyncio.get_running_loop().time,
        pages={
            "/watch": (PAGE, "text/html; charset=utf-8"),
            "/watch.js": (b"'use strict';", "text/javascript; charset=utf-8"),
        },
        greeting=lambda: GREETING,
    )
    await s.start()
    yield s
    await s.close()


async def get(port: int, path: str) -> tuple[int, dict[str, str], bytes]:
    """Do one HTTP/1.1 GET with a raw stream."""
    reader, writer = await asyncio.open_connection("127.0.0.1", port)
    writer.write(f"GET {path} HTTP/1.1\r\nHost: x\r\n\r\n".encode())
    async with asyncio.timeout(WAIT_S):
        head = await reader.readuntil(b"\r\n\r\n")
        lines = head.decode().split("\r\n")
        headers = dict(line.split(": ", 1) for line in lines[1:] if line)
        body = await reader.readexactly(int(headers.get("Content-Length", "0")))
    writer.close()
    await writer.wait_closed()
    return int(lines[0].split()[1]), headers, body


async def test_pages_are_served_beside_the_websocket(
    server: WatchWebSocketServer,
) -> None:
    """GET /watch returns the page with a same-origin policy; others are 404."""
    port = server.bound_port
    code, headers, body = await get(port, "/watch?x=1")
    assert (code, body) == (200, PAGE)
    assert headers["Content-Type"] == "text/html; charset=utf-8"
    assert headers["Content-Security-Policy"] == PAGE_POLICY
    assert headers["Cache-Control"] == "no-store"
    assert (await get(port, "/watch.js"))[0] == 200
    code, headers, _ = await get(port, "/")
    assert (code, headers["Location"]) == (302, "/watch")
    assert (await get(port, "/index.html"))[0] == 404
    assert server.page_requests == 2  # the redirect is not a page


async def test_a_watch_is_greeted_with_the_state_after_its_welcome(
    server: WatchWebSocketServer,
) -> None:
    """The first messages are the welcome, then the greeting's state."""
    url = f"ws://127.0.0.1:{server.bound_port}/v1/watch"
    async with connect(url, proxy=None) as ws:
        await ws.send(
            json.dumps(
                {"type": "hello", "protocol": 1, "watch_id": "w", "token": TOKEN}
            )
        )
        async with asyncio.timeout(WAIT_S):
            welcome = json.loads(await ws.recv())
            state = json.loads(await ws.recv())
    assert welcome["type"] == "welcome"
    assert state == json.loads(encode_json(GREETING))


async def test_without_pages_the_root_is_not_found() -> None:
    """No pages configured: / is 404 (no redirect to a page that is not there)."""
    s = WatchWebSocketServer(
        "127.0.0.1",
        0,
        registry=registry(),
        sink=WatchInbox(),
        clock=asyncio.get_running_loop().time,
    )
    await s.start()
    try:
        assert (await get(s.bound_port, "/"))[0] == 404
        assert (await get(s.bound_port, "/watch"))[0] == 404
    finally:
        await s.close()
