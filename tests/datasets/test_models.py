"""The shipped starter models: generated data only, reproducible, loadable."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from wristlinkd.adapters.model_files import (
    load_recogniser,
    read_model,
    starter_model,
    starter_name,
)
from wristlinkd.cli import main
from wristlinkd.core.errors import ModelError
from wristlinkd.core.matcher import TemplateRecogniser
from wristlinkd.core.recogniser import Detection
from wristlinkd.core.spotter import Spotter
from wristlinkd.core.templates import MAX_MODEL_BYTES, TemplateSet

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "scripts" / "build-starter-models"


@pytest.mark.parametrize("method", ["paper", "correlation", "spotter"])
def test_starters_come_from_generated_data(method: str) -> None:
    """Each shipped starter says it was trained on generated people only."""
    doc = json.loads(starter_model(method))
    assert doc["method"] == method
    assert doc["training"]["sources"] == "generated"
    assert doc["training"]["subjects"] == 24


def test_the_daemon_loads_the_starter_when_no_model_is_configured() -> None:
    """load_recogniser(method, None) runs the method's starter; default resolves."""
    rec = load_recogniser("default", None)
    assert isinstance(rec, Spotter)
    assert rec.model.training["sources"] == "generated"
    assert starter_name("default") == "starter-spotter.json"
    corr = load_recogniser("correlation", None)
    assert isinstance(corr, TemplateRecogniser)
    assert corr.templates.method == "correlation"
    paper = load_recogniser("paper", starter_model("paper"))
    assert isinstance(paper, TemplateRecogniser)
    assert paper.threshold == 0.75
    with pytest.raises(ModelError):
        load_recogniser("magic", None)


def test_reading_model_files(tmp_path: Path) -> None:
    """Missing or oversized files are ModelErrors; a good one reads back."""
    with pytest.raises(ModelError, match="cannot read"):
        read_model(tmp_path / "missing.json")
    big = tmp_path / "big.json"
    with big.open("wb") as f:
        f.truncate(MAX_MODEL_BYTES + 1)
    with pytest.raises(ModelError, match="larger"):
        read_model(big)
    good = tmp_path / "m.json"
    good.write_bytes(starter_model("paper"))
    assert read_model(good) == starter_model("paper")


def test_a_method_without_a_starter(monkeypatch: pytest.MonkeyPatch) -> None:
    """A registered method that ships no starter says how to get a model."""
    from wristlinkd.core import methods

    monkeypatch.setattr(methods, "_METHODS", dict(methods._METHODS))
    paper = methods.resolve("paper")
    methods.register(methods.Method("nostarter", "test", paper.load))
    with pytest.raises(ModelError, match="train one"):
        starter_model("nostarter")


@pytest.mark.slow
def test_the_paper_starter_rebuilds_from_the_script_settings(tmp_path: Path) -> None:
    """The build script's settings reproduce the shipped paper starter."""
    text = SCRIPT.read_text()
    people = re.search(r"PEOPLE=(\d+)", text)
    reps = re.search(r"REPS=(\d+)", text)
    seed = re.search(r"SEED=(\d+)", text)
    assert people is not None
    assert reps is not None
    assert seed is not None
    out = tmp_path / "paper.json"
    argv = [
        "train", "--generated", people[1], "--generated-reps", reps[1],
        "--seed", seed[1], "--method", "paper", "--out", str(out), "--json",
    ]  # fmt: skip
    assert main(argv) == 0
    rebuilt = TemplateSet.from_bytes(out.read_bytes())
    shipped = TemplateSet.from_bytes(starter_model("paper"))
    assert rebuilt.labels == shipped.labels
    np.testing.assert_allclose(
        rebuilt.templates, shipped.templates, rtol=1e-6, atol=1e-9
    )
    np.testing.assert_array_equal(rebuilt.kept, shipped.kept)


def test_the_spotter_starter_runs_in_the_daemons_session_at_100_hz() -> None:
    """The shipped spotter in a Runner, fed a generated 100 Hz watch one frame at
    a time: it spots the gestures, the status shows its probabilities against
    its threshold, and a watch change resets it."""
    from wristlinkd.core.runner import Runner, RunnerSettings
    from wristlinkd.learning.forearm import Person, generate_session

    spotter = load_recogniser("spotter", None)
    assert isinstance(spotter, Spotter)
    runner = Runner(RunnerSettings(), spotter)
    labels = ["up", "left", "down", "right", "circle_cw"]
    rec = generate_session(np.random.default_rng(5), Person(rate_hz=100.0), labels)
    seen: list[Detection] = []
    for k, frame in enumerate(rec.frames()):
        runner.on_sample(frame, now=k / 100.0)
        d = runner.last_detection
        if d is not None and (not seen or seen[-1] is not d):
            seen.append(d)

    assert [d.label for d in seen] == labels
    status = runner.status()
    # The starter's own threshold, the one its training chose on other
    # generated people (recorded in the file's provenance).
    chosen = json.loads(starter_model("spotter"))["training"]["threshold_choice"]
    assert status.threshold == spotter.threshold == chosen["chosen"]
    assert set(status.scores) == set(spotter.labels)
    assert all(0.0 <= v <= 1.0 for v in status.scores.values())
    assert spotter.evaluations > 0
    runner.watch_changed(now=100.0)
    assert set(runner.status().scores.values()) == {0.0}
