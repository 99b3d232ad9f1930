"""The VehicleLink contract against the built-in simulator (ArduPilot and PX4).

The simulator (``wristlinkd sim``, its own process, 8x real time) flies a
quadrotor and behaves as FIRMWARE-NOTES.md measured the SITLs; each backend
takes off, flies in the body frame, flips (ArduPilot) or is refused (PX4),
survives the simulator's crash and restart, and lands.
"""

from __future__ import annotations

import math
import time

import pytest

from tests.adapters.vehicle.harness import (
    SIM_FLAVOURS,
    Flavour,
    Rig,
    eventually,
    open_rig,
)
from wristlinkd.core.effects import Flip, Land, SetpointFlu, Takeoff
from wristlinkd.core.events import (
    CommandRejected,
    FlipCompleted,
    FlipFailed,
    LandingCompleted,
    TakeoffCompleted,
    TakeoffFailed,
    VehicleLinkLost,
    VehicleLinkRestored,
)
from wristlinkd.core.machine_types import FlipDirection


@pytest.fixture(params=SIM_FLAVOURS, ids=lambda f: f.id)
def flavour(request: pytest.FixtureRequest) -> Flavour:
    """Each backend with each autopilot, against the simulator."""
    value: Flavour = request.param
    return value


async def ask(rig: Rig, command: object, *done: type[object]) -> object:
    """Run a command; return the first of the ``done`` events it produced."""
    mark = rig.events.mark()
    rig.link.command(command)  # type: ignore[arg-type]
    return await rig.events.wait_for(*done, after=mark)


async def test_flight_against_the_simulator(flavour: Flavour) -> None:
    """Take off, fly forward-left, turn, flip (or be refused), land."""
    async with open_rig(flavour, flips_enabled=True) as rig:
        await rig.events.until(lambda: rig.link.telemetry.ready)
        done = await ask(rig, Takeoff(7.0), TakeoffCompleted, TakeoffFailed)
        assert isinstance(done, TakeoffCompleted), done
        state = await rig.peer.status()
        assert state["height_m"] >= 6.3
        assert state["mode"] == ("OFFBOARD" if flavour.px4 else "GUIDED")

        rig.streamer.setpoint = SetpointFlu(forward_m_s=1.5, left_m_s=1.0)
        start = await rig.peer.status()

        async def moved() -> bool:
            now = await rig.peer.status()
            north: float = now["north_m"] - start["north_m"]
            west: float = start["east_m"] - now["east_m"]
            return north > 1.0 and west > 0.5

        await eventually(moved)
        rig.streamer.setpoint = SetpointFlu(yaw_rate_rad_s=0.4)

        async def turned_left() -> bool:
            yaw: float = (await rig.peer.status())["yaw_rad"]
            return math.remainder(yaw - start["yaw_rad"], math.tau) < -0.3

        await eventually(turned_left)
        rig.streamer.setpoint = SetpointFlu()

        before = await rig.peer.status()
        flip = await ask(rig, Flip(FlipDirection.LEFT), FlipCompleted, FlipFailed)
        after = await rig.peer.status()
        if flavour.px4:
            assert flip == FlipFailed(FlipDirection.LEFT, "PX4 has no flip mode")
            assert after["mode"] == "OFFBOARD"
            assert after["height_m"] == pytest.approx(before["height_m"], abs=1.0)
        else:
            assert flip == FlipCompleted(FlipDirection.LEFT)
            assert after["mode"] == "GUIDED"
            assert after["height_m"] < before["height_m"] - 2.0  # ~3.9 m lost

        landed = await ask(rig, Land(), LandingCompleted, CommandRejected)
        assert landed == LandingCompleted()
        state = await rig.peer.status()
        assert not state["armed"]
        assert state["height_m"] < 0.2


async def test_simulator_crash_restart_and_refusal(flavour: Flavour) -> None:
    """A killed simulator is a lost link; its restart is picked up; it refuses."""
    async with open_rig(flavour) as rig:
        await rig.events.until(lambda: rig.link.telemetry.ready)
        mark = rig.events.mark()
        killed = time.monotonic()
        await rig.peer.kill()
        lost = await rig.events.wait_for(VehicleLinkLost, after=mark)
        assert rig.events.time_of(lost) - killed < rig.settings.heartbeat_timeout_s + 1
        assert not rig.link.telemetry.link_ok
        await rig.peer.start()
        await rig.events.wait_for(VehicleLinkRestored, after=mark)
        # Readiness comes from the new process's reports, not the old ones.
        await rig.events.until(lambda: rig.link.telemetry.ready)
        await rig.peer.control("deny-next 4")
        failed = await ask(rig, Takeoff(3.0), TakeoffFailed, TakeoffCompleted)
        assert isinstance(failed, TakeoffFailed), failed
        assert ": failed" in failed.reason or ": denied" in failed.reason
        assert not (await rig.peer.status())["armed"]
