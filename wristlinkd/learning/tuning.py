"""Fast what-if evaluation: compute each recording's trace once, then any threshold.

Streaming every recording once per candidate threshold would be slow, so
threshold sweeps and the choices made inside training compute each
recording's trace once and replay only the decision rule per threshold:

* a template set: the score trace by batch recomputation
  (:func:`wristlinkd.core.matcher.batch_scores`, the same numbers the
  incremental matcher produces on the same resampled segments), decided by
  :func:`wristlinkd.core.matcher.decide_trace`;
* a spotter: the probability trace per stream
  (:func:`wristlinkd.core.spotter.batch_probabilities`, the batch twin of
  the streaming spotter), decided by :func:`wristlinkd.core.spotter.decide`
  with the model's threshold replaced.

The result per threshold is the same :class:`~wristlinkd.learning.scoring.StreamResult`
list streaming would give (tested), so
:func:`~wristlinkd.learning.scoring.evaluate_results` scores it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from wristlinkd.core.matcher import STD_FLOOR, batch_scores, decide_trace
from wristlinkd.core.recogniser import Detection
from wristlinkd.core.recording import Recording
from wristlinkd.core.resample import resample, signal_matrix
from wristlinkd.core.signals import Signal
from wristlinkd.core.spotter import SpotterModel, batch_probabilities, decide
from wristlinkd.core.templates import TemplateSet
from wristlinkd.learning.scoring import StreamResult, result_of
from wristlinkd.learning.spotter_training import recording_arrays

__all__ = [
    "AtThreshold",
    "ScoreTrace",
    "results_at",
    "score_traces",
    "spotter_at_threshold",
    "templates_at_threshold",
]

_ALL = tuple(Signal)
_GYRO = {Signal.GX, Signal.GY, Signal.GZ}
F64 = NDArray[np.float64]

#: A threshold -> what streaming the traced recordings would give at it.
AtThreshold = Callable[[float], list[StreamResult]]
#: Told after each traced recording: ``(done, total, what)``.
_Progress = Callable[[int, int, str], None]


def _quiet(done: int, total: int, what: str) -> None:
    """Ignore progress."""


@dataclass(frozen=True)
class ScoreTrace:
    """One recording's scores on every grid sample, per gap-free segment.

    Attributes:
        result: the recording's metadata as a result with no detections.
        segments: per segment, grid times ``(T,)`` and scores ``(T, G)``.
    """

    result: StreamResult
    segments: tuple[tuple[F64, F64], ...]


def score_traces(
    ts: TemplateSet, recordings: Sequence[Recording], progress: _Progress = _quiet
) -> list[ScoreTrace]:
    """Return the score trace of every recording under a template set."""
    columns = [_ALL.index(s) for s in ts.signals]
    floor = np.array([STD_FLOOR[s] for s in ts.signals])
    gyro_cols = [j for j, s in enumerate(ts.signals) if s in _GYRO]
    out = []
    for i, rec in enumerate(recordings):
        t_ms, x = signal_matrix(rec)
        xs = x[:, columns]
        has_gyro = not np.isnan(xs[:, gyro_cols]).any() if gyro_cols else True
        available = np.array([has_gyro or s not in _GYRO for s in ts.signals])
        segs = []
        for seg in resample(t_ms, x, ts.rate_hz):
            data = np.nan_to_num(seg.x[:, columns])
            segs.append(
                (seg.t_ms, batch_scores(data, ts.templates, ts.sstar, floor, available))
            )
        out.append(ScoreTrace(result_of(rec, ()), tuple(segs)))
        progress(i + 1, len(recordings), "score traces")
    return out


def results_at(
    traces: Sequence[ScoreTrace],
    labels: Sequence[str],
    theta: float,
    latency_samples: int,
) -> list[StreamResult]:
    """Return what streaming would have detected at threshold ``theta``."""
    out = []
    for tr in traces:
        dets = []
        for t_grid, scores in tr.segments:
            for k, g in decide_trace(scores, theta, latency_samples):
                dets.append(Detection(labels[g], float(scores[k, g]), float(t_grid[k])))
        out.append(replace(tr.result, detections=tuple(dets)))
    return out


def templates_at_threshold(
    model: bytes, recordings: Sequence[Recording], progress: _Progress = _quiet
) -> AtThreshold:
    """Trace a template model over recordings once; return theta -> results.

    Raises:
        ModelError: if ``model`` is not a template file.
    """
    ts = TemplateSet.from_bytes(model)
    traces = score_traces(ts, recordings, progress)
    latency = round(ts.latency_s * ts.rate_hz)

    def at(theta: float) -> list[StreamResult]:
        return results_at(traces, ts.labels, theta, latency)

    return at


def _probability_streams(
    model: SpotterModel, rec: Recording
) -> list[tuple[F64, F64, F64]]:
    """Return the spotter's per-stream evaluations of a recording, as it streams.

    The frames the online spotter ignores (no gyroscope, a non-finite value)
    are left out first, exactly as it ignores them.
    """
    if not rec.has("gx", "gy", "gz"):
        return []
    t, acc, lin, gyro = recording_arrays(rec)
    ok = np.isfinite(t) & np.isfinite(np.hstack([acc, lin, gyro])).all(axis=1)
    return batch_probabilities(model, t[ok], acc[ok], lin[ok], gyro[ok])


def spotter_at_threshold(
    model: bytes, recordings: Sequence[Recording], progress: _Progress = _quiet
) -> AtThreshold:
    """Trace a spotter over recordings once; return threshold -> results.

    Raises:
        ModelError: if ``model`` is not a spotter file.
        DatasetError: if a recording with gyroscope rates has no linear
            acceleration or quaternion.
    """
    m = SpotterModel.from_bytes(model)
    traced = []
    for i, rec in enumerate(recordings):
        traced.append((result_of(rec, ()), _probability_streams(m, rec)))
        progress(i + 1, len(recordings), "probability traces")

    def at(threshold: float) -> list[StreamResult]:
        tuned = replace(m, threshold=threshold)
        out = []
        for blank, streams in traced:
            dets = [
                Detection(tuned.labels[k], p, t)
                for times, probs, posture in streams
                for t, k, p in decide(tuned, times, probs, posture)
            ]
            out.append(replace(blank, detections=tuple(dets)))
        return out

    return at
