"""Streaming evaluation: run recordings through the online recogniser and score it.

The protocol (the same for every method, so numbers compare):

* Each whole recording is streamed, frame by frame, through the same
  :class:`~wristlinkd.core.recogniser.Recogniser` the daemon runs (after
  :meth:`~wristlinkd.core.recogniser.Recogniser.reset`); the recogniser
  resamples on the timestamps itself. Nothing is pre-cut.
* In a gesture recording, each labelled event's prediction is the **first**
  detection assigned to it (a detection from ``pre_ms`` before the event's
  start to ``post_ms`` after its end; an event spanning a whole recording,
  as in GRWD, takes the recording's first detection). No detection is
  ``none`` (a miss, a false negative). Every other detection in a gesture
  recording is a false positive (``extra``).
* In a negative recording (no events) every detection is a false positive;
  they are reported per minute, separately per ``meta["source"]``.
* Labels map to classes (``circle_cw`` and ``circle_ccw`` are both
  ``circle``) with the same table the daemon uses
  (:data:`wristlinkd.core.runner.DEFAULT_GESTURE_MAP`).
* Detection delay: detection time minus the end of the event's motion,
  estimated from the recording (the last sample whose motion energy
  exceeds 10 % of the event's peak), since dataset labels only bracket it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from wristlinkd.core.recogniser import Detection, Recogniser
from wristlinkd.core.recording import GestureEvent, Recording
from wristlinkd.core.resample import signal_matrix
from wristlinkd.core.runner import DEFAULT_GESTURE_MAP
from wristlinkd.learning.training import motion_energy

__all__ = [
    "CLASSES",
    "CLASS_OF",
    "NONE",
    "Evaluation",
    "StreamResult",
    "assign_detections",
    "evaluate_results",
    "motion_end_ms",
    "render_matrix",
    "result_of",
    "stream",
]

#: Recogniser label -> scored class (the daemon's default mapping).
CLASS_OF: Mapping[str, str] = {label: g.value for label, g in DEFAULT_GESTURE_MAP}
#: The five gestures, in the order of the paper's Fig. 3.
CLASSES: tuple[str, ...] = ("up", "down", "left", "right", "circle")
#: The column for "no detection".
NONE = "none"
_PRE_MS = 500.0
_POST_MS = 1500.0


@dataclass(frozen=True)
class StreamResult:
    """What the recogniser said about one recording.

    Attributes:
        name: the recording's ``meta["name"]``.
        source: ``meta["source"]`` (``grwd``, ``geotec``, ``generated``...).
        subject: ``meta["subject"]``.
        events: the labelled gestures (empty: a negative recording).
        detections: everything the recogniser emitted, in order.
        duration_s: the recording's length.
        motion_end_ms: per event, the estimated end of its motion.
    """

    name: str
    source: str
    subject: str
    events: tuple[GestureEvent, ...]
    detections: tuple[Detection, ...]
    duration_s: float
    motion_end_ms: tuple[float, ...] = ()


def motion_end_ms(recording: Recording, event: GestureEvent) -> float:
    """Return when the event's motion ends (last sample above 10 % of its peak)."""
    t, x = signal_matrix(recording)
    sel = (t >= event.start_ms) & (t <= event.end_ms)
    if sel.sum() < 2:
        return event.end_ms
    energy = motion_energy(x[sel])
    above = np.flatnonzero(energy >= 0.1 * energy.max())
    return float(t[sel][above[-1]]) if len(above) else event.end_ms


def stream(recogniser: Recogniser, recording: Recording) -> StreamResult:
    """Stream one recording through a recogniser (reset first); collect detections.

    Raises:
        DatasetError: if the recording has no orientation / linear acceleration.
    """
    recogniser.reset()
    detections = []
    for frame in recording.frames():
        d = recogniser.push(frame)
        if d is not None:
            detections.append(d)
    return result_of(recording, detections)


def result_of(recording: Recording, detections: Sequence[Detection]) -> StreamResult:
    """Return the result of ``recording`` with these detections (its metadata,
    duration and motion ends filled in)."""
    t = recording.t_ms
    duration = float(t.max() - t.min()) / 1000.0 if len(t) else 0.0
    meta = recording.meta
    return StreamResult(
        name=meta.get("name", ""),
        source=meta.get("source", "recording"),
        subject=meta.get("subject", ""),
        events=recording.events,
        detections=tuple(detections),
        duration_s=duration,
        motion_end_ms=tuple(motion_end_ms(recording, e) for e in recording.events),
    )


@dataclass(frozen=True)
class Evaluation:
    """The figures of one evaluation.

    Attributes:
        classes: row labels (actual gesture).
        columns: column labels (recognised gesture, then ``none``).
        confusion: shape ``(len(classes), len(columns))``, int, counts.
        fp_count: false positives per negative source.
        fp_minutes: minutes streamed per negative source.
        extra: further detections in gesture recordings.
        gesture_minutes: minutes of gesture recordings.
        delays_ms: detection delay of every correct detection.
        recordings: how many recordings were streamed.
        other_labels: predictions outside ``classes`` (counted as errors).
    """

    classes: tuple[str, ...]
    columns: tuple[str, ...]
    confusion: NDArray[np.int64]
    fp_count: Mapping[str, int] = field(default_factory=dict)
    fp_minutes: Mapping[str, float] = field(default_factory=dict)
    extra: int = 0
    gesture_minutes: float = 0.0
    delays_ms: tuple[float, ...] = ()
    recordings: int = 0
    other_labels: int = 0

    @property
    def gestures(self) -> int:
        """Return how many gesture events were scored."""
        return int(self.confusion.sum())

    @property
    def correct(self) -> int:
        """Return how many were recognised as the right class first."""
        k = len(self.classes)
        return int(np.trace(self.confusion[:, :k]))

    @property
    def accuracy(self) -> float:
        """Return correct / gestures (0 with no gestures)."""
        return self.correct / self.gestures if self.gestures else 0.0

    @property
    def false_negative_rate(self) -> float:
        """Return misses (no detection) / gestures."""
        misses = int(self.confusion[:, -1].sum())
        return misses / self.gestures if self.gestures else 0.0

    def per_class_false_negatives(self) -> dict[str, float]:
        """Return, per class, the fraction of its gestures with no detection."""
        out = {}
        for i, c in enumerate(self.classes):
            row = int(self.confusion[i].sum())
            out[c] = float(self.confusion[i, -1]) / row if row else 0.0
        return out

    def per_class_accuracy(self) -> dict[str, float]:
        """Return, per class, the fraction recognised correctly."""
        out = {}
        for i, c in enumerate(self.classes):
            row = int(self.confusion[i].sum())
            out[c] = float(self.confusion[i, i]) / row if row else 0.0
        return out

    def false_positives_per_min(self) -> dict[str, float]:
        """Return false positives per minute for each negative source."""
        return {
            s: self.fp_count.get(s, 0) / m if m > 0 else 0.0
            for s, m in sorted(self.fp_minutes.items())
        }

    def delay_summary(self) -> dict[str, float]:
        """Return the median, 90th percentile and mean delay (ms) and the count."""
        if not self.delays_ms:
            return {"count": 0, "median": 0.0, "p90": 0.0, "mean": 0.0}
        d = np.asarray(self.delays_ms)
        return {
            "count": len(d),
            "median": round(float(np.median(d)), 1),
            "p90": round(float(np.percentile(d, 90)), 1),
            "mean": round(float(d.mean()), 1),
        }

    def to_json(self) -> dict[str, object]:
        """Return the figures as a JSON-ready object (the ``--json`` contract)."""
        extra_rate = self.extra / self.gesture_minutes if self.gesture_minutes else 0.0
        return {
            "accuracy": round(self.accuracy, 4),
            "false_negative_rate": round(self.false_negative_rate, 4),
            "gestures": self.gestures,
            "correct": self.correct,
            "recordings": self.recordings,
            "confusion": {
                "rows": list(self.classes),
                "columns": list(self.columns),
                "counts": self.confusion.tolist(),
            },
            "per_gesture_false_negatives": {
                k: round(v, 4) for k, v in self.per_class_false_negatives().items()
            },
            "per_gesture_accuracy": {
                k: round(v, 4) for k, v in self.per_class_accuracy().items()
            },
            "false_positives_per_min": {
                k: round(v, 3) for k, v in self.false_positives_per_min().items()
            },
            "false_positives": {
                s: {"count": self.fp_count.get(s, 0), "minutes": round(m, 2)}
                for s, m in sorted(self.fp_minutes.items())
            },
            "extra_detections_per_min_in_gesture_recordings": round(extra_rate, 3),
            "detection_delay_ms": self.delay_summary(),
        }

    def render(self) -> str:
        """Return the confusion matrix and the figures as plain text."""
        lines = render_matrix(self.confusion, self.classes, self.columns, "recognised")
        lines.append("")
        lines.append(
            f"accuracy {100 * self.accuracy:.1f} % ({self.correct}/{self.gestures}), "
            f"false negatives {100 * self.false_negative_rate:.1f} %"
        )
        fn = self.per_class_false_negatives()
        lines.append(
            "false negatives per gesture: "
            + ", ".join(f"{k} {100 * v:.1f} %" for k, v in fn.items())
        )
        for s, rate in self.false_positives_per_min().items():
            lines.append(
                f"false positives on {s}: {rate:.2f} / min "
                f"({self.fp_count.get(s, 0)} in {self.fp_minutes[s]:.1f} min)"
            )
        if self.gesture_minutes:
            lines.append(
                f"extra detections in gesture recordings: {self.extra} "
                f"({self.extra / self.gesture_minutes:.2f} / min)"
            )
        d = self.delay_summary()
        if d["count"]:
            lines.append(
                f"detection delay after the motion ends: median {d['median']:.0f} ms, "
                f"90 % {d['p90']:.0f} ms"
            )
        return "\n".join(lines)


def render_matrix(
    counts: NDArray[np.int64],
    rows: Sequence[str],
    columns: Sequence[str],
    what: str,
) -> list[str]:
    """Return a confusion matrix as text lines: row percentages, row totals.

    Args:
        counts: shape ``(len(rows), len(columns))``.
        rows: actual classes.
        columns: ``what`` classes (recognised, predicted...).
        what: the column heading's verb.
    """
    width = max(8, *(len(c) for c in columns)) + 1
    corner = f"actual \\ {what}"
    lines = [corner.ljust(width + 6) + "".join(c.rjust(width) for c in columns)]
    for i, c in enumerate(rows):
        row = counts[i]
        total = int(row.sum())
        cells = "".join(
            (f"{100.0 * v / total:.1f}%" if total else "-").rjust(width) for v in row
        )
        lines.append(f"{c} ({total})".ljust(width + 6) + cells)
    return lines


def assign_detections(
    result: StreamResult,
) -> tuple[tuple[Detection | None, ...], tuple[Detection, ...]]:
    """Return each event's prediction and the detections assigned to no event.

    A detection belongs to the first event whose window (``pre_ms`` before
    its start to ``post_ms`` after its end) holds it and that has none yet;
    the rest are extra (every detection of a negative recording is).
    """
    predicted: list[Detection | None] = [None] * len(result.events)
    extras: list[Detection] = []
    for d in result.detections:
        slot = None
        for i, e in enumerate(result.events):
            inside = e.start_ms - _PRE_MS <= d.watch_time_ms <= e.end_ms + _POST_MS
            if inside and predicted[i] is None:
                slot = i
                break
        if slot is None:
            extras.append(d)
        else:
            predicted[slot] = d
    return tuple(predicted), tuple(extras)


def _class(label: str, class_of: Mapping[str, str]) -> str:
    return class_of.get(label, label)


def evaluate_results(
    results: Sequence[StreamResult],
    class_of: Mapping[str, str] = CLASS_OF,
    classes: Sequence[str] = CLASSES,
) -> Evaluation:
    """Score streamed recordings by the protocol in the module docstring.

    Args:
        results: from :func:`stream`.
        class_of: label -> class for events and detections.
        classes: the confusion matrix's rows (events of other classes are
            skipped; detections of other classes count as wrong).
    """
    k = len(classes)
    index = {c: i for i, c in enumerate(classes)}
    columns = (*classes, NONE)
    confusion = np.zeros((k, k + 1), dtype=np.int64)
    fp_count: dict[str, int] = {}
    fp_minutes: dict[str, float] = {}
    extra = 0
    gesture_minutes = 0.0
    delays: list[float] = []
    other = 0
    for r in results:
        if not r.events:
            fp_count[r.source] = fp_count.get(r.source, 0) + len(r.detections)
            fp_minutes[r.source] = fp_minutes.get(r.source, 0.0) + r.duration_s / 60.0
            continue
        gesture_minutes += r.duration_s / 60.0
        predicted, extras = assign_detections(r)
        extra += len(extras)
        ends = r.motion_end_ms or tuple(e.end_ms for e in r.events)
        for e, p, end in zip(r.events, predicted, ends, strict=True):
            truth = _class(e.label, class_of)
            if truth not in index:
                continue
            if p is None:
                confusion[index[truth], k] += 1
                continue
            guess = _class(p.label, class_of)
            if guess not in index:
                other += 1
                confusion[index[truth], k] += 1
                continue
            confusion[index[truth], index[guess]] += 1
            if guess == truth and math.isfinite(end):
                delays.append(p.watch_time_ms - end)
    return Evaluation(
        classes=tuple(classes),
        columns=columns,
        confusion=confusion,
        fp_count=fp_count,
        fp_minutes=fp_minutes,
        extra=extra,
        gesture_minutes=gesture_minutes,
        delays_ms=tuple(delays),
        recordings=len(results),
        other_labels=other,
    )
