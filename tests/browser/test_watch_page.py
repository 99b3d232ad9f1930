"""The browser watch page (/watch) in headless Chromium with emulated sensors."""

from __future__ import annotations

import asyncio
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.browser.cdp import Browser, Page
from tests.browser.conftest import docs_screenshot
from tests.browser.sensors import (
    INSTRUMENT_VIBRATE,
    SENSOR_TYPES,
    emulate_sensors,
    override,
    set_reading,
)
from tests.conftest import WAIT_S
from tests.support.daemon import TOKEN, DaemonProcess
from wristlinkd.core.rotation import matrices_from_euler, quaternions_from_matrices
from wristlinkd.core.signals import euler_from_quaternion
from wristlinkd.daemon.web import machine_description

# Distinct values on every axis, so a swapped or mis-signed axis shows. Chromium
# reports acceleration to 0.1 m/s2 and rotation rates to 0.1 deg/s.
ACC = (1.5, -2.5, 9.0)
GYRO = (0.1, -0.2, 0.3)
LIN = (0.5, -0.3, 0.2)


def _quat(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """Return the Z-Y-X (yaw, pitch, roll) quaternion [w, x, y, z]."""
    r = matrices_from_euler(np.array([roll]), np.array([pitch]), np.array([yaw]))
    w, x, y, z = (float(v) for v in quaternions_from_matrices(r)[0])
    return w, x, y, z


QUAT = _quat(0.3, -0.2, 0.5)


def origin(daemon: DaemonProcess) -> str:
    """Return the watch listener's origin (loopback http is a secure context)."""
    return f"http://127.0.0.1:{daemon.ports['ws']}"


async def open_watch(
    browser: Browser, daemon: DaemonProcess, fragment: str = ""
) -> Page:
    """Open /watch with emulated sensors, tap Start, wait for the welcome."""
    page = await browser.new_page()
    await page.send(
        "Page.addScriptToEvaluateOnNewDocument", {"source": INSTRUMENT_VIBRATE}
    )
    await emulate_sensors(browser, page, origin(daemon))
    await set_reading(page, ACC, GYRO, LIN, QUAT)
    await page.goto(f"{origin(daemon)}/watch#token={TOKEN}{fragment}")
    await page.tap("#start")
    await page.wait_for("window.wristlinkWatch.connected", what="the welcome")
    return page


def _fresh(daemon: DaemonProcess, page_id: str) -> dict[str, Any]:
    """Wait until /status shows a sample from this page's watch, with its pose.

    The page sends devicemotion samples from the first event on and adds the
    quaternion once the orientation source has produced its first reading, so
    the first samples may rightly have none.
    """
    ids = {page_id}

    def from_page(s: dict[str, Any]) -> bool:
        sample = s["last_sample"]
        pilot = s["watch"]["pilot"]
        watch = next((p for p in s["watch"]["peers"] if p["peer"] == pilot), None)
        # The sample must be this page's too: the last one may still be from
        # the watch that was the pilot before it.
        return bool(
            sample
            and watch
            and watch["watch_id"] in ids
            and sample["peer"] == pilot
            and sample["quat_wxyz"] is not None
        )

    return daemon.wait_status(from_page)


def _same_rotation(a: list[float], b: tuple[float, ...], tol: float) -> bool:
    dot = abs(sum(x * y for x, y in zip(a, b, strict=True)))
    return dot > 1.0 - tol


@pytest.mark.parametrize("orientation", ["sensor", "events"])
async def test_samples_arrive_in_protocol_units_and_axes(
    browser: Browser, stack: DaemonProcess, orientation: str, artifacts: Path
) -> None:
    """DeviceMotion and orientation reach the daemon in SI units, watch axes."""
    fragment = "&orientation=events" if orientation == "events" else ""
    page = await open_watch(browser, stack, fragment)
    source = await page.evaluate("window.wristlinkWatch.quatSource")
    assert source == ("deviceorientation" if orientation == "events" else "sensor")
    status = await asyncio.to_thread(
        _fresh, stack, await page.evaluate("window.wristlinkWatch.id")
    )
    sample = status["last_sample"]
    assert sample["acc_m_s2"] == pytest.approx(ACC, abs=0.051)
    assert sample["lin_m_s2"] == pytest.approx(LIN, abs=0.051)
    # rotationRate is deg/s with alpha about x, beta about y, gamma about z.
    assert sample["gyro_rad_s"] == pytest.approx(GYRO, abs=math.radians(0.06))
    # deviceorientation's angles are rounded to 0.1 degree.
    assert _same_rotation(sample["quat_wxyz"], QUAT, 1e-5), sample["quat_wxyz"]
    pose = status["pose_rad"]
    want = euler_from_quaternion(QUAT)
    assert (pose["roll"], pose["pitch"], pose["yaw"]) == pytest.approx(
        (want.roll_rad, want.pitch_rad, want.yaw_rad), abs=0.005
    )
    # The greeting gives a new screen the current state at once.
    await page.wait_for("window.wristlinkWatch.ui.state !== null", what="a state")
    shown = await page.evaluate("document.getElementById('state').textContent")
    assert shown == (await page.evaluate("window.wristlinkWatch.ui.state")).replace(
        "_", " "
    )
    assert shown.replace(" ", "_") in {
        s["name"] for s in machine_description()["states"]
    }
    assert "#token" not in await page.evaluate("location.href")
    if orientation == "sensor":
        shot = await page.screenshot(artifacts / "watch-connected.png")
        docs_screenshot(shot, "watch-page.png")
    assert not page.errors


async def test_a_lost_stream_alarms_and_the_page_vibrates(
    browser: Browser, stack: DaemonProcess, artifacts: Path
) -> None:
    """No motion -> the daemon's alarm cue -> navigator.vibrate and the screen."""
    page = await open_watch(browser, stack)
    await asyncio.to_thread(
        _fresh, stack, await page.evaluate("window.wristlinkWatch.id")
    )
    before = await page.evaluate("window.__vibrations.length")
    # The accelerometer disappears: the page stops sending (it never invents
    # samples), the daemon's watch timeout fires and the alarm comes back.
    await override(page, "accelerometer", available=False)
    calls = await page.wait_for(
        f"window.__vibrations.slice({before}).filter(v => Array.isArray(v.pattern)"
        " && v.pattern.length > 1)",
        what="an alarm vibration",
    )
    haptic = await page.evaluate("window.wristlinkWatch.ui.haptic")
    assert haptic["kind"] == "alarm"
    assert haptic["pulse_hz"] > 0
    first = calls[0]
    assert first["ok"] is True  # allowed: the Start tap was a user activation
    period_ms = 1000 / haptic["pulse_hz"]
    assert first["pattern"][0] == pytest.approx(0.75 * period_ms, abs=1)  # on
    longest_ms = 1000 * min(haptic["duration_s"], haptic["ttl_s"])
    assert sum(first["pattern"]) == pytest.approx(longest_ms, abs=2)
    message = await page.wait_for(
        "document.getElementById('message').textContent", what="a state message"
    )
    assert "watch lost" in message
    await page.screenshot(artifacts / "watch-alarm.png")
    # Motion again: the link is restored and the buzzing stops by itself.
    await override(page, "accelerometer", available=True)
    await set_reading(page, ACC, GYRO, LIN, QUAT)
    await page.wait_for(
        "document.getElementById('message').textContent.includes('restored')",
        timeout_s=WAIT_S,
        what="watch link restored",
    )


async def test_vibration_patterns_follow_the_cue(
    browser: Browser, stack: DaemonProcess
) -> None:
    """Pulse rate -> period, level -> duty cycle, ttl caps, phase continues."""
    page = await browser.new_page()
    await page.goto(f"{origin(stack)}/watch")

    async def pattern(cue: dict[str, Any], phase_ms: float = 0.0) -> list[int]:
        expression = (
            f"window.wristlinkWatch.vibrationPattern({json.dumps(cue)}, {phase_ms})"
        )
        result: list[int] = await page.evaluate(expression)
        return result

    ack = {"kind": "ack", "level": 0.8, "pulse_hz": 0, "duration_s": 0.15, "ttl_s": 0.4}
    assert await pattern(ack) == [150]
    steady = {**ack, "kind": "altitude", "duration_s": 2.0, "ttl_s": 0.75}
    assert await pattern(steady) == [750]  # never beyond the ttl
    weak = {
        "kind": "altitude",
        "level": 0.0,
        "pulse_hz": 2.0,
        "duration_s": 1.0,
        "ttl_s": 1.0,
    }
    strong = {**weak, "level": 1.0}
    assert await pattern(weak) == [125, 375, 125, 375]
    assert await pattern(strong) == [375, 125, 375, 125]
    # A refreshed cue 400 ms into a 500 ms period resumes in its off part.
    assert (await pattern(strong, 400.0))[:3] == [0, 100, 375]
    assert sum(await pattern(strong, 400.0)) == 1000
    assert await pattern({**weak, "kind": "stop"}) == []


async def test_a_page_without_motion_sensors_gives_the_pilot_role_up(
    browser: Browser, stack: DaemonProcess
) -> None:
    """No motion sensors, no samples: after peer_timeout_s the daemon says bye
    "timed out" and frees the pilot role, and the page does not take it back."""
    page = await browser.new_page()
    await browser.grant(page, origin(stack), ["sensors"])
    for kind in SENSOR_TYPES:
        await override(page, kind, available=False)
    await page.goto(f"{origin(stack)}/watch#token={TOKEN}")
    await page.tap("#start")
    await page.wait_for("window.wristlinkWatch.connected", what="the welcome")
    assert await page.evaluate("window.wristlinkWatch.ui.role") == "pilot"
    page_id = await page.evaluate("window.wristlinkWatch.id")
    await page.wait_for(
        "document.getElementById('link').textContent.includes('released')",
        what="the pilot role released",
    )
    await asyncio.sleep(3.0)  # longer than the page's first redial (1 s)
    assert not await page.evaluate("window.wristlinkWatch.connected")
    status = await asyncio.to_thread(stack.status)
    assert page_id not in {p["watch_id"] for p in status["watch"]["peers"]}
