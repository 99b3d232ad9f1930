"""What the daemon serves the browser: pages, the diagram, the live signals."""

from __future__ import annotations

import json

import pytest

from wristlinkd.core.errors import PacketError, PacketErrorCode
from wristlinkd.core.inbox import AppNotice, PeerJoined
from wristlinkd.core.machine import TRANSITIONS
from wristlinkd.core.peers import PeerPolicy, PeerRegistry, WatchTransport
from wristlinkd.core.protocol import Role
from wristlinkd.core.signals import Euler, ImuSample, SignalFrame
from wristlinkd.core.streams import StreamMonitor
from wristlinkd.daemon.status import watch_status
from wristlinkd.daemon.trace import SignalTrace
from wristlinkd.daemon.web import (
    machine_description,
    status_pages,
    watch_pages,
    web_files,
)


def frame(t_ms: float, k: float) -> tuple[ImuSample, SignalFrame]:
    """Return a sample and a frame whose signals are all ``k`` plus their index."""
    sample = ImuSample(t_ms, (k + 3, k + 4, k + 5), (0.1, 0.2, 0.3))
    euler = Euler(k + 0, k + 1, k + 2)
    return sample, SignalFrame(
        t_ms, euler, (k + 3, k + 4, k + 5), (k + 6, k + 7, k + 8)
    )


def test_the_trace_keeps_the_latest_frames_oldest_first() -> None:
    """A full ring returns the last ``capacity`` frames in order, nine signals each."""
    trace = SignalTrace(capacity=4)
    assert trace.signals()["t_ms"] == []
    assert trace.sample() is None
    for i in range(6):
        trace.push("ws:a", *frame(10.0 * i, float(i)))
    s = trace.signals()
    assert s["names"] == ["roll", "pitch", "yaw", "ax", "ay", "az", "lx", "ly", "lz"]
    assert s["t_ms"] == [20.0, 30.0, 40.0, 50.0]
    assert s["values"][0] == [2.0 + j for j in range(9)]
    assert s["values"][-1] == [5.0 + j for j in range(9)]
    assert trace.frames == 6
    last = trace.sample()
    assert last is not None
    assert last["peer"] == "ws:a"
    assert last["acc_m_s2"] == [8.0, 9.0, 10.0]
    assert last["gyro_rad_s"] == [0.1, 0.2, 0.3]
    assert last["lin_m_s2"] is None
    json.dumps({"s": s, "last": last}, allow_nan=False)  # what the status push does
    with pytest.raises(ValueError, match="capacity"):
        SignalTrace(capacity=0)


def test_the_diagram_data_is_the_transition_table() -> None:
    """Every table row is an edge, plus the two automatic flip returns."""
    d = machine_description()
    edges = {(e["from"], e["to"], e["label"]) for e in d["edges"]}
    table = {(t.source.value, t.target.value, t.gesture.value) for t in TRANSITIONS}
    assert table <= edges
    assert edges - table == {
        ("left_flip", "teleoperated", "flip done"),
        ("right_flip", "teleoperated", "flip done"),
    }
    assert d["initial"] == "autonomous"
    names = {s["name"] for s in d["states"]}
    assert {n for e in edges for n in e[:2]} <= names
    assert d["mermaid"].startswith("stateDiagram-v2")


def test_pages_split_between_the_two_listeners() -> None:
    """The dashboard and its files on the status listener, /watch on the watch one."""
    files = web_files()
    status, watch = status_pages(files), watch_pages(files)
    assert {"/index.html", "/dashboard.js", "/vendor/qrcode.mjs"} <= set(status)
    assert "/machine.json" in status
    assert json.loads(status["/machine.json"][0]) == machine_description()
    assert set(watch) == {"/watch", "/watch.js", "/watch.css", "/theme.css"}
    assert watch["/watch"][1].startswith("text/html")
    assert not any(path.startswith("/watch") for path in status)
    assert "__init__.py" not in files
    # The pages fetch nothing from elsewhere at run time.
    for body, _ in [*status.values(), *watch.values()]:
        text = body.decode(errors="replace")
        assert "cdn." not in text
        assert '<script src="http' not in text


def test_thewatch_status_is_json_even_after_rejections() -> None:
    """Rejection counts keyed by (transport, code) become "transport/code" keys."""
    reg = PeerRegistry(PeerPolicy(token="a-pairing-token"))
    reg.admit(
        "ws:1", "w1", WatchTransport.WEBSOCKET, Role.PILOT, 0.0, token="a-pairing-token"
    )
    for i in range(5):  # below the error limit: the peer stays
        reg.reject(
            "ws:1",
            WatchTransport.WEBSOCKET,
            PacketError(PacketErrorCode.SCHEMA, "x"),
            i * 0.1,
        )
    streams = StreamMonitor()
    streams.control(PeerJoined("ws:1", "w1", "websocket", Role.PILOT, 0.0))
    streams.control(AppNotice("app:x", "", "not_allowed", "add x", 0.5))
    plain = watch_status(reg.status(), streams)
    json.dumps(plain, allow_nan=False)
    assert plain["rejected"] == {"websocket/schema": 5}
    assert plain["peers"][0]["role"] == "pilot"
    assert plain["streams"][0]["via"] == "websocket"
    assert plain["streams"][0]["rate_hz"] is None  # not measured yet
    assert plain["notices"][0]["text"] == "add x"
    for i in range(40):  # many peers come and go: only the latest events are pushed
        reg.admit(
            f"ws:{i + 2}",
            f"w{i}",
            WatchTransport.WEBSOCKET,
            Role.OBSERVER,
            1.0,
            token="a-pairing-token",
        )
        reg.leave(f"ws:{i + 2}", 1.0, "closed")
    assert len(watch_status(reg.status(), streams)["events"]) == 20
