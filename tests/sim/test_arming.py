"""Arming and disarming: one mechanism, each firmware's checks, codes and answers.

ArduCopter refuses with result 4 (FAILED) and says why ("Arm: ..."), forces
arming with ArduPilot's 2989 and refuses a disarm in the air silently; PX4
refuses with 1 (TEMPORARILY_REJECTED) and "Arming denied: ...", forces arming
with MAVLink's 21196 and says "Disarming denied: not landed". Both force a
disarm in the air with 21196 (FIRMWARE-NOTES.md, ArduPilot's
GCS_MAVLink_Copter.cpp, PX4's commander).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import pytest

from tests.sim.harness import M, Rig
from wristlinkd.sim import Autopilot

ARM = M.MAV_CMD_COMPONENT_ARM_DISARM
ACCEPTED = M.MAV_RESULT_ACCEPTED
UNSUPPORTED = M.MAV_RESULT_UNSUPPORTED


@dataclass(frozen=True)
class Firmware:
    """What one firmware answers (literal values from its source and SITL)."""

    flavour: Autopilot
    refused: int
    not_ready_text: str
    force_arm: float
    disarm_in_air_text: str | None


ARDUCOPTER = Firmware(
    Autopilot.ARDUPILOT,
    M.MAV_RESULT_FAILED,
    "Arm: Need Position Estimate",
    2989.0,
    None,
)
PX4 = Firmware(
    Autopilot.PX4,
    M.MAV_RESULT_TEMPORARILY_REJECTED,
    "Arming denied: resolve system health failures",
    21196.0,
    "Disarming denied: not landed",
)
FIRMWARES = pytest.mark.parametrize("fw", [ARDUCOPTER, PX4], ids=["ardupilot", "px4"])


def armed(rig: Rig) -> bool:
    """Return whether the autopilot is armed (read afresh each time)."""
    return rig.ap.armed


def flying(fw: Firmware) -> Rig:
    """Return the firmware armed and in the air after its own take-off."""
    rig = Rig.make(fw.flavour)
    rig.run(1.0)
    if fw.flavour is Autopilot.ARDUPILOT:
        assert rig.set_mode(1, 4) == ACCEPTED  # GUIDED
        assert rig.command(ARM, 1) == ACCEPTED
        assert rig.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0) == ACCEPTED
    else:
        assert rig.command(ARM, 1) == ACCEPTED
        assert rig.command(M.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7) == ACCEPTED
    rig.run_until(lambda: not rig.ap.landed, 10.0)
    rig.run(1.0)
    return rig


@FIRMWARES
def test_arming_before_ready_is_refused_with_the_reason_unless_forced(
    fw: Firmware,
) -> None:
    """Not ready: the firmware's refusal and text; its force code arms anyway."""
    rig = Rig.make(fw.flavour, ready_delay_s=30.0)
    rig.run(1.0)
    since = len(rig.out)
    assert rig.command(ARM, 1) == fw.refused
    assert rig.texts(since) == [fw.not_ready_text]
    assert not armed(rig)
    assert rig.command(ARM, 1, fw.force_arm) == ACCEPTED
    assert armed(rig)
    assert rig.command(ARM, 1) == ACCEPTED  # already armed: accepted again
    assert rig.command(ARM, 0) == ACCEPTED  # on the ground: no force needed
    assert not armed(rig)
    assert rig.command(ARM, 0) == ACCEPTED  # already disarmed
    assert rig.command(ARM, 0.5) == UNSUPPORTED


@FIRMWARES
def test_disarming_in_the_air_is_refused_unless_forced_with_21196(
    fw: Firmware,
) -> None:
    """In the air: refused (with PX4's text, silently on ArduCopter); 21196 forces."""
    rig = flying(fw)
    since = len(rig.out)
    assert rig.command(ARM, 0) == fw.refused
    assert rig.texts(since) == (
        [] if fw.disarm_in_air_text is None else [fw.disarm_in_air_text]
    )
    assert armed(rig)
    assert rig.command(ARM, 0, 21196) == ACCEPTED
    assert not armed(rig)
