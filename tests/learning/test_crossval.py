"""Leave-subjects-out cross-validation and personalisation, streamed."""

from __future__ import annotations

import numpy as np
import pytest

from tests.core import gesture_data
from wristlinkd.core.errors import DatasetError
from wristlinkd.core.methods import load_recogniser
from wristlinkd.core.recording import Recording
from wristlinkd.learning.crossval import (
    CrossValidation,
    cross_validate,
    fold_tests,
    personalise,
    sweep_thresholds,
)
from wristlinkd.learning.methods import TrainingData, train_model, with_threshold
from wristlinkd.learning.scoring import evaluate_results, stream

PaperCV = tuple[list[Recording], list[Recording], CrossValidation]


@pytest.fixture(scope="module")
def paper_cv() -> PaperCV:
    """The paper method cross-validated on 3 generated subjects, 3 folds."""
    g, n = list(gesture_data.gestures()), list(gesture_data.negatives())
    seen: list[int] = []
    cv = cross_validate(
        "paper",
        g,
        n,
        3,
        np.random.default_rng(0),
        progress=lambda d, t, w: seen.append(d),
    )
    assert seen[-1] == len(g) + len(n)
    return g, n, cv


def test_every_recording_is_evaluated_once_by_a_model_that_never_saw_it(
    paper_cv: PaperCV,
) -> None:
    """3 subjects, 3 folds: every gesture and negative recording scored once."""
    g, n, cv = paper_cv
    assert cv.evaluation.gestures == len(g)
    assert len(cv.results) == len(g) + len(n)
    assert [s for _, s in cv.folds] == [
        ("generated:0",),
        ("generated:1",),
        ("generated:2",),
    ]
    assert cv.model_for("generated:1") == cv.models[1] != cv.models[0]
    with pytest.raises(KeyError):
        cv.model_for("nobody")
    minutes = sum(float(r.t_ms[-1] - r.t_ms[0]) for r in n) / 60000.0
    assert cv.evaluation.fp_minutes["generated-motion"] == pytest.approx(minutes)


def test_a_sweep_rescores_the_fold_models_and_matches_at_their_threshold(
    paper_cv: PaperCV,
) -> None:
    """Retuned fold models over held-out recordings; at theta 0.75 = the CV's."""
    g, n, cv = paper_cv
    tests = fold_tests(g, n, 3)
    assert sorted(id(r) for t in tests for r in t) == sorted(id(r) for r in [*g, *n])
    assert [r.meta["person"] for r in tests[1] if r.events] == ["generated:1"] * 18
    assert {r.meta["person"] for r in tests[1]} == {"generated:1"}
    # cv.results are in fold order, each fold's tests in fold_tests' order;
    # a few gestures and the first negative of each fold keep this quick.
    starts = np.cumsum([0, *(len(t) for t in tests)])
    picks = [[*range(6), len(t) - 1] for t in tests]
    some = [[t[i] for i in p] for t, p in zip(tests, picks, strict=True)]
    expected = evaluate_results(
        [cv.results[starts[f] + i] for f, p in enumerate(picks) for i in p]
    )
    seen: list[tuple[int, int]] = []
    runs = list(zip(cv.models, some, strict=True))
    sweep = sweep_thresholds(
        "paper", runs, [0.75, 0.99], progress=lambda d, t, w: seen.append((d, t))
    )
    assert [theta for theta, _ in sweep] == [0.75, 0.99]
    at, hi = dict(sweep)[0.75], dict(sweep)[0.99]
    assert at.gestures == 18
    assert at.accuracy == expected.accuracy
    assert at.false_positives_per_min() == expected.false_positives_per_min()
    assert at.confusion.tolist() == expected.confusion.tolist()
    assert seen[-1] == (3 * 7,) * 2  # every recording traced once
    assert hi.false_negative_rate > at.false_negative_rate
    # The plain way, re-streaming each retuned model, gives the same figures.
    plain = evaluate_results(
        [
            stream(load_recogniser("paper", with_threshold("paper", m, 0.99)), r)
            for m, tests in runs
            for r in tests
        ]
    )
    assert hi.confusion.tolist() == plain.confusion.tolist()
    assert hi.fp_count == plain.fp_count
    assert hi.extra == plain.extra


def test_too_few_subjects_for_the_folds() -> None:
    """Asking for more folds than subjects is a dataset error."""
    with pytest.raises(DatasetError):
        cross_validate(
            "paper", gesture_data.gestures(), (), 5, np.random.default_rng(0)
        )


def test_recordings_without_a_person_are_refused() -> None:
    """Cross-validation cannot place a recording without a person id."""
    g = gesture_data.gestures()
    nameless = Recording(meta={"name": "n"}, data=g[0].data)
    with pytest.raises(DatasetError, match="no person id"):
        cross_validate("paper", g, (nameless,), 3, np.random.default_rng(0))
    with pytest.raises(DatasetError, match="no person id"):
        fold_tests(g, (nameless,), 3)


def test_personalisation_scores_base_and_adapted_on_the_same_held_out_reps() -> None:
    """With 1 of 3 repetitions adapting, 2 per gesture per person are scored twice."""
    g = gesture_data.gestures()
    base = train_model("paper", TrainingData(g), np.random.default_rng(0)).model
    p = personalise("paper", lambda subject: base, g, 1, progress=lambda *a: None)
    assert p.people == 3
    assert p.reps == 1
    assert p.base.gestures == p.adapted.gestures == 3 * 6 * 2
    with pytest.raises(DatasetError):
        personalise("paper", lambda subject: base, g, 3)
