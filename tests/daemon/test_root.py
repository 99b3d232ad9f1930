"""Pieces of the composition root that are plain functions."""

from __future__ import annotations

import json
import math

from wristlinkd.daemon.status import finite_json


def test_status_json_has_no_nan() -> None:
    """Non-finite numbers (a correlation over a still window) become null."""
    raw = {
        "scores": {"up": math.nan, "down": 0.5},
        "pose": [math.inf, 1.0],
        "n": 3,
        "nested": ({"x": -math.inf},),
    }
    clean = finite_json(raw)
    assert clean == {
        "scores": {"up": None, "down": 0.5},
        "pose": [None, 1.0],
        "n": 3,
        "nested": [{"x": None}],
    }
    json.dumps(clean, allow_nan=False)
