"""bench latency --profile: py-spy stacks go to the stage of our innermost frame."""

from __future__ import annotations

import pytest

from wristlinkd.bench.stages import EPOLL, breakdown, classify

ROOT = (
    "<module> (wristlinkd/__main__.py:5);main (wristlinkd/cli.py:65);"
    "BaseEventLoop._run_once (asyncio/base_events.py:1922);"
    "Handle._run (asyncio/events.py:80)"
)


@pytest.mark.parametrize(
    ("leaf", "stage"),
    [
        (
            "Connection.data_received (websockets/asyncio/connection.py:1090);"
            "Protocol.parse (websockets/protocol.py:564)",
            "websocket frames",
        ),
        (
            "Connection.data_received (websockets/asyncio/connection.py:1090);"
            "WatchWebSocketServer._take (wristlinkd/adapters/watch_ws.py:500);"
            "decode_packet (wristlinkd/core/protocol/codec.py:120);"
            "TypeAdapter.validate_json (pydantic/type_adapter.py:1)",
            "decode and validate",
        ),
        (
            "ControlLoop._run_step (wristlinkd/daemon/loop.py:230);"
            "LinkEngine.stream (wristlinkd/adapters/vehicle/engine.py:330);"
            "StreamWriter.write (asyncio/streams.py:300)",
            "setpoint out (MAVLink encode, send, flight log)",
        ),
        (
            "_Stream._pump (wristlinkd/adapters/vehicle/transport.py:229);"
            "MAVLink.parse_buffer (pymavlink/dialects/v20/ardupilotmega.py:1)",
            "vehicle in (MAVLink parse, telemetry)",
        ),
        (
            "ControlLoop._run_step (wristlinkd/daemon/loop.py:230);"
            "TemplateRecogniser.push (wristlinkd/core/matcher.py:420)",
            "recognition",
        ),
        ("EpollSelector.select (selectors.py:468)", EPOLL),
        (
            "BaseEventLoop.call_soon (asyncio/base_events.py:751)",
            "event loop (asyncio)",
        ),
    ],
)
def test_a_stack_goes_to_its_stage(leaf: str, stage: str) -> None:
    """Libraries count for the wristlinkd code that called them."""
    assert classify(f"{ROOT};{leaf}") == stage


def test_breakdown_spreads_the_cpu_and_leaves_out_epoll() -> None:
    """Shares of non-epoll samples times the CPU per sample; epoll's share apart."""
    lines = [
        f"{ROOT};EpollSelector.select (selectors.py:468) 50",
        f"{ROOT};ControlLoop.tick (wristlinkd/daemon/loop.py:240) 30",
        f"{ROOT};Protocol.parse (websockets/protocol.py:564) 10",
        f"{ROOT};WatchFusion.update (wristlinkd/core/fusion.py:180) 10",
        "garbage",
    ]
    result = breakdown(lines, 100.0)
    assert result == {
        "stages_us_per_sample": {
            "websocket frames": 20.0,
            "fusion": 20.0,
            "control loop": 60.0,
        },
        "profile_samples": 100,
        "epoll_share": 0.5,
    }
