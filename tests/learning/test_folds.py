"""Folds by person: ids that cannot collide, no person on both sides of a fold."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from wristlinkd.core.errors import DatasetError, UsageError
from wristlinkd.core.recording import GestureEvent, Recording
from wristlinkd.learning.folds import (
    fold_of,
    person_key,
    person_of,
    persons,
    training_folds,
)

_EMPTY = np.zeros((0, 20))


def _rec(person: str, gesture: bool) -> Recording:
    events = (GestureEvent(0.0, 1.0, "up"),) if gesture else ()
    meta = {"person": person} if person else {}
    return Recording(meta=meta, data=_EMPTY, events=events)


def test_ids_sort_by_family_then_numerically() -> None:
    """grwd:2 before grwd:10; families apart; names after numbers."""
    ids = ["grwd:10", "geotec:5", "grwd:2", "grwd:alice", "basicmotions:all"]
    assert sorted(ids, key=person_key) == [
        "basicmotions:all", "geotec:5", "grwd:2", "grwd:10", "grwd:alice",
    ]  # fmt: skip
    assert persons([_rec("grwd:10", True), _rec("grwd:2", False)]) == [
        "grwd:2",
        "grwd:10",
    ]


def test_gesture_people_are_dealt_first_then_the_others() -> None:
    """GRWD's people fold as they always did; negative-only people continue."""
    recs = [_rec(f"grwd:{s}", True) for s in (0, 1, 2, 3, 9)] + [
        _rec("basicmotions:all", False),
        _rec("geotec:1", False),
        _rec("grwd:9", False),
    ]
    assert fold_of(recs, 3) == [0, 1, 2, 0, 1, 2, 0, 1]


def test_a_recording_without_a_person_is_refused() -> None:
    """No person id: a DatasetError that says what to do; k < 2 a UsageError."""
    nameless = Recording(meta={"name": "x.csv", "subject": "3"}, data=_EMPTY)
    with pytest.raises(DatasetError, match=r"x\.csv has no person id"):
        fold_of([_rec("grwd:1", True), nameless], 2)
    with pytest.raises(DatasetError, match="no person id"):
        person_of(nameless)
    with pytest.raises(UsageError):
        fold_of([_rec("grwd:1", True)], 1)


def test_training_folds_fall_back_to_position_for_one_person() -> None:
    """Inside training, one person's recordings are dealt by position (and say so)."""
    mine = [_rec("recording:me", True) for _ in range(4)]
    assert training_folds(mine, 3) == ([0, 1, 2, 0], False)
    many = [_rec(f"grwd:{s}", True) for s in range(3)]
    assert training_folds(many, 3) == ([0, 1, 2], True)
    assert training_folds([*many, _rec("", False)], 3)[1] is False
    with pytest.raises(UsageError):
        training_folds(mine, 1)


_SOURCES = ("grwd", "geotec", "basicmotions", "generated-seed7", "recording")


@st.composite
def _mixed(draw: st.DrawFn) -> list[Recording]:
    """Recordings of people from several sources, gestures and negatives mixed."""
    out = []
    for source in draw(st.lists(st.sampled_from(_SOURCES), min_size=1, unique=True)):
        ids = draw(st.lists(st.integers(0, 60), min_size=1, max_size=8, unique=True))
        for i in ids:
            kinds = draw(st.lists(st.booleans(), min_size=1, max_size=4))
            out += [_rec(f"{source}:{i}", g) for g in kinds]
    order = draw(st.permutations(range(len(out))))
    return [out[i] for i in order]


@settings(max_examples=200, deadline=None)
@given(_mixed(), st.integers(2, 6))
def test_no_person_is_ever_on_both_sides(recs: list[Recording], k: int) -> None:
    """Any mix of sources and k: each person's recordings all share one fold."""
    folds = fold_of(recs, k)
    where: dict[str, set[int]] = {}
    for r, f in zip(recs, folds, strict=True):
        where.setdefault(r.meta["person"], set()).add(f)
    assert all(len(fs) == 1 for fs in where.values())
    assert set(folds) <= set(range(k))
    # The people with gestures are balanced: fold sizes differ by at most one.
    gesture_people = {r.meta["person"] for r in recs if r.events}
    per_fold = [sum(1 for p in gesture_people if where[p] == {f}) for f in range(k)]
    assert max(per_fold) - min(per_fold) <= 1
