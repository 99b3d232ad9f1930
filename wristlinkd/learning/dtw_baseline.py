"""The side-by-side baseline: 1-NN DTW (``dtw-python``) on pre-cut epochs.

Not a recogniser (it does no spotting, so it has no false positives to
count): each gesture recording is cut to one epoch, the ``N``-sample window
of most motion energy at the template rate (the same extraction training
uses, :func:`wristlinkd.learning.training.collect_epochs`), every signal
z-normalised within the epoch, and classified as its nearest training epoch
under multivariate DTW (Euclidean local cost, dtw-python's default
``symmetric2`` steps, a Sakoe-Chiba band of ``N / 5``). A Keogh lower bound
(valid for this band and cost) skips training epochs that cannot be nearer
than the best so far; the answer is the same as trying every one.
Folds are the same leave-subjects-out folds as the streaming evaluation.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from wristlinkd.core.recording import Recording
from wristlinkd.core.signals import Signal
from wristlinkd.learning.crossval import fold_of
from wristlinkd.learning.methods import Progress, no_progress
from wristlinkd.learning.scoring import CLASS_OF, CLASSES, render_matrix
from wristlinkd.learning.training import TrainParams, collect_epochs

__all__ = ["DtwResult", "cross_validate_dtw", "precut"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class DtwResult:
    """Pre-cut 1-NN DTW classification figures.

    Attributes:
        classes: row and column labels.
        confusion: ``(C, C)`` counts, actual x predicted.
        n: epoch length in samples; rate_hz: the grid rate.
    """

    classes: tuple[str, ...]
    confusion: NDArray[np.int64]
    n: int
    rate_hz: float

    @property
    def accuracy(self) -> float:
        """Return correct / epochs."""
        total = int(self.confusion.sum())
        return float(np.trace(self.confusion)) / total if total else 0.0

    def to_json(self) -> dict[str, object]:
        """Return the figures as a JSON-ready object."""
        return {
            "method": "dtw-baseline",
            "accuracy": round(self.accuracy, 4),
            "false_negative_rate": 0.0,
            "false_positives_per_min": {},
            "epochs": int(self.confusion.sum()),
            "epoch_s": round(self.n / self.rate_hz, 3),
            "confusion": {
                "rows": list(self.classes),
                "columns": list(self.classes),
                "counts": self.confusion.tolist(),
            },
            "note": "pre-cut epochs, no spotting: false positives are not defined",
        }

    def render(self) -> str:
        """Return the confusion matrix and accuracy as text."""
        lines = render_matrix(self.confusion, self.classes, self.classes, "predicted")
        lines.append(
            f"\n1-NN DTW on pre-cut {self.n / self.rate_hz:.1f} s epochs: accuracy "
            f"{100 * self.accuracy:.1f} % ({int(np.trace(self.confusion))}/"
            f"{int(self.confusion.sum())})"
        )
        return "\n".join(lines)


def precut(
    recordings: Sequence[Recording], n: int, rate_hz: float
) -> tuple[Array, list[str], list[int]]:
    """Return z-normalised epochs ``(M, N, 12)``, their classes and recordings.

    The third list gives, per epoch, the index of its recording.
    """
    params = TrainParams(n=n, rate_hz=rate_hz, max_lag=0, signals=tuple(Signal))
    xs: list[Array] = []
    classes: list[str] = []
    owners: list[int] = []
    for r, rec in enumerate(recordings):
        for label, es in collect_epochs([rec], params).items():
            for ctx in es.context:
                e = ctx.T  # (N, S)
                sd = e.std(axis=0)
                xs.append((e - e.mean(axis=0)) / np.where(sd > 1e-9, sd, 1.0))
                classes.append(CLASS_OF.get(label, label))
                owners.append(r)
    return (np.stack(xs) if xs else np.zeros((0, n, 12))), classes, owners


def _nearest(query: Array, train: Array, lower: Array, upper: Array, band: int) -> int:
    from dtw import dtw

    below = np.maximum(lower - query[None], 0.0)
    above = np.maximum(query[None] - upper, 0.0)
    lb = np.sqrt(np.sum((below + above) ** 2, axis=2)).sum(axis=1)
    best, best_i = np.inf, -1
    for i in np.argsort(lb, kind="stable"):
        if lb[i] >= best:
            break
        d = float(
            dtw(
                query,
                train[i],
                distance_only=True,
                window_type="sakoechiba",
                window_args={"window_size": band},
            ).distance
        )
        if d < best:
            best, best_i = d, int(i)
    return best_i


def _envelope(train: Array, band: int) -> tuple[Array, Array]:
    n = train.shape[1]
    lower = np.empty_like(train)
    upper = np.empty_like(train)
    for i in range(n):
        lo, hi = max(0, i - band), min(n, i + band + 1)
        lower[:, i] = train[:, lo:hi].min(axis=1)
        upper[:, i] = train[:, lo:hi].max(axis=1)
    return lower, upper


def cross_validate_dtw(
    gestures: Sequence[Recording],
    k: int,
    n: int = 70,
    rate_hz: float = 50.0,
    progress: Progress = no_progress,
) -> DtwResult:
    """Classify every gesture recording by 1-NN DTW against the other folds."""
    folds = fold_of(gestures, k)
    x, classes, owners = precut(gestures, n, rate_hz)
    epoch_fold = np.array([folds[r] for r in owners], dtype=np.int64)
    band = max(1, n // 5)
    index = {c: i for i, c in enumerate(CLASSES)}
    confusion = np.zeros((len(CLASSES), len(CLASSES)), dtype=np.int64)
    y = np.array(classes)
    done = 0
    for f in range(k):
        tr = np.flatnonzero(epoch_fold != f)
        te = np.flatnonzero(epoch_fold == f)
        train = x[tr]
        lower, upper = _envelope(train, band)
        for j in te:
            i = _nearest(x[j], train, lower, upper, band)
            a, p = y[j], y[tr[i]]
            if a in index and p in index:
                confusion[index[a], index[p]] += 1
            done += 1
            progress(done, len(x), f"fold {f + 1}/{k}")
    return DtwResult(CLASSES, confusion, n, rate_hz)
