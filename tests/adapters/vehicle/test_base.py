"""The shared pieces: frame conversion, settings, signing keys, the event channel."""

from __future__ import annotations

import asyncio
import math
from pathlib import Path

import pytest

from tests.conftest import WAIT_S
from wristlinkd.adapters.vehicle.base import (
    Autopilot,
    EventChannel,
    Loiter,
    SigningKeyError,
    VehicleLinkSettings,
    command_name,
    failure_event,
    flu_to_body_ned,
    read_signing_key,
)
from wristlinkd.core.effects import Flip, Hold, Land, SetpointFlu, Takeoff
from wristlinkd.core.endpoints import parse_endpoint
from wristlinkd.core.events import (
    CommandRejected,
    FlipFailed,
    LandingCompleted,
    LandingFailed,
    TakeoffFailed,
    TelemetryUpdated,
    VehicleEvent,
)
from wristlinkd.core.machine_types import FlipDirection
from wristlinkd.core.telemetry import VehicleTelemetry
from wristlinkd.operations.modes import (
    PX4_AUTO_LAND,
    PX4_AUTO_LOITER,
    PX4_AUTO_TAKEOFF,
    PX4_OFFBOARD,
    mode_name,
    px4_custom_mode,
)

ENDPOINT = parse_endpoint("udpin://127.0.0.1:0")


def test_flu_becomes_body_ned() -> None:
    """Forward stays, left becomes -y (right), up becomes -z, CCW yaw rate flips."""
    assert flu_to_body_ned(SetpointFlu(1.0, 2.0, 3.0, 0.5)) == (1.0, -2.0, -3.0, -0.5)
    assert flu_to_body_ned(SetpointFlu()) == (0.0, -0.0, -0.0, -0.0)


def test_non_finite_components_become_zero() -> None:
    """NaN and infinity never reach the wire; nor does the finite rest with them."""
    out = flu_to_body_ned(SetpointFlu(math.nan, math.inf, -math.inf, math.nan))
    assert all(v == 0.0 for v in out)
    assert flu_to_body_ned(SetpointFlu(1.5, math.nan, 0.5, 0.3)) == (0, 0, 0, 0)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("heartbeat_timeout_s", 0.0),
        ("command_timeout_s", math.nan),
        ("command_attempts", 0),
        ("gcs_system_id", 0),
        ("signing_key", b"short"),
    ],
)
def test_settings_reject_nonsense(field: str, value: object) -> None:
    """Settings validate their values when built."""
    with pytest.raises(ValueError, match=field.split("_")[0]):
        VehicleLinkSettings(Autopilot.PX4, ENDPOINT, **{field: value})  # type: ignore[arg-type]


def test_signing_key_raw_or_hex(tmp_path: Path) -> None:
    """A key file holds 32 raw bytes, or 64 hex digits (whitespace allowed)."""
    raw = tmp_path / "raw.key"
    raw.write_bytes(bytes(range(32)))
    assert read_signing_key(raw) == bytes(range(32))
    hexed = tmp_path / "hex.key"
    hexed.write_text(bytes(range(32)).hex().upper() + "\n")
    assert read_signing_key(hexed) == bytes(range(32))


def test_signing_key_errors_say_what_is_wrong(tmp_path: Path) -> None:
    """A missing or malformed key file is a clear error."""
    with pytest.raises(SigningKeyError, match="cannot read"):
        read_signing_key(tmp_path / "absent.key")
    short = tmp_path / "short.key"
    short.write_bytes(b"0123")
    with pytest.raises(SigningKeyError, match="32 raw bytes or 64 hex digits"):
        read_signing_key(short)


def test_commands_have_names_and_failure_events() -> None:
    """Each command names itself; failures map onto the core's events."""
    left = FlipDirection.LEFT
    assert command_name(Takeoff(2.5)) == "takeoff to 2.5 m"
    assert failure_event(Takeoff(2.5), "why") == TakeoffFailed("why")
    assert failure_event(Flip(left), "why") == FlipFailed(left, "why")
    assert failure_event(Land(), "why") == LandingFailed("why")
    assert failure_event(Hold(), "why") == CommandRejected("hold", "why")
    assert failure_event(Loiter(), "why") == CommandRejected("loiter", "why")


def test_px4_custom_modes_match_the_sitl() -> None:
    """PX4's custom_mode packing gives the values FIRMWARE-NOTES measured."""
    assert PX4_OFFBOARD.custom_mode == 393216
    assert PX4_AUTO_TAKEOFF.custom_mode == 33816576
    assert PX4_AUTO_LOITER.custom_mode == 50593792
    assert PX4_AUTO_LAND.custom_mode == 100925440
    assert px4_custom_mode(3) == 196608
    assert mode_name(Autopilot.PX4, 196608) == "POSCTL"
    assert mode_name(Autopilot.PX4, PX4_AUTO_LOITER.custom_mode) == "AUTO.LOITER"
    assert PX4_AUTO_LAND.params == (1.0, 4, 6)


def test_copter_mode_names() -> None:
    """ArduCopter's custom_mode is its mode number; unknown ones stay readable."""
    assert mode_name(Autopilot.ARDUPILOT, 4) == "GUIDED"
    assert mode_name(Autopilot.ARDUPILOT, 14) == "FLIP"
    assert mode_name(Autopilot.ARDUPILOT, 77) == "MODE_77"
    assert mode_name(Autopilot.PX4, 77) == "MODE_77"


class FakeClock:
    """A clock a test moves by hand."""

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


async def drain(channel: EventChannel) -> list[VehicleEvent]:
    """Return what is queued now."""
    out = []
    while (event := channel.get_nowait()) is not None:
        out.append(event)
    return out


async def test_event_channel_coalesces_telemetry_and_keeps_the_rest() -> None:
    """Command events all arrive in order; telemetry is the newest, rate-bound."""
    clock = FakeClock()
    channel = EventChannel(rate_hz=10.0, clock=clock)
    built: list[float] = []

    def snap(height: float) -> VehicleTelemetry:
        built.append(height)
        return VehicleTelemetry(height_m=height)

    channel.publish_telemetry(lambda: snap(1.0), urgent=False)  # first: at once
    channel.publish_telemetry(lambda: snap(2.0), urgent=False)  # too soon
    channel.publish_telemetry(lambda: snap(3.0), urgent=False)  # replaces it
    channel.put(LandingCompleted())  # the pending snapshot goes out first
    clock.now += 0.01
    channel.publish_telemetry(lambda: snap(4.0), urgent=True)  # a state change
    assert await drain(channel) == [
        TelemetryUpdated(VehicleTelemetry(height_m=1.0)),
        TelemetryUpdated(VehicleTelemetry(height_m=3.0)),
        LandingCompleted(),
        TelemetryUpdated(VehicleTelemetry(height_m=4.0)),
    ]
    assert built == [1.0, 3.0, 4.0]  # a replaced snapshot is never built


async def test_event_channel_flushes_late_telemetry_and_ends_on_close() -> None:
    """A held-back snapshot goes out when the rate allows; close ends the loop."""
    channel = EventChannel(rate_hz=50.0, clock=asyncio.get_running_loop().time)
    channel.publish_telemetry(VehicleTelemetry, urgent=False)
    channel.publish_telemetry(lambda: VehicleTelemetry(armed=True), urgent=False)
    seen: list[VehicleEvent] = []

    async def consume() -> None:
        async for event in channel:
            seen.append(event)
            if len(seen) == 2:
                channel.close()

    async with asyncio.timeout(WAIT_S):
        await consume()
    assert seen == [
        TelemetryUpdated(VehicleTelemetry()),
        TelemetryUpdated(VehicleTelemetry(armed=True)),
    ]
