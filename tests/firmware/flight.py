"""One scripted ground-station sequence, flown through a VehicleLink, measured.

The same sequence flies on the real firmware (``tests/support/firmware.py``)
and on the built-in simulator (``wristlinkd sim`` at real time), so the
contract tests (``test_link.py``) and the simulator's calibration
(``test_sim_vs_firmware.py``) read one recording per target. The link streams
setpoints at 20 Hz as the daemon does and every tick records the link's own
telemetry (the same code path for every target).

The sequence: connect; take-off refused before the vehicle is ready
(ArduCopter's ~41 s EKF wait); ready; take off to 2.5 m; 2 m/s forward for
3 s, zero; 2 m/s left for 3 s, zero; 0.3 rad/s counter-clockwise for 3 s,
zero; 1 m/s up for 3 s, zero; 2 m/s forward for 2 s, then the stream ends;
hold (stream again, back to GUIDED / OFFBOARD); the daemon's control law
flies up to an envelope top 4 m above and holds there; climb to 7.5 m and
flip left (PX4: refused); land where it is; disarmed.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from pymavlink import mavutil

from tests.firmware.child import ChildFailed, in_process
from tests.support.firmware import Fix, run_sitl
from tests.support.sim import start_sim
from wristlinkd.adapters.vehicle.backends import create_link
from wristlinkd.adapters.vehicle.base import (
    Autopilot,
    VehicleLink,
    VehicleLinkSettings,
    VehicleLinkStatus,
)
from wristlinkd.adapters.vehicle.tlog import TlogWriter
from wristlinkd.core.control import (
    ControlLaw,
    ControlSettings,
    EnvelopeSettings,
    Motion,
)
from wristlinkd.core.effects import Flip, Hold, Land, SetpointFlu, Takeoff
from wristlinkd.core.endpoints import parse_endpoint
from wristlinkd.core.events import (
    FlipCompleted,
    FlipFailed,
    LandingCompleted,
    LandingFailed,
    TakeoffCompleted,
    TakeoffFailed,
    VehicleEvent,
)
from wristlinkd.core.machine_types import FlipDirection

__all__ = [
    "TAKEOFF_M",
    "Recording",
    "Target",
    "TelemetrySample",
    "fly",
    "fly_in_process",
]

E = TypeVar("E")

TAKEOFF_M = 2.5
SPEED_M_S = 2.0
YAW_RATE_RAD_S = 0.3
CLIMB_M_S = 1.0
LEG_S = 3.0
SETTLE_S = 3.0
#: The stream ends this long into a 2 m/s forward leg...
BEFORE_END_S = 2.0
#: ...and stays off this long (ArduCopter flies on 3.4 s, brakes by 4.4 s;
#: PX4 fails over after 1.1 s and is slow, in POSCTL, after 3.4 s: 4 s was
#: too short to see a second of it).
STREAM_OFF_S = {Autopilot.ARDUPILOT: 7.0, Autopilot.PX4: 5.5}
FLIP_FROM_M = 7.5
#: The envelope leg: hM this far above, Fly up at the demo's climb speed.
ENVELOPE_RISE_M = 4.0
CLIMB_SPEED_M_S = 1.2
ENVELOPE_CLIMB_S = 12.0
STREAM_HZ = 20.0


@dataclass(frozen=True, slots=True)
class Target:
    """What to fly: a backend against real firmware or the built-in simulator."""

    backend: str
    autopilot: Autopilot
    firmware: bool

    @property
    def id(self) -> str:
        """Return the pytest id, e.g. ``mavlink-px4-firmware``."""
        where = "firmware" if self.firmware else "sim"
        return f"{self.backend}-{self.autopilot.value}-{where}"


@dataclass(frozen=True, slots=True)
class TelemetrySample(Fix):
    """The link's telemetry at one stream tick: a fix with the link's state."""

    mode: str
    armed: bool
    airborne: bool


@dataclass
class Recording:
    """What one flight left behind (times are monotonic seconds).

    Attributes:
        target: what flew.
        samples: the link's telemetry at every tick from the first heartbeat.
        events: every link event with its arrival time.
        marks: when each phase started (``"takeoff"``, ``"forward"``...).
        early_takeoff: the outcome of a take-off asked for before ready.
        status: the link's status at the end.
        failure: why the flight stopped early (``""`` if it did not).
        firmware_log: the firmware's last console lines (firmware only).
        homes_amsl_m: ``(Unix time, altitude AMSL m)`` of every
            HOME_POSITION the link received (read back from its .tlog: the
            same path on the firmware and on the simulator).
        unix_marks: ``marks`` on the wall clock (Unix seconds, the .tlog's).
        launched_s: when the vehicle's process was started (wall clock).
        heartbeat_s: when the link heard its first heartbeat.
        ready_wall_s: when the link said ready (the other times, ``marks``
            and the samples', are on the vehicle's clock: see ``_Flight``).
        system_id: the vehicle's MAVLink system id (as its launcher sets it).
        envelope_top_m: hM of the envelope leg (4 m above where it began).
        envelope_commands: (height, commanded up speed) at every tick of it.
        max_tick_gap_s: the longest gap between two 50 ms stream ticks (a
            flight process starved of CPU shows here).
    """

    target: Target
    samples: list[TelemetrySample] = field(default_factory=list)
    events: list[tuple[float, VehicleEvent]] = field(default_factory=list)
    marks: dict[str, float] = field(default_factory=dict)
    unix_marks: dict[str, float] = field(default_factory=dict)
    early_takeoff: VehicleEvent | None = None
    status: VehicleLinkStatus | None = None
    failure: str = ""
    firmware_log: str = ""
    homes_amsl_m: list[tuple[float, float]] = field(default_factory=list)
    launched_s: float = 0.0
    heartbeat_s: float = 0.0
    ready_wall_s: float = 0.0
    system_id: int = 1
    max_tick_gap_s: float = 0.0
    envelope_top_m: float = 0.0
    envelope_commands: list[tuple[float | None, float]] = field(default_factory=list)

    def of(self, kind: type[E]) -> list[E]:
        """Return the events of one type, in order."""
        return [e for _, e in self.events if isinstance(e, kind)]

    def between(self, start: str, end: str | None = None) -> list[TelemetrySample]:
        """Return the samples from mark ``start`` to mark ``end`` (or the end)."""
        t0 = self.marks[start]
        t1 = self.marks[end] if end is not None else math.inf
        return [s for s in self.samples if t0 <= s.t_s < t1]

    def at(self, t_s: float) -> TelemetrySample:
        """Return the last sample at or before ``t_s``."""
        before = [s for s in self.samples if s.t_s <= t_s]
        assert before, f"no sample before {t_s}"
        return before[-1]

    def event_time(self, kind: type[Any], after: str) -> float:
        """Return when the first ``kind`` event after mark ``after`` arrived."""
        t0 = self.marks[after]
        return next(t for t, e in self.events if t >= t0 and isinstance(e, kind))


class _Flight:
    """The link, its 20 Hz stream and the recording, for one target.

    Times are the vehicle's own clock (``clock``): the firmware simulates in
    lockstep and, starved of CPU on a busy machine, runs seconds behind the
    wall clock; legs last so long on its clock, and figures are measured on
    it. The simulator's clock is the wall clock.
    """

    def __init__(
        self, link: VehicleLink, rec: Recording, clock: Callable[[], float]
    ) -> None:
        self.link = link
        self.rec = rec
        self.clock = clock
        self.setpoint = SetpointFlu()
        self.streaming = True
        self._changed = asyncio.Event()

    async def drain(self) -> None:
        async for event in self.link.events():
            self.rec.events.append((self.clock(), event))
            self._changed.set()

    async def sleep(self, seconds: float) -> None:
        """Let ``seconds`` pass on the vehicle's clock."""
        end = self.clock() + seconds
        await self.until(lambda: self.clock() >= end, seconds + 30.0, "time")

    async def stream(self) -> None:
        period = 1.0 / STREAM_HZ
        last = time.monotonic()
        while True:
            if self.streaming:
                self.link.stream(self.setpoint)
            self._sample()
            self._changed.set()
            await asyncio.sleep(period)
            now = time.monotonic()
            self.rec.max_tick_gap_s = max(self.rec.max_tick_gap_s, now - last)
            last = now

    def _sample(self) -> None:
        t = self.link.telemetry
        if not t.link_ok or t.position_ned_m is None or t.height_m is None:
            return
        n, e, _ = t.position_ned_m
        vn, ve, vd = t.velocity_ned_m_s or (0.0, 0.0, 0.0)
        self.rec.samples.append(
            TelemetrySample(
                self.clock(),
                n,
                e,
                t.height_m,
                vn,
                ve,
                -vd,
                t.yaw_rad or 0.0,
                t.mode,
                t.armed,
                t.airborne,
            )
        )

    def mark(self, name: str) -> None:
        self.rec.marks[name] = self.clock()
        self.rec.unix_marks[name] = time.time()

    async def until(
        self, condition: Callable[[], bool], timeout_s: float, what: str
    ) -> None:
        try:
            async with asyncio.timeout(timeout_s):
                while not condition():
                    self._changed.clear()
                    await self._changed.wait()
        except TimeoutError:
            t = self.link.telemetry
            raise AssertionError(
                f"{what}: not within {timeout_s:.0f} s (mode {t.mode}, armed "
                f"{t.armed}, h {t.height_m}, ready {t.ready} {t.ready_reason!r}; "
                f"last command {self.link.status.counters.last_command!r}: "
                f"{self.link.status.counters.last_result!r})"
            ) from None

    async def command(
        self, command: Any, kinds: tuple[type[Any], ...], timeout_s: float
    ) -> VehicleEvent:
        mark = len(self.rec.events)
        self.link.command(command)
        found: list[VehicleEvent] = []

        def arrived() -> bool:
            found[:] = [e for _, e in self.rec.events[mark:] if isinstance(e, kinds)]
            return bool(found)

        await self.until(arrived, timeout_s, f"{command} outcome")
        return found[0]

    async def leg(self, setpoint: SetpointFlu, seconds: float, name: str) -> None:
        self.mark(name)
        self.setpoint = setpoint
        await self.sleep(seconds)
        self.mark(f"{name}-end")
        self.setpoint = SetpointFlu()
        await self.sleep(SETTLE_S)


async def _sequence(f: _Flight, target: Target, ready_timeout_s: float) -> None:
    link = f.link
    rec = f.rec
    px4 = target.autopilot is Autopilot.PX4
    f.mark("connected")
    if not link.telemetry.ready:
        rec.early_takeoff = await f.command(
            Takeoff(TAKEOFF_M), (TakeoffCompleted, TakeoffFailed), 20.0
        )
    await f.until(lambda: link.telemetry.ready, ready_timeout_s, "ready")
    f.mark("ready")
    rec.ready_wall_s = time.monotonic()
    # PX4 updates its home while disarmed; let a few HOME_POSITIONs arrive.
    await f.sleep(2.0)
    f.mark("takeoff")
    done = await f.command(Takeoff(TAKEOFF_M), (TakeoffCompleted, TakeoffFailed), 60.0)
    assert isinstance(done, TakeoffCompleted), done
    f.mark("takeoff-done")
    guided = "OFFBOARD" if px4 else "GUIDED"
    await f.until(lambda: link.telemetry.mode == guided, 10.0, guided)
    await f.sleep(2.0)
    await f.leg(SetpointFlu(forward_m_s=SPEED_M_S), LEG_S, "forward")
    await f.leg(SetpointFlu(left_m_s=SPEED_M_S), LEG_S, "left")
    await f.leg(SetpointFlu(yaw_rate_rad_s=YAW_RATE_RAD_S), LEG_S, "yaw")
    await f.leg(SetpointFlu(up_m_s=CLIMB_M_S), LEG_S, "climb")

    f.mark("stream-end-leg")
    f.setpoint = SetpointFlu(forward_m_s=SPEED_M_S)
    await f.sleep(BEFORE_END_S)
    f.streaming = False
    f.mark("stream-end")
    await f.sleep(STREAM_OFF_S[target.autopilot])
    f.setpoint = SetpointFlu()
    f.streaming = True
    f.mark("hold")
    link.command(Hold())
    await f.until(lambda: link.telemetry.mode == guided, 15.0, f"hold: {guided}")
    f.mark("hold-done")
    await f.sleep(SETTLE_S)

    # The daemon's own law climbs (Fly up, the demo's 1.2 m/s) to hM 4 m
    # above, then holds (teleoperation, neutral pose): the envelope's test.
    f.mark("envelope")
    here = link.telemetry.height_m or 0.0
    rec.envelope_top_m = here + ENVELOPE_RISE_M
    law = ControlLaw(
        ControlSettings(climb_speed_m_s=CLIMB_SPEED_M_S),
        EnvelopeSettings(min_height_m=1.0, max_height_m=rec.envelope_top_m),
    )
    for motion, seconds in ((Motion.CLIMB, ENVELOPE_CLIMB_S), (Motion.POSE, 5.0)):
        end = f.clock() + seconds
        last = f.clock()
        while f.clock() < end:
            now = f.clock()
            height = link.telemetry.height_m
            f.setpoint = law.command(motion, None, height, None, max(0.0, now - last))
            rec.envelope_commands.append((height, f.setpoint.up_m_s))
            last = now
            await f.sleep(1.0 / STREAM_HZ)
    f.setpoint = SetpointFlu()
    f.mark("envelope-end")

    f.mark("flip-climb")
    f.setpoint = SetpointFlu(up_m_s=1.5)
    await f.until(
        lambda: (link.telemetry.height_m or 0.0) >= FLIP_FROM_M, 20.0, "flip height"
    )
    f.setpoint = SetpointFlu()
    await f.sleep(2.0)
    f.mark("flip")
    flip = await f.command(Flip(FlipDirection.LEFT), (FlipCompleted, FlipFailed), 20.0)
    f.mark("flip-done")
    if not px4:
        assert isinstance(flip, FlipCompleted), flip
    await f.sleep(SETTLE_S)

    f.mark("land")
    landed = await f.command(Land(), (LandingCompleted, LandingFailed), 90.0)
    assert isinstance(landed, LandingCompleted), landed
    f.mark("land-done")
    await f.until(lambda: not link.telemetry.armed, 5.0, "disarmed telemetry")
    await f.sleep(1.0)


@contextlib.asynccontextmanager
async def _vehicle(target: Target, workdir: Path) -> AsyncIterator[tuple[str, Any]]:
    """Start the target's vehicle; yield its URL and the process handle."""
    if target.firmware:
        async with run_sitl(target.autopilot, workdir) as fw:
            yield fw.url, fw
        return
    sim = await asyncio.to_thread(
        start_sim,
        target.autopilot.value,
        ready_delay_s=42.0 if target.autopilot is Autopilot.ARDUPILOT else 8.0,
        boot_delay_s=None,
        control=False,
        timeout_s=60.0,
    )
    try:
        yield sim.client_url, sim
    finally:
        await asyncio.to_thread(sim.stop)


async def fly(target: Target, workdir: Path, delay_s: float = 0.0) -> Recording:
    """Fly the sequence on ``target`` after ``delay_s``; return the recording.

    A step that does not happen, or a vehicle that does not start, ends the
    flight early with ``failure`` set; the tests then report it.
    """
    await asyncio.sleep(delay_s)
    rec = Recording(target, launched_s=time.monotonic())
    try:
        await _fly(target, workdir, rec)
    except Exception as e:  # reported by every test of this target
        rec.failure = rec.failure or f"{type(e).__name__}: {e}"
    return rec


async def _fly(target: Target, workdir: Path, rec: Recording) -> None:
    async with _vehicle(target, workdir) as (url, handle):
        # From the launcher's start (firmware), or from the moment the
        # simulator process listens (it imports for seconds first).
        rec.launched_s = handle.started_s if target.firmware else time.monotonic()
        if target.firmware:
            rec.system_id = handle.system_id
        settings = VehicleLinkSettings(
            autopilot=target.autopilot,
            endpoint=parse_endpoint(url),
            flips_enabled=True,
            flip_min_height_m=6.0,
            takeoff_timeout_s=45.0,
            # Five vehicles fly at once on a shared 2-core machine: PX4's
            # lockstep simulation starved of CPU went silent for 4 s. This
            # suite is about the firmware's behaviour; tests/faults times
            # link loss.
            heartbeat_timeout_s=8.0,
            command_timeout_s=2.0,
        )
        link = create_link(
            "mavsdk" if target.backend == "mavsdk" else "mavlink",
            settings,
            tlog=TlogWriter(workdir / "tlogs"),
        )
        await link.start()
        observer = handle.observer if target.firmware else None
        clock = (lambda: observer.boot_s) if observer is not None else time.monotonic
        f = _Flight(link, rec, clock)
        tasks = [asyncio.create_task(f.drain()), asyncio.create_task(f.stream())]
        try:
            await link.wait_heartbeat(30.0)
            rec.heartbeat_s = time.monotonic()
            await _sequence(f, target, 120.0)
        except AssertionError as e:
            rec.failure = str(e)
        finally:
            rec.status = link.status
            tasks[1].cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await tasks[1]
            await link.close()
            await tasks[0]
            rec.homes_amsl_m = link_homes(workdir / "tlogs", rec.system_id)
            if target.firmware:
                rec.firmware_log = handle.log_tail(40)


def link_homes(tlogs: Path, system_id: int) -> list[tuple[float, float]]:
    """Return ``(Unix time, altitude AMSL m)`` of every HOME_POSITION in ``tlogs``.

    Every one, not only the changes: one stable home is a drift of 0.
    """
    homes: list[tuple[float, float]] = []
    for path in sorted(tlogs.glob("*.tlog")):
        log = mavutil.mavlink_connection(str(path))
        try:
            while (msg := log.recv_match(type="HOME_POSITION")) is not None:
                if msg.get_srcSystem() == system_id:
                    homes.append((float(msg._timestamp), msg.altitude / 1000.0))
        finally:
            log.close()
    return homes


def target(target_id: str) -> Target:
    """Return the target a pytest id names (``mavlink-px4-firmware``)."""
    backend, autopilot, where = target_id.split("-")
    return Target(backend, Autopilot(autopilot), firmware=where == "firmware")


async def fly_named(target_id: str, workdir: str, delay_s: str) -> Recording:
    """Fly the target named by its id (``child.in_process``'s entry point)."""
    return await fly(target(target_id), Path(workdir), float(delay_s))


async def fly_in_process(t: Target, workdir: Path, delay_s: float) -> Recording:
    """Fly ``t`` in a Python process of its own (``child.py``); return its recording."""
    try:
        rec: Recording = await in_process(
            "tests.firmware.flight:fly_named",
            [t.id, str(workdir), str(delay_s)],
            workdir,
        )
    except ChildFailed as e:
        rec = Recording(t)
        rec.failure = str(e)
    return rec
