"""The gesture spotter: a small neural network over a gravity-aligned sliding window.

Method ``spotter`` (issue 10; measured in README "Figures", by the commands
of ``docs/figures/figures.toml``):

1. **Signals, tolerant of how the band is worn.** From each frame the
   gravity reaction ``up = acc - lin`` (watch frame) gives the minimal
   rotation that turns ``up`` onto +z (a tilt compensation: heading is kept,
   roll and pitch of the watch are removed). Nine channels go on: the
   gyroscope rate and the linear acceleration in that tilted frame (so a
   swing left is a rate about +z however the watch sits on the wrist) and
   the unit ``up`` vector itself in the watch frame (the arm's posture).
2. **Resampling** to the model's rate (50 Hz) by linear interpolation on the
   watch's timestamps; a timestamp that does not advance is dropped, a gap
   longer than ``max_gap_ms`` restarts the stream.
3. **A sliding window** of ``bins`` bin means (``bin_samples`` model samples
   each, 24 x 0.1 s = 2.4 s: an out-and-back swipe lasts 1.2-1.5 s, a circle
   up to 2.2 s, and the network is trained to answer once the motion has
   ended, so the window holds the whole gesture), kept in
   a preallocated ring; a new stream starts with the window filled with its
   first sample.
4. **An ensemble of multilayer perceptrons** (ReLU, softmax over the
   labels and a null class; the members differ only by their initialisation
   and shuffling) scores the window once per completed bin: the window's
   probabilities are the mean of the members'. Averaging members calls
   everyday motion a gesture far less often than any one of them does, so a
   lower threshold keeps more gestures at the same false positives. Feature
   standardisation is folded into each member's first layer.
5. **Decision**: the best label wins if its probability exceeds
   ``threshold`` for ``consecutive`` evaluations, unless the arm's posture
   at the window's start says it is hanging or pointing up (the ``up``
   component along the forearm axis above ``posture_max``: nobody flies from
   there, and walking arm swing lives there); after a detection nothing is
   detected for ``refractory_s`` of stream time (SPEC's 1 s latency window),
   and the same label not again until it has stopped winning (re-arm: one
   slow motion is one detection).

Fixed cost per sample: a few dozen scalar operations, an in-place 9-vector
update, and every ``bin_samples`` samples one in-place forward pass per
member; no per-sample array allocation.

The model file is JSON (``format``/``version``/``method`` first, like every
wristlinkd model file) with the arrays as base64 little-endian float32:
pickle-free and self-describing.
"""

from __future__ import annotations

import base64
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from wristlinkd.core.errors import ModelError, UsageError
from wristlinkd.core.recogniser import Detection
from wristlinkd.core.signals import SignalFrame

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "METHOD",
    "SIGNALS",
    "Network",
    "Spotter",
    "SpotterModel",
    "batch_probabilities",
    "decide",
    "member_probabilities",
    "resample_streams",
    "resampled_signals",
    "tilt_signals",
    "window_features",
]

FORMAT = "wristlinkd-model"
#: Version 2 holds an ensemble (``members``); version 1 files (one network,
#: ``layers`` at the top) still load, as an ensemble of one.
FORMAT_VERSION = 2
_READS_VERSIONS = (1, 2)
METHOD = "spotter"
#: The nine channels, in order: tilted linear acceleration (m/s2), tilted
#: gyroscope rate (rad/s), the unit gravity reaction in the watch frame.
SIGNALS: tuple[str, ...] = (
    "lin_tilt_x", "lin_tilt_y", "lin_tilt_z",
    "gyro_tilt_x", "gyro_tilt_y", "gyro_tilt_z",
    "up_x", "up_y", "up_z",
)  # fmt: skip
N_SIGNALS = len(SIGNALS)
_UP = 6  # first "up" channel
_MAX_MODEL_BYTES = 16 * 1024 * 1024
#: Floor of 1 + cos(tilt) in the tilt rotation (a watch upside down).
_ANTIPODE_FLOOR = 1e-3

F64 = NDArray[np.float64]


def tilt_signals(acc_m_s2: F64, lin_m_s2: F64, gyro_rad_s: F64) -> F64:
    """Return the nine spotter channels for a batch of samples, shape ``(n, 9)``.

    Args:
        acc_m_s2: acceleration including gravity, watch frame, ``(n, 3)``.
        lin_m_s2: gravity-removed acceleration, watch frame, ``(n, 3)``.
        gyro_rad_s: angular rate, watch frame, ``(n, 3)``.
    """
    up = acc_m_s2 - lin_m_s2
    norm = np.linalg.norm(up, axis=1)
    ok = norm > 1e-9
    u = np.zeros_like(up)
    u[:, 2] = 1.0
    u[ok] = up[ok] / norm[ok, None]
    c = u[:, 2]
    kx, ky = u[:, 1], -u[:, 0]
    f = 1.0 / np.maximum(1.0 + c, _ANTIPODE_FLOOR)
    # R = I + [k]x + [k]x^2 / (1 + c), k = u x z (|k| = sin of the tilt)
    rot = np.zeros((len(u), 3, 3))
    rot[:, 0, 0] = 1.0 - ky * ky * f
    rot[:, 0, 1] = kx * ky * f
    rot[:, 0, 2] = ky
    rot[:, 1, 0] = kx * ky * f
    rot[:, 1, 1] = 1.0 - kx * kx * f
    rot[:, 1, 2] = -kx
    rot[:, 2, 0] = -ky
    rot[:, 2, 1] = kx
    rot[:, 2, 2] = 1.0 - (kx * kx + ky * ky) * f
    out = np.empty((len(u), N_SIGNALS))
    out[:, 0:3] = np.einsum("nij,nj->ni", rot, lin_m_s2)
    out[:, 3:6] = np.einsum("nij,nj->ni", rot, gyro_rad_s)
    out[:, 6:9] = u
    return out


def _tilt_one(
    out: F64,
    acc: tuple[float, float, float],
    lin: tuple[float, float, float],
    gyro: tuple[float, float, float],
) -> None:
    """Write one sample's nine channels into ``out`` (the scalar twin of
    :func:`tilt_signals`, no allocation)."""
    lx, ly, lz = lin
    ux, uy, uz = acc[0] - lx, acc[1] - ly, acc[2] - lz
    norm = math.sqrt(ux * ux + uy * uy + uz * uz)
    if norm > 1e-9:
        ux, uy, uz = ux / norm, uy / norm, uz / norm
    else:
        ux, uy, uz = 0.0, 0.0, 1.0
    kx, ky = uy, -ux
    f = 1.0 / max(1.0 + uz, _ANTIPODE_FLOOR)
    r00, r01, r02 = 1.0 - ky * ky * f, kx * ky * f, ky
    r10, r11, r12 = kx * ky * f, 1.0 - kx * kx * f, -kx
    r20, r21, r22 = -ky, kx, 1.0 - (kx * kx + ky * ky) * f
    gx, gy, gz = gyro
    out[0] = r00 * lx + r01 * ly + r02 * lz
    out[1] = r10 * lx + r11 * ly + r12 * lz
    out[2] = r20 * lx + r21 * ly + r22 * lz
    out[3] = r00 * gx + r01 * gy + r02 * gz
    out[4] = r10 * gx + r11 * gy + r12 * gz
    out[5] = r20 * gx + r21 * gy + r22 * gz
    out[6] = ux
    out[7] = uy
    out[8] = uz


# -- the model file ------------------------------------------------------------


def _encode(a: NDArray[np.float64]) -> dict[str, object]:
    data = np.ascontiguousarray(a, dtype="<f4").tobytes()
    return {
        "shape": list(a.shape),
        "dtype": "<f4",
        "data": base64.b64encode(data).decode(),
    }


def _decode(obj: object, what: str) -> F64:
    if not isinstance(obj, dict):
        raise ModelError(f"{what}: not an array object")
    shape, dtype, data = obj.get("shape"), obj.get("dtype"), obj.get("data")
    if (
        dtype != "<f4"
        or not isinstance(data, str)
        or not isinstance(shape, list)
        or not all(isinstance(s, int) and s > 0 for s in shape)
    ):
        raise ModelError(f"{what}: needs shape, dtype '<f4' and base64 data")
    try:
        raw = base64.b64decode(data, validate=True)
    except ValueError:
        raise ModelError(f"{what}: data is not base64") from None
    if len(raw) != 4 * math.prod(shape):
        raise ModelError(f"{what}: {len(raw)} bytes do not fill shape {shape}")
    a = np.frombuffer(raw, dtype="<f4").reshape(shape).astype(np.float64)
    if not np.isfinite(a).all():
        raise ModelError(f"{what}: not finite")
    return a


def _number(meta: Mapping[str, object], key: str, low: float, high: float) -> float:
    v = meta.get(key)
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise ModelError(f"model field {key!r} must be a number")
    if not (math.isfinite(v) and low <= v <= high):
        raise ModelError(f"model field {key!r} = {v} outside [{low}, {high}]")
    return float(v)


def _integer(meta: Mapping[str, object], key: str, low: int, high: int) -> int:
    v = meta.get(key)
    if isinstance(v, bool) or not isinstance(v, int) or not low <= v <= high:
        raise ModelError(f"model field {key!r} must be an integer in [{low}, {high}]")
    return v


@dataclass(frozen=True)
class Network:
    """One member of the ensemble: a multilayer perceptron.

    Attributes:
        weights: layer matrices, the first ``(bins * 9, h1)``; the feature
            layout is bin-major (oldest bin first), :data:`SIGNALS` within;
            ReLU between layers, softmax after the last.
        biases: layer offsets.
    """

    weights: tuple[F64, ...]
    biases: tuple[F64, ...]


@dataclass(frozen=True)
class SpotterModel:
    """A trained spotter: network, window geometry and decision settings.

    Attributes:
        labels: the gesture labels, in the network's output order (the null
            class is the last output).
        rate_hz: the model's sample rate.
        bins: bins in the window.
        bin_samples: model samples per bin (one evaluation per bin).
        members: the ensemble; a window's probabilities are the mean of the
            members' softmax outputs.
        threshold: mean probability a label must exceed, in (0, 1].
        refractory_s: no detection this long after one (stream time).
        consecutive: evaluations in a row above threshold, same label.
        posture_max: no detection while ``|up . forearm|`` at the window's
            start exceeds this (> 1 disables the gate).
        forearm_axis: the watch axis along the forearm (0 = x).
        max_gap_ms: a longer gap between samples restarts the stream.
        training: a JSON-able summary of how the model was trained.
    """

    labels: tuple[str, ...]
    rate_hz: float
    bins: int
    bin_samples: int
    members: tuple[Network, ...]
    threshold: float
    refractory_s: float = 1.0
    consecutive: int = 1
    posture_max: float = 0.85
    forearm_axis: int = 0
    max_gap_ms: float = 500.0
    training: Mapping[str, object] = field(default_factory=dict)

    def __post_init__(self) -> None:
        """Check the shapes and ranges (a bug in the caller otherwise)."""
        try:
            _check(self)
        except ModelError as e:
            raise UsageError(str(e)) from None

    @property
    def window_s(self) -> float:
        """Return the window's length in seconds."""
        return self.bins * self.bin_samples / self.rate_hz

    def to_bytes(self) -> bytes:
        """Return the model file (JSON, arrays as base64 float32)."""
        doc: dict[str, object] = {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "method": METHOD,
            "description": "gesture spotter: an ensemble of MLPs over a "
            "gravity-aligned sliding window",
            "labels": list(self.labels),
            "null_class": "last output",
            "signals": list(SIGNALS),
            "feature_layout": "bin-major, oldest bin first; standardisation folded in",
            "rate_hz": self.rate_hz,
            "bins": self.bins,
            "bin_samples": self.bin_samples,
            "window_s": self.window_s,
            "threshold": self.threshold,
            "refractory_s": self.refractory_s,
            "consecutive": self.consecutive,
            "posture_max": self.posture_max,
            "forearm_axis": self.forearm_axis,
            "max_gap_ms": self.max_gap_ms,
            "ensemble": "mean of the members' softmax probabilities",
            "members": [
                {
                    "layers": [
                        {"weights": _encode(w), "bias": _encode(b)}
                        for w, b in zip(n.weights, n.biases, strict=True)
                    ]
                }
                for n in self.members
            ],
            "training": dict(self.training),
        }
        return json.dumps(doc, indent=1).encode()

    @classmethod
    def from_bytes(cls, data: bytes) -> SpotterModel:
        """Parse a model file.

        Raises:
            ModelError: if it is too large, not JSON, of another format,
                version or method, or inconsistent.
        """
        if len(data) > _MAX_MODEL_BYTES:
            raise ModelError(f"model file larger than {_MAX_MODEL_BYTES} bytes")
        try:
            doc = json.loads(data)
        except (UnicodeDecodeError, ValueError):
            raise ModelError("model file is not UTF-8 JSON") from None
        if not isinstance(doc, dict):
            raise ModelError("model file is not a JSON object")
        if doc.get("format") != FORMAT or doc.get("method") != METHOD:
            raise ModelError(
                f"not a spotter model (format {doc.get('format')!r}, "
                f"method {doc.get('method')!r})"
            )
        version = doc.get("version")
        if isinstance(version, bool) or version not in _READS_VERSIONS:
            raise ModelError(
                f"spotter model version {version!r}; this reads "
                + " and ".join(str(v) for v in _READS_VERSIONS)
            )
        labels = doc.get("labels")
        if not isinstance(labels, list) or not all(isinstance(x, str) for x in labels):
            raise ModelError("model field 'labels' must be a list of strings")
        if doc.get("signals") != list(SIGNALS):
            raise ModelError(f"model signals must be {list(SIGNALS)}")
        members: tuple[Network, ...]
        if version == 1:
            members = (_network(doc.get("layers"), ""),)
        else:
            docs = doc.get("members")
            if not isinstance(docs, list) or not docs:
                raise ModelError("model field 'members' must be a non-empty list")
            members = tuple(
                _network(
                    m.get("layers") if isinstance(m, dict) else None, f"member {k} "
                )
                for k, m in enumerate(docs)
            )
        training = doc.get("training", {})
        if not isinstance(training, dict):
            raise ModelError("model field 'training' must be an object")
        try:
            return cls(
                labels=tuple(labels),
                rate_hz=_number(doc, "rate_hz", 1.0, 1000.0),
                bins=_integer(doc, "bins", 1, 1000),
                bin_samples=_integer(doc, "bin_samples", 1, 1000),
                members=members,
                threshold=_number(doc, "threshold", 0.0, 1.0),
                refractory_s=_number(doc, "refractory_s", 0.0, 60.0),
                consecutive=_integer(doc, "consecutive", 1, 100),
                posture_max=_number(doc, "posture_max", 0.0, 2.0),
                forearm_axis=_integer(doc, "forearm_axis", 0, 2),
                max_gap_ms=_number(doc, "max_gap_ms", 1.0, 60_000.0),
                training=training,
            )
        except UsageError as e:
            raise ModelError(str(e)) from None


def _network(layers: object, what: str) -> Network:
    """Parse one member's ``layers`` list (shapes are checked by the model)."""
    if not isinstance(layers, list) or not layers:
        raise ModelError(f"model field '{what}layers' must be a non-empty list")
    weights, biases = [], []
    for i, layer in enumerate(layers):
        if not isinstance(layer, dict):
            raise ModelError(f"{what}layer {i} is not an object")
        weights.append(_decode(layer.get("weights"), f"{what}layer {i} weights"))
        biases.append(_decode(layer.get("bias"), f"{what}layer {i} bias"))
    return Network(tuple(weights), tuple(biases))


def _check(m: SpotterModel) -> None:
    """Raise :class:`ModelError` if the model is inconsistent."""
    if not m.labels or len(set(m.labels)) != len(m.labels) or "" in m.labels:
        raise ModelError("labels must be distinct non-empty strings")
    if not m.members:
        raise ModelError("the ensemble needs at least one member")
    for k, net in enumerate(m.members):
        if len(net.weights) != len(net.biases) or not net.weights:
            raise ModelError(f"member {k}: weights and biases must pair up")
        n_in = m.bins * N_SIGNALS
        for i, (w, b) in enumerate(zip(net.weights, net.biases, strict=True)):
            if w.ndim != 2 or b.shape != (w.shape[1],) or w.shape[0] != n_in:
                raise ModelError(
                    f"member {k} layer {i}: weights {w.shape} / bias {b.shape} mismatch"
                )
            n_in = w.shape[1]
        if n_in != len(m.labels) + 1:
            raise ModelError(
                f"member {k} has {n_in} outputs for {len(m.labels)} labels"
            )
    if not (0.0 < m.threshold <= 1.0) or not (1.0 <= m.rate_hz <= 1000.0):
        raise ModelError("threshold must be in (0, 1], rate_hz in [1, 1000]")
    if m.bins < 1 or m.bin_samples < 1 or m.consecutive < 1:
        raise ModelError("bins, bin_samples and consecutive must be >= 1")
    if not 0 <= m.forearm_axis <= 2:
        raise ModelError("forearm_axis must be 0, 1 or 2")


# -- batch (training, evaluation) and streaming share these --------------------


def member_probabilities(net: Network, x: F64) -> F64:
    """Return one member's softmax for feature rows ``x``, ``(n, labels + 1)``."""
    h = x
    last = len(net.weights) - 1
    for i, (w, b) in enumerate(zip(net.weights, net.biases, strict=True)):
        h = h @ w + b
        if i < last:
            h = np.maximum(h, 0.0)
    h = h - h.max(axis=1, keepdims=True)
    e = np.exp(h)
    return np.asarray(e / e.sum(axis=1, keepdims=True), dtype=np.float64)


def _forward(model: SpotterModel, x: F64) -> F64:
    """Return the ensemble's probabilities for feature rows ``x``."""
    total = member_probabilities(model.members[0], x)
    for net in model.members[1:]:
        total += member_probabilities(net, x)
    return total / len(model.members)


def _stream_rows(t_ms: F64, max_gap_ms: float) -> list[NDArray[np.int64]]:
    """Split kept sample indices into streams (as :class:`Spotter` does).

    A sample is kept when its time exceeds every earlier time (the last kept
    one is the running maximum); a step over ``max_gap_ms`` between kept
    samples starts a new stream.
    """
    if len(t_ms) == 0:
        return []
    before = np.fmax.accumulate(np.concatenate([[-np.inf], t_ms[:-1]]))
    kept = np.flatnonzero(t_ms > before)
    if len(kept) == 0:
        return []
    breaks = np.flatnonzero(np.diff(t_ms[kept]) > max_gap_ms) + 1
    return np.split(kept, breaks)


def resample_streams(
    t_ms: F64, columns: F64, rate_hz: float, max_gap_ms: float
) -> list[tuple[F64, F64]]:
    """Return ``(tick_times_ms, columns)`` per stream, resampled as the spotter does.

    Rows whose time does not advance are dropped; a gap longer than
    ``max_gap_ms`` starts a new stream; a stream's ticks are at ``t0 + k /
    rate_hz`` up to its last sample, each column interpolated linearly.
    """
    out = []
    period_ms = 1000.0 / rate_hz
    for idx in _stream_rows(t_ms, max_gap_ms):
        t = t_ms[idx]
        n = math.floor((t[-1] - t[0]) / period_ms + 1e-9) + 1
        ticks = t[0] + np.arange(n) * period_ms
        ticks = ticks[ticks <= t[-1]]
        cols = columns[idx]
        res = np.stack(
            [np.interp(ticks, t, cols[:, j]) for j in range(cols.shape[1])], 1
        )
        out.append((ticks, res))
    return out


def resampled_signals(
    model: SpotterModel, t_ms: F64, acc_m_s2: F64, lin_m_s2: F64, gyro_rad_s: F64
) -> list[tuple[F64, F64]]:
    """Return ``(tick_times_ms, channels)`` per stream: the spotter's input.

    The nine channels are computed per sample, then resampled (as
    :class:`Spotter` does).
    """
    ch = tilt_signals(acc_m_s2, lin_m_s2, gyro_rad_s)
    return resample_streams(t_ms, ch, model.rate_hz, model.max_gap_ms)


def window_features(channels: F64, bins: int, bin_samples: int) -> tuple[F64, F64]:
    """Return ``(eval_index, features)`` of one stream of model-rate channels.

    Evaluations are at model samples ``bin_samples - 1, 2 bin_samples - 1,
    ...``; each window holds the last ``bins`` bin means, the stream padded
    before its start with its first sample. Features are ``(n_eval, bins *
    9)``, bin-major.
    """
    n = len(channels)
    ev = np.arange(bin_samples - 1, n, bin_samples)
    if len(ev) == 0:
        return ev.astype(np.float64), np.zeros((0, bins * N_SIGNALS))
    pad = bins * bin_samples
    x = np.concatenate([np.repeat(channels[:1], pad, axis=0), channels], axis=0)
    cs = np.concatenate([np.zeros((1, N_SIGNALS)), np.cumsum(x, axis=0)], axis=0)
    q = ev[:, None] + pad - np.arange(bins - 1, -1, -1)[None, :] * bin_samples
    means = (cs[q + 1] - cs[q + 1 - bin_samples]) / bin_samples
    return ev.astype(np.float64), means.reshape(len(ev), bins * N_SIGNALS)


def batch_probabilities(
    model: SpotterModel, t_ms: F64, acc_m_s2: F64, lin_m_s2: F64, gyro_rad_s: F64
) -> list[tuple[F64, F64, F64]]:
    """Return, per stream, ``(eval_times_ms, probabilities, posture)``.

    The batch twin of :class:`Spotter` (tested equal): probabilities are
    ``(n_eval, labels + 1)``, the null class last; ``posture`` is
    ``|up . forearm|`` at each window's start.
    """
    out = []
    for ticks, ch in resampled_signals(model, t_ms, acc_m_s2, lin_m_s2, gyro_rad_s):
        ev, x = window_features(ch, model.bins, model.bin_samples)
        posture = np.abs(x[:, _UP + model.forearm_axis])
        out.append((ticks[ev.astype(np.int64)], _forward(model, x), posture))
    return out


def decide(
    model: SpotterModel, times_ms: F64, probs: F64, posture: F64
) -> list[tuple[float, int, float]]:
    """Return the detections ``(time_ms, label_index, probability)`` of a stream."""
    d = _Decider(model)
    out = []
    for t, p, g in zip(times_ms, probs, posture, strict=True):
        k = int(np.argmax(p[:-1]))
        if d.step(float(t), k, float(p[k]), float(g)):
            out.append((float(t), k, float(p[k])))
    return out


class _Decider:
    """Threshold, posture gate, consecutive evaluations, refractory, re-arm.

    Re-arm: after a detection the same label is latched until an evaluation
    where it is not the winner above threshold. One long motion (a slow
    swipe that wins early and still wins after the refractory window) is
    one detection, not two; a second gesture of the same kind comes after a
    pause in which the null class or another label wins.
    """

    def __init__(self, model: SpotterModel) -> None:
        self._theta = model.threshold
        self._need = model.consecutive
        self._posture_max = model.posture_max
        self._refractory_ms = model.refractory_s * 1000.0
        self.reset()

    def reset(self) -> None:
        self._blocked_until_ms = -math.inf
        self._run = 0
        self._run_label = -1
        self._latched = -1

    def step(self, t_ms: float, label: int, p: float, posture: float) -> bool:
        """Take one evaluation; return whether it is a detection."""
        if label != self._latched or p <= self._theta:
            self._latched = -1
        if t_ms <= self._blocked_until_ms or label == self._latched:
            self._run = 0
            return False
        if p <= self._theta or posture > self._posture_max:
            self._run = 0
            return False
        self._run = self._run + 1 if label == self._run_label else 1
        self._run_label = label
        if self._run < self._need:
            return False
        self._blocked_until_ms = t_ms + self._refractory_ms
        self._latched = label
        self._run = 0
        self._run_label = -1
        return True


# -- the online recogniser -----------------------------------------------------


class Spotter:
    """Spot gestures in a stream of frames (implements ``Recogniser``).

    Attributes:
        frames_without_gyro: frames ignored because they carried no
            gyroscope rates (the method needs them).
        frames_rejected: frames ignored for a non-finite value or a time
            that did not advance.
        gaps: stream restarts after a gap longer than ``max_gap_ms``.
        evaluations: windows scored so far.
        last_evaluation_ms: the stream time of the latest scored window.
    """

    def __init__(self, model: SpotterModel) -> None:
        self.model = model
        m = model
        self._period_ms = 1000.0 / m.rate_hz
        self._bs = m.bin_samples
        self._nb = m.bins
        self._ring = np.zeros((2 * m.bins, N_SIGNALS))
        # One view per ring position: the window, oldest bin first (no slicing
        # per evaluation).
        self._views = [
            self._ring[p + 1 : p + 1 + m.bins].reshape(-1) for p in range(m.bins)
        ]
        # Per member: contiguous layers and preallocated activations.
        self._nets = [
            (
                [np.ascontiguousarray(w) for w in net.weights],
                [np.ascontiguousarray(b) for b in net.biases],
                [np.zeros(w.shape[1]) for w in net.weights],
            )
            for net in m.members
        ]
        self._probs = np.zeros(len(m.labels) + 1)
        self._labels_view = self._probs[:-1]
        self._ones = np.ones(len(self._probs))
        self._inv_members = 1.0 / len(m.members)
        self._cur = np.zeros(N_SIGNALS)
        self._prev = np.zeros(N_SIGNALS)
        self._tmp = np.zeros(N_SIGNALS)
        self._acc = np.zeros(N_SIGNALS)
        self._posture_col = _UP + m.forearm_axis
        self._decider = _Decider(m)
        self.frames_without_gyro = 0
        self.frames_rejected = 0
        self.gaps = 0
        self.evaluations = 0
        self.last_evaluation_ms = math.nan
        self.reset()

    @property
    def labels(self) -> tuple[str, ...]:
        """Return the labels this recogniser can emit."""
        return self.model.labels

    @property
    def threshold(self) -> float:
        """Return the probability a label must exceed."""
        return self.model.threshold

    def scores(self) -> Mapping[str, float]:
        """Return the latest per-label probabilities."""
        if not self._evaluated:
            return dict.fromkeys(self.model.labels, 0.0)
        return {
            label: float(self._probs[i]) for i, label in enumerate(self.model.labels)
        }

    def reset(self) -> None:
        """Forget the stream (a gap, a new watch)."""
        self._started = False
        self._t_prev = 0.0
        self._t0 = 0.0
        self._k = 0
        self._in_bin = 0
        self._pos = self._nb - 1
        self._evaluated = False
        self._probs[:] = 0.0
        self._decider.reset()

    def push(self, frame: SignalFrame) -> Detection | None:
        """Feed one frame; return a detection when a gesture completes."""
        g = frame.gyro_rad_s
        if g is None:
            self.frames_without_gyro += 1
            return None
        t = frame.watch_time_ms
        a, lin = frame.acc_m_s2, frame.lin_m_s2
        if not math.isfinite(t + sum(a) + sum(lin) + sum(g)):
            self.frames_rejected += 1
            return None
        if self._started:
            if t <= self._t_prev:
                self.frames_rejected += 1
                return None
            if t - self._t_prev > self.model.max_gap_ms:
                self.gaps += 1
                self.reset()
        cur, prev = self._cur, self._prev
        _tilt_one(cur, a, lin, g)
        if not self._started:
            self._start(t)
            found = self._tick(cur, t)
        else:
            found = None
            dt = t - self._t_prev
            tmp = self._tmp
            while True:
                tk = self._t0 + self._k * self._period_ms
                if tk > t:
                    break
                np.subtract(cur, prev, out=tmp)
                tmp *= (tk - self._t_prev) / dt
                tmp += prev
                found = self._tick(tmp, tk) or found
        self._t_prev = t
        self._cur, self._prev = prev, cur
        return found

    def _start(self, t: float) -> None:
        self._started = True
        self._t0 = t
        self._k = 0
        self._ring[:] = self._cur
        self._acc[:] = 0.0
        self._in_bin = 0

    def _tick(self, x: F64, t_ms: float) -> Detection | None:
        """Take one model-rate sample at stream time ``t_ms``."""
        self._k += 1
        self._acc += x
        self._in_bin += 1
        if self._in_bin < self._bs:
            return None
        self._in_bin = 0
        self._acc *= 1.0 / self._bs
        p = (self._pos + 1) % self._nb
        self._pos = p
        self._ring[p] = self._acc
        self._ring[p + self._nb] = self._acc
        self._acc[:] = 0.0
        return self._evaluate(self._views[p], t_ms)

    def _evaluate(self, x: F64, t_ms: float) -> Detection | None:
        probs = self._probs
        probs[:] = 0.0
        for ws, bs, hs in self._nets:
            h_in = x
            last = len(ws) - 1
            for i in range(last + 1):
                h = hs[i]
                np.dot(h_in, ws[i], out=h)
                h += bs[i]
                if i < last:
                    np.maximum(h, 0.0, out=h)
                h_in = h
            # Softmax without numpy reductions (they allocate an iterator
            # buffer): argmax, a scalar shift, exp, a dot product for the sum.
            z = hs[-1]
            z -= z.item(int(z.argmax()))
            np.exp(z, out=z)
            z *= 1.0 / float(np.dot(z, self._ones))
            probs += z
        probs *= self._inv_members
        self._evaluated = True
        self.evaluations += 1
        self.last_evaluation_ms = t_ms
        k = int(self._labels_view.argmax())
        p = probs.item(k)
        posture = abs(x.item(self._posture_col))
        if self._decider.step(t_ms, k, p, posture):
            return Detection(self.model.labels[k], p, t_ms)
        return None
