"""The spotter: incremental equals batch, decisions, fixed cost, the model file."""

from __future__ import annotations

import base64
import itertools
import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from tests.core.spotter_gestures import LABELS, frames, idle, session
from wristlinkd.core.errors import ModelError, UsageError
from wristlinkd.core.recogniser import Recogniser
from wristlinkd.core.signals import Euler, SignalFrame
from wristlinkd.core.spotter import (
    SIGNALS,
    Network,
    Spotter,
    SpotterModel,
    batch_probabilities,
    decide,
    member_probabilities,
    resampled_signals,
    tilt_signals,
    window_features,
)
from wristlinkd.learning.spotter_training import (
    SpotterSettings,
    recording_arrays,
    train_spotter,
)

F = len(SIGNALS)

ROOT = Path(__file__).resolve().parents[2]


def _random_model(
    rng: np.random.Generator,
    bins: int,
    bin_samples: int,
    hidden: tuple[int, ...],
    *,
    threshold: float = 0.5,
    consecutive: int = 1,
    refractory_s: float = 1.0,
    posture_max: float = 0.85,
    max_gap_ms: float = 500.0,
    members: int = 2,
) -> SpotterModel:
    labels = ("a", "b", "c")
    sizes = [bins * F, *hidden, len(labels) + 1]

    def network() -> Network:
        ws = tuple(
            rng.normal(0, 1 / math.sqrt(a), (a, b))
            for a, b in itertools.pairwise(sizes)
        )
        return Network(ws, tuple(rng.normal(0, 0.1, b) for b in sizes[1:]))

    return SpotterModel(
        labels=labels,
        rate_hz=50.0,
        bins=bins,
        bin_samples=bin_samples,
        members=tuple(network() for _ in range(members)),
        threshold=threshold,
        consecutive=consecutive,
        refractory_s=refractory_s,
        posture_max=posture_max,
        max_gap_ms=max_gap_ms,
    )


def _frame(t: float, acc: np.ndarray, lin: np.ndarray, gyro: np.ndarray) -> SignalFrame:
    return SignalFrame(
        watch_time_ms=t,
        orientation=Euler(0.0, 0.0, 0.0),
        acc_m_s2=(float(acc[0]), float(acc[1]), float(acc[2])),
        lin_m_s2=(float(lin[0]), float(lin[1]), float(lin[2])),
        gyro_rad_s=(float(gyro[0]), float(gyro[1]), float(gyro[2])),
    )


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    bins=st.integers(1, 6),
    bin_samples=st.integers(1, 4),
    n=st.integers(1, 160),
    width=st.integers(1, 12),
    members=st.integers(1, 3),
)
def test_incremental_equals_batch_recomputation(
    seed: int, bins: int, bin_samples: int, n: int, width: int, members: int
) -> None:
    """Every evaluation of the stream equals the batch recomputation."""
    rng = np.random.default_rng(seed)
    model = _random_model(
        rng, bins, bin_samples, (width,), max_gap_ms=300.0, members=members
    )
    # Steps below the 20 ms model period (one evaluation per push at most),
    # with repeats, steps back and gaps that restart the stream.
    dt = rng.choice(
        [0.0, -3.0, 4.0, 9.5, 13.0, 19.9, 400.0],
        n,
        p=[0.03, 0.02, 0.3, 0.3, 0.2, 0.13, 0.02],
    )
    t = 1000.0 + np.cumsum(dt)
    acc = rng.normal(0, 3, (n, 3)) + np.array([0.0, 0.0, 9.8])
    lin = rng.normal(0, 1, (n, 3))
    free_fall = rng.random(n) < 0.05
    lin[free_fall] = acc[free_fall]  # no gravity at all: the fallback "up"
    gyro = rng.normal(0, 2, (n, 3))
    sp = Spotter(model)
    seen: list[tuple[float, list[float]]] = []
    evals = 0
    for i in range(n):
        sp.push(_frame(float(t[i]), acc[i], lin[i], gyro[i]))
        if sp.evaluations == evals + 1:
            seen.append((sp.last_evaluation_ms, list(sp.scores().values())))
        evals = sp.evaluations
    batch = batch_probabilities(model, t, acc, lin, gyro)
    times = np.concatenate([b[0] for b in batch])
    probs = np.concatenate([b[1] for b in batch])
    assert sp.evaluations == len(times)
    index = {round(float(x), 6): k for k, x in enumerate(times)}
    for when, p in seen:
        np.testing.assert_allclose(p, probs[index[round(when, 6)], :-1], atol=1e-9)


@pytest.fixture(scope="module")
def trained() -> SpotterModel:
    """A small spotter trained on generated gestures and idle arm."""
    rng = np.random.default_rng(7)
    gestures = [session(rng, list(rng.permutation(LABELS))) for _ in range(16)]
    negatives = [idle(rng, 30.0) for _ in range(3)]
    st_ = SpotterSettings(
        hidden=(48,),
        epochs=12,
        copies=2,
        negative_copies=1,
        threshold=0.8,
        tail_fraction=0.3,
    )
    return SpotterModel.from_bytes(train_spotter(gestures, negatives, rng, st_).model)


def test_spotter_is_a_recogniser(trained: SpotterModel) -> None:
    """The spotter satisfies the Recogniser protocol and reports its labels."""
    sp: Recogniser = Spotter(trained)
    assert sp.labels == LABELS
    assert sp.threshold == pytest.approx(0.8)
    assert set(sp.scores()) == set(LABELS)
    assert all(v == 0.0 for v in sp.scores().values())


def test_spots_generated_gestures_of_new_sessions(trained: SpotterModel) -> None:
    """Held-out generated sessions: most gestures found, right label, few extras."""
    rng = np.random.default_rng(99)
    hits = total = extra = 0
    for _ in range(6):
        rec = session(rng, list(rng.permutation(LABELS)))
        sp = Spotter(trained)
        dets = [d for f in frames(rec) if (d := sp.push(f)) is not None]
        for ev in rec.events:
            mine = [
                d for d in dets if ev.start_ms <= d.watch_time_ms <= ev.end_ms + 500
            ]
            hits += bool(mine) and mine[0].label == ev.label
        total += len(rec.events)
        extra += max(0, len(dets) - len(rec.events))
    assert hits / total >= 0.8
    assert extra <= 3


def test_null_class_is_silent_on_idle_and_noise(trained: SpotterModel) -> None:
    """Five minutes of a still arm, and of sensor noise, give no detection."""
    rng = np.random.default_rng(3)
    sp = Spotter(trained)
    assert not [f for f in frames(idle(rng, 300.0)) if sp.push(f) is not None]
    sp.reset()
    n = 50 * 300
    t = np.arange(n) * 20.0
    acc = np.array([0.0, 0.0, 9.81]) + rng.normal(0, 0.05, (n, 3))
    lin = rng.normal(0, 0.05, (n, 3))
    gyro = rng.normal(0, 0.02, (n, 3))
    assert not [
        i
        for i in range(n)
        if sp.push(_frame(t[i], acc[i], lin[i], gyro[i])) is not None
    ]


def test_detections_equal_the_batch_decisions(trained: SpotterModel) -> None:
    """Pushing frames detects exactly what the batch twin decides."""
    rng = np.random.default_rng(11)
    rec = session(rng, list(LABELS) * 2)
    sp = Spotter(trained)
    online = [d for f in frames(rec) if (d := sp.push(f)) is not None]
    t, acc, lin, gyro = recording_arrays(rec)
    ((times, probs, posture),) = batch_probabilities(trained, t, acc, lin, gyro)
    batch = decide(trained, times, probs, posture)
    assert len(online) >= 4
    assert [d.label for d in online] == [trained.labels[k] for _, k, _ in batch]
    assert [d.watch_time_ms for d in online] == pytest.approx([b[0] for b in batch])
    assert [d.score for d in online] == pytest.approx([b[2] for b in batch])


#: Measures the spotter's allocations in a fresh interpreter: tracemalloc
#: sees every thread, and by the time this test runs the suite has left
#: threads behind (MAVSDK's core, executors) that allocate on their own.
_ALLOCATION_PROBE = """
import sys, tracemalloc
import numpy as np
from tests.core.spotter_gestures import frames, idle
from wristlinkd.core.spotter import Spotter, SpotterModel
model = SpotterModel.from_bytes(open(sys.argv[1], "rb").read())
fr = frames(idle(np.random.default_rng(5), 60.0))
warm = Spotter(model)  # warm the interpreter's own caches (numpy dispatch...)
for f in fr:
    warm.push(f)
sp = Spotter(model)
first, rest = fr[:500], fr[500:]
tracemalloc.start()
for f in first:
    sp.push(f)
base, _ = tracemalloc.get_traced_memory()
tracemalloc.reset_peak()
for f in rest:
    sp.push(f)
now, peak = tracemalloc.get_traced_memory()
print(sp.evaluations, now - base, peak - base)
"""


def test_no_allocation_per_sample(trained: SpotterModel, tmp_path: Path) -> None:
    """After warm-up, pushing frames allocates no array and nothing that grows."""
    model = tmp_path / "model.json"
    model.write_bytes(trained.to_bytes())
    out = subprocess.run(
        [sys.executable, "-c", _ALLOCATION_PROBE, str(model)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
    ).stdout
    evaluations, grown, peak = map(int, out.split())
    assert evaluations > 500
    # A few scalars are replaced (counters past the small-int cache, the
    # last time): under 1 KiB. A leak of one 32-byte object per sample over
    # these 2,500 samples would be 80 KB.
    assert grown < 1024
    # Less than the data of the smallest array an evaluation could need
    # (the 48-wide hidden layer, float64).
    assert peak < 48 * 8


def test_frames_without_gyro_or_finite_values_or_order_are_counted() -> None:
    """Unusable frames are counted and skipped; a gap restarts the stream."""
    rng = np.random.default_rng(1)
    sp = Spotter(_random_model(rng, 2, 2, (4,), max_gap_ms=100.0))
    z = np.zeros(3)
    g = np.array([0.0, 0.0, 9.8])
    no_gyro = SignalFrame(0.0, Euler(0, 0, 0), (0.0, 0.0, 9.8), (0.0, 0.0, 0.0))
    assert sp.push(no_gyro) is None
    assert sp.frames_without_gyro == 1
    assert sp.push(_frame(math.nan, g, z, z)) is None
    sp.push(_frame(10.0, g, z, z))
    assert sp.push(_frame(10.0, g, z, z)) is None
    assert sp.frames_rejected == 2
    sp.push(_frame(300.0, g, z, z))
    assert sp.gaps == 1
    assert sp.evaluations == 0  # each stream is only one sample long


def test_decide_threshold_posture_consecutive_and_refractory() -> None:
    """The decision: above threshold, arm not hanging, N in a row, then quiet."""
    rng = np.random.default_rng(2)
    m = _random_model(
        rng, 1, 1, (2,), threshold=0.6, consecutive=2, refractory_s=0.5,
        posture_max=0.8,
    )  # fmt: skip
    t = np.arange(12, dtype=np.float64) * 100.0
    p = np.zeros((12, 4))
    label = [0, 0, 0, 0, 0, 0, 0, 1, 2, 1, 1, 1]
    best = [0.9, 0.9, 0.9, 0.9, 0.9, 0.9, 0.5, 0.9, 0.9, 0.9, 0.9, 0.9]
    p[np.arange(12), label] = best
    p[:, 3] = 1 - p.sum(axis=1)
    posture = np.zeros(12)
    posture[0] = 0.95
    # 0: the arm hangs; 1, 2: two in a row -> a detection at 200 ms; quiet
    # until 700 ms; 6 is below threshold; 7 (b), 8 (c) differ; 9, 10 (b, b)
    # -> a detection at 1000 ms; 11 is in its refractory window.
    found = decide(m, t, p, posture)
    assert [(tt, k) for tt, k, _ in found] == [(200.0, 0), (1000.0, 1)]
    assert [s for _, _, s in found] == pytest.approx([0.9, 0.9])


def test_the_same_label_re_arms_only_after_it_stops_winning() -> None:
    """One long motion is one detection; a pause, a dip or another label re-arms."""
    rng = np.random.default_rng(2)
    m = _random_model(rng, 1, 1, (2,), threshold=0.6, refractory_s=0.5)
    t = np.arange(16, dtype=np.float64) * 100.0  # 0 ... 1500 ms

    def detections(**at: tuple[int, float]) -> list[tuple[float, int]]:
        """Label 0 wins at 0.9 every 100 ms, except ``at[ms] = (label, p)``."""
        p = np.zeros((16, 4))
        p[:, 0] = 0.9
        for when, (k, v) in at.items():
            i = int(when[1:]) // 100
            p[i] = 0.0
            p[i, k] = v
        p[:, 3] += 1 - p.sum(axis=1)
        return [(tt, k) for tt, k, _ in decide(m, t, p, np.zeros(16))]

    # Without the latch: 0, 600 and 1200 ms (the refractory window is 0.5 s).
    assert detections() == [(0.0, 0)]
    assert detections(t900=(3, 0.9)) == [(0.0, 0), (1000.0, 0)]  # null wins
    assert detections(t700=(0, 0.5)) == [(0.0, 0), (800.0, 0)]  # below theta
    # Another label wins (after the refractory): detected, and label 0 is
    # free again once 900's refractory window is over.
    assert detections(t900=(1, 0.9)) == [(0.0, 0), (900.0, 1), (1500.0, 0)]


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31))
def test_tilt_signals_vertical_parts_ignore_how_the_watch_is_worn(seed: int) -> None:
    """The vertical rate and acceleration, and the horizontal magnitudes, are
    the same however the watch is rotated on the arm."""
    rng = np.random.default_rng(seed)
    n = 20
    up = rng.normal(size=(n, 3))
    up = 9.8 * up / np.linalg.norm(up, axis=1, keepdims=True)
    lin = rng.normal(size=(n, 3))
    gyro = rng.normal(size=(n, 3))
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.linalg.det(q))
    a = tilt_signals(up + lin, lin, gyro)
    b = tilt_signals((up + lin) @ q.T, lin @ q.T, gyro @ q.T)
    ok = (a[:, 8] > -0.99) & (b[:, 8] > -0.99)  # away from upside down
    for lo in (0, 3):
        np.testing.assert_allclose(a[ok, lo + 2], b[ok, lo + 2], atol=1e-9)
        np.testing.assert_allclose(
            np.linalg.norm(a[ok, lo : lo + 2], axis=1),
            np.linalg.norm(b[ok, lo : lo + 2], axis=1),
            atol=1e-9,
        )
    np.testing.assert_allclose(a[ok, 5], np.sum(gyro * up, axis=1)[ok] / 9.8, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(a[:, 6:9], axis=1), 1.0)


def test_no_usable_sample_gives_no_stream() -> None:
    """Times that are all NaN (or none at all) make no stream to score."""
    rng = np.random.default_rng(0)
    m = _random_model(rng, 2, 2, (4,))
    z = np.zeros((3, 3))
    assert batch_probabilities(m, np.full(3, np.nan), z, z, z) == []
    assert batch_probabilities(m, np.zeros(0), z[:0], z[:0], z[:0]) == []


def test_window_features_of_a_short_stream_are_empty() -> None:
    """A stream shorter than one bin has no evaluation."""
    ev, x = window_features(np.zeros((3, F)), bins=4, bin_samples=5)
    assert len(ev) == 0
    assert x.shape == (0, 4 * F)


def test_model_round_trip(trained: SpotterModel) -> None:
    """A model file reads back to the same model, and writes the same bytes."""
    data = trained.to_bytes()
    back = SpotterModel.from_bytes(data)
    assert back.to_bytes() == data
    assert back.labels == trained.labels
    assert back.window_s == pytest.approx(2.4)
    assert len(back.members) == len(trained.members) == 3
    for m, n in zip(back.members, trained.members, strict=True):
        for a, b in zip(m.weights + m.biases, n.weights + n.biases, strict=True):
            np.testing.assert_array_equal(a, b)
    doc = json.loads(data)
    assert (doc["format"], doc["version"], doc["method"]) == (
        "wristlinkd-model", 2, "spotter",
    )  # fmt: skip
    assert doc["training"]["gesture_recordings"] == 16


def _doc(model: SpotterModel) -> dict[str, Any]:
    out: dict[str, Any] = json.loads(model.to_bytes())
    return out


def _layer0(d: dict[str, Any]) -> dict[str, Any]:
    layer: dict[str, Any] = d["members"][0]["layers"][0]
    return layer


def test_version_1_files_load_as_an_ensemble_of_one() -> None:
    """A version 1 file (one network, ``layers`` at the top) still loads."""
    rng = np.random.default_rng(3)
    model = _random_model(rng, 2, 2, (4,), members=1)
    d = _doc(model)
    d["version"] = 1
    d["layers"] = d.pop("members")[0]["layers"]
    back = SpotterModel.from_bytes(json.dumps(d).encode())
    assert back.to_bytes() == model.to_bytes()
    d["layers"] = []
    with pytest.raises(ModelError, match="'layers'"):
        SpotterModel.from_bytes(json.dumps(d).encode())


def test_the_ensemble_averages_its_members_probabilities() -> None:
    """The window's probabilities are the mean of the members' softmax."""
    rng = np.random.default_rng(4)
    model = _random_model(rng, 3, 2, (5, 4), members=3)
    n = 300
    t = 20.0 * np.arange(n, dtype=np.float64)
    acc = rng.normal(0, 3, (n, 3)) + np.array([0.0, 0.0, 9.8])
    lin, gyro = rng.normal(0, 1, (n, 3)), rng.normal(0, 2, (n, 3))
    (_, ch), *_ = resampled_signals(model, t, acc, lin, gyro)
    _, x = window_features(ch, model.bins, model.bin_samples)
    (_, probs, _), *_ = batch_probabilities(model, t, acc, lin, gyro)
    each = [member_probabilities(n, x) for n in model.members]
    np.testing.assert_allclose(probs, np.mean(each, axis=0), rtol=1e-12)
    assert not np.allclose(each[0], each[1])
    alone = replace(model, members=model.members[:1])
    (_, first, _), *_ = batch_probabilities(alone, t, acc, lin, gyro)
    np.testing.assert_allclose(first, each[0], rtol=1e-12)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d.update(format="x"), "not a spotter model"),
        (lambda d: d.update(version=3), "version"),
        (lambda d: d.update(version=True), "version"),
        (lambda d: d.update(labels="up"), "labels"),
        (lambda d: d.update(labels=["a", "a", "c"]), "distinct"),
        (lambda d: d.update(signals=["gx"]), "signals"),
        (lambda d: d.update(members=[]), "'members'"),
        (lambda d: d.update(members=[3]), "'member 0 layers'"),
        (lambda d: d["members"][1].update(layers=[]), "'member 1 layers'"),
        (lambda d: d["members"][0].update(layers=[3]), "member 0 layer 0 is not"),
        (lambda d: _layer0(d).update(bias=3), "not an array"),
        (lambda d: _layer0(d)["bias"].update(dtype="<f8"), "dtype"),
        (lambda d: _layer0(d)["bias"].update(data="@@"), "base64"),
        (lambda d: _layer0(d)["bias"].update(shape=[7]), "do not fill"),
        (lambda d: _layer0(d)["bias"].update(shape=[1, 4]), "member 0 layer 0"),
        (lambda d: d["members"][1]["layers"].pop(0), "member 1 layer 0"),
        (lambda d: d.update(training=[]), "training"),
        (lambda d: d.update(threshold="high"), "must be a number"),
        (lambda d: d.update(threshold=1.5), "outside"),
        (lambda d: d.update(bins=2.5), "integer"),
        (lambda d: d.update(bins=3), "mismatch"),
    ],
)
def test_bad_model_files_are_model_errors(edit: object, message: str) -> None:
    """Each kind of broken model file is a ModelError that says what is wrong."""
    rng = np.random.default_rng(0)
    d = _doc(_random_model(rng, 2, 2, (4,)))
    edit(d)  # type: ignore[operator]
    with pytest.raises(ModelError, match=message):
        SpotterModel.from_bytes(json.dumps(d).encode())


def test_unreadable_model_bytes_are_model_errors() -> None:
    """Not JSON, not an object, not finite, or too large: ModelError."""
    rng = np.random.default_rng(0)
    with pytest.raises(ModelError, match="JSON"):
        SpotterModel.from_bytes(b"\xff{")
    with pytest.raises(ModelError, match="object"):
        SpotterModel.from_bytes(b"[1]")
    with pytest.raises(ModelError, match="larger"):
        SpotterModel.from_bytes(b" " * (16 * 1024 * 1024 + 1))
    d = _doc(_random_model(rng, 2, 2, (4,)))
    nan = np.full(4, np.nan, dtype="<f4").tobytes()
    _layer0(d)["bias"]["data"] = base64.b64encode(nan).decode()
    with pytest.raises(ModelError, match="finite"):
        SpotterModel.from_bytes(json.dumps(d).encode())


@pytest.mark.parametrize(
    "kw",
    [
        {"labels": ()},
        {"labels": ("a", "b")},
        {"threshold": 0.0},
        {"bins": 0},
        {"consecutive": 0},
        {"forearm_axis": 3},
        {"members": ()},
        {"members": (Network((np.zeros((18, 5)),), (np.zeros(5),)),)},
        {"members": (Network((), ()),)},
    ],
)
def test_inconsistent_models_are_usage_errors(kw: dict[str, object]) -> None:
    """Building an inconsistent model in code is our own bug: UsageError."""
    rng = np.random.default_rng(0)
    good = _random_model(rng, 2, 2, (4,))
    fields = {
        "labels": good.labels, "rate_hz": good.rate_hz, "bins": good.bins,
        "bin_samples": good.bin_samples, "members": good.members,
        "threshold": good.threshold,
    }  # fmt: skip
    fields.update(kw)
    with pytest.raises(UsageError):
        SpotterModel(**fields)  # type: ignore[arg-type]
