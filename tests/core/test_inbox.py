"""The control task's inbox, and the sink contract of the watch servers."""

from __future__ import annotations

from wristlinkd.core.events import HoldRequested
from wristlinkd.core.inbox import (
    Inbox,
    PeerJoined,
    PeerLeft,
    SamplesReceived,
    WatchControl,
    WatchSink,
)
from wristlinkd.core.protocol import Role
from wristlinkd.core.signals import ImuSample


class _ListSink:
    def __init__(self) -> None:
        self.samples: list[SamplesReceived] = []
        self.control: list[WatchControl] = []

    def put_samples(self, batch: SamplesReceived) -> None:
        self.samples.append(batch)

    def put_control(self, event: WatchControl) -> None:
        self.control.append(event)


def test_a_plain_object_satisfies_the_sink_protocol() -> None:
    """Any object with put_samples / put_control is a WatchSink."""
    sink: WatchSink = _ListSink()
    batch = SamplesReceived("ws:1", "w1", (ImuSample(0.0, (0.0, 0.0, 9.8)),), 1.0)
    sink.put_samples(batch)
    sink.put_control(PeerJoined("ws:1", "w1", "websocket", Role.PILOT, 1.0))
    sink.put_control(PeerLeft("ws:1", "w1", True, "closed", 2.0))
    assert isinstance(sink, _ListSink)
    assert sink.samples == [batch]
    assert len(sink.control) == 2


def _sample(t_ms: float) -> ImuSample:
    return ImuSample(t_ms, (0.0, 0.0, 9.8))


def test_the_inbox_keeps_the_newest_samples_and_every_event() -> None:
    """Samples: the oldest is dropped when full; events are never dropped."""
    inbox = Inbox(max_samples=2)
    for i in range(3):
        inbox.put_sample("ws:1", _sample(float(i)), 10.0 + i)
    for _ in range(5):
        inbox.put_event(HoldRequested("button"))
    assert len(inbox) == 7
    assert (inbox.samples_in, inbox.dropped_samples, inbox.events_in) == (3, 1, 5)
    taken = inbox.take_samples()
    assert [(q.peer, q.sample.watch_time_ms, q.arrived_at) for q in taken] == [
        ("ws:1", 1.0, 11.0),
        ("ws:1", 2.0, 12.0),
    ]
    assert inbox.take_events() == [HoldRequested("button")] * 5
    assert len(inbox) == 0
    assert inbox.take_samples() == []
    assert inbox.take_events() == []


def test_the_inbox_pokes_its_reader_on_every_put() -> None:
    """on_put, when set, runs after each put (the control loop's wake-up)."""
    inbox = Inbox()
    inbox.put_sample("ws:1", _sample(0.0), 1.0)  # no reader yet: nothing to call
    pokes: list[int] = []
    inbox.on_put = lambda: pokes.append(len(inbox))
    inbox.put_sample("ws:1", _sample(1.0), 2.0)
    inbox.put_event(HoldRequested("button"))
    assert pokes == [2, 3]
