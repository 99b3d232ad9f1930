"""The operations' steps, and which steps each operation takes on each autopilot.

A step is a generator: it yields what it waits for (:class:`Until` a
condition under a deadline, :class:`Send` a command until its COMMAND_ACK)
or an intent to carry out at once, and raises :class:`StepFailed` with the
words the daemon reports. :data:`TAKEOFF` and :data:`LAND` are the tables of
steps per flight stack; :class:`~wristlinkd.operations.machine.VehicleOperations`
runs them one after the other with the link's events and times.

What the autopilots need (FIRMWARE-NOTES.md, issue 5), enforced here:

* at least 1 s of setpoints before any switch into GUIDED / OFFBOARD;
* a take-off is reported only once the firmware says it is over: in the air
  (EXTENDED_SYS_STATE), no longer climbing, at the height (ArduCopter), or
  after PX4's own AUTO.TAKEOFF -> AUTO.LOITER, with a height tolerance that
  survives PX4's estimator (measured on PX4 v1.14 SIH: it hovers 0.4-1 m
  below the request). PX4's take-off altitude is AMSL: it is computed from
  the home PX4 sets when it arms. ArduCopter takes off without our
  setpoints (a velocity setpoint ends GUIDED's take-off sub-mode,
  ``mode_guided.cpp``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Generator, Mapping
from contextlib import suppress
from dataclasses import dataclass
from typing import TYPE_CHECKING

from wristlinkd.core.events import (
    FlipCompleted,
    LandingCompleted,
    TakeoffCompleted,
    VehicleEvent,
)
from wristlinkd.core.machine_types import FlipDirection
from wristlinkd.operations.intents import Action, Intent, Note, RcOverride
from wristlinkd.operations.modes import (
    COPTER_ALT_HOLD,
    COPTER_FLIP,
    COPTER_LAND,
    PX4_AUTO_LAND,
    PX4_AUTO_LOITER,
    PX4_AUTO_TAKEOFF,
    Autopilot,
    FlightMode,
)
from wristlinkd.operations.telemetry import MAV_LANDED_STATE_IN_AIR

if TYPE_CHECKING:
    from wristlinkd.operations.machine import VehicleOperations

__all__ = [
    "LAND",
    "MIN_STREAM_BEFORE_MODE_S",
    "TAKEOFF",
    "TELEMETRY_RATES_HZ",
    "Flow",
    "Send",
    "StepFailed",
    "Until",
]

#: Setpoints must have streamed this long before a switch into GUIDED /
#: OFFBOARD (PX4 refuses OFFBOARD without a stream; issue 5 asks >= 1 s).
MIN_STREAM_BEFORE_MODE_S = 1.0
#: Stream this much longer than MIN_STREAM_BEFORE_MODE_S (link jitter).
_STREAM_MARGIN_S = 0.1
#: A take-off is complete within this of the requested height (the larger of
#: the two; ArduCopter's take-off to 5 m ends at 4.75 m, FIRMWARE-NOTES.md)...
_TAKEOFF_MARGIN_M = 0.25
_TAKEOFF_MARGIN_RATIO = 0.1
#: ...once it climbs slower than this.
_TAKEOFF_SETTLED_M_S = 0.3
#: Once PX4 has flown AUTO.TAKEOFF -> AUTO.LOITER by itself, its height may
#: be this far below the request: it ends the take-off within
#: NAV_MC_ALT_RAD (0.8 m) and holds there, it sets its home again where it
#: detects the take-off (0.2 m up), and its estimate drifts by tenths of a
#: metre (measured on PX4 v1.14 SIH: 1.5-2.1 m for 2.5 m). The firmware's word
#: ends the take-off; the height only has to be at least the larger of
#: ``target - _TAKEOFF_DRIFT_M`` and half the target.
_TAKEOFF_DRIFT_M = 1.5
#: How long to wait after arming for telemetry carrying the new home.
_FRESH_HOME_WAIT_S = 1.0

CMD_NAV_TAKEOFF = 22
CMD_DO_SET_MODE = 176
CMD_ARM_DISARM = 400
CMD_SET_MESSAGE_INTERVAL = 511
#: The telemetry asked for with MAV_CMD_SET_MESSAGE_INTERVAL, by message id.
TELEMETRY_RATES_HZ: dict[int, float] = {
    1: 2.0,  # SYS_STATUS: battery, PX4's pre-arm bit
    30: 20.0,  # ATTITUDE: yaw for SPEC eq. 2
    32: 10.0,  # LOCAL_POSITION_NED
    33: 5.0,  # GLOBAL_POSITION_INT: height above home
    85: 4.0,  # POSITION_TARGET_LOCAL_NED: the silent-stop guard
    242: 0.5,  # HOME_POSITION
    245: 2.0,  # EXTENDED_SYS_STATE: landed state
}
#: ArduPilot only: EKF_STATUS_REPORT, the readiness signal.
ARDUPILOT_RATES_HZ = {193: 2.0}

#: RC_CHANNELS_OVERRIDE sticks (us). ArduCopter flips left when the roll
#: stick is left of centre at FLIP's start (mode_flip.cpp); this is a small
#: deflection, well under 40 degrees.
RC_MID_US = 1500
RC_ROLL_LEFT_US = 1400


class StepFailed(Exception):
    """A step failed; the text becomes the event's reason."""


@dataclass(frozen=True, slots=True)
class Until:
    """Wait until ``predicate()`` (it may raise :class:`StepFailed`).

    Fails with "timed out after ... s <what>" (or ``timeout_reason``) at the
    deadline, and with "vehicle link lost while <what>" if ``needs_link``.
    """

    predicate: Callable[[], bool]
    timeout_s: float
    what: str
    needs_link: bool = True
    timeout_reason: str = ""


@dataclass(frozen=True, slots=True)
class Send:
    """Send a command and wait for its acceptance (:class:`StepFailed` if not)."""

    name: str
    command: int
    params: tuple[float, ...]
    action: Action | None = None


Wait = Until | Send | Intent
#: A step: what it waits for, in order.
Flow = Generator[Wait, None, None]
#: An operation: its steps, then the event that reports its success (or none).
Operation = Generator[Wait, None, VehicleEvent | None]
Step = Callable[["VehicleOperations"], Flow]


# -- the building blocks ---------------------------------------------------------


def params(ops: VehicleOperations, *used: float) -> tuple[float, ...]:
    """Return seven COMMAND_LONG params: ``used`` then NaN (PX4) or 0."""
    unused = math.nan if ops.px4 else 0.0
    return (*used, *([unused] * (7 - len(used))))


def wait_stream(ops: VehicleOperations) -> Flow:
    """Wait until setpoints have streamed for MIN_STREAM_BEFORE_MODE_S.

    A margin covers the link's jitter, so the vehicle too has seen the full
    second.
    """
    needed = MIN_STREAM_BEFORE_MODE_S + _STREAM_MARGIN_S
    yield Until(
        lambda: ops.stream.streamed_for(ops.now) >= needed,
        needed + 2.0,
        "for the setpoint stream",
        needs_link=False,
        timeout_reason=(
            "no setpoint stream: setpoints must stream for "
            f"{MIN_STREAM_BEFORE_MODE_S:.0f} s before a switch to {ops.guided.name}"
        ),
    )


def set_mode(
    ops: VehicleOperations,
    mode: FlightMode,
    *,
    confirm: bool = True,
    action: Action | None = None,
) -> Flow:
    """Switch mode (DO_SET_MODE); with ``confirm``, wait for a heartbeat."""
    t = ops.tracker
    if t.custom_mode == mode.custom_mode:
        return
    if mode.custom_mode == ops.guided.custom_mode:
        yield from wait_stream(ops)
    seen = ops.heartbeats
    yield Send(
        f"set mode {mode.name}", CMD_DO_SET_MODE, params(ops, *mode.params), action
    )
    if confirm:
        yield Until(
            lambda: ops.heartbeats > seen and t.custom_mode == mode.custom_mode,
            ops.confirm_s,
            f"for {mode.name} in the heartbeat",
        )


def guided(ops: VehicleOperations) -> Flow:
    """Switch to the mode that follows our setpoints (GUIDED / OFFBOARD)."""
    yield from set_mode(ops, ops.guided)


def loiter(ops: VehicleOperations) -> Flow:
    """PX4: AUTO.LOITER (MAVSDK's hold); ArduCopter: GUIDED, which holds."""
    if ops.px4:
        yield from set_mode(ops, PX4_AUTO_LOITER, action=Action.HOLD)
    else:
        yield from guided(ops)


def arm(ops: VehicleOperations) -> Flow:
    """Arm, and wait for a heartbeat that shows it."""
    t = ops.tracker
    if t.armed:
        return
    seen = ops.heartbeats
    yield Send("arm", CMD_ARM_DISARM, params(ops, 1.0, 0.0), Action.ARM)
    yield Until(
        lambda: ops.heartbeats > seen and t.armed,
        ops.confirm_s,
        "for the heartbeat to show armed",
    )


def land_mode(ops: VehicleOperations) -> Flow:
    """Switch to the landing mode (MAVSDK: its land action, not confirmed)."""
    if ops.config.land_by_action:
        mode = PX4_AUTO_LAND
        yield Send("land", CMD_DO_SET_MODE, params(ops, *mode.params), Action.LAND)
        return
    yield from set_mode(ops, PX4_AUTO_LAND if ops.px4 else COPTER_LAND)


def request_telemetry(ops: VehicleOperations) -> Flow:
    """Ask for every message the link reads, at its rate (once per link-up)."""
    rates = dict(TELEMETRY_RATES_HZ)
    if not ops.px4:
        rates.update(ARDUPILOT_RATES_HZ)
    refused = []
    for msg_id, hz in rates.items():
        # param7 = 0: the response goes to the flight stack's default.
        values = (*params(ops, float(msg_id), 1e6 / hz)[:6], 0.0)
        try:
            yield Send(f"message interval {msg_id}", CMD_SET_MESSAGE_INTERVAL, values)
        except StepFailed as e:
            refused.append(str(e))
    if refused:
        yield Note(20, "telemetry requests not granted: " + "; ".join(refused))


# -- take-off --------------------------------------------------------------------


@dataclass(slots=True)
class Climb:
    """A take-off's target and what has been seen on the way up."""

    target_m: float
    armed_s: float = -math.inf
    seen_takeoff_mode: bool = False

    @property
    def reached_m(self) -> float:
        """Return the height that counts as arrived (the usual tolerance)."""
        margin = max(_TAKEOFF_MARGIN_M, _TAKEOFF_MARGIN_RATIO * self.target_m)
        return self.target_m - margin

    @property
    def drifted_m(self) -> float:
        """Return the height enough after PX4's own AUTO.TAKEOFF -> LOITER."""
        return max(self.target_m - _TAKEOFF_DRIFT_M, 0.5 * self.target_m)


def climbed(ops: VehicleOperations, climb: Climb) -> bool:
    """Return whether the take-off is over: at height, no longer climbing.

    The autopilot's own take-off is over then (PX4 also leaves AUTO.TAKEOFF),
    so nothing cuts it short.
    """
    t = ops.tracker
    h = t.height_m(ops.now)
    if not t.armed:
        raise StepFailed("disarmed during takeoff")
    if ops.px4 and t.mode == PX4_AUTO_TAKEOFF.name:
        climb.seen_takeoff_mode = True
        return False
    v = t.velocity_ned_m_s
    settled = v is None or abs(v[2]) < _TAKEOFF_SETTLED_M_S
    in_air = (
        t.landed_state == MAV_LANDED_STATE_IN_AIR
        if t.landed_state is not None
        else t.airborne(ops.now)
    )
    if h is None or not (settled and in_air):
        return False
    if not ops.px4:
        return h >= climb.reached_m
    if t.mode != PX4_AUTO_LOITER.name:
        return False
    return h >= (climb.drifted_m if climb.seen_takeoff_mode else climb.reached_m)


def _px4_takeoff_command(ops: VehicleOperations, climb: Climb) -> Flow:
    # PX4's NAV_TAKEOFF altitude is AMSL (NaN: MIS_TAKEOFF_ALT). PX4 moves its
    # home while disarmed and sets it again where it arms (half a metre apart
    # on SIH): take the home current now, from a GLOBAL_POSITION_INT that came
    # after the arming.
    t = ops.tracker
    armed_s = climb.armed_s
    with suppress(StepFailed):
        yield Until(
            lambda: t.global_time_s > armed_s,
            _FRESH_HOME_WAIT_S,
            "for the home set at arming",
        )
    home = t.global_home_amsl_m if t.global_home_amsl_m is not None else t.home_amsl_m
    amsl = math.nan if home is None else home + climb.target_m
    yield Send("takeoff", CMD_NAV_TAKEOFF, params(ops, *([math.nan] * 6), amsl))


def _wait_climbed(ops: VehicleOperations, climb: Climb) -> Flow:
    yield Until(
        lambda: climbed(ops, climb),
        ops.config.takeoff_timeout_s,
        f"climbing to {climb.target_m:.1f} m",
    )


def _px4_takeoff(ops: VehicleOperations, climb: Climb) -> Flow:
    if not ops.tracker.armed:
        # After a failsafe PX4 sits in POSCTL, where arming without stick
        # input is refused ("No manual control input", PX4 PR 20695): arm in
        # Hold (AUTO.LOITER) instead.
        yield from loiter(ops)
    yield from arm(ops)
    climb.armed_s = ops.now
    yield from _px4_takeoff_command(ops, climb)
    yield from _wait_climbed(ops, climb)
    yield from guided(ops)


def _copter_takeoff(ops: VehicleOperations, climb: Climb) -> Flow:
    yield from guided(ops)
    yield from arm(ops)
    # A velocity setpoint would end GUIDED's take-off sub-mode: none until
    # the climb is over (mode_guided.cpp).
    ops.suppress_setpoints = True
    try:
        params_ = params(ops, *([0.0] * 6), climb.target_m)  # metres above home
        yield Send("takeoff", CMD_NAV_TAKEOFF, params_)
        yield from _wait_climbed(ops, climb)
    finally:
        ops.suppress_setpoints = False


#: The take-off's steps per flight stack, after the checks of :func:`takeoff`.
TAKEOFF: Mapping[Autopilot, Callable[[VehicleOperations, Climb], Flow]] = {
    Autopilot.PX4: _px4_takeoff,
    Autopilot.ARDUPILOT: _copter_takeoff,
}


def takeoff(ops: VehicleOperations, height_m: float) -> Operation:
    """Take off to ``height_m``; the result is the height reached."""
    t = ops.tracker
    if not ops.link_ok:
        raise StepFailed("vehicle link lost")
    height = t.height_m(ops.now)
    if t.armed and t.airborne(ops.now) and height is not None and height > 0.5:
        # Already up (the daemon restarted in flight): take control.
        yield from guided(ops)
        return TakeoffCompleted(height)
    ready, reason = t.readiness()
    if not ready:
        raise StepFailed(f"vehicle not ready: {reason}")
    target = max(0.5, height_m) if math.isfinite(height_m) else 0.5
    yield from TAKEOFF[ops.config.autopilot](ops, Climb(target))
    final = t.height_m(ops.now)
    return TakeoffCompleted(final if final is not None else target)


# -- landing, hold, loiter -------------------------------------------------------


def _wait_disarmed(ops: VehicleOperations) -> Flow:
    t = ops.tracker
    yield Until(lambda: not t.armed, ops.config.landing_timeout_s, "landing")


#: The landing's steps per flight stack (the same on both: its mode differs).
LAND: Mapping[Autopilot, tuple[Step, ...]] = {
    Autopilot.PX4: (land_mode, _wait_disarmed),
    Autopilot.ARDUPILOT: (land_mode, _wait_disarmed),
}


def land(ops: VehicleOperations) -> Operation:
    """Land and wait for the disarm (at once if already on the ground)."""
    t = ops.tracker
    if not t.armed and not t.airborne(ops.now):
        return LandingCompleted()
    for step in LAND[ops.config.autopilot]:
        yield from step(ops)
    return LandingCompleted()


def hold(ops: VehicleOperations) -> Flow:
    """Take control (GUIDED / OFFBOARD) if flying; the core streams zeros."""
    if ops.tracker.armed:
        yield from guided(ops)


def loiter_if_armed(ops: VehicleOperations) -> Flow:
    """Hand over to the autopilot's own position hold (shutdown)."""
    if ops.tracker.armed:
        yield from loiter(ops)


# -- the flip (ArduCopter) -------------------------------------------------------


def flip(ops: VehicleOperations, direction: FlipDirection) -> Operation:
    """Check, then fly an ArduCopter flip from GUIDED and back."""
    s = ops.config
    t = ops.tracker
    if ops.px4:
        raise StepFailed("PX4 has no flip mode")
    if not s.flips_enabled:
        raise StepFailed("flips are disabled in the configuration")
    height = t.height_m(ops.now)
    if not (t.armed and t.airborne(ops.now)):
        raise StepFailed("not flying")
    if height is None or height < s.flip_min_height_m:
        raise StepFailed(f"too low for a flip (needs {s.flip_min_height_m:.1f} m)")
    if t.custom_mode != ops.guided.custom_mode:
        raise StepFailed(f"not in GUIDED (in {t.mode})")
    ops.flipping = True
    try:
        if not s.flips_by_rc:
            raise StepFailed("this backend cannot fly ArduCopter flips")
        yield from _rc_flip(ops, direction)
    finally:
        ops.flipping = False
    return FlipCompleted(direction)


def _rc_flip(ops: VehicleOperations, direction: FlipDirection) -> Flow:
    """GUIDED -> ALT_HOLD -> FLIP -> (ALT_HOLD by itself) -> GUIDED on RC sticks.

    RC_CHANNELS_OVERRIDE from the GCS's system id (ArduPilot takes overrides
    only from ``SYSID_MYGCS``), released with zeros at the end.
    """
    t = ops.tracker
    step_s = ops.config.flip_step_timeout_s
    done = False
    # Throttle at mid before ALT_HOLD, or it descends (FIRMWARE-NOTES).
    yield RcOverride(RC_MID_US)
    try:
        yield from set_mode(ops, COPTER_ALT_HOLD)
        if direction is FlipDirection.LEFT:
            yield RcOverride(RC_ROLL_LEFT_US)
        seen = ops.heartbeats
        yield from set_mode(ops, COPTER_FLIP, confirm=False)
        yield RcOverride(RC_MID_US)
        # Every heartbeat after FLIP's ack shows FLIP until the roll ends;
        # then ArduCopter returns to ALT_HOLD by itself (~1.2 s).
        yield Until(
            lambda: ops.heartbeats > seen and t.custom_mode != COPTER_FLIP.custom_mode,
            step_s,
            "waiting for the flip to end",
        )
        if t.custom_mode != COPTER_ALT_HOLD.custom_mode:
            raise StepFailed(f"the flip ended in {t.mode}, not ALT_HOLD")
        yield from guided(ops)
        done = True
    finally:
        if not ops.closed:
            yield RcOverride(None)
            if not done and ops.link_ok and t.custom_mode != ops.guided.custom_mode:
                # Best effort: back under guided control before reporting.
                with suppress(StepFailed):
                    yield from guided(ops)
