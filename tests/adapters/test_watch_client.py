"""The reference watch client and ``wristlinkd replay`` against the real servers."""

from __future__ import annotations

import asyncio
import contextlib
import sys
from collections.abc import AsyncIterator
from pathlib import Path
from typing import TypeVar

import pytest

from tests.adapters.watchlink import (
    TIMEOUT_S,
    TOKEN,
    WatchInbox,
    next_samples,
    registry,
    still,
)
from wristlinkd.adapters.watch_client import ClientError, stream
from wristlinkd.adapters.watch_udp import WatchUdpServer
from wristlinkd.adapters.watch_ws import WatchWebSocketServer
from wristlinkd.cli import main
from wristlinkd.core.protocol import Haptic, StateReport, UdpWelcome, Welcome
from wristlinkd.core.recording import format_header, format_row

S = TypeVar("S", WatchWebSocketServer, WatchUdpServer)


@contextlib.asynccontextmanager
async def _serving(kind: type[S]) -> AsyncIterator[tuple[S, WatchInbox]]:
    """Run a watch server on a free port of 127.0.0.1; yield it and its sink."""
    inbox = WatchInbox()
    loop = asyncio.get_running_loop()
    server = kind("127.0.0.1", 0, registry=registry(), sink=inbox, clock=loop.time)
    await server.start()
    try:
        yield server, inbox
    finally:
        await server.close()


async def _collect(inbox: WatchInbox, n: int) -> list[float]:
    times: list[float] = []
    while len(times) < n:
        times.extend(s.watch_time_ms for s in (await next_samples(inbox)).samples)
    return times


@pytest.mark.parametrize("binary", [False, True])
async def test_stream_over_websocket(binary: bool) -> None:
    """stream() over ws:// sends every sample in order and hears the downlink."""
    async with _serving(WatchWebSocketServer) as (server, inbox):
        samples = [still(i * 10.0) for i in range(40)]
        url = f"ws://127.0.0.1:{server.bound_port}/v1/watch"
        seen: list[object] = []

        def on_message(m: object) -> None:
            seen.append(m)
            if isinstance(m, Welcome):
                server.push(StateReport(state="hovering", phase="idle"))

        result = await stream(
            samples, url, TOKEN, speed=20.0, binary=binary, on_message=on_message
        )
        assert result.sent == 40
        assert await _collect(inbox, 40) == [i * 10.0 for i in range(40)]
        assert isinstance(seen[0], Welcome)
        assert any(isinstance(m, StateReport) for m in seen)
        with pytest.raises(ClientError, match="bad_token"):
            await stream(samples[:1], url, "wrong-token-x")


async def test_stream_over_udp() -> None:
    """stream() over udp:// opens a session and its samples arrive."""
    async with _serving(WatchUdpServer) as (server, inbox):
        samples = [still(i * 10.0) for i in range(20)]
        pushed = False

        def on_message(m: object) -> None:
            nonlocal pushed
            if isinstance(m, UdpWelcome) and not pushed:
                pushed = True
                asyncio.get_running_loop().call_later(
                    0.05,
                    server.push,
                    Haptic(
                        kind="ack", level=0.8, pulse_hz=0.0, duration_s=0.15, ttl_s=0.4
                    ),
                )

        result = await stream(
            samples,
            f"udp://127.0.0.1:{server.bound_port}",
            TOKEN,
            speed=10.0,
            on_message=on_message,
        )
        assert result.sent == 20
        assert await _collect(inbox, 20) == [i * 10.0 for i in range(20)]
        assert any(isinstance(m, Haptic) for m in result.messages)
        with pytest.raises(ClientError):
            await stream(samples[:1], "gopher://x", TOKEN)


def _recording(path: Path, n: int) -> None:
    text = format_header({"device": "generated", "rate_hz": "50"})
    text += "".join(format_row(still(i * 20.0)) for i in range(n))
    path.write_text(text, encoding="utf-8")


async def test_replay_command_streams_a_recording(tmp_path: Path) -> None:
    """`wristlinkd replay FILE --to ws://...` streams it and prints the downlink."""
    async with _serving(WatchWebSocketServer) as (server, inbox):
        rec = tmp_path / "rec.csv"
        _recording(rec, 25)
        proc = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "wristlinkd", "replay", str(rec),
            "--to", f"ws://127.0.0.1:{server.bound_port}/v1/watch",
            "--token", TOKEN, "--speed", "10",
            stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE,
        )  # fmt: skip
        async with asyncio.timeout(4 * TIMEOUT_S):
            out, err = await proc.communicate()
        assert proc.returncode == 0, err.decode()
        text = out.decode()
        assert "welcome as pilot" in text
        assert "sent 25 samples" in text
        assert len(await _collect(inbox, 25)) == 25


def test_replay_command_exit_codes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Missing file 66, bad recording 65, unreachable daemon 69, bad speed 2."""
    bad = tmp_path / "bad.csv"
    bad.write_text("t_ms,ax\n1,x\n", encoding="utf-8")
    good = tmp_path / "good.csv"
    _recording(good, 3)
    to = ["--to", "ws://127.0.0.1:9/v1/watch", "--token", TOKEN]
    assert main(["replay", str(tmp_path / "missing.csv"), *to]) == 66
    assert main(["replay", str(bad), *to]) == 65
    assert main(["replay", str(good), *to]) == 69
    assert main(["replay", str(good), *to, "--speed", "0"]) == 2
    assert "cannot reach" in capsys.readouterr().err
