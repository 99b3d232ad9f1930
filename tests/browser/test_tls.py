"""A phone's view: the watch page over https:// and its WebSocket over wss://."""

from __future__ import annotations

import asyncio
import ssl
from pathlib import Path

import pytest

from tests.adapters.test_watch_tls import tls as tls  # the certificate fixture
from tests.adapters.watchlink import TOKEN, WatchInbox, next_samples, registry
from tests.browser.cdp import launch
from tests.browser.sensors import emulate_sensors, set_reading
from wristlinkd.adapters.watch_ws import WatchWebSocketServer
from wristlinkd.daemon.web import watch_pages, web_files


async def test_the_page_and_its_websocket_share_one_tls_origin(
    tmp_path: Path, tls: tuple[ssl.SSLContext, ssl.SSLContext]
) -> None:
    """https://HOST:PORT/watch streams over wss://HOST:PORT/v1/watch."""
    context = tls[0]
    inbox = WatchInbox()
    server = WatchWebSocketServer(
        "127.0.0.1",
        0,
        registry=registry(),
        sink=inbox,
        clock=asyncio.get_running_loop().time,
        ssl_context=context,
        pages=watch_pages(web_files()),
    )
    await server.start()
    try:
        # A phone would trust the certificate once; the test browser is told to.
        async with launch(tmp_path / "profile", "--ignore-certificate-errors") as b:
            origin = f"https://127.0.0.1:{server.bound_port}"
            page = await b.new_page()
            await emulate_sensors(b, page, origin)
            await set_reading(
                page, (0.0, 0.0, 9.8), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (1, 0, 0, 0)
            )
            await page.goto(f"{origin}/watch#token={TOKEN}")
            assert await page.evaluate("window.isSecureContext") is True
            await page.tap("#start")
            await page.wait_for("window.wristlinkWatch.connected", what="the welcome")
            batch = await next_samples(inbox)
            assert batch.samples[0].acc_m_s2 == pytest.approx((0.0, 0.0, 9.8))
    finally:
        await server.close()
