"""The daemon with existing apps at their defaults: fly, or be told what to change.

Daemon and simulator in their own processes; the apps are the fakes of
:mod:`tests.support.apps`, written from each app's source and documentation
(cited there), playing the project's generated forearm in real time. The
daemon runs its default recogniser (the starter spotter, which needs the
gyroscope), as a person who installed it does.

What this measures, and watch-protocol.md section 8 reports:

* SensorServer at its default 200000 us (5 events per second per sensor):
  every sample carries the gyroscope and the rotation vector, and the
  stream check says "5.0 samples/s" with the app's setting (Settings >
  Sampling Rate (Microseconds)) in the log at WARNING and in ``/status``.
  At 20000 us: Up is recognised and the vehicle takes off.
* SensaGram at its default 20000 us with its GPS switch on: GPS and light
  datagrams are ignored; Up takes off; nothing is refused.
* Sensor Logger (Android, its defaults): a new recording in the middle of
  the flight and pushes out of order keep the same pilot, and the next
  gesture is taken.
* ``tls_self_signed``: the daemon makes a certificate for its addresses,
  serves https and the certificate itself, and reuses it on restart.

The watch timeout is 1 s here, as in the story test: the apps, not the
timeout, are under test, and a loaded CI machine may stall a test process
past 0.3 s (tests/faults measures the timeout).
"""

from __future__ import annotations

import asyncio
import random
import socket
import ssl
import urllib.request
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.conftest import WAIT_S
from tests.support.apps import (
    ACC,
    GAME_RV,
    GYRO,
    LIGHT,
    SENSORSERVER_DEFAULT_US,
    Motion,
    SensorServerPhone,
    logger_batches,
    logger_body,
    logger_readings,
    sensagram_datagrams,
)
from tests.support.daemon import TOKEN, DaemonProcess, daemon_config, start_daemon
from tests.support.sim import SimProcess, free_udp_port, start_sim
from wristlinkd.adapters.apps.sensorlogger import ROUTE
from wristlinkd.learning.forearm import Person
from wristlinkd.scenario.motion import WatchMotion

pytestmark = [pytest.mark.slow, pytest.mark.timeout(240)]

SAFETY = """
[safety]
watch_timeout_s = 1.0
"""
#: A person repeats a gesture that was not taken.
ATTEMPTS = 3


def _forearm(labels: list[str], seed: int = 7) -> Motion:
    """Still, then each gesture with still time after it, at 200 Hz."""
    m = WatchMotion(np.random.default_rng(seed), Person(), 200.0)
    samples = m.still(1.5)
    for label in labels:
        samples += m.gesture(label) + m.still(1.8)
    return Motion(samples)


async def _daemon(
    tmp_path: Path, sim: SimProcess, watch_extra: str = ""
) -> DaemonProcess:
    config = daemon_config(
        sim.client_url, "ardupilot", None, SAFETY, watch_extra=watch_extra
    )
    return await asyncio.to_thread(start_daemon, tmp_path, config)


async def _until(
    daemon: DaemonProcess, condition: Callable[[dict[str, Any]], bool], what: str
) -> dict[str, Any]:
    try:
        return await asyncio.to_thread(daemon.wait_status, condition, 2 * WAIT_S)
    except AssertionError as e:
        raise AssertionError(f"{what}: {e}\n--- log ---\n{daemon.tail(40)}") from None


def _ready(s: dict[str, Any]) -> bool:
    return bool(s["vehicle"]["ready"])


def _stream(s: dict[str, Any]) -> dict[str, Any] | None:
    streams = s["watch"]["streams"]
    return streams[0] if streams else None


@pytest.fixture
async def sim() -> Any:
    """An ArduPilot simulator (four times real time, boots at once)."""
    process = await asyncio.to_thread(
        start_sim, "ardupilot", ready_delay_s=0.5, speedup=4
    )
    try:
        yield process
    finally:
        await asyncio.to_thread(process.stop)


async def test_sensorserver_at_its_default_rate_is_told_what_to_change(
    tmp_path: Path, sim: SimProcess
) -> None:
    """5 Hz: no gesture, and the log and /status name the app's setting."""
    phone = SensorServerPhone(_forearm(["up"]), speed=1.0)
    async with phone:
        daemon = await _daemon(tmp_path, sim, f'sensorserver_url = "{phone.url}"')
        with daemon:
            s = await _until(
                daemon,
                lambda s: bool((x := _stream(s)) and x["warnings"]),
                "no stream warning",
            )
            stream = _stream(s)
            assert stream is not None
            assert stream["via"] == "SensorServer"
            assert stream["rate_hz"] == pytest.approx(5.0, abs=0.6)
            assert stream["sensors"] == ["acc", "gyro", "quat"]
            (warning,) = stream["warnings"]
            assert "Sampling Rate (Microseconds): 20000" in warning
            assert any(
                "WARNING" in line and "Sampling Rate (Microseconds)" in line
                for line in daemon.log
            ), daemon.tail()
            assert any(
                "joined" in line and "sensorserver" in line for line in daemon.log
            )
            assert phone.period_us == SENSORSERVER_DEFAULT_US


async def test_sensorserver_at_20000_us_flies(tmp_path: Path, sim: SimProcess) -> None:
    """The setting the daemon asks for: Up is recognised and the vehicle takes off."""
    phone = SensorServerPhone(_forearm(["up"] * ATTEMPTS), period_us=20_000, speed=1.0)
    async with phone:
        daemon = await _daemon(tmp_path, sim, f'sensorserver_url = "{phone.url}"')
        with daemon:
            await _until(daemon, _ready, "vehicle not ready")
            s = await _until(daemon, lambda s: s["state"] == "hovering", "Up not taken")
            stream = _stream(s)
            assert stream is not None
            assert stream["rate_hz"] == pytest.approx(50.0, rel=0.1)
            assert stream["warnings"] == []


def _sensagram_play(port: int, datagrams: list[tuple[float, bytes]]) -> None:
    """Send SensaGram's datagrams in real time (a thread of the test)."""
    import time

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        start = time.monotonic()
        for t_ms, data in datagrams:
            delay = start + t_ms / 1000.0 - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            sock.sendto(data, ("127.0.0.1", port))


async def test_sensagram_with_its_gps_on_flies(tmp_path: Path, sim: SimProcess) -> None:
    """GPS fixes and light events are ignored; Up takes off; nothing refused."""
    port = free_udp_port()
    watch = f'sensagram = "127.0.0.1:{port}"\nsensagram_peers = ["127.0.0.1"]'
    daemon = await _daemon(tmp_path, sim, watch)
    with daemon:
        await _until(daemon, _ready, "vehicle not ready")
        datagrams = sensagram_datagrams(
            _forearm(["up"] * ATTEMPTS), [ACC, GYRO, GAME_RV, LIGHT]
        )
        player = asyncio.create_task(
            asyncio.to_thread(_sensagram_play, port, datagrams)
        )
        try:
            s = await _until(daemon, lambda s: s["state"] == "hovering", "Up not taken")
        finally:
            await player
        assert s["watch"]["rejected"] == {}
        stream = _stream(s)
        assert stream is not None
        assert stream["via"] == "SensaGram"


def _push(port: int, message_id: int, session: str, payload: list[Any]) -> int:
    body = logger_body(message_id, session, "Pixel 8", payload)
    request = urllib.request.Request(
        f"http://127.0.0.1:{port}{ROUTE}?token={TOKEN}",
        data=body,
        headers={"content-type": "application/json"},
    )
    with urllib.request.urlopen(request, timeout=WAIT_S) as response:
        status: int = response.status
        return status


def _logger_play(port: int, recordings: list[list[tuple[float, list[Any]]]]) -> None:
    """Push each recording in real time, with neighbours now and then swapped."""
    import time

    rng = random.Random(3)
    for n, batches in enumerate(recordings):
        order = list(range(len(batches)))
        for i in range(1, len(order) - 1, 4):
            if rng.random() < 0.5:
                order[i], order[i + 1] = order[i + 1], order[i]
        start = time.monotonic() - batches[0][0] / 1000.0
        for k, i in enumerate(order):
            delay = start + batches[k][0] / 1000.0 - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            assert _push(port, i, f"recording-{n}", batches[i][1]) == 200


async def test_sensor_logger_new_recording_and_late_pushes_keep_the_pilot(
    tmp_path: Path, sim: SimProcess
) -> None:
    """Up, a new recording mid-flight, pushes out of order: Down is still taken."""
    daemon = await _daemon(tmp_path, sim)
    with daemon:
        await _until(daemon, _ready, "vehicle not ready")
        up = logger_batches(logger_readings(_forearm(["up"] * ATTEMPTS), "android"))
        down = logger_batches(
            logger_readings(_forearm(["down"] * ATTEMPTS, seed=8), "android")
        )
        shift_ms = up[-1][0] + 200.0  # the second recording follows the first
        down = [
            (t + shift_ms, [{**r, "time": r["time"] + int(shift_ms * 1e6)} for r in p])
            for t, p in down
        ]
        port = daemon.ports["http"]
        player = asyncio.create_task(asyncio.to_thread(_logger_play, port, [up, down]))
        try:
            await _until(daemon, lambda s: s["state"] == "hovering", "Up not taken")
            s = await _until(
                daemon,
                lambda s: any(
                    e["kind"] == "left" and e["detail"] == "new recording"
                    for e in s["watch"]["events"]
                ),
                "no new recording",
            )
            await _until(daemon, lambda s: s["state"] == "autonomous", "Down not taken")
        finally:
            await player
        s = await asyncio.to_thread(daemon.status)
        assert s["watch"]["rejected"] == {}
        assert s["watch"]["pilot"] == "http:sensorlogger-Pixel8"


async def test_a_self_signed_certificate_is_made_served_and_kept(
    tmp_path: Path, sim: SimProcess
) -> None:
    """tls_self_signed: https for the page, the certificate to install, kept."""
    watch = "tls_self_signed = true"
    daemon = await _daemon(tmp_path, sim, watch)
    with daemon:
        page = (await asyncio.to_thread(daemon.status))["watch_page"]
        assert page["scheme"] == "https"
        assert page["certificate"] == "/wristlinkd.crt"
        first = page["fingerprint_sha256"]
        cert = tmp_path / "state" / "tls" / "cert.pem"
        context = ssl.create_default_context(cafile=str(cert))  # a phone that trusts it
        url = f"https://127.0.0.1:{daemon.ports['ws']}"
        der = await asyncio.to_thread(_get, f"{url}/wristlinkd.crt", context)
        assert ssl.DER_cert_to_PEM_cert(der).strip() == cert.read_text().strip()
        html = await asyncio.to_thread(_get, f"{url}/watch", context)
        assert b"<html" in html
        assert any("made the self-signed certificate" in line for line in daemon.log)
        assert daemon.stop() == 0
    again = await _daemon(tmp_path, sim, watch)
    with again:
        page = (await asyncio.to_thread(again.status))["watch_page"]
        assert page["fingerprint_sha256"] == first
        assert any("reusing the self-signed certificate" in line for line in again.log)


def _get(url: str, context: ssl.SSLContext) -> bytes:
    with urllib.request.urlopen(url, timeout=WAIT_S, context=context) as response:
        data: bytes = response.read()
        return data
