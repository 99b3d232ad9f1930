"""Vehicle trouble comes back as events: refusals, silence, lost links, bad keys.

Each test runs its own peer process (see ``peer.py``) over a real socket,
against every backend and autopilot flavour unless the behaviour is
specific to one.
"""

from __future__ import annotations

import math
import socket
import time

import pytest

from tests.adapters.vehicle.harness import (
    FLAVOURS,
    PEER_HEARTBEAT_HZ,
    Flavour,
    Rig,
    eventually,
    open_rig,
)
from tests.adapters.vehicle.peerproc import (
    SETPOINT_WIRE,
    Frame,
    commands,
    same_param,
)
from wristlinkd.adapters.vehicle.base import (
    Autopilot,
    VehicleLinkSettings,
    VehicleUnavailable,
)
from wristlinkd.adapters.vehicle.mavlink import TELEMETRY_RATES_HZ, MavlinkLink
from wristlinkd.core.effects import SetpointFlu, Takeoff
from wristlinkd.core.endpoints import parse_endpoint
from wristlinkd.core.events import (
    CommandRejected,
    TakeoffCompleted,
    TakeoffFailed,
    VehicleLinkLost,
    VehicleLinkRestored,
)

#: The MAVLink backend with ArduPilot: the flavour for signing tests (the
#: MAVSDK backend refuses a signing key; PX4 SITL does not sign).
MAVLINK_ARDUPILOT = Flavour("mavlink", "ardupilot")


@pytest.fixture(params=FLAVOURS, ids=lambda f: f.id)
def flavour(request: pytest.FixtureRequest) -> Flavour:
    """Each backend with each autopilot."""
    value: Flavour = request.param
    return value


async def take_off(rig: Rig, height_m: float) -> TakeoffCompleted:
    """Take off once ready; return the completion (fail the test otherwise)."""
    await rig.events.until(lambda: rig.link.telemetry.ready)
    mark = rig.events.mark()
    rig.link.command(Takeoff(height_m))
    event = await rig.events.wait_for(TakeoffCompleted, TakeoffFailed, after=mark)
    assert isinstance(event, TakeoffCompleted), event
    return event


async def failed_takeoff(rig: Rig) -> TakeoffFailed:
    """Ask for a take-off that must fail; return the failure."""
    mark = rig.events.mark()
    rig.link.command(Takeoff(3.0))
    event = await rig.events.wait_for(TakeoffFailed, TakeoffCompleted, after=mark)
    assert isinstance(event, TakeoffFailed), event
    return event


async def test_refusals_come_back_with_their_reasons(flavour: Flavour) -> None:
    """Not ready, denied, never acknowledged: each a TakeoffFailed with why."""
    async with open_rig(flavour, peer_options=("--ready-after-s", "600")) as rig:
        await rig.events.until(lambda: rig.link.telemetry.mode != "")
        t = rig.link.telemetry
        unready = (
            "waiting for pre-arm checks" if flavour.px4 else "waiting for position"
        )
        assert (t.ready, t.ready_reason) == (False, unready)
        assert (await failed_takeoff(rig)).reason == f"vehicle not ready: {unready}"
        assert not commands(await rig.peer.frames(), 400)  # nothing was tried

        await rig.peer.request(op="set", ready=True, deny={"400": 4})
        await rig.events.until(lambda: rig.link.telemetry.ready)
        assert (await failed_takeoff(rig)).reason.startswith("arm: failed")

        before = len(commands(await rig.peer.frames(), 400))
        await rig.peer.request(op="set", deny={}, drop=[176, 400])
        event = await failed_takeoff(rig)
        assert rig.link.status.counters.last_result == event.reason
        sent = commands(await rig.peer.frames(), 400)[before:]  # GUIDED was set
        for c in sent[1:]:
            assert all(
                same_param(a, b) for a, b in zip(c.params, sent[0].params, strict=True)
            )
        if flavour.backend == "mavsdk":  # MAVSDK's own retransmissions
            assert event.reason == "arm: no COMMAND_ACK (timed out)"
            assert len(sent) >= 2
        else:
            assert event.reason == "arm: no COMMAND_ACK after 3 attempts"
            assert [c.confirmation for c in sent] == [0, 1, 2]  # retries counted
        assert not (await rig.peer.state())["armed"]


async def test_silent_stop_guard_then_link_loss_and_reconnect(
    flavour: Flavour,
) -> None:
    """An echo of zero while we command motion is reported; a dead peer too."""
    async with open_rig(flavour) as rig:
        await take_off(rig, 3.0)
        await rig.peer.request(op="set", ignore_setpoints=True)
        mark = rig.events.mark()
        rig.streamer.setpoint = SetpointFlu(forward_m_s=1.5)
        rejected = await rig.events.wait_for(CommandRejected, after=mark)
        assert rejected.command == "setpoint"
        assert "not following the velocity setpoints" in rejected.reason
        assert rig.link.status.counters.setpoint_ignored
        await rig.peer.request(op="set", ignore_setpoints=False)
        await rig.events.until(lambda: not rig.link.status.counters.setpoint_ignored)
        rig.streamer.setpoint = SetpointFlu()

        mark = rig.events.mark()
        killed = time.monotonic()
        await rig.peer.kill()
        lost = await rig.events.wait_for(VehicleLinkLost, after=mark)
        # Heartbeats were 0.2 s apart: noticed within the timeout after the last.
        assert rig.events.time_of(lost) - killed < rig.settings.heartbeat_timeout_s + 1
        t = rig.link.telemetry
        assert (t.link_ok, t.ready, t.ready_reason) == (
            False,
            False,
            "vehicle link lost",
        )

        await rig.peer.start()  # a new autopilot process on the same port
        await rig.events.wait_for(VehicleLinkRestored, after=mark)
        assert rig.link.telemetry.link_ok

        async def asked_again() -> bool:
            state = await rig.peer.state()
            return {int(k) for k in state["intervals"]} >= set(TELEMETRY_RATES_HZ)

        await eventually(asked_again)
        await rig.events.until(lambda: rig.link.telemetry.ready)


async def test_telemetry_keeps_the_link_while_heartbeats_lag(flavour: Flavour) -> None:
    """Heartbeats far apart while telemetry streams (a lossy radio, a loaded PX4):
    no link loss; then nothing at all: lost, and only a heartbeat restores it."""
    async with open_rig(flavour) as rig:
        timeout = rig.settings.heartbeat_timeout_s
        mark = rig.events.mark()
        await rig.peer.request(op="set", heartbeat_hz=1.0 / (3 * timeout))
        await rig.idle(4 * timeout)
        assert rig.events.of(VehicleLinkLost, after=mark) == []
        assert rig.link.telemetry.link_ok
        silent = time.monotonic()
        await rig.peer.request(op="set", heartbeats=False)
        lost = await rig.events.wait_for(VehicleLinkLost, after=mark)
        assert timeout - 0.2 < rig.events.time_of(lost) - silent < timeout + 1.0
        await rig.peer.request(
            op="set", heartbeats=True, heartbeat_hz=float(PEER_HEARTBEAT_HZ)
        )
        await rig.events.wait_for(VehicleLinkRestored, after=mark)
        assert rig.link.telemetry.link_ok


def setpoints(frames: list[Frame]) -> list[tuple[float, float, float, float]]:
    """Return (vx, vy, vz, yaw_rate) of every SET_POSITION_TARGET_LOCAL_NED."""
    out = []
    for f in frames:
        if f.msg_id == 84:
            fields = SETPOINT_WIRE.unpack(f.padded(SETPOINT_WIRE.size))
            out.append((fields[4], fields[5], fields[6], fields[11]))
    return out


def _key(byte: int) -> bytes:
    return bytes([byte] * 32)


async def test_signed_link_signs_everything() -> None:
    """Same key on both ends: every frame we send is signed and accepted."""
    key = _key(7)
    async with open_rig(
        MAVLINK_ARDUPILOT, peer_options=("--sign-key", key.hex()), signing_key=key
    ) as rig:
        await take_off(rig, 3.0)
        assert rig.link.status.signing == "on"
        reply = await rig.peer.request(op="dump")
        frames = await rig.peer.frames()
    assert reply["rejected"] == 0
    assert frames
    assert all(f.signed for f in frames)


async def test_signing_autopilot_ignores_unsigned_commands() -> None:
    """A signing autopilot drops our unsigned commands: the failure says why."""
    async with open_rig(
        MAVLINK_ARDUPILOT, peer_options=("--sign-key", _key(9).hex())
    ) as rig:
        await rig.events.until(lambda: rig.link.telemetry.ready)
        assert rig.link.status.signing == "vehicle signs, we do not"
        event = await failed_takeoff(rig)
        assert "set vehicle.signing_key_file" in event.reason
        assert (await rig.peer.request(op="dump"))["rejected"] > 0


async def test_wrong_signing_key_fails_the_connection() -> None:
    """Frames signed with another key: startup fails, naming the key file."""
    async with open_rig(
        MAVLINK_ARDUPILOT,
        peer_options=("--sign-key", _key(1).hex()),
        signing_key=_key(2),
        connect=False,
    ) as rig:
        with pytest.raises(
            VehicleUnavailable, match=r"signing_key_file does not match"
        ):
            await rig.link.wait_heartbeat(1.5)
        assert rig.link.status.counters.bad_frames > 0


async def test_wrong_autopilot_fails_the_connection(flavour: Flavour) -> None:
    """A PX4 where ArduPilot is configured, or the reverse, fails at once."""
    peer = Flavour(flavour.backend, "ardupilot" if flavour.px4 else "px4")
    async with open_rig(peer, connect=False, link_autopilot=flavour.autopilot) as rig:
        started = time.monotonic()
        with pytest.raises(VehicleUnavailable, match=r"fix vehicle\.autopilot"):
            await rig.link.wait_heartbeat(30.0)
        assert time.monotonic() - started < 10.0  # not the full timeout


async def test_no_vehicle_fails_with_a_reason() -> None:
    """Nothing listening: startup fails saying the connection was refused."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    link = MavlinkLink(
        VehicleLinkSettings(
            Autopilot.ARDUPILOT, parse_endpoint(f"tcpout://127.0.0.1:{port}")
        )
    )
    await link.start()
    try:
        with pytest.raises(VehicleUnavailable, match=r"could not connect"):
            await link.wait_heartbeat(0.5)
    finally:
        await link.close()


@pytest.mark.parametrize(
    "flavour", [MAVLINK_ARDUPILOT, Flavour("mavsdk", "px4")], ids=lambda f: f.id
)
async def test_a_non_finite_setpoint_goes_out_as_all_zeros(
    flavour: Flavour, caplog: pytest.LogCaptureFixture
) -> None:
    """One NaN component: all four go out zero (not the finite rest), counted,
    and the log says what was sent."""
    async with open_rig(flavour, stream=False) as rig:
        bad = SetpointFlu(1.5, math.nan, 0.5, 0.3)

        async def arrived() -> bool:
            rig.link.stream(bad)  # until the backend has a vehicle to send to
            return bool(setpoints(await rig.peer.frames()))

        await eventually(arrived)
        vx, vy, vz, yaw_rate = setpoints(await rig.peer.frames())[-1]
        assert (vx, vy, vz, yaw_rate) == (0.0, 0.0, 0.0, 0.0)
        assert rig.link.status.counters.invalid_setpoints >= 1
        assert "sent all zeros" in caplog.text


@pytest.mark.parametrize(
    ("flavour", "other_mode", "then_mode"),
    [
        (MAVLINK_ARDUPILOT, 5, 9),
        (Flavour("mavlink", "px4"), 196608, 100925440),
    ],
    ids=["ardupilot-loiter-land", "px4-posctl-land"],
)
async def test_a_mode_change_by_someone_else_is_reported(
    flavour: Flavour, other_mode: int, then_mode: int
) -> None:
    """RC or a ground station switches the vehicle out of GUIDED / OFFBOARD while
    we stream: the link says the setpoints are no longer followed; every later
    change while out of our hands too (PX4's failsafes hold, then land)."""
    async with open_rig(flavour) as rig:
        await take_off(rig, 3.0)
        rig.streamer.setpoint = SetpointFlu(forward_m_s=1.0)
        await rig.idle(0.3)
        mark = rig.events.mark()
        await rig.peer.request(op="set", mode=other_mode)
        rejected = await rig.events.wait_for(CommandRejected, after=mark)
        assert rejected.command == "setpoint"
        assert "left" in rejected.reason
        taken = rig.link.telemetry.mode
        assert taken in rejected.reason
        mark = rig.events.mark()
        await rig.peer.request(op="set", mode=then_mode)
        again = await rig.events.wait_for(CommandRejected, after=mark)
        assert again.command == "setpoint"
        landing = rig.link.telemetry.mode
        assert f"switched from {taken} to {landing}" in again.reason
