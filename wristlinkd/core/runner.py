"""The pilot session: machine, control law, haptics and the safety policy.

The control task owns one :class:`Runner` and calls it with plain values:

* :meth:`Runner.on_sample` for every valid watch sample (``now`` = arrival);
* :meth:`Runner.on_event` for vehicle events and hold requests;
* :meth:`Runner.tick` whenever :meth:`Runner.tick_due` says so (at the
  latest when :meth:`Runner.next_deadline` passes); every tick returns
  exactly one :class:`StreamSetpoint`, recomputed from the state.

Safety policy (STYLE.md section 5, issue "Foundation"):

1. Setpoints stream at no less than ``setpoint_rate_hz``; a fresh sample
   brings the next tick forward, never above ``max_setpoint_rate_hz``: ticks
   take slots of its period (a tick in a slot moves the next slot one period
   on from the later of the slot and the tick), so over any span there are
   at most as many ticks as periods, plus one. A sample's tick may run up
   to a millisecond (:data:`TICK_SLACK_S`) before its slot opens, when the
   sample arrives then, and its timer waits as long after it for a sample
   to tick on: a watch streaming at or above the maximum rate has its ticks
   fall on its samples' arrivals, rather than each tick costing the daemon
   a wake-up of its own, with no two ticks closer than the period less the
   slack, and no sample waiting longer than the period plus twice the slack.
2. No fresh valid sample for ``watch_timeout_s`` -> hold (zero velocity and
   yaw rate) and an alarm cue; still lost after ``land_after_s`` -> land.
   Flying with no watch ever (adopted after a restart in flight) counts as
   lost from the moment the machine is airborne.
3. Vehicle link lost, an operation failed or refused, the setpoints ignored
   -> alarm cue, Hovering (the pilot re-engages with Circle).
4. Motionless states output exactly zero (a column of the machine's table).
5. A bug in a tick is caught: the hold setpoint is emitted without calling the
   recogniser or the control law, and the failsafe latches until the pilot
   re-engages teleoperation.
6. A NaN or infinity in a sample or in the telemetry fails closed: the value
   is not used, the hold latches as for a bug (zero, Hovering, alarm, a state
   message), and it is counted (:attr:`Runner.non_finite_inputs`).
7. Another pilot watch (its fusion starts afresh, its yaw has another zero)
   holds a moving vehicle until that watch engages with Circle.
"""

from __future__ import annotations

import math
import traceback
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace

from wristlinkd.core.control import (
    ControlLaw,
    ControlSettings,
    EnvelopeSettings,
    Motion,
)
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
    CommandRejected,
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
from wristlinkd.core.telemetry import VehicleTelemetry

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
#: How far a sample's tick may fall before or after its slot (policy 1); at
#: most a tenth of the maximum rate's period.
TICK_SLACK_S = 0.001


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
    non_finite_inputs: int = 0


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
        self._no_watch_since: float | None = None
        self._sample_pending_at: float | None = None
        self._watch_lost = False
        self._lost_at = math.inf
        self._land_sent = False
        self._last_tick_at: float | None = None
        #: When the maximum rate's next slot opens (policy 1).
        self._slot_at = -math.inf
        self._slack_s = min(TICK_SLACK_S, 0.1 / settings.max_setpoint_rate_hz)
        self._failsafe = False
        self._bad_input_hold = False
        self._engagements_seen = 0
        self._ack_until = -math.inf
        self._cue_sent_at = -math.inf
        self._cue_level = 0.0
        self._cue_kind = CueKind.STOP
        self._alarm_at = -math.inf
        self.last_setpoint = ZERO_SETPOINT
        self.last_detection: Detection | None = None
        self.faults = 0
        self.non_finite_inputs = 0

    # -- inputs --------------------------------------------------------------

    def on_sample(self, frame: SignalFrame, now: float) -> list[Effect]:
        """Take one fresh, valid watch sample that arrived at ``now``.

        A frame with a NaN or infinity in it is not used (not even as a sign
        of life): it fails closed (:meth:`_bad_input`).
        """
        if not _frame_is_finite(frame):
            return self._bad_input("watch sample", now)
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
        """Forget the gesture stream and the pose: another watch is the pilot.

        Its clock and its half-made gesture have nothing to do with the
        previous watch's, and its orientation is fused afresh, with a yaw
        of another zero: the references captured at engagement no longer
        hold, so a moving vehicle holds until this watch engages (Circle).
        The watch-loss deadline carries on.
        """
        self._pose = None
        try:
            if self._recogniser is not None:
                self._recogniser.reset()
            if self.machine.spec.motion is not Motion.NONE:
                return self.machine.force_hold("another pilot watch", now)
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
        bad: list[Effect] = []
        if isinstance(event, TelemetryUpdated) and not _telemetry_is_finite(
            event.telemetry
        ):
            # Hold now; the machine sees the finite part (NaN -> unknown).
            event = TelemetryUpdated(_finite_telemetry(event.telemetry))
            bad = self._bad_input("vehicle telemetry", now)
        try:
            effects = self.machine.handle(event, now)
            self._sync_engagement()
            self._note_airborne(now)
        except Exception:
            return self._fault(now)
        fell = (
            isinstance(event, TelemetryUpdated)
            and flying
            and self.machine.state is State.AUTONOMOUS
        )
        alarmed = now == self._alarm_at  # one cue for the bad value and the news
        if not alarmed and (
            fell
            or isinstance(
                event,
                VehicleLinkLost
                | TakeoffFailed
                | LandingFailed
                | FlipFailed
                | CommandRejected,
            )
        ):
            effects += self._alarm(now, force=True)
        return bad + effects

    def tick(self, now: float) -> list[Effect]:
        """Run one control tick; the last effect is always a StreamSetpoint."""
        dt = 0.0 if self._last_tick_at is None else max(0.0, now - self._last_tick_at)
        self._last_tick_at = now
        self._slot_at = (
            max(self._slot_at, now) + 1.0 / self.settings.max_setpoint_rate_hz
        )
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
                if not _setpoint_is_finite(setpoint):
                    raise UsageError(f"the control law returned {setpoint}")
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

    def tick_due(self, now: float) -> bool:
        """Should the caller tick at ``now``?

        At the deadline, or early when a fresh sample waits and the maximum
        rate's slot opens within the slack (policy 1).
        """
        return now >= self.next_deadline() or (
            self._sample_pending_at is not None and now >= self._slot_at - self._slack_s
        )

    def next_deadline(self) -> float:
        """Return the monotonic time of the next tick the runner needs."""
        if self._last_tick_at is None:
            return -math.inf
        s = self.settings
        deadline = self._last_tick_at + 1.0 / s.setpoint_rate_hz
        if self._sample_pending_at is not None:
            early = max(self._slot_at + self._slack_s, self._sample_pending_at)
            deadline = min(deadline, early)
        seen = self._watch_seen_at
        if seen is not None and not self._watch_lost:
            deadline = min(deadline, seen + s.safety.watch_timeout_s)
        land_at = self._lost_at + s.safety.land_after_s
        if self._watch_lost and not self._land_sent and land_at > self._last_tick_at:
            # (Past it, but not airborne yet or mid-flip: every tick re-checks.)
            deadline = min(deadline, land_at)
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
            failsafe=self._failsafe or self._bad_input_hold,
            haptic_level=self._cue_level,
            haptic_kind=self._cue_kind.value,
            non_finite_inputs=self.non_finite_inputs,
        )

    # -- internals -----------------------------------------------------------

    @property
    def _holding(self) -> bool:
        return (
            self._failsafe
            or self._bad_input_hold
            or self._watch_lost
            or not self.machine.link_ok
        )

    @property
    def _watch_seen_at(self) -> float | None:
        """Return the last sample's time, or when flying began with no watch."""
        if self._last_sample_at is not None:
            return self._last_sample_at
        return self._no_watch_since

    def _note_airborne(self, now: float) -> None:
        """Start the no-watch clock the first time the machine flies with none.

        A daemon restarted in flight adopts the vehicle (Hovering) before any
        watch has spoken; without this the watch-loss deadlines, which count
        from the last sample, would never start.
        """
        if (
            self._no_watch_since is None
            and self._last_sample_at is None
            and STATES[self.machine.state].airborne
        ):
            self._no_watch_since = now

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
        self._bad_input_hold = False
        pose = self._pose
        yaw = pose.yaw_rad if pose is not None else None
        tilt = (pose.roll_rad, pose.pitch_rad) if pose is not None else None
        self.control.engage(yaw, self.machine.telemetry.yaw_rad, tilt)

    def _watch_deadlines(self, now: float) -> list[Effect]:
        effects: list[Effect] = []
        self._note_airborne(now)
        timeout = self.settings.safety.watch_timeout_s
        seen = self._watch_seen_at
        if not self._watch_lost and seen is not None and now >= seen + timeout:
            self._watch_lost = True
            self._lost_at = seen + timeout
            effects += self.machine.handle(WatchLost(), now)
            effects += self._alarm(now, force=True)
        if (
            self._watch_lost
            and not self._land_sent
            and now >= self._lost_at + self.settings.safety.land_after_s
        ):
            # Only once a landing is under way: on the ground there is
            # nothing to land yet, mid-flip the flip ends first.
            landing = self.machine.force_land(
                f"watch lost for {self.settings.safety.land_after_s:g} s", now
            )
            self._land_sent = bool(landing)
            effects += landing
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

    def _bad_input(self, what: str, now: float) -> list[Effect]:
        """Fail closed on a NaN or infinity: count, hold, alarm; latched.

        The first of a latch holds (Hovering, zero setpoints) and tells the
        pilot why; later ones are only counted, the alarm repeating at its
        period, until the pilot re-engages with Circle.
        """
        self.non_finite_inputs += 1
        if self._bad_input_hold:
            return self._alarm(now)
        self._bad_input_hold = True
        try:
            effects = self.machine.force_hold(f"{what} not finite", now)
        except Exception:
            effects = [Hold()]
        return [*effects, *self._alarm(now, force=True)]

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


def _finite(values: Iterable[float]) -> bool:
    return all(math.isfinite(v) for v in values)


def _frame_is_finite(frame: SignalFrame) -> bool:
    o = frame.orientation
    return _finite(
        (
            frame.watch_time_ms,
            o.roll_rad,
            o.pitch_rad,
            o.yaw_rad,
            *frame.acc_m_s2,
            *frame.lin_m_s2,
            *(frame.gyro_rad_s or ()),
        )
    )


def _telemetry_is_finite(t: VehicleTelemetry) -> bool:
    return _finite(
        (
            *(t.position_ned_m or ()),
            *(t.velocity_ned_m_s or ()),
            *(v for v in (t.height_m, t.yaw_rad, t.battery_fraction) if v is not None),
        )
    )


def _finite_telemetry(t: VehicleTelemetry) -> VehicleTelemetry:
    """Return ``t`` with every non-finite number (or vector) made unknown."""

    def one(v: float | None) -> float | None:
        return v if v is None or math.isfinite(v) else None

    def vec(v: tuple[float, float, float] | None) -> tuple[float, float, float] | None:
        return v if v is None or _finite(v) else None

    return replace(
        t,
        position_ned_m=vec(t.position_ned_m),
        velocity_ned_m_s=vec(t.velocity_ned_m_s),
        height_m=one(t.height_m),
        yaw_rad=one(t.yaw_rad),
        battery_fraction=one(t.battery_fraction),
    )


def _setpoint_is_finite(sp: SetpointFlu) -> bool:
    return _finite((sp.forward_m_s, sp.left_m_s, sp.up_m_s, sp.yaw_rate_rad_s))
