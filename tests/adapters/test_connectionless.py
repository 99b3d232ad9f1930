"""What the connectionless servers share: the session table, the datagram listener."""

from __future__ import annotations

import asyncio
import logging
from dataclasses import dataclass

import pytest

from tests.adapters.watchlink import WatchInbox, registry, until
from wristlinkd.adapters.connectionless import (
    Address,
    SessionTable,
    bound_port,
    listen_datagrams,
)
from wristlinkd.core.inbox import PeerJoined, PeerLeft, WatchControl
from wristlinkd.core.peers import WatchTransport
from wristlinkd.core.protocol import Role


@dataclass(frozen=True, slots=True)
class _Held:
    watch_id: str
    role: Role


def _drain(inbox: WatchInbox) -> list[WatchControl]:
    out: list[WatchControl] = []
    while not inbox.control.empty():
        out.append(inbox.control.get_nowait())
    return out


async def test_join_replace_leave_and_close_tell_the_sink_once() -> None:
    """A replaced peer leaves before its successor joins; a gone peer leaves once."""
    reg, inbox = registry(), WatchInbox()
    forgotten: list[str] = []
    now = [100.0]
    table: SessionTable[_Held] = SessionTable(
        registry=reg,
        sink=inbox,
        clock=lambda: now[0],
        transport=WatchTransport.UDP,
        on_gone=forgotten.append,
    )
    first = reg.admit("udp:a", "w1", WatchTransport.UDP, Role.PILOT, 100.0, token=None)
    table.join("udp:a", _Held("w1", first.role), first, 100.0)
    # The same watch again from another address: the registry replaces it.
    second = reg.admit("udp:b", "w1", WatchTransport.UDP, Role.PILOT, 101.0, token=None)
    assert second.replaced == "udp:a"
    table.join("udp:b", _Held("w1", second.role), second, 101.0)
    assert list(table) == ["udp:b"]
    assert "udp:a" not in table
    assert table["udp:b"].role is Role.PILOT
    table.gone("udp:a", "replaced", 102.0)  # already gone: nothing more is said
    assert _drain(inbox) == [
        PeerJoined("udp:a", "w1", "udp", Role.PILOT, 100.0),
        PeerLeft("udp:a", "w1", True, "replaced", 101.0),
        PeerJoined("udp:b", "w1", "udp", Role.PILOT, 101.0),
    ]
    assert forgotten == ["udp:a", "udp:a"]
    await table.close()
    assert _drain(inbox) == [PeerLeft("udp:b", "w1", True, "daemon closing", 100.0)]
    assert reg.peers() == ()
    assert len(table) == 0


async def test_the_sweeper_lets_idle_peers_and_peers_dropped_elsewhere_go() -> None:
    """Every peer_timeout_s / 4: timed out, or no longer in the registry."""
    reg, inbox = registry(peer_timeout_s=0.2), WatchInbox()
    loop = asyncio.get_running_loop()
    table: SessionTable[_Held] = SessionTable(
        registry=reg, sink=inbox, clock=loop.time, transport=WatchTransport.HTTP
    )
    t0 = loop.time()
    for peer, role in (("http:a", Role.PILOT), ("http:b", Role.OBSERVER)):
        admission = reg.admit(peer, peer, WatchTransport.HTTP, role, t0, token=None)
        table.join(peer, _Held(peer, admission.role), admission, t0)
    reg.leave("http:b", t0, "elsewhere")  # e.g. taken over on another transport
    table.prune(t0)
    assert "http:b" not in table
    table.start()
    try:
        await until(lambda: len(table) == 0, timeout_s=5.0)
    finally:
        await table.close()
    left = [e for e in _drain(inbox) if isinstance(e, PeerLeft)]
    assert [(e.peer, e.was_pilot, e.reason) for e in left] == [
        ("http:b", False, "replaced"),
        ("http:a", True, "timed out"),
    ]


async def test_a_handler_that_raises_loses_one_datagram_not_the_listener(
    caplog: pytest.LogCaptureFixture,
) -> None:
    """A bug in the handler is logged; the next datagram is handled as usual."""
    got: list[tuple[bytes, Address]] = []

    def handle(data: bytes, addr: Address) -> None:
        if data == b"bug":
            raise RuntimeError("a bug")
        got.append((data, addr))

    transport = await listen_datagrams("127.0.0.1", 0, handle, logging.getLogger("t"))
    port = bound_port(transport)
    loop = asyncio.get_running_loop()
    sender, _ = await loop.create_datagram_endpoint(
        asyncio.DatagramProtocol, remote_addr=("127.0.0.1", port)
    )
    try:
        with caplog.at_level(logging.ERROR, logger="t"):
            sender.sendto(b"bug")
            sender.sendto(b"fine")
            await until(lambda: bool(got))
        here = sender.get_extra_info("sockname")
        assert got == [(b"fine", ("127.0.0.1", here[1]))]
        assert "internal error on a datagram" in caplog.text
    finally:
        sender.close()
        transport.close()
