"""Whatever bytes arrive, the receive path neither raises nor gives up."""

from __future__ import annotations

import asyncio

from hypothesis import HealthCheck, given, settings, strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mav

from wristlinkd.adapters.vehicle.base import Autopilot, VehicleLinkSettings
from wristlinkd.adapters.vehicle.mavlink import MavlinkLink
from wristlinkd.core.endpoints import parse_endpoint

VEHICLE = mav.MAVLink(None, srcSystem=1, srcComponent=1)


def frame(msg: object) -> bytes:
    """Return ``msg`` packed by the vehicle."""
    data: bytes = msg.pack(VEHICLE)  # type: ignore[attr-defined]
    return data


def link() -> MavlinkLink:
    """Return an unstarted link (receive needs no transport)."""
    return MavlinkLink(
        VehicleLinkSettings(Autopilot.ARDUPILOT, parse_endpoint("udpin://127.0.0.1:0")),
        clock=lambda: 0.0,
    )


HEARTBEAT = frame(VEHICLE.heartbeat_encode(2, 3, 129, 4, 4))
ODD_VALUES = [
    frame(VEHICLE.attitude_encode(0, 0, 0, float("nan"), 0, 0, 0)),
    frame(VEHICLE.local_position_ned_encode(0, float("inf"), 0, 0, 0, 0, 0)),
    frame(VEHICLE.statustext_encode(4, b"\xff\xfe not utf-8 \x00")),
    frame(VEHICLE.command_ack_encode(400, 255)),
    frame(VEHICLE.extended_sys_state_encode(0, 200)),
    frame(VEHICLE.sys_status_encode(0, 0, 0, 0, 0, -1, 127, 0, 0, 0, 0, 0, 0)),
    frame(VEHICLE.position_target_local_ned_encode(0, 99, 65535, *[float("nan")] * 11)),
]


@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    chunks=st.lists(
        st.one_of(st.binary(max_size=300), st.sampled_from([HEARTBEAT, *ODD_VALUES])),
        max_size=12,
    )
)
def test_receive_is_total(chunks: list[bytes]) -> None:
    """Random bytes, truncated frames and odd values never raise out of receive."""

    async def feed() -> None:
        vehicle = link()
        vehicle._first_heartbeat = asyncio.Event()  # as start() would
        for chunk in chunks:
            vehicle.receive(chunk)
            vehicle.receive(chunk[: len(chunk) // 2])
        _ = vehicle.telemetry
        _ = vehicle.status
        await vehicle.close()

    asyncio.run(feed())
