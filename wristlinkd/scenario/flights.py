"""Scripted flights on a rig: to Teleoperated, to Hovering, with a bug live.

Each brings the vehicle where a fault test or bench wants it with the
pilot's gestures only, reading the daemon's ``/status`` between attempts
(the vehicle may change its mind meanwhile). The bug flights switch a bug
of the rig's :class:`~wristlinkd.scenario.bugs.Bugs` (the rig was built
with its ``runner_factory``)::

    bugs = Bugs()
    async with Rig(tmp_path, RigSettings(runner_factory=bugs.runner_factory())) as rig:
        async with rig.pilot() as pilot:
            since = await fly_with_a_bug(rig, pilot, bugs, Bug.LAW)
        setpoints = read_setpoints(rig.tlog_directory)
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Awaitable, Callable
from typing import Any

from wristlinkd.scenario.bugs import Bug, Bugs
from wristlinkd.scenario.pilot import PilotError, ScriptedPilot
from wristlinkd.scenario.rig import Rig

__all__ = [
    "StatusFn",
    "fly_until_the_control_task_dies",
    "fly_with_a_bug",
    "to_hovering",
    "to_teleoperation",
]

StatusFn = Callable[[], Awaitable[dict[str, Any]]]


#: One attempt towards a goal, given a fresh status: ``""``, or why it waited.
Attempt = Callable[[dict[str, Any]], Awaitable[str]]


async def _retry(
    pilot: ScriptedPilot,
    status: StatusFn,
    reached: Callable[[dict[str, Any]], bool],
    attempt: Attempt,
    timeout_s: float,
) -> str | None:
    """Attempt until a fresh status has ``reached``; ``None``, or the last why not.

    The status is read again before every attempt, since the vehicle may
    change its mind meanwhile (a failsafe landing).
    """
    deadline = pilot.clock() + timeout_s
    why = ""
    while pilot.clock() < deadline:
        s = await status()
        if reached(s):
            return None
        try:
            why = await attempt(s) or why
        except PilotError as e:
            why = str(e)
    return why


async def to_teleoperation(
    pilot: ScriptedPilot, status: StatusFn, *, timeout_s: float = 90.0
) -> None:
    """Bring the vehicle to Teleoperated from wherever it is, with gestures.

    Autonomous: wait for the vehicle to be ready, Up, wait for the hover;
    Hovering: Circle; anything else (a take-off, a landing, a lost link):
    wait. The daemon's status is read again after every attempt, since the
    vehicle may change its mind meanwhile (a failsafe landing). Keeps
    streaming still samples all the while.

    Raises:
        PilotError: not Teleoperated within ``timeout_s``.
    """

    async def attempt(s: dict[str, Any]) -> str:
        state, phase, vehicle = s["state"], s["phase"], s["vehicle"]
        if state == "autonomous" and phase == "idle" and vehicle.get("ready"):
            await pilot.command(
                "up", lambda p: p.state == "hovering", "Up -> take off", attempts=2
            )
            await pilot.until(
                lambda p: p.phase != "taking_off", 60.0, "the take-off to end"
            )
        elif state == "hovering" and phase == "idle" and vehicle.get("link_ok"):
            await pilot.command(
                "circle_cw",
                lambda p: p.state == "teleoperated",
                "Circle -> teleoperation",
                attempts=2,
            )
        else:
            await pilot.still(0.2)
            return f"{state} ({phase}), vehicle ready={vehicle.get('ready')}"
        return ""

    why = await _retry(
        pilot, status, lambda s: s["state"] == "teleoperated", attempt, timeout_s
    )
    if why is not None:
        said = [m.message for m in pilot.states()[-4:]]
        raise PilotError(f"not teleoperated after {timeout_s:g} s: {why}; told {said}")


async def to_hovering(
    pilot: ScriptedPilot, status: StatusFn, *, timeout_s: float = 90.0
) -> None:
    """Bring the vehicle to Hovering (idle) with gestures, from wherever it is.

    Raises:
        PilotError: not Hovering within ``timeout_s``.
    """

    async def attempt(s: dict[str, Any]) -> str:
        if s["state"] == "teleoperated":
            await pilot.command(
                "circle_ccw",
                lambda p: p.state == "hovering",
                "Circle -> hover",
                attempts=2,
            )
        else:
            await to_teleoperation(pilot, status, timeout_s=timeout_s)
        return ""

    why = await _retry(
        pilot,
        status,
        lambda s: s["state"] == "hovering" and s["phase"] == "idle",
        attempt,
        timeout_s,
    )
    if why is not None:
        raise PilotError(f"not hovering after {timeout_s:g} s: {why}")


async def fly_with_a_bug(rig: Rig, pilot: ScriptedPilot, bugs: Bugs, bug: Bug) -> float:
    """Teleoperate tilted forward; switch ``bug`` on for 2 s, then level off.

    Returns:
        The wall time the bug went live (flight-log rows after it are the
        ones the bug could have touched).
    """
    await to_teleoperation(pilot, rig.status)
    await pilot.tilt(roll_rad=0.35, ramp_s=0.5, hold_s=0.5, back=False)
    started = time.time()
    with bugs.live(bug):
        await pilot.send(pilot.motion.hold(2.0, roll_rad=0.35))
    await pilot.send(pilot.motion.untilt(roll_rad=0.35, ramp_s=0.5))
    await pilot.still(1.2)  # the flight log flushes once a second
    return started


async def fly_until_the_control_task_dies(
    rig: Rig,
    pilot: ScriptedPilot,
    bugs: Bugs,
    *,
    timeout_s: float = 30.0,
) -> float:
    """Teleoperate tilted forward with :attr:`Bug.DEADLINE` live until the daemon ends.

    Returns:
        The wall time the bug went live.

    Raises:
        TimeoutError: the daemon still runs after ``timeout_s``.
    """
    await to_teleoperation(pilot, rig.status)
    await pilot.tilt(roll_rad=0.35, ramp_s=0.5, hold_s=0.5, back=False)
    started = time.time()
    with bugs.live(Bug.DEADLINE):
        async with asyncio.timeout(timeout_s):
            while rig.d.running:
                await pilot.send(pilot.motion.hold(0.1, roll_rad=0.35))
    return started
