"""Resampling an irregular watch stream onto the matcher's uniform grid.

Watches deliver samples with jittery timestamps and at different rates (a
Wear OS watch at about 50 Hz, a browser at 60 Hz, GRWD's band at 100-180
rows/s with 2-13 ms steps). The matcher's windows and templates are counted
in samples, so every stream is first put on one uniform grid.

The grid rate is a property of a template file (``rate_hz``, default
:data:`DEFAULT_RATE_HZ` = 50 Hz): forearm gestures carry almost nothing above
5 Hz, 50 Hz is the lowest rate common watches deliver (so the resampler
rarely has to invent samples), and it halves the per-sample cost of 100 Hz.

Rules:

* The grid starts at the first sample's watch time; grid sample ``k`` is at
  ``t0 + k / rate_hz``, linearly interpolated between the two input samples
  around it (angles along the shorter arc).
* Angle columns (roll and yaw) come out **unwrapped**: continuous across the
  +-pi seam, so a window never sees a 2 pi jump (correlation is
  shift-invariant, so the offset is harmless).
* A step longer than ``max_gap_ms`` is a gap: the grid restarts at the new
  sample and :attr:`Resampler.restarted` tells the consumer to forget its
  window instead of gluing unrelated samples together.
* A sample whose time is not after the previous one is dropped and counted.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from wristlinkd.core.errors import UsageError
from wristlinkd.core.recording import Recording
from wristlinkd.core.signals import Signal

__all__ = [
    "ANGLE_COLUMNS",
    "DEFAULT_MAX_GAP_MS",
    "DEFAULT_RATE_HZ",
    "Resampler",
    "Segment",
    "resample",
    "signal_matrix",
]

#: The matcher's default grid rate (see the module docstring for why).
DEFAULT_RATE_HZ = 50.0
#: A step longer than this restarts the grid (the window is reset).
DEFAULT_MAX_GAP_MS = 250.0
#: Columns of the :class:`Signal` vector that are angles wrapping at +-pi
#: (pitch lives in [-pi/2, pi/2] and does not wrap).
ANGLE_COLUMNS: tuple[int, ...] = (
    tuple(Signal).index(Signal.ROLL),
    tuple(Signal).index(Signal.YAW),
)
_TWO_PI = 2.0 * math.pi
_WIDTH = len(Signal)


def _check_rate(rate_hz: float, max_gap_ms: float) -> None:
    if not (math.isfinite(rate_hz) and 1.0 <= rate_hz <= 1000.0):
        raise UsageError("rate_hz must be in [1, 1000]")
    if not (math.isfinite(max_gap_ms) and 1000.0 / rate_hz <= max_gap_ms <= 10_000.0):
        raise UsageError("max_gap_ms must be in [one grid period, 10 s]")


class Resampler:
    """Stream resampler: irregular samples in, uniform grid samples out.

    Each :meth:`push` writes the grid samples it completes into
    :attr:`out` (rows ``0 .. count-1``) and their times into :attr:`t_out`;
    both buffers are preallocated, nothing is allocated per sample.

    Attributes:
        out: shape ``(capacity, width)``, float64, the grid samples of the
            last push.
        t_out: shape ``(capacity,)``, the watch times (ms) of those samples.
        restarted: whether the last push began a new segment (first sample,
            after a gap, or after the watch clock jumped back by more than a
            gap): the consumer must reset its window first.
        dropped: samples dropped because their time did not advance.
        gaps: how many gaps restarted the grid.
    """

    def __init__(
        self,
        rate_hz: float = DEFAULT_RATE_HZ,
        max_gap_ms: float = DEFAULT_MAX_GAP_MS,
        width: int = _WIDTH,
        angle_columns: Sequence[int] = ANGLE_COLUMNS,
    ) -> None:
        """Create a resampler for ``width``-column samples.

        Raises:
            UsageError: for a rate outside [1, 1000] Hz, a gap limit shorter
                than one period, or angle columns outside the width.
        """
        _check_rate(rate_hz, max_gap_ms)
        if any(not 0 <= c < width for c in angle_columns):
            raise UsageError("angle column outside the sample width")
        self.rate_hz = rate_hz
        self.period_ms = 1000.0 / rate_hz
        self.max_gap_ms = max_gap_ms
        capacity = math.ceil(max_gap_ms / self.period_ms) + 2
        self.out: NDArray[np.float64] = np.zeros((capacity, width))
        self.t_out: NDArray[np.float64] = np.zeros(capacity)
        self._out_rows = [self.out[k] for k in range(capacity)]
        self._angle_list = [int(c) for c in angle_columns]
        self._prev = np.zeros(width)  # last input, angles unwrapped
        self._cur = np.zeros(width)
        self._step = np.zeros(width)
        self._prev_t = math.nan
        self._next_t = math.nan
        self.restarted = False
        self.dropped = 0
        self.gaps = 0

    def reset(self) -> None:
        """Forget the stream: the next sample starts a new grid."""
        self._prev_t = math.nan

    def push(self, t_ms: float, values: NDArray[np.float64]) -> int:
        """Take one input sample; return how many grid samples it completed.

        Args:
            t_ms: the sample's watch time.
            values: shape ``(width,)``; angle columns in radians (any
                wrapping), NaN for a signal the watch does not send.

        Returns:
            ``count``: rows ``out[:count]`` at times ``t_out[:count]`` are new.
        """
        self.restarted = False
        if not math.isfinite(t_ms):
            self.dropped += 1
            return 0
        if math.isnan(self._prev_t):
            return self._start(t_ms, values)
        dt = t_ms - self._prev_t
        if dt <= 0.0:
            if dt < -self.max_gap_ms:
                # The watch clock jumped back (a reset, a new watch on the
                # same stream): start over, or every sample until the clock
                # catches up again would be dropped.
                self.gaps += 1
                return self._start(t_ms, values)
            self.dropped += 1
            return 0
        if dt > self.max_gap_ms:
            self.gaps += 1
            return self._start(t_ms, values)
        cur, prev, step = self._cur, self._prev, self._step
        np.copyto(cur, values)
        # Unwrap the angles against the previous (already unwrapped) value.
        for c in self._angle_list:
            p = float(prev[c])
            cur[c] = p + (float(cur[c]) - p + math.pi) % _TWO_PI - math.pi
        t_next = self._next_t
        if t_next > t_ms:  # no grid sample due yet (a faster watch): remember it
            self._prev_t = t_ms
            self._prev, self._cur = cur, prev
            return 0
        np.subtract(cur, prev, out=step)
        count = 0
        t_prev = self._prev_t
        rows, t_out = self._out_rows, self.t_out
        while t_next <= t_ms:
            row = rows[count]
            np.multiply(step, (t_next - t_prev) / dt, out=row)
            row += prev
            t_out[count] = t_next
            count += 1
            t_next += self.period_ms
        self._next_t = t_next
        self._prev_t = t_ms
        self._prev, self._cur = cur, prev  # swap: no copy
        return count

    def _start(self, t_ms: float, values: NDArray[np.float64]) -> int:
        self.restarted = True
        np.copyto(self._prev, values)
        self.out[0] = values
        self.t_out[0] = t_ms
        self._prev_t = t_ms
        self._next_t = t_ms + self.period_ms
        return 1


class Segment:
    """One gap-free stretch of a stream on the uniform grid.

    Attributes:
        t_ms: shape ``(n,)``, grid times.
        x: shape ``(n, width)``, float64, the resampled signals (angles
            unwrapped), NaN where the stream had none.
    """

    __slots__ = ("t_ms", "x")

    def __init__(self, t_ms: NDArray[np.float64], x: NDArray[np.float64]) -> None:
        self.t_ms = t_ms
        self.x = x

    def __len__(self) -> int:
        return len(self.t_ms)


def resample(
    t_ms: NDArray[np.float64],
    x: NDArray[np.float64],
    rate_hz: float = DEFAULT_RATE_HZ,
    max_gap_ms: float = DEFAULT_MAX_GAP_MS,
    angle_columns: Sequence[int] = ANGLE_COLUMNS,
) -> list[Segment]:
    """Resample a whole stream at once; the same result as :class:`Resampler`.

    Vectorised (for training and evaluation over datasets); a test checks
    it equals feeding the samples one by one to a :class:`Resampler`.

    Args:
        t_ms: shape ``(n,)``, watch times.
        x: shape ``(n, width)``, one row per sample.
        rate_hz: grid rate.
        max_gap_ms: a longer step splits the stream.
        angle_columns: columns to unwrap.

    Returns:
        The gap-free segments in time order.

    Raises:
        UsageError: if the shapes disagree, or for the rate / gap limits
            :class:`Resampler` refuses.
    """
    _check_rate(rate_hz, max_gap_ms)
    t_ms = np.asarray(t_ms, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2 or t_ms.shape != (x.shape[0],):
        raise UsageError("resample needs t_ms (n,) and x (n, width)")
    # Drop what the streaming resampler drops: non-finite times and any
    # sample not after the last kept one (a running maximum).
    finite = np.isfinite(t_ms)
    t_ms, x = t_ms[finite], x[finite]
    if len(t_ms) == 0:
        return []
    keep = np.ones(len(t_ms), dtype=bool)
    keep[1:] = t_ms[1:] > np.maximum.accumulate(t_ms)[:-1]
    t_ms, x = t_ms[keep], x[keep]
    period = 1000.0 / rate_hz
    breaks = np.flatnonzero(np.diff(t_ms) > max_gap_ms) + 1
    segments: list[Segment] = []
    for lo, hi in zip(
        np.concatenate(([0], breaks)),
        np.concatenate((breaks, [len(t_ms)])),
        strict=True,
    ):
        t, v = t_ms[lo:hi], x[lo:hi].copy()
        for c in angle_columns:
            col = v[:, c]
            ok = ~np.isnan(col)
            col[ok] = np.unwrap(col[ok])
        # The streaming grid accumulates t += period; reproduce it exactly.
        count = int((t[-1] - t[0]) // period) + 2
        steps = np.full(count, period)
        steps[0] = t[0]
        grid = np.cumsum(steps)  # sequential, as the stream adds the period
        grid = grid[grid <= t[-1]]
        out = np.empty((len(grid), v.shape[1]))
        idx = np.clip(np.searchsorted(t, grid, side="left"), 1, max(len(t) - 1, 1))
        if len(t) == 1:
            out[:] = v[0]
        else:
            t_lo, t_hi = t[idx - 1], t[idx]
            frac = ((grid - t_lo) / (t_hi - t_lo))[:, None]
            out[:] = v[idx - 1] + frac * (v[idx] - v[idx - 1])
            out[0] = v[0]
        segments.append(Segment(grid, out))
    return segments


def signal_matrix(
    recording: Recording,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Return a recording's watch times and its signals in :class:`Signal` order.

    Returns:
        ``(t_ms, x)``: shapes ``(n,)`` and ``(n, 12)``; NaN where the
        recording has no value (a watch without gyroscope).
    """
    names = (
        "roll", "pitch", "yaw", "ax", "ay", "az",
        "lx", "ly", "lz", "gx", "gy", "gz",
    )  # fmt: skip
    x = np.stack([recording.column(n) for n in names], axis=1)
    return recording.t_ms.copy(), x
