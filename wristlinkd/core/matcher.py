"""The paper's incremental sliding-window correlation matcher (SPEC, matching).

Per signal ``s`` and gesture ``g`` the matcher keeps the correlation
coefficient (SPEC eq. 9) between the last ``N`` samples and the template,

    rho[g, s] = sum_n t^[g, s, n] * x[s, k-N+1+n] / sqrt(N * var_x[s]),

where ``t^`` is the template centred and scaled to unit norm (so
``sum_n t^ = 0`` and the window's mean drops out of the numerator). A
gesture's score is the mean of ``rho`` over its signal set S*(gest)
(eq. 10). If no score reaches ``theta`` nothing is recognised; otherwise the
highest score wins (a tie goes to the gesture listed first). After a
detection, the next ``latency`` samples (1 s) are not analysed; they still
enter the window, so matching restarts on real, contiguous data.

Per sample the cost is fixed: the sample and its square are written as one
row, twice, into a preallocated ring of ``2N`` rows (so the window is always
one contiguous view), the running sums of ``x`` and ``x^2`` (mean and
variance) are updated with the entering row minus the leaving one, and one
batched matrix product does one length-``N`` dot product per template and
signal. Nothing is allocated and no history is
re-scanned; every ``_REFRESH`` samples the sums are recomputed from the
window to cancel floating-point drift (amortised O(1)). Values are stored
relative to the first sample after a reset, which keeps the variance sums
well conditioned (correlation is shift-invariant).

A window quieter than sensor noise (``std_floor``) does not correlate: its
variance is floored, so its ``rho`` shrinks toward 0 instead of blowing up
on quantisation noise or an exactly constant signal.

:class:`TemplateRecogniser` wraps the matcher as a
:class:`~wristlinkd.core.recogniser.Recogniser`: it resamples
:class:`~wristlinkd.core.signals.SignalFrame` streams to the template rate
(:mod:`wristlinkd.core.resample`), resets on gaps, and uses whichever of the
template's signals the watch provides (no gyroscope -> S* minus the
gyroscope rates).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import NDArray

from wristlinkd.core.errors import UsageError
from wristlinkd.core.recogniser import Detection
from wristlinkd.core.resample import DEFAULT_MAX_GAP_MS, Resampler
from wristlinkd.core.signals import Signal, SignalFrame
from wristlinkd.core.templates import TemplateSet

__all__ = [
    "STD_FLOOR",
    "Matcher",
    "TemplateRecogniser",
    "batch_scores",
    "decide_trace",
    "normalise_templates",
]

#: Per-signal standard deviation below which a window is treated as noise:
#: about the noise of a consumer IMU (angles rad, accelerations m/s2, rates
#: rad/s).
STD_FLOOR: Mapping[Signal, float] = {
    Signal.ROLL: 0.005,
    Signal.PITCH: 0.005,
    Signal.YAW: 0.005,
    Signal.AX: 0.03,
    Signal.AY: 0.03,
    Signal.AZ: 0.03,
    Signal.LX: 0.03,
    Signal.LY: 0.03,
    Signal.LZ: 0.03,
    Signal.GX: 0.01,
    Signal.GY: 0.01,
    Signal.GZ: 0.01,
}
_REFRESH = 1024
_GYRO = (Signal.GX, Signal.GY, Signal.GZ)


def normalise_templates(templates: NDArray[np.float64]) -> NDArray[np.float64]:
    """Return templates centred and scaled to unit norm along the last axis.

    A flat template (no variance) becomes all zeros: it correlates with
    nothing.

    Args:
        templates: shape ``(..., N)``.
    """
    centred = templates - templates.mean(axis=-1, keepdims=True)
    norm = np.sqrt(np.sum(centred * centred, axis=-1, keepdims=True))
    out = np.divide(centred, norm, out=np.zeros_like(centred), where=norm > 1e-12)
    return np.asarray(out, dtype=np.float64)


def _weights(
    sstar: NDArray[np.bool_], available: NDArray[np.bool_]
) -> NDArray[np.float64]:
    """Return ``(S, G)`` weights averaging each gesture over S* and the available."""
    use = sstar & available[None, :]
    count = use.sum(axis=1, keepdims=True)
    w = np.divide(use, count, out=np.zeros(use.shape), where=count > 0)
    return np.ascontiguousarray(w.T)


class Matcher:
    """Incremental correlation of ``S`` signals with ``G`` templates of length ``N``.

    Attributes:
        scores: shape ``(G,)``, each gesture's averaged correlation for the
            last analysed window (0 until the window is full).
    """

    def __init__(
        self,
        templates: NDArray[np.float64],
        sstar: NDArray[np.bool_],
        theta: float,
        latency_samples: int,
        std_floor: NDArray[np.float64],
    ) -> None:
        """Build a matcher.

        Args:
            templates: shape ``(G, S, N)``, raw templates (normalised here).
            sstar: shape ``(G, S)``, S*(gest).
            theta: decision threshold (a score ``>= theta`` is a detection).
            latency_samples: samples not analysed after a detection.
            std_floor: shape ``(S,)``, per-signal noise floor (std).

        Raises:
            UsageError: if the shapes disagree or a value is out of range.
        """
        if templates.ndim != 3 or templates.shape[2] < 2:
            raise UsageError("templates must have shape (G, S, N) with N >= 2")
        g, s, n = templates.shape
        if sstar.shape != (g, s) or std_floor.shape != (s,):
            raise UsageError("sstar must be (G, S) and std_floor (S,)")
        if latency_samples < 0 or not math.isfinite(theta):
            raise UsageError("latency_samples must be >= 0 and theta finite")
        self.n = int(n)
        self.s = int(s)
        self.theta = theta
        self.latency_samples = latency_samples
        # (S, G, N) so one batched matmul gives every (signal, gesture) dot.
        self._t = np.ascontiguousarray(
            normalise_templates(templates).transpose(1, 0, 2)
        )
        self._sstar = sstar.astype(bool)
        self._available = np.ones(s, dtype=bool)
        self._w = _weights(self._sstar, self._available)
        self._floor = n * std_floor.astype(np.float64) ** 2
        # Ring of 2N rows, each row a sample and its square: [x (S), x^2 (S)].
        # Every sample is written at rows i and i + N, so the last N samples
        # are always the contiguous rows i+1 .. i+N.
        self._buf = np.zeros((2 * n, 2 * s))
        self._rows = [self._buf[i] for i in range(2 * n)]
        # Every window position as a ready-made (S, N, 1) view.
        self._views = [self._buf[i : i + n, :s].T[:, :, None] for i in range(n)]
        self._row = np.zeros(2 * s)
        self._x = self._row[:s]
        self._x2 = self._row[s:]
        self._d = np.zeros(2 * s)
        self._sums = np.zeros(2 * s)
        self._sum = self._sums[:s]
        self._sumsq = self._sums[s:]
        self._shift = np.zeros(s)
        self._inv_sd = np.zeros(s)
        self._dots = np.zeros((s, g, 1))
        self._dots2 = self._dots[:, :, 0]
        self._prod = np.zeros((s, g))
        self.scores = np.zeros(g)
        self._i = 0
        self._count = 0
        self._quiet = 0
        self._since_refresh = 0

    def reset(self) -> None:
        """Forget the window and any latency (a gap, a new stream)."""
        self._count = 0
        self._i = 0
        self._quiet = 0
        self._since_refresh = 0
        self._sums.fill(0.0)
        self.scores.fill(0.0)
        self._dots.fill(0.0)
        self._inv_sd.fill(0.0)

    def set_available(self, available: NDArray[np.bool_]) -> None:
        """Say which signals the stream provides; resets the window.

        Gestures average over S* restricted to the available signals; a
        gesture left with none scores 0.

        Raises:
            UsageError: if ``available`` is not shape ``(S,)``.
        """
        if available.shape != self._available.shape:
            raise UsageError("available must have shape (S,)")
        self._available = available.astype(bool)
        self._w = _weights(self._sstar, self._available)
        self.reset()

    @property
    def ready(self) -> bool:
        """Return whether the window is full."""
        return self._count >= self.n

    @property
    def rho(self) -> NDArray[np.float64]:
        """Return the per-signal, per-gesture correlations, shape ``(S, G)``.

        Computed on demand (for the status page), from the last analysed
        window.
        """
        return np.asarray(self._dots2 * self._inv_sd[:, None], dtype=np.float64)

    def push(self, x: NDArray[np.float64]) -> int:
        """Feed one grid sample; return the detected gesture's index, or -1.

        Args:
            x: shape ``(S,)``, finite (unavailable signals: any constant).
        """
        n, i = self.n, self._i
        if self._count == 0:
            self._shift[:] = x
        row = self._row
        np.subtract(x, self._shift, out=self._x)
        np.multiply(self._x, self._x, out=self._x2)
        old = self._rows[i]
        if self._count >= n:
            np.subtract(row, old, out=self._d)
            self._sums += self._d
        else:
            self._sums += row
        np.copyto(old, row)
        np.copyto(self._rows[i + n], row)
        i += 1
        self._i = 0 if i == n else i
        self._count += 1
        if self._count < n:
            return -1
        self._since_refresh += 1
        if self._since_refresh >= _REFRESH:
            self._refresh()
        if self._quiet > 0:
            self._quiet -= 1
            return -1
        return self._match()

    def _refresh(self) -> None:
        i = self._i
        np.sum(self._buf[i : i + self.n], axis=0, out=self._sums)
        self._since_refresh = 0

    def _match(self) -> int:
        u = self._inv_sd
        # N * variance = sum(x^2) - (sum x)^2 / N, floored at sensor noise.
        np.multiply(self._sum, self._sum, out=u)
        u *= -1.0 / self.n
        u += self._sumsq
        np.maximum(u, self._floor, out=u)
        np.power(u, -0.5, out=u)
        np.matmul(self._t, self._views[self._i], out=self._dots)
        # score[g] = sum_s w[s, g] * dot[s, g] / sd[s]
        np.multiply(self._dots2, self._w, out=self._prod)
        np.matmul(u, self._prod, out=self.scores)
        best = int(self.scores.argmax())
        if self.scores[best] >= self.theta:
            self._quiet = self.latency_samples
            return best
        return -1


def batch_scores(
    x: NDArray[np.float64],
    templates: NDArray[np.float64],
    sstar: NDArray[np.bool_],
    std_floor: NDArray[np.float64],
    available: NDArray[np.bool_] | None = None,
) -> NDArray[np.float64]:
    """Return every window's gesture scores by straightforward recomputation.

    The reference the incremental :class:`Matcher` must equal (a property
    test checks it), and the fast path for tuning theta over datasets.

    Args:
        x: shape ``(T, S)``, one gap-free grid segment.
        templates: shape ``(G, S, N)``.
        sstar: shape ``(G, S)``.
        std_floor: shape ``(S,)``.
        available: shape ``(S,)``, default all.

    Returns:
        Shape ``(T, G)``; rows before the first full window are NaN.
    """
    g, s, n = templates.shape
    t = len(x)
    out = np.full((t, g), np.nan)
    if t < n:
        return out
    avail = np.ones(s, dtype=bool) if available is None else available
    w = _weights(sstar.astype(bool), avail)  # (S, G)
    that = normalise_templates(templates)  # (G, S, N)
    windows = sliding_window_view(x, n, axis=0)  # (T-N+1, S, N)
    centred = windows - windows.mean(axis=2, keepdims=True)
    var = np.maximum(np.einsum("ksn,ksn->ks", centred, centred), n * std_floor**2)
    dots = np.einsum("ksn,gsn->ksg", centred, that)
    rho = dots / np.sqrt(var)[:, :, None]
    out[n - 1 :] = np.einsum("ksg,sg->kg", rho, w)
    return out


def decide_trace(
    scores: NDArray[np.float64], theta: float, latency_samples: int
) -> list[tuple[int, int]]:
    """Replay the matcher's decision rule over a score trace.

    Exactly what :meth:`Matcher.push` decides sample by sample (threshold,
    first-listed wins ties, latency window), given the scores it would see;
    used to sweep theta without re-streaming.

    Args:
        scores: shape ``(T, G)``, NaN where the window is not full.
        theta: the threshold.
        latency_samples: samples skipped after a detection.

    Returns:
        ``(sample index, gesture index)`` of every detection, in order.
    """
    filled = np.where(np.isnan(scores), -np.inf, scores)
    best = filled.argmax(axis=1)
    top = filled[np.arange(len(filled)), best]
    candidates = np.flatnonzero(top >= theta)
    detections: list[tuple[int, int]] = []
    free_from = -1
    for k in candidates:
        if k >= free_from:
            detections.append((int(k), int(best[k])))
            free_from = int(k) + latency_samples + 1
    return detections


class TemplateRecogniser:
    """A :class:`~wristlinkd.core.recogniser.Recogniser` over a template set.

    Resamples the frames to the template rate, resets on gaps, and feeds the
    :class:`Matcher`. Frames without gyroscope rates drop the gyroscope
    signals from S* (the switch resets the window).
    """

    def __init__(
        self, templates: TemplateSet, max_gap_ms: float = DEFAULT_MAX_GAP_MS
    ) -> None:
        """Build the recogniser.

        Raises:
            UsageError: for a template set the matcher cannot run.
        """
        self.templates = templates
        all_signals = tuple(Signal)
        self._columns = np.array([all_signals.index(s) for s in templates.signals])
        self._all_columns = tuple(templates.signals) == all_signals
        self._gyro = np.array([s in _GYRO for s in templates.signals])
        floor = np.array([STD_FLOOR[s] for s in templates.signals])
        latency = round(templates.latency_s * templates.rate_hz)
        self.matcher = Matcher(
            templates.templates, templates.sstar, templates.theta, latency, floor
        )
        # The resampler works on all twelve signals (roll and yaw unwrapped);
        # the template's columns are taken per grid sample, not per input.
        self.resampler = Resampler(templates.rate_hz, max_gap_ms)
        self._vec = np.zeros(len(all_signals))
        self._x = np.zeros(len(templates.signals))
        self._has_gyro = True
        self.bad_samples = 0

    @property
    def labels(self) -> tuple[str, ...]:
        """Return the template labels."""
        return self.templates.labels

    @property
    def threshold(self) -> float:
        """Return theta."""
        return self.templates.theta

    def scores(self) -> Mapping[str, float]:
        """Return the latest averaged correlation per label."""
        return {
            label: float(v)
            for label, v in zip(self.templates.labels, self.matcher.scores, strict=True)
        }

    def reset(self) -> None:
        """Forget the stream."""
        self.resampler.reset()
        self.matcher.reset()

    def push(self, frame: SignalFrame) -> Detection | None:
        """Feed one frame; return the first detection it completes, if any."""
        o, acc, lin = frame.orientation, frame.acc_m_s2, frame.lin_m_s2
        gyro = frame.gyro_rad_s
        has_gyro = gyro is not None
        if gyro is None:
            gyro = (0.0, 0.0, 0.0)
        # One assignment from floats, and the finiteness of their sum: no
        # numpy call for either (each costs microseconds with cold caches).
        values = (o.roll_rad, o.pitch_rad, o.yaw_rad, *acc, *lin, *gyro)
        if not math.isfinite(sum(values)):
            self.bad_samples += 1
            return None
        v = self._vec
        v[:] = values
        if has_gyro != self._has_gyro:
            self._has_gyro = has_gyro
            self.matcher.set_available(has_gyro | ~self._gyro)
            self.resampler.reset()
        count = self.resampler.push(frame.watch_time_ms, v)
        if self.resampler.restarted:
            self.matcher.reset()
        detection: Detection | None = None
        rows = self.resampler.out
        matcher, x, columns = self.matcher, self._x, self._columns
        for k in range(count):
            if self._all_columns:
                g = matcher.push(rows[k])
            else:
                np.take(rows[k], columns, out=x)
                g = matcher.push(x)
            if g >= 0 and detection is None:
                detection = Detection(
                    label=self.templates.labels[g],
                    score=float(matcher.scores[g]),
                    watch_time_ms=float(self.resampler.t_out[k]),
                )
        return detection
