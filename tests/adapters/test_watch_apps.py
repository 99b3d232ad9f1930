"""Existing apps at their installed defaults, faked from their own source and docs.

The fakes and the exact files they follow are in :mod:`tests.support.apps`:
SensorServer's ``SensorWebSocketServer.kt`` and ``AppSettings.kt`` (200000 us
default delay, close 4001 for a missing sensor), SensaGram's
``SensorStreamer.kt`` and ``SettingsRepositoryImp.kt`` (GPS datagrams without
``timestamp`` or ``values``, light events, 20000 us), Sensor Logger's
``PUSHING.md``, README (out-of-order messages, ``sessionId`` per recording,
499 text shown to the user), ``UNITS.md``, ``COORDINATES.md`` and
``CROSSPLATFORM.md`` ("Standardise Units & Frames" off by default: iOS signs
flipped, Wrist Motion in g).
"""

from __future__ import annotations

import asyncio
import itertools
import json
import math
import random
import urllib.parse
from typing import Any

import numpy as np
import pytest

from tests.adapters.watchlink import (
    TOKEN,
    PeerJoined,
    PeerLeft,
    WatchInbox,
    http_request,
    next_control,
    next_samples,
    registry,
    until,
)
from tests.support.apps import (
    ACC,
    BOOT_NS,
    GAME_RV,
    GYRO,
    LIGHT,
    MAG,
    PHONE_SENSORS,
    ROT_RV,
    SENSORSERVER_DEFAULT_US,
    Motion,
    SensorServerPhone,
    logger_batches,
    logger_body,
    logger_readings,
    sensagram_datagrams,
)
from wristlinkd.adapters.apps import sensorlogger, sensorserver
from wristlinkd.adapters.apps.android import AndroidEventCombiner
from wristlinkd.adapters.apps.sensagram import SensaGramServer
from wristlinkd.adapters.apps.sensorlogger import ROUTE, SensorLoggerDecoder
from wristlinkd.adapters.apps.sensorserver import SensorServerClient, connect_url
from wristlinkd.adapters.watch_http import WatchHttpServer
from wristlinkd.core.errors import PacketError, PacketErrorCode
from wristlinkd.core.fusion import WatchFusion
from wristlinkd.core.inbox import AppNotice, WatchControl
from wristlinkd.core.signals import GRAVITY_M_S2, ImuSample
from wristlinkd.learning.forearm import Person
from wristlinkd.scenario.motion import WatchMotion


def _motion(seconds: float = 3.0, seed: int = 1) -> Motion:
    """A still forearm for ``seconds``, sampled at 200 Hz (sensors pick from it)."""
    return Motion(
        WatchMotion(np.random.default_rng(seed), Person(), 200.0).still(seconds)
    )


def _event(kind: str, dt_ms: float, values: list[float]) -> str:
    return json.dumps(
        {
            "values": values,
            "timestamp": BOOT_NS + int(dt_ms * 1e6),
            "accuracy": 3,
            "type": kind,
        }
    )


async def _samples(inbox: WatchInbox, n: int) -> list[ImuSample]:
    out: list[ImuSample] = []
    while len(out) < n:
        out += (await next_samples(inbox)).samples
    return out


async def _control(inbox: WatchInbox, kind: type[Any]) -> Any:
    """Return the next control event of ``kind`` (skipping others)."""
    while True:
        event: WatchControl = await next_control(inbox)
        if isinstance(event, kind):
            return event


# -- Android events (SensorServer and SensaGram) --------------------------------


def test_android_events_merge_into_samples() -> None:
    """Accelerometer events become samples carrying the latest gyro and quaternion."""
    combiner = AndroidEventCombiner()
    stream = [
        _event(GYRO, 0, [0.0, 0.0, 0.01]),
        _event(GAME_RV, 0, [0.0, 0.0, 0.0, 1.0]),
        _event(ACC, 1, [0.31892395, -0.97802734, 10.049896]),
        _event(ACC, 21, [0.0, 0.0, 9.8]),
    ]
    samples = [
        s
        for text in stream
        if (e := combiner.parse(text)) is not None and (s := combiner.push(e))
    ]
    assert [s.watch_time_ms for s in samples] == [1.0, 21.0]  # ms since the first
    assert samples[0].acc_m_s2 == (0.31892395, -0.97802734, 10.049896)
    assert samples[0].gyro_rad_s == (0.0, 0.0, 0.01)
    assert samples[0].quat_wxyz == (1.0, 0.0, 0.0, 0.0)
    # A rotation vector without w (before Android 4.3) gets w recovered.
    event = combiner.parse(_event(ROT_RV, 100, [0.0, 0.0, math.sin(0.25)]))
    assert event is not None
    combiner.push(event)
    event = combiner.parse(_event(ACC, 101, [0.0, 0.0, 9.8]))
    assert event is not None
    s = combiner.push(event)
    assert s is not None
    assert s.quat_wxyz is not None
    assert s.quat_wxyz[0] == pytest.approx(math.cos(0.25))
    # Sensors that are not motion are not errors: ignored and counted.
    assert combiner.parse(_event(LIGHT, 102, [300.0])) is None
    assert combiner.parse('{"type": "android.gps", "latitude": 51.5}') is None
    assert combiner.ignored == {LIGHT: 1, "android.gps": 1}
    # A reading much older than its sensor's period is not attached.
    event = combiner.parse(_event(ACC, 900, [0.0, 0.0, 9.8]))
    assert event is not None
    late = combiner.push(event)
    assert late is not None
    assert late.gyro_rad_s is None


def test_readings_at_the_apps_default_delay_are_paired() -> None:
    """At SensorServer's 200000 us each sample carries the gyro and the quaternion.

    Android ticks each sensor on its own schedule, so the latest gyroscope
    event is up to a period older than the accelerometer's: the pairing
    limit follows each sensor's own period (it was a fixed 100 ms).
    """
    from tests.support.apps import android_events

    combiner = AndroidEventCombiner()
    samples = []
    for _, event in android_events(
        _motion(4.0), [ACC, GYRO, GAME_RV], SENSORSERVER_DEFAULT_US
    ):
        parsed = combiner.parse(json.dumps(event))
        assert parsed is not None
        if (s := combiner.push(parsed)) is not None:
            samples.append(s)
    assert len(samples) == 20  # 5 Hz for 4 s
    paired = samples[2:]  # the first events come before their partners' period is known
    assert all(s.gyro_rad_s is not None for s in paired)
    assert all(s.quat_wxyz is not None for s in paired)


@pytest.mark.parametrize("period_us", [SENSORSERVER_DEFAULT_US, 20_000])
def test_the_default_recogniser_through_sensorserver(period_us: int) -> None:
    """The five generated gestures, through the app's events, at 5 Hz and at 50 Hz.

    What watch-protocol.md 8.1 reports: with the readings paired, the
    starter spotter spots each of the five at either setting on the
    generated forearm (real forearms are sharper than its interpolation of
    5 Hz; the stream check still asks for 20000 us).
    """
    from tests.support.apps import android_events
    from wristlinkd.adapters.model_files import load_recogniser

    m = WatchMotion(np.random.default_rng(7), Person(), 200.0)
    samples = m.still(1.5)
    labels = ["up", "down", "circle", "left", "right"]
    for label in labels:
        samples += m.gesture(label) + m.still(1.8)
    combiner, fusion = AndroidEventCombiner(), WatchFusion()
    recogniser = load_recogniser("default", None)
    seen: list[str] = []
    for _, event in android_events(Motion(samples), [ACC, GYRO, GAME_RV], period_us):
        parsed = combiner.parse(json.dumps(event))
        assert parsed is not None
        sample = combiner.push(parsed)
        if sample is not None and (d := recogniser.push(fusion.update(sample))):
            label = d.label.removesuffix("_ccw").removesuffix("_cw")
            if not seen or seen[-1] != label:
                seen.append(label)
    assert seen == labels


@pytest.mark.parametrize(
    ("text", "code"),
    [
        ("not json", PacketErrorCode.MALFORMED),
        ("[1, 2]", PacketErrorCode.SCHEMA),
        (json.dumps({"type": ACC, "values": [1, 2, 3]}), PacketErrorCode.SCHEMA),
        (
            '{"type":"android.sensor.accelerometer","timestamp":1,"values":[0,0,NaN]}',
            PacketErrorCode.NOT_FINITE,
        ),
        (_event(ACC, 0, [0.0, 9.8]), PacketErrorCode.SCHEMA),
        (_event(ACC, 0, [0.0, 0.0, 900.0]), PacketErrorCode.OUT_OF_RANGE),
    ],
)
def test_bad_android_events_are_packet_errors(text: str, code: PacketErrorCode) -> None:
    """Malformed, incomplete, non-finite or out-of-range motion events raise."""
    combiner = AndroidEventCombiner()

    def decode() -> None:
        event = combiner.parse(text)
        assert event is not None
        combiner.push(event)

    with pytest.raises(PacketError) as e:
        decode()
    assert e.value.code is code


# -- SensorServer ---------------------------------------------------------------


def _client(url: str, inbox: WatchInbox, **kw: Any) -> SensorServerClient:
    return SensorServerClient(
        url,
        registry=kw.pop("registry", None) or registry(),
        sink=inbox,
        clock=asyncio.get_running_loop().time,
        retry_s=0.05,
        **kw,
    )


def _types(path: str) -> list[str]:
    query = path.partition("?")[2]
    types: list[str] = json.loads(urllib.parse.parse_qs(query)["types"][0])
    return types


async def test_sensorserver_at_its_default_delay_streams_paired_samples() -> None:
    """It dials /sensors/connect?types=[...]; 5 Hz samples carry gyro and quat."""
    inbox = WatchInbox()
    async with SensorServerPhone(_motion(4.0)) as phone:
        client = _client(phone.url, inbox)
        await client.start()
        try:
            joined = await _control(inbox, PeerJoined)
            assert joined.app is sensorserver.PROFILE
            samples = await _samples(inbox, 15)
            assert _types(phone.requests[0]) == [ACC, GYRO, GAME_RV]
            steps = np.diff([s.watch_time_ms for s in samples])
            assert np.allclose(steps, 200.0)  # the app's default: 5 per second
            assert all(s.gyro_rad_s is not None for s in samples[2:])
            assert all(s.quat_wxyz is not None for s in samples[2:])
        finally:
            await client.close()
    assert connect_url("ws://phone:8080/").startswith(
        "ws://phone:8080/sensors/connect?types="
    )


@pytest.mark.parametrize(
    ("lacks", "expect_types", "gyro", "quat", "warning"),
    [
        ({GAME_RV}, [ACC, GYRO, ROT_RV], True, True, False),
        ({GAME_RV, ROT_RV}, [ACC, GYRO], True, False, False),
        ({GYRO, GAME_RV}, [ACC, ROT_RV], False, True, True),
    ],
)
async def test_sensorserver_falls_back_to_what_the_phone_has(
    lacks: set[str],
    expect_types: list[str],
    gyro: bool,
    quat: bool,
    warning: bool,
) -> None:
    """A 4001 "sensor of type ... not found" makes the client ask for fewer sensors."""
    inbox = WatchInbox()
    phone = SensorServerPhone(_motion(3.0), sensors=PHONE_SENSORS - lacks)
    async with phone:
        client = _client(phone.url, inbox)
        await client.start()
        try:
            samples = await _samples(inbox, 10)
            notices = []
            while not inbox.control.empty():
                if isinstance(event := inbox.control.get_nowait(), AppNotice):
                    notices.append(event)
            assert len(notices) == len(lacks)  # one per fallback
            notice = notices[-1]
            assert notice.code == "missing_sensor"
            assert notice.warning is warning
            assert _types(phone.requests[-1]) == expect_types
            assert set(phone.closes) == {4001}
            assert (samples[-1].gyro_rad_s is not None) is gyro
            assert (samples[-1].quat_wxyz is not None) is quat
            if not quat:
                assert "fuses orientation itself" in notice.text
                frame = WatchFusion().update(samples[-1])  # imufusion fuses it
                assert abs(frame.orientation.roll_rad) < math.pi
        finally:
            await client.close()


async def test_a_phone_without_an_accelerometer_is_told_and_given_up() -> None:
    """No usable sensor set: one warning naming what is missing, no endless 4001s."""
    inbox = WatchInbox()
    async with SensorServerPhone(_motion(1.0), sensors=frozenset({GYRO, MAG})) as phone:
        client = _client(phone.url, inbox)
        await client.start()
        try:
            notice = await _control(inbox, AppNotice)
            assert "SensorServer cannot stream" in notice.text
            assert client.types is None
            assert len(phone.requests) == 1
        finally:
            await client.close()


async def test_sensorserver_reconnects_with_its_time_base_kept() -> None:
    """After the app's server stops (4004), the redial's t_ms runs on."""
    inbox = WatchInbox()
    async with SensorServerPhone(_motion(1.0), period_us=20_000) as phone:
        client = _client(phone.url, inbox)
        await client.start()
        try:
            first = await _samples(inbox, 10)
            await phone.done.wait()
            phone.done.clear()
            phone.clock_ms = 5000.0  # the phone's boot clock moved on meanwhile
            for conn in list(phone.connections):
                await conn.close(4004, "Server stopped")
            left = await _control(inbox, PeerLeft)
            assert left.was_pilot
            await _control(inbox, PeerJoined)  # the redial
            await phone.done.wait()
            times = [s.watch_time_ms for s in first]
            while times[-1] < 5000.0:
                times += [s.watch_time_ms for s in (await next_samples(inbox)).samples]
            assert times == sorted(times)  # never back to 0
            assert any(b - a > 3000.0 for a, b in itertools.pairwise(times))
        finally:
            await client.close()


# -- SensaGram ----------------------------------------------------------------------


class _Clock:
    """The phone's time, moved on by the test datagram by datagram."""

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def _send(server: SensaGramServer, clock: _Clock, datagrams: Any, host: str) -> None:
    """Deliver datagrams as they would arrive: the clock follows their times."""
    for t_ms, data in datagrams:
        clock.now = 100.0 + t_ms / 1000.0
        server.on_datagram(data, host)


async def _sensagram(
    inbox: WatchInbox, **kw: Any
) -> tuple[SensaGramServer, asyncio.DatagramTransport]:
    loop = asyncio.get_running_loop()
    server = SensaGramServer(
        "127.0.0.1",
        0,
        allowed_hosts=["127.0.0.1"],
        registry=kw.pop("registry", None) or registry(),
        sink=inbox,
        clock=kw.pop("clock", None) or loop.time,
    )
    await server.start()
    transport, _ = await loop.create_datagram_endpoint(
        asyncio.DatagramProtocol, remote_addr=("127.0.0.1", server.bound_port)
    )
    return server, transport


async def test_sensagram_gps_and_light_datagrams_are_ignored_not_errors() -> None:
    """GPS fixes (no timestamp, no values) and light events never count toward a ban."""
    reg, inbox, clock = registry(error_limit=3), WatchInbox(2048), _Clock()
    server, transport = await _sensagram(inbox, registry=reg, clock=clock)
    try:
        datagrams = sensagram_datagrams(_motion(12.0), [ACC, GYRO, GAME_RV, LIGHT])
        motion = sum(1 for _, d in datagrams if b'"' + ACC.encode() + b'"' in d)
        _send(server, clock, datagrams, "127.0.0.1")
        joined = await _control(inbox, PeerJoined)
        assert joined.app is not None
        assert joined.app.name == "SensaGram"
        got = await _samples(inbox, motion)
        assert len(got) == motion
        assert got[-1].gyro_rad_s is not None
        assert got[-1].quat_wxyz is not None
        assert server.ignored_types["android.gps"] == 12  # one a second
        assert server.ignored_types[LIGHT] > 0
        assert reg.status().rejected == {}
        assert not reg.is_banned(
            "app:sensagram:127.0.0.1", asyncio.get_running_loop().time()
        )
        transport.sendto(b"{broken")  # a real bad datagram still counts
        await until(lambda: bool(reg.status().rejected))
    finally:
        transport.close()
        await server.close()
    assert isinstance(await _control(inbox, PeerLeft), PeerLeft)


async def test_sensagram_from_another_address_says_which_setting() -> None:
    """A phone not in sensagram_peers: counted, and one notice naming the setting."""
    reg, inbox, clock = registry(), WatchInbox(), _Clock()
    server, transport = await _sensagram(inbox, registry=reg, clock=clock)
    try:
        _send(
            server,
            clock,
            sensagram_datagrams(_motion(0.5), [ACC, GYRO]),
            "192.168.1.23",
        )
        notice = await _control(inbox, AppNotice)
        assert notice.code == "not_allowed"
        assert "sensagram_peers" in notice.text
        assert "192.168.1.23" in notice.text
        assert server.ignored_hosts["192.168.1.23"] > 1
        assert reg.status().rejected == {}  # not a bad token: no token exists
        assert inbox.control.empty()  # said once
    finally:
        transport.close()
        await server.close()


async def test_sensagram_with_no_sensor_selected_is_told_to_select_them() -> None:
    """The app's default selects no sensor: GPS alone gets a notice, no pilot."""
    inbox, clock = WatchInbox(), _Clock()
    server, transport = await _sensagram(inbox, clock=clock)
    try:
        _send(server, clock, sensagram_datagrams(_motion(25.0), [LIGHT]), "127.0.0.1")
        notice = await _control(inbox, AppNotice)
        assert notice.code == "no_motion"
        assert "Accelerometer" in notice.text
        assert inbox.samples.empty()
    finally:
        transport.close()
        await server.close()


# -- Sensor Logger ------------------------------------------------------------------


def _decode(platform: str, standardised: bool, seconds: float = 1.0) -> Any:
    readings = logger_readings(_motion(seconds), platform, standardised=standardised)
    (_, payload), *_ = logger_batches(readings, period_s=seconds + 1.0)
    return SensorLoggerDecoder().decode(logger_body(0, "s-1", "iPhone 15", payload))


@pytest.mark.parametrize(
    ("platform", "standardised"),
    [
        ("android", False),
        ("android", True),
        ("ios", True),
        ("watch", True),
        ("watch", False),
    ],
)
def test_sensor_logger_units_and_frames_are_ours(
    platform: str, standardised: bool
) -> None:
    """Android at defaults, iOS standardised, the Apple Watch either way: ours."""
    batch = _decode(platform, standardised)
    assert batch.problem == ""
    assert batch.watch_id == "sensorlogger-iPhone15"
    assert len(batch.samples) == 100  # 100 Hz, the first second
    truth = _motion(1.0)
    for s in batch.samples[::10]:
        expected = truth.at(s.watch_time_ms - 1698501144401.773)
        assert s.acc_m_s2 == pytest.approx(expected.acc_m_s2, abs=1e-6)
        assert s.gyro_rad_s == pytest.approx(expected.gyro_rad_s, abs=1e-9)
    converted = platform == "watch" and not standardised
    assert ("converted" in batch.note) is converted


def test_sensor_logger_on_an_iphone_at_defaults_is_refused_with_the_setting() -> None:
    """iOS flips every acceleration while Standardise is off: said, never flown."""
    batch = _decode("ios", standardised=False)
    assert batch.samples == ()
    assert batch.problem_code == "upside_down"
    assert (
        "Standardise Units & Frames (Settings > Sensor Configuration)" in batch.problem
    )


def test_sensor_logger_wear_os_wrist_motion_in_g_is_refused() -> None:
    """Wrist Motion in g from an Android phone: its signs are undocumented."""
    readings = logger_readings(_motion(0.2), "watch", standardised=False)
    payload = [r for _, r in readings]
    payload.append({"name": "gyroscope", "time": payload[0]["time"], "accuracy": 3,
                    "values": {"x": 0.0, "y": 0.0, "z": 0.0}})  # fmt: skip
    batch = SensorLoggerDecoder().decode(logger_body(0, "s", "Pixel 8", payload))
    assert batch.problem_code == "units"
    assert "Standardise Units & Frames" in batch.problem


@pytest.mark.parametrize(
    ("body", "code"),
    [
        (b"[]", PacketErrorCode.SCHEMA),
        (b"{", PacketErrorCode.MALFORMED),
        (
            logger_body(
                0, "s", "d", [{"name": "gyroscope", "time": 1, "values": {"x": 1}}]
            ),
            PacketErrorCode.SCHEMA,
        ),
        (
            logger_body(
                0, "s", "d", [{"name": "wristmotion", "time": 1, "values": {}}]
            ),
            PacketErrorCode.SCHEMA,
        ),
        (
            logger_body(
                0,
                "s",
                "d",
                [
                    {
                        "name": "totalacceleration",
                        "time": 1,
                        "values": {"x": 0, "y": 0, "z": 1e6},
                    }
                ],
            ),
            PacketErrorCode.OUT_OF_RANGE,
        ),
        (
            b'{"payload":[{"name":"gravity","time":1,"values":{"x":NaN,"y":0,"z":0}}]}',
            PacketErrorCode.NOT_FINITE,
        ),
    ],
)
def test_bad_sensor_logger_bodies(body: bytes, code: PacketErrorCode) -> None:
    """Invalid push bodies raise PacketError with the documented code."""
    with pytest.raises(PacketError) as e:
        SensorLoggerDecoder().decode(body)
    assert e.value.code is code


class _Phone:
    """Sensor Logger's HTTP push, from one device, to the daemon's listener."""

    def __init__(
        self, port: int, device: str = "iPhone 15", token: str = TOKEN
    ) -> None:
        self.port, self.device, self.token = port, device, token

    async def push(
        self, message_id: int, session: str, payload: list[dict[str, Any]]
    ) -> tuple[int, str]:
        body = logger_body(message_id, session, self.device, payload)
        status, text = await http_request(
            self.port,
            "POST",
            f"{ROUTE}?token={self.token}",
            body,
            "content-type: application/json\r\n",
        )
        return status, text.decode()


async def _logger_server(
    inbox: WatchInbox, clock: _Clock | None = None, **policy: Any
) -> tuple[WatchHttpServer, Any]:
    reg = registry(**policy)
    server = WatchHttpServer(
        "127.0.0.1",
        0,
        registry=reg,
        sink=inbox,
        clock=clock or asyncio.get_running_loop().time,
        routes={ROUTE: SensorLoggerDecoder()},
    )
    await server.start()
    return server, reg


async def test_a_new_recording_mid_flight_is_a_reconnection_not_an_error() -> None:
    """A new sessionId with messageId 0 again: the watch rejoins as pilot, no 400."""
    inbox, clock = WatchInbox(), _Clock()
    server, reg = await _logger_server(inbox, clock, error_limit=3)
    phone = _Phone(server.bound_port)
    batches = logger_batches(logger_readings(_motion(4.0), "android"))
    try:
        for i, (t_ms, payload) in enumerate(batches[:8]):
            clock.now = 100.0 + t_ms / 1000.0
            assert (await phone.push(i, "rec-1", payload))[0] == 200
        for i, (t_ms, payload) in enumerate(batches[8:]):
            clock.now = 100.0 + t_ms / 1000.0
            status, text = await phone.push(i, "rec-2", payload)
            assert status == 200, text
        assert reg.status().rejected == {}
        events = []
        while not inbox.control.empty():
            events.append(inbox.control.get_nowait())
        kinds = [type(e).__name__ for e in events]
        assert kinds == ["PeerJoined", "PeerLeft", "PeerJoined"]
        assert isinstance(events[1], PeerLeft)
        assert events[1].reason == "new recording"
        assert reg.is_pilot("http:sensorlogger-iPhone15")
        samples: list[ImuSample] = []
        while not inbox.samples.empty():
            samples += inbox.samples.get_nowait().samples
        assert len(samples) == 400  # every reading of both recordings
    finally:
        await server.close()


async def test_out_of_order_pushes_are_taken_as_the_app_documents() -> None:
    """Pushes arriving out of order are answered 200; only late samples are dropped."""
    inbox, clock = WatchInbox(1024), _Clock()
    server, reg = await _logger_server(inbox, clock, error_limit=3)
    phone = _Phone(server.bound_port)
    batches = logger_batches(logger_readings(_motion(4.0), "android"), period_s=0.1)
    order = list(range(len(batches)))
    rng = random.Random(4)
    for i in range(1, len(order) - 1, 3):  # swap neighbours now and then
        if rng.random() < 0.7:
            order[i], order[i + 1] = order[i + 1], order[i]
    try:
        for k, i in enumerate(order):
            clock.now = 100.0 + batches[k][0] / 1000.0  # arrival, in order of time
            status, text = await phone.push(i, "rec-1", batches[i][1])
            assert status == 200, text
        assert reg.status().rejected == {}
        assert server.late_samples > 0
        got: list[ImuSample] = []
        while not inbox.samples.empty():
            got += inbox.samples.get_nowait().samples
        times = [s.watch_time_ms for s in got]
        assert times == sorted(times)
        assert len(got) + server.late_samples == 400
        assert reg.is_pilot("http:sensorlogger-iPhone15")  # never locked out
    finally:
        await server.close()


async def test_what_sensor_logger_shows_its_user_on_a_refusal() -> None:
    """Refusals are 499 with one line of text, the form the app shows (README)."""
    inbox = WatchInbox()
    server, reg = await _logger_server(inbox)
    readings = logger_readings(_motion(0.5), "ios")
    payload = [r for _, r in readings]
    try:
        status, text = await _Phone(server.bound_port, token="wrong-token").push(
            0, "r", payload
        )
        assert status == 499
        assert "wrong token" in text
        assert "?token=" in text
        status, text = await _Phone(server.bound_port).push(0, "r", payload)
        assert status == 499  # iOS at its default: the setting to turn on
        assert "Standardise Units & Frames" in text
        notice = await _control(inbox, AppNotice)
        assert notice.code == "upside_down"
        location = [{"name": "location", "time": 1, "values": {"latitude": 51.5}}]
        status, text = await _Phone(server.bound_port).push(1, "r", location)
        assert status == 499
        assert "no motion readings" in text
        assert reg.peers() == ()  # nobody joined with 0 samples
        # Only the wrong token counted as an error; the app settings did not.
        assert reg.status().rejected == {("http", "bad_token"): 1}
    finally:
        await server.close()


async def test_the_apple_watch_at_defaults_is_converted_and_said_once() -> None:
    """Wrist Motion in g with iOS signs is flown, and one INFO notice says why."""
    inbox = WatchInbox()
    server, _ = await _logger_server(inbox)
    phone = _Phone(server.bound_port)
    try:
        for i, (_, payload) in enumerate(
            logger_batches(logger_readings(_motion(1.0), "watch"))
        ):
            assert (await phone.push(i, "r", payload))[0] == 200
        joined = await _control(inbox, PeerJoined)
        assert joined.app is sensorlogger.PROFILE
        notice = await _control(inbox, AppNotice)
        assert not notice.warning
        assert "converted" in notice.text
        assert inbox.control.empty()
        sample = (await next_samples(inbox)).samples[0]
        assert sample.acc_m_s2[2] > 0.5 * GRAVITY_M_S2  # face up reads +z, as ours
    finally:
        await server.close()
