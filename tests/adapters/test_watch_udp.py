"""The watch UDP server with real datagram sockets on loopback."""

from __future__ import annotations

import asyncio
import hashlib
import hmac
import secrets
from collections.abc import AsyncIterator

import pytest

from tests.adapters.watchlink import (
    TICK_S,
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
from wristlinkd.adapters.watch_udp import WatchUdpServer
from wristlinkd.core.peers import PeerRegistry
from wristlinkd.core.protocol import (
    Bye,
    ErrorReply,
    Haptic,
    Role,
    StateReport,
    UdpWelcome,
    decode_downlink_binary,
    encode_binary_imu,
    encode_udp_hello,
)

KEY = TOKEN.encode()


class Client(asyncio.DatagramProtocol):
    """A bare datagram socket that queues what it receives."""

    def __init__(self) -> None:
        self.inbox: asyncio.Queue[bytes] = asyncio.Queue()
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: object) -> None:
        self.inbox.put_nowait(data)

    def send(self, data: bytes) -> None:
        assert self.transport is not None
        self.transport.sendto(data)

    async def recv(self) -> bytes:
        async with asyncio.timeout(40 * TICK_S):
            return await self.inbox.get()

    async def reply(self) -> object:
        return decode_downlink_binary(await self.recv(), key=KEY)

    async def silent(self) -> bool:
        """Return whether nothing arrives within a few ticks."""
        try:
            async with asyncio.timeout(4 * TICK_S):
                await self.inbox.get()
        except TimeoutError:
            return True
        return False

    async def hello(self, watch_id: str = "w1", role: Role = Role.PILOT) -> int:
        nonce = secrets.token_bytes(8)  # a fresh nonce per hello, as a watch does
        self.send(encode_udp_hello(watch_id, nonce=nonce, key=KEY, role=role))
        welcome = await self.reply()
        assert isinstance(welcome, UdpWelcome)
        assert welcome.nonce == nonce
        return welcome.session


class Rig:
    def __init__(
        self, server: WatchUdpServer, reg: PeerRegistry, inbox: WatchInbox
    ) -> None:
        self.server, self.registry, self.inbox = server, reg, inbox
        self.clients: list[asyncio.DatagramTransport] = []

    async def client(self) -> Client:
        loop = asyncio.get_running_loop()
        transport, protocol = await loop.create_datagram_endpoint(
            Client, remote_addr=("127.0.0.1", self.server.bound_port)
        )
        self.clients.append(transport)
        return protocol

    async def close(self) -> None:
        await self.server.close()
        for t in self.clients:
            t.close()


async def _make(**policy: object) -> Rig:
    reg = registry(**policy)
    inbox = WatchInbox()
    loop = asyncio.get_running_loop()
    server = WatchUdpServer("127.0.0.1", 0, registry=reg, sink=inbox, clock=loop.time)
    await server.start()
    return Rig(server, reg, inbox)


@pytest.fixture
async def rig() -> AsyncIterator[Rig]:
    r = await _make()
    yield r
    await r.close()


def _imu(session: int, seq: int, t_ms: float, key: bytes = KEY) -> bytes:
    return encode_binary_imu([still(t_ms)], seq=seq, session=session, key=key)


async def test_hello_session_and_streaming(rig: Rig) -> None:
    """A tagged hello opens a session; tagged samples reach the sink."""
    c = await rig.client()
    session = await c.hello()
    joined = await next_control(rig.inbox)
    assert isinstance(joined, PeerJoined)
    assert joined.transport == "udp"
    for seq in range(1, 4):
        c.send(_imu(session, seq, seq * 20.0))
    times = [(await next_samples(rig.inbox)).samples[0].watch_time_ms for _ in range(3)]
    assert times == [20.0, 40.0, 60.0]
    # A batch of several samples in one datagram.
    c.send(
        encode_binary_imu([still(80.0), still(100.0)], seq=4, session=session, key=KEY)
    )
    assert len((await next_samples(rig.inbox)).samples) == 2


async def test_replayed_and_forged_datagrams_are_refused(rig: Rig) -> None:
    """A replayed datagram is refused as replay; forged ones are dropped silently."""
    c = await rig.client()
    session = await c.hello()
    good = _imu(session, 1, 0.0)
    c.send(good)
    await next_samples(rig.inbox)
    c.send(good)  # replayed
    reply = await c.reply()
    assert isinstance(reply, ErrorReply)
    assert reply.code == "replay"
    stranger = await rig.client()
    stranger.send(_imu(session, 2, 20.0, key=b"not-the-token"))  # forged
    stranger.send(good[:-1] + bytes([good[-1] ^ 1]))  # tampered tag
    stranger.send(b"\x00" * 60)  # junk
    assert await stranger.silent()
    status = rig.registry.status().rejected
    assert status[("udp", "bad_tag")] == 3  # junk fails the tag too
    assert status[("udp", "replay")] == 1
    assert rig.inbox.samples.empty()
    # The real watch is unaffected.
    c.send(_imu(session, 2, 20.0))
    assert (await next_samples(rig.inbox)).samples[0].watch_time_ms == 20.0


async def test_replies_are_never_larger_than_the_request(rig: Rig) -> None:
    """Every reply fits in the datagram it answers, even a long error text."""
    c = await rig.client()
    session = await c.hello()
    small = _imu(session, 7, 0.0)
    c.send(small)
    await next_samples(rig.inbox)
    c.send(small)
    assert len(await c.recv()) <= len(small)
    rig.server.push(StateReport(state="hovering", phase="idle", message="m" * 300))
    data = await c.recv()
    assert len(data) <= len(small)
    state = decode_downlink_binary(data, key=KEY)
    assert isinstance(state, StateReport)
    assert state.state == "hovering"


async def test_unknown_session_gets_bad_session(rig: Rig) -> None:
    """A validly tagged datagram with no session is told to say hello."""
    c = await rig.client()
    c.send(_imu(12345, 1, 0.0))
    reply = await c.reply()
    assert isinstance(reply, ErrorReply)
    assert reply.code == "bad_session"


async def test_downlink_haptic_to_pilot_state_to_all(rig: Rig) -> None:
    """push() sends haptics to the UDP pilot only, state to every UDP watch."""
    pilot, observer = await rig.client(), await rig.client()
    await pilot.hello()
    await observer.hello("w2")
    rig.server.push(
        Haptic(kind="alarm", level=1.0, pulse_hz=10.0, duration_s=1.0, ttl_s=1.5)
    )
    haptic = await pilot.reply()
    assert isinstance(haptic, Haptic)
    assert haptic.kind == "alarm"
    assert await observer.silent()
    rig.server.push(StateReport(state="autonomous", phase="idle"))
    assert isinstance(await pilot.reply(), StateReport)
    assert isinstance(await observer.reply(), StateReport)


async def test_rehello_rotates_the_session(rig: Rig) -> None:
    """A second hello from the same address opens a new session; the old one dies."""
    c = await rig.client()
    first = await c.hello()
    second = await c.hello()
    assert first != second
    c.send(_imu(first, 1, 0.0))
    reply = await c.reply()
    assert isinstance(reply, ErrorReply)
    assert reply.code == "bad_session"
    c.send(_imu(second, 1, 0.0))
    await next_samples(rig.inbox)


async def test_idle_peers_time_out_and_free_the_pilot() -> None:
    """No valid datagram for peer_timeout_s: the peer leaves, the pilot slot frees."""
    r = await _make(peer_timeout_s=4 * TICK_S)
    try:
        c = await r.client()
        await c.hello()
        await next_control(r.inbox)
        left = await next_control(r.inbox)
        assert isinstance(left, PeerLeft)
        assert left.reason == "timed out"
        assert r.registry.pilot is None
    finally:
        await r.close()


async def test_flooding_address_is_banned_while_the_pilot_streams() -> None:
    """A flood of bad datagrams is banned; the pilot's samples keep flowing."""
    r = await _make(error_limit=5)
    try:
        pilot, flood = await r.client(), await r.client()
        session = await pilot.hello()
        for i in range(200):
            flood.send(b"junk" * (i % 20 + 1))
            if i % 10 == 0:
                pilot.send(_imu(session, i + 1, float(i)))
        got = [
            (await next_samples(r.inbox)).samples[0].watch_time_ms for _ in range(20)
        ]
        assert got == [float(i) for i in range(0, 200, 10)]
        await until(lambda: any(e.kind == "closed" for e in r.registry.status().events))
        assert r.registry.status().rejected[("udp", "malformed")] == 5  # then ignored
    finally:
        await r.close()


async def test_second_pilot_refusal_is_sent_to_the_token_holder() -> None:
    """With second_pilot = refuse, a second UDP pilot hears pilot_taken."""
    r = await _make(second_pilot="refuse")
    try:
        a, b = await r.client(), await r.client()
        await a.hello()
        b.send(encode_udp_hello("w2", nonce=b"nonce-02", key=KEY))
        reply = await b.reply()
        assert isinstance(reply, ErrorReply)
        assert reply.code == "pilot_taken"
    finally:
        await r.close()


async def test_close_says_bye(rig: Rig) -> None:
    """close() sends every UDP peer a bye and reports it left."""
    c = await rig.client()
    await c.hello()
    await next_control(rig.inbox)
    await rig.server.close("restart")
    bye = await c.reply()
    assert bye == Bye(reason="restart")
    left = await next_control(rig.inbox)
    assert isinstance(left, PeerLeft)


def test_hmac_is_sha256_over_everything_before_the_tag() -> None:
    """The tag is HMAC-SHA256(token, datagram without its last 32 bytes)."""
    data = _imu(1, 1, 0.0)
    assert data[-32:] == hmac.new(KEY, data[:-32], hashlib.sha256).digest()


async def test_a_watch_taken_over_elsewhere_is_pruned(rig: Rig) -> None:
    """When the same watch joins on another transport, UDP stops sending to it."""
    c = await rig.client()
    await c.hello()
    await next_control(rig.inbox)
    from wristlinkd.core.peers import WatchTransport

    now = asyncio.get_running_loop().time()
    rig.registry.admit(
        "ws:x", "w1", WatchTransport.WEBSOCKET, Role.PILOT, now, token=TOKEN
    )
    rig.server.push(StateReport(state="hovering", phase="idle"))
    left = await next_control(rig.inbox)
    assert isinstance(left, PeerLeft)
    assert left.reason == "replaced"
    assert await c.silent()


async def test_duplicated_datagrams_never_close_the_pilot(rig: Rig) -> None:
    """UDP may deliver a datagram twice: each repeat is counted, never held against."""
    c = await rig.client()
    session = await c.hello()
    for seq in range(1, 31):
        c.send(_imu(session, seq, seq * 20.0))
        c.send(_imu(session, seq, seq * 20.0))  # the network's duplicate
    for _ in range(30):
        await next_samples(rig.inbox)
    await until(lambda: rig.registry.status().rejected.get(("udp", "replay")) == 30)
    assert rig.registry.pilot is not None
    c.send(_imu(session, 31, 620.0))
    assert (await next_samples(rig.inbox)).samples[0].watch_time_ms == 620.0


async def test_junk_spoofed_from_the_pilots_address_never_bans_it(rig: Rig) -> None:
    """Forged datagrams "from" a paired address are dropped; the watch keeps flying."""
    c = await rig.client()
    session = await c.hello()
    for i in range(30):  # the same source address: what a spoofing attacker sends
        c.send(b"junk" * (i % 20 + 1))
        c.send(_imu(session, 100 + i, 0.0, key=b"not-the-token"))
    c.send(_imu(session, 1, 20.0))
    assert (await next_samples(rig.inbox)).samples[0].watch_time_ms == 20.0
    rejected = rig.registry.status().rejected
    assert rejected[("udp", "bad_tag")] + rejected[("udp", "malformed")] == 60
    assert ("udp", "too_many_errors") not in rejected
    assert rig.registry.pilot is not None


async def test_a_restarted_daemons_stale_session_never_bans_the_watch(
    rig: Rig,
) -> None:
    """A watch still sending an old session (the daemon restarted) can say hello."""
    c = await rig.client()
    for seq in range(1, 31):
        c.send(_imu(987654321, seq, seq * 20.0))
    for _ in range(30):
        reply = await c.reply()
        assert isinstance(reply, ErrorReply)
        assert reply.code == "bad_session"
    session = await c.hello()
    c.send(_imu(session, 1, 0.0))
    await next_samples(rig.inbox)


async def test_a_replayed_hello_cannot_take_the_session_over(rig: Rig) -> None:
    """A captured hello, replayed from elsewhere, is refused; the pilot keeps flying."""
    pilot = await rig.client()
    hello = encode_udp_hello("w1", nonce=b"captured", key=KEY)
    pilot.send(hello)
    welcome = await pilot.reply()
    assert isinstance(welcome, UdpWelcome)
    pilot.send(hello)  # retransmitted (its welcome was lost): the same welcome
    again = await pilot.reply()
    assert again == welcome
    attacker = await rig.client()
    attacker.send(hello)
    refused = await attacker.reply()
    assert isinstance(refused, ErrorReply)
    assert refused.code == "replay"
    assert rig.registry.pilot == rig.registry.peer_of_session(welcome.session)
    pilot.send(_imu(welcome.session, 1, 0.0))
    await next_samples(rig.inbox)
