"""The dashboard (/) and the watch page together: a gesture from emulated sensors."""

from __future__ import annotations

import asyncio
from pathlib import Path

import numpy as np
import pytest
import zxingcpp

from tests.browser.cdp import Browser, Page
from tests.browser.conftest import docs_screenshot
from tests.browser.sensors import INSTRUMENT_VIBRATE, emulate_sensors, play
from tests.conftest import WAIT_S
from tests.support.daemon import TOKEN, DaemonProcess
from wristlinkd.learning.forearm import Person
from wristlinkd.scenario.motion import WatchMotion

RATE_HZ = 50.0
#: A person repeats a gesture that was not taken (no recogniser is perfect).
ATTEMPTS = 3


def status_origin(daemon: DaemonProcess) -> str:
    """Return the status listener's origin."""
    return f"http://127.0.0.1:{daemon.ports['status']}"


def watch_origin(daemon: DaemonProcess) -> str:
    """Return the watch listener's origin."""
    return f"http://127.0.0.1:{daemon.ports['ws']}"


async def open_dashboard(browser: Browser, daemon: DaemonProcess) -> Page:
    """Open the dashboard and wait for its diagram and a first push."""
    page = await browser.new_page(1280, 1180, mobile=False)
    await page.goto(status_origin(daemon) + "/")
    await page.wait_for(
        "window.wristlinkDashboard.machine && window.wristlinkDashboard.snapshots > 0",
        what="the diagram and a status push",
    )
    return page


def current_node(page: Page) -> str:
    """Return JS for the highlighted state of the diagram."""
    return "document.querySelector('#machine .node.current')?.dataset.state"


async def test_a_gesture_moves_the_watch_screen_and_the_dashboard(
    browser: Browser, stack: DaemonProcess, artifacts: Path
) -> None:
    """Up from emulated sensors: ack vibration, HOVERING on both pages."""
    dashboard = await open_dashboard(browser, stack)
    assert await dashboard.evaluate(current_node(dashboard)) == "autonomous"
    watch = await browser.new_page()
    await watch.send(
        "Page.addScriptToEvaluateOnNewDocument", {"source": INSTRUMENT_VIBRATE}
    )
    await emulate_sensors(browser, watch, watch_origin(stack))
    motion = WatchMotion(np.random.default_rng(7), Person(), rate_hz=RATE_HZ)
    await play(watch, motion.still(0.05), RATE_HZ)
    await watch.goto(f"{watch_origin(stack)}/watch#token={TOKEN}")
    await watch.tap("#start")
    await watch.wait_for("window.wristlinkWatch.connected", what="the welcome")
    await play(watch, motion.still(0.5), RATE_HZ)
    for _ in range(ATTEMPTS):
        await play(watch, motion.gesture("up"), RATE_HZ)
        await play(watch, motion.still(0.8), RATE_HZ)
        if await watch.evaluate("window.wristlinkWatch.ui.state") == "hovering":
            break
    ui = await watch.evaluate("window.wristlinkWatch.ui")
    assert ui["state"] == "hovering", f"Up never taken: {ui}\n{stack.tail()}"
    assert ui["gesture"] == "up"
    assert ui["accepted"] is True
    taps = await watch.evaluate(
        "window.__vibrations.filter(v => v.pattern.length === 1 && v.ok)"
    )
    assert taps, "the ack never vibrated"
    assert taps[0]["pattern"][0] == pytest.approx(150, abs=60)  # one short tap
    # The dashboard: the state moved along the table's edge, the gesture shows.
    await dashboard.wait_for(
        f"{current_node(dashboard)} === 'hovering'", what="hovering on the diagram"
    )
    taken = await dashboard.evaluate(
        "[...document.querySelectorAll('#machine .edge.taken')]"
        ".map(e => e.dataset.from + '>' + e.dataset.to)"
    )
    assert taken == ["autonomous>hovering"]
    states = await dashboard.evaluate("window.wristlinkDashboard.states")
    assert states[-2:] == ["autonomous", "hovering"]
    assert "up" in await dashboard.evaluate(
        "document.getElementById('detection').textContent"
    )
    # Keep the arm still while the vehicle climbs, for the screenshots.
    for _ in range(20):
        await play(watch, motion.still(0.25), RATE_HZ)
        s = await asyncio.to_thread(stack.status)
        if s["phase"] == "idle" and (s["vehicle"]["height_m"] or 0) > 2.0:
            break
    await play(watch, motion.still(0.3), RATE_HZ)
    # The links panel says what the watch streams (the stream check).
    links = await dashboard.wait_for(
        "window.wristlinkDashboard.streamRows?.some(r => r[1].includes('samples/s'))"
        " && document.getElementById('links').textContent",
        what="the stream row",
    )
    assert "websocket" in links
    assert "acc gyro" in links
    assert "taken" in await dashboard.evaluate(
        "document.getElementById('detection').textContent"
    )
    shot = await dashboard.screenshot(artifacts / "dashboard.png")
    docs_screenshot(shot, "dashboard.png")
    shot = await watch.screenshot(artifacts / "watch-hovering.png")
    docs_screenshot(shot, "watch-hovering.png")
    # Up again does nothing in hovering: refused, drawn amber, never green.
    for _ in range(ATTEMPTS):
        await play(watch, motion.gesture("up"), RATE_HZ)
        await play(watch, motion.still(0.8), RATE_HZ)
        s = await asyncio.to_thread(stack.status)
        if s["last_answer"] and not s["last_answer"]["accepted"]:
            break
    assert s["last_answer"] == {
        "gesture": "up",
        "accepted": False,
        "message": "up does nothing in hovering",
    }, stack.tail()
    await dashboard.wait_for(
        "document.querySelector('#scores .score.refused') !== null",
        what="the refused gesture drawn as refused",
    )
    assert await dashboard.evaluate(
        "document.querySelector('#scores .score.last') === null"
        " && document.getElementById('detection').classList.contains('warn')"
    )
    assert "refused" in await dashboard.evaluate(
        "document.getElementById('detection').textContent"
    )
    # The watch goes: the daemon holds with an alarm nobody can feel.
    await watch.goto("about:blank")
    line = await dashboard.wait_for(
        "document.getElementById('haptic-line').textContent === 'no watch connected'"
        " && document.getElementById('haptic-level').style.width",
        what="the idle haptic panel",
    )
    assert line == "0%"
    assert not dashboard.errors


async def test_the_hold_button_needs_the_token(
    browser: Browser, stack: DaemonProcess
) -> None:
    """A wrong token is refused; the right one holds and the watch is told."""
    dashboard = await open_dashboard(browser, stack)
    watch = await browser.new_page()
    await emulate_sensors(browser, watch, watch_origin(stack))
    await play(watch, WatchMotion(np.random.default_rng(3)).still(0.05), RATE_HZ)
    await watch.goto(f"{watch_origin(stack)}/watch#token={TOKEN}")
    await watch.tap("#start")
    await watch.wait_for("window.wristlinkWatch.connected", what="the welcome")
    await dashboard.click("#hold")
    assert (
        await dashboard.wait_for("document.getElementById('hold-reply').textContent")
        == "enter the token first"
    )
    await dashboard.type_into("#token", "not-the-token")
    await dashboard.click("#hold")
    await dashboard.wait_for(
        "document.getElementById('hold-reply').textContent === 'wrong token'"
    )
    await dashboard.type_into("#token", TOKEN)
    await dashboard.click("#hold")
    await dashboard.wait_for(
        "document.getElementById('hold-reply').textContent === 'hold sent'"
    )
    replies = await dashboard.evaluate("window.wristlinkDashboard.holdReplies")
    assert [r["type"] for r in replies] == ["error", "hold"]
    message = await watch.wait_for(
        "document.getElementById('message').textContent.includes('emergency hold')"
        " && document.getElementById('message').textContent",
        what="the hold on the watch screen",
    )
    assert "dashboard emergency hold" in message


async def test_the_pairing_qr_code_opens_the_watch_page(
    browser: Browser, stack: DaemonProcess, artifacts: Path
) -> None:
    """The QR code drawn from the typed token is the watch URL, and it works."""
    dashboard = await open_dashboard(browser, stack)
    assert await dashboard.evaluate("document.getElementById('qr').hidden") is True
    await dashboard.type_into("#token", TOKEN)
    await dashboard.wait_for("!document.getElementById('qr').hidden", what="the QR")
    pixels = await dashboard.evaluate(
        "(() => { const c = document.getElementById('qr');"
        " const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;"
        " const g = []; for (let i = 0; i < d.length; i += 4) g.push(d[i]);"
        " return [c.width, c.height, g]; })()"
    )
    width, height, grey = pixels
    image = np.array(grey, dtype=np.uint8).reshape(height, width)
    codes = zxingcpp.read_barcodes(image)
    assert len(codes) == 1
    url = codes[0].text
    assert url == f"{watch_origin(stack)}/watch#token={TOKEN}"
    shown = await dashboard.evaluate("document.getElementById('pair-url').textContent")
    assert TOKEN not in shown  # the token is in the code, not on the screen
    await dashboard.screenshot(artifacts / "dashboard-pairing.png")
    phone = await browser.new_page()
    await emulate_sensors(browser, phone, watch_origin(stack))
    await phone.goto(url)
    await phone.tap("#start")
    assert await phone.wait_for(
        "window.wristlinkWatch.connected", timeout_s=WAIT_S, what="the welcome"
    )
