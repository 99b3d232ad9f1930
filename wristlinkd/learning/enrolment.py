"""Personalisation from a few repetitions: a first-run enrolment and online adaptation.

The pure pieces a first-run flow on the watch (prompts by vibration and on
``/watch``, confirmation by continuing) and online adaptation need; the
edge owns the watch, the clock and the thread the adaptation runs on.

* :func:`personalise` is the personalisation API: a base model (the
  starter, or a cross-user model) and one person's labelled repetitions in,
  the personalised model file out (any method that can adapt,
  :func:`wristlinkd.learning.methods.adapt_model`). It takes seconds: the edge
  runs it off the control loop.
* :class:`Enrolment` is one first-run session, "three of each, a check,
  done": a guided collection (:class:`~wristlinkd.learning.prompted.PromptedSession`:
  ready, go, rest per repetition, gestures interleaved), then
  :attr:`Stage.ADAPTING` (the edge calls :func:`personalise` with
  :meth:`Enrolment.training_data` and hands the result back with
  :meth:`Enrolment.adapted`), then a check round (one more of each, streamed
  through the personalised recogniser as it comes, each repetition's result
  announced as soon as it is known: ``recognised`` at the first detection of
  the prompted gesture, ``missed`` at a detection of another one or when the
  next repetition is prompted with none), then done. A gesture the check
  misses is collected again and the model adapted once more, up to
  ``retries`` times; what is still missed then is reported, not hidden.
* :class:`ConfirmedGestures` collects the repetitions online adaptation
  learns from: the frames around each detection the pilot confirmed by
  continuing (no other detection within ``confirm_s``: a wrong command is
  usually corrected at once), as labelled recordings for :func:`personalise`.
  :func:`confirmed_in_session` runs it over a daemon session recording
  (``[recording]``: the samples with their fused frames, each recognised
  gesture an event at the watch time it completed), so the daemon, which
  never imports this package, only records and ``wristlinkd enrol --from``
  learns offline.

Frames go in as :class:`~wristlinkd.core.signals.SignalFrame` (what the
recogniser sees), with the monotonic ``now`` of their arrival.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from enum import StrEnum

import numpy as np

from wristlinkd.core.errors import DatasetError, UsageError
from wristlinkd.core.recogniser import Detection, Recogniser
from wristlinkd.core.recording import COLUMNS, GestureEvent, Recording
from wristlinkd.core.signals import SignalFrame
from wristlinkd.learning.methods import TrainedModel, TrainingData, adapt_model
from wristlinkd.learning.prompted import (
    Prompt,
    PromptedSession,
    PromptKind,
    SessionPlan,
    shown,
)
from wristlinkd.learning.scoring import CLASS_OF

__all__ = [
    "CheckResult",
    "ConfirmedGestures",
    "Enrolment",
    "EnrolmentPlan",
    "SessionGestures",
    "Stage",
    "confirmed_in_session",
    "frames_recording",
    "personalise",
]


def personalise(
    method: str,
    base: bytes,
    repetitions: Sequence[Recording],
    options: Mapping[str, float] | None = None,
) -> TrainedModel:
    """Return ``base`` personalised with one person's labelled repetitions.

    Args:
        method: the base model's method (``default`` follows the file).
        base: the base model file (the starter, or a cross-user model).
        repetitions: recordings with labelled gesture events (an enrolment's
            :meth:`Enrolment.training_data`, :class:`ConfirmedGestures`, or
            ``wristlinkd record``).
        options: adaptation options of the method.

    Raises:
        ModelError: for a method that cannot adapt or a base of another method.
        DatasetError: if no repetition holds a usable gesture.
    """
    if not any(r.events for r in repetitions):
        raise DatasetError("no labelled repetitions to personalise with")
    return adapt_model(method, base, TrainingData(tuple(repetitions)), options)


def frames_recording(
    frames: Sequence[SignalFrame],
    events: Sequence[GestureEvent],
    meta: Mapping[str, str],
) -> Recording:
    """Return frames as a recording (time, acc, gyro, lin, roll / pitch / yaw).

    Raises:
        DatasetError: with no frames.
    """
    if not frames:
        raise DatasetError("no frames to make a recording of")
    index = {name: i for i, name in enumerate(COLUMNS)}
    rows = np.full((len(frames), len(COLUMNS)), np.nan)
    for i, f in enumerate(frames):
        rows[i, 0] = f.watch_time_ms
        rows[i, index["ax"] : index["ax"] + 3] = f.acc_m_s2
        rows[i, index["lx"] : index["lx"] + 3] = f.lin_m_s2
        if f.gyro_rad_s is not None:
            rows[i, index["gx"] : index["gx"] + 3] = f.gyro_rad_s
        o = f.orientation
        rows[i, index["roll"] : index["roll"] + 3] = (
            o.roll_rad,
            o.pitch_rad,
            o.yaw_rad,
        )
    return Recording(meta=dict(meta), data=rows, events=tuple(events))


class Stage(StrEnum):
    """Where an enrolment is."""

    COLLECTING = "collecting"  # prompting and recording repetitions
    ADAPTING = "adapting"  # waiting for the personalised model
    CHECKING = "checking"  # one more of each, through the personalised model
    DONE = "done"


@dataclass(frozen=True, slots=True)
class EnrolmentPlan:
    """What to enrol and at what pace.

    Attributes:
        labels: the model's gesture labels to enrol, in prompt order.
        repetitions: repetitions of each to personalise with.
        check_repetitions: repetitions of each in the check round.
        retries: how often a gesture the check misses is collected again.
        pace: the guided schedule's timing (its labels and repetitions are
            set per round).
        person: the person id the repetitions are recorded under.
    """

    labels: tuple[str, ...] = (
        "up", "down", "left", "right", "circle_cw", "circle_ccw",
    )  # fmt: skip
    repetitions: int = 3
    check_repetitions: int = 1
    retries: int = 1
    pace: SessionPlan = field(default_factory=SessionPlan)
    person: str = "recording:me"

    def __post_init__(self) -> None:
        """Check the values.

        Raises:
            UsageError: for an empty label list or counts out of range.
        """
        if not self.labels or len(set(self.labels)) != len(self.labels):
            raise UsageError("labels must be distinct and at least one")
        if not (1 <= self.repetitions <= 100 and 1 <= self.check_repetitions <= 100):
            raise UsageError("repetitions and check_repetitions must be in [1, 100]")
        if not 0 <= self.retries <= 10:
            raise UsageError("retries must be in [0, 10]")

    def round(self, labels: Sequence[str], repetitions: int) -> SessionPlan:
        """Return the guided schedule of one round."""
        return replace(self.pace, labels=tuple(labels), repetitions=repetitions)


@dataclass(frozen=True, slots=True)
class CheckResult:
    """One check repetition.

    Attributes:
        label: the gesture prompted.
        recognised: what the personalised recogniser said first while the
            repetition was open, from its ``ready`` prompt to the next
            repetition's (``None``: nothing).
        passed: whether it was the prompted gesture (by class: both circle
            directions are Circle).
    """

    label: str
    recognised: str | None
    passed: bool


class Enrolment:
    """One first-run session (the module docstring's schedule).

    The edge calls :meth:`start`, then :meth:`on_frame` for every frame and
    :meth:`tick` at :meth:`next_deadline`, shows every returned prompt, and
    when :attr:`stage` is :attr:`Stage.ADAPTING` runs :func:`personalise`
    on :meth:`training_data` and calls :meth:`adapted` with a recogniser of
    the result.
    """

    def __init__(self, plan: EnrolmentPlan, class_of: Mapping[str, str] = CLASS_OF):
        """Start an enrolment (nothing is prompted before :meth:`start`)."""
        self.plan = plan
        self._class_of = class_of
        self.stage = Stage.COLLECTING
        self.attempts = 0
        self.checks: list[CheckResult] = []
        self._session = PromptedSession(plan.round(plan.labels, plan.repetitions))
        self._frames: list[SignalFrame] = []
        self._collected: list[Recording] = []
        self._recogniser: Recogniser | None = None
        self._open: tuple[int, str] | None = None  # the check repetition open
        self._rounds: list[Recording] = []
        self._now = 0.0

    def start(self) -> list[Prompt]:
        """Return the first prompt (waiting for the watch)."""
        return self._session.start()

    def next_deadline(self) -> float:
        """Return when :meth:`tick` must next be called (inf: nothing pending)."""
        if self.stage in (Stage.COLLECTING, Stage.CHECKING):
            return self._session.next_deadline()
        return math.inf

    def on_frame(self, frame: SignalFrame, now: float) -> list[Prompt]:
        """Take one frame (arrival time ``now``); return prompts to show.

        While checking, the first detection of the personalised recogniser
        in an open repetition decides it at once (a ``recognised`` or
        ``missed`` prompt); later ones until the next repetition are extra.
        """
        if self.stage not in (Stage.COLLECTING, Stage.CHECKING):
            return []
        self._now = now
        prompts = self._session.on_sample(frame.watch_time_ms, now)
        self._frames.append(frame)
        if self._recogniser is not None:
            d = self._recogniser.push(frame)
            if d is not None:
                prompts += self._judge(d.label)
        return prompts

    def tick(self, now: float) -> list[Prompt]:
        """Advance the schedule to ``now``; return prompts to show."""
        if self.stage not in (Stage.COLLECTING, Stage.CHECKING):
            return []
        self._now = now
        prompts, _ = self._session.tick(now)
        if self.stage is Stage.CHECKING:
            prompts = self._with_verdicts(prompts)
        if not self._session.done:
            return prompts
        prompts = [p for p in prompts if p.kind is not PromptKind.DONE]
        recording = self._round_recording()
        if self.stage is Stage.COLLECTING:
            self._collected.append(recording)
            self.stage = Stage.ADAPTING
            total = self._session.plan.total
            adapting = Prompt(
                PromptKind.ADAPTING, None, total, total, "personalising: hold on"
            )
            return [*prompts, adapting]
        return [*prompts, *self._after_check(recording)]

    def training_data(self) -> tuple[Recording, ...]:
        """Return every round's collected repetitions (for :func:`personalise`).

        Raises:
            UsageError: before the first round is collected.
        """
        if not self._collected:
            raise UsageError("no repetitions collected yet")
        return tuple(self._collected)

    def rounds(self) -> tuple[Recording, ...]:
        """Return every finished round's recording, collection and check alike.

        Each has one event per prompted repetition, labelled as prompted:
        the whole enrolment as data, to train on again later.
        """
        return tuple(self._rounds)

    def adapted(self, recogniser: Recogniser) -> list[Prompt]:
        """Take the personalised recogniser; start the check round.

        Raises:
            UsageError: unless the enrolment is waiting for it.
        """
        if self.stage is not Stage.ADAPTING:
            raise UsageError(f"not waiting for a model (stage {self.stage.value})")
        self.attempts += 1
        self._recogniser = recogniser
        recogniser.reset()
        self._open = None
        self.stage = Stage.CHECKING
        self._session = PromptedSession(
            self.plan.round(self.plan.labels, self.plan.check_repetitions)
        )
        return self._lead_in("check: each gesture once more")

    @property
    def progress(self) -> tuple[int, int]:
        """Return (repetitions done, repetitions planned so far), every round.

        The plan grows when a missed gesture is collected again.
        """
        done = sum(len(r.events) for r in self._rounds)
        planned = done
        if self.stage in (Stage.COLLECTING, Stage.CHECKING):
            done += self._session.completed
            planned += self._session.plan.total
        if self.stage in (Stage.COLLECTING, Stage.ADAPTING):
            planned += len(self.plan.labels) * self.plan.check_repetitions
        return done, planned

    @property
    def failed(self) -> tuple[str, ...]:
        """Return the labels the latest check missed, in plan order."""
        latest = self.checks[-len(self.plan.labels) * self.plan.check_repetitions :]
        missed = {c.label for c in latest if not c.passed}
        return tuple(label for label in self.plan.labels if label in missed)

    # -- internals -----------------------------------------------------------

    def _note(self, message: str) -> Prompt:
        return Prompt(PromptKind.REST, None, 0, self._session.plan.total, message)

    def _lead_in(self, message: str) -> list[Prompt]:
        """Start the new round's lead-in, shown as ``message`` (not "hold still").

        The note stays on the screen through the lead-in, long enough to read.
        """
        self._session.on_sample(self._last_time_ms(), self._now)
        return [self._note(message)]

    def _judge(self, recognised: str | None) -> list[Prompt]:
        """Decide the open check repetition (``recognised``: the detection)."""
        if self._open is None:  # none open, or already decided
            return []
        index, label = self._open
        self._open = None
        passed = recognised is not None and self._class_of.get(
            recognised, recognised
        ) == self._class_of.get(label, label)
        self.checks.append(CheckResult(label, recognised, passed))
        total = self._session.plan.total
        if passed:
            return [
                Prompt(
                    PromptKind.RECOGNISED,
                    label,
                    index,
                    total,
                    f"recognised {shown(label)}",
                )
            ]
        seen = f" (saw {shown(recognised)})" if recognised is not None else ""
        message = f"missed {shown(label)}{seen}"
        return [Prompt(PromptKind.MISSED, label, index, total, message)]

    def _with_verdicts(self, prompts: list[Prompt]) -> list[Prompt]:
        """Close the open repetition (missed) at the next ``ready`` or the end.

        The ``rest`` that ends the ``go`` of a repetition already decided is
        left out: the result stays on the screen through the rest.
        """
        out: list[Prompt] = []
        for p in prompts:
            if p.kind in (PromptKind.READY, PromptKind.DONE):
                out += self._judge(None)
            if p.kind is PromptKind.READY and p.label is not None:
                self._open = (p.index, p.label)
            if p.kind is PromptKind.REST and self._open is None:
                continue  # (tick's rests all end a go)
            out.append(p)
        return out

    def _last_time_ms(self) -> float:
        return self._frames[-1].watch_time_ms if self._frames else 0.0

    def _round_recording(self) -> Recording:
        frames, self._frames = self._frames, []
        meta = {
            "source": "recording",
            "person": self.plan.person,
            "subject": self.plan.person,
            "name": f"enrolment/{self.stage.value}/{self.attempts}",
        }
        recording = frames_recording(frames, self._session.events, meta)
        self._rounds.append(recording)
        return recording

    def _after_check(self, recording: Recording) -> list[Prompt]:
        self._recogniser = None
        failed = self.failed
        if not failed or self.attempts > self.plan.retries:
            self.stage = Stage.DONE
            total = len(self.plan.labels)
            return [
                Prompt(
                    PromptKind.DONE,
                    None,
                    total,
                    total,
                    f"done: {total - len(failed)} of {total} recognised",
                )
            ]
        # The check's round is not trained on: a missed repetition may hold
        # another gesture, or none, under its prompted label, and its frames
        # unlabelled would read as motion that is no gesture. The missed
        # gestures are collected again instead (the round stays in rounds()).
        self.stage = Stage.COLLECTING
        self._session = PromptedSession(self.plan.round(failed, self.plan.repetitions))
        return self._lead_in("again: " + ", ".join(shown(label) for label in failed))


class ConfirmedGestures:
    """Online adaptation's repetitions: detections the pilot confirmed by continuing.

    Frames go in as they come; the last ``before_s + after_s`` of them are
    kept. A detection is pending until ``confirm_s`` later: if another
    detection comes first it is dropped (the pilot corrected it, or it was
    part of a jittery burst), otherwise it is confirmed and the frames from
    ``before_s`` before it (but not before the previous detection: that
    motion was another gesture) to ``after_s`` after it become one labelled
    recording (an event spanning them: training finds the gesture inside).
    """

    def __init__(
        self,
        person: str = "recording:me",
        confirm_s: float = 3.0,
        before_s: float = 2.5,
        after_s: float = 0.5,
        keep: int = 60,
    ) -> None:
        """Start an empty collector.

        Raises:
            UsageError: for a negative time or ``keep < 1``.
        """
        for name, value in (
            ("confirm_s", confirm_s),
            ("before_s", before_s),
            ("after_s", after_s),
        ):
            if not (math.isfinite(value) and value >= 0.0):
                raise UsageError(f"{name} must be finite and >= 0")
        if confirm_s < after_s or keep < 1:
            raise UsageError("need confirm_s >= after_s and keep >= 1")
        self.person = person
        self.confirm_s = confirm_s
        self.before_ms = before_s * 1000.0
        self.after_ms = after_s * 1000.0
        self._frames: deque[SignalFrame] = deque()
        self._pending: tuple[Detection, float, float] | None = None
        self._last_ms = -math.inf
        self._confirmed: deque[Recording] = deque(maxlen=keep)
        self.confirmed_total = 0
        self.dropped = 0

    def on_frame(self, frame: SignalFrame, now: float) -> None:
        """Keep a frame; confirm the pending detection when its time has come."""
        self._frames.append(frame)
        while (
            self._frames
            and frame.watch_time_ms - self._frames[0].watch_time_ms
            > self.before_ms + self.after_ms + 1000.0 * self.confirm_s
        ):
            self._frames.popleft()
        if self._pending is not None and now >= self._pending[1]:
            self._confirm(self._pending[0], self._pending[2])
            self._pending = None

    def on_detection(self, detection: Detection, now: float) -> None:
        """Take a detection; a pending one it follows too soon is dropped."""
        if self._pending is not None:
            self.dropped += 1
        self._pending = (detection, now + self.confirm_s, self._last_ms)
        self._last_ms = detection.watch_time_ms

    def repetitions(self) -> tuple[Recording, ...]:
        """Return the confirmed repetitions kept (oldest first)."""
        return tuple(self._confirmed)

    def _confirm(self, d: Detection, previous_ms: float) -> None:
        t0 = max(d.watch_time_ms - self.before_ms, previous_ms)
        t1 = d.watch_time_ms + self.after_ms
        frames = [f for f in self._frames if t0 < f.watch_time_ms <= t1]
        if len(frames) < 2:
            self.dropped += 1
            return
        self.confirmed_total += 1
        event = GestureEvent(frames[0].watch_time_ms, frames[-1].watch_time_ms, d.label)
        meta = {
            "source": "recording",
            "person": self.person,
            "subject": self.person,
            "name": f"confirmed/{self.confirmed_total}",
        }
        self._confirmed.append(frames_recording(frames, [event], meta))


@dataclass(frozen=True, slots=True)
class SessionGestures:
    """What a session recording gives online adaptation.

    Attributes:
        repetitions: the confirmed detections, as labelled recordings.
        detections: recognised gestures in the session.
        dropped: detections another followed within ``confirm_s`` (or with
            no frames around them).
        unconfirmed: detections too near the end of the recording to know.
    """

    repetitions: tuple[Recording, ...]
    detections: int
    dropped: int
    unconfirmed: int


def confirmed_in_session(
    session: Recording,
    confirm_s: float = 3.0,
    before_s: float = 2.5,
    after_s: float = 0.5,
) -> SessionGestures:
    """Return the gestures the pilot confirmed by continuing in a session recording.

    The recording is the daemon's (``[recording]``): its events are the
    recognised gestures, each at the watch time it completed. The frames
    and detections are replayed through :class:`ConfirmedGestures` in watch
    time (which stands for arrival time here: the recording has no other).

    Raises:
        DatasetError: if the recording has no fused orientation.
        UsageError: for bad times (as :class:`ConfirmedGestures`).
    """
    detections = sorted(
        (Detection(e.label, 1.0, e.end_ms) for e in session.events),
        key=lambda d: d.watch_time_ms,
    )
    person = session.meta.get("person") or (
        "recording:" + session.meta.get("subject", "me")
    )
    collector = ConfirmedGestures(
        person, confirm_s, before_s, after_s, keep=max(1, len(detections))
    )
    pending = 0
    for frame in session.frames():
        now = frame.watch_time_ms / 1000.0
        while pending < len(detections) and (
            detections[pending].watch_time_ms <= frame.watch_time_ms
        ):
            collector.on_detection(detections[pending], now)
            pending += 1
        collector.on_frame(frame, now)
    decided = collector.confirmed_total + collector.dropped
    return SessionGestures(
        repetitions=collector.repetitions(),
        detections=len(detections),
        dropped=collector.dropped,
        unconfirmed=len(detections) - decided,
    )
