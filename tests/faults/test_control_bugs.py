"""A bug in the control tick: the runner holds and keeps streaming safe setpoints.

The daemon runs in this process (:class:`~wristlinkd.scenario.daemons.
InProcessDaemon`) with a runner whose control law, recogniser or machine has
a bug in it that this module's :class:`~wristlinkd.scenario.bugs.Bugs`
switches (``DaemonOptions.runner_factory``); everything else is real: the
simulator process, sockets, the flight log.
"""

from __future__ import annotations

import itertools
from collections.abc import AsyncIterator
from pathlib import Path

import pytest
import pytest_asyncio

from wristlinkd.scenario.bugs import Bug, Bugs
from wristlinkd.scenario.flightlog import read_setpoints
from wristlinkd.scenario.flights import (
    fly_until_the_control_task_dies,
    fly_with_a_bug,
    to_teleoperation,
)
from wristlinkd.scenario.pilot import ScriptedPilot
from wristlinkd.scenario.rig import Rig, RigSettings

pytestmark = [pytest.mark.slow, pytest.mark.asyncio(loop_scope="module")]


@pytest.fixture(scope="module")
def bugs() -> Bugs:
    """The switches of the rig's buggy runner (all off between tests)."""
    return Bugs()


@pytest_asyncio.fixture(scope="module", loop_scope="module")
async def rig(
    tmp_path_factory: pytest.TempPathFactory, bugs: Bugs
) -> AsyncIterator[Rig]:
    """A flying rig whose daemon runs here, with the buggy runner."""
    directory: Path = tmp_path_factory.mktemp("bug-rig")
    settings = RigSettings(
        runner_factory=bugs.runner_factory(),
        sections={"safety": {"land_after_s": 30.0}},
    )
    async with Rig(directory, settings) as r:
        yield r


def assert_safe_stream(rig: Rig, since: float) -> None:
    """After ``since``: setpoints kept streaming, and every one of them is zero."""
    after = [s for s in read_setpoints(rig.tlog_directory) if s.wall_s > since + 0.1]
    assert len(after) > 20, "setpoints stopped"
    gaps = [b.wall_s - a.wall_s for a, b in itertools.pairwise(after)]
    assert max(gaps) < 0.5, f"the stream paused {max(gaps):.2f} s"
    assert all(s.is_zero for s in after), "motion after the fault"


async def test_a_bug_in_the_control_law(
    rig: Rig, pilot: ScriptedPilot, bugs: Bugs
) -> None:
    """The law raises: one ERROR with its traceback, hold, zero setpoints stream on."""
    errors = len(rig.d.error_lines)
    since = await fly_with_a_bug(rig, pilot, bugs, Bug.LAW)
    assert_safe_stream(rig, since)
    s = await rig.status()
    assert s["state"] == "hovering"
    assert s["failsafe"]
    new = rig.d.error_lines[errors:]
    assert len(new) == 1, new
    assert "internal error in the control tick" in new[0]
    assert any(h.kind == "alarm" for at, h in pilot.haptics() if at > pilot.clock() - 5)
    await to_teleoperation(pilot, rig.status)  # re-engaging clears the latch
    assert not (await rig.status())["failsafe"]


async def test_a_recogniser_failing_on_every_sample(
    rig: Rig, pilot: ScriptedPilot, bugs: Bugs
) -> None:
    """100 samples, 100 faults: one traceback, alarms at their period, safe stream."""
    errors = len(rig.d.error_lines)
    faults = (await rig.status())["counters"]["faults"]
    since = await fly_with_a_bug(rig, pilot, bugs, Bug.RECOGNISER)
    assert_safe_stream(rig, since)
    s = await rig.status()
    assert s["counters"]["faults"] - faults > 50
    assert len(rig.d.error_lines) - errors == 1, rig.d.error_lines[errors:]
    recent = [h for at, h in pilot.haptics() if at > pilot.clock() - 4.5]
    assert 1 <= sum(h.kind == "alarm" for h in recent) <= 4  # 1 s alarm period
    await to_teleoperation(pilot, rig.status)


async def test_a_fusion_yielding_nan_fails_closed(
    rig: Rig, pilot: ScriptedPilot, bugs: Bugs
) -> None:
    """NaN angles reach the runner for 2 s: zero setpoints stream on, the pilot
    feels the alarm and reads why, every one is counted, nothing is an ERROR."""
    errors = len(rig.d.error_lines)
    bad = (await rig.status())["counters"]["non_finite_inputs"]
    since = await fly_with_a_bug(rig, pilot, bugs, Bug.NAN)
    assert_safe_stream(rig, since)
    s = await rig.status()
    assert s["state"] == "hovering"
    assert s["failsafe"]
    assert s["counters"]["non_finite_inputs"] - bad > 50
    assert rig.d.error_lines[errors:] == []
    assert any(h.kind == "alarm" for at, h in pilot.haptics() if at > pilot.clock() - 5)
    assert any("not finite" in m.message for m in pilot.states())
    await to_teleoperation(pilot, rig.status)  # re-engaging clears the latch
    assert not (await rig.status())["failsafe"]


async def test_a_bug_the_runner_cannot_catch(
    rig: Rig, pilot: ScriptedPilot, bugs: Bugs
) -> None:
    """The control task dies: the daemon zeroes and lands before it exits 70.

    (Runs last in the module: the daemon is gone after it.)
    """
    killed = await fly_until_the_control_task_dies(rig, pilot, bugs)
    assert await rig.d.stop() == 70
    assert any("internal error; stopping" in line for line in rig.d.error_lines)
    last = [s for s in read_setpoints(rig.tlog_directory) if s.wall_s > killed]
    assert last, "no setpoint after the bug"
    assert last[-1].is_zero, "the last setpoint still flew the vehicle"
    assert (await rig.sim_status())["mode"] == "LAND"
