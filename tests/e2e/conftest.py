"""Fixtures for end-to-end tests: the scripted pilot's personal model."""

from __future__ import annotations

from pathlib import Path

import pytest

from wristlinkd.learning.forearm import Person
from wristlinkd.scenario.motion import personal_model


@pytest.fixture(scope="session")
def model_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Correlation templates from the scripted pilot's own repetitions (generated).

    The end-to-end tests fly with a personal model, as the README tells users
    to (record your own gestures): they test the daemon, not how well a model
    transfers to a new person (``wristlinkd evaluate`` measures that).
    """
    path = tmp_path_factory.mktemp("model") / "model.wlm"
    path.write_bytes(personal_model(Person()))
    return path
