"""Cross-validation over mixed sources, read by the real readers: no person leaks.

GRWD (gestures and other-gesture negatives of the same people), GeoTec
(everyday motion of other people) and BasicMotions (no subject ids: one
group of its own) are written in their own layouts from generated data, read
back by the dataset readers and folded as ``evaluate --cv-subjects`` folds
them. Who really performed each recording is known from how the files were
written, so the test does not trust the ids it checks.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.datasets.files import (
    grwd_arrays,
    save_npz,
    ts_case,
    write_geotec,
    write_ts,
)
from wristlinkd.core.recording import Recording
from wristlinkd.datasets.basicmotions import read_basicmotions
from wristlinkd.datasets.geotec import read_geotec
from wristlinkd.datasets.grwd import read_grwd
from wristlinkd.learning.crossval import fold_tests
from wristlinkd.learning.forearm import Person, generate_negative, generate_session

K = 3
GRWD_SUBJECTS = (0, 1, 2, 3, 4, 9)


def _who(r: Recording) -> str:
    """Return who performed a recording, from how the test wrote its file."""
    source, rest = r.meta["name"].split("/", 1)
    if source == "basicmotions":
        return "basicmotions"  # four unnamed students: one group
    return f"{source}:{int(rest.split('/')[0].lstrip('s'))}"


@pytest.fixture(scope="module")
def mixed(tmp_path_factory: pytest.TempPathFactory) -> list[Recording]:
    """Every recording of three small files in the GRWD, GeoTec and .ts layouts."""
    d = tmp_path_factory.mktemp("mixed")
    rng = np.random.default_rng(7)
    recs, subjects, ids = [], [], []
    for s in GRWD_SUBJECTS:
        for gid, label in ((0, "up"), (2, "left")):
            recs.append(generate_session(rng, Person(), [label], idle_s=(0.3, 0.5)))
            subjects.append(s)
            ids.append(gid)
        for gid in (6, 7):  # twist_right, p_shape: other-gesture negatives
            recs.append(generate_negative(rng, Person(), "reach", 2.0))
            subjects.append(s)
            ids.append(gid)
    grwd = save_npz(d / "grwd.npz", grwd_arrays(recs, subjects, ids))
    walks = [generate_negative(rng, Person(), "walk", 2.0) for _ in range(4)]
    geotec = write_geotec(d / "geo.npz", walks, [3, 3, 5, 16])
    cases = [ts_case(generate_negative(rng, Person(), "walk", 10.0), "Walking")] * 4
    train = write_ts(d / "BM_TRAIN.ts", cases[:2])
    test = write_ts(d / "BM_TEST.ts", cases[2:])
    return [
        *read_grwd(grwd),
        *read_geotec(geotec),
        *read_basicmotions(train),
        *read_basicmotions(test),
    ]


def test_no_person_is_on_both_sides_of_any_fold(mixed: list[Recording]) -> None:
    """Each fold's held-out people appear nowhere in that fold's training data."""
    gestures = [r for r in mixed if r.events]
    negatives = [r for r in mixed if not r.events]
    assert len(gestures) == 12
    assert len(negatives) == 12 + 4 + 4
    held_out = fold_tests(gestures, negatives, K)
    assert sorted(id(r) for f in held_out for r in f) == sorted(id(r) for r in mixed)
    for f, tests in enumerate(held_out):
        test_ids = {id(r) for r in tests}
        tested = {_who(r) for r in tests}
        trained = {_who(r) for r in mixed if id(r) not in test_ids}
        assert tested & trained == set(), f"fold {f}: on both sides"
        assert any(r.events for r in tests), f"fold {f} tests no gesture"
