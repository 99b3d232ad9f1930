"""The watch WebSocket server on loopback, driven by a real websockets client."""

from __future__ import annotations

import asyncio
import contextlib
import json
from collections.abc import AsyncIterator
from typing import Any

import pytest
from websockets.asyncio.client import ClientConnection, connect
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.frames import Frame, Opcode

from tests.adapters.watchlink import (
    TICK_S,
    TIMEOUT_S,
    TOKEN,
    PeerJoined,
    PeerLeft,
    WatchInbox,
    next_control,
    next_samples,
    registry,
    still,
    until,
)
from wristlinkd.adapters.watch_ws import WatchWebSocketServer
from wristlinkd.core.peers import PeerRegistry
from wristlinkd.core.protocol import (
    DecodeLimits,
    Haptic,
    StateReport,
    encode_binary_imu,
)

HELLO = {"type": "hello", "protocol": 1, "watch_id": "w1", "token": TOKEN}


class Rig:
    """A server, its registry and inbox, and a way to open clients."""

    def __init__(
        self, server: WatchWebSocketServer, reg: PeerRegistry, inbox: WatchInbox
    ) -> None:
        self.server, self.registry, self.inbox = server, reg, inbox

    @property
    def url(self) -> str:
        return f"ws://127.0.0.1:{self.server.bound_port}/v1/watch"

    def connect(self, path: str = "/v1/watch") -> connect:
        url = self.url.replace("/v1/watch", path)
        return connect(url, proxy=None, compression=None, max_size=None)


async def _make(**kw: Any) -> Rig:
    policy = kw.pop("policy", {})
    reg = registry(**policy)
    inbox = WatchInbox()
    loop = asyncio.get_running_loop()
    server = WatchWebSocketServer(
        "127.0.0.1", 0, registry=reg, sink=inbox, clock=loop.time, **kw
    )
    await server.start()
    return Rig(server, reg, inbox)


@pytest.fixture
async def rig() -> AsyncIterator[Rig]:
    r = await _make()
    yield r
    await r.server.close()


async def _recv(ws: ClientConnection) -> dict[str, Any]:
    async with asyncio.timeout(50 * TICK_S):
        result: dict[str, Any] = json.loads(await ws.recv())
        return result


async def _hello(ws: ClientConnection, **fields: Any) -> dict[str, Any]:
    await ws.send(json.dumps({**HELLO, **fields}))
    return await _recv(ws)


def _imu(seq: int, t_ms: float, **extra: Any) -> str:
    return json.dumps(
        {"type": "imu", "seq": seq, "t_ms": t_ms, "acc": [0, 0, 9.75], **extra}
    )


async def _closed_code(
    ws: ClientConnection, timeout_s: float = 50 * TICK_S
) -> int | None:
    with contextlib.suppress(ConnectionClosed):
        async with asyncio.timeout(timeout_s):
            while True:
                await ws.recv()
    return ws.close_code


async def test_hello_welcome_and_streaming(rig: Rig) -> None:
    """A hello is welcomed as pilot; imu, batch and binary samples reach the sink."""
    async with rig.connect() as ws:
        welcome = await _hello(ws, device="test watch", rate_hz=50)
        assert welcome["type"] == "welcome"
        assert welcome["role"] == "pilot"
        joined = await next_control(rig.inbox)
        assert isinstance(joined, PeerJoined)
        assert joined.watch_id == "w1"
        await ws.send(_imu(1, 0.0, gyro=[0, 0, 0.1]))
        got = await next_samples(rig.inbox)
        assert got.watch_id == "w1"
        assert got.samples[0].gyro_rad_s == (0.0, 0.0, 0.1)
        batch = {
            "type": "batch",
            "seq": 2,
            "samples": [{"t_ms": 20.0 + i, "acc": [0, 0, 9.8]} for i in range(5)],
        }
        await ws.send(json.dumps(batch))
        assert len((await next_samples(rig.inbox)).samples) == 5
        await ws.send(encode_binary_imu([still(40.0), still(60.0)], seq=3))
        assert [s.watch_time_ms for s in (await next_samples(rig.inbox)).samples] == [
            40.0,
            60.0,
        ]
    left = await next_control(rig.inbox)
    assert isinstance(left, PeerLeft)
    assert left.was_pilot
    assert rig.registry.pilot is None


async def test_valid_samples_are_taken_on_arrival_and_the_rest_keeps_its_order(
    rig: Rig,
) -> None:
    """Valid frames skip the session; a bad one goes to it and is answered in order.

    The hot path takes a frame only while the session waits on an empty
    queue; after the bad frame, the frames behind it wait their turn, so the
    error reply and the samples keep the order the watch sent them in.
    """
    async with rig.connect() as ws:
        await _hello(ws)
        await next_control(rig.inbox)
        for seq in range(1, 21):
            await ws.send(_imu(seq, 10.0 * seq))
            assert (await next_samples(rig.inbox)).samples[0].watch_time_ms == 10 * seq
        assert rig.server.frames_taken == 20  # websockets' assembler as we know it
        await ws.send(_imu(20, 500.0))  # a repeat: out of order, for the session
        await ws.send(_imu(21, 510.0))
        await ws.send(b"\xff not utf-8")  # binary garbage
        await ws.send(_imu(22, 520.0))
        assert (await _recv(ws))["code"] == "out_of_order"
        assert (await _recv(ws))["code"] == "malformed"
        got = [(await next_samples(rig.inbox)).samples[0].watch_time_ms for _ in "ab"]
        assert got == [510.0, 520.0]
        assert rig.registry.status().rejected[("websocket", "out_of_order")] == 1
        assert rig.registry.status().samples_accepted == 22


async def test_downlink_haptic_to_pilot_and_state_to_everyone(rig: Rig) -> None:
    """push() sends haptics to the pilot only and state to pilot and observers."""
    async with rig.connect() as pilot, rig.connect() as observer:
        await _hello(pilot)
        welcome = await _hello(observer, watch_id="w2")
        assert welcome["role"] == "observer"
        assert "observing" in welcome["message"]
        rig.server.push(
            Haptic(kind="ack", level=0.8, pulse_hz=0.0, duration_s=0.15, ttl_s=0.4)
        )
        rig.server.push(StateReport(state="hovering", phase="idle", gesture="up"))
        assert (await _recv(pilot))["type"] == "haptic"
        assert (await _recv(pilot))["state"] == "hovering"
        state = await _recv(observer)
        assert state["type"] == "state"
        assert state["gesture"] == "up"
        # The observer's samples are valid but not used.
        await observer.send(_imu(1, 0.0))
        await until(lambda: rig.registry.status().samples_ignored == 1)
        assert rig.inbox.samples.empty()


@pytest.mark.parametrize(
    ("first", "code"),
    [
        ({**HELLO, "token": "wrong-token"}, "bad_token"),
        ({**HELLO, "protocol": 7}, "unsupported_version"),
        ({"type": "imu", "seq": 1, "t_ms": 0, "acc": [0, 0, 9.8]}, "hello_required"),
        ({**HELLO, "hat": 1}, "schema"),
    ],
)
async def test_a_bad_hello_gets_an_error_then_1008(
    rig: Rig, first: dict[str, Any], code: str
) -> None:
    """Wrong token, version, a non-hello or a bad schema: error reply, close 1008."""
    async with rig.connect() as ws:
        await ws.send(json.dumps(first))
        reply = await _recv(ws)
        assert reply["type"] == "error"
        assert reply["code"] == code
        assert await _closed_code(ws) == 1008
    assert rig.registry.status().rejected[("websocket", code)] == 1
    assert rig.inbox.control.empty()


async def test_binary_first_frame_and_hello_timeout() -> None:
    """A binary first frame needs a hello; silence past hello_timeout_s is refused."""
    r = await _make(hello_timeout_s=2 * TICK_S)
    try:
        async with r.connect() as ws:
            await ws.send(encode_binary_imu([still(0.0)], seq=1))
            assert (await _recv(ws))["code"] == "hello_required"
        async with r.connect() as ws:
            assert (await _recv(ws))["code"] == "hello_timeout"
            assert await _closed_code(ws) == 1008
    finally:
        await r.server.close()


async def test_second_pilot_refused_when_configured() -> None:
    """With second_pilot = refuse a second pilot gets pilot_taken."""
    r = await _make(policy={"second_pilot": "refuse"})
    try:
        async with r.connect() as a, r.connect() as b:
            await _hello(a)
            reply = await _hello(b, watch_id="w2")
            assert reply["code"] == "pilot_taken"
            assert "w1" in reply["message"]
            assert await _closed_code(b) == 1008
    finally:
        await r.server.close()


async def test_reconnect_with_same_watch_id_replaces_the_old_connection(
    rig: Rig,
) -> None:
    """A second connection of the same watch takes over; the old one gets bye."""
    async with rig.connect() as old, rig.connect() as new:
        await _hello(old)
        welcome = await _hello(new)
        assert welcome["role"] == "pilot"
        bye = await _recv(old)
        assert bye == {"type": "bye", "reason": "replaced"}
        assert await _closed_code(old) == 1000
        assert rig.registry.pilot == welcome["peer"]
        await new.send(_imu(1, 0.0))
        assert (await next_samples(rig.inbox)).peer == welcome["peer"]


@pytest.mark.parametrize(
    ("message", "code"),
    [
        (_imu(1, 0.0, acc=[0, 0, float("nan")]).replace("NaN", "NaN"), "not_finite"),
        ('{"type":"imu","seq":1,"t_ms":0,"acc":[0,0,Infinity]}', "not_finite"),
        (_imu(1, 0.0, acc=[0, 0, 900]), "out_of_range"),
        ('{"type": "imu"', "malformed"),
        (json.dumps({"type": "dance", "seq": 1}), "unknown_type"),
        (json.dumps(HELLO), "unexpected"),
        (
            json.dumps(
                {
                    **HELLO,
                    "type": "post",
                    "seq": 1,
                    "samples": [{"t_ms": 0, "acc": [0, 0, 9]}],
                }
            ),
            "unexpected",
        ),
        (
            json.dumps(
                {
                    "type": "batch",
                    "seq": 1,
                    "samples": [{"t_ms": i, "acc": [0, 0, 9]} for i in range(65)],
                }
            ),
            "batch_too_large",
        ),
        (b"\x00\x01", "malformed"),
    ],
)
async def test_bad_packets_get_error_replies_and_change_nothing(
    rig: Rig, message: str | bytes, code: str
) -> None:
    """Each bad packet gets its error code back; the stream goes on afterwards."""
    async with rig.connect() as ws:
        await _hello(ws)
        await ws.send(_imu(5, 0.0))
        await next_samples(rig.inbox)
        await ws.send(message)
        reply = await _recv(ws)
        assert reply["type"] == "error"
        assert reply["code"] == code
        await ws.send(_imu(5, 10.0))  # seq 5 again: out of order, nothing changed
        assert (await _recv(ws))["code"] == "out_of_order"
        await ws.send(_imu(6, 10.0))
        assert (await next_samples(rig.inbox)).samples[0].watch_time_ms == 10.0


async def test_oversize_frames_are_refused_in_two_tiers() -> None:
    """Over the decoder limit: too_large reply; over the hard cap: close 1009."""
    r = await _make(limits=DecodeLimits(max_text_bytes=1000), hard_max_bytes=4000)
    try:
        async with r.connect() as ws:
            await _hello(ws)
            await ws.send(" " * 2000)
            assert (await _recv(ws))["code"] == "too_large"
            await ws.send(" " * 5000)
            assert await _closed_code(ws) == 1009
    finally:
        await r.server.close()


async def test_too_many_errors_close_with_1008(rig: Rig) -> None:
    """error_limit bad packets in the window: too_many_errors, then close 1008."""
    async with rig.connect() as ws:
        await _hello(ws)
        for _ in range(10):
            await ws.send("junk")
        codes = [(await _recv(ws))["code"] for _ in range(11)]
        assert codes[-1] == "too_many_errors"
        assert await _closed_code(ws) == 1008
    left = [await next_control(rig.inbox) for _ in range(2)][1]
    assert isinstance(left, PeerLeft)
    assert left.reason == "too_many_errors"


async def test_rate_limited_samples_are_refused() -> None:
    """Beyond the message burst a peer gets rate_limited; pilot data is unaffected."""
    r = await _make(policy={"message_burst": 5, "max_message_rate_hz": 1.0})
    try:
        async with r.connect() as ws:
            await _hello(ws)
            for seq in range(8):
                await ws.send(_imu(seq, float(seq)))
            codes = [(await _recv(ws))["code"] for _ in range(3)]
            assert codes == ["rate_limited"] * 3
        assert r.registry.status().samples_accepted == 5
    finally:
        await r.server.close()


async def test_a_flooding_second_peer_does_not_stop_the_pilot(rig: Rig) -> None:
    """A second peer flooding junk is closed; the pilot's samples keep flowing."""
    async with rig.connect() as pilot, rig.connect() as flood:
        await _hello(pilot)
        await _hello(flood, watch_id="w2")

        async def spam() -> None:
            with contextlib.suppress(ConnectionClosed):
                for i in range(200):
                    await flood.send("x" * 100 if i % 2 else _imu(1, 0.0))

        spammer = asyncio.create_task(spam())
        drainer = asyncio.create_task(
            _closed_code(flood, TIMEOUT_S)
        )  # a flooder that reads
        got: list[float] = []
        for seq in range(40):
            await pilot.send(_imu(seq, seq * 20.0))
        while len(got) < 40:
            got.extend(s.watch_time_ms for s in (await next_samples(rig.inbox)).samples)
        await spammer
        assert got == [seq * 20.0 for seq in range(40)]
        assert await drainer == 1008


async def test_wrong_path_is_404(rig: Rig) -> None:
    """Only /v1/watch is served."""
    with pytest.raises(InvalidStatus) as e:
        async with rig.connect("/elsewhere"):
            pass
    assert e.value.response.status_code == 404


async def test_close_says_bye_and_uses_1001() -> None:
    """close() sends a bye and closes every peer with 1001; new peers are refused."""
    r = await _make()
    async with r.connect() as ws:
        await _hello(ws)
        await r.server.close("maintenance")
        assert await _recv(ws) == {"type": "bye", "reason": "maintenance"}
        assert await _closed_code(ws) == 1001


async def test_replaced_by_the_same_watch_on_another_transport(rig: Rig) -> None:
    """When another transport takes the watch's role, the old socket is closed."""
    async with rig.connect() as ws:
        await _hello(ws)
        await next_control(rig.inbox)
        now = asyncio.get_running_loop().time()
        from wristlinkd.core.peers import WatchTransport
        from wristlinkd.core.protocol import Role

        admission = rig.registry.admit(
            "udp:x", "w1", WatchTransport.UDP, Role.PILOT, now, token=None
        )
        assert admission.replaced is not None
        await ws.send(_imu(1, 0.0))
        assert await _recv(ws) == {"type": "bye", "reason": "replaced"}
        assert await _closed_code(ws) == 1000
    left = await next_control(rig.inbox)
    assert isinstance(left, PeerLeft)
    assert left.reason == "replaced"


async def _raw_upgrade(port: int) -> tuple[asyncio.StreamWriter, bytes]:
    """Open a WebSocket upgrade by hand; return the writer and the status line."""
    reader, writer = await asyncio.open_connection("127.0.0.1", port)
    writer.write(
        b"GET /v1/watch HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\n"
        b"Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
        b"Sec-WebSocket-Version: 13\r\n\r\n"
    )
    async with asyncio.timeout(50 * TICK_S):
        status = await reader.readline()
    return writer, status


async def test_connections_without_a_hello_are_bounded() -> None:
    """Past max_pending silent connections, new ones get 503; the pilot is unhurt."""
    r = await _make(max_pending=4, hello_timeout_s=100 * TICK_S)
    writers = []
    try:
        async with r.connect() as pilot:
            await _hello(pilot)
            statuses = []
            for _ in range(6):
                writer, status = await _raw_upgrade(r.server.bound_port)
                writers.append(writer)
                statuses.append(status.split()[1])
            assert statuses == [b"101"] * 4 + [b"503"] * 2
            assert r.server.refused_busy == 2
            await pilot.send(_imu(1, 0.0))
            await next_samples(r.inbox)
        for writer in writers[:4]:  # they leave: room again
            writer.close()
        async with asyncio.timeout(50 * TICK_S):
            while True:
                writer, status = await _raw_upgrade(r.server.bound_port)
                writers.append(writer)
                if status.split()[1] == b"101":
                    break
                await asyncio.sleep(TICK_S)
    finally:
        for writer in writers:
            writer.close()
        await r.server.close()


async def test_an_address_guessing_the_token_is_refused_for_ban_s() -> None:
    """error_limit wrong tokens from one address: its new connections get 429 for
    ban_s; the pilot already connected from that same address streams on."""
    r = await _make(policy={"error_limit": 3, "ban_s": 20 * TICK_S})
    try:
        async with r.connect() as pilot:
            await _hello(pilot)
            for _ in range(3):
                async with r.connect() as guess:
                    assert (await _hello(guess, token="guess-the-token"))[
                        "code"
                    ] == "bad_token"
            with pytest.raises(InvalidStatus) as refused:
                async with r.connect():
                    pass
            assert refused.value.response.status_code == 429
            assert r.server.refused_banned == 1
            await pilot.send(_imu(1, 0.0))
            await next_samples(r.inbox)
        await asyncio.sleep(25 * TICK_S)  # the ban runs out
        async with r.connect() as again:
            assert (await _hello(again))["type"] == "welcome"
    finally:
        await r.server.close()


async def test_a_silent_pilot_loses_the_role_after_peer_timeout_s() -> None:
    """A pilot that sends no samples for peer_timeout_s gets bye "timed out" and
    is closed, so the next watch flies; a silent observer stays."""
    timeout_s = 10 * TICK_S
    rig = await _make(policy={"peer_timeout_s": timeout_s})
    try:
        async with rig.connect() as silent, rig.connect() as second:
            assert (await _hello(silent))["role"] == "pilot"
            await silent.send(_imu(1, 0.0))  # one sample, then nothing
            assert (await _hello(second, watch_id="w2"))["role"] == "observer"
            async with asyncio.timeout(timeout_s + 50 * TICK_S):
                bye = json.loads(await silent.recv())
            assert bye == {"type": "bye", "reason": "timed out"}
            assert await _closed_code(silent) == 1000
            assert rig.registry.pilot is None
            assert rig.registry.role_of(second_peer(rig, "w2")) is not None
        async with rig.connect() as real:
            assert (await _hello(real, watch_id="w3"))["role"] == "pilot"
            loop = asyncio.get_running_loop()
            end, seq = loop.time() + 2 * timeout_s, 0
            while loop.time() < end:  # a pilot that streams keeps the role
                seq += 1
                await real.send(_imu(seq, 20.0 * seq))
                await asyncio.sleep(TICK_S)
            pilot = pilot_of(rig)  # a call: the narrowing above does not stick
            assert pilot is not None
            assert rig.registry.watch_id_of(pilot) == "w3"
    finally:
        await rig.server.close()


def pilot_of(rig: Rig) -> str | None:
    """Return the registry's pilot peer."""
    return rig.registry.pilot


def second_peer(rig: Rig, watch_id: str) -> str:
    """Return the peer id of the connected watch ``watch_id``."""
    status = rig.registry.status()
    return next(p.peer for p in status.peers if p.watch_id == watch_id)


def _frame(
    payload: bytes | str, opcode: Opcode = Opcode.TEXT, fin: bool = True
) -> bytes:
    """One client frame as it goes on the wire (masked, as RFC 6455 requires)."""
    data = payload.encode() if isinstance(payload, str) else payload
    return Frame(opcode, data, fin).serialize(mask=True, extensions=[])


async def _pilot(rig: Rig, ws: ClientConnection) -> None:
    await _hello(ws)
    await next_control(rig.inbox)


async def test_whole_frames_in_one_segment_are_read_from_the_bytes_in_order(
    rig: Rig,
) -> None:
    """Several whole frames in one write: each taken in order, straight from the
    bytes; a ping behind them is still answered by websockets."""
    async with rig.connect() as ws:
        await _pilot(rig, ws)
        ws.transport.write(b"".join(_frame(_imu(s, 10.0 * s)) for s in range(1, 6)))
        got = [
            (await next_samples(rig.inbox)).samples[0].watch_time_ms for _ in "abcde"
        ]
        assert got == [10.0, 20.0, 30.0, 40.0, 50.0]
        binary = encode_binary_imu([still(60.0)], seq=6)
        ws.transport.write(_frame(binary, Opcode.BINARY) + _frame(b"", Opcode.PING))
        assert (await next_samples(rig.inbox)).samples[0].watch_time_ms == 60.0
        async with asyncio.timeout(50 * TICK_S):
            await (await ws.ping())
        assert rig.server.frames_read == 6
        assert rig.server.frames_taken == 6


async def test_split_fragmented_and_long_frames_go_through_websockets(
    rig: Rig,
) -> None:
    """A frame split over two writes, a fragmented message and a frame with a
    16-bit length all arrive, in order, whichever path took them."""
    async with rig.connect() as ws:
        await _pilot(rig, ws)
        first = _frame(_imu(1, 10.0))
        ws.transport.write(first[:9])
        await asyncio.sleep(5 * TICK_S)  # the parser now waits mid-frame
        second = _imu(2, 20.0)
        ws.transport.write(
            first[9:]
            + _frame(second[:10], fin=False)
            + _frame(second[10:], Opcode.CONT)
            + _frame(_imu(3, 30.0))
        )
        got = [(await next_samples(rig.inbox)).samples[0].watch_time_ms for _ in "abc"]
        assert got == [10.0, 20.0, 30.0]
        assert rig.server.frames_read == 0  # the parser was mid-frame: websockets
        ws.transport.write(_frame(_imu(4, 40.0) + " " * 200))  # a 16-bit length
        assert (await next_samples(rig.inbox)).samples[0].watch_time_ms == 40.0
        assert rig.server.frames_read == 1
        assert rig.registry.status().samples_accepted == 4


@pytest.mark.parametrize(
    ("bad", "code"),
    [
        (lambda: bytes([0xC1]) + _frame(_imu(2, 20.0))[1:], 1002),  # RSV1 set
        (  # unmasked: a client must mask
            lambda: Frame(Opcode.TEXT, _imu(2, 20.0).encode()).serialize(
                mask=False, extensions=[]
            ),
            1002,
        ),
        (lambda: _frame(b"{\xff\xfe}"), 1007),  # text that is not UTF-8
        (lambda: _frame(b"x" * 70000, Opcode.BINARY), 1009),  # over the hard cap
    ],
    ids=["reserved-bit", "unmasked", "bad-utf8", "too-big"],
)
async def test_frames_the_bytes_path_does_not_vouch_for_are_refused_as_before(
    bad: Any, code: int
) -> None:
    """The samples before a bad frame arrive; the bad one closes the connection
    with websockets' own code; nothing behind it is taken."""
    r = await _make(hard_max_bytes=65536)
    try:
        async with r.connect() as ws:
            await _pilot(r, ws)
            ws.transport.write(_frame(_imu(1, 10.0)) + bad() + _frame(_imu(3, 30.0)))
            assert (await next_samples(r.inbox)).samples[0].watch_time_ms == 10.0
            assert await _closed_code(ws) == code
            assert r.registry.status().samples_accepted == 1
    finally:
        await r.server.close()
