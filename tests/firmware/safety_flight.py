"""One flight through the hazards where the firmware is part of the response.

``wristlinkd run`` flies real ArduCopter or PX4 SITL through a MAVLink relay
that can be cut or can lose the setpoints (``tests/support/firmware_rig.py``),
the watch is the scripted pilot, a ground station on the firmware's second
port plays the RC pilot or GCS, and what the firmware does is read from its
own telemetry on that port, never from the daemon. Each step starts where
the last one left the vehicle (ArduCopter is armable only ~41 s after boot):

1. ready, Up (to 5 m), Circle: Teleoperated;
2. H10 ``cut``: flying forward, the daemon's link is cut both ways
   (ArduCopter 5 s, PX4 3.5 s), then restored; Circle flies again;
3. H12 / H11 ``drop``: flying forward, the daemon's setpoints stop reaching
   the firmware while everything else passes; ArduCopter flies on
   GUID_TIMEOUT, brakes and holds in GUIDED (the daemon's echo check sees
   it), PX4 leaves OFFBOARD and refuses it back while no setpoint arrives;
   the setpoints flow again, Circle flies again;
4. H13 ``gcs``: flying forward, the ground station switches the mode
   (ArduCopter BRAKE, PX4 AUTO.LOITER); Circle takes guided control back;
5. H15 ``battery``: the battery failsafe (ArduCopter: BATT_FS_LOW_ACT = Land,
   BATT_LOW_TIMER = 1 s, the simulated voltage under BATT_LOW_VOLT; PX4:
   COM_LOW_BAT_ACT = Land, BAT_CRIT_THR raised to 0.2, the battery
   simulator's "battery empty" failure); once the firmware lands the battery
   is restored, and Circle takes guided control back;
6. H14 / H11 ``gps``: the GPS is lost (ArduCopter SIM_GPS1_ENABLE = 0; PX4
   SIM_GPS_USED = 2 satellites, under EKF2_REQ_NSATS); the firmware's
   position failsafe lands; Circle asks for GUIDED / OFFBOARD, which the
   firmware refuses; it lands and disarms; Up is refused (not ready).

Each flight runs in a Python process of its own (``fly_in_process``), as
``flight.py``'s do, and pickles its :class:`Flight` for ``test_safety.py``.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tests.firmware.child import ChildFailed, in_process
from tests.support.firmware import Fix
from tests.support.firmware_rig import FirmwareRig
from wristlinkd.adapters.vehicle.base import Autopilot
from wristlinkd.core.protocol import Haptic, StateReport
from wristlinkd.operations.modes import PX4_AUTO_LOITER, FlightMode
from wristlinkd.scenario.flightlog import SentSetpoint, read_setpoints
from wristlinkd.scenario.flights import to_teleoperation
from wristlinkd.scenario.pilot import PilotError, Received, ScriptedPilot

__all__ = [
    "CUT_S",
    "GUIDED",
    "HEARTBEAT_TIMEOUT_S",
    "TAKEOFF_M",
    "Flight",
    "fly",
    "fly_in_process",
]

ARDUPILOT, PX4 = Autopilot.ARDUPILOT, Autopilot.PX4
#: The take-off height: PX4's stream-loss failsafe descends at 0.5-0.75 m/s
#: with no RC, and PX4 hovers 0.4-1 m below the request (under the 10 m hM).
TAKEOFF_M = {ARDUPILOT: 5.0, PX4: 9.0}
#: Before the battery step PX4 climbs back to this height (Fly up).
PX4_CLIMB_BACK_M = 7.0


def sections(autopilot: Autopilot) -> dict[str, dict[str, object]]:
    """Return the daemon's configuration for a flight: the defaults, but..."""
    return {
        "vehicle": {"takeoff_height_m": TAKEOFF_M[autopilot]},
        # As in tests/faults: a scheduling stall on two shared cores is not a
        # daemon fault (the watch-loss hold itself is H1's, measured there).
        "safety": {"watch_timeout_s": 1.0},
    }


#: The default ``vehicle.heartbeat_timeout_s``, which these flights keep.
HEARTBEAT_TIMEOUT_S = 2.0
#: The forearm tilt that flies the vehicle (0.7-0.8 m/s).
TILT_RAD = 0.3
#: How long the link stays cut: past the daemon's heartbeat timeout and past
#: each firmware's own stream-loss reaction (ArduCopter flies on for
#: GUID_TIMEOUT, 3.3-3.4 s; PX4 fails over after COM_OF_LOSS_T, 1.1 s).
CUT_S = {ARDUPILOT: 5.0, PX4: 3.5}
GUIDED = {ARDUPILOT: "GUIDED", PX4: "OFFBOARD"}
LANDING = ("LAND", "AUTO.LAND")
COPTER_BRAKE = FlightMode("BRAKE", 17, (1.0, 17.0, 0.0))
#: The mode the ground station switches to (both hold position by themselves).
GCS_MODE = {ARDUPILOT: COPTER_BRAKE, PX4: PX4_AUTO_LOITER}
#: MAV_CMD_INJECT_FAILURE, FAILURE_UNIT_SYSTEM_BATTERY, FAILURE_TYPE_OK / _OFF.
INJECT_FAILURE, BATTERY, FAILURE_OK, FAILURE_OFF = 420, 100, 0, 1


@dataclass
class Flight:
    """What one firmware's flight left behind (monotonic seconds).

    Attributes:
        autopilot: which firmware.
        marks: when each step began or ended (see the module).
        failure: why the flight stopped early ("" if it did not).
        received: every downlink message the pilot got, with arrival times.
        modes: the firmware's ``(t, mode, armed)`` at every change (observer).
        fixes: the firmware's own positions (observer).
        texts: the firmware's STATUSTEXTs (observer).
        statuses: ``(t, /status)`` every quarter second: what the machine shows.
        realtime: ``(t, the firmware's clock)``: how far it kept real time.
        setpoints: every setpoint the daemon sent (from its flight log).
        wall_offset_s: wall time minus monotonic time (flight-log stamps).
        error_lines: the daemon's ERROR lines.
        daemon_log: the daemon's last lines.
        firmware_log: the firmware's last console lines.
    """

    autopilot: Autopilot
    marks: dict[str, float] = field(default_factory=dict)
    failure: str = ""
    received: list[Received] = field(default_factory=list)
    modes: list[tuple[float, str, bool]] = field(default_factory=list)
    fixes: list[Fix] = field(default_factory=list)
    texts: list[tuple[float, str]] = field(default_factory=list)
    statuses: list[tuple[float, dict[str, Any]]] = field(default_factory=list)
    realtime: list[tuple[float, float]] = field(default_factory=list)
    setpoints: list[SentSetpoint] = field(default_factory=list)
    wall_offset_s: float = 0.0
    error_lines: list[str] = field(default_factory=list)
    daemon_log: str = ""
    firmware_log: str = ""

    def mark(self, name: str, at: float | None = None) -> float:
        """Note when ``name`` happened (now by default); return it."""
        self.marks[name] = time.monotonic() if at is None else at
        return self.marks[name]

    def states(
        self, after: float, before: float = math.inf
    ) -> list[tuple[float, StateReport]]:
        """Return the state messages that arrived in ``[after, before)``."""
        return [
            (r.at, r.message)
            for r in self.received
            if isinstance(r.message, StateReport) and after <= r.at < before
        ]

    def said(
        self, fragment: str, after: float, before: float = math.inf
    ) -> tuple[float, StateReport] | None:
        """Return the first state message containing ``fragment`` in the window."""
        return next(
            ((t, m) for t, m in self.states(after, before) if fragment in m.message),
            None,
        )

    def alarm(self, after: float) -> float | None:
        """Return when the first alarm cue came after ``after``."""
        return next(
            (
                r.at
                for r in self.received
                if r.at >= after
                and isinstance(r.message, Haptic)
                and r.message.kind == "alarm"
            ),
            None,
        )

    def moving_setpoints(self, after: float, before: float) -> int:
        """Return how many non-zero setpoints the daemon sent in ``[after, before]``."""
        lo, hi = after + self.wall_offset_s, before + self.wall_offset_s
        return sum(1 for s in self.setpoints if lo <= s.wall_s <= hi and not s.is_zero)

    def mode_at(self, t_s: float) -> str:
        """Return the firmware's mode at ``t_s``."""
        names = [m for t, m, _ in self.modes if t <= t_s]
        return names[-1] if names else ""

    def mode_change(self, after: float, to: str | None = None) -> tuple[float, str]:
        """Return when and to what the firmware changed mode after ``after``.

        Raises:
            AssertionError: it did not (to ``to``, if given).
        """
        before = self.mode_at(after)
        for t, m, _ in self.modes:
            if t > after and m != before and (to is None or m == to):
                return t, m
        raise AssertionError(f"no mode change after {after:.1f} (to {to})")

    def window(self, after: float, before: float) -> list[Fix]:
        """Return the firmware's fixes in ``[after, before]``."""
        return [f for f in self.fixes if after <= f.t_s <= before]

    def realtime_factor(self, after: float, before: float) -> float:
        """Return the firmware's clock rate against the wall in the window."""
        inside = [(t, c) for t, c in self.realtime if after <= t <= before and c > 0]
        if len(inside) < 2 or inside[-1][0] - inside[0][0] < 1.0:
            return math.nan
        (t0, c0), (t1, c1) = inside[0], inside[-1]
        return (c1 - c0) / (t1 - t0)


# -- the steps -------------------------------------------------------------------


def _said(pilot: ScriptedPilot, fragment: str, after: float) -> bool:
    return any(
        r.at >= after
        and isinstance(r.message, StateReport)
        and fragment in r.message.message
        for r in pilot.received
    )


async def _wait(
    pilot: ScriptedPilot, condition: Callable[[], bool], timeout_s: float, what: str
) -> None:
    """Keep the arm still (streaming) until ``condition()``."""
    await pilot.until(lambda _: condition(), timeout_s, what)


async def _fly_forward(pilot: ScriptedPilot, seconds: float) -> None:
    """Tilt forward and hold it (the vehicle flies at 0.7-0.8 m/s)."""
    await pilot.tilt(roll_rad=TILT_RAD, ramp_s=0.4, hold_s=seconds, back=False)


async def _fly_forward_until(
    pilot: ScriptedPilot, condition: Callable[[], bool], timeout_s: float, what: str
) -> None:
    """Keep the forearm tilted forward until ``condition()``."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise PilotError(f"timed out after {timeout_s:g} s flying until {what}")
        await pilot.send(pilot.motion.hold(0.1, roll_rad=TILT_RAD))


async def _level(pilot: ScriptedPilot) -> None:
    await pilot.send(pilot.motion.untilt(roll_rad=TILT_RAD, ramp_s=0.4))
    await pilot.still(0.5)


async def _teleoperate(rig: FirmwareRig, pilot: ScriptedPilot, f: Flight) -> None:
    """Back to Teleoperated with gestures (after a hold nobody asked for too)."""
    await to_teleoperation(pilot, rig.status, timeout_s=60)


async def _follows(pilot: ScriptedPilot, f: Flight, name: str) -> None:
    """Fly forward for 2 s and back to rest (the firmware must follow)."""
    f.mark(name)
    await _fly_forward(pilot, 2.0)
    f.mark(f"{name}-end")
    await _level(pilot)
    await pilot.still(1.0)


async def _circle_asks(pilot: ScriptedPilot, f: Flight, name: str) -> None:
    """Circle, as the pilot would, until the daemon answers for the vehicle."""
    circle = f.mark(name)
    await pilot.command(
        "circle_cw",
        lambda p: _said(p, "refused", circle) or p.state == "teleoperated",
        "Circle -> guided control asked for",
        attempts=3,
    )


async def _cut(rig: FirmwareRig, pilot: ScriptedPilot, f: Flight) -> None:
    """H10: the daemon's MAVLink link is cut both ways in flight, then restored."""
    await _fly_forward(pilot, 1.5)
    f.mark("cut", rig.link.set_cut(True))
    await pilot.send(pilot.motion.hold(CUT_S[f.autopilot], roll_rad=TILT_RAD))
    restore = f.mark("restore", rig.link.set_cut(False))
    await _level(pilot)
    await _wait(pilot, lambda: _said(pilot, "restored", restore), 10, "the link back")
    await pilot.still(1.0)
    await _teleoperate(rig, pilot, f)
    f.mark("cut-recovered")
    await _follows(pilot, f, "after-cut")


async def _drop(rig: FirmwareRig, pilot: ScriptedPilot, f: Flight) -> None:
    """H12 / H11: the setpoints stop reaching the firmware; the rest passes."""
    await _teleoperate(rig, pilot, f)
    await _fly_forward(pilot, 1.5)
    start = f.mark("drop")
    rig.link.drop_setpoints = True
    await _fly_forward_until(
        pilot, lambda: _said(pilot, "ignores the setpoints", start), 15, "told"
    )
    await _level(pilot)
    if f.autopilot is PX4:
        await _circle_asks(pilot, f, "drop-circle")  # no setpoints: refused
        await pilot.still(0.5)
    f.mark("drop-end")
    rig.link.drop_setpoints = False
    await pilot.still(1.0)
    await _teleoperate(rig, pilot, f)
    f.mark("drop-recovered")
    await _follows(pilot, f, "after-drop")


async def _gcs(rig: FirmwareRig, pilot: ScriptedPilot, f: Flight) -> None:
    """H13: flying forward, a ground station switches the firmware's mode."""
    await _teleoperate(rig, pilot, f)
    await _fly_forward(pilot, 1.5)
    f.mark("gcs")
    rig.gcs.set_mode(GCS_MODE[f.autopilot])
    await pilot.send(pilot.motion.hold(3.0, roll_rad=TILT_RAD))
    await _level(pilot)
    f.mark("gcs-end")
    await _teleoperate(rig, pilot, f)
    f.mark("gcs-recovered")
    await _follows(pilot, f, "after-gcs")


async def _climb_back(rig: FirmwareRig, pilot: ScriptedPilot, f: Flight) -> None:
    """PX4 lost height in its failsafes: Fly up back to PX4_CLIMB_BACK_M."""
    fw = rig.fw.observer
    if f.autopilot is not PX4 or fw.height_m >= PX4_CLIMB_BACK_M:
        return
    await _teleoperate(rig, pilot, f)
    f.mark("climb")
    await pilot.command("up", lambda p: p.state == "fly_up", "Up -> Fly up")
    await _wait(pilot, lambda: fw.height_m >= PX4_CLIMB_BACK_M, 20, "climbed back")
    await pilot.command("down", lambda p: p.state == "teleoperated", "Down -> back")
    f.mark("climb-end")


async def _battery(rig: FirmwareRig, pilot: ScriptedPilot, f: Flight) -> None:
    """H15: the firmware's low-battery failsafe in flight."""
    await _climb_back(rig, pilot, f)
    await _teleoperate(rig, pilot, f)
    gcs, fw = rig.gcs, rig.fw.observer
    if f.autopilot is ARDUPILOT:
        gcs.set_param("BATT_FS_LOW_ACT", 1)  # Land
        gcs.set_param("BATT_LOW_TIMER", 1)
        await pilot.still(1.0)
        f.mark("battery")
        gcs.set_param("SIM_BATT_VOLTAGE", 10.0)  # under BATT_LOW_VOLT, 10.5 V
    else:
        # PX4 compensates the voltage for the load: in flight an empty
        # simulated battery reads 10-15 %, above BAT_CRIT_THR (7 %), so the
        # critical level is raised to be crossed (its maximum is 0.25).
        gcs.set_param("COM_LOW_BAT_ACT", 2, integer=True)  # Land
        gcs.set_param("BAT_EMERGEN_THR", 0.1)
        gcs.set_param("BAT_CRIT_THR", 0.2)
        await pilot.still(1.0)
        f.mark("battery")
        gcs.command(INJECT_FAILURE, BATTERY, FAILURE_OFF, 0)
    start = f.marks["battery"]
    guided = GUIDED[f.autopilot]
    await _wait(pilot, lambda: fw.mode not in ("", guided), 30, "a failsafe")
    # PX4 holds for COM_FAIL_ACT_T first, then lands: wait for the landing.
    await _wait(pilot, lambda: fw.mode in LANDING, 20, "the failsafe's landing")
    await _wait(pilot, lambda: _said(pilot, "LAND", start), 10, "the landing told")
    f.mark("battery-landing")
    # Restore the battery (PX4 shuts itself down a minute after an empty
    # battery on the ground), then take guided control back.
    if f.autopilot is ARDUPILOT:
        gcs.set_param("SIM_BATT_VOLTAGE", 12.6)
    else:
        gcs.command(INJECT_FAILURE, BATTERY, FAILURE_OK, 0)
    await pilot.still(1.0)
    f.mark("battery-retake")
    await _teleoperate(rig, pilot, f)
    f.mark("battery-recovered")
    await _follows(pilot, f, "after-battery")


async def _gps(rig: FirmwareRig, pilot: ScriptedPilot, f: Flight) -> None:
    """H14 / H11: the GPS is lost in flight; guided control is refused."""
    await _teleoperate(rig, pilot, f)
    start = f.mark("gps")
    if f.autopilot is ARDUPILOT:
        rig.gcs.set_param("SIM_GPS1_ENABLE", 0)
    else:
        rig.gcs.set_param("SIM_GPS_USED", 2, integer=True)
    fw = rig.fw.observer
    guided = GUIDED[f.autopilot]
    await _wait(pilot, lambda: fw.mode not in ("", guided), 40, "a failsafe")
    await _wait(pilot, lambda: _said(pilot, "left", start), 10, "the daemon told")
    await pilot.still(0.5)
    await _circle_asks(pilot, f, "gps-circle")
    await _wait(pilot, lambda: not fw.armed, 90, "landed and disarmed")
    f.mark("gps-disarmed")
    await _wait(pilot, lambda: pilot.state == "autonomous", 10, "Autonomous")
    await pilot.still(1.0)
    up = f.mark("gps-up")
    await pilot.command(
        "up", lambda p: _said(p, "up refused", up), "Up refused", attempts=3
    )


STEPS = (_cut, _drop, _gcs, _battery, _gps)


async def _sample(rig: FirmwareRig, f: Flight) -> None:
    """Keep what the machine shows and the firmware's clock, every 0.25 s."""
    fw = rig.fw.observer
    while True:
        with contextlib.suppress(OSError):
            f.statuses.append((time.monotonic(), await rig.status()))
        f.realtime.append((fw.boot_seen_s, fw.boot_s))
        await asyncio.sleep(0.25)


async def fly(autopilot: Autopilot, directory: Path) -> Flight:
    """Fly the whole sequence on one firmware; return what it left behind."""
    f = Flight(autopilot, wall_offset_s=time.time() - time.monotonic())
    rig = FirmwareRig(autopilot.value, directory, sections(autopilot))
    try:
        async with rig, rig.pilot() as pilot:
            fw = rig.fw.observer
            f.received, f.modes, f.fixes, f.texts = (
                pilot.received,
                fw.modes,
                fw.fixes,
                fw.texts,
            )
            sampler = asyncio.create_task(_sample(rig, f))
            try:
                f.mark("start")
                await to_teleoperation(pilot, rig.status, timeout_s=150)
                f.mark("teleoperated")
                for step in STEPS:
                    await step(rig, pilot, f)
                f.mark("end")
            except (PilotError, AssertionError, TimeoutError) as e:
                f.failure = f"{type(e).__name__}: {e}"
            finally:
                sampler.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await sampler
                await pilot.still(1.2)  # the flight log flushes once a second
                f.firmware_log = rig.fw.log_tail(40)
            f.error_lines = list(rig.d.error_lines)
            f.daemon_log = rig.d.tail(80)
    except Exception as e:  # the rig itself: the firmware or the daemon
        f.failure = f.failure or f"{type(e).__name__}: {e}"
    with contextlib.suppress(OSError):
        f.setpoints = read_setpoints(rig.tlog_directory)
    return f


async def fly_named(autopilot: str, directory: str) -> Flight:
    """:func:`fly` with string arguments (the child process's entry point)."""
    return await fly(Autopilot(autopilot), Path(directory))


async def fly_in_process(autopilot: Autopilot, directory: Path) -> Flight:
    """Fly in a Python process of its own; return its :class:`Flight`.

    In one shared process two flights' pilots, relays and observers stalled
    each other's links for a second at a time on a loaded machine. The
    process (and the daemon it starts) runs without asyncio's debug mode, at
    the firmware harness's real-time priority (``tests/firmware/child.py``).
    """
    try:
        flight: Flight = await in_process(
            "tests.firmware.safety_flight:fly_named",
            [autopilot.value, str(directory)],
            directory,
        )
    except ChildFailed as e:
        return Flight(autopilot, failure=f"the flight process: {e}")
    return flight


# -- the figures -------------------------------------------------------------------

Figure = float | str | None
STOPPED_M_S = 0.3


def _since(at: float | None, start: float) -> float | None:
    return None if at is None else round(at - start, 2)


def _stopped(f: Flight, after: float, before: float) -> float | None:
    """Return when the firmware's speed first fell under STOPPED_M_S after moving."""
    moving = False
    for x in f.window(after, before):
        moving = moving or x.speed_m_s > STOPPED_M_S + 0.2
        if moving and x.speed_m_s < STOPPED_M_S:
            return x.t_s
    return None


def _first_mode(f: Flight, after: float, names: tuple[str, ...]) -> float | None:
    return next((t for t, m, _ in f.modes if t > after and m in names), None)


def _modes(f: Flight, after: float, before: float) -> list[str]:
    seen = [f.mode_at(after)] + [m for t, m, _ in f.modes if after < t <= before]
    return [m for i, m in enumerate(seen) if i == 0 or m != seen[i - 1]]


def _refusal(f: Flight, after: float) -> tuple[float | None, str]:
    """Return how long after Circle was taken the refusal came, and its text."""
    taken = next(
        (t for t, s in f.states(after) if s.gesture == "circle" and s.accepted), None
    )
    refused, text = _told(f, "refused", after)
    if taken is None or refused is None:
        return None, text
    return round(refused - taken, 2), text


def _told(f: Flight, fragment: str, after: float) -> tuple[float | None, str]:
    said = f.said(fragment, after)
    return (None, "") if said is None else (said[0], said[1].message)


def figures(f: Flight) -> dict[str, Figure]:
    """Return the flight's figures by name (seconds from each step's start)."""
    m, guided = f.marks, GUIDED[f.autopilot]
    out: dict[str, Figure] = {}
    if "cut-recovered" in m:
        cut, restore = m["cut"], m["restore"]
        lost, _ = _told(f, "vehicle link lost", cut)
        out["cut_lost_s"] = _since(lost, cut)
        out["cut_alarm_s"] = _since(f.alarm(cut), cut)
        said = f.said("vehicle link lost", cut)
        out["cut_state"] = said[1].state if said else None
        out["cut_moving_setpoints"] = (
            None if lost is None else f.moving_setpoints(lost, restore)
        )
        out["cut_restored_s"] = _since(_told(f, "restored", restore)[0], restore)
        out["cut_modes"] = " > ".join(_modes(f, cut, restore))
        out["cut_braked_s"] = _since(_stopped(f, cut, restore), cut)
        left = next(
            (t for t, n, _ in f.modes if cut < t <= restore and n != guided), None
        )
        out["cut_failsafe_s"] = _since(left, cut)
        back = _first_mode(f, restore - 0.5, (guided,)) if left else None
        out["cut_guided_again_s"] = _since(back, restore)
        heights = [x.height_m for x in f.window(cut, restore + 1.0)]
        out["cut_height_lost_m"] = (
            round(heights[0] - min(heights), 2) if heights else None
        )
        out["cut_recovered_s"] = _since(m["cut-recovered"], restore)
    if "drop-recovered" in m:
        drop = m["drop"]
        told, text = _told(f, "ignores the setpoints", drop)
        out["drop_told_s"] = _since(told, drop)
        out["drop_told"] = text
        out["drop_braked_s"] = _since(_stopped(f, drop, m["drop-end"]), drop)
        out["drop_modes"] = " > ".join(_modes(f, drop, m["drop-end"]))
        if "drop-circle" in m:
            out["drop_refused_s"], out["drop_refused"] = _refusal(f, m["drop-circle"])
    if "gcs-recovered" in m:
        gcs = m["gcs"]
        told, text = _told(f, "left", gcs)
        out["gcs_told_s"] = _since(told, gcs)
        out["gcs_told"] = text
        out["gcs_alarm_s"] = _since(f.alarm(gcs), gcs)
        out["gcs_fw_mode_s"] = _since(f.mode_change(gcs)[0], gcs)
        out["gcs_stopped_s"] = _since(_stopped(f, gcs, m["gcs-end"]), gcs)
        out["gcs_moving_setpoints"] = (
            None if told is None else f.moving_setpoints(told + 0.1, m["gcs-end"])
        )
        out["gcs_guided_again"] = f.mode_at(m["after-gcs-end"]) == guided
    if "battery-recovered" in m:
        battery = m["battery"]
        first = f.mode_change(battery)
        out["battery_failsafe_s"] = _since(first[0], battery)
        out["battery_modes"] = " > ".join(_modes(f, battery, m["battery-landing"]))
        landing = _first_mode(f, battery, LANDING)
        out["battery_landing_s"] = _since(landing, battery)
        out["battery_told_s"] = _since(_told(f, "left", battery)[0], first[0])
        out["battery_landing_told_s"] = (
            None if landing is None else _since(_told(f, "LAND", battery)[0], landing)
        )
        out["battery_guided_again"] = f.mode_at(m["after-battery-end"]) == guided
    if "gps-up" in m:
        gps = m["gps"]
        failsafe = f.mode_change(gps)
        out["gps_failsafe_s"] = _since(failsafe[0], gps)
        out["gps_failsafe_mode"] = failsafe[1]
        out["gps_told_s"] = _since(_told(f, "left", gps)[0], failsafe[0])
        out["gps_refused_s"], out["gps_refused"] = _refusal(f, m["gps-circle"])
        refused = f.said("refused", m["gps-circle"])
        alarm = None if refused is None else f.alarm(refused[0] - 0.05)
        out["gps_alarm_s"] = None if refused is None else _since(alarm, refused[0])
        out["gps_disarmed_s"] = _since(m["gps-disarmed"], failsafe[0])
        ground, _ = _told(f, "on the ground and disarmed", failsafe[0])
        out["gps_ground_told_s"] = _since(ground, m["gps-disarmed"])
        out["gps_up_refused"] = _told(f, "up refused", m["gps-up"])[1]
    return out
