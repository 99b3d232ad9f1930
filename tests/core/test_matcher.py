"""The incremental matcher: equal to batch recomputation, theta, ties, latency."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from wristlinkd.core import matcher as matcher_mod
from wristlinkd.core.errors import UsageError
from wristlinkd.core.matcher import (
    Matcher,
    TemplateRecogniser,
    batch_scores,
    decide_trace,
    normalise_templates,
)
from wristlinkd.core.signals import Euler, Signal, SignalFrame
from wristlinkd.core.templates import TemplateSet

FLOOR = np.full(3, 1e-3)


def _stream_scores(m: Matcher, x: np.ndarray) -> np.ndarray:
    out = np.full((len(x), m.scores.shape[0]), np.nan)
    for k, row in enumerate(x):
        m.push(row)
        if m.ready:
            out[k] = m.scores
    return out


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    g=st.integers(1, 4),
    s=st.integers(1, 3),
    n=st.integers(2, 12),
    t=st.integers(1, 80),
    offset=st.floats(-1e3, 1e3),
)
def test_incremental_equals_batch_recomputation(
    seed: int, g: int, s: int, n: int, t: int, offset: float
) -> None:
    """Every window's scores equal a straightforward recomputation."""
    rng = np.random.default_rng(seed)
    templates = rng.normal(size=(g, s, n))
    sstar = rng.random((g, s)) < 0.7
    x = offset + rng.normal(size=(t, s)) * rng.choice([1e-4, 1.0, 10.0], size=s)
    if t > 5:
        x[2:5] = x[2]  # a constant stretch
    floor = np.full(s, 1e-3)
    m = Matcher(templates, sstar, theta=2.0, latency_samples=0, std_floor=floor)
    np.testing.assert_allclose(
        _stream_scores(m, x), batch_scores(x, templates, sstar, floor), atol=1e-7
    )


def test_long_stream_refresh_keeps_it_exact(monkeypatch: pytest.MonkeyPatch) -> None:
    """Past the periodic refresh of the running sums the scores still agree."""
    monkeypatch.setattr(matcher_mod, "_REFRESH", 16)
    rng = np.random.default_rng(1)
    templates = rng.normal(size=(2, 3, 8))
    sstar = np.ones((2, 3), dtype=bool)
    x = 500.0 + np.cumsum(rng.normal(size=(200, 3)), axis=0)
    m = Matcher(templates, sstar, 2.0, 0, FLOOR)
    np.testing.assert_allclose(
        _stream_scores(m, x), batch_scores(x, templates, sstar, FLOOR), atol=1e-8
    )


def _pattern(n: int) -> np.ndarray:
    return np.sin(np.linspace(0, 2 * math.pi, n))[None, :]


def test_theta_is_inclusive_and_ties_go_to_the_first_gesture() -> None:
    """A perfect match scores 1 >= theta 1; two equal gestures: the first wins."""
    p = _pattern(10)
    templates = np.stack([p, p])  # (2, 1, 10), identical
    m = Matcher(templates, np.ones((2, 1), bool), 1.0 - 1e-12, 50, np.full(1, 1e-6))
    hits = [m.push(np.array([v])) for v in p[0]]
    assert hits[:-1] == [-1] * 9
    assert hits[-1] == 0
    assert m.scores[0] == pytest.approx(1.0)


def test_below_theta_nothing_is_recognised() -> None:
    """Scores under theta give no detection."""
    p = _pattern(10)
    m = Matcher(p[None], np.ones((1, 1), bool), 0.9, 5, np.full(1, 1e-6))
    for v in -p[0]:  # anti-correlated
        assert m.push(np.array([v])) == -1
    assert m.scores[0] == pytest.approx(-1.0)


def test_latency_window_skips_one_second_of_samples() -> None:
    """After a detection the next `latency` samples are not analysed."""
    p = _pattern(10)[0]
    m = Matcher(p[None, None], np.ones((1, 1), bool), 0.99, 12, np.full(1, 1e-6))
    stream = np.concatenate([p] * 5)
    hits = [k for k, v in enumerate(stream) if m.push(np.array([v])) == 0]
    # Copies end at 9, 19, 29, 39, 49; after a detection 12 samples are
    # quiet, so the ones ending at 19 and 39 are not analysed.
    assert hits == [9, 29, 49]
    trace = batch_scores(
        stream[:, None], p[None, None], np.ones((1, 1), bool), np.full(1, 1e-6)
    )
    assert [k for k, _ in decide_trace(trace, 0.99, 12)] == hits


def test_decide_trace_uses_the_best_gesture_and_skips_nan() -> None:
    """decide_trace picks the top gesture per sample and ignores unfilled rows."""
    scores = np.array([[np.nan, np.nan], [0.2, 0.8], [0.9, 0.9], [0.1, 0.95]])
    assert decide_trace(scores, 0.75, 0) == [(1, 1), (2, 0), (3, 1)]
    assert decide_trace(scores, 0.75, 1) == [(1, 1), (3, 1)]


def test_unavailable_signals_leave_s_star() -> None:
    """A gesture whose S* is only unavailable signals scores 0."""
    rng = np.random.default_rng(2)
    templates = rng.normal(size=(2, 2, 6))
    sstar = np.array([[True, False], [True, True]])
    m = Matcher(templates, sstar, 2.0, 0, np.full(2, 1e-6))
    m.set_available(np.array([False, True]))
    x = rng.normal(size=(20, 2))
    got = _stream_scores(m, x)
    assert np.all(got[5:, 0] == 0.0)
    ref = batch_scores(x, templates, sstar, np.full(2, 1e-6), np.array([False, True]))
    np.testing.assert_allclose(got, ref, atol=1e-9)
    assert m.rho.shape == (2, 2)
    with pytest.raises(UsageError):
        m.set_available(np.ones(3, dtype=bool))


def test_flat_templates_normalise_to_zero() -> None:
    """A template without variance correlates with nothing."""
    t = normalise_templates(np.array([[[1.0, 1.0, 1.0], [0.0, 1.0, 2.0]]]))
    assert np.all(t[0, 0] == 0.0)
    assert np.sum(t[0, 1] ** 2) == pytest.approx(1.0)


@pytest.mark.parametrize(
    ("shape", "sstar", "latency", "theta"),
    [
        ((2, 3), (2, 3), 0, 0.5),
        ((1, 1, 1), (1, 1), 0, 0.5),
        ((1, 1, 4), (2, 1), 0, 0.5),
        ((1, 1, 4), (1, 1), -1, 0.5),
        ((1, 1, 4), (1, 1), 0, math.nan),
    ],
)
def test_matcher_refuses_bad_arguments(
    shape: tuple[int, ...], sstar: tuple[int, ...], latency: int, theta: float
) -> None:
    """Inconsistent shapes, negative latency or a NaN theta are usage errors."""
    s = shape[1] if len(shape) > 1 else 1
    with pytest.raises(UsageError):
        Matcher(np.zeros(shape), np.ones(sstar, bool), theta, latency, np.ones(s))


def test_batch_scores_short_segment_is_all_nan() -> None:
    """A segment shorter than N has no full window."""
    assert np.isnan(
        batch_scores(
            np.zeros((3, 1)), np.zeros((1, 1, 5)), np.ones((1, 1), bool), np.ones(1)
        )
    ).all()


def _template_set(
    theta: float = 0.9, signals: tuple[Signal, ...] = (Signal.ROLL, Signal.GX)
) -> TemplateSet:
    n = 10
    p = np.sin(np.linspace(0, 2 * math.pi, n))
    templates = np.stack([np.stack([p] * len(signals)), np.stack([-p] * len(signals))])
    return TemplateSet(
        method="paper",
        rate_hz=50.0,
        theta=theta,
        latency_s=0.2,
        signals=signals,
        labels=("up", "down"),
        templates=templates,
        sstar=np.ones((2, len(signals)), bool),
        epochs=np.array([1, 1]),
        kept=np.ones((2, len(signals)), dtype=np.int64),
    )


def _frame(t_ms: float, v: float, gyro: bool = True) -> SignalFrame:
    return SignalFrame(
        watch_time_ms=t_ms,
        orientation=Euler(v, 0.0, 0.0),
        acc_m_s2=(0.0, 0.0, 9.8),
        lin_m_s2=(0.0, 0.0, 0.0),
        gyro_rad_s=(v, 0.0, 0.0) if gyro else None,
    )


def test_recogniser_detects_on_frames_and_reports_scores() -> None:
    """Frames at the template rate matching 'up' give one 'up' detection."""
    ts = _template_set()
    rec = TemplateRecogniser(ts)
    assert rec.labels == ("up", "down")
    assert rec.threshold == 0.9
    p = np.sin(np.linspace(0, 2 * math.pi, 10))
    dets = [rec.push(_frame(20.0 * k, v)) for k, v in enumerate(p)]
    assert [d.label for d in dets if d is not None] == ["up"]
    last = dets[-1]
    assert last is not None
    assert last.watch_time_ms == 180.0
    assert last.score == pytest.approx(1.0)
    assert rec.scores()["down"] == pytest.approx(-1.0)


def test_recogniser_without_gyro_uses_the_rest_of_s_star() -> None:
    """Frames without gyroscope drop gx from S* and still match on roll."""
    rec = TemplateRecogniser(_template_set())
    p = np.sin(np.linspace(0, 2 * math.pi, 10))
    dets = [rec.push(_frame(20.0 * k, v, gyro=False)) for k, v in enumerate(p)]
    assert [d.label for d in dets if d is not None] == ["up"]


def test_recogniser_resets_on_gaps_and_counts_bad_frames() -> None:
    """A gap restarts the window; a non-finite frame is dropped and counted."""
    rec = TemplateRecogniser(_template_set())
    p = np.sin(np.linspace(0, 2 * math.pi, 10))
    for k, v in enumerate(p[:5]):
        rec.push(_frame(20.0 * k, v))
    assert rec.push(_frame(100.0, math.nan)) is None
    assert rec.bad_samples == 1
    # After a 1 s gap the first five samples are forgotten: no detection.
    dets = [rec.push(_frame(1100.0 + 20.0 * k, v)) for k, v in enumerate(p[5:])]
    assert all(d is None for d in dets)
    rec.reset()
    dets = [rec.push(_frame(5000.0 + 20.0 * k, v)) for k, v in enumerate(p)]
    assert dets[-1] is not None


def test_recogniser_upsampling_reports_the_first_detection() -> None:
    """One slow frame completing several grid samples yields one detection."""
    rec = TemplateRecogniser(_template_set(theta=0.5))
    p = np.sin(np.linspace(0, 2 * math.pi, 10))
    for k, v in enumerate(p[:9]):
        rec.push(_frame(20.0 * k, v))
    d = rec.push(_frame(20.0 * 9 + 200.0, p[9]))
    assert d is not None


def test_a_template_set_on_every_signal_scores_as_its_subset() -> None:
    """With all twelve signals (the resampler's rows taken as they are) and
    S* on roll and gx, the scores equal the roll + gx set's."""
    p = np.sin(np.linspace(0, 2 * math.pi, 10))
    every = _template_set(signals=tuple(Signal))
    sstar = np.zeros_like(every.sstar)
    sstar[:, [tuple(Signal).index(Signal.ROLL), tuple(Signal).index(Signal.GX)]] = True
    full = TemplateRecogniser(dataclasses.replace(every, sstar=sstar))
    subset = TemplateRecogniser(_template_set())
    for k, v in enumerate(p):
        a, b = full.push(_frame(20.0 * k, v)), subset.push(_frame(20.0 * k, v))
        assert (a is None) == (b is None)
    assert a is not None
    assert a.label == "up"
    assert full.scores() == pytest.approx(subset.scores())
