"""Enrolment and online adaptation: prompts, repetitions, personalise, check, done."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterator

import numpy as np
import pytest

from wristlinkd.adapters.model_files import starter_model
from wristlinkd.core.errors import DatasetError, UsageError
from wristlinkd.core.methods import load_recogniser
from wristlinkd.core.recogniser import Detection
from wristlinkd.core.recording import GestureEvent, Recording
from wristlinkd.core.signals import SignalFrame
from wristlinkd.learning.enrolment import (
    ConfirmedGestures,
    Enrolment,
    EnrolmentPlan,
    Stage,
    confirmed_in_session,
    frames_recording,
    personalise,
)
from wristlinkd.learning.forearm import Person, generate_negative, generate_session
from wristlinkd.learning.prompted import Prompt, PromptKind, SessionPlan
from wristlinkd.learning.scoring import stream

PACE = SessionPlan(lead_in_s=1.0, ready_s=0.4, window_s=2.4, rest_s=0.6)
PERSON = Person(speed=0.9)


def _shifted(rec: Recording, t0_ms: float) -> Iterator[SignalFrame]:
    first = float(rec.t_ms[0])
    for f in rec.frames():
        yield dataclasses.replace(f, watch_time_ms=f.watch_time_ms - first + t0_ms)


class ScriptedWatch:
    """A generated person who does what the enrolment prompts (or ``perform`` says)."""

    def __init__(self, enrolment: Enrolment, perform: Callable[[str, int], str | None]):
        self.enrolment = enrolment
        self.perform = perform
        self.rng = np.random.default_rng(5)
        self.t_ms = 0.0
        self.prompts: list[Prompt] = []
        self.round = 0

    def _feed(self, frames: Iterator[SignalFrame], until_ms: float) -> None:
        """Send frames up to the first at or past ``until_ms``."""
        for f in frames:
            self.t_ms = f.watch_time_ms
            self._show(self.enrolment.on_frame(f, self.t_ms / 1000.0))
            if f.watch_time_ms >= until_ms:
                break

    def _show(self, prompts: list[Prompt]) -> None:
        self.prompts += prompts
        for p in prompts:
            if p.kind is PromptKind.GO and p.label is not None:
                label = self.perform(p.label, self.round)
                if label is None:  # the person does nothing
                    continue
                rec = generate_session(self.rng, PERSON, [label], idle_s=(0.2, 0.3))
                self._feed(_shifted(rec, self.t_ms + 20.0), math.inf)

    def run(self, adapt: Callable[[Enrolment], list[Prompt]]) -> None:
        self._show(self.enrolment.start())
        while self.enrolment.stage is not Stage.DONE:
            if self.enrolment.stage is Stage.ADAPTING:
                self.round += 1
                self._show(adapt(self.enrolment))
                continue
            deadline_ms = 1000.0 * self.enrolment.next_deadline()
            if math.isinf(deadline_ms):  # waiting for the watch: send a sample
                deadline_ms = self.t_ms + 100.0
            gap_s = max(2.0, (deadline_ms - self.t_ms) / 1000.0 + 0.5)
            idle = generate_negative(self.rng, PERSON, "idle", gap_s)
            self._feed(_shifted(idle, self.t_ms + 20.0), deadline_ms)
            self._show(self.enrolment.tick(self.t_ms / 1000.0))


def _adapt(enrolment: Enrolment) -> list[Prompt]:
    base = starter_model("spotter")
    tuned = personalise("spotter", base, enrolment.training_data())
    return enrolment.adapted(load_recogniser("spotter", tuned.model))


def test_three_of_each_a_check_and_done() -> None:
    """The person does what is prompted: 3 of each, personalised, all pass."""
    plan = EnrolmentPlan(labels=("up", "down", "left"), pace=PACE)
    enrolment = Enrolment(plan)
    watch = ScriptedWatch(enrolment, lambda label, _: label)
    watch.run(_adapt)
    assert enrolment.attempts == 1
    assert [c.label for c in enrolment.checks] == ["up", "down", "left"]
    assert all(c.passed for c in enrolment.checks)
    assert enrolment.failed == ()
    data = enrolment.training_data()
    assert [e.label for e in data[0].events] == ["up", "down", "left"] * 3
    assert data[0].meta["person"] == "recording:me"
    messages = [p.message for p in watch.prompts]
    assert "personalising: hold on" in messages
    assert "check: each gesture once more" in messages
    verdicts = [p for p in watch.prompts if p.kind is PromptKind.RECOGNISED]
    assert [(p.label, p.message) for p in verdicts] == [
        ("up", "recognised UP"),
        ("down", "recognised DOWN"),
        ("left", "recognised LEFT"),
    ]
    assert [p.kind for p in watch.prompts].count(PromptKind.ADAPTING) == 1
    # A result stays on the screen through the rest: the next prompt is a
    # ready (or the end).
    kinds = [p.kind for p in watch.prompts]
    after = [kinds[i + 1] for i, k in enumerate(kinds) if k is PromptKind.RECOGNISED]
    assert after == [PromptKind.READY, PromptKind.READY, PromptKind.DONE]
    assert not any(p.kind is PromptKind.MISSED for p in watch.prompts)
    assert messages[-1] == "done: 3 of 3 recognised"
    # Every round is kept as data: the collection and the check.
    rounds = enrolment.rounds()
    assert [[e.label for e in r.events] for r in rounds] == [
        ["up", "down", "left"] * 3,
        ["up", "down", "left"],
    ]
    # The collected repetitions are a usable recording: the personalised
    # model recognises them.
    tuned = personalise("spotter", starter_model("spotter"), data)
    result = stream(load_recogniser("spotter", tuned.model), data[0])
    assert [d.label for d in result.detections][:3] == ["up", "down", "left"]


def test_a_gesture_the_check_misses_is_collected_again() -> None:
    """Prompted Down in the first check, the person swipes up: Down again, then done."""

    def perform(label: str, round_: int) -> str:
        return "up" if (label == "down" and round_ == 1) else label

    plan = EnrolmentPlan(labels=("up", "down"), pace=PACE, retries=1)
    enrolment = Enrolment(plan)
    assert enrolment.progress == (0, 8)  # 2 x 3, then a check of 2
    watch = ScriptedWatch(enrolment, perform)
    watch.run(_adapt)
    # 6 collected, a check of 2, Down again 3 times, a second check of 2.
    assert enrolment.progress == (13, 13)
    first, second = enrolment.checks[:2], enrolment.checks[2:]
    assert [(c.label, c.passed) for c in first] == [("up", True), ("down", False)]
    assert first[1].recognised == "up"
    assert all(c.passed for c in second)
    assert enrolment.attempts == 2
    # Trained on: the collection and Down again, not the check (its swiped-up
    # "Down" would teach that an upward swipe is Down); kept: every round.
    rounds = enrolment.training_data()
    assert [[e.label for e in r.events] for r in rounds] == [
        ["up", "down"] * 3,
        ["down"] * 3,
    ]
    kept = [[e.label for e in r.events] for r in enrolment.rounds()]
    assert kept[1] == ["up", "down"]  # the first check, as prompted
    assert "again: DOWN" in [p.message for p in watch.prompts]
    missed = [p for p in watch.prompts if p.kind is PromptKind.MISSED]
    assert [(p.label, p.message) for p in missed] == [("down", "missed DOWN (saw UP)")]


def test_what_is_still_missed_after_the_retries_is_reported() -> None:
    """With no retries a missed gesture ends the enrolment, named as failed."""
    plan = EnrolmentPlan(labels=("up", "down"), pace=PACE, retries=0)
    enrolment = Enrolment(plan)
    watch = ScriptedWatch(enrolment, lambda label, r: "up" if r == 1 else label)
    watch.run(_adapt)
    assert enrolment.failed == ("down",)
    assert watch.prompts[-1].message == "done: 1 of 2 recognised"
    assert enrolment.on_frame(next(_shifted(_idle(), 0.0)), 999.0) == []
    assert enrolment.tick(999.0) == []
    assert math.isinf(enrolment.next_deadline())


def test_a_check_repetition_with_nothing_done_is_missed_when_the_next_is_prompted() -> (
    None
):
    """No detection while Up is open: missed (nothing seen) before Down's prompt."""
    plan = EnrolmentPlan(labels=("up", "down"), pace=PACE, retries=0)
    enrolment = Enrolment(plan)
    watch = ScriptedWatch(
        enrolment, lambda label, r: None if r == 1 and label == "up" else label
    )
    watch.run(_adapt)
    assert [(c.label, c.recognised, c.passed) for c in enrolment.checks] == [
        ("up", None, False),
        ("down", "down", True),
    ]
    kinds = [(p.kind, p.label) for p in watch.prompts]
    at = kinds.index((PromptKind.MISSED, "up"))
    assert kinds[at + 1] == (PromptKind.READY, "down")
    assert "missed UP" in [p.message for p in watch.prompts]
    assert enrolment.failed == ("up",)


def _idle() -> Recording:
    return generate_negative(np.random.default_rng(1), PERSON, "idle", 2.0)


def test_misuse_is_refused() -> None:
    """Bad plans, a model before the round, no data: clear errors."""
    with pytest.raises(UsageError):
        EnrolmentPlan(labels=())
    with pytest.raises(UsageError):
        EnrolmentPlan(repetitions=0)
    with pytest.raises(UsageError):
        EnrolmentPlan(retries=-1)
    enrolment = Enrolment(EnrolmentPlan(pace=PACE))
    with pytest.raises(UsageError, match="not waiting"):
        enrolment.adapted(load_recogniser("spotter", starter_model("spotter")))
    with pytest.raises(UsageError, match="no repetitions"):
        enrolment.training_data()
    with pytest.raises(DatasetError, match="no labelled"):
        personalise("spotter", starter_model("spotter"), [_idle()])
    with pytest.raises(DatasetError, match="no frames"):
        frames_recording([], [], {})


def test_confirmed_gestures_keep_what_the_pilot_did_not_correct() -> None:
    """A detection followed by quiet is a repetition; one corrected at once is not."""
    rng = np.random.default_rng(3)
    rec = generate_session(rng, PERSON, ["up", "down", "left"], idle_s=(3.5, 4.0))
    frames = list(rec.frames())
    e_up, e_down, e_left = rec.events
    collector = ConfirmedGestures(confirm_s=3.0)
    # Up stands; Down is corrected by a Left 1 s later (that Left stands, its
    # frames start after the Down); the real Left stands.
    pending = [
        (e_up.end_ms, "up"),
        (e_down.end_ms, "down"),
        (e_down.end_ms + 1000.0, "left"),
        (e_left.end_ms, "left"),
    ]
    for f in frames:
        now = f.watch_time_ms / 1000.0
        while pending and pending[0][0] <= f.watch_time_ms:
            t, label = pending.pop(0)
            collector.on_detection(Detection(label, 0.9, t), now)
        collector.on_frame(f, now)
    reps = collector.repetitions()
    assert [r.events[0].label for r in reps] == ["up", "left", "left"]
    assert collector.dropped == 1  # the corrected Down
    assert reps[1].events[0].start_ms > e_down.end_ms
    assert collector.confirmed_total == 3
    up = reps[0]
    assert up.events[0].start_ms <= e_up.start_ms
    assert up.meta["person"] == "recording:me"
    assert up.has("gx", "gy", "gz", "lx", "ly", "lz")
    tuned = personalise("spotter", starter_model("spotter"), reps)
    assert load_recogniser("spotter", tuned.model).labels


def test_confirmed_gestures_settings_and_thin_data() -> None:
    """Bad settings are refused; a detection with no frames around it is dropped."""
    with pytest.raises(UsageError):
        ConfirmedGestures(confirm_s=-1.0)
    with pytest.raises(UsageError):
        ConfirmedGestures(confirm_s=0.1, after_s=0.5)
    collector = ConfirmedGestures(confirm_s=0.5, after_s=0.0)
    frames = list(_idle().frames())
    collector.on_detection(Detection("up", 0.9, 10_000.0), 0.0)
    for f in frames:
        collector.on_frame(f, 10.0)
    assert collector.repetitions() == ()
    assert collector.dropped == 1
    assert collector.confirmed_total == 0
    event = GestureEvent(0.0, 1.0, "up")
    assert frames_recording(frames[:2], [event], {"a": "b"}).events == (event,)
    no_gyro = [dataclasses.replace(f, gyro_rad_s=None) for f in frames[:2]]
    assert not frames_recording(no_gyro, [], {}).has("gx", "gy", "gz")


def test_a_session_recording_gives_the_confirmed_gestures() -> None:
    """Detections as the daemon records them: confirmed ones become repetitions."""
    rng = np.random.default_rng(4)
    rec = generate_session(rng, PERSON, ["up", "down", "left"], idle_s=(3.5, 4.0))
    e_up, e_down, _ = rec.events
    # What the daemon's recorder writes: each recognised gesture as an event
    # at the watch time it completed. Down is corrected by a Right 1 s later;
    # Left is the last, 0.5 s before the recording ends: not known yet.
    t_end = float(rec.t_ms[-1])
    detected = [
        GestureEvent(e_up.end_ms, e_up.end_ms, "up"),
        GestureEvent(e_down.end_ms, e_down.end_ms, "down"),
        GestureEvent(e_down.end_ms + 1000.0, e_down.end_ms + 1000.0, "right"),
        GestureEvent(t_end - 500.0, t_end - 500.0, "left"),
    ]
    session = dataclasses.replace(
        rec, events=tuple(detected), meta={"subject": "pilot-7"}
    )
    got = confirmed_in_session(session)
    assert got.detections == 4
    assert [r.events[0].label for r in got.repetitions] == ["up", "right"]
    assert got.dropped == 1  # the corrected Down
    assert got.unconfirmed == 1  # the Left at the very end
    up = got.repetitions[0]
    assert up.events[0].start_ms <= e_up.start_ms
    assert up.events[0].end_ms >= e_up.end_ms
    assert up.meta["person"] == "recording:pilot-7"
    # A shorter confirmation window confirms the Down too.
    quick = confirmed_in_session(session, confirm_s=0.8, after_s=0.5)
    assert [r.events[0].label for r in quick.repetitions][:3] == ["up", "down", "right"]
