"""Summary statistics of arm motion: how a data set's gestures and other motion move.

``wristlinkd stats`` prints these for any recordings (a data set, your own,
or the generated people), so the generator (:mod:`wristlinkd.learning.forearm`)
can be checked against real people by summary statistics instead of by
their recordings. Everything is measured on the spotter's own input (the
gravity-aligned channels at 50 Hz, :func:`wristlinkd.core.spotter.tilt_signals`)
and its own gesture extent (:func:`wristlinkd.learning.spotter_training.gesture_extent`:
the main bout of ``|gyro|`` above 0.6 rad/s inside the event):

* per gesture label: the bout's duration (s), its peak angular rate
  (rad/s), the angle swept (the integral of ``|gyro|``, rad), the share of
  the rotation about each gravity-aligned axis (x forward along the
  forearm's heading, y to its left, z up), and the forearm's posture at the
  start (``up . forearm``: 0 level, +-1 pointing down or up);
* per source of recordings without events: the share of time the arm
  moves (``|gyro|`` above the same 0.6 rad/s), bouts of motion per minute,
  their median duration and peak rate.

Each figure is given as its 10th, 50th and 90th percentile. Pure: recordings
in, numbers out.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from wristlinkd.core.recording import Recording
from wristlinkd.core.spotter import resample_streams, tilt_signals
from wristlinkd.learning.spotter_training import (
    SpotterSettings,
    gesture_extent,
    recording_arrays,
)

__all__ = ["motion_statistics"]

F64 = NDArray[np.float64]
_ST = SpotterSettings()
_GESTURE_STATS = (
    "duration_s", "peak_rate_rad_s", "angle_rad", "share_x", "share_y", "share_z",
    "posture",
)  # fmt: skip


def _quantiles(values: Sequence[float]) -> list[float]:
    q = np.percentile(np.asarray(values, dtype=np.float64), [10, 50, 90])
    return [round(float(v), 3) for v in q]


def _channels(rec: Recording) -> list[tuple[F64, F64]]:
    t, acc, lin, gyro = recording_arrays(rec)
    return resample_streams(
        t, tilt_signals(acc, lin, gyro), _ST.rate_hz, _ST.max_gap_ms
    )


def _smoothed_rate(ch: F64) -> F64:
    k = max(1, round(0.1 * _ST.rate_hz))
    rate = np.linalg.norm(ch[:, 3:6], axis=1)
    return np.convolve(rate, np.ones(k) / k, mode="same")


def motion_statistics(recordings: Sequence[Recording]) -> dict[str, object]:
    """Return the module docstring's statistics of recordings (JSON-ready).

    Recordings without gyroscope rates are skipped (counted).

    Raises:
        DatasetError: if a recording has gyroscope rates but neither linear
            acceleration nor a quaternion.
    """
    per_label: dict[str, dict[str, list[float]]] = {}
    per_source: dict[str, dict[str, list[float]]] = {}
    minutes: dict[str, float] = {}
    skipped = 0
    period_ms = 1000.0 / _ST.rate_hz
    for rec in recordings:
        if not rec.has("gx", "gy", "gz"):
            skipped += 1
            continue
        source = rec.meta.get("source", "recording")
        for ticks, ch in _channels(rec):
            if not rec.events:
                _negative(per_source.setdefault(source, {}), ch)
                minutes[source] = minutes.get(source, 0.0) + len(ch) / _ST.rate_hz / 60
            for ev in rec.events:
                first = int((ev.start_ms - ticks[0]) // period_ms)
                last = int(-((ticks[0] - ev.end_ms) // period_ms))
                ext = gesture_extent(ch[:, 3:6], first, last, _ST)
                if ext is not None:
                    _gesture(per_label.setdefault(ev.label, {}), ch, *ext)
    return {
        "how": "the spotter's gravity-aligned channels at 50 Hz; a gesture is "
        "its main bout of |gyro| above 0.6 rad/s; 10th, 50th, 90th percentiles",
        "gestures": {
            label: {"count": len(v["duration_s"])}
            | {k: _quantiles(v[k]) for k in _GESTURE_STATS}
            for label, v in sorted(per_label.items())
        },
        "other_motion": {
            source: {
                "minutes": round(minutes[source], 2),
                "moving_share": round(sum(v["moving"]) / max(sum(v["samples"]), 1), 4),
                "bouts_per_min": round(len(v["bout_s"]) / minutes[source], 2)
                if minutes[source] > 0
                else 0.0,
            }
            | (
                {
                    "bout_duration_s": _quantiles(v["bout_s"]),
                    "bout_peak_rate_rad_s": _quantiles(v["bout_peak"]),
                }
                if v["bout_s"]
                else {}
            )
            for source, v in sorted(per_source.items())
        },
        "skipped_without_gyro": skipped,
    }


def _gesture(out: dict[str, list[float]], ch: F64, a: int, b: int) -> None:
    g = ch[a : b + 1, 3:6]
    energy = (g**2).sum(axis=0)
    share = energy / max(float(energy.sum()), 1e-12)
    rate = np.linalg.norm(g, axis=1)
    values = (
        (b - a) / _ST.rate_hz,
        float(rate.max()),
        float(rate.sum()) / _ST.rate_hz,
        float(share[0]),
        float(share[1]),
        float(share[2]),
        float(ch[a, 6 + _ST.forearm_axis]),
    )
    for k, v in zip(_GESTURE_STATS, values, strict=True):
        out.setdefault(k, []).append(v)


def _negative(out: dict[str, list[float]], ch: F64) -> None:
    smooth = _smoothed_rate(ch)
    moving = smooth > _ST.activity_rad_s
    out.setdefault("moving", []).append(float(moving.sum()))
    out.setdefault("samples", []).append(float(len(moving)))
    out.setdefault("bout_s", [])
    out.setdefault("bout_peak", [])
    edges = np.flatnonzero(np.diff(np.concatenate([[0], moving.astype(int), [0]])))
    for start, end in zip(edges[::2], edges[1::2], strict=True):
        out["bout_s"].append((end - start) / _ST.rate_hz)
        out["bout_peak"].append(float(smooth[start:end].max()))
