"""Small generated gesture sets shared by the recognition tests (cached)."""

from __future__ import annotations

from functools import cache

import numpy as np

from wristlinkd.core.recording import Recording
from wristlinkd.learning.forearm import (
    NEGATIVE_KINDS,
    generate_gestures,
    generate_negative,
    random_person,
)


@cache
def gestures(people: int = 3, reps: int = 3) -> tuple[Recording, ...]:
    """Return one recording per repetition: people x 6 labels x reps."""
    return tuple(
        generate_gestures(
            np.random.default_rng(100 + people), people, reps, one_per_recording=True
        )
    )


@cache
def negatives(people: int = 3, seconds: float = 20.0) -> tuple[Recording, ...]:
    """Return everyday motion of `people` generated people, one of each kind."""
    rng = np.random.default_rng(200 + people)
    out = []
    for k in range(people):
        person = random_person(rng)
        for kind in NEGATIVE_KINDS:
            meta = {
                "source": "generated-motion",
                "subject": f"gen-{k}",
                "person": f"generated:{k}",
                "name": f"{k}/{kind}",
            }
            out.append(generate_negative(rng, person, kind, seconds, meta=meta))
    return tuple(out)
