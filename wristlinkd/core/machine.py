"""The seven-state interaction machine of the paper's Fig. 1, as one table.

:data:`TRANSITIONS` holds a row per (state, gesture) pair that does something
(SPEC "State machine"); every other pair is ignored and reported to the watch.
:data:`STATES` holds the per-state columns: what motion the state commands and
whether the vehicle is airborne in it. README's state diagram is generated
from these two tables (:func:`mermaid_diagram`).

Beyond the paper (its open questions, SPEC "What the paper leaves open"):

* A *phase* tracks what the vehicle is busy with (taking off, landing,
  flipping). Gestures during a phase are refused with a reason, and every
  phase has a deadline, so a lost acknowledgement cannot leave the machine
  stuck: flips end back in Teleoperated on completion, failure or timeout.
* Guards: take-off needs a ready vehicle ("waiting for position"); flips need
  the config switch, an autopilot that can flip and a minimum height.
* Safety inputs (:meth:`Machine.force_hold`, :meth:`Machine.force_land`) move
  the machine to a state the pilot can recover from; vehicle link loss holds.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum

from wristlinkd.core.control import Motion
from wristlinkd.core.effects import (
    Effect,
    Flip,
    Hold,
    Land,
    PushState,
    ReportStatus,
    Takeoff,
)
from wristlinkd.core.errors import UsageError
from wristlinkd.core.events import (
    CommandRejected,
    Event,
    FlipCompleted,
    FlipFailed,
    GestureRecognised,
    HoldRequested,
    LandingCompleted,
    LandingFailed,
    TakeoffCompleted,
    TakeoffFailed,
    TelemetryUpdated,
    VehicleLinkLost,
    VehicleLinkRestored,
    WatchLost,
    WatchRecovered,
)
from wristlinkd.core.machine_types import FlipDirection, Gesture, State
from wristlinkd.core.telemetry import VehicleTelemetry

__all__ = [
    "STATES",
    "TABLE",
    "TRANSITIONS",
    "Action",
    "Machine",
    "MachineSettings",
    "Phase",
    "StateSpec",
    "Transition",
    "mermaid_diagram",
]


class Action(StrEnum):
    """What the vehicle is asked to do when a transition fires."""

    TAKEOFF = "takeoff"
    LAND = "land"
    HOLD = "hold"
    ENGAGE = "engage"  # start teleoperation: zero yaw and tilt, retake guided control
    FLIP_LEFT = "flip_left"
    FLIP_RIGHT = "flip_right"


class Phase(StrEnum):
    """What the vehicle is busy with inside a state."""

    IDLE = "idle"
    TAKING_OFF = "taking_off"
    LANDING = "landing"
    FLIPPING = "flipping"


@dataclass(frozen=True, slots=True)
class StateSpec:
    """The columns of one state.

    Attributes:
        motion: what the state commands (``Motion.NONE`` outputs exactly zero).
        airborne: whether the vehicle flies in this state.
        what: what the vehicle does, in the paper's words.
    """

    motion: Motion
    airborne: bool
    what: str


STATES: Mapping[State, StateSpec] = {
    State.AUTONOMOUS: StateSpec(
        Motion.NONE, False, "its own controller; with none, it stays landed"
    ),
    State.HOVERING: StateSpec(Motion.NONE, True, "hold position"),
    State.TELEOPERATED: StateSpec(
        Motion.POSE, True, "direct control by the watch pose"
    ),
    State.FLY_UP: StateSpec(
        Motion.CLIMB, True, "climb at constant velocity, stop at hM"
    ),
    State.FLY_DOWN: StateSpec(
        Motion.DESCEND, True, "descend at constant velocity, stop at hm"
    ),
    State.LEFT_FLIP: StateSpec(Motion.MANOEUVRE, True, "a flip to the left"),
    State.RIGHT_FLIP: StateSpec(Motion.MANOEUVRE, True, "a flip to the right"),
}


@dataclass(frozen=True, slots=True)
class Transition:
    """One row of the table: ``source --gesture--> target``, doing ``action``."""

    source: State
    gesture: Gesture
    target: State
    action: Action | None
    what: str


_S, _G, _A = State, Gesture, Action

TRANSITIONS: tuple[Transition, ...] = (
    Transition(
        _S.AUTONOMOUS, _G.UP, _S.HOVERING, _A.TAKEOFF, "take off, reach a stable hover"
    ),
    Transition(_S.HOVERING, _G.DOWN, _S.AUTONOMOUS, _A.LAND, "land and stop"),
    Transition(
        _S.HOVERING,
        _G.CIRCLE,
        _S.TELEOPERATED,
        _A.ENGAGE,
        "direct control by the watch pose",
    ),
    Transition(_S.TELEOPERATED, _G.CIRCLE, _S.HOVERING, _A.HOLD, "hold position"),
    Transition(_S.TELEOPERATED, _G.UP, _S.FLY_UP, None, "climb at constant velocity"),
    Transition(_S.FLY_UP, _G.DOWN, _S.TELEOPERATED, None, "back to teleoperation"),
    Transition(
        _S.TELEOPERATED, _G.DOWN, _S.FLY_DOWN, None, "descend at constant velocity"
    ),
    Transition(_S.FLY_DOWN, _G.UP, _S.TELEOPERATED, None, "back to teleoperation"),
    Transition(
        _S.TELEOPERATED,
        _G.LEFT,
        _S.LEFT_FLIP,
        _A.FLIP_LEFT,
        "a flip, then back by itself",
    ),
    Transition(
        _S.TELEOPERATED,
        _G.RIGHT,
        _S.RIGHT_FLIP,
        _A.FLIP_RIGHT,
        "a flip, then back by itself",
    ),
)

TABLE: Mapping[tuple[State, Gesture], Transition] = {
    (t.source, t.gesture): t for t in TRANSITIONS
}
if len(TABLE) != len(TRANSITIONS):  # pragma: no cover - a table typo
    raise UsageError("duplicate (state, gesture) rows in TRANSITIONS")


def mermaid_diagram() -> str:
    """Return the state diagram, generated from the table, as Mermaid text."""
    lines = ["stateDiagram-v2", "    [*] --> autonomous"]
    for t in TRANSITIONS:
        lines.append(f"    {t.source.value} --> {t.target.value}: {t.gesture.value}")
    lines.append("    left_flip --> teleoperated: flip done")
    lines.append("    right_flip --> teleoperated: flip done")
    return "\n".join(lines)


@dataclass(frozen=True, slots=True)
class MachineSettings:
    """Guards and deadlines of the machine.

    Attributes:
        takeoff_height_m: height above home that Up takes off to.
        flips_enabled: the config switch (off by default: a flip loses ~4 m).
        flip_supported: whether the autopilot can flip (PX4 has no flip mode).
        flip_min_height_m: flips are refused below this height.
        takeoff_timeout_s: a take-off not confirmed by then has failed.
        landing_timeout_s: a landing not confirmed by then is assumed done.
        flip_timeout_s: a flip not finished by then ends (back to hold).
    """

    takeoff_height_m: float = 2.5
    flips_enabled: bool = False
    flip_supported: bool = True
    flip_min_height_m: float = 6.0
    takeoff_timeout_s: float = 60.0
    landing_timeout_s: float = 90.0
    flip_timeout_s: float = 6.0

    def __post_init__(self) -> None:
        for name in (
            "takeoff_height_m",
            "flip_min_height_m",
            "takeoff_timeout_s",
            "landing_timeout_s",
            "flip_timeout_s",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise UsageError(f"{name} must be finite and > 0, got {value}")


_PHASE_OF_ACTION = {
    Action.TAKEOFF: Phase.TAKING_OFF,
    Action.LAND: Phase.LANDING,
    Action.FLIP_LEFT: Phase.FLIPPING,
    Action.FLIP_RIGHT: Phase.FLIPPING,
}


class Machine:
    """The interaction state machine; time comes in as ``now`` (monotonic s)."""

    def __init__(self, settings: MachineSettings) -> None:
        self.settings = settings
        self.state = State.AUTONOMOUS
        self.phase = Phase.IDLE
        self.telemetry = VehicleTelemetry()
        self.link_ok = True
        self.last_gesture: Gesture | None = None
        self._phase_deadline = math.inf
        self._hold_after_flip = False
        self._engaged = 0  # count of entries into teleoperation (runner watches it)
        self._adoptable = True  # until the first command: adopt a flying vehicle

    @property
    def spec(self) -> StateSpec:
        """Return the current state's columns."""
        return STATES[self.state]

    @property
    def engagements(self) -> int:
        """Return how many times teleoperation has started (yaw-zero trigger)."""
        return self._engaged

    def next_deadline(self) -> float:
        """Return when :meth:`tick` next has work (``inf`` if never)."""
        return self._phase_deadline

    # -- inputs --------------------------------------------------------------

    def handle(self, event: Event, now: float) -> list[Effect]:
        """Apply one event; return the effects it asks for.

        Raises:
            UsageError: for an event type the machine does not know (a bug).
        """
        match event:
            case GestureRecognised():
                return self._gesture(event, now)
            case TelemetryUpdated(telemetry=telemetry):
                return self._telemetry(telemetry)
            case TakeoffCompleted(height_m=h):
                if self.phase is not Phase.TAKING_OFF:
                    return []
                self._end_phase()
                return self._say(f"hovering at {h:.1f} m")
            case TakeoffFailed(reason=reason):
                if self.phase is not Phase.TAKING_OFF:
                    return []
                self._end_phase()
                self.state = State.AUTONOMOUS
                return self._say(f"takeoff failed: {reason}", warning=True)
            case LandingCompleted():
                if self.phase is Phase.LANDING:
                    self._end_phase()
                    return self._say("landed")
                return []
            case LandingFailed(reason=reason):
                return self._landing_failed(reason)
            case FlipCompleted() | FlipFailed():
                return self._flip_ended(event)
            case CommandRejected(command=command, reason=reason):
                return self._rejected(command, reason)
            case VehicleLinkLost(reason=reason):
                return self._link_lost(reason)
            case VehicleLinkRestored():
                if self.link_ok:
                    return []
                self.link_ok = True
                return self._say("vehicle link restored")
            case WatchLost():
                return self.force_hold("watch lost", now)
            case WatchRecovered():
                return self._say("watch link restored")
            case HoldRequested(reason=reason):
                return self.force_hold(reason, now)
        raise UsageError(f"unknown event {event!r}")  # pragma: no cover

    def tick(self, now: float) -> list[Effect]:
        """Apply any deadline that has passed; return the effects."""
        if now < self._phase_deadline:
            return []
        phase = self.phase
        self._end_phase()
        if phase is Phase.TAKING_OFF:
            self.state = State.HOVERING if self.telemetry.airborne else State.AUTONOMOUS
            if self.state is State.HOVERING:
                return [
                    Hold(),
                    *self._say("takeoff not confirmed in time; holding", True),
                ]
            return self._say("takeoff timed out", warning=True)
        if phase is Phase.LANDING:
            return self._say("landing not confirmed in time", warning=True)
        # A flip that never reported back: return to a holding state.
        self.state = State.HOVERING
        return [Hold(), *self._say("flip timed out; holding", warning=True)]

    def force_hold(self, reason: str, now: float) -> list[Effect]:
        """Stop any motion now: moving states go to Hovering (safety policy)."""
        if self.phase is Phase.FLIPPING:
            self._hold_after_flip = True  # let the manoeuvre finish, then hold
            return self._say(f"{reason}: holding after the flip", warning=True)
        if self.spec.motion in (Motion.POSE, Motion.CLIMB, Motion.DESCEND):
            self.state = State.HOVERING
            return [Hold(), *self._say(f"{reason}: holding", warning=True)]
        return self._say(reason, warning=True)

    def force_land(self, reason: str, now: float) -> list[Effect]:
        """Land now if flying (the watch is gone for good)."""
        if not self.spec.airborne or self.phase in (Phase.LANDING, Phase.FLIPPING):
            return []
        self.state = State.AUTONOMOUS
        self._start_phase(Phase.LANDING, now)
        return [Land(), *self._say(f"{reason}: landing", warning=True)]

    # -- internals -----------------------------------------------------------

    def _say(
        self,
        message: str,
        warning: bool = False,
        *,
        gesture: Gesture | None = None,
        accepted: bool = True,
    ) -> list[Effect]:
        return [
            PushState(self.state, self.phase.value, gesture, accepted, message),
            ReportStatus(
                f"{self.state.value} ({self.phase.value}): {message}", warning
            ),
        ]

    def _refuse(self, gesture: Gesture, reason: str) -> list[Effect]:
        return self._say(
            f"{gesture.value} refused: {reason}", gesture=gesture, accepted=False
        )

    def _start_phase(self, phase: Phase, now: float) -> None:
        self.phase = phase
        timeout = {
            Phase.TAKING_OFF: self.settings.takeoff_timeout_s,
            Phase.LANDING: self.settings.landing_timeout_s,
            Phase.FLIPPING: self.settings.flip_timeout_s,
        }[phase]
        self._phase_deadline = now + timeout

    def _end_phase(self) -> None:
        self.phase = Phase.IDLE
        self._phase_deadline = math.inf

    def _gesture(self, event: GestureRecognised, now: float) -> list[Effect]:
        gesture = event.gesture
        self.last_gesture = gesture
        if not self.link_ok:
            return self._refuse(gesture, "vehicle link lost")
        if self.phase is not Phase.IDLE:
            return self._refuse(gesture, f"busy {self.phase.value.replace('_', ' ')}")
        row = TABLE.get((self.state, gesture))
        if row is None:
            return self._say(
                f"{gesture.value} does nothing in {self.state.value}",
                gesture=gesture,
                accepted=False,
            )
        refusal = self._guard(row)
        if refusal:
            return self._refuse(gesture, refusal)
        self._adoptable = False
        self.state = row.target
        effects: list[Effect] = []
        match row.action:
            case Action.TAKEOFF:
                effects.append(Takeoff(self.settings.takeoff_height_m))
            case Action.LAND:
                effects.append(Land())
            case Action.HOLD:
                effects.append(Hold())
            case Action.ENGAGE:
                # Hold also (re)takes guided / offboard control: if the pilot's
                # RC or a failsafe changed the mode, the setpoints that follow
                # would otherwise be ignored.
                effects.append(Hold())
                self._engaged += 1
            case Action.FLIP_LEFT:
                effects.append(Flip(FlipDirection.LEFT))
            case Action.FLIP_RIGHT:
                effects.append(Flip(FlipDirection.RIGHT))
        if row.action in _PHASE_OF_ACTION:
            self._start_phase(_PHASE_OF_ACTION[row.action], now)
        return [*effects, *self._say(row.what, gesture=gesture)]

    def _guard(self, row: Transition) -> str:
        """Return why a row may not fire now, or ``""``."""
        t = self.telemetry
        if row.action is Action.TAKEOFF and not t.ready:
            return f"vehicle not ready: {t.ready_reason}"
        if row.action in (Action.FLIP_LEFT, Action.FLIP_RIGHT):
            s = self.settings
            if not s.flip_supported:
                return "this autopilot has no flip mode"
            if not s.flips_enabled:
                return "flips are disabled in the configuration"
            if t.height_m is None or t.height_m < s.flip_min_height_m:
                return f"too low for a flip (needs {s.flip_min_height_m:.1f} m)"
        return ""

    def _flip_ended(self, event: FlipCompleted | FlipFailed) -> list[Effect]:
        if self.phase is not Phase.FLIPPING:
            return []
        self._end_phase()
        hold = self._hold_after_flip
        self._hold_after_flip = False
        self.state = State.HOVERING if hold else State.TELEOPERATED
        if self.state is State.TELEOPERATED:
            self._engaged += 1  # restart from rest with a fresh yaw zero
        effects: list[Effect] = [Hold()] if hold else []
        if isinstance(event, FlipFailed):
            return [*effects, *self._say(f"flip failed: {event.reason}", warning=True)]
        return [*effects, *self._say("flip done")]

    def _rejected(self, command: str, reason: str) -> list[Effect]:
        """The vehicle refused a hold (GUIDED / OFFBOARD), or ignores our setpoints.

        Either way it does not fly what the watch says (another mode: the RC
        pilot's, a failsafe's, a ground station's): a state that commands
        motion would be a lie, so the machine goes to Hovering and says why;
        Circle asks for guided control again. No Hold goes out here: it is
        what was refused, and resending it would loop.
        """
        # "setpoint": the silent-stop guard, or a mode change by someone else.
        what = (
            "vehicle ignores the setpoints"
            if command == "setpoint"
            else f"vehicle refused {command}"
        )
        if self.spec.motion in (Motion.POSE, Motion.CLIMB, Motion.DESCEND):
            self.state = State.HOVERING
            return self._say(f"{what}: {reason}; holding", warning=True)
        return self._say(f"{what}: {reason}", warning=True)

    def _landing_failed(self, reason: str) -> list[Effect]:
        """The vehicle refused to land: hold where it is, so Down can try again.

        Left in Autonomous (landing) the pilot could do nothing until the
        landing timeout while the vehicle hovered on.
        """
        if self.phase is not Phase.LANDING:
            return []
        self._end_phase()
        if not self.telemetry.airborne:
            return self._say(f"landing failed: {reason}", warning=True)
        self.state = State.HOVERING
        return [Hold(), *self._say(f"landing failed: {reason}; holding", True)]

    def _link_lost(self, reason: str) -> list[Effect]:
        if not self.link_ok:
            return []
        self.link_ok = False
        if self.spec.airborne and self.phase is not Phase.FLIPPING:
            self.state = State.HOVERING
            self._end_phase()
        return self._say(f"vehicle link lost ({reason})", warning=True)

    def _telemetry(self, telemetry: VehicleTelemetry) -> list[Effect]:
        self.telemetry = telemetry
        # Started (or restarted by systemd) while the vehicle flies: hold it
        # rather than pretend it is on the ground; Down lands, Circle engages.
        if (
            self._adoptable
            and self.state is State.AUTONOMOUS
            and self.phase is Phase.IDLE
            and telemetry.link_ok
            and telemetry.armed
            and telemetry.airborne
        ):
            self._adoptable = False
            self.state = State.HOVERING
            return [Hold(), *self._say("vehicle already flying: holding", warning=True)]
        # The vehicle landed by itself (its own failsafe, a crash): say so and
        # go back to the start, where Up takes off again.
        if (
            self.spec.airborne
            and self.phase is Phase.IDLE
            and telemetry.link_ok
            and not telemetry.armed
            and not telemetry.airborne
        ):
            self.state = State.AUTONOMOUS
            return self._say("vehicle is on the ground and disarmed", warning=True)
        return []
