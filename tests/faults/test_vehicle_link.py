"""Vehicle-link faults in flight: detected, told to the watch, recoverable.

One flying rig for the module (ArduPilot simulator, daemon process); the
simulator's control socket makes the autopilot go silent, refuse a
command, drop a fifth of the messages both ways, or reboot
(:mod:`wristlinkd.scenario.vehiclefaults`). After each, the scripted pilot
must fly again with gestures alone.
"""

from __future__ import annotations

from collections.abc import AsyncIterator
from pathlib import Path

import pytest
import pytest_asyncio

from tests.faults.conftest import DEADLINE_SLACK_S
from wristlinkd.scenario.pilot import ScriptedPilot
from wristlinkd.scenario.rig import Rig, RigSettings
from wristlinkd.scenario.vehiclefaults import vehicle_fault

pytestmark = [pytest.mark.slow, pytest.mark.asyncio(loop_scope="module")]

HEARTBEAT_TIMEOUT_S = 2.0


@pytest_asyncio.fixture(scope="module", loop_scope="module")
async def rig(tmp_path_factory: pytest.TempPathFactory) -> AsyncIterator[Rig]:
    """A flying ArduPilot rig."""
    directory: Path = tmp_path_factory.mktemp("vehicle-rig")
    settings = RigSettings(
        sections={
            "vehicle": {"heartbeat_timeout_s": HEARTBEAT_TIMEOUT_S},
            "safety": {"land_after_s": 30.0},
        }
    )
    async with Rig(directory, settings) as r:
        yield r
        assert r.d.error_lines == [], r.d.tail()


async def test_a_silent_autopilot(rig: Rig, pilot: ScriptedPilot) -> None:
    """3 s of silence: lost within heartbeat_timeout_s, alarm, hold, then back."""
    r = await vehicle_fault(rig, pilot, "silent", seconds=3.0)
    assert r.detected_s is not None, r
    assert r.detected_s <= HEARTBEAT_TIMEOUT_S + DEADLINE_SLACK_S, r
    assert r.alarm_s is not None, r
    assert r.restored_s is not None, r
    assert r.moving_while_lost == 0, r
    assert r.end_state == "hovering", r
    assert r.error == "", r  # Circle flies it again


async def test_a_refused_landing(rig: Rig, pilot: ScriptedPilot) -> None:
    """The autopilot refuses LAND: alarm, Hovering, and the pilot can go on."""
    r = await vehicle_fault(rig, pilot, "deny_land")
    assert any("landing failed" in m for m in r.messages), r
    assert r.alarm_s is not None, r
    assert r.end_state == "hovering", r
    assert r.error == "", r


async def test_a_fifth_of_the_messages_dropped(rig: Rig, pilot: ScriptedPilot) -> None:
    """20 % loss both ways for 4 s: the flight goes on (or holds and recovers)."""
    r = await vehicle_fault(rig, pilot, "drop", seconds=4.0, drop=0.2)
    assert r.moving_while_lost == 0, r
    assert r.end_state in ("teleoperated", "hovering"), r
    assert r.error == "", r


async def test_a_reboot_in_flight(rig: Rig, pilot: ScriptedPilot) -> None:
    """A power cycle: the vehicle is back on the ground; alarm; Up flies again."""
    r = await vehicle_fault(rig, pilot, "reboot")
    assert r.detected_s is not None, r
    assert r.alarm_s is not None, r
    assert r.end_state == "autonomous", r
    assert r.error == "", r  # Up takes off again, Circle teleoperates
