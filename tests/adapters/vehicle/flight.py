"""One scripted flight per flavour, recorded for many small assertions.

A flight costs seconds of real time (the peer runs 4x faster than real
time, but setpoints must stream 1 s before a mode switch and heartbeats are
1 Hz), so each flavour flies once per test session and the tests in
``test_flight.py`` check what was recorded: the link's events and
telemetry, the peer's view of the vehicle, and every raw frame it received.

The flight: connect; take off to 10 m; fly forward-left-up while turning;
pause the stream for 0.6 s; flip left, then right (PX4: refused); loiter,
lose control to a pilot's mode switch, hold; land.
"""

from __future__ import annotations

import asyncio
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tests.adapters.vehicle.harness import Flavour, Rig, open_rig
from tests.adapters.vehicle.peerproc import Frame
from tests.conftest import WAIT_S
from wristlinkd.adapters.vehicle.base import Loiter, VehicleLinkStatus
from wristlinkd.adapters.vehicle.tlog import TlogWriter
from wristlinkd.core.effects import Flip, Hold, Land, SetpointFlu, Takeoff
from wristlinkd.core.events import (
    CommandRejected,
    FlipCompleted,
    FlipFailed,
    LandingCompleted,
    LandingFailed,
    TakeoffCompleted,
    TakeoffFailed,
    VehicleEvent,
)
from wristlinkd.core.machine_types import FlipDirection
from wristlinkd.core.telemetry import VehicleTelemetry

#: The peer's MAVLink system id during the flight (not the default 1).
SYSTEM_ID = 7
#: SET_POSITION_TARGET_LOCAL_NED.
_SET_POSITION_TARGET_LOCAL_NED = 84
TAKEOFF_M = 10.0
#: The setpoint flown during the motion leg (forward-left-up, CCW yaw rate).
MOTION = SetpointFlu(forward_m_s=1.25, left_m_s=0.5, up_m_s=0.25, yaw_rate_rad_s=0.2)
MOTION_S = 1.1
PAUSE_S = 0.6


@dataclass
class Recording:
    """What one flight left behind."""

    flavour: Flavour
    events: list[tuple[float, VehicleEvent]] = field(default_factory=list)
    frames: list[Frame] = field(default_factory=list)
    telemetry: dict[str, VehicleTelemetry] = field(default_factory=dict)
    peer: dict[str, dict[str, Any]] = field(default_factory=dict)
    times: dict[str, float] = field(default_factory=dict)
    status: VehicleLinkStatus | None = None
    setpoints_sent_before_pause: int = 0
    tlog_path: Path | None = None
    tlog_records: int = 0
    mavlogdump: str = ""

    def of(self, kind: type[Any]) -> list[Any]:
        """Return the events of one type, in order."""
        return [e for _, e in self.events if isinstance(e, kind)]

    def time_of(self, event: object) -> float:
        """Return when ``event`` arrived."""
        return next(t for t, e in self.events if e is event)


async def _command(rig: Rig, command: Any, *done: type[Any]) -> Any:
    mark = rig.events.mark()
    rig.link.command(command)
    return await rig.events.wait_for(*done, after=mark)


def _setpoints_from_us(frames: list[Frame]) -> int:
    """Return how many SET_POSITION_TARGET_LOCAL_NED frames came from us."""
    return sum(
        1
        for f in frames
        if f.msg_id == _SET_POSITION_TARGET_LOCAL_NED
        and (f.system_id, f.component_id) == (SYSTEM_ID, 191)
    )


async def fly(flavour: Flavour, tlog_dir: Path) -> Recording:
    """Fly the scripted flight and return its recording."""
    rec = Recording(flavour)
    writer = TlogWriter(tlog_dir)
    async with open_rig(
        flavour,
        peer_options=("--sysid", str(SYSTEM_ID)),
        tlog=writer,
        flips_enabled=True,
    ) as rig:
        rec.times["start"] = time.monotonic()
        await rig.events.until(
            lambda: rig.link.telemetry.ready and rig.link.telemetry.height_m is not None
        )
        rec.telemetry["connected"] = rig.link.telemetry
        rec.status = rig.link.status

        takeoff = await _command(
            rig, Takeoff(TAKEOFF_M), TakeoffCompleted, TakeoffFailed
        )
        assert isinstance(takeoff, TakeoffCompleted), takeoff
        rec.peer["takeoff"] = await rig.peer.state()
        await rig.events.until(
            lambda: rig.link.telemetry.mode in ("GUIDED", "OFFBOARD")
        )
        rec.telemetry["takeoff"] = rig.link.telemetry

        rig.streamer.setpoint = MOTION
        rec.times["motion"] = time.monotonic()
        await asyncio.sleep(MOTION_S)
        rec.peer["motion"] = await rig.peer.state()
        rec.telemetry["motion"] = rig.link.telemetry
        rig.streamer.running = False
        rec.setpoints_sent_before_pause = rig.link.status.counters.setpoints_sent
        rec.times["pause"] = time.monotonic()
        await asyncio.sleep(PAUSE_S)
        rec.times["resume"] = time.monotonic()
        rig.streamer.setpoint = SetpointFlu()
        rig.streamer.running = True

        for direction in (FlipDirection.LEFT, FlipDirection.RIGHT):
            await _command(rig, Flip(direction), FlipCompleted, FlipFailed)
        rec.peer["flips"] = await rig.peer.state()
        rec.telemetry["flips"] = rig.link.telemetry

        mark = rig.events.mark()
        rig.link.command(Loiter())
        loiter = "AUTO.LOITER" if flavour.px4 else "GUIDED"
        await rig.events.until(
            lambda: (
                rig.link.status.counters.last_command == "loiter"
                and rig.link.status.counters.last_result == "ok"
                and rig.link.telemetry.mode == loiter
            )
        )
        rec.telemetry["loiter"] = rig.link.telemetry
        pilot = (4 << 16) | (3 << 24) if flavour.px4 else 5  # AUTO.LOITER / LOITER
        await rig.peer.request(op="set", mode=pilot)
        await rig.events.until(
            lambda: rig.link.telemetry.mode not in ("GUIDED", "OFFBOARD")
        )
        rec.telemetry["pilot"] = rig.link.telemetry
        rig.link.command(Hold())
        await rig.events.until(
            lambda: rig.link.telemetry.mode in ("GUIDED", "OFFBOARD")
        )
        rec.telemetry["hold"] = rig.link.telemetry
        rejected = rig.events.of(CommandRejected, mark)
        rec.times["hold_rejections"] = float(
            len([r for r in rejected if r.command == "hold"])
        )
        rec.times["left_guided_reports"] = float(
            len([r for r in rejected if "left GUIDED for LOITER" in r.reason])
        )

        await _command(rig, Land(), LandingCompleted, LandingFailed)
        rec.peer["land"] = await rig.peer.state()
        rec.telemetry["land"] = rig.link.telemetry
        # Stop streaming, then wait for the last setpoints to reach the peer:
        # MAVSDK hands them to its own thread, so "sent" can run ahead of the
        # wire by a frame or two on a loaded machine.
        rig.streamer.running = False
        rec.status = rig.link.status
        sent = rec.status.counters.setpoints_sent
        async with asyncio.timeout(WAIT_S):
            while True:
                rec.frames = await rig.peer.frames()
                if _setpoints_from_us(rec.frames) >= sent:
                    break
                await asyncio.sleep(0.05)
        rec.times["end"] = time.monotonic()
        rec.events = list(rig.events.items)
    rec.tlog_path = writer.path
    rec.tlog_records = writer.stats.records
    if writer.path is not None:
        proc = await asyncio.create_subprocess_exec(
            sys.executable,
            "-m",
            "pymavlink.tools.mavlogdump",
            "--show-source",
            str(writer.path),
            stdout=asyncio.subprocess.PIPE,
        )
        async with asyncio.timeout(WAIT_S * 3):
            out, _ = await proc.communicate()
        assert proc.returncode == 0
        rec.mavlogdump = out.decode()
    return rec
