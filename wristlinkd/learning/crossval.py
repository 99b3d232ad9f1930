"""Leave-people-out cross-validation and personalisation, by the streaming protocol.

Folds are by person, deterministic, over gestures and negatives together
(:func:`wristlinkd.learning.folds.fold_of`: every recording carries
``meta["person"]``, unique across sources; a source without people is one
group). For fold ``f`` the method is trained on the gesture recordings and
negatives of the other folds and streamed over fold ``f``'s gesture and
negative recordings (:mod:`wristlinkd.learning.scoring`), so every recording is
evaluated exactly once, by a model that never saw its person: not their
gestures, not their other recordings. A recording without a person id is
refused (:class:`~wristlinkd.core.errors.DatasetError`).

A threshold sweep (:func:`sweep_thresholds`) scores the same held-out
recordings with each fold's model, only its decision threshold changed
(traced once, every threshold applied to the trace): the accuracy /
false-positive trade-off of one training run.

Personalisation (the paper's future work): a person's first ``reps``
repetitions of each gesture adapt the base model
(:func:`wristlinkd.learning.methods.adapt_model`); the base and the adapted
model are both streamed over that person's *remaining* repetitions, so the
gain is measured on the same held-out recordings.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from wristlinkd.core.errors import DatasetError
from wristlinkd.core.methods import load_recogniser
from wristlinkd.core.recording import Recording
from wristlinkd.learning.folds import fold_of, person_of, persons
from wristlinkd.learning.methods import (
    Progress,
    TrainingData,
    adapt_model,
    at_threshold,
    no_progress,
    prefixed,
    train_model,
    with_threshold,
)
from wristlinkd.learning.scoring import (
    Evaluation,
    StreamResult,
    evaluate_results,
    stream,
)

__all__ = [
    "CrossValidation",
    "Personalisation",
    "cross_validate",
    "fold_of",
    "fold_tests",
    "personalise",
    "sweep_thresholds",
]

Options = dict[str, float]


@dataclass(frozen=True)
class CrossValidation:
    """The pooled evaluation and the per-fold ones.

    Attributes:
        evaluation: every fold's results scored together.
        folds: per fold, its evaluation and the people whose gestures it tests.
        results: every streamed recording's result.
        models: per fold, the model trained without that fold's people.
    """

    evaluation: Evaluation
    folds: tuple[tuple[Evaluation, tuple[str, ...]], ...]
    results: tuple[StreamResult, ...]
    models: tuple[bytes, ...] = ()

    def model_for(self, person: str) -> bytes:
        """Return the model of the fold that held ``person`` out.

        Raises:
            KeyError: for a person no fold tested.
        """
        for (_, people), model in zip(self.folds, self.models, strict=True):
            if person in people:
                return model
        raise KeyError(person)


def fold_tests(
    gestures: Sequence[Recording], negatives: Sequence[Recording], k: int
) -> list[list[Recording]]:
    """Return each fold's held-out recordings: its gestures, then its negatives.

    Raises:
        DatasetError: if a recording has no person id.
    """
    g_fold, n_fold = _folds(gestures, negatives, k)
    return [
        [r for r, i in zip(gestures, g_fold, strict=True) if i == f]
        + [r for r, i in zip(negatives, n_fold, strict=True) if i == f]
        for f in range(k)
    ]


def _folds(
    gestures: Sequence[Recording], negatives: Sequence[Recording], k: int
) -> tuple[list[int], list[int]]:
    """Return the folds of the gestures and of the negatives, dealt together."""
    both = fold_of([*gestures, *negatives], k)
    return both[: len(gestures)], both[len(gestures) :]


def sweep_thresholds(
    method: str,
    runs: Sequence[tuple[bytes, Sequence[Recording]]],
    thresholds: Sequence[float],
    progress: Progress = no_progress,
) -> tuple[tuple[float, Evaluation], ...]:
    """Score each threshold: every run's model, retuned, over its recordings.

    Each run's recordings are traced once
    (:func:`~wristlinkd.learning.methods.at_threshold`: the same results as
    streaming them through the retuned model, tested) and every threshold
    is applied to the traces.

    Args:
        method: the models' method.
        runs: ``(model, held-out recordings)`` pairs, e.g. a
            cross-validation's fold models with :func:`fold_tests`.
        thresholds: the decision thresholds to score.
        progress: called after each traced recording.

    Raises:
        ModelError: if the method has no threshold, or one is out of range.
    """
    for model, _ in runs:
        for theta in thresholds:
            with_threshold(method, model, theta)  # refuses a bad one up front
    total = sum(len(tests) for _, tests in runs)
    traced = []
    for i, (model, tests) in enumerate(runs):
        done = sum(len(t) for _, t in runs[:i])

        def told(d: int, t: int, what: str, done: int = done) -> None:
            progress(done + d, total, f"threshold sweep: {what}")

        traced.append(at_threshold(method, model, tests, told))
    return tuple(
        (theta, evaluate_results([r for at in traced for r in at(theta)]))
        for theta in thresholds
    )


def cross_validate(
    method: str,
    gestures: Sequence[Recording],
    negatives: Sequence[Recording],
    k: int,
    rng: np.random.Generator,
    options: Options | None = None,
    progress: Progress = no_progress,
) -> CrossValidation:
    """Run leave-people-out cross-validation of ``method``.

    Args:
        method: a registered method name.
        gestures: recordings with labelled events and ``meta["person"]``.
        negatives: non-gesture recordings (any sources, ``meta["person"]``).
        k: number of folds.
        rng: training randomness (one child generator per fold).
        options: method options.
        progress: called after each streamed recording.

    Raises:
        DatasetError: if a recording has no person id, or with fewer people
            with gestures than folds.
    """
    g_fold, n_fold = _folds(gestures, negatives, k)
    if len(persons(gestures)) < k:
        raise DatasetError(f"need at least {k} people with gestures for {k} folds")
    held_out = fold_tests(gestures, negatives, k)
    total = len(gestures) + len(negatives)
    done = 0
    all_results: list[StreamResult] = []
    folds = []
    models = []
    seeds = rng.spawn(k)
    for f in range(k):
        train = TrainingData(
            gestures=[r for r, i in zip(gestures, g_fold, strict=True) if i != f],
            negatives=[r for r, i in zip(negatives, n_fold, strict=True) if i != f],
        )
        training = prefixed(progress, f"fold {f + 1}/{k}, training")
        model = train_model(method, train, seeds[f], options, training)
        models.append(model.model)
        recogniser = load_recogniser(method, model.model)
        tests = held_out[f]
        results = []
        for rec in tests:
            results.append(stream(recogniser, rec))
            done += 1
            progress(done, total, f"fold {f + 1}/{k}")
        people = tuple(persons([r for r in tests if r.events]))
        folds.append((evaluate_results(results), people))
        all_results += results
    return CrossValidation(
        evaluate_results(all_results), tuple(folds), tuple(all_results), tuple(models)
    )


@dataclass(frozen=True)
class Personalisation:
    """Base versus adapted models on the same held-out repetitions.

    Attributes:
        reps: repetitions per gesture used to adapt.
        base: the base model's evaluation on the held-out repetitions.
        adapted: the adapted models' evaluation on the same recordings.
        people: how many people were adapted to.
    """

    reps: int
    base: Evaluation
    adapted: Evaluation
    people: int


def _split_person(
    recordings: Sequence[Recording], reps: int
) -> tuple[list[Recording], list[Recording]]:
    """Return (the first ``reps`` recordings of each label, the rest)."""
    seen: dict[str, int] = {}
    adapt: list[Recording] = []
    held: list[Recording] = []
    order = sorted(recordings, key=lambda r: int(r.meta.get("repetition", "0") or 0))
    for r in order:
        label = r.events[0].label if r.events else ""
        if seen.get(label, 0) < reps:
            seen[label] = seen.get(label, 0) + 1
            adapt.append(r)
        else:
            held.append(r)
    return adapt, held


def personalise(
    method: str,
    base_for: Callable[[str], bytes],
    gestures: Sequence[Recording],
    reps: int,
    options: Options | None = None,
    progress: Progress = no_progress,
) -> Personalisation:
    """Measure personalisation with ``reps`` repetitions per gesture per person.

    Each recording holds one repetition (``meta["repetition"]`` orders
    them); a person's first ``reps`` of each label adapt, the rest test.

    Args:
        method: the base models' method.
        base_for: person -> base model bytes (a cross-user model that never
            saw that person, or the starter model).
        gestures: every person's gesture recordings.
        reps: repetitions per gesture to adapt with.
        options: adaptation options.
        progress: called after each person.

    Raises:
        DatasetError: if nobody has repetitions left to test on, or a
            recording has no person id.
    """
    people = persons(gestures)
    base_results: list[StreamResult] = []
    adapted_results: list[StreamResult] = []
    used = 0
    for i, person in enumerate(people):
        mine = [r for r in gestures if person_of(r) == person]
        adapt, held = _split_person(mine, reps)
        if not adapt or not held:
            continue
        base = base_for(person)
        tuned = adapt_model(method, base, TrainingData(adapt), options)
        r_base = load_recogniser(method, base)
        r_tuned = load_recogniser(method, tuned.model)
        for rec in held:
            base_results.append(stream(r_base, rec))
            adapted_results.append(stream(r_tuned, rec))
        used += 1
        progress(i + 1, len(people), f"adapting to {person}")
    if not base_results:
        raise DatasetError("no person has repetitions left after adaptation")
    return Personalisation(
        reps, evaluate_results(base_results), evaluate_results(adapted_results), used
    )
