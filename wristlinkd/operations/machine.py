"""The vehicle's operations as a state machine: events and times in, intents out.

:class:`VehicleOperations` holds everything the link knows about the vehicle
(the telemetry tracker, the setpoint stream, the watchdog, the echo guard,
the signing state) and runs one operation at a time (take-off, land, hold,
loiter, flip: the steps of :mod:`wristlinkd.operations.flows`) plus the
telemetry requests after each link-up. Its inputs are the decoded messages
(:mod:`~wristlinkd.operations.messages`), the setpoints sent, the daemon's
requests, the commands' outcomes and ``tick`` at :meth:`next_deadline`;
every input takes the time as a number and returns the intents
(:mod:`~wristlinkd.operations.intents`) to carry out, in order.

Besides the operations it watches (FIRMWARE-NOTES.md, issue 5):

* the POSITION_TARGET_LOCAL_NED echo against what was sent (ArduCopter
  silently holds on a setpoint it cannot use), and leaving GUIDED /
  OFFBOARD by someone else's hand (RC, a ground station, a failsafe): both
  are reported as ``CommandRejected("setpoint", ...)``;
* link loss when nothing at all comes from the vehicle for
  ``heartbeat_timeout_s``; telemetry is asked for again every time the link
  comes up.
"""

from __future__ import annotations

import contextlib
import itertools
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

from wristlinkd.core.effects import Flip, Hold, Land, Takeoff
from wristlinkd.core.events import (
    CommandRejected,
    VehicleEvent,
    VehicleLinkLost,
    VehicleLinkRestored,
)
from wristlinkd.operations import flows
from wristlinkd.operations.commands import (
    LinkCommand,
    Loiter,
    command_name,
    failure_event,
)
from wristlinkd.operations.flows import Operation, Send, StepFailed, Until, Wait
from wristlinkd.operations.intents import (
    ERROR,
    INFO,
    WARNING,
    CancelCommand,
    Identified,
    Intent,
    LinkUp,
    Note,
    Report,
    SendCommand,
    TelemetryChanged,
    WrongAutopilot,
)
from wristlinkd.operations.messages import (
    CommandAck,
    Heartbeat,
    PositionTarget,
    StatusText,
    VehicleMessage,
)
from wristlinkd.operations.modes import Autopilot, guided_mode, mode_name
from wristlinkd.operations.supervision import (
    EchoGuard,
    SetpointStream,
    SigningWatch,
    Watchdog,
)
from wristlinkd.operations.telemetry import TelemetryTracker

__all__ = ["OperationsConfig", "VehicleOperations"]

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_INVALID = 8
MAV_AUTOPILOT_PX4 = 12
_REPORTED = {
    MAV_AUTOPILOT_ARDUPILOTMEGA: Autopilot.ARDUPILOT,
    MAV_AUTOPILOT_PX4: Autopilot.PX4,
}
_NOTHING: Sequence[Intent] = ()


@dataclass(frozen=True, slots=True)
class OperationsConfig:
    """The operations' parameters (the link's settings, and what the backend can).

    Attributes:
        autopilot: the flight stack configured.
        heartbeat_timeout_s: nothing from the vehicle this long -> link lost.
        takeoff_timeout_s: the climb must reach the height within this.
        landing_timeout_s: touchdown and disarm must happen within this.
        flips_enabled: whether Flip may run at all.
        flip_min_height_m: refuse a flip below this height above home.
        flip_step_timeout_s: each flip step must finish within this.
        have_signing_key: whether we sign (for the signing state's words).
        land_by_action: the backend lands with its own call (MAVSDK's
            ``Action.land``): no mode check before, no heartbeat check after.
        flips_by_rc: the backend can send RC overrides (ArduCopter flips).
    """

    autopilot: Autopilot
    heartbeat_timeout_s: float = 2.0
    takeoff_timeout_s: float = 60.0
    landing_timeout_s: float = 90.0
    flips_enabled: bool = False
    flip_min_height_m: float = 6.0
    flip_step_timeout_s: float = 4.0
    have_signing_key: bool = False
    land_by_action: bool = False
    flips_by_rc: bool = True


@dataclass(slots=True)
class _Run:
    """An operation (or the telemetry requests) under way."""

    command: LinkCommand | None
    steps: Operation
    wait: Until | Send | None = None
    deadline_s: float | None = None
    key: int | None = None


class VehicleOperations:
    """The link's state and its operations; no I/O, no clock of its own."""

    def __init__(self, config: OperationsConfig) -> None:
        self.config = config
        self.px4 = config.autopilot is Autopilot.PX4
        self.guided = guided_mode(config.autopilot)
        self.tracker = TelemetryTracker(config.autopilot)
        self.stream = SetpointStream()
        self.guard = EchoGuard()
        self.watchdog = Watchdog(config.heartbeat_timeout_s)
        self.signing = SigningWatch(config.have_signing_key)
        #: The vehicle's (system, component), once its heartbeat is heard.
        self.target: tuple[int, int] | None = None
        self.heard = False
        self.link_ok = False
        self.heartbeats = 0
        #: Why the vehicle cannot be used (a wrong autopilot), or ``""``.
        self.problem = ""
        #: No setpoints now (ArduCopter's take-off).
        self.suppress_setpoints = False
        self.flipping = False
        #: Someone else took the vehicle out of GUIDED / OFFBOARD (reported).
        self.taken = False
        self.closed = False
        #: The time of the input being handled (what the steps read).
        self.now = -math.inf
        self.last_command = ""
        self.last_result = ""
        self._statustexts: deque[tuple[float, str]] = deque(maxlen=16)
        self._run: _Run | None = None
        self._queued: LinkCommand | None = None
        self._intervals: _Run | None = None
        self._keys = itertools.count(1)
        self._out: list[Intent] = []

    # -- what the link reads -------------------------------------------------

    @property
    def confirm_s(self) -> float:
        """Return how long an accepted change may take to show in a heartbeat."""
        return self.config.heartbeat_timeout_s + 0.5

    @property
    def busy(self) -> bool:
        """Return whether an operation is running (or waiting for a flip)."""
        return self._run is not None

    def next_deadline(self) -> float | None:
        """Return when :meth:`tick` must run next, or ``None``."""
        times = [
            t
            for t in (
                self.watchdog.due_s,
                self._run.deadline_s if self._run else None,
                self._intervals.deadline_s if self._intervals else None,
            )
            if t is not None
        ]
        return min(times) if times else None

    def said_since(self, since: float) -> str:
        """Return the vehicle's last STATUSTEXT since ``since``, in brackets."""
        texts = [t for when, t in self._statustexts if when >= since - 0.5]
        return f" ({texts[-1]})" if texts else ""

    # -- inputs ----------------------------------------------------------------

    def receive(
        self,
        source: tuple[int, int],
        msg: VehicleMessage | None,
        signed: bool,
        now: float,
    ) -> Sequence[Intent]:
        """Take one frame from ``source`` (``msg`` ``None``: not one we read)."""
        self.now = now
        if isinstance(msg, Heartbeat):
            self._heartbeat(msg, source, signed, now)
        if source != self.target:
            return self._take()
        self.watchdog.heard(now)
        if signed:
            self._signed()
        if isinstance(msg, CommandAck):  # the backend's command exchange
            return self._take()
        if isinstance(msg, StatusText):
            self._statustexts.append((now, msg.text))
            level = WARNING if msg.severity <= 4 else INFO
            self._out.append(Note(level, f"vehicle says: {msg.text}"))
            return self._take()
        if isinstance(msg, PositionTarget):
            self.tracker.update(msg, now)
            self._check_echo(now)
            return self._take()
        mode_before = self.tracker.custom_mode
        urgent = msg is not None and self.tracker.update(msg, now)
        if isinstance(msg, Heartbeat) and mode_before != self.tracker.custom_mode:
            self._check_mode(mode_before, now)
        self._out.append(TelemetryChanged(urgent))
        return self._take()

    def settle(self, now: float) -> Sequence[Intent]:
        """After a batch of frames: let the waiting steps look at the state."""
        self.now = now
        self._poll(now)
        return self._take()

    def bad_signature(self) -> Sequence[Intent]:
        """Note a frame whose MAVLink signature failed."""
        warning = self.signing.bad_signature()
        if warning is not None:
            self._out.append(Note(WARNING, warning))
        return self._take()

    def setpoint_sent(
        self, now: float, vx: float, vy: float, vz: float
    ) -> Sequence[Intent]:
        """Note a setpoint sent (body-frame NED velocities)."""
        self.stream.sent(now, vx, vy, vz)
        if self._run is None or not isinstance(self._run.wait, Until):
            return _NOTHING
        self.now = now
        self._poll(now)
        return self._take()

    def request(self, command: LinkCommand, now: float) -> Sequence[Intent]:
        """Start ``command``; its outcome is a :class:`Report`.

        A new command cancels a running one, except a flip, which finishes
        (its recovery steps must run) before the newest command starts.
        """
        if self.closed:
            return _NOTHING
        self.now = now
        run = self._run
        if run is not None:
            if isinstance(run.command, Flip):
                self._queued = command
                return self._take()
            self._cancel(run)
            self._run = None
            self.last_result = "superseded"
        self._start(command)
        return self._take()

    def command_done(self, key: int, error: str | None, now: float) -> Sequence[Intent]:
        """A command sent as ``key`` was accepted (``error`` ``None``) or not."""
        self.now = now
        for run in (self._run, self._intervals):
            if run is not None and run.key == key:
                run.key = None
                self._resume(run, None if error is None else StepFailed(error))
                break
        return self._take()

    def tick(self, now: float) -> Sequence[Intent]:
        """At :meth:`next_deadline`: the watchdog, the steps' deadlines."""
        self.now = now
        due = self.watchdog.due_s
        if due is not None and now >= due and self.watchdog.expired(now, self.link_ok):
            self._lose()
        self._poll(now)
        return self._take()

    def close(self) -> Sequence[Intent]:
        """Stop every operation (their waits end without a report)."""
        self.closed = True
        for run in (self._run, self._intervals):
            if run is not None:
                self._cancel(run)
        self._run = self._intervals = None
        self._queued = None
        return self._take()

    # -- the link ----------------------------------------------------------------

    def _heartbeat(
        self, msg: Heartbeat, src: tuple[int, int], signed: bool, now: float
    ) -> None:
        if msg.autopilot == MAV_AUTOPILOT_INVALID:
            return  # a GCS, a companion, a camera... not a flight controller
        out = self._out
        if self.target is None:
            reported = _REPORTED.get(msg.autopilot)
            if reported is not None and reported is not self.config.autopilot:
                if not self.problem:
                    self.problem = (
                        f"vehicle.autopilot is {self.config.autopilot.value!r} "
                        f"but system {src[0]} reports {reported.value} "
                        f"(MAV_AUTOPILOT {msg.autopilot}); fix vehicle.autopilot"
                    )
                    out.append(Note(ERROR, self.problem))
                    out.append(WrongAutopilot(self.problem))
                return
            self.target = src
            name = "PX4" if self.px4 else "ArduPilot"
            out.append(
                Note(
                    INFO,
                    f"vehicle: system {src[0]} component {src[1]} ({name}, "
                    f"MAV_TYPE {msg.mav_type})",
                )
            )
            out.append(Identified(*src))
            if signed:
                self._signed()
        elif src != self.target:
            return
        self.heartbeats += 1
        self.watchdog.heartbeat(now)
        if self.link_ok:
            return
        first = not self.heard
        self.heard = True
        self.link_ok = True
        if not first:
            out.append(Note(WARNING, "vehicle link restored"))
            out.append(Report(VehicleLinkRestored()))
        out.append(LinkUp(first))
        # (Telemetry requests under way end when the link is lost: their
        # commands fail at once without it.)
        self._intervals = _Run(None, flows.request_telemetry(self))
        self._resume(self._intervals, None)
        out.append(TelemetryChanged(True))

    def _lose(self) -> None:
        self.link_ok = False
        self.tracker.forget_readiness()
        timeout = self.config.heartbeat_timeout_s
        self._out.append(
            Note(WARNING, f"vehicle link lost: nothing heard for {timeout:.1f} s")
        )
        self._out.append(Report(VehicleLinkLost(f"nothing heard for {timeout:.1f} s")))
        self._out.append(TelemetryChanged(True))

    def _signed(self) -> None:
        warning = self.signing.signed_frame()
        if warning is not None:
            self._out.append(Note(WARNING, warning))

    # -- the silent-stop guard and someone else's mode switch -------------------

    def _check_echo(self, now: float) -> None:
        """Compare POSITION_TARGET_LOCAL_NED with what we sent recently."""
        t = self.tracker
        echo = t.echo
        if (
            echo is None
            or not self.link_ok
            or self.suppress_setpoints
            or self.flipping
            or not t.armed
            or not t.airborne(now)
            or t.custom_mode != self.guided.custom_mode
            or not self.stream.streaming(now)
        ):
            self.guard.reset()
            return
        verdict = self.guard.check(now, echo, self.stream)
        if verdict is None:
            return
        self._out.append(Note(WARNING, verdict.reason))
        if verdict.ignored:
            self._out.append(Report(CommandRejected("setpoint", verdict.reason)))

    def _check_mode(self, before: int | None, now: float) -> None:
        """Report leaving GUIDED / OFFBOARD that none of our operations asked for.

        An RC mode switch, a ground station or the autopilot's own failsafe
        (battery, EKF, geofence) took the vehicle: our setpoints are ignored
        from now on, which is what the daemon must know. Each further change
        while it is out of our hands is reported too: PX4's failsafes hold
        (AUTO.LOITER) for COM_FAIL_ACT_T before they land, and the pilot must
        feel the landing begin, not only the hold.
        """
        t = self.tracker
        if t.custom_mode == self.guided.custom_mode or not t.armed:
            self.taken = False  # back under guided control, or on the ground
            return
        if (
            not self.link_ok
            or self._run is not None
            or self.flipping
            or not self.stream.streaming(now)
        ):
            return
        who = "an RC switch, a ground station or its own failsafe"
        if before == self.guided.custom_mode:
            reason = (
                f"the vehicle left {self.guided.name} for {t.mode} ({who}): "
                "it no longer follows the setpoints"
            )
        elif self.taken and before is not None:
            was = mode_name(self.config.autopilot, before)
            reason = (
                f"the vehicle switched from {was} to {t.mode} ({who}): it still "
                "does not follow the setpoints"
            )
        else:
            return
        self.taken = True
        self._out.append(Note(WARNING, reason))
        self._out.append(Report(CommandRejected("setpoint", reason)))

    # -- running the steps -------------------------------------------------------

    def _start(self, command: LinkCommand) -> None:
        name = command_name(command)
        self.last_command = name
        self.last_result = "running"
        self._out.append(Note(INFO, f"vehicle command: {name}"))
        self._run = _Run(command, self._operation(command))
        self._resume(self._run, None)

    def _operation(self, command: LinkCommand) -> Operation:
        if isinstance(command, Takeoff):
            return flows.takeoff(self, command.height_m)
        if isinstance(command, Land):
            return flows.land(self)
        if isinstance(command, Hold):
            return _no_event(flows.hold(self))
        if isinstance(command, Loiter):
            return _no_event(flows.loiter_if_armed(self))
        return flows.flip(self, command.direction)

    def _poll(self, now: float) -> None:
        for run in (self._run, self._intervals):
            if run is None or run.wait is None:
                continue
            wait = run.wait
            if isinstance(wait, Send):
                if not self.link_ok:
                    self._resume(run, StepFailed(f"{wait.name}: vehicle link lost"))
                continue
            try:
                if self._holds(wait):
                    self._resume(run, None)
                elif run.deadline_s is not None and now >= run.deadline_s:
                    self._resume(run, StepFailed(_timed_out(wait)))
            except StepFailed as e:
                self._resume(run, e)

    def _holds(self, wait: Until) -> bool:
        if wait.needs_link and not self.link_ok:
            raise StepFailed(f"vehicle link lost while {wait.what}")
        try:
            return wait.predicate()
        except StepFailed:
            raise
        except Exception as e:  # a bug: the operation fails, not the link
            raise StepFailed(f"internal error: {e}") from e

    def _resume(self, run: _Run, error: StepFailed | None) -> None:
        """Run ``run``'s steps until they wait (or end), ``error`` thrown in."""
        if run.key is not None and error is not None:
            self._out.append(CancelCommand(run.key))
        run.wait = run.deadline_s = run.key = None
        while True:
            try:
                if error is not None:
                    wait: Wait = run.steps.throw(error)
                else:
                    wait = run.steps.send(None)
            except StopIteration as stop:
                self._finish(run, stop.value, None)
                return
            except StepFailed as e:
                self._finish(run, None, str(e))
                return
            except Exception as e:  # a bug: reported, never the link's end
                self._finish(run, None, f"internal error: {e}", crashed=True)
                return
            error = None
            if isinstance(wait, Until):
                try:
                    if self._holds(wait):
                        continue
                except StepFailed as e:
                    error = e
                    continue
                run.wait = wait
                run.deadline_s = self.now + wait.timeout_s
                return
            if isinstance(wait, Send):
                if self.target is None or not self.link_ok:
                    error = StepFailed(f"{wait.name}: vehicle link lost")
                    continue
                run.wait = wait
                run.key = next(self._keys)
                self._out.append(
                    SendCommand(
                        run.key, wait.name, wait.command, wait.params, wait.action
                    )
                )
                return
            self._out.append(wait)  # an intent to carry out now

    def _finish(
        self,
        run: _Run,
        event: VehicleEvent | None,
        reason: str | None,
        *,
        crashed: bool = False,
    ) -> None:
        if run is self._intervals:
            self._intervals = None
            if reason is not None:
                self._out.append(Note(ERROR, f"telemetry requests: {reason}"))
            return
        command = run.command
        assert run is self._run
        assert command is not None
        self._run = None
        name = command_name(command)
        if reason is None:
            self.last_result = "ok"
            if event is not None:
                self._out.append(Report(event))
        else:
            self.last_result = reason
            note = Note(ERROR, f"{name}: {reason}") if crashed else None
            self._out.append(note or Note(WARNING, f"{name} failed: {reason}"))
            self._out.append(Report(failure_event(command, reason)))
        queued, self._queued = self._queued, None
        if queued is not None and not self.closed:
            self._start(queued)

    def _cancel(self, run: _Run) -> None:
        if run.key is not None:
            self._out.append(CancelCommand(run.key))
        run.wait = run.deadline_s = run.key = None
        with contextlib.suppress(RuntimeError):  # a step yielding while closed
            run.steps.close()

    def _take(self) -> Sequence[Intent]:
        if not self._out:
            return _NOTHING
        out, self._out = self._out, []
        return out


def _no_event(steps: flows.Flow) -> Operation:
    yield from steps
    return None


def _timed_out(wait: Until) -> str:
    return wait.timeout_reason or f"timed out after {wait.timeout_s:.1f} s {wait.what}"
