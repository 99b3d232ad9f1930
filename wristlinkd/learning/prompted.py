"""A prompted recording session: when to prompt each repetition, and its label.

``wristlinkd record`` runs one :class:`PromptedSession`. The session is pure:
the edge feeds it the watch's samples (their watch time and arrival time)
and calls :meth:`PromptedSession.tick` when :meth:`PromptedSession.next_deadline`
passes; it returns :class:`Prompt` s to show on the watch and the terminal
(an on-screen word and a buzz) and the labelled :class:`GestureEvent` s to
write into the recording.

Schedule: wait for the watch's first sample, settle for ``lead_in_s``; then
for each repetition ``ready`` (a short buzz and the gesture's name, for
``ready_s``), ``go`` (a strong buzz: perform it now, within ``window_s``),
``rest`` (``rest_s``). Gestures are interleaved (up, down, ..., up, down,
...) so fatigue and drift spread over all of them. The labelled event spans
the ``go`` window, in watch time: the arrival-to-watch-time offset is taken
from the latest sample, so the label lines up with the samples even though
the watch's clock has its own zero. Training finds the gesture inside the
window (:mod:`wristlinkd.learning.training`), so the window may be generous.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

from wristlinkd.core.errors import UsageError
from wristlinkd.core.recording import GestureEvent

__all__ = ["Prompt", "PromptKind", "PromptedSession", "SessionPlan", "shown"]


def shown(label: str) -> str:
    """Return a label as the screen shows it (``circle_cw`` -> ``CIRCLE CW``)."""
    return label.upper().replace("_", " ")


class PromptKind(StrEnum):
    """What a prompt asks of the person."""

    WAITING = "waiting"  # no sample from the watch yet
    READY = "ready"  # get ready for the named gesture
    GO = "go"  # perform it now
    REST = "rest"  # relax
    DONE = "done"  # the session is over
    # Enrolment only (wristlinkd.learning.enrolment):
    ADAPTING = "adapting"  # the model is being personalised: wait
    RECOGNISED = "recognised"  # a check repetition was recognised
    MISSED = "missed"  # a check repetition was not (or as another gesture)


@dataclass(frozen=True, slots=True)
class SessionPlan:
    """What to record and at what pace.

    Attributes:
        labels: the gestures, in prompt order.
        repetitions: repetitions of each.
        lead_in_s: still time before the first prompt (fusion settles).
        ready_s: the "get ready" time before each repetition.
        window_s: the time given to perform each repetition.
        rest_s: still time after each repetition.
    """

    labels: tuple[str, ...] = ("up", "down", "left", "right", "circle")
    repetitions: int = 10
    lead_in_s: float = 3.0
    ready_s: float = 1.2
    window_s: float = 2.5
    rest_s: float = 1.5

    def __post_init__(self) -> None:
        if not self.labels or any(
            not label or "," in label or "\n" in label for label in self.labels
        ):
            raise UsageError("labels must be non-empty, without commas or newlines")
        if not 1 <= self.repetitions <= 1000:
            raise UsageError("repetitions must be in [1, 1000]")
        for name in ("lead_in_s", "ready_s", "window_s", "rest_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value <= 60.0):
                raise UsageError(f"{name} must be in [0, 60] s")
        if self.window_s <= 0.0:
            raise UsageError("window_s must be > 0")

    @property
    def total(self) -> int:
        """Return the number of repetitions in the session."""
        return len(self.labels) * self.repetitions

    def label_of(self, index: int) -> str:
        """Return the gesture of repetition ``index`` (interleaved order)."""
        return self.labels[index % len(self.labels)]

    @property
    def duration_s(self) -> float:
        """Return how long the session takes once the watch streams."""
        return self.lead_in_s + self.total * (
            self.ready_s + self.window_s + self.rest_s
        )


@dataclass(frozen=True, slots=True)
class Prompt:
    """One thing to tell the person.

    Attributes:
        kind: what is asked.
        label: the gesture concerned (``None`` while waiting or when done).
        index: the repetition (0-based) concerned.
        total: repetitions in the session.
        message: the on-screen text.
    """

    kind: PromptKind
    label: str | None
    index: int
    total: int
    message: str


class PromptedSession:
    """The schedule of one guided recording (module docstring)."""

    def __init__(self, plan: SessionPlan) -> None:
        """Start a session that waits for the watch's first sample."""
        self.plan = plan
        self._offset_ms: float | None = None  # watch time - arrival time
        self._phase = PromptKind.WAITING
        self._index = 0
        self._phase_end = math.inf
        self._go_start = 0.0
        self.events: list[GestureEvent] = []

    @property
    def done(self) -> bool:
        """Return whether every repetition has been prompted and labelled."""
        return self._phase is PromptKind.DONE

    @property
    def completed(self) -> int:
        """Return how many repetitions are labelled."""
        return len(self.events)

    def watch_time_ms(self, now: float) -> float:
        """Return the watch time corresponding to monotonic time ``now``.

        Raises:
            UsageError: before the first sample.
        """
        if self._offset_ms is None:
            raise UsageError("no sample yet: the watch's clock is unknown")
        return now * 1000.0 + self._offset_ms

    def on_sample(self, watch_time_ms: float, now: float) -> list[Prompt]:
        """Take a sample's watch time and arrival time; may start the session."""
        self._offset_ms = watch_time_ms - now * 1000.0
        if self._phase is PromptKind.WAITING:
            self._phase = PromptKind.REST  # the lead-in counts as a rest
            self._phase_end = now + self.plan.lead_in_s
            self._index = -1
            return [self._prompt(PromptKind.REST, None, 0, "hold still")]
        return []

    def next_deadline(self) -> float:
        """Return when :meth:`tick` must next be called (inf: waiting or done)."""
        return self._phase_end

    def start(self) -> list[Prompt]:
        """Return the first prompt: waiting for the watch."""
        return [self._prompt(PromptKind.WAITING, None, 0, "start the watch")]

    def tick(self, now: float) -> tuple[list[Prompt], list[GestureEvent]]:
        """Advance the schedule to ``now``.

        Returns:
            ``(prompts, events)``: what to show, and repetitions just labelled.
        """
        prompts: list[Prompt] = []
        events: list[GestureEvent] = []
        while now >= self._phase_end:
            at = self._phase_end
            if self._phase is PromptKind.READY:
                self._phase = PromptKind.GO
                self._go_start = at
                self._phase_end = at + self.plan.window_s
                label = self.plan.label_of(self._index)
                prompts.append(self._prompt(PromptKind.GO, label, self._index, "NOW"))
            elif self._phase is PromptKind.GO:
                label = self.plan.label_of(self._index)
                event = GestureEvent(
                    self.watch_time_ms(self._go_start), self.watch_time_ms(at), label
                )
                self.events.append(event)
                events.append(event)
                self._phase = PromptKind.REST
                self._phase_end = at + self.plan.rest_s
                prompts.append(self._prompt(PromptKind.REST, None, self._index, "rest"))
            else:  # REST (or the lead-in) ends
                self._index += 1
                if self._index >= self.plan.total:
                    self._phase = PromptKind.DONE
                    self._phase_end = math.inf
                    prompts.append(
                        self._prompt(PromptKind.DONE, None, self.plan.total, "done")
                    )
                    break
                self._phase = PromptKind.READY
                self._phase_end = at + self.plan.ready_s
                label = self.plan.label_of(self._index)
                prompts.append(self._prompt(PromptKind.READY, label, self._index, ""))
        return prompts, events

    def _prompt(
        self, kind: PromptKind, label: str | None, index: int, note: str
    ) -> Prompt:
        total = self.plan.total
        if kind is PromptKind.READY and label is not None:
            message = f"{shown(label)} ({index + 1}/{total})"
        elif kind is PromptKind.GO and label is not None:
            message = f"{shown(label)} {note}"
        else:
            message = note
        return Prompt(kind, label, index, total, message)
