"""The watch HTTP POST listener on loopback: native posts, app routes, errors."""

from __future__ import annotations

import asyncio
import json
from collections.abc import AsyncIterator
from typing import Any

import pytest

from tests.adapters.watchlink import (
    TOKEN,
    PeerJoined,
    WatchInbox,
    http_request,
    next_control,
    next_samples,
    registry,
    still,
)
from wristlinkd.adapters.watch_client import stream
from wristlinkd.adapters.watch_http import WatchHttpServer
from wristlinkd.core.errors import PacketError, PacketErrorCode
from wristlinkd.core.inbox import AppProfile, PushBatch
from wristlinkd.core.peers import PeerRegistry
from wristlinkd.core.protocol import DecodeLimits, Haptic, StateReport


class _EchoApp:
    """An app decoder: body {"id": str, "n": int} -> n still samples."""

    app = AppProfile("Echo", rate_fix="", sensor_fix="")
    text_status = 0  # errors in the protocol's JSON, as on /v1/watch

    def decode(self, body: bytes) -> PushBatch:
        try:
            data = json.loads(body)
            return PushBatch(
                data["id"], None, tuple(still(float(i)) for i in range(data["n"]))
            )
        except (ValueError, KeyError, TypeError):
            raise PacketError(PacketErrorCode.SCHEMA, "bad app body") from None


class Rig:
    def __init__(
        self, server: WatchHttpServer, reg: PeerRegistry, inbox: WatchInbox
    ) -> None:
        self.server, self.registry, self.inbox = server, reg, inbox

    async def request(
        self, method: str, path: str, body: bytes = b"", headers: str = ""
    ) -> tuple[int, dict[str, Any]]:
        status, payload = await http_request(
            self.server.bound_port, method, path, body, headers
        )
        return status, json.loads(payload) if payload else {}

    async def post(
        self, message: dict[str, Any], path: str = "/v1/watch"
    ) -> tuple[int, dict[str, Any]]:
        return await self.request("POST", path, json.dumps(message).encode())


async def _make(**kw: Any) -> Rig:
    reg = registry(**kw.pop("policy", {}))
    inbox = WatchInbox()
    loop = asyncio.get_running_loop()
    server = WatchHttpServer(
        "127.0.0.1",
        0,
        registry=reg,
        sink=inbox,
        clock=loop.time,
        routes={"/v1/apps/echo": _EchoApp()},
        **kw,
    )
    await server.start()
    return Rig(server, reg, inbox)


@pytest.fixture
async def rig() -> AsyncIterator[Rig]:
    r = await _make()
    yield r
    await r.server.close()


def _post(seq: int, **fields: Any) -> dict[str, Any]:
    return {
        "type": "post",
        "protocol": 1,
        "watch_id": "apple-watch",
        "token": TOKEN,
        "seq": seq,
        "samples": [
            {"t_ms": seq * 100.0 + i * 20.0, "acc": [0, 0, 9.8]} for i in range(5)
        ],
        **fields,
    }


async def test_posts_stream_samples_and_carry_the_downlink(rig: Rig) -> None:
    """A post is welcomed, its samples reach the sink, later replies carry cues."""
    status, reply = await rig.post(_post(1))
    assert status == 200
    assert reply["messages"][0]["type"] == "welcome"
    assert isinstance(await next_control(rig.inbox), PeerJoined)
    assert len((await next_samples(rig.inbox)).samples) == 5
    rig.server.push(
        Haptic(kind="target", level=0.5, pulse_hz=4.5, duration_s=0.25, ttl_s=0.75)
    )
    rig.server.push(StateReport(state="teleoperated", phase="idle", gesture="circle"))
    status, reply = await rig.post(_post(2))
    kinds = [m["type"] for m in reply["messages"]]
    assert kinds == ["state", "haptic"]
    status, reply = await rig.post(_post(3))
    assert reply["messages"] == []  # delivered once


async def test_the_reference_client_streams_over_http(rig: Rig) -> None:
    """stream() over http:// posts batches and gets the welcome back."""
    samples = [still(i * 10.0) for i in range(30)]
    result = await stream(
        samples,
        f"http://127.0.0.1:{rig.server.bound_port}/v1/watch",
        TOKEN,
        speed=20.0,
        http_period_s=0.0,
    )
    assert result.sent == 30
    assert result.messages[0].type == "welcome"  # type: ignore[union-attr]
    got = 0
    while got < 30:
        got += len((await next_samples(rig.inbox)).samples)


@pytest.mark.parametrize(
    ("message", "status", "code"),
    [
        (_post(1, token="wrong-token"), 401, "bad_token"),
        (_post(1, protocol=3), 400, "unsupported_version"),
        ({"type": "imu", "seq": 1, "t_ms": 0, "acc": [0, 0, 9]}, 400, "unexpected"),
        (
            {**_post(1), "samples": [{"t_ms": 0, "acc": [0, 0, float("inf")]}]},
            400,
            "not_finite",
        ),
    ],
)
async def test_bad_posts_get_status_and_error_body(
    rig: Rig, message: dict[str, Any], status: int, code: str
) -> None:
    """Wrong token, version, type or a non-finite value: 4xx with the error code."""
    got_status, reply = await rig.post(message)
    assert (got_status, reply["type"], reply["code"]) == (status, "error", code)


async def test_order_pilot_and_token_rules_hold_over_http() -> None:
    """Repeated seq: out_of_order; second pilot: refused; a bad token later: 401."""
    r = await _make(policy={"second_pilot": "refuse"})
    try:
        assert (await r.post(_post(5)))[0] == 200
        status, reply = await r.post(_post(5))
        assert (status, reply["code"]) == (400, "out_of_order")
        status, reply = await r.post(_post(1, watch_id="other"))
        assert (status, reply["code"]) == (409, "pilot_taken")
        status, reply = await r.post(_post(6, token="not-the-token"))
        assert (status, reply["code"]) == (401, "bad_token")
    finally:
        await r.server.close()


async def test_limits_paths_and_methods(rig: Rig) -> None:
    """Oversize bodies are refused from Content-Length; bad paths and methods too."""
    small = await _make(limits=DecodeLimits(max_text_bytes=200))
    try:
        status, reply = await small.post(_post(1))
        assert (status, reply["code"]) == (413, "too_large")
    finally:
        await small.server.close()
    assert (await rig.request("GET", "/v1/watch"))[0] == 405
    assert (await rig.post(_post(1), path="/elsewhere"))[0] == 404
    assert (
        await rig.request("POST", "/v1/watch", b"{}", headers="content-length: x\r\n")
    )[0] in (400, 411)


async def test_app_routes_take_the_token_from_query_or_bearer(rig: Rig) -> None:
    """An injected app decoder gets the body; the token comes from ?token= or Bearer."""
    body = json.dumps({"id": "phone", "n": 3}).encode()
    status, _ = await rig.request("POST", f"/v1/apps/echo?token={TOKEN}", body)
    assert status == 200
    assert len((await next_samples(rig.inbox)).samples) == 3
    status, _ = await rig.request(
        "POST", "/v1/apps/echo", body, headers=f"authorization: Bearer {TOKEN}\r\n"
    )
    assert status == 200
    status, reply = await rig.request("POST", "/v1/apps/echo?token=nope-nope", body)
    assert (status, reply["code"]) == (401, "bad_token")
    status, reply = await rig.request("POST", f"/v1/apps/echo?token={TOKEN}", b"[]")
    assert (status, reply["code"]) == (400, "schema")


async def test_too_many_errors_ban_the_watch() -> None:
    """After error_limit bad posts the watch is answered 429 for a while."""
    r = await _make(policy={"error_limit": 3})
    try:
        await r.post(_post(1))
        for _ in range(3):
            await r.post(_post(1))  # out of order each time
        status, reply = await r.post(_post(9))
        assert (status, reply["code"]) == (429, "too_many_errors")
    finally:
        await r.server.close()


async def _post_from(port: int, body: bytes, source: str = "127.0.0.2") -> int:
    """POST ``body`` from another loopback address; return the status."""
    reader, writer = await asyncio.open_connection(
        "127.0.0.1", port, local_addr=(source, 0)
    )
    writer.write(
        b"POST /v1/watch HTTP/1.1\r\nhost: x\r\nconnection: close\r\n"
        + f"content-length: {len(body)}\r\n\r\n".encode()
        + body
    )
    await writer.drain()
    status = int((await reader.read()).split()[1])
    writer.close()
    await writer.wait_closed()
    return status


@pytest.mark.parametrize(
    "body",
    [
        json.dumps(_post(2, token="guessing-the-token")).encode(),
        b"{not json",
    ],
    ids=["wrong token", "junk"],
)
async def test_bad_posts_ban_the_sender_never_the_watch_they_name(body: bytes) -> None:
    """Wrong tokens or junk from one address ban that address, not the pilot."""
    r = await _make(policy={"error_limit": 3})
    try:
        assert (await r.post(_post(1)))[0] == 200
        codes = [await _post_from(r.server.bound_port, body) for _ in range(5)]
        assert codes[:3] != [429] * 3
        assert codes[3:] == [429, 429]
        status, _ = await r.post(_post(3))
        assert status == 200
        assert r.registry.pilot == "http:apple-watch"
    finally:
        await r.server.close()


async def test_open_connections_are_bounded() -> None:
    """Past max_connections idle connections, new ones are closed at once."""
    r = await _make(max_connections=3)
    writers = []
    try:
        for _ in range(3):
            _, writer = await asyncio.open_connection("127.0.0.1", r.server.bound_port)
            writers.append(writer)
        reader, writer = await asyncio.open_connection("127.0.0.1", r.server.bound_port)
        writers.append(writer)
        async with asyncio.timeout(5):
            assert await reader.read() == b""  # closed without a word
        assert r.server.refused_busy == 1
        for w in writers[:3]:
            w.close()
        for _ in range(100):  # the server notices the closes soon
            if (await r.post(_post(1)))[0] == 200:
                break
            await asyncio.sleep(0.05)
        else:
            raise AssertionError("no room again after the connections closed")
    finally:
        for w in writers:
            w.close()
        await r.server.close()
