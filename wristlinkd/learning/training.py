"""Template building (SPEC "Template building"): epochs, alignment, alpha, averaging.

The steps, for each gesture and signal:

1. **Epoch extraction.** Recordings are resampled to the template rate
   (:mod:`wristlinkd.core.resample`). Inside each labelled gesture event the
   epoch is the ``N``-sample window with the most motion energy (squared
   gyroscope rate with its median removed, or squared linear acceleration
   when there is no gyroscope), so the start is "only approximately right",
   as SPEC says.
2. **Alignment.** Each epoch ``x_i`` is shifted by the lag ``l*`` that
   maximises its normalised cross-correlation with a reference epoch
   ``x_0`` (SPEC's formula, on mean-removed epochs, zero outside them)::

       rho(l) = sum_n x0(n) * xi(n - l) / sqrt(sum x0^2 * sum xi^2)

   The shifted epoch is re-read from the recording (``x_i(n - l*)``), so a
   shift brings in real neighbouring samples, not zeros.
3. **Alpha filter.** Only epochs with ``rho(l*) > alpha`` take part.
4. **Averaging.** The kept, aligned epochs are averaged into the template.

Two parameter sets are provided: :data:`PAPER` is SPEC's method exactly as
written (N = 35, alpha = 0.7, the first epoch as reference, each signal
aligned on its own, S* = all nine signals, theta = 0.75, 1 s latency), and
:func:`correlation_params` the measured-better variant (a medoid reference,
a longer window, one lag per epoch for all signals, the gyroscope rates as
extra signals, and the informative S* rule).

S* rules (written into the template file as ``sstar_rule``):

* ``all``: every signal (the paper's S).
* ``informative``: per gesture, the signals whose template was built from
  at least ``min_kept_fraction`` of the epochs *and* carries more than noise
  (its standard deviation is at least ``min_snr`` times the sensor noise
  floor :data:`wristlinkd.core.matcher.STD_FLOOR`); at least
  ``min_signals`` are kept (the most-kept ones). Averaging over more
  signals makes a chance match less likely: on GRWD, choosing S* by how
  well a signal separates gestures left 3-6 signals and doubled the false
  positives, so this rule only removes signals that carry no gesture.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import NDArray

from wristlinkd.core.errors import DatasetError, UsageError
from wristlinkd.core.matcher import STD_FLOOR
from wristlinkd.core.recording import Recording
from wristlinkd.core.resample import (
    DEFAULT_MAX_GAP_MS,
    DEFAULT_RATE_HZ,
    resample,
    signal_matrix,
)
from wristlinkd.core.signals import PAPER_SIGNALS, Signal
from wristlinkd.core.templates import TemplateSet

__all__ = [
    "PAPER",
    "EpochSet",
    "TrainParams",
    "TrainReport",
    "adapt_templates",
    "align_to_reference",
    "best_lag",
    "build_templates",
    "collect_epochs",
    "correlation_params",
    "epoch_params_for",
    "epoch_start",
    "motion_energy",
    "normalised_xcorr",
]

_ALL = tuple(Signal)
_GYRO = [_ALL.index(s) for s in (Signal.GX, Signal.GY, Signal.GZ)]
_LIN = [_ALL.index(s) for s in (Signal.LX, Signal.LY, Signal.LZ)]
_CHUNK = 256


@dataclass(frozen=True, slots=True)
class TrainParams:
    """How templates are built (every field ends up in the template file).

    Attributes:
        method: the method name written into the file.
        rate_hz: grid rate.
        n: epoch / window length in samples.
        alpha: epochs with best-lag rho at or below this are discarded.
        theta: the matcher's threshold written into the file.
        latency_s: the matcher's post-detection latency window.
        signals: the signals to build templates for.
        reference: ``"first"`` (the paper) or ``"medoid"``.
        alignment: ``"per-signal"`` (each signal its own lag, the paper) or
            ``"joint"`` (one lag per epoch, maximising the mean rho).
        max_lag: largest shift tried, samples (the paper: N - 1).
        refine: extra passes re-aligning against the running template.
        sstar_rule: ``"all"`` or ``"informative"``.
        min_kept_fraction: informative S*: kept epochs / epochs.
        min_snr: informative S*: template std / sensor noise floor.
        min_signals: informative S*: keep at least this many.
        medoid_sample: epochs considered for the medoid (a seeded subsample).
        max_gap_ms: resampling gap limit.
    """

    method: str = "paper"
    rate_hz: float = DEFAULT_RATE_HZ
    n: int = 35
    alpha: float = 0.7
    theta: float = 0.75
    latency_s: float = 1.0
    signals: tuple[Signal, ...] = PAPER_SIGNALS
    reference: str = "first"
    alignment: str = "per-signal"
    max_lag: int = 34
    refine: int = 0
    sstar_rule: str = "all"
    min_kept_fraction: float = 0.3
    min_snr: float = 3.0
    min_signals: int = 3
    medoid_sample: int = 120
    max_gap_ms: float = DEFAULT_MAX_GAP_MS

    def __post_init__(self) -> None:
        if not 2 <= self.n <= 1000 or not 0 <= self.max_lag < self.n:
            raise UsageError("need 2 <= n <= 1000 and 0 <= max_lag < n")
        if self.reference not in ("first", "medoid"):
            raise UsageError("reference must be 'first' or 'medoid'")
        if self.alignment not in ("per-signal", "joint"):
            raise UsageError("alignment must be 'per-signal' or 'joint'")
        if self.sstar_rule not in ("all", "informative"):
            raise UsageError("sstar_rule must be 'all' or 'informative'")
        if not (-1.0 <= self.alpha < 1.0 and -1.0 <= self.theta <= 1.0):
            raise UsageError("alpha must be in [-1, 1) and theta in [-1, 1]")
        if not self.signals or len(set(self.signals)) != len(self.signals):
            raise UsageError("signals must be non-empty and unique")


#: SPEC's method exactly as written.
PAPER = TrainParams()


def correlation_params(n: int = 70, theta: float = 0.6) -> TrainParams:
    """Return the measured-better correlation variant's parameters.

    Medoid reference, one lag per epoch, a refinement pass, max lag N / 3,
    informative S* over the nine signals plus the gyroscope rates.
    """
    return TrainParams(
        method="correlation",
        n=n,
        theta=theta,
        signals=tuple(Signal),
        reference="medoid",
        alignment="joint",
        max_lag=max(1, n // 3),
        refine=1,
        sstar_rule="informative",
    )


@dataclass(frozen=True)
class EpochSet:
    """The epochs of one gesture, each with ``max_lag`` samples of context.

    Attributes:
        label: the gesture label.
        context: shape ``(M, S, N + 2 * max_lag)``: recording samples
            ``start - max_lag .. start + N + max_lag`` (edge-padded at the
            recording's ends), signals in the parameters' order.
        subjects: who performed each epoch (``meta["subject"]``).
    """

    label: str
    context: NDArray[np.float64]
    subjects: tuple[str, ...]

    def __len__(self) -> int:
        return int(self.context.shape[0])

    def at_lag(
        self, lags: NDArray[np.int64], max_lag: int, n: int
    ) -> NDArray[np.float64]:
        """Return each epoch shifted by its lag(s): ``x_i(n - l)``.

        Args:
            lags: shape ``(M,)`` (one lag per epoch) or ``(M, S)``.
            max_lag: the context width.
            n: epoch length.

        Returns:
            Shape ``(M, S, N)``.
        """
        m, s, _ = self.context.shape
        lag2 = np.broadcast_to(lags.reshape(m, -1), (m, s))
        idx = (max_lag - lag2)[:, :, None] + np.arange(n)[None, None, :]
        return np.take_along_axis(self.context, idx, axis=2)


@dataclass(frozen=True)
class TrainReport:
    """What training did, for the command line and the template file.

    Attributes:
        lines: human-readable summary, one line per gesture.
        kept: per label, epochs kept per signal.
        epochs: per label, epochs extracted.
    """

    lines: tuple[str, ...]
    kept: Mapping[str, Mapping[str, int]] = field(default_factory=dict)
    epochs: Mapping[str, int] = field(default_factory=dict)


def motion_energy(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """Return per-sample motion energy of a ``(T, 12)`` signal segment.

    Squared gyroscope rate with its median removed (an uncalibrated
    gyroscope's bias) when the gyroscope is present, else squared linear
    acceleration.
    """
    gyro = x[:, _GYRO]
    if np.isfinite(gyro).all() and len(gyro):
        d = gyro - np.median(gyro, axis=0)
    else:
        d = np.nan_to_num(x[:, _LIN])
    return np.asarray(np.sum(d * d, axis=1), dtype=np.float64)


def epoch_start(energy: NDArray[np.float64], lo: int, hi: int, n: int) -> int | None:
    """Return the start of the ``n``-window with most energy over event ``[lo, hi)``.

    The window lies inside the event when the event is at least ``n`` long,
    else covers it. Returns ``None`` if the segment is shorter than ``n``.
    """
    t = len(energy)
    lo, hi = max(0, lo), min(hi, t)
    if t < n or hi <= lo:
        return None
    # With 0 <= lo < hi <= t and n <= t, first <= last always holds.
    first = max(0, min(lo, hi - n))
    last = min(t - n, max(lo, hi - n))
    csum = np.concatenate(([0.0], np.cumsum(energy)))
    sums = csum[first + n : last + n + 1] - csum[first : last + 1]
    return first + int(np.argmax(sums))


def normalised_xcorr(
    x0: NDArray[np.float64], xi: NDArray[np.float64], max_lag: int
) -> NDArray[np.float64]:
    """Return SPEC's normalised cross-correlation for lags ``-max_lag .. max_lag``.

    ``rho(l) = sum_n x0(n) xi(n - l) / sqrt(r_x0x0(0) r_xixi(0))`` on the
    mean-removed epochs, zero outside them; ``rho(0)`` is the correlation
    coefficient.

    Args:
        x0: shape ``(..., N)``, the reference(s).
        xi: shape ``(..., N)``, broadcastable against ``x0``.
        max_lag: largest absolute lag.

    Returns:
        Shape ``(..., 2 * max_lag + 1)``; index ``max_lag + l`` is lag ``l``.
        Zero where an epoch has no variance.
    """
    a = x0 - x0.mean(axis=-1, keepdims=True)
    b = xi - xi.mean(axis=-1, keepdims=True)
    n = a.shape[-1]
    pad = [(0, 0)] * (b.ndim - 1) + [(max_lag, max_lag)]
    bp = np.pad(b, pad)
    # Window j of the padded xi starts at sample j - max_lag, i.e. it holds
    # xi(n - l) for l = max_lag - j; flip so index max_lag + l is lag l.
    win = sliding_window_view(bp, n, axis=-1)[..., ::-1, :]
    r = np.einsum("...n,...ln->...l", a, win)
    norm = np.sqrt(np.sum(a * a, axis=-1) * np.sum(b * b, axis=-1))[..., None]
    out = np.divide(r, norm, out=np.zeros_like(r), where=norm > 1e-12)
    return np.asarray(out, dtype=np.float64)


def best_lag(
    x0: NDArray[np.float64], xi: NDArray[np.float64], max_lag: int
) -> tuple[int, float]:
    """Return ``(l*, rho(l*))`` for two single epochs (ties: the smallest lag)."""
    rho = normalised_xcorr(x0, xi, max_lag)
    j = int(np.argmax(rho))
    return j - max_lag, float(rho[j])


def align_to_reference(
    reference: NDArray[np.float64],
    epochs: EpochSet,
    params: TrainParams,
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Return each epoch's lag(s) and best-lag rho against a reference.

    Args:
        reference: shape ``(S, N)``.
        epochs: the candidates (their unshifted epochs are correlated).
        params: ``alignment`` and ``max_lag``.

    Returns:
        ``(lags, rho)``, both shape ``(M, S)``; with joint alignment every
        signal of an epoch shares the lag that maximises the mean rho.
    """
    n, lag = params.n, params.max_lag
    m = len(epochs)
    lags = np.zeros((m, reference.shape[0]), dtype=np.int64)
    rho = np.zeros((m, reference.shape[0]))
    for lo in range(0, m, _CHUNK):
        x = epochs.context[lo : lo + _CHUNK, :, lag : lag + n]
        r = normalised_xcorr(reference[None], x, lag)  # (m', S, 2L+1)
        if params.alignment == "joint":
            j = r.mean(axis=1).argmax(axis=1)
            lags[lo : lo + len(x)] = (j - lag)[:, None]
            rho[lo : lo + len(x)] = np.take_along_axis(r, j[:, None, None], axis=2)[
                :, :, 0
            ]
        else:
            j = r.argmax(axis=2)
            lags[lo : lo + len(x)] = j - lag
            rho[lo : lo + len(x)] = np.take_along_axis(r, j[:, :, None], axis=2)[
                :, :, 0
            ]
    return lags, rho


def _medoid(epochs: EpochSet, params: TrainParams, rng: np.random.Generator) -> int:
    """Return the epoch with the greatest mean best-lag rho to the others."""
    m = len(epochs)
    pool = np.arange(m)
    if m > params.medoid_sample:
        pool = np.sort(rng.choice(m, size=params.medoid_sample, replace=False))
    n, lag = params.n, params.max_lag
    x = epochs.context[pool, :, lag : lag + n]
    totals = np.zeros(len(pool))
    for k in range(len(pool)):
        r = normalised_xcorr(x[k][None], x, lag)  # (p, S, 2L+1)
        totals[k] = r.mean(axis=1).max(axis=1).sum()
    return int(pool[int(np.argmax(totals))])


def _average(
    epochs: EpochSet, reference: NDArray[np.float64], params: TrainParams
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]]:
    """Align against ``reference``, alpha-filter, average: template, kept, rho."""
    lags, rho = align_to_reference(reference, epochs, params)
    keep = rho > params.alpha  # (M, S)
    shifted = epochs.at_lag(lags, params.max_lag, params.n)  # (M, S, N)
    counts = keep.sum(axis=0)
    total = np.einsum("ms,msn->sn", keep.astype(np.float64), shifted)
    template = np.where(
        counts[:, None] > 0, total / np.maximum(counts, 1)[:, None], reference
    )
    return template, counts.astype(np.int64), rho


def _gesture_template(
    epochs: EpochSet, params: TrainParams, rng: np.random.Generator
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Return one gesture's ``(S, N)`` template and kept counts per signal."""
    first = 0 if params.reference == "first" else _medoid(epochs, params, rng)
    reference = epochs.context[first, :, params.max_lag : params.max_lag + params.n]
    template, kept, _ = _average(epochs, reference, params)
    for _ in range(params.refine):
        template, kept, _ = _average(epochs, template, params)
    return template, kept


def collect_epochs(
    recordings: Sequence[Recording], params: TrainParams
) -> dict[str, EpochSet]:
    """Extract one epoch per labelled gesture event, grouped by label.

    Each recording is resampled to ``params.rate_hz``; an event maps to the
    grid samples between its start and end times; its epoch is the
    ``N``-window of most motion energy (:func:`epoch_start`), over all the
    gap-free segments the event overlaps.

    Raises:
        DatasetError: if a recording lacks orientation or linear acceleration
            for a signal the parameters ask for.
    """
    columns = [_ALL.index(s) for s in params.signals]
    lag, n = params.max_lag, params.n
    found: dict[str, list[NDArray[np.float64]]] = {}
    who: dict[str, list[str]] = {}
    for rec in recordings:
        if not rec.events:
            continue
        t_ms, x = signal_matrix(rec)
        needed = [c for c in columns if c not in _GYRO]
        if len(x) and np.isnan(x[:, needed]).all(axis=0).any():
            raise DatasetError(
                f"recording {rec.meta.get('name', '?')} lacks signals the templates "
                "need (orientation / linear acceleration)"
            )
        # An event may straddle a gap (two segments): it still gives one
        # epoch, the most energetic window over all its segments.
        best: list[tuple[float, NDArray[np.float64]] | None] = [None] * len(rec.events)
        for seg in resample(t_ms, x, params.rate_hz, params.max_gap_ms):
            energy = motion_energy(seg.x)
            data = np.nan_to_num(seg.x[:, columns])
            padded = np.pad(data, ((lag, lag), (0, 0)), mode="edge")
            for i, ev in enumerate(rec.events):
                lo = int(np.searchsorted(seg.t_ms, ev.start_ms, side="left"))
                hi = int(np.searchsorted(seg.t_ms, ev.end_ms, side="right"))
                if hi - lo < 2:
                    continue
                start = epoch_start(energy, lo, hi, n)
                if start is None:
                    continue
                score = float(energy[start : start + n].sum())
                held = best[i]
                if held is None or score > held[0]:
                    best[i] = (score, padded[start : start + n + 2 * lag].T)
        for ev, found_epoch in zip(rec.events, best, strict=True):
            if found_epoch is not None:
                found.setdefault(ev.label, []).append(found_epoch[1])
                who.setdefault(ev.label, []).append(rec.meta.get("subject", ""))
    return {
        label: EpochSet(label, np.stack(ctxs), tuple(who[label]))
        for label, ctxs in sorted(found.items())
    }


def _sstar(
    templates: NDArray[np.float64],
    kept: NDArray[np.int64],
    epochs: NDArray[np.int64],
    params: TrainParams,
) -> tuple[NDArray[np.bool_], str]:
    g, s = kept.shape
    if params.sstar_rule == "all":
        return np.ones((g, s), dtype=bool), "all: every signal (the paper's S)"
    floor = np.array([STD_FLOOR[sig] for sig in params.signals])
    frac = kept / np.maximum(epochs, 1)[:, None]
    snr = templates.std(axis=2) / floor[None, :]
    use = (frac >= params.min_kept_fraction) & (snr >= params.min_snr)
    need = min(params.min_signals, s)
    for gi in range(g):
        if use[gi].sum() < need:
            use[gi, np.argsort(-frac[gi], kind="stable")[:need]] = True
    rule = (
        f"informative: kept fraction >= {params.min_kept_fraction:g} and template "
        f"std >= {params.min_snr:g} x the sensor noise floor; at least {need} "
        "(the most kept)"
    )
    return use, rule


def build_templates(
    sets: Mapping[str, EpochSet],
    params: TrainParams,
    rng: np.random.Generator,
    provenance: Mapping[str, str | float | int | bool] | None = None,
) -> tuple[TemplateSet, TrainReport]:
    """Build a template set from extracted epochs.

    Args:
        sets: epochs per label (:func:`collect_epochs`); label order is the
            tie-break order of the matcher.
        params: how to build.
        rng: seeds the medoid subsample (the only randomness).
        provenance: extra ``training`` entries for the file (source, seed...).

    Raises:
        DatasetError: if no gesture has an epoch.
    """
    usable = [es for es in sets.values() if len(es) > 0]
    if not usable:
        raise DatasetError("no gesture epochs to train on (no labelled events?)")
    rows, kept_rows = [], []
    for es in usable:
        template, kept = _gesture_template(es, params, rng)
        rows.append(template)
        kept_rows.append(kept)
    templates = np.stack(rows)
    kept = np.stack(kept_rows)
    epochs = np.array([len(es) for es in usable], dtype=np.int64)
    sstar, rule = _sstar(templates, kept, epochs, params)
    training: dict[str, str | float | int | bool] = {
        "alpha": params.alpha,
        "reference": params.reference,
        "alignment": params.alignment,
        "max_lag": params.max_lag,
        "refine": params.refine,
        "epoch_extraction": "max motion energy window inside each labelled event",
    }
    training.update(provenance or {})
    ts = TemplateSet(
        method=params.method,
        rate_hz=params.rate_hz,
        theta=params.theta,
        latency_s=params.latency_s,
        signals=params.signals,
        labels=tuple(es.label for es in usable),
        templates=templates,
        sstar=sstar,
        epochs=epochs,
        kept=kept,
        sstar_rule=rule,
        training=training,
    )
    return ts, _report(ts)


def _report(ts: TemplateSet) -> TrainReport:
    kept = {
        label: {str(s): int(ts.kept[gi, si]) for si, s in enumerate(ts.signals)}
        for gi, label in enumerate(ts.labels)
    }
    epochs = {label: int(ts.epochs[gi]) for gi, label in enumerate(ts.labels)}
    return TrainReport(tuple(ts.summary()), kept, epochs)


def adapt_templates(
    base: TemplateSet,
    sets: Mapping[str, EpochSet],
    prior_weight: float = 1.0,
    alpha: float = 0.3,
) -> tuple[TemplateSet, TrainReport]:
    """Adapt templates to one person from a few of their repetitions.

    Personalisation, the paper's stated future work. Per gesture the
    person's own template is built like the variant's (their epochs aligned
    among themselves against their medoid, one lag per epoch, a lenient
    ``alpha`` since a few repetitions carry little evidence, averaged); the
    base template, shifted to the person's phase, is averaged in as worth
    ``prior_weight`` repetitions. With 3 repetitions the base still steadies
    the result; with 10 it is mostly the person's own. S*, theta and the
    window are kept; labels the person did not record keep their base
    template. (Measured on GRWD: aligning the person's repetitions to the
    cross-user template instead, and filtering with the base's alpha 0.7,
    kept too few of them to help.)

    Args:
        base: the starter or cross-user templates.
        sets: the person's epochs (:func:`epoch_params_for` the base).
        prior_weight: how many repetitions the base template is worth.
        alpha: the person's epochs at or below this rho are dropped.

    Raises:
        UsageError: if ``prior_weight`` is negative, ``alpha`` outside
            [-1, 1), or the epochs were collected for other signals or N.
    """
    if not (math.isfinite(prior_weight) and prior_weight >= 0.0):
        raise UsageError("prior_weight must be >= 0")
    params = replace(
        epoch_params_for(base), alpha=alpha, alignment="joint", reference="medoid"
    )
    lag = params.max_lag
    templates = base.templates.copy()
    kept = base.kept.copy()
    epochs = base.epochs.copy()
    rng = np.random.default_rng(0)  # the medoid pool: all epochs (few) anyway
    added: dict[str, int] = {}
    for gi, label in enumerate(base.labels):
        es = sets.get(label)
        if es is None or len(es) == 0:
            continue
        if es.context.shape[1:] != (len(base.signals), base.n + 2 * lag):
            raise UsageError("epochs were not collected with the base's signals / N")
        own, counts = _gesture_template(es, params, rng)
        padded = np.pad(base.templates[gi], ((0, 0), (lag, lag)), mode="edge")
        prior = EpochSet(label, padded[None], ("base",))
        shift, _ = align_to_reference(own, prior, params)
        moved = prior.at_lag(shift, lag, base.n)[0]
        n_own = float(len(es))
        templates[gi] = (prior_weight * moved + n_own * own) / (prior_weight + n_own)
        added[label] = len(es)
        kept[gi] = counts
        epochs[gi] = len(es)
    training = dict(base.training)
    training.update(
        {
            "adapted": True,
            "adapt_prior_weight": prior_weight,
            "adapt_alpha": alpha,
            "adapted_labels": ",".join(sorted(added)),
        }
    )
    ts = replace(base, templates=templates, epochs=epochs, kept=kept, training=training)
    return ts, _report(ts)


def epoch_params_for(base: TemplateSet) -> TrainParams:
    """Return parameters that collect epochs compatible with :func:`adapt_templates`."""
    return TrainParams(
        method=base.method,
        rate_hz=base.rate_hz,
        n=base.n,
        signals=base.signals,
        max_lag=max(1, base.n // 3),
    )
