"""Resampling irregular streams onto the matcher's grid."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from wristlinkd.core.errors import UsageError
from wristlinkd.core.recording import COLUMNS, Recording
from wristlinkd.core.resample import Resampler, resample, signal_matrix


def _feed(
    r: Resampler, t: list[float], x: np.ndarray
) -> list[tuple[float, np.ndarray, bool]]:
    out = []
    for ti, xi in zip(t, x, strict=True):
        n = r.push(ti, xi)
        for k in range(n):
            out.append((float(r.t_out[k]), r.out[k].copy(), r.restarted and k == 0))
    return out


def test_grid_is_linear_interpolation_on_timestamps() -> None:
    """Samples at 0 and 30 ms give grid samples at 0 and 20 ms, interpolated."""
    r = Resampler(50.0, width=2, angle_columns=())
    assert r.push(0.0, np.array([0.0, 10.0])) == 1
    first = r.restarted
    assert r.push(30.0, np.array([3.0, 40.0])) == 1
    assert (first, r.restarted) == (True, False)
    assert r.t_out[0] == pytest.approx(20.0)
    np.testing.assert_allclose(r.out[0], [2.0, 30.0])
    # 30 -> 65 ms crosses the 40 and 60 ms grid points.
    assert r.push(65.0, np.array([6.5, 40.0])) == 2
    np.testing.assert_allclose(r.t_out[:2], [40.0, 60.0])
    np.testing.assert_allclose(r.out[:2, 0], [4.0, 6.0])


def test_low_rate_input_is_upsampled() -> None:
    """A 10 Hz input yields five 50 Hz grid samples per input sample."""
    r = Resampler(50.0, width=1, angle_columns=())
    r.push(0.0, np.array([0.0]))
    assert r.push(100.0, np.array([1.0])) == 5
    np.testing.assert_allclose(r.out[:5, 0], [0.2, 0.4, 0.6, 0.8, 1.0])


def test_gap_restarts_the_grid() -> None:
    """A step longer than max_gap_ms restarts at the new sample."""
    r = Resampler(50.0, max_gap_ms=100.0, width=1, angle_columns=())
    r.push(0.0, np.array([0.0]))
    assert r.push(500.0, np.array([5.0])) == 1
    assert r.restarted
    assert r.gaps == 1
    assert r.t_out[0] == 500.0
    assert r.out[0, 0] == 5.0


def test_stale_and_non_finite_times_are_dropped() -> None:
    """A time that does not advance, or is not finite, is dropped and counted."""
    r = Resampler(50.0, width=1, angle_columns=())
    r.push(100.0, np.array([1.0]))
    assert r.push(100.0, np.array([2.0])) == 0
    assert r.push(50.0, np.array([2.0])) == 0
    assert r.push(math.nan, np.array([2.0])) == 0
    assert r.dropped == 3


def test_clock_jumping_back_restarts_the_grid() -> None:
    """A watch clock that jumps back by more than a gap restarts, never goes deaf."""
    r = Resampler(50.0, max_gap_ms=100.0, width=1, angle_columns=())
    r.push(3_600_000.0, np.array([1.0]))
    assert r.push(3_599_950.0, np.array([1.5])) == 0  # a late sample: dropped
    assert r.push(20.0, np.array([2.0])) == 1  # the clock was reset: start over
    assert r.restarted
    assert r.gaps == 1
    assert r.push(40.0, np.array([3.0])) == 1
    assert r.t_out[0] == 40.0
    assert r.dropped == 1


def test_reset_starts_over() -> None:
    """After reset the next sample starts a new segment."""
    r = Resampler(50.0, width=1, angle_columns=())
    r.push(100.0, np.array([1.0]))
    r.reset()
    assert r.push(10.0, np.array([7.0])) == 1
    assert r.restarted


def test_angles_are_unwrapped_across_the_seam() -> None:
    """Yaw crossing +pi comes out continuous, interpolated the short way."""
    r = Resampler(50.0, width=1, angle_columns=(0,))
    r.push(0.0, np.array([math.pi - 0.1]))
    r.push(20.0, np.array([-math.pi + 0.1]))
    assert r.out[0, 0] == pytest.approx(math.pi + 0.1)
    r.push(30.0, np.array([-math.pi + 0.3]))
    r.push(40.0, np.array([-math.pi + 0.5]))
    assert r.out[0, 0] == pytest.approx(math.pi + 0.5)


@pytest.mark.parametrize(
    ("rate", "gap", "width", "angles"),
    [
        (0.5, 250.0, 1, ()),
        (50.0, 5.0, 1, ()),
        (50.0, 250.0, 1, (3,)),
        (math.nan, 250.0, 1, ()),
    ],
)
def test_bad_settings_are_usage_errors(
    rate: float, gap: float, width: int, angles: tuple[int, ...]
) -> None:
    """Rates outside [1, 1000] Hz, tiny gap limits and bad columns are refused."""
    with pytest.raises(UsageError):
        Resampler(rate, gap, width, angles)


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    n=st.integers(1, 120),
    rate=st.sampled_from([25.0, 50.0, 100.0]),
)
def test_batch_resample_equals_streaming(seed: int, n: int, rate: float) -> None:
    """resample() gives exactly the segments the streaming resampler emits."""
    rng = np.random.default_rng(seed)
    steps = rng.choice(
        [0.0, 3.0, 9.0, 21.0, 400.0], size=n, p=[0.05, 0.3, 0.4, 0.2, 0.05]
    )
    t = np.cumsum(steps) + 1000.0
    x = rng.normal(size=(n, 3))
    x[:, 0] = np.angle(np.exp(1j * np.cumsum(rng.normal(0, 1.5, n))))  # wrapped angle
    r = Resampler(rate, 250.0, width=3, angle_columns=(0,))
    streamed = _feed(r, list(t), x)
    segs = resample(t, x, rate, 250.0, angle_columns=(0,))
    flat = [
        (float(ti), xi, k == 0)
        for s in segs
        for k, (ti, xi) in enumerate(zip(s.t_ms, s.x, strict=True))
    ]
    assert len(flat) == len(streamed)
    for (ta, xa, ra), (tb, xb, rb) in zip(flat, streamed, strict=True):
        assert ta == tb
        assert ra == rb
        np.testing.assert_allclose(xa, xb, atol=1e-9)


def test_resample_edge_cases() -> None:
    """Empty and single-sample input, NaN angles, and bad shapes."""
    assert resample(np.zeros(0), np.zeros((0, 2)), angle_columns=()) == []
    segs = resample(np.array([5.0]), np.array([[1.0, 2.0]]), angle_columns=())
    assert len(segs) == 1
    assert len(segs[0]) == 1
    np.testing.assert_allclose(segs[0].x, [[1.0, 2.0]])
    segs = resample(
        np.array([0.0, 20.0, math.nan]),
        np.array([[math.nan], [math.nan], [1.0]]),
        angle_columns=(0,),
    )
    assert len(segs[0]) == 2
    assert np.isnan(segs[0].x).all()
    with pytest.raises(UsageError):
        resample(np.zeros(3), np.zeros((2, 2)))


def test_signal_matrix_orders_signals() -> None:
    """signal_matrix returns the twelve signals in Signal order."""
    row = np.arange(len(COLUMNS), dtype=float)
    rec = Recording(meta={}, data=row[None, :])
    t, x = signal_matrix(rec)
    assert t.tolist() == [0.0]
    names = [
        "roll",
        "pitch",
        "yaw",
        "ax",
        "ay",
        "az",
        "lx",
        "ly",
        "lz",
        "gx",
        "gy",
        "gz",
    ]
    assert x[0].tolist() == [float(COLUMNS.index(n)) for n in names]
