"""Train the gesture spotter (:mod:`wristlinkd.core.spotter`): arrays in, bytes out.

What training does, in order:

1. Each recording is resampled to the model's rate exactly as the online
   spotter resamples (:func:`~wristlinkd.core.spotter.resample_streams`).
2. **Gesture extents.** Dataset labels only bracket a gesture (GRWD's event
   spans a whole recording), so each event is narrowed to the main bout of
   motion inside it: the 0.1 s moving average of ``|gyro|`` above
   ``activity_rad_s``, bouts closer than ``merge_s`` merged, the most
   energetic one kept. Events with no such bout are skipped (reported).
3. **Augmentation** (``copies`` per gesture recording, ``negative_copies``
   per negative one): a time warp, a gain (rates scale by ``g``, linear
   acceleration by ``g**2``), a random rotation of the watch of up to
   ``rotation_deg``, a turn of up to ``roll_deg`` either way about the
   forearm (the watch face up, tilted or to the side: measured to matter on
   GRWD, where some people swipe with the face sideways) and, with
   ``flip_probability``, a half turn about the
   watch's z axis (the same watch worn on the other wrist, or a band put on
   the other way round: measured to matter on GRWD).
4. **Window labels.** A window (its last sample is the evaluation) is the
   gesture's label when it ends between ``before_end_s`` before and
   ``after_end_s`` after the bout's end and starts before the bout;
   null when it ends before ``early_fraction`` of the bout or more than
   ``tail_fraction`` of a window after it; in between it is not used.
   Every window of a negative recording, and every window away from a
   gesture, is null.
5. **An ensemble of ``members`` multilayer perceptrons** (ReLU, softmax
   cross-entropy, classes balanced, negatives weighted by
   ``negative_weight``), each trained by Adam on the same windows from its
   own initialisation and shuffling, all drawn from the given
   ``numpy.random.Generator`` (a seed reproduces a model); the feature
   standardisation is folded into each member's first layer.

Pure: numpy only, no I/O; the recordings come in as
:class:`~wristlinkd.core.recording.Recording` values and the model leaves
as bytes.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, replace

import numpy as np
from numpy.typing import NDArray

from wristlinkd.core.errors import DatasetError, UsageError
from wristlinkd.core.recording import Recording
from wristlinkd.core.signals import GRAVITY_M_S2
from wristlinkd.core.spotter import (
    N_SIGNALS,
    Network,
    SpotterModel,
    resample_streams,
    tilt_signals,
    window_features,
)

__all__ = [
    "SpotterSettings",
    "TrainedSpotter",
    "adapt_spotter",
    "gesture_extent",
    "recording_arrays",
    "train_spotter",
]

F64 = NDArray[np.float64]
#: Told how far training has got: ``(done, total, what)``.
Progress = Callable[[int, int, str], None]


def _no_progress(done: int, total: int, what: str) -> None:
    """Ignore progress."""


@dataclass(frozen=True, slots=True)
class SpotterSettings:
    """How to train a spotter (defaults: chosen by cross-validation on GRWD).

    Attributes:
        rate_hz: the model's sample rate.
        bins: bins in the window.
        bin_samples: model samples per bin (one evaluation per bin).
        hidden: hidden layer widths.
        members: networks in the ensemble (each trained on the same windows
            from its own initialisation and shuffling).
        epochs: passes over the training windows, per member.
        batch_size: windows per Adam step.
        learning_rate: Adam's step size.
        l2: weight decay.
        copies: augmented copies per gesture recording.
        negative_copies: augmented copies per negative recording.
        flip_probability: chance a copy is turned half about the watch z axis.
        rotation_deg: largest random rotation of a copy (about any axis).
        roll_deg: largest random turn of a copy about the forearm axis.
        warp_min: shortest time warp (duration factor) of a copy.
        warp_max: longest time warp of a copy.
        gain_min: smallest gain of a copy.
        gain_max: largest gain of a copy.
        before_end_s: positive windows end at most this long before the bout end.
        after_end_s: positive windows end at most this long after it.
        early_fraction: windows ending before this fraction of the bout are null.
        tail_fraction: windows ending this fraction of a window after it are null.
        negative_weight: weight of negative-recording windows.
        activity_rad_s: ``|gyro|`` above which a gesture is moving.
        merge_s: bouts of motion closer than this are one.
        threshold: the decision probability written into the model.
        refractory_s: no detection this long after one.
        consecutive: evaluations in a row above threshold.
        posture_max: the posture gate (see :class:`SpotterModel`).
        forearm_axis: the watch axis along the forearm (0 = x).
        max_gap_ms: a longer gap between samples restarts the stream.
    """

    rate_hz: float = 50.0
    bins: int = 24
    bin_samples: int = 5
    hidden: tuple[int, ...] = (128, 128)
    members: int = 3
    epochs: int = 15
    batch_size: int = 512
    learning_rate: float = 1e-3
    l2: float = 1e-4
    copies: int = 4
    negative_copies: int = 2
    flip_probability: float = 0.5
    rotation_deg: float = 25.0
    roll_deg: float = 90.0
    warp_min: float = 0.8
    warp_max: float = 1.25
    gain_min: float = 0.5
    gain_max: float = 1.5
    before_end_s: float = 0.3
    after_end_s: float = 0.3
    early_fraction: float = 0.45
    tail_fraction: float = 0.3
    negative_weight: float = 3.0
    activity_rad_s: float = 0.6
    merge_s: float = 0.3
    threshold: float = 0.95
    refractory_s: float = 1.0
    consecutive: int = 1
    posture_max: float = 0.85
    forearm_axis: int = 0
    max_gap_ms: float = 500.0

    def __post_init__(self) -> None:
        """Check the values.

        Raises:
            UsageError: for a value out of range.
        """
        positive = (
            "rate_hz", "learning_rate", "warp_min", "warp_max", "gain_min",
            "gain_max", "activity_rad_s", "max_gap_ms",
        )  # fmt: skip
        for name in positive:
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise UsageError(f"{name} must be finite and > 0")
        non_negative = (
            "l2", "rotation_deg", "roll_deg", "before_end_s", "after_end_s",
            "early_fraction",
            "tail_fraction", "negative_weight", "merge_s", "refractory_s",
        )  # fmt: skip
        for name in non_negative:
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise UsageError(f"{name} must be finite and >= 0")
        counts = (
            "bins", "bin_samples", "members", "epochs", "batch_size", "consecutive",
        )  # fmt: skip
        if any(getattr(self, n) < 1 for n in counts) or self.copies < 0:
            raise UsageError(f"{counts} must be >= 1 and copies >= 0")
        if self.negative_copies < 0 or any(h < 1 for h in self.hidden):
            raise UsageError("negative_copies must be >= 0, hidden widths >= 1")
        if not 0.0 <= self.flip_probability <= 1.0 or not 0 < self.threshold <= 1:
            raise UsageError("flip_probability must be in [0, 1], threshold in (0, 1]")
        if self.warp_min > self.warp_max or self.gain_min > self.gain_max:
            raise UsageError("warp_min/gain_min must not exceed warp_max/gain_max")

    @property
    def window_samples(self) -> int:
        """Return the window's length in model samples."""
        return self.bins * self.bin_samples


@dataclass(frozen=True)
class TrainedSpotter:
    """A trained spotter model file and what training says about it.

    Attributes:
        model: the model file's bytes (:meth:`SpotterModel.from_bytes`).
        report: human-readable lines.
    """

    model: bytes
    report: tuple[str, ...]


# -- inputs --------------------------------------------------------------------


def _gravity_from_quaternions(q: F64) -> F64:
    """Return the gravity reaction in the watch frame for watch->earth quaternions."""
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    gravity: F64 = GRAVITY_M_S2 * np.stack(
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=1
    )
    return gravity


def recording_arrays(rec: Recording) -> tuple[F64, F64, F64, F64]:
    """Return ``(t_ms, acc, lin, gyro)`` of a recording for the spotter.

    Linear acceleration is the recording's own ``lx..lz`` when present, else
    ``acc`` minus the gravity its quaternion implies.

    Raises:
        DatasetError: if the recording has no gyroscope, or neither linear
            acceleration nor a quaternion.
    """
    d = rec.data
    if not rec.has("gx", "gy", "gz"):
        raise DatasetError("the spotter needs gyroscope rates (gx, gy, gz)")
    acc = d[:, 1:4]
    if rec.has("lx", "ly", "lz"):
        lin = d[:, 7:10]
    elif rec.has("qw", "qx", "qy", "qz"):
        lin = acc - _gravity_from_quaternions(d[:, 10:14])
    else:
        raise DatasetError("the spotter needs lx..lz or a quaternion per sample")
    return d[:, 0], acc, lin, d[:, 4:7]


def _bouts(active: NDArray[np.bool_], merge: int) -> list[tuple[int, int]]:
    """Return ``(first, last)`` of each run of ``active``, merging close runs."""
    idx = np.flatnonzero(active)
    if len(idx) == 0:
        return []
    breaks = np.flatnonzero(np.diff(idx) > merge)
    starts = np.concatenate([[idx[0]], idx[breaks + 1]])
    ends = np.concatenate([idx[breaks], [idx[-1]]])
    return [(int(a), int(b)) for a, b in zip(starts, ends, strict=True)]


def gesture_extent(
    gyro_rad_s: F64, first: int, last: int, settings: SpotterSettings
) -> tuple[int, int] | None:
    """Return the main bout of motion within model samples ``[first, last]``.

    Args:
        gyro_rad_s: model-rate gyroscope rates of the whole stream, ``(n, 3)``.
        first: the event's first model sample (clipped to the stream).
        last: the event's last model sample (clipped to the stream).
        settings: ``activity_rad_s`` and ``merge_s``.

    Returns:
        ``(start, end)`` model samples, or ``None`` if nothing moves.
    """
    n = len(gyro_rad_s)
    first, last = max(0, first), min(n - 1, last)
    if last < first:
        return None
    k = max(1, round(0.1 * settings.rate_hz))
    mag = np.linalg.norm(gyro_rad_s, axis=1)
    smooth = np.convolve(mag, np.ones(k) / k, mode="same")[first : last + 1]
    bouts = _bouts(
        smooth > settings.activity_rad_s, round(settings.merge_s * settings.rate_hz)
    )
    if not bouts:
        return None
    a, b = max(bouts, key=lambda ab: float(smooth[ab[0] : ab[1] + 1].sum()))
    return first + a, first + b


# -- augmentation --------------------------------------------------------------


def _rotation(axis: F64, angle_rad: float) -> F64:
    ax = axis / np.linalg.norm(axis)
    k: F64 = np.array(
        [[0.0, -ax[2], ax[1]], [ax[2], 0.0, -ax[0]], [-ax[1], ax[0], 0.0]]
    )
    rot: F64 = np.eye(3) + math.sin(angle_rad) * k
    rot += (1.0 - math.cos(angle_rad)) * (k @ k)
    return rot


_HALF_TURN_Z = np.diag([-1.0, -1.0, 1.0])


@dataclass(frozen=True)
class _Stream:
    """One model-rate stream: raw vectors, its gesture bouts, maybe its channels.

    ``channels`` is the spotter's own input (computed per sample, then
    resampled) for an original recording; an augmented copy has ``None`` and
    its channels are computed from the (resampled, transformed) vectors.
    """

    acc: F64
    lin: F64
    gyro: F64
    bouts: tuple[tuple[int, int, int], ...]  # (start, end, class)
    channels: F64 | None = None


def _augment(s: _Stream, rng: np.random.Generator, st: SpotterSettings) -> _Stream:
    """Return a warped, scaled, rotated (maybe half-turned) copy of a stream."""
    f = float(rng.uniform(st.warp_min, st.warp_max))
    n = len(s.acc)
    m = max(2, round(n * f))
    src = np.linspace(0.0, n - 1.0, m)

    def warp(x: F64) -> F64:
        return np.stack([np.interp(src, np.arange(n), x[:, j]) for j in range(3)], 1)

    gain = float(rng.uniform(st.gain_min, st.gain_max))
    up = warp(s.acc - s.lin)
    lin = warp(s.lin) * gain * gain
    gyro = warp(s.gyro) * gain
    rot = _rotation(
        rng.normal(size=3), math.radians(rng.uniform(-1, 1) * st.rotation_deg)
    )
    forearm = np.zeros(3)
    forearm[st.forearm_axis] = 1.0
    rot = _rotation(forearm, math.radians(rng.uniform(-1, 1) * st.roll_deg)) @ rot
    if rng.random() < st.flip_probability:
        rot = _HALF_TURN_Z @ rot
    lin, gyro, up = lin @ rot.T, gyro @ rot.T, up @ rot.T
    bouts = tuple(
        (min(m - 1, round(a * f)), min(m - 1, round(b * f)), c) for a, b, c in s.bouts
    )
    return _Stream(up + lin, lin, gyro, bouts)


# -- windows and labels --------------------------------------------------------


def _labels(
    n_eval_ends: NDArray[np.int64],
    bouts: Sequence[tuple[int, int, int]],
    null: int,
    st: SpotterSettings,
) -> NDArray[np.int64]:
    """Return each window's class (``null``), or -1 for a window not used."""
    e = n_eval_ends
    y = np.full(len(e), null, dtype=np.int64)
    w = st.window_samples
    before = round(st.before_end_s * st.rate_hz)
    after = round(st.after_end_s * st.rate_hz)
    tail = round(st.tail_fraction * w)
    for s, f, _ in bouts:
        unsure = (e >= s + st.early_fraction * (f - s)) & (e <= f + tail)
        y[unsure] = -1
    for s, f, c in bouts:
        pos = (e >= f - before) & (e <= f + after) & (e - w + 1 <= s + 3)
        y[pos] = c
    return y


def _windows(
    s: _Stream, null: int, st: SpotterSettings
) -> tuple[F64, NDArray[np.int64]]:
    """Return the used windows of one stream and their classes."""
    ch = s.channels if s.channels is not None else tilt_signals(s.acc, s.lin, s.gyro)
    ev, x = window_features(ch, st.bins, st.bin_samples)
    y = _labels(ev.astype(np.int64), s.bouts, null, st)
    keep = y >= 0
    return x[keep], y[keep]


def _streams(
    rec: Recording, labels: Sequence[str], st: SpotterSettings, skipped: list[str]
) -> list[_Stream]:
    """Return a recording's model-rate streams with their gesture bouts."""
    t, acc, lin, gyro = recording_arrays(rec)
    period_ms = 1000.0 / st.rate_hz
    cols = np.concatenate([acc, lin, gyro, tilt_signals(acc, lin, gyro)], axis=1)
    out = []
    for ticks, r in resample_streams(t, cols, st.rate_hz, st.max_gap_ms):
        a, li, g = r[:, 0:3], r[:, 3:6], r[:, 6:9]
        bouts = []
        for ev in rec.events:
            if ev.end_ms < ticks[0] or ev.start_ms > ticks[-1]:
                continue
            first = math.floor((ev.start_ms - ticks[0]) / period_ms)
            last = math.ceil((ev.end_ms - ticks[0]) / period_ms)
            ext = gesture_extent(g, first, last, st)
            if ext is None:
                skipped.append(ev.label)
                continue
            bouts.append((ext[0], ext[1], labels.index(ev.label)))
        out.append(_Stream(a, li, g, tuple(bouts), r[:, 9:]))
    return out


# -- the network ---------------------------------------------------------------


def _fit(
    x: NDArray[np.float32],
    y: NDArray[np.int64],
    w: NDArray[np.float32],
    sizes: Sequence[int],
    rng: np.random.Generator,
    st: SpotterSettings,
    progress: Progress,
    init: tuple[Sequence[F64], Sequence[F64]] | None = None,
) -> tuple[list[F64], list[F64], float]:
    """Train an MLP by Adam on standardised rows; return weights, biases, loss.

    With ``init`` the network starts from those weights and biases and the
    weight decay pulls towards them instead of towards zero (fine-tuning).
    """
    if init is None:
        ws = [
            rng.normal(0.0, math.sqrt(2.0 / a), (a, b)).astype(np.float32)
            for a, b in itertools.pairwise(sizes)
        ]
        bs = [np.zeros(b, dtype=np.float32) for b in sizes[1:]]
    else:
        ws = [np.asarray(w, dtype=np.float32).copy() for w in init[0]]
        bs = [np.asarray(b, dtype=np.float32).copy() for b in init[1]]
    anchor = [w.copy() if init is not None else np.zeros_like(w) for w in ws]
    params = ws + bs
    m1 = [np.zeros_like(p) for p in params]
    m2 = [np.zeros_like(p) for p in params]
    n = len(x)
    step = 0
    loss = math.nan
    last = len(ws) - 1
    for epoch in range(st.epochs):
        order = rng.permutation(n)
        total = 0.0
        for s in range(0, n, st.batch_size):
            idx = order[s : s + st.batch_size]
            xb, yb, wb = x[idx], y[idx], w[idx]
            acts = [xb]
            h = xb
            for i in range(last + 1):
                h = h @ ws[i] + bs[i]
                if i < last:
                    h = np.maximum(h, 0.0)
                acts.append(h)
            z = h - h.max(axis=1, keepdims=True)
            e = np.exp(z)
            p = e / e.sum(axis=1, keepdims=True)
            rows = np.arange(len(yb))
            total += float(-(wb * np.log(p[rows, yb] + 1e-12)).sum())
            g = p
            g[rows, yb] -= 1.0
            g *= (wb / wb.sum())[:, None]
            grads_w: list[NDArray[np.float32]] = [ws[0]] * len(ws)
            grads_b: list[NDArray[np.float32]] = [bs[0]] * len(bs)
            for i in range(last, -1, -1):
                grads_w[i] = acts[i].T @ g + st.l2 * (ws[i] - anchor[i])
                grads_b[i] = g.sum(axis=0)
                if i > 0:
                    g = (g @ ws[i].T) * (acts[i] > 0)
            step += 1
            lr = st.learning_rate * math.sqrt(1 - 0.999**step) / (1 - 0.9**step)
            for j, (prm, grd) in enumerate(zip(params, grads_w + grads_b, strict=True)):
                m1[j] = 0.9 * m1[j] + 0.1 * grd
                m2[j] = 0.999 * m2[j] + 0.001 * grd * grd
                prm -= (lr * m1[j] / (np.sqrt(m2[j]) + 1e-8)).astype(np.float32)
        loss = total / float(w.sum())
        progress(epoch + 1, st.epochs, f"epoch {epoch + 1}: loss {loss:.4f}")
    return (
        [a.astype(np.float64) for a in ws],
        [b.astype(np.float64) for b in bs],
        loss,
    )


def train_spotter(
    gestures: Sequence[Recording],
    negatives: Sequence[Recording],
    rng: np.random.Generator,
    settings: SpotterSettings | None = None,
    progress: Progress = _no_progress,
    provenance: Mapping[str, object] | None = None,
) -> TrainedSpotter:
    """Train a spotter on labelled gesture recordings and negative recordings.

    Args:
        gestures: recordings with labelled gesture events (each event's label
            becomes a model label; the events may bracket the motion loosely).
            A recording without events here is a hard negative trained like
            a gesture recording (``copies``, weight 1): what the measured
            default did with GRWD's other gestures.
        negatives: recordings of everyday motion (``negative_copies``,
            ``negative_weight``; their events are ignored): GeoTec in the
            measured default.
        rng: the only source of randomness (augmentation, initialisation,
            shuffling).
        settings: training settings (defaults: see :class:`SpotterSettings`).
        progress: told ``(done, total, what)`` as training goes.
        provenance: where the data came from (sources, subjects...), kept in
            the model's ``training`` summary.

    Returns:
        The model file and a report.

    Raises:
        DatasetError: if a recording lacks the signals the spotter needs, or
            no event leaves a usable gesture.
    """
    st = settings or SpotterSettings()
    labels = tuple(sorted({e.label for r in gestures for e in r.events}))
    if not labels:
        raise DatasetError("no labelled gesture events to train on")
    null = len(labels)
    skipped: list[str] = []
    xs: list[F64] = []
    ys: list[NDArray[np.int64]] = []
    wts: list[F64] = []
    recs = [(r, st.copies, 1.0) for r in gestures] + [
        (r, st.negative_copies, st.negative_weight) for r in negatives
    ]
    for done, (rec, copies, weight) in enumerate(recs):
        if done >= len(gestures):
            rec = Recording(rec.meta, rec.data, ())  # a negative's events are ignored
        for s in _streams(rec, labels, st, skipped if done < len(gestures) else []):
            for c in range(copies + 1):
                x, y = _windows(s if c == 0 else _augment(s, rng, st), null, st)
                xs.append(x)
                ys.append(y)
                wts.append(np.full(len(y), weight))
        progress(done + 1, len(recs), "windows")
    x = np.concatenate(xs) if xs else np.zeros((0, st.bins * N_SIGNALS))
    y = np.concatenate(ys) if ys else np.zeros(0, dtype=np.int64)
    count = np.bincount(y, minlength=null + 1)
    if (count[:null] == 0).all():
        raise DatasetError("no gesture windows to train on (no motion in the events?)")
    w0 = np.concatenate(wts)
    w = w0 / np.maximum(count[y], 1) * len(y) / np.count_nonzero(count)
    mu = x.mean(axis=0)
    sd = x.std(axis=0) + 1e-3
    z = ((x - mu) / sd).astype(np.float32)
    sizes = [x.shape[1], *st.hidden, null + 1]
    members: list[Network] = []
    losses: list[float] = []
    for k in range(st.members):
        ws, bs, loss = _fit(
            z, y, w.astype(np.float32), sizes, rng, st, _member(progress, k, st)
        )
        # Fold the standardisation into the first layer: (x - mu) / sd @ W + b.
        bs[0] = bs[0] - (mu / sd) @ ws[0]
        ws[0] = ws[0] / sd[:, None]
        members.append(Network(tuple(ws), tuple(bs)))
        losses.append(loss)
    loss = float(np.mean(losses))
    summary: dict[str, object] = {
        **(provenance or {}),
        "gesture_recordings": len(gestures),
        "negative_recordings": len(negatives),
        "windows_per_class": {
            name: int(count[i]) for i, name in enumerate((*labels, "null"))
        },
        "events_skipped_no_motion": len(skipped),
        "final_loss": round(loss, 6),
        "final_loss_per_member": [round(v, 6) for v in losses],
        "settings": {
            k: list(v) if isinstance(v, tuple) else v for k, v in asdict(st).items()
        },
    }
    model = SpotterModel(
        labels=labels,
        rate_hz=st.rate_hz,
        bins=st.bins,
        bin_samples=st.bin_samples,
        members=tuple(members),
        threshold=st.threshold,
        refractory_s=st.refractory_s,
        consecutive=st.consecutive,
        posture_max=st.posture_max,
        forearm_axis=st.forearm_axis,
        max_gap_ms=st.max_gap_ms,
        training=summary,
    )
    report = (
        f"spotter: {len(labels)} labels {', '.join(labels)}; "
        f"{len(gestures)} gesture and {len(negatives)} negative recordings",
        "windows per class: "
        + ", ".join(f"{k} {v}" for k, v in zip((*labels, "null"), count, strict=True)),
        f"events skipped (no motion inside): {len(skipped)}",
        f"final training loss {loss:.4f} (mean of {st.members} members)",
    )
    return TrainedSpotter(model.to_bytes(), report)


def _member(progress: Progress, k: int, st: SpotterSettings) -> Progress:
    """Return ``progress`` told member ``k``'s epochs as part of the whole."""

    def told(done: int, total: int, what: str) -> None:
        progress(
            k * total + done, st.members * total, f"member {k + 1}/{st.members} {what}"
        )

    return told


def adapt_spotter(
    base: bytes,
    gestures: Sequence[Recording],
    rng: np.random.Generator,
    epochs: int = 8,
    copies: int = 4,
    learning_rate: float = 3e-4,
    progress: Progress = _no_progress,
    frozen: int = 1,
) -> TrainedSpotter:
    """Personalise a spotter with one person's labelled repetitions.

    The person's recordings give gesture windows and, from the time around
    the gestures, null windows (augmented ``copies`` times, as in training);
    in every member of the ensemble the first ``frozen`` layers stay as they
    are (the base's features; at least the last layer is tuned), the later
    layers are fine-tuned from the base's weights by Adam, the weight decay
    pulling towards the base's weights (so a few repetitions bend the base
    model rather than replace it). Events whose label the base does not know
    are skipped (reported).

    Raises:
        ModelError: if ``base`` is not a spotter model file.
        DatasetError: if no repetition leaves a gesture window.
        UsageError: for ``epochs < 1``, ``copies < 0``, ``frozen < 0`` or a
            bad rate.
    """
    if frozen < 0:
        raise UsageError("frozen must be >= 0")
    m = SpotterModel.from_bytes(base)
    st = SpotterSettings(
        rate_hz=m.rate_hz,
        bins=m.bins,
        bin_samples=m.bin_samples,
        epochs=epochs,
        copies=copies,
        learning_rate=learning_rate,
        threshold=m.threshold,
        max_gap_ms=m.max_gap_ms,
    )
    null = len(m.labels)
    unknown = 0
    skipped: list[str] = []
    xs: list[F64] = [np.zeros((0, st.bins * N_SIGNALS))]
    ys: list[NDArray[np.int64]] = [np.zeros(0, dtype=np.int64)]
    for rec in gestures:
        known = tuple(e for e in rec.events if e.label in m.labels)
        unknown += len(rec.events) - len(known)
        for s in _streams(Recording(rec.meta, rec.data, known), m.labels, st, skipped):
            for c in range(st.copies + 1):
                x, y = _windows(s if c == 0 else _augment(s, rng, st), null, st)
                xs.append(x)
                ys.append(y)
    x = np.concatenate(xs)
    y = np.concatenate(ys)
    count = np.bincount(y, minlength=null + 1)
    if (count[:null] == 0).all():
        raise DatasetError("no gesture windows to adapt with")
    w = 1.0 / count[y] * len(y) / np.count_nonzero(count)
    st = replace(st, members=len(m.members))
    members: list[Network] = []
    losses: list[float] = []
    for k, net in enumerate(m.members):
        # The base's first layers (standardisation folded in) give the features.
        first = min(frozen, len(net.weights) - 1)
        h = x
        for i in range(first):
            h = np.maximum(h @ net.weights[i] + net.biases[i], 0.0)
        sizes = [h.shape[1], *(wt.shape[1] for wt in net.weights[first:])]
        ws, bs, loss = _fit(
            h.astype(np.float32),
            y,
            w.astype(np.float32),
            sizes,
            rng,
            st,
            _member(progress, k, st),
            init=(net.weights[first:], net.biases[first:]),
        )
        members.append(Network((*net.weights[:first], *ws), (*net.biases[:first], *bs)))
        losses.append(loss)
    loss = float(np.mean(losses))
    training = dict(m.training)
    training["adapted"] = {
        "recordings": len(gestures),
        "windows_per_class": {
            name: int(count[i]) for i, name in enumerate((*m.labels, "null"))
        },
        "events_unknown_label": unknown,
        "events_skipped_no_motion": len(skipped),
        "epochs": epochs,
        "copies": copies,
        "frozen_layers": frozen,
        "final_loss": round(loss, 6),
    }
    adapted = replace(m, members=tuple(members), training=training)
    report = (
        f"spotter adapted with {len(gestures)} recordings: windows per class "
        + ", ".join(
            f"{k} {v}" for k, v in zip((*m.labels, "null"), count, strict=True)
        ),
        f"events with a label the base does not know: {unknown}; "
        f"without motion: {len(skipped)}",
        f"final fine-tuning loss {loss:.4f}",
    )
    return TrainedSpotter(adapted.to_bytes(), report)
