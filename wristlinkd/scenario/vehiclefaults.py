"""Vehicle-link faults during a flight, through the simulator's control socket.

Each scenario starts in Teleoperated with the forearm tilted forward, makes
the simulated autopilot misbehave (``silent``, ``reboot``, ``deny-next``,
``drop``: see :mod:`wristlinkd.sim.peer`) and watches what the pilot's watch
is told and when, then checks that the pilot can fly again with gestures
(the end state is one a person can recover from).

Times are from the moment the simulator acknowledged the fault, on the
watch's clock (what the pilot feels):

* ``detected_s``: the ``state`` message saying what went wrong (the link is
  lost, the vehicle is on the ground by itself, a landing was refused);
* ``alarm_s``: the first ``alarm`` haptic;
* ``restored_s``: from the fault's end to the "vehicle link restored" message;
* ``recovered_s``: from the fault's end to Teleoperated again (gestures,
  and a new take-off when the vehicle came back on the ground).
"""

from __future__ import annotations

import asyncio
import time
from dataclasses import dataclass
from typing import Literal

from wristlinkd.core.protocol import Haptic, StateReport
from wristlinkd.scenario.flightlog import read_setpoints
from wristlinkd.scenario.flights import to_hovering, to_teleoperation
from wristlinkd.scenario.pilot import PilotError, ScriptedPilot
from wristlinkd.scenario.rig import Rig

__all__ = ["Fault", "VehicleFaultResult", "vehicle_fault"]

Fault = Literal["silent", "reboot", "deny_land", "drop"]


@dataclass
class VehicleFaultResult:
    """What one scenario measured (seconds; ``None``: did not happen).

    Attributes:
        name: the fault.
        detected_s: fault start -> the watch told what went wrong.
        alarm_s: fault start -> the first alarm haptic at the watch.
        restored_s: fault end -> "vehicle link restored" at the watch.
        recovered_s: fault end -> Teleoperated again.
        end_state: the daemon's state once the fault was over.
        link_losses: "vehicle link lost" messages during the scenario.
        moving_while_lost: non-zero setpoints sent while the link was lost.
        messages: every state message text, in order.
        error: why recovery failed, if it did.
    """

    name: str
    detected_s: float | None = None
    alarm_s: float | None = None
    restored_s: float | None = None
    recovered_s: float | None = None
    end_state: str = ""
    link_losses: int = 0
    moving_while_lost: int = 0
    messages: tuple[str, ...] = ()
    error: str = ""


#: What the watch is told when the vehicle misbehaves.
TROUBLE = ("vehicle link lost", "on the ground and disarmed", "landing failed")


def _first(pilot: ScriptedPilot, since: float, *texts: str) -> float | None:
    for r in pilot.received:
        m = r.message
        if (
            r.at >= since
            and isinstance(m, StateReport)
            and any(t in m.message for t in texts)
        ):
            return r.at
    return None


def _first_alarm(pilot: ScriptedPilot, since: float) -> float | None:
    for r in pilot.received:
        m = r.message
        if r.at >= since and isinstance(m, Haptic) and m.kind == "alarm":
            return r.at
    return None


async def _stream_until(
    pilot: ScriptedPilot, seconds: float, tilt_rad: float = 0.3
) -> None:
    """Keep the forearm tilted forward for ``seconds`` (streaming all along)."""
    await pilot.tilt(roll_rad=tilt_rad, ramp_s=0.4, hold_s=max(0.1, seconds - 0.8))


async def vehicle_fault(
    rig: Rig,
    pilot: ScriptedPilot,
    fault: Fault,
    *,
    seconds: float = 3.0,
    drop: float = 0.2,
    recover_timeout_s: float = 90.0,
) -> VehicleFaultResult:
    """Fly one vehicle-link fault (see the module); return its figures.

    Raises:
        PilotError: the vehicle could not be brought to Teleoperated first.
    """
    await to_teleoperation(pilot, rig.status)
    result = VehicleFaultResult(fault)
    start = pilot.clock()
    wall0 = time.time()
    if fault == "silent":
        await rig.sim_control(f"silent {seconds:g}")
        await _stream_until(pilot, seconds)
    elif fault == "drop":
        await rig.sim_control(f"drop {drop:g} both")
        await _stream_until(pilot, seconds)
        await rig.sim_control("drop 0 both")
    elif fault == "reboot":
        await rig.sim_control("reboot")
        # The vehicle comes back on the ground; the link may never time out.
        await pilot.until(
            lambda p: p.state == "autonomous" and p.phase == "idle",
            30.0,
            "the vehicle back, on the ground",
        )
    elif fault == "deny_land":
        await to_hovering(pilot, rig.status)
        start = pilot.clock()
        await rig.sim_control("deny-next")
        await pilot.command(
            "down",
            lambda p: _first(p, start, "landing failed") is not None,
            "Down -> a refused landing",
        )
    end = pilot.clock()
    await pilot.still(1.0)
    result.detected_s = _delta(_first(pilot, start, *TROUBLE), start)
    result.alarm_s = _delta(_first_alarm(pilot, start), start)
    result.restored_s = _delta(_first(pilot, end, "restored"), end)
    result.end_state = str((await rig.status())["state"])
    try:
        await asyncio.wait_for(
            to_teleoperation(pilot, rig.status), timeout=recover_timeout_s
        )
        result.recovered_s = pilot.clock() - end
    except (PilotError, TimeoutError) as e:
        result.error = str(e) or type(e).__name__
    texts = [
        r.message.message
        for r in pilot.received
        if r.at >= start and isinstance(r.message, StateReport)
    ]
    result.messages = tuple(texts)
    result.link_losses = sum("vehicle link lost" in t for t in texts)
    lost = _first(pilot, start, "vehicle link lost")
    if lost is not None:
        back = _first(pilot, lost, "restored") or end
        # Watch-clock times to wall times: the same offset as at the start.
        lo, hi = wall0 + (lost - start), wall0 + (back - start)
        await pilot.still(1.2)  # the flight log flushes once a second
        result.moving_while_lost = sum(
            1
            for s in read_setpoints(rig.tlog_directory)
            if lo <= s.wall_s <= hi and not s.is_zero
        )
    return result


def _delta(at: float | None, since: float) -> float | None:
    return None if at is None else at - since
