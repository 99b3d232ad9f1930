"""Process faults: SIGKILL in flight under a systemd-style restart, SIGTERM mid-flip.

The daemon is a child process the rig supervises as systemd would
(``Restart=on-failure``, ``RestartSec=1s``); the simulator's own status is
the ground truth of what the vehicle did while nobody commanded it
(:mod:`wristlinkd.scenario.processfaults`).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from wristlinkd.scenario.processfaults import (
    FLIP_SECTIONS,
    kill_in_flight,
    stop_mid_flip,
)
from wristlinkd.scenario.rig import Rig, RigSettings

pytestmark = pytest.mark.slow


# PX4 too in ``wristlinkd bench faults`` (its figures are in the README); in
# CI its failsafe landing and re-arming are covered by the vehicle tests.
@pytest.mark.parametrize("autopilot", ["ardupilot"])
async def test_sigkill_in_flight_then_restart(autopilot: str, tmp_path: Path) -> None:
    """Killed while flying forward: the autopilot's failsafe stops it, the restarted
    daemon adopts the flying vehicle (Hovering, zero setpoints), Circle flies again.
    """
    settings = RigSettings(
        autopilot=autopilot,
        restart=True,
        fixed_ports=True,
        sections={"safety": {"land_after_s": 60.0}},
    )
    async with Rig(tmp_path, settings) as rig, rig.pilot() as pilot:
        r = await kill_in_flight(rig, pilot)
    assert r.exits == [-9], r
    assert r.speed_at_kill_m_s > 0.5, r  # it was flying forward
    assert r.braked_s is not None, r  # the autopilot stopped it by itself
    if autopilot == "px4":
        assert "POSCTL" in r.modes, r  # COM_OF_LOSS_T failsafe, then it descends
        if r.state_after == "autonomous":  # landed before the restart (2x time)
            assert not r.track[-1].armed, r
        else:  # still in the air: adopted
            assert r.told == "vehicle already flying: holding", r
    else:
        assert r.modes == ["GUIDED"], r  # GUID_TIMEOUT: brakes, holds in GUIDED
        assert r.state_after == "hovering", r
        assert r.told == "vehicle already flying: holding", r
    assert r.error == "", r
    assert rig.d.error_lines == [], rig.d.tail()


async def test_sigterm_mid_flip(tmp_path: Path) -> None:
    """SIGTERM in the middle of a flip: the flip ends, the vehicle lands, exit 0."""
    settings = RigSettings(sections=FLIP_SECTIONS)
    async with Rig(tmp_path, settings) as rig, rig.pilot() as pilot:
        r = await stop_mid_flip(rig, pilot)
    assert r.mode_at_signal == "FLIP", r
    assert r.exit_code == 0, r
    assert r.landed, r  # not left in ALT_HOLD, sinking without a throttle
    assert r.modes.index("LAND") > r.modes.index("FLIP"), r
