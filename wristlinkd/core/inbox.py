"""The control task's inbox, and what the watch servers put into it.

:class:`Inbox` is the one way other tasks reach the control loop
(``wristlinkd.daemon.loop``): samples in a bounded deque where the newest
wins under load, vehicle events and hold requests in a queue that is never
dropped (STYLE.md section 4).

The servers (``wristlinkd.adapters.watch_*`` and ``adapters.apps``) deliver
validated input through a :class:`WatchSink`, which the daemon implements on
that inbox (``wristlinkd.daemon.root``):

* **samples** (:class:`SamplesReceived`, the pilot's only) may be dropped
  under load, oldest first: the newest sample wins;
* **control** (:class:`PeerJoined`, :class:`PeerLeft`, :class:`AppNotice`) is
  never dropped.

An existing app (``adapters.apps``) describes itself with an
:class:`AppProfile` in its :class:`PeerJoined`, so the daemon's stream checks
(:mod:`wristlinkd.core.streams`) can name the app's own setting when its
stream is too slow or lacks a sensor; :class:`AppNotice` carries what an
adapter found out about an app (a missing sensor, a unit convention, a
sender not allowed) to the same place: the log, ``/status`` and the
dashboard.

Downlink goes the other way through :class:`WatchServer.push`.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Protocol

from wristlinkd.core.events import Event
from wristlinkd.core.protocol import Haptic, Role, StateReport
from wristlinkd.core.signals import ImuSample

__all__ = [
    "AppNotice",
    "AppProfile",
    "Inbox",
    "PeerJoined",
    "PeerLeft",
    "PushBatch",
    "PushDecoder",
    "QueuedSample",
    "SamplesReceived",
    "WatchControl",
    "WatchServer",
    "WatchSink",
]


@dataclass(frozen=True, slots=True)
class SamplesReceived:
    """Valid samples from the pilot watch, in watch-time order.

    Attributes:
        peer: the transport's peer id.
        watch_id: the watch's name.
        samples: the samples, oldest first.
        now: monotonic arrival time (the control task's clock, not the watch's).
    """

    peer: str
    watch_id: str
    samples: tuple[ImuSample, ...]
    now: float


@dataclass(frozen=True, slots=True)
class AppProfile:
    """An existing app, and where its person changes what the daemon needs.

    Attributes:
        name: the app's name as its users know it (``"SensorServer"``).
        rate_fix: what to change in the app for a faster stream.
        sensor_fix: what to enable in the app for the gyroscope.
        period_fix: what to change in the app so batches come more often
            (empty when the app sends every reading at once).
    """

    name: str
    rate_fix: str
    sensor_fix: str
    period_fix: str = ""


@dataclass(frozen=True, slots=True)
class PeerJoined:
    """A watch was admitted (its role may be observer).

    Attributes:
        app: the existing app it is, when it came through an app adapter.
    """

    peer: str
    watch_id: str
    transport: str
    role: Role
    now: float
    app: AppProfile | None = None


@dataclass(frozen=True, slots=True)
class PeerLeft:
    """A watch left: closed, timed out, replaced or closed for errors."""

    peer: str
    watch_id: str
    was_pilot: bool
    reason: str
    now: float


@dataclass(frozen=True, slots=True)
class AppNotice:
    """Something an app adapter found that the person must know or change.

    Attributes:
        peer: the peer it concerns (it may not have joined, or never will).
        watch_id: the watch's name, if known.
        code: a short stable name (``missing_sensor``, ``units``...).
        text: one line for the log and the dashboard, naming the setting.
        now: monotonic time.
        warning: whether the person must act (logged at WARNING) or it is
            for information (INFO).
    """

    peer: str
    watch_id: str
    code: str
    text: str
    now: float
    warning: bool = True


WatchControl = PeerJoined | PeerLeft | AppNotice


@dataclass(frozen=True, slots=True)
class PushBatch:
    """What an app's HTTP push body holds, normalised (``adapters/apps``).

    Attributes:
        watch_id: the app's device name (the peer is ``http:<watch_id>``).
        seq: the app's message counter, when it has one (order is checked).
        samples: the samples, oldest first, in the conventions of
            :mod:`wristlinkd.core.signals`.
        session: the app's recording; a new one restarts its counter, so
            the watch is taken as reconnected.
        in_order: False when the app may deliver bodies out of order (its
            documentation says so): a late body is not an error, its
            samples older than those already taken are dropped.
        problem: non-empty when the body was refused for an app setting:
            what to change (``samples`` is then empty).
        problem_code: a short name for ``problem``.
        note: a conversion the decoder made that the person should know of
            (an app setting left at a default that differs from ours).
    """

    watch_id: str
    seq: int | None
    samples: tuple[ImuSample, ...]
    session: str = ""
    in_order: bool = True
    problem: str = ""
    problem_code: str = ""
    note: str = ""


class PushDecoder(Protocol):
    """Turns one app's HTTP push body into samples (raises ``PacketError``)."""

    @property
    def app(self) -> AppProfile:
        """Return the app it decodes."""
        ...

    @property
    def text_status(self) -> int:
        """Return the HTTP status whose plain-text body the app shows (0: none)."""
        ...

    def decode(self, body: bytes) -> PushBatch:
        """Decode a body; raise ``PacketError`` for anything invalid."""


class WatchSink(Protocol):
    """Where servers deliver validated input (never blocks)."""

    def put_samples(self, batch: SamplesReceived) -> None:
        """Offer samples; under load the oldest queued batch is dropped."""

    def put_control(self, event: WatchControl) -> None:
        """Deliver a control event; never dropped."""


class WatchServer(Protocol):
    """What the daemon sees of every watch server."""

    async def start(self) -> None:
        """Bind and start serving (raises ``OSError`` if the port is taken)."""

    def push(self, message: Haptic | StateReport) -> None:
        """Queue a downlink message: haptics to the pilot, state to everyone."""

    def close(self, reason: str = "daemon shutting down") -> Awaitable[None]:
        """Say bye to every peer, close them (WebSocket code 1001), stop."""


@dataclass(slots=True)
class QueuedSample:
    """A pilot sample waiting for the control task, with its arrival time."""

    peer: str
    sample: ImuSample
    arrived_at: float


class Inbox:
    """The control task's input: samples (newest wins) and events (never dropped).

    Producers (watch servers, vehicle backend, status server) call the
    ``put_*`` methods from the event loop thread; the control task drains.
    """

    def __init__(self, max_samples: int = 256) -> None:
        self._samples: deque[QueuedSample] = deque(maxlen=max_samples)
        self._events: deque[Event] = deque()
        #: Called after every put (the control loop's poke), when set.
        self.on_put: Callable[[], None] | None = None
        self.dropped_samples = 0
        self.events_in = 0
        self.samples_in = 0

    def put_sample(self, peer: str, sample: ImuSample, arrived_at: float) -> None:
        """Queue a validated pilot sample; the oldest is dropped when full."""
        if len(self._samples) == self._samples.maxlen:
            self.dropped_samples += 1
        self._samples.append(QueuedSample(peer, sample, arrived_at))
        self.samples_in += 1
        if self.on_put is not None:
            self.on_put()

    def put_event(self, event: Event) -> None:
        """Queue a vehicle event or a hold request (never dropped)."""
        self._events.append(event)
        self.events_in += 1
        if self.on_put is not None:
            self.on_put()

    def take_events(self) -> list[Event]:
        """Remove and return every queued event, oldest first."""
        events = list(self._events)
        self._events.clear()
        return events

    def take_samples(self) -> list[QueuedSample]:
        """Remove and return every queued sample, oldest first."""
        samples = list(self._samples)
        self._samples.clear()
        return samples

    def __len__(self) -> int:
        return len(self._samples) + len(self._events)
