"""Folds by person: who performed a recording, and which fold holds them.

Every reader gives each recording ``meta["person"]``, an id that cannot
collide across sources: ``<source family>:<that source's own id>``
(``grwd:12``, ``geotec:5``, ``generated-seed7:3``, ``recording:alice``). A
source without people (BasicMotions names none of its four students) is one
person-group of its own (``basicmotions:all``), so it is never split
between training and test.

Folds are dealt by person, deterministically, over every recording at once
(gestures and negatives together, so a person's gestures and their other
recordings always share a fold): the people who have gesture recordings,
sorted, then the people who have only negatives, sorted, are dealt
round-robin into ``k`` folds. Ids sort by source family, then by the source's
own id (numerically when it is a number). Dealing the gesture people first
keeps them balanced across folds whatever negative sources are added.
"""

from __future__ import annotations

from collections.abc import Sequence

from wristlinkd.core.errors import DatasetError, UsageError
from wristlinkd.core.recording import Recording

__all__ = ["PERSON", "fold_of", "person_key", "person_of", "persons", "training_folds"]

#: The ``meta`` key of a recording's person id.
PERSON = "person"


def person_of(recording: Recording) -> str:
    """Return the recording's person id.

    Raises:
        DatasetError: if it has none (``meta["person"]`` missing or empty).
    """
    person = recording.meta.get(PERSON, "")
    if not person:
        name = recording.meta.get("name", "(unnamed)")
        raise DatasetError(
            f"recording {name} has no person id (meta 'person'): cross-validation "
            "by person cannot place it; read it with a dataset reader or give its "
            "file a '# person:' or '# subject:' line"
        )
    return person


def person_key(person: str) -> tuple[str, int, int, str]:
    """Return the sort key of a person id: family, then the own id (numbers first)."""
    family, _, own = person.rpartition(":")
    if own.lstrip("-").isdigit():
        return (family, 0, int(own), "")
    return (family, 1, 0, own)


def persons(recordings: Sequence[Recording]) -> list[str]:
    """Return the distinct person ids, sorted (:func:`person_key`).

    Raises:
        DatasetError: if a recording has no person id.
    """
    return sorted({person_of(r) for r in recordings}, key=person_key)


def fold_of(recordings: Sequence[Recording], k: int) -> list[int]:
    """Return each recording's fold (the module docstring's rule).

    Raises:
        UsageError: if ``k < 2``.
        DatasetError: if a recording has no person id.
    """
    if k < 2:
        raise UsageError("need at least 2 folds")
    ids = [person_of(r) for r in recordings]
    with_gestures = {p for p, r in zip(ids, recordings, strict=True) if r.events}
    order = sorted(with_gestures, key=person_key) + sorted(
        set(ids) - with_gestures, key=person_key
    )
    fold = {p: i % k for i, p in enumerate(order)}
    return [fold[p] for p in ids]


def training_folds(recordings: Sequence[Recording], k: int) -> tuple[list[int], bool]:
    """Return folds for choosing settings inside training, and whether by person.

    By person (:func:`fold_of`) when every recording has a person id and at
    least ``k`` people have gestures. Otherwise (one person's own recordings:
    there is nobody else to hold out) the recordings are dealt round-robin by
    position, and the second value is ``False`` so the caller can say so.

    Raises:
        UsageError: if ``k < 2``.
    """
    if k < 2:
        raise UsageError("need at least 2 folds")
    ids = [r.meta.get(PERSON, "") for r in recordings]
    people = {p for p, r in zip(ids, recordings, strict=True) if r.events}
    if all(ids) and len(people) >= k:
        return fold_of(recordings, k), True
    return [i % k for i in range(len(recordings))], False
