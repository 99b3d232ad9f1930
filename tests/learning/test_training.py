"""Template building: epochs, lag alignment, alpha, averaging, S*, adaptation."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from wristlinkd.core.errors import DatasetError, UsageError
from wristlinkd.core.recording import COLUMNS, GestureEvent, Recording
from wristlinkd.core.signals import PAPER_SIGNALS, Signal
from wristlinkd.learning.forearm import Person, generate_session
from wristlinkd.learning.training import (
    PAPER,
    EpochSet,
    TrainParams,
    adapt_templates,
    align_to_reference,
    best_lag,
    build_templates,
    collect_epochs,
    epoch_params_for,
    epoch_start,
    motion_energy,
    normalised_xcorr,
)

RNG = np.random.default_rng


def test_xcorr_of_a_delayed_copy_peaks_at_minus_the_delay() -> None:
    """x_i = x_0 delayed by one sample: rho(-1) = 1, rho(0) = -0.5, rho(1) = 0."""
    x0 = np.array([1.0, -1.0, 0.0, 0.0])
    xi = np.array([0.0, 1.0, -1.0, 0.0])
    rho = normalised_xcorr(x0, xi, 1)
    np.testing.assert_allclose(rho, [1.0, -0.5, 0.0])
    lag, best = best_lag(x0, xi, 1)
    assert lag == -1
    assert best == pytest.approx(1.0)


def test_xcorr_removes_the_mean_and_handles_flat_epochs() -> None:
    """rho(0) is the correlation coefficient; a flat epoch gives zeros."""
    x0 = np.array([1.0, 2.0, 4.0, 3.0])
    xi = 10.0 + 2.0 * x0
    assert normalised_xcorr(x0, xi, 2)[2] == pytest.approx(1.0)
    np.testing.assert_array_equal(normalised_xcorr(x0, np.ones(4), 2), np.zeros(5))


def test_best_lag_tie_goes_to_the_smallest_lag() -> None:
    """Equal correlations at every lag (a flat epoch) resolve to -max_lag."""
    x0 = np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0])
    assert best_lag(x0, np.ones(6), 2) == (-2, 0.0)


def test_epoch_start_finds_the_most_energetic_window() -> None:
    """The window inside the event with the largest energy sum is chosen."""
    e = np.zeros(20)
    e[11:14] = [1.0, 5.0, 1.0]
    assert epoch_start(e, 2, 18, 3) == 11
    # An event shorter than N: the window covers it.
    assert epoch_start(e, 12, 13, 5) in range(8, 13)
    assert epoch_start(e, 0, 20, 30) is None
    assert epoch_start(e, 5, 5, 3) is None


def test_motion_energy_uses_gyro_else_linear_acceleration() -> None:
    """Gyro (median removed) when finite, else squared lin."""
    x = np.zeros((4, 12))
    x[:, 9] = [1.0, 1.0, 3.0, 1.0]  # gx, median 1
    np.testing.assert_allclose(motion_energy(x), [0.0, 0.0, 4.0, 0.0])
    x[:, 9:] = np.nan
    x[:, 6] = [0.0, 2.0, 0.0, 0.0]
    np.testing.assert_allclose(motion_energy(x), [0.0, 4.0, 0.0, 0.0])


def _epochs(rows: list[list[float]], lag: int = 0, label: str = "up") -> EpochSet:
    arr = np.array(rows, dtype=float)[:, None, :]  # (M, 1, N + 2 lag)
    return EpochSet(label, arr, tuple("s" for _ in rows))


def test_alpha_filter_keeps_only_well_correlated_epochs() -> None:
    """The reference and a close copy pass alpha = 0.7; an inverted epoch does not."""
    ref = [0.0, 1.0, 2.0, 1.0, 0.0, -1.0]
    close = [0.0, 1.2, 1.9, 1.1, 0.1, -1.0]
    inverted = [-v for v in ref]
    es = _epochs([ref, close, inverted])
    params = TrainParams(n=6, max_lag=0, signals=(Signal.ROLL,))
    ts, report = build_templates({"up": es}, params, RNG(0))
    assert ts.kept[0, 0] == 2
    assert ts.epochs[0] == 3
    np.testing.assert_allclose(
        ts.templates[0, 0], (np.array(ref) + np.array(close)) / 2
    )
    assert report.kept["up"]["roll"] == 2
    assert report.epochs["up"] == 3
    assert "3 epochs" in report.lines[0]


def test_alignment_shifts_epochs_before_averaging() -> None:
    """A delayed epoch is re-read at its best lag, so the average is not smeared."""
    base = [0.0, 0.0, 0.0, 1.0, 3.0, 1.0, 0.0, 0.0, 0.0, 0.0]
    delayed = [0.0, 0.0, 0.0, 0.0, 1.0, 3.0, 1.0, 0.0, 0.0, 0.0]
    # N = 6 with 2 samples of context each side: epochs are samples 2..7.
    es = _epochs([base, delayed], lag=2)
    params = TrainParams(n=6, max_lag=2, signals=(Signal.ROLL,))
    lags, rho = align_to_reference(es.context[0, :, 2:8], es, params)
    assert lags[:, 0].tolist() == [0, -1]
    # SPEC's formula on the zero-padded epochs: below 1 but the maximum.
    expected = normalised_xcorr(np.array(base[2:8]), np.array(delayed[2:8]), 2)
    assert int(np.argmax(expected)) == 1  # index max_lag + l with l = -1
    assert rho[1, 0] == pytest.approx(expected[1])
    shifted = es.at_lag(lags, 2, 6)
    np.testing.assert_array_equal(shifted[0], shifted[1])
    ts, _ = build_templates({"up": es}, params, RNG(0))
    np.testing.assert_allclose(ts.templates[0, 0], base[2:8])


def test_joint_alignment_shares_one_lag_per_epoch() -> None:
    """With joint alignment every signal of an epoch takes the same lag."""
    rng = RNG(3)
    ctx = rng.normal(size=(5, 3, 14))
    es = EpochSet("up", ctx, ("a",) * 5)
    params = TrainParams(n=10, max_lag=2, signals=PAPER_SIGNALS[:3], alignment="joint")
    lags, _ = align_to_reference(ctx[0, :, 2:12], es, params)
    assert np.all(lags == lags[:, :1])


def test_a_signal_with_no_kept_epoch_falls_back_to_the_reference() -> None:
    """If nothing passes alpha (alpha = 0.999 vs noise) the reference stays."""
    rng = RNG(1)
    es = EpochSet("up", rng.normal(size=(4, 1, 6)), ("a",) * 4)
    params = TrainParams(
        n=6, max_lag=0, alpha=0.9999, signals=(Signal.ROLL,), reference="medoid"
    )
    ts, _ = build_templates({"up": es}, params, RNG(0))
    assert ts.kept[0, 0] >= 1  # the reference itself always correlates 1


def _recording(label: str, seed: int, reps: int = 2) -> Recording:
    return generate_session(
        RNG(seed),
        Person(),
        [label] * reps,
        meta={"subject": f"p{seed}", "source": "generated"},
    )


def test_collect_epochs_takes_one_epoch_per_event() -> None:
    """Each labelled event of a recording yields one epoch with context."""
    recs = [_recording("up", 1), _recording("left", 2, reps=3)]
    sets = collect_epochs(recs, PAPER)
    assert sorted(sets) == ["left", "up"]
    assert len(sets["up"]) == 2
    assert len(sets["left"]) == 3
    assert sets["up"].context.shape == (2, 9, 35 + 2 * 34)
    assert sets["left"].subjects == ("p2",) * 3


def test_collect_epochs_skips_what_it_cannot_use() -> None:
    """No events, events outside the data and too-short segments give no epoch."""
    rec = _recording("up", 1, reps=1)
    t0 = rec.t_ms[0]
    odd = Recording(
        meta={},
        data=rec.data,
        events=(
            GestureEvent(t0 - 5000, t0 - 4000, "up"),
            GestureEvent(t0, t0 + 5, "up"),
        ),
    )
    short = Recording(
        meta={}, data=rec.data[:10], events=(GestureEvent(t0, t0 + 500, "up"),)
    )
    empty = Recording(meta={}, data=rec.data, events=())
    assert collect_epochs([odd, short, empty], PAPER) == {}


def test_collect_epochs_needs_orientation_and_linear_acceleration() -> None:
    """A recording without fused signals is a dataset error."""
    rec = _recording("up", 1, reps=1)
    data = rec.data.copy()
    data[:, COLUMNS.index("roll")] = np.nan
    with pytest.raises(DatasetError):
        collect_epochs([Recording(meta={}, data=data, events=rec.events)], PAPER)


def test_build_templates_needs_epochs() -> None:
    """No epochs at all is a dataset error."""
    with pytest.raises(DatasetError):
        build_templates({}, PAPER, RNG(0))


def test_paper_templates_from_generated_gestures() -> None:
    """The paper's parameters give 9 signals x labels, S* = all, theta 0.75."""
    recs = [_recording(label, k) for k, label in enumerate(["up", "down", "left"])]
    ts, _ = build_templates(
        collect_epochs(recs, PAPER), PAPER, RNG(0), {"source": "test"}
    )
    assert ts.templates.shape == (3, 9, 35)
    assert ts.sstar.all()
    assert ts.theta == 0.75
    assert ts.latency_s == 1.0
    assert ts.training["reference"] == "first"
    assert ts.training["source"] == "test"
    assert ts.sstar_rule.startswith("all")


def test_informative_s_star_drops_signals_that_carry_no_gesture() -> None:
    """A flat signal and an unrepeatable (noise) one leave S*; min_signals holds."""
    rng = RNG(4)
    ctx = rng.normal(size=(6, 3, 10))
    ctx[:, 0] = 0.0  # roll never moves
    ctx[:, 1] += np.sin(np.linspace(0, 6, 10))  # pitch carries the gesture
    es = EpochSet("up", ctx, ("a",) * 6)
    sig = (Signal.ROLL, Signal.PITCH, Signal.AX)
    params = TrainParams(
        n=10, max_lag=0, signals=sig, sstar_rule="informative", min_signals=1
    )
    ts, _ = build_templates({"up": es}, params, RNG(0))
    # roll: too little variance; ax: noise, so its epochs fail alpha.
    assert ts.sstar.tolist() == [[False, True, False]]
    assert ts.sstar_rule.startswith("informative")
    strict = replace(params, min_snr=1e9, min_signals=2)
    ts, _ = build_templates({"up": es}, strict, RNG(0))
    assert int(ts.sstar.sum()) == 2


@pytest.mark.parametrize(
    "kwargs",
    [
        {"n": 1},
        {"max_lag": 40},
        {"reference": "x"},
        {"alignment": "x"},
        {"sstar_rule": "x"},
        {"alpha": 1.0},
        {"signals": ()},
        {"signals": (Signal.ROLL, Signal.ROLL)},
    ],
)
def test_train_params_are_validated(kwargs: dict[str, object]) -> None:
    """Nonsense parameters are usage errors."""
    with pytest.raises(UsageError):
        TrainParams(**kwargs)  # type: ignore[arg-type]


def test_adaptation_moves_templates_toward_the_person() -> None:
    """Prior 0 gives the person's own template; a huge prior keeps the base's shape."""
    base_recs = [_recording("up", 1), _recording("down", 2)]
    base, _ = build_templates(collect_epochs(base_recs, PAPER), PAPER, RNG(0))
    me = [_recording("up", 9, reps=3)]
    sets = collect_epochs(me, epoch_params_for(base))
    own, report = adapt_templates(base, sets, prior_weight=0.0, alpha=-1.0)
    up, down = base.gesture("up"), base.gesture("down")
    assert not np.allclose(own.templates[up], base.templates[up])
    np.testing.assert_array_equal(own.templates[down], base.templates[down])  # no data
    assert own.training["adapted"] is True
    assert own.epochs[up] == 3
    assert report.kept["up"]["roll"] == 3
    kept, _ = adapt_templates(base, sets, prior_weight=1e9)
    np.testing.assert_array_equal(kept.templates[down], base.templates[down])
    # The base, only shifted to the person's phase (edge-padded re-read).
    lag = epoch_params_for(base).max_lag
    padded = np.pad(base.templates[up], ((0, 0), (lag, lag)), mode="edge")
    shifts = [padded[:, lag - k : lag - k + base.n] for k in range(-lag, lag + 1)]
    assert any(np.allclose(kept.templates[up], x, atol=1e-6) for x in shifts)
    with pytest.raises(UsageError):
        adapt_templates(base, sets, prior_weight=-1.0)
    wrong = {"up": EpochSet("up", np.zeros((1, 9, 5)), ("x",))}
    with pytest.raises(UsageError):
        adapt_templates(base, wrong)


def test_medoid_reference_ignores_an_unrepresentative_first_epoch() -> None:
    """With an outlier first, 'first' copies it; 'medoid' picks a typical epoch."""
    base = np.sin(np.linspace(0, 2 * np.pi, 12))
    rng = RNG(6)
    rows = [list(-base)] + [list(base + rng.normal(0, 0.05, 12)) for _ in range(5)]
    es = _epochs(rows)
    first = TrainParams(n=12, max_lag=0, signals=(Signal.ROLL,))
    ts_first, _ = build_templates({"up": es}, first, RNG(0))
    np.testing.assert_allclose(ts_first.templates[0, 0], -base)  # nothing else passes
    medoid = replace(first, reference="medoid", medoid_sample=3)
    ts_med, _ = build_templates({"up": es}, medoid, RNG(0))
    assert np.corrcoef(ts_med.templates[0, 0], base)[0, 1] > 0.99
    assert ts_med.kept[0, 0] >= 3


def test_an_event_across_a_gap_gives_one_epoch() -> None:
    """A gap inside an event splits the stream, not the repetition."""
    rec = _recording("up", 1, reps=1)
    e = rec.events[0]
    # A 400 ms hole early (the later part wins) and late (the earlier wins).
    for cut_ms in (e.start_ms + 300, e.end_ms - 150):
        data = rec.data.copy()
        data[data[:, 0] >= cut_ms, 0] += 400.0
        ev = GestureEvent(e.start_ms, e.end_ms + 400, "up")
        moved = Recording(meta={}, data=data, events=(ev,))
        sets = collect_epochs([moved], replace(PAPER, n=10, max_lag=2))
        assert len(sets["up"]) == 1
