"""Daemon + simulator process + scripted watch: the paper's whole story."""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.support.daemon import TOKEN, daemon_config, start_daemon
from tests.support.sim import start_sim
from wristlinkd.learning.forearm import Person
from wristlinkd.scenario.motion import WatchMotion
from wristlinkd.scenario.pilot import ScriptedPilot
from wristlinkd.scenario.story import Story

STORY_VEHICLE = """
flips_enabled = true
flip_min_height_m = 6.0
takeoff_height_m = 2.5
"""
STORY_CONFIG = """
[safety]
# The story, not the watch timeout, is under test here (tests/faults measures
# the timeout); a loaded CI machine may stall the test process past 0.3 s.
watch_timeout_s = 1.0
[envelope]
min_height_m = 1.0
max_height_m = 9.0
[control]
climb_speed_m_s = 1.2
descent_speed_m_s = 1.0
"""


@pytest.mark.slow
@pytest.mark.timeout(300)
@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
async def test_the_papers_story(
    autopilot: str, tmp_path: Path, model_path: Path
) -> None:
    """Take off, teleoperate (forward, left, turn), fly up, flip, hover, land."""
    sim = await asyncio.to_thread(start_sim, autopilot, ready_delay_s=1.0, speedup=2.0)
    try:
        config = daemon_config(
            sim.client_url, autopilot, model_path, STORY_CONFIG, STORY_VEHICLE
        )
        daemon = await asyncio.to_thread(start_daemon, tmp_path, config)
        with daemon:

            async def status() -> dict[str, Any]:
                return await asyncio.to_thread(daemon.status)

            motion = WatchMotion(np.random.default_rng(7), Person())
            async with ScriptedPilot(daemon.ws_url, TOKEN, motion) as pilot:
                story = Story(
                    pilot,
                    status,
                    autopilot=autopilot,
                    takeoff_height_m=2.5,
                    max_height_m=9.0,
                    min_height_m=1.0,
                    flips=True,
                )
                result = await story.run()
            report = "\n".join(
                f"{s.t_s:6.1f} {'ok ' if s.ok else 'BAD'} {s.name}: {s.detail}"
                for s in result.steps
            )
            assert result.ok, report + "\n--- daemon log ---\n" + daemon.tail(60)
            assert daemon.stop() == 0
    finally:
        await asyncio.to_thread(sim.stop)
