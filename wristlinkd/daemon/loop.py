"""The control loop: the one owner of the core objects.

Other tasks reach it only through its
:class:`~wristlinkd.core.inbox.Inbox`: samples in a bounded deque where the
newest wins under load, vehicle events and hold requests in a queue that is
never dropped (STYLE.md section 4). The loop steps as soon as
something arrives, and at the runner's next deadline, whichever is first,
and ticks when the runner says a tick is due (:meth:`Runner.tick_due`), so
a fresh sample brings the next setpoint forward (never above the maximum
rate: on the sample's arrival when its slot is within the slack) and the
watch-loss hold goes out exactly at its deadline. A step that sent a
haptic cue leaves its tick to the next turn of the event loop, so the
cue's writer (the ack the pilot waits to feel) goes first.

It is driven by event-loop callbacks, not by a task that wakes per input
(that cost a task resumption, an ``asyncio.timeout`` and a future per watch
sample): the inbox pokes it with one ``call_soon`` per burst of input, and
one timer handle waits for the runner's deadline, re-armed only when the
deadline moves by more than the timer's resolution. :meth:`ControlLoop.run`
owns both and is what the daemon's TaskGroup supervises: a step that
raises (a bug) ends it with that exception.

Effects go out through two ports the daemon wires to the adapters; both must
be non-blocking (they queue, the adapters send).
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable, Sequence
from typing import Protocol

from wristlinkd.core.clock import Clock
from wristlinkd.core.effects import (
    Effect,
    PushHaptic,
    PushState,
    ReportFault,
    ReportStatus,
    SetpointFlu,
    StreamSetpoint,
    VehicleCommand,
)
from wristlinkd.core.haptics import CueKind, HapticCue
from wristlinkd.core.inbox import Inbox
from wristlinkd.core.runner import Runner
from wristlinkd.core.signals import ImuSample, SignalFrame

__all__ = [
    "ControlLoop",
    "Fuser",
    "LoopObserver",
    "VehiclePort",
    "WatchPort",
]

log = logging.getLogger("wristlinkd.control")

#: The shortest wait after a timer fired before its deadline.
_MIN_REARM_S = 0.001


class VehiclePort(Protocol):
    """What the control loop asks of the vehicle link (non-blocking)."""

    def stream(self, setpoint: SetpointFlu) -> None:
        """Send one setpoint now."""
        ...

    def command(self, command: VehicleCommand) -> None:
        """Start a vehicle operation; its outcome comes back as an event."""
        ...


class WatchPort(Protocol):
    """What the control loop asks of the watch side (non-blocking)."""

    def send_haptic(self, cue: HapticCue) -> None:
        """Queue a vibration cue for the pilot's watch."""
        ...

    def send_state(self, state: PushState) -> None:
        """Queue a state message for the pilot's watch (and observers)."""
        ...


class Fuser(Protocol):
    """Turns one watch's raw samples into signal frames (orientation fusion)."""

    def update(self, sample: ImuSample) -> SignalFrame:
        """Fuse one sample."""
        ...

    def reset(self) -> None:
        """Forget the stream (a new pilot watch)."""
        ...


class LoopObserver(Protocol):
    """Receives what the loop did, for metrics, status and recordings."""

    def on_setpoint(
        self,
        setpoint: SetpointFlu,
        now: float,
        written_at: float,
        arrivals: Sequence[float],
    ) -> None:
        """A setpoint was written at ``written_at`` (its tick began at ``now``).

        ``arrivals``: when each new sample it reflects arrived, oldest first
        (empty when it reflects none).
        """
        ...

    def on_effect(
        self, effect: Effect, now: float, caused_by_sample_at: float | None
    ) -> None:
        """Any other effect was dispatched."""
        ...

    def on_sample(
        self, peer: str, sample: ImuSample, frame: SignalFrame, now: float
    ) -> None:
        """A sample was processed."""
        ...


class ControlLoop:
    """Ticks the runner, feeds it samples and events, dispatches effects."""

    def __init__(
        self,
        runner: Runner,
        fuser: Fuser,
        inbox: Inbox,
        vehicle: VehiclePort,
        watch: WatchPort,
        clock: Clock,
        observer: LoopObserver | None = None,
        on_tick: Callable[[float], None] | None = None,
    ) -> None:
        self.runner = runner
        self.fuser = fuser
        self.inbox = inbox
        self.vehicle = vehicle
        self.watch = watch
        self.clock = clock
        self.observer = observer
        self.on_tick = on_tick
        self.ticks = 0
        self._pilot: str | None = None
        #: Arrival times of the samples the next setpoint will reflect.
        self._unreflected: list[float] = []
        self.last_tick_at: float | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._failed: asyncio.Future[None] | None = None
        self._soon: asyncio.Handle | None = None
        self._timer: asyncio.TimerHandle | None = None
        self._timer_at = 0.0
        self._cue_sent = False

    async def run(self, stop: asyncio.Event) -> None:
        """Run until ``stop`` is set; the caller then runs :meth:`shutdown`.

        Raises:
            Exception: whatever a step raised (a bug outside the runner's own
                fault handling); the daemon then stops the vehicle safely.
        """
        loop = asyncio.get_running_loop()
        failed: asyncio.Future[None] = loop.create_future()
        self._loop, self._failed = loop, failed
        self.inbox.on_put = self._poke
        self._poke()
        stopper = asyncio.ensure_future(stop.wait())
        try:
            await asyncio.wait((stopper, failed), return_when=asyncio.FIRST_COMPLETED)
        finally:
            self.inbox.on_put = None
            self._loop = None
            stopper.cancel()
            for handle in (self._soon, self._timer):
                if handle is not None:
                    handle.cancel()
            self._soon = self._timer = None
        if failed.done():
            failed.result()

    def _poke(self) -> None:
        """Step on the next turn of the event loop (once, however many pokes)."""
        if self._soon is None and self._loop is not None:
            self._soon = self._loop.call_soon(self._run_step)

    def _on_timer(self) -> None:
        self._timer = None
        self._run_step(timer_fired=True)

    def _run_step(self, timer_fired: bool = False) -> None:
        self._soon = None
        try:
            self._arm(self.step(self.clock()), timer_fired)
        except Exception as e:
            if self._failed is not None and not self._failed.done():
                self._failed.set_exception(e)

    def _arm(self, deadline: float, timer_fired: bool = False) -> None:
        """Wake for what comes next: more input or an overdue ``deadline`` at
        once (other callbacks run first), else a timer at ``deadline``."""
        if len(self.inbox):
            self._poke()
            return
        delay = deadline - self.clock()
        if delay <= 0.0:
            self._poke()
            return
        if timer_fired:
            # The timer fired before the deadline (uvloop rounds delays to
            # whole milliseconds): wait at least a millisecond more, rather
            # than spin through zero-delay timers until the deadline.
            delay = max(delay, _MIN_REARM_S)
        if self._timer is not None:
            if deadline - _MIN_REARM_S < self._timer_at <= deadline:
                return  # armed for it (within the timer's resolution)
            # Earlier or later than needed: a wake-up too early costs more
            # than re-arming (a tick on a sample's arrival leaves the timer
            # armed for that tick's grace behind it).
            self._timer.cancel()
        assert self._loop is not None
        self._timer_at = deadline
        self._timer = self._loop.call_later(delay, self._on_timer)

    def step(self, now: float) -> float:
        """Drain the inbox, then tick if the runner's deadline has come.

        Returns:
            The runner's next deadline after the step.
        """
        self._cue_sent = False
        self._drain(now)
        if self.runner.tick_due(now):
            if self._cue_sent:
                # A cue (the ack of a gesture) is on its way to the watch: its
                # writer runs first, the tick on the next turn of the loop.
                return now
            self.tick(now)
        return self.runner.next_deadline()

    def tick(self, now: float) -> None:
        """Run one control tick now."""
        effects = self.runner.tick(now)
        self.ticks += 1
        self.last_tick_at = now
        arrivals, self._unreflected = self._unreflected, []
        self._dispatch(effects, now, None, arrivals)
        if self.on_tick is not None:
            self.on_tick(now)

    def shutdown(self, land: bool) -> None:
        """Emit the safe stop: hold, land or loiter, farewell, zero last."""
        now = self.clock()
        self._dispatch(self.runner.shutdown(now, land), now, None)

    def _drain(self, now: float) -> None:
        for event in self.inbox.take_events():
            self._dispatch(self.runner.on_event(event, now), now, None)
        for item in self.inbox.take_samples():
            if item.peer != self._pilot:
                if self._pilot is not None:
                    log.info("pilot watch is now %s (was %s)", item.peer, self._pilot)
                self._pilot = item.peer
                self.fuser.reset()
                self._dispatch(self.runner.watch_changed(now), now, None)
            try:
                frame = self.fuser.update(item.sample)
            except Exception:
                log.exception(
                    "fusion failed for a sample from %s; sample dropped", item.peer
                )
                continue
            self._unreflected.append(item.arrived_at)
            self._dispatch(self.runner.on_sample(frame, now), now, item.arrived_at)
            if self.observer is not None:
                self.observer.on_sample(item.peer, item.sample, frame, now)

    def _dispatch(
        self,
        effects: list[Effect],
        now: float,
        caused_by_sample_at: float | None,
        arrivals: Sequence[float] = (),
    ) -> None:
        for effect in effects:
            try:
                self._one(effect, now, caused_by_sample_at, arrivals)
            except Exception:
                # An adapter bug must not stop the loop; the next tick streams again.
                log.exception("dispatching %s failed", type(effect).__name__)

    def _one(
        self,
        effect: Effect,
        now: float,
        caused_by: float | None,
        arrivals: Sequence[float],
    ) -> None:
        match effect:
            case StreamSetpoint(setpoint=setpoint):
                self.vehicle.stream(setpoint)
                if self.observer is not None:
                    # Stamped after stream() returned: the frame is written.
                    self.observer.on_setpoint(setpoint, now, self.clock(), arrivals)
                log.debug("setpoint %s", setpoint)
                return
            case PushHaptic(cue=cue):
                self.watch.send_haptic(cue)
                self._cue_sent = True
                if cue.kind is CueKind.ALARM:
                    log.debug("alarm cue")
            case PushState():
                self.watch.send_state(effect)
            case ReportStatus(text=text, warning=warning):
                log.log(logging.WARNING if warning else logging.INFO, "%s", text)
            case ReportFault(detail=detail):
                log.error("internal error in the control tick; holding:\n%s", detail)
            case _:
                self.vehicle.command(effect)
        if self.observer is not None:
            self.observer.on_effect(effect, now, caused_by)
