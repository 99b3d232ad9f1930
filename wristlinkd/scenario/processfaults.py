"""Process faults: the daemon killed mid-flight, or stopped mid-flip.

:func:`kill_in_flight` flies forward in Teleoperated, SIGKILLs the daemon
and lets the rig restart it as systemd would (``Restart=on-failure``,
``RestartSec=1s``). Meanwhile nobody commands the vehicle: the autopilot's
own failsafe decides (ArduCopter flies the last setpoint for GUID_TIMEOUT,
then brakes and holds in GUIDED; PX4 fails safe COM_OF_LOSS_T after the
last setpoint, to POSCTL, and with no RC descends and lands:
FIRMWARE-NOTES.md). The simulator's own status is sampled all along, so the
figures say what the vehicle did, not what the daemon thought.

:func:`stop_mid_flip` sends SIGTERM while an ArduCopter flip is in the air.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import signal
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from wristlinkd.scenario.flightlog import read_setpoints
from wristlinkd.scenario.flights import to_teleoperation
from wristlinkd.scenario.pilot import PilotError, ScriptedPilot
from wristlinkd.scenario.rig import Rig

__all__ = [
    "FLIP_SECTIONS",
    "FlipStopResult",
    "KillResult",
    "VehicleSample",
    "kill_in_flight",
    "stop_mid_flip",
]

#: The configuration :func:`stop_mid_flip` needs (``RigSettings.sections``):
#: flips on, and a take-off high enough above ``flip_min_height_m``.
FLIP_SECTIONS: Mapping[str, Mapping[str, object]] = {
    "vehicle": {
        "flips_enabled": True,
        "flip_min_height_m": 6.0,
        "takeoff_height_m": 8.0,
    },
    "envelope": {"max_height_m": 12.0},
}


@dataclass(frozen=True, slots=True)
class VehicleSample:
    """The simulated vehicle at one moment (ground truth)."""

    t_s: float
    mode: str
    armed: bool
    height_m: float
    speed_m_s: float
    north_m: float
    east_m: float


def _sample(t_s: float, s: dict[str, Any]) -> VehicleSample:
    return VehicleSample(
        t_s,
        str(s.get("mode", "")),
        bool(s.get("armed")),
        float(s.get("height_m", 0.0)),
        math.hypot(float(s.get("v_north_m_s", 0.0)), float(s.get("v_east_m_s", 0.0))),
        float(s.get("north_m", 0.0)),
        float(s.get("east_m", 0.0)),
    )


@dataclass
class KillResult:
    """What a SIGKILL in flight did (seconds from the SIGKILL).

    Attributes:
        autopilot: which one flew.
        ready_s: until the restarted daemon said READY=1.
        first_setpoint_s: until the restarted daemon's first setpoint.
        exits: the child's exit codes (``-9``: killed).
        speed_at_kill_m_s: ground speed when it was killed.
        drift_m: distance flown from the SIGKILL to the first new setpoint.
        braked_s: when the vehicle was first below 0.2 m/s (its failsafe).
        modes: the vehicle's modes meanwhile, in order.
        state_after: the restarted daemon's state once it was up.
        told: what the restarted daemon told the watch first.
        recovered_s: until Teleoperated again (the watch redials, Circle).
        track: the vehicle sampled all along.
        error: why recovery failed, if it did.
    """

    autopilot: str
    ready_s: float | None = None
    first_setpoint_s: float | None = None
    exits: list[int] = field(default_factory=list)
    speed_at_kill_m_s: float = 0.0
    drift_m: float = 0.0
    braked_s: float | None = None
    modes: list[str] = field(default_factory=list)
    state_after: str = ""
    told: str = ""
    recovered_s: float | None = None
    track: list[VehicleSample] = field(default_factory=list)
    error: str = ""


async def _track(
    rig: Rig, t0: float, out: list[VehicleSample], stop: asyncio.Event
) -> None:
    while not stop.is_set():
        with contextlib.suppress(Exception):
            out.append(_sample(time.time() - t0, await rig.sim_status()))
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(stop.wait(), 0.2)


async def kill_in_flight(
    rig: Rig, pilot: ScriptedPilot, *, tilt_rad: float = 0.4, settle_s: float = 4.0
) -> KillResult:
    """SIGKILL the daemon while it flies forward; see the module.

    The rig must have ``restart=True`` and ``fixed_ports=True`` (the watch
    dials the same URL again).
    """
    d = rig.process
    result = KillResult(rig.settings.autopilot)
    await to_teleoperation(pilot, rig.status)
    await pilot.tilt(roll_rad=tilt_rad, ramp_s=0.5, hold_s=2.5, back=False)
    starts = len(d.readies)
    before = await rig.sim_status()
    t0 = time.time()
    d.send_signal(signal.SIGKILL)
    track: list[VehicleSample] = [_sample(0.0, before)]
    stop = asyncio.Event()
    tracker = asyncio.create_task(_track(rig, t0, track, stop))
    try:
        # The forearm stays tilted: the restarted daemon must not fly it.
        waiting = asyncio.create_task(d.wait_ready(starts + 1, 60.0))
        while not waiting.done():
            await pilot.send(pilot.motion.hold(0.2, roll_rad=tilt_rad))
        ready_at = await waiting
        result.ready_s = ready_at - t0
        await pilot.send(pilot.motion.hold(settle_s, roll_rad=tilt_rad))
        await pilot.send(pilot.motion.untilt(roll_rad=tilt_rad, ramp_s=0.5))
    finally:
        stop.set()
        await tracker
    status = await rig.status()
    result.state_after = str(status["state"])
    # From the daemon's log: the watch may redial only after it was said.
    result.told = next(
        (
            "vehicle already flying: holding"
            for line in list(d.log)
            if "vehicle already flying: holding" in line
        ),
        "",
    )
    result.exits = list(d.exits)
    result.track = track
    result.speed_at_kill_m_s = track[0].speed_m_s
    result.modes = [
        m
        for i, m in enumerate(s.mode for s in track)
        if i == 0 or m != track[i - 1].mode
    ]
    braked = next((s for s in track if s.speed_m_s < 0.2), None)
    result.braked_s = None if braked is None else braked.t_s
    await pilot.still(1.2)
    after = [s for s in read_setpoints(rig.tlog_directory) if s.wall_s > t0]
    if after:
        result.first_setpoint_s = after[0].wall_s - t0
        at = min(track, key=lambda s: abs(s.t_s - (after[0].wall_s - t0)))
        result.drift_m = math.hypot(
            at.north_m - track[0].north_m, at.east_m - track[0].east_m
        )
    try:
        await asyncio.wait_for(to_teleoperation(pilot, rig.status), 90.0)
        result.recovered_s = time.time() - t0
    except (PilotError, TimeoutError) as e:
        result.error = str(e) or type(e).__name__
    return result


@dataclass
class FlipStopResult:
    """What SIGTERM in the middle of a flip did."""

    exit_code: int | None = None
    stopped_s: float | None = None
    mode_at_signal: str = ""
    modes: list[str] = field(default_factory=list)
    lowest_m: float = math.inf
    landed: bool = False
    track: list[VehicleSample] = field(default_factory=list)


async def stop_mid_flip(
    rig: Rig, pilot: ScriptedPilot, *, after_s: float = 0.1
) -> FlipStopResult:
    """Flip left, SIGTERM ``after_s`` into the roll; follow the vehicle until it lands.

    "Into the roll" is from the moment the simulator is in FLIP: the flip
    first waits for a heartbeat showing ALT_HOLD, so a fixed delay after the
    machine's state change lands before or in the roll depending on the
    heartbeat's phase. The rig needs ``flips_enabled`` and a take-off height
    above ``flip_min_height_m`` (:data:`FLIP_SECTIONS`).

    Raises:
        TimeoutError: if the vehicle is not in FLIP within 5 s of the gesture.
    """
    d = rig.process
    result = FlipStopResult()
    await to_teleoperation(pilot, rig.status)
    await pilot.command("left", lambda p: p.state == "left_flip", "Left -> flip")
    for _ in range(250):  # 5 s of polls
        if (await rig.sim_status())["mode"] == "FLIP":
            break
        await asyncio.sleep(0.02)
    else:
        raise TimeoutError("the vehicle was not in FLIP 5 s after Left")
    await asyncio.sleep(after_s)
    t0 = time.time()
    track: list[VehicleSample] = [_sample(0.0, await rig.sim_status())]
    result.mode_at_signal = track[0].mode
    d.send_signal(signal.SIGTERM)
    stop = asyncio.Event()
    tracker = asyncio.create_task(_track(rig, t0, track, stop))
    try:
        exits = len(d.exits)
        result.exit_code = await d.wait_exit(exits + 1, 30.0)
        result.stopped_s = time.time() - t0
        for _ in range(150):  # the tracker samples the simulator; up to 30 s
            if track[-1].height_m <= 0.05:
                break
            await asyncio.sleep(0.2)
    finally:
        stop.set()
        await tracker
    result.track = track
    result.modes = [
        m
        for i, m in enumerate(s.mode for s in track)
        if i == 0 or m != track[i - 1].mode
    ]
    result.lowest_m = min(s.height_m for s in track)
    result.landed = "LAND" in result.modes
    return result
