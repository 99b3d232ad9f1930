"""The pilot session: machine, control law, haptics and the safety policy.

The control task owns one :class:`Runner` and calls it with plain values:

* :meth:`Runner.on_sample` for every valid watch sample (``now`` = arrival);
* :meth:`Runner.on_event` for vehicle events and hold requests;
* :meth:`Runner.tick` whenever :meth:`Runner.next_deadline` passes; every
  tick returns exactly one :class:`StreamSetpoint`, recomputed from the state.

Safety policy (STYLE.md section 5, issue "Foundation"):

1. Setpoints stream at no less than ``setpoint_rate_hz``; a fresh sample
   brings the next tick forward, never above ``max_setpoint_rate_hz``.
2. No fresh valid sample for ``watch_timeout_s`` -> hold (zero velocity and
   yaw rate) and an alarm cue; still lost after ``land_after_s`` -> land.
3. Vehicle link lost -> alarm cue, Hovering (the pilot re-engages with Circle).
4. Motionless states output exactly zero (a column of the machine's table).
5. A bug in a tick is caught: the hold setpoint is emitted without calling the
   recogniser or the control law, and the failsafe latches until the pilot
   re-engages teleoperation.
"""

from __future__ import annotations

import math
import traceback
from collections.abc import Mapping
from dataclasses import dataclass, field

from wristlinkd.core.control import ControlLaw, ControlSettings, EnvelopeSettings
from wristlinkd.core.effects import (
    ZERO_SETPOINT,
    Effect,
    Hold,
    Land,
    PushHaptic,
    ReportFault,
    ReportStatus,
    SetpointFlu,
    StreamSetpoint,
)
from wristlinkd.core.errors import UsageError
from wristlinkd.core.events import (
    Event,
    FlipFailed,
    GestureRecognised,
    LandingFailed,
    TakeoffFailed,
    TelemetryUpdated,
    VehicleLinkLost,
    WatchLost,
    WatchRecovered,
)
from wristlinkd.core.haptics import CueKind, HapticSettings, continuous_cue
from wristlinkd.core.machine import STATES, Machine, MachineSettings, Phase
from wristlinkd.core.machine_types import Gesture, State
from wristlinkd.core.recogniser import Detection, Recogniser
from wristlinkd.core.signals import Euler, SignalFrame

__all__ = [
    "DEFAULT_GESTURE_MAP",
    "Runner",
    "RunnerSettings",
    "RunnerStatus",
    "SafetySettings",
]

#: Recogniser labels mapped to machine gestures when the config says nothing.
DEFAULT_GESTURE_MAP: tuple[tuple[str, Gesture], ...] = (
    ("up", Gesture.UP),
    ("down", Gesture.DOWN),
    ("left", Gesture.LEFT),
    ("right", Gesture.RIGHT),
    ("circle", Gesture.CIRCLE),
    ("circle_cw", Gesture.CIRCLE),
    ("circle_ccw", Gesture.CIRCLE),
)

#: Setpoint-rate ceiling: MAVLink offboard streams above 50 Hz gain nothing.
HARD_MAX_SETPOINT_RATE_HZ = 50.0


@dataclass(frozen=True, slots=True)
class SafetySettings:
    """Deadlines of the watch-loss policy.

    Attributes:
        watch_timeout_s: no fresh valid sample this long -> hold.
        land_after_s: still no sample this long after the hold -> land.
    """

    watch_timeout_s: float = 0.3
    land_after_s: float = 10.0

    def __post_init__(self) -> None:
        if not (
            math.isfinite(self.watch_timeout_s) and 0.02 <= self.watch_timeout_s <= 5.0
        ):
            raise UsageError("watch_timeout_s must be in [0.02, 5]")
        if not (math.isfinite(self.land_after_s) and self.land_after_s > 0.0):
            raise UsageError("land_after_s must be finite and > 0")


@dataclass(frozen=True, slots=True)
class RunnerSettings:
    """Everything a :class:`Runner` needs, as validated plain values."""

    control: ControlSettings = field(default_factory=ControlSettings)
    envelope: EnvelopeSettings = field(default_factory=EnvelopeSettings)
    haptics: HapticSettings = field(default_factory=HapticSettings)
    machine: MachineSettings = field(default_factory=MachineSettings)
    safety: SafetySettings = field(default_factory=SafetySettings)
    setpoint_rate_hz: float = 20.0
    max_setpoint_rate_hz: float = 50.0
    gesture_map: tuple[tuple[str, Gesture], ...] = DEFAULT_GESTURE_MAP

    def __post_init__(self) -> None:
        lo, hi = self.setpoint_rate_hz, self.max_setpoint_rate_hz
        if not (
            math.isfinite(lo)
            and math.isfinite(hi)
            and 0.0 < lo <= hi <= HARD_MAX_SETPOINT_RATE_HZ
        ):
            raise UsageError(
                "need 0 < setpoint_rate_hz <= max_setpoint_rate_hz <= "
                f"{HARD_MAX_SETPOINT_RATE_HZ}"
            )
        # The watch-loss hold must be reachable within one tick of its deadline.
        if self.safety.watch_timeout_s < 1.0 / lo:
            raise UsageError("watch_timeout_s must be at least one setpoint period")


@dataclass(frozen=True, slots=True)
class RunnerStatus:
    """A read-only snapshot for the status endpoint and the dashboard."""

    state: State
    phase: str
    last_gesture: Gesture | None
    last_detection: Detection | None
    scores: Mapping[str, float]
    threshold: float | None
    pose: Euler | None
    setpoint: SetpointFlu
    watch_lost: bool
    vehicle_link_ok: bool
    failsafe: bool
    haptic_level: float
    haptic_kind: str


class Runner:
    """One pilot session. Only the control task calls it; it reads no clock."""

    def __init__(
        self,
        settings: RunnerSettings,
        recogniser: Recogniser | None = None,
        control: ControlLaw | None = None,
        machine: Machine | None = None,
    ) -> None:
        self.settings = settings
        self.machine = machine or Machine(settings.machine)
        self.control = control or ControlLaw(settings.control, settings.envelope)
        self._recogniser = recogniser
        self._gesture_map: Mapping[str, Gesture] = dict(settings.gesture_map)
        self._pose: Euler | None = None
        self._last_sample_at: float | None = None
        self._sample_pending_at: float | None = None
        self._watch_lost = False
        self._lost_at = math.inf
        self._land_sent = False
        self._last_tick_at: float | None = None
        self._failsafe = False
        self._engagements_seen = 0
        self._ack_until = -math.inf
        self._cue_sent_at = -math.inf
        self._cue_level = 0.0
        self._cue_kind = CueKind.STOP
        self._alarm_at = -math.inf
        self.last_setpoint = ZERO_SETPOINT
        self.last_detection: Detection | None = None
        self.faults = 0

    # -- inputs --------------------------------------------------------------

    def on_sample(self, frame: SignalFrame, now: float) -> list[Effect]:
        """Take one fresh, valid watch sample that arrived at ``now``."""
        effects: list[Effect] = []
        self._last_sample_at = now
        self._pose = frame.orientation
        if self._sample_pending_at is None:
            self._sample_pending_at = now
        try:
            if self._watch_lost:
                self._watch_lost = False
                self._lost_at = math.inf
                self._land_sent = False
                effects += self.machine.handle(WatchRecovered(), now)
            if self._recogniser is not None:
                detection = self._recogniser.push(frame)
                if detection is not None:
                    effects += self._detected(detection, now)
        except Exception:
            effects += self._fault(now)
        return effects

    def watch_changed(self, now: float) -> list[Effect]:
        """Forget the gesture stream: another watch is now the pilot.

        Its clock and its half-made gesture have nothing to do with the
        previous watch's; the pose and the watch-loss deadline carry on.
        """
        if self._recogniser is None:
            return []
        try:
            self._recogniser.reset()
        except Exception:
            return self._fault(now)
        return []

    def on_event(self, event: Event, now: float) -> list[Effect]:
        """Take a vehicle event or a hold request.

        The pilot feels an alarm when the vehicle link goes, an operation
        fails, or the vehicle ends up on the ground by itself (its own
        failsafe, a reboot, a crash) while the pilot was flying it.
        """
        flying = STATES[self.machine.state].airborne
        try:
            effects = self.machine.handle(event, now)
            self._sync_engagement()
        except Exception:
            return self._fault(now)
        fell = (
            isinstance(event, TelemetryUpdated)
            and flying
            and self.machine.state is State.AUTONOMOUS
        )
        if fell or isinstance(
            event, VehicleLinkLost | TakeoffFailed | LandingFailed | FlipFailed
        ):
            effects += self._alarm(now, force=True)
        return effects

    def tick(self, now: float) -> list[Effect]:
        """Run one control tick; the last effect is always a StreamSetpoint."""
        dt = 0.0 if self._last_tick_at is None else max(0.0, now - self._last_tick_at)
        self._last_tick_at = now
        self._sample_pending_at = None
        effects: list[Effect] = []
        setpoint = ZERO_SETPOINT
        try:
            effects += self._watch_deadlines(now)
            effects += self.machine.tick(now)
            self._sync_engagement()
            if self._holding:
                self.control.reset()
            else:
                t = self.machine.telemetry
                setpoint = self.control.command(
                    self.machine.spec.motion, self._pose, t.height_m, t.yaw_rad, dt
                )
            effects += self._haptics(now)
        except Exception:
            effects += self._fault(now)
            setpoint = ZERO_SETPOINT
        self.last_setpoint = setpoint
        effects.append(StreamSetpoint(setpoint))
        return effects

    def shutdown(self, now: float, land: bool) -> list[Effect]:
        """Stop safely: hold, optionally land, stop the watch, zero setpoint last."""
        effects = self.machine.force_hold("shutting down", now)
        if land:
            landing = self.machine.force_land("shutting down", now)
            if not landing and self.machine.phase is Phase.FLIPPING:
                # Mid-flip: the link lets the flip's recovery steps run, then
                # lands. Without it the vehicle was left in ALT_HOLD with no
                # throttle override, sinking (FIRMWARE-NOTES.md, FLIP).
                landing = [Land()]
            effects += landing
        self._failsafe = True
        effects.append(PushHaptic(self.settings.haptics.stop()))
        self.last_setpoint = ZERO_SETPOINT
        effects.append(StreamSetpoint(ZERO_SETPOINT))
        return effects

    # -- scheduling ----------------------------------------------------------

    def next_deadline(self) -> float:
        """Return the monotonic time of the next tick the runner needs."""
        if self._last_tick_at is None:
            return -math.inf
        s = self.settings
        deadline = self._last_tick_at + 1.0 / s.setpoint_rate_hz
        if self._sample_pending_at is not None:
            early = max(
                self._last_tick_at + 1.0 / s.max_setpoint_rate_hz,
                self._sample_pending_at,
            )
            deadline = min(deadline, early)
        if self._last_sample_at is not None and not self._watch_lost:
            deadline = min(deadline, self._last_sample_at + s.safety.watch_timeout_s)
        if self._watch_lost and not self._land_sent:
            deadline = min(deadline, self._lost_at + s.safety.land_after_s)
        return min(deadline, self.machine.next_deadline())

    # -- views ---------------------------------------------------------------

    @property
    def state(self) -> State:
        """Return the machine's state."""
        return self.machine.state

    def status(self) -> RunnerStatus:
        """Return a snapshot for the status page."""
        r = self._recogniser
        return RunnerStatus(
            state=self.machine.state,
            phase=self.machine.phase.value,
            last_gesture=self.machine.last_gesture,
            last_detection=self.last_detection,
            scores=dict(r.scores()) if r is not None else {},
            threshold=r.threshold if r is not None else None,
            pose=self._pose,
            setpoint=self.last_setpoint,
            watch_lost=self._watch_lost,
            vehicle_link_ok=self.machine.link_ok,
            failsafe=self._failsafe,
            haptic_level=self._cue_level,
            haptic_kind=self._cue_kind.value,
        )

    # -- internals -----------------------------------------------------------

    @property
    def _holding(self) -> bool:
        return self._failsafe or self._watch_lost or not self.machine.link_ok

    def _detected(self, detection: Detection, now: float) -> list[Effect]:
        self.last_detection = detection
        gesture = self._gesture_map.get(detection.label)
        if gesture is None:
            return [
                ReportStatus(f"gesture {detection.label!r} is not mapped to a command")
            ]
        self._ack_until = now + self.settings.haptics.ack_duration_s
        effects: list[Effect] = [PushHaptic(self.settings.haptics.ack())]
        effects += self.machine.handle(
            GestureRecognised(gesture, detection.label, detection.score), now
        )
        self._sync_engagement()
        return effects

    def _sync_engagement(self) -> None:
        """Zero the yaw and clear the failsafe when teleoperation (re)starts."""
        if self.machine.engagements == self._engagements_seen:
            return
        self._engagements_seen = self.machine.engagements
        self._failsafe = False
        pose = self._pose
        yaw = pose.yaw_rad if pose is not None else None
        tilt = (pose.roll_rad, pose.pitch_rad) if pose is not None else None
        self.control.engage(yaw, self.machine.telemetry.yaw_rad, tilt)

    def _watch_deadlines(self, now: float) -> list[Effect]:
        effects: list[Effect] = []
        timeout = self.settings.safety.watch_timeout_s
        if (
            not self._watch_lost
            and self._last_sample_at is not None
            and now >= self._last_sample_at + timeout
        ):
            self._watch_lost = True
            self._lost_at = self._last_sample_at + timeout
            effects += self.machine.handle(WatchLost(), now)
            effects += self._alarm(now, force=True)
        if (
            self._watch_lost
            and not self._land_sent
            and now >= self._lost_at + self.settings.safety.land_after_s
        ):
            self._land_sent = True
            effects += self.machine.force_land(
                f"watch lost for {self.settings.safety.land_after_s:g} s", now
            )
        return effects

    def _alarm(self, now: float, force: bool = False) -> list[Effect]:
        h = self.settings.haptics
        if not force and now < self._alarm_at + h.alarm_period_s:
            return []
        self._alarm_at = now
        self._cue_level, self._cue_kind = 1.0, CueKind.ALARM
        return [PushHaptic(h.alarm())]

    def _haptics(self, now: float) -> list[Effect]:
        h = self.settings.haptics
        if self._holding:
            return self._alarm(now)
        if now < self._ack_until:
            return []
        state = self.machine.state
        t = self.machine.telemetry
        env = self.settings.envelope
        climbing: bool | None = None
        if state is State.FLY_UP and env.bounded_above:
            climbing = True
        elif state is State.FLY_DOWN:
            climbing = False
        cue = None
        if STATES[state].airborne:
            cue = continuous_cue(
                h,
                height_m=t.height_m,
                position_ned_m=t.position_ned_m,
                climbing=climbing,
                min_height_m=env.min_height_m,
                max_height_m=env.max_height_m,
            )
        if cue is None:
            if self._cue_level > 0.0:
                self._cue_level, self._cue_kind = 0.0, CueKind.STOP
                self._cue_sent_at = now
                return [PushHaptic(h.stop())]
            return []
        due = now >= self._cue_sent_at + h.period_s
        changed = abs(cue.level - self._cue_level) >= 0.05 or cue.kind != self._cue_kind
        if not (due or changed):
            return []
        self._cue_sent_at = now
        self._cue_level, self._cue_kind = cue.level, cue.kind
        return [PushHaptic(cue)]

    def _fault(self, now: float) -> list[Effect]:
        """Latch the failsafe after a caught bug; calls nothing that can fail.

        The first fault of a latch is reported with its traceback and a
        forced alarm; later ones (a recogniser failing on every sample) are
        only counted, and the alarm repeats at its period, so a persistent
        bug neither floods the log nor buzzes the watch 50 times a second.
        """
        self.faults += 1
        if self._failsafe:
            return self._alarm(now)
        self._failsafe = True
        effects: list[Effect] = [ReportFault(traceback.format_exc())]
        try:
            effects += self.machine.force_hold("internal error", now)
        except Exception:
            effects.append(Hold())
        effects.append(
            ReportStatus("internal error: holding until the pilot re-engages", True)
        )
        effects += self._alarm(now, force=True)
        return effects
