"""The side-by-side 1-NN DTW baseline: epochs, the pruned search, the folds."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from dtw import dtw

from tests.core import gesture_data
from wristlinkd.learning.dtw_baseline import (
    DtwResult,
    _envelope,
    _nearest,
    cross_validate_dtw,
    precut,
)
from wristlinkd.learning.scoring import CLASSES


def test_precut_gives_z_normalised_epochs_with_their_owners() -> None:
    """One epoch per gesture recording, each signal z-normalised within it."""
    recs = gesture_data.gestures()
    x, classes, owners = precut(recs, 50, 50.0)
    assert x.shape == (len(recs), 50, 12)
    assert owners == list(range(len(recs)))
    assert set(classes) <= set(CLASSES)
    np.testing.assert_allclose(x.mean(axis=1), 0.0, atol=1e-9)
    sd = x.std(axis=1)
    assert np.all((np.abs(sd - 1.0) < 1e-9) | (sd < 1e-9))
    empty, none, nobody = precut((), 50, 50.0)
    assert empty.shape == (0, 50, 12)
    assert none == []
    assert nobody == []


@pytest.mark.parametrize("seed", range(6))
def test_the_lower_bound_prunes_without_changing_the_answer(seed: int) -> None:
    """The Keogh-pruned search finds the same nearest epoch as trying them all."""
    rng = np.random.default_rng(seed)
    train = rng.normal(size=(25, 30, 3)).cumsum(axis=1)
    query = rng.normal(size=(30, 3)).cumsum(axis=0)
    band = 6
    brute = [
        dtw(
            query,
            t,
            distance_only=True,
            window_type="sakoechiba",
            window_args={"window_size": band},
        ).distance
        for t in train
    ]
    lower, upper = _envelope(train, band)
    assert _nearest(query, train, lower, upper, band) == int(np.argmin(brute))


def test_cross_validation_by_person_classifies_the_generated_gestures() -> None:
    """Every epoch is classified once, from folds without its person."""
    recs = gesture_data.gestures()
    seen: list[tuple[int, int, str]] = []
    result = cross_validate_dtw(
        recs, 3, n=50, progress=lambda d, t, w: seen.append((d, t, w))
    )
    assert int(result.confusion.sum()) == len(recs)
    assert seen[-1][:2] == (len(recs), len(recs))
    assert result.accuracy > 1.5 / len(CLASSES)  # well above chance
    doc = result.to_json()
    assert doc["epochs"] == len(recs)
    assert doc["epoch_s"] == 1.0
    assert doc["accuracy"] == round(result.accuracy, 4)
    assert "accuracy" in result.render()


def test_no_epochs_is_zero_accuracy() -> None:
    """An empty confusion matrix reports 0, not a division by zero."""
    empty = DtwResult(CLASSES, np.zeros((len(CLASSES),) * 2, dtype=np.int64), 50, 50.0)
    assert empty.accuracy == 0.0


def test_a_label_outside_the_five_gestures_is_not_counted() -> None:
    """Epochs of another label are classified but never enter the matrix."""
    recs = list(gesture_data.gestures())
    odd = recs[0]
    recs[0] = replace(odd, events=tuple(replace(e, label="wave") for e in odd.events))
    result = cross_validate_dtw(recs, 3, n=50)
    assert int(result.confusion.sum()) < len(recs)
