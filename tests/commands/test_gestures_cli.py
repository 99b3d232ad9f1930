"""`wristlinkd train` and `wristlinkd evaluate` on generated data, end to end."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from wristlinkd.cli import main
from wristlinkd.core.errors import ExitCode
from wristlinkd.core.recording import format_recording
from wristlinkd.learning.forearm import Person, generate_session
from wristlinkd.learning.methods import SPOTTER_THRESHOLD


def generated(people: int, motion_s: float, reps: int) -> tuple[str, ...]:
    """Return the options for ``people`` generated people (motion s, repetitions)."""
    return (
        "--generated",
        str(people),
        "--generated-motion-s",
        f"{motion_s:g}",
        "--generated-reps",
        str(reps),
    )


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def paper_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A paper model trained on three generated people."""
    out = tmp_path_factory.mktemp("model") / "paper.json"
    code = main(
        [
            "train",
            *generated(3, 8, 3),
            "--method",
            "paper",
            "--out",
            str(out),
            "--json",
        ]
    )
    assert code == 0
    return out


def test_train_writes_a_model_and_reports_kept_repetitions(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """train prints, per gesture, how many repetitions were kept."""
    out = tmp_path / "m.json"
    code, text, _ = _run(
        capsys,
        "train",
        *generated(2, 8, 2),
        "--method",
        "paper",
        "--out",
        str(out),
    )
    assert code == 0
    assert "paper: 24 gesture recordings, 20 negatives" in text  # 2 x 10 kinds
    assert "up: 4 epochs, kept" in text
    assert json.loads(out.read_text())["method"] == "paper"


def test_evaluate_json_has_the_contract_figures(
    paper_model: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """evaluate --json: accuracy, FNR, FP/min, confusion with labels; --plot PNG."""
    png = tmp_path / "c.png"
    code, out, _ = _run(
        capsys,
        "evaluate",
        "--templates",
        str(paper_model),
        "--method",
        "paper",
        *generated(2, 8, 2),
        "--seed",
        "9",
        "--json",
        "--plot",
        str(png),
    )
    assert code == 0
    fig = json.loads(out)
    assert 0.0 <= fig["accuracy"] <= 1.0
    assert 0.0 <= fig["false_negative_rate"] <= 1.0
    assert set(fig["false_positives_per_min"]) == {
        "generated-motion",
        "generated-negative",
    }
    assert fig["confusion"]["columns"][-1] == "none"
    assert fig["gestures"] == 24
    assert fig["model_settings"] == {"n": 35, "theta": 0.75, "rate_hz": 50.0}
    changes = fig["unintended_state_changes"]
    assert set(changes["per_min_default"]) <= {
        "generated-motion",
        "generated-negative",
        "gesture-recordings",
    }
    assert set(changes["per_min_flips_enabled"]["generated-motion"]) == {
        "autonomous", "hovering", "teleoperated", "fly_up", "fly_down",
    }  # fmt: skip
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_evaluate_a_recording_file_prints_the_matrix(
    paper_model: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A CSV recording streams through the model; the text shows the matrix."""
    rec = generate_session(
        np.random.default_rng(3), Person(), ["up", "left", "circle_cw"]
    )
    path = tmp_path / "r.csv"
    path.write_text(format_recording(rec))
    code, out, _ = _run(
        capsys,
        "evaluate",
        "--templates",
        str(paper_model),
        "--method",
        "paper",
        str(path),
    )
    assert code == 0
    assert "actual \\ recognised" in out
    assert "accuracy" in out


def test_cross_validation_and_personalisation(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """--cv-subjects trains per fold; --adapt-reps reports base vs adapted."""
    code, out, _ = _run(
        capsys,
        "evaluate",
        "--method",
        "paper",
        "--cv-subjects",
        "3",
        *generated(3, 8, 2),
        "--adapt-reps",
        "1",
        "--json",
    )
    assert code == 0
    fig = json.loads(out)
    assert fig["cv_subjects"] == 3
    assert len(fig["folds"]) == 3
    assert fig["folds"][0]["people"] == ["generated-seed0:0"]
    assert fig["folds"][0]["model"] == {"n": 35, "theta": 0.75, "rate_hz": 50.0}
    row = fig["personalisation"][0]
    assert row["reps"] == 1
    assert row["people"] == 3
    assert row["gestures"] == 18
    code, text, _ = _run(
        capsys,
        "evaluate",
        "--method",
        "paper",
        *generated(2, 8, 2),
        "--adapt-reps",
        "1",
    )
    assert code == 0
    assert "personalised with 1 repetitions per gesture" in text


def test_dtw_baseline_side_by_side(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """--method dtw-baseline classifies pre-cut epochs with the same folds."""
    png = tmp_path / "d.png"
    code, out, _ = _run(
        capsys,
        "evaluate",
        "--method",
        "dtw-baseline",
        "--cv-subjects",
        "3",
        *generated(3, 8, 2),
        "--json",
        "--plot",
        str(png),
    )
    assert code == 0
    fig = json.loads(out)
    assert fig["method"] == "dtw-baseline"
    assert fig["epochs"] == 36
    assert fig["accuracy"] > 0.3  # chance is 0.2; 3 varied generated people
    assert png.exists()
    code, text, _ = _run(
        capsys,
        "evaluate",
        "--method",
        "dtw-baseline",
        "--cv-subjects",
        "3",
        *generated(3, 8, 1),
    )
    assert code == 0
    assert "1-NN DTW on pre-cut 1.4 s epochs" in text


def test_train_adapt_personalises_a_base(
    paper_model: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """train --adapt BASE writes an adapted model of the base's method."""
    rec = generate_session(np.random.default_rng(4), Person(), ["up", "up", "down"])
    path = tmp_path / "me.csv"
    path.write_text(format_recording(rec))
    out = tmp_path / "me.json"
    code, _, _ = _run(
        capsys,
        "train",
        str(path),
        "--adapt",
        str(paper_model),
        "--method",
        "paper",
        "--out",
        str(out),
    )
    assert code == 0
    assert json.loads(out.read_text())["training"]["adapted"] is True
    code, _, _ = _run(
        capsys, "train", str(path), "--adapt", "starter", "--method", "correlation",
        "--out", str(out),
    )  # fmt: skip
    assert code == 0
    doc = json.loads(out.read_text())
    assert doc["method"] == "correlation"
    assert doc["training"]["sources"] == "generated"


@pytest.mark.parametrize(
    ("argv", "code"),
    [
        (["train", "--out", "x.json"], ExitCode.NOINPUT),
        (["evaluate"], ExitCode.NOINPUT),
        (
            [
                "train",
                *generated(1, 8, 1),
                "--method",
                "magic",
                "--out",
                "x.json",
            ],
            ExitCode.DATAERR,
        ),
        (
            [
                "evaluate",
                *generated(1, 8, 1),
                "--subjects",
                "x",
            ],
            ExitCode.DATAERR,
        ),
        (["evaluate", "--dataset", "mnist", "x.npz"], ExitCode.DATAERR),
        (
            [
                "evaluate",
                "--method",
                "dtw-baseline",
                *generated(1, 8, 1),
            ],
            ExitCode.USAGE,
        ),
        (
            [
                "evaluate",
                *generated(1, 8, 1),
                "--option",
                "n",
            ],
            ExitCode.DATAERR,
        ),
        (
            [
                "evaluate",
                *generated(1, 8, 1),
                "--adapt-reps",
                "0",
            ],
            ExitCode.DATAERR,
        ),
        (
            [
                "evaluate",
                *generated(1, 8, 1),
                "--templates",
                "/nonexistent.json",
            ],
            ExitCode.DATAERR,
        ),
    ],
)
def test_bad_invocations_have_clear_errors(
    argv: list[str],
    code: int,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Missing data, unknown names, malformed options: an error and its exit code."""
    monkeypatch.chdir(tmp_path)
    got, _, err = _run(capsys, *argv)
    assert got == int(code)
    assert "wristlinkd: error:" in err


def test_unwritable_output(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A model path that cannot be written is an error, after training."""
    code, _, err = _run(
        capsys,
        "train",
        *generated(1, 8, 1),
        "--method",
        "paper",
        "--out",
        str(tmp_path / "missing-dir" / "m.json"),
    )
    assert code == int(ExitCode.FAILURE)
    assert "cannot write" in err


TINY_SPOTTER = ("--option", "epochs=1", "--option", "copies=0",
                "--option", "negative_copies=0", "--option", "hidden=8")  # fmt: skip
SMALL = generated(2, 8, 2)


def _check_sweep(fig: dict[str, Any], thresholds: list[float], own: float) -> None:
    """The sweep is sorted; at the model's own threshold it is the evaluation."""
    sweep = fig["threshold_sweep"]
    assert [row["threshold"] for row in sweep] == thresholds
    at_own = next(row for row in sweep if row["threshold"] == own)
    assert at_own["accuracy"] == fig["accuracy"]
    assert at_own["false_negative_rate"] == fig["false_negative_rate"]
    fp = fig["false_positives_per_min"]
    assert at_own["false_positives_per_min"] == {k: round(v, 3) for k, v in fp.items()}
    # A higher threshold never detects more: misses only grow.
    missed = [row["false_negative_rate"] for row in sweep]
    assert missed == sorted(missed)
    assert missed[0] < missed[-1]


def test_evaluate_sweeps_thresholds_of_a_model_file(
    paper_model: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """--thresholds on one model: the trade-off table, and usage errors."""
    theta = json.loads(paper_model.read_text())["theta"]
    code, text, _ = _run(
        capsys, "evaluate", "--templates", str(paper_model), *SMALL,
        "--thresholds", f"0.2,{theta},0.95", "--json",
    )  # fmt: skip
    assert code == 0
    _check_sweep(json.loads(text), sorted([0.2, theta, 0.95]), own=theta)
    code, text, _ = _run(
        capsys, "evaluate", "--templates", str(paper_model), *SMALL,
        "--thresholds", "0.5,0.9",
    )  # fmt: skip
    assert code == 0
    assert "threshold  accuracy  missed  false positives / min" in text
    code, _, err = _run(capsys, "evaluate", *SMALL, "--plot-thresholds", "x.png")
    assert code == ExitCode.USAGE
    assert "--plot-thresholds needs --thresholds" in err
    for bad, says in (("0.5,nan", "finite"), ("1.5", "threshold 1.5")):
        code, _, err = _run(
            capsys, "evaluate", "--templates", str(paper_model), *SMALL,
            "--thresholds", bad,
        )  # fmt: skip
        assert code == ExitCode.DATAERR
        assert says in err


def test_spotter_trains_evaluates_cross_validates_and_benches(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """train, evaluate (--cv-subjects, --adapt-reps), bench matcher: spotter."""
    out = tmp_path / "s.json"
    code, text, _ = _run(
        capsys, "train", *SMALL, "--method", "spotter", *TINY_SPOTTER, "--out", str(out)
    )
    assert code == 0
    assert "spotter: 24 gesture recordings, 20 negatives" in text
    assert json.loads(out.read_text())["method"] == "spotter"
    code, text, _ = _run(
        capsys, "train", *SMALL, "--method", "spotter", *TINY_SPOTTER,
        "--option", "threshold=0.8", "--out", str(tmp_path / "t.json"), "--json",
    )  # fmt: skip
    assert code == 0
    summary = json.loads(text)
    assert summary["model"] == {"threshold": 0.8}
    assert summary["threshold_choice"] == {"chosen": 0.8, "rule": "given"}
    code, text, _ = _run(
        capsys, "evaluate", "--method", "spotter", "--templates", str(out), *SMALL,
        "--seed", "9", "--json",
    )  # fmt: skip
    assert code == 0
    fig = json.loads(text)
    assert fig["method"] == "spotter"
    assert fig["gestures"] == 24
    assert set(fig["false_positives_per_min"]) == {
        "generated-motion",
        "generated-negative",
    }
    plot = tmp_path / "sweep.png"
    default = SPOTTER_THRESHOLD
    code, text, _ = _run(
        capsys, "evaluate", "--method", "spotter", "--cv-subjects", "2", *SMALL,
        *TINY_SPOTTER, "--adapt-reps", "1", "--thresholds", f"0.99,{default},0.3",
        "--plot-thresholds", str(plot), "--json",
    )  # fmt: skip
    assert code == 0
    fig = json.loads(text)
    assert len(fig["folds"]) == 2
    # One person per fold's training: too few to choose, the default it is.
    assert fig["folds"][0]["model"] == {"threshold": default, "rate_hz": 50.0}
    assert fig["personalisation"][0]["people"] == 2
    _check_sweep(fig, sorted({0.3, default, 0.99}), own=default)
    assert plot.read_bytes().startswith(b"\x89PNG")
    argv = ["bench", "matcher", "--method", "spotter", "--model", str(out),
            "--samples", "2000", "--json"]  # fmt: skip
    code, text, _ = _run(capsys, *argv)
    assert code == 0
    fig = json.loads(text)
    assert fig["method"] == "spotter"
    assert fig["recogniser_us_per_input_sample"] > 0
    assert fig["probabilities_compared"] > 0
    assert fig["max_probability_difference"] < 1e-9
    code, text, _ = _run(capsys, *argv[:-1])
    assert code == 0
    assert "streamed = batch probabilities" in text


def test_cross_validation_refuses_a_recording_without_a_person(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A file whose person id is empty cannot be folded: exit 65, saying why."""
    rec = generate_session(np.random.default_rng(3), Person(), ["up", "left"])
    path = tmp_path / "anon.csv"
    path.write_text("# person:\n" + format_recording(rec))
    code, _, err = _run(
        capsys, "evaluate", "--method", "paper", "--cv-subjects", "2", str(path),
        *generated(2, 4, 1),
    )  # fmt: skip
    assert code == int(ExitCode.DATAERR) == 65
    assert "anon.csv has no person id" in err


def test_stats_summarises_generated_people(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """`stats --json` gives per-gesture and per-source figures; text without it."""
    argv = ["stats", *generated(2, 4, 1)]
    code, out, _ = _run(capsys, *argv, "--json")
    assert code == 0
    doc = json.loads(out)
    assert set(doc["gestures"]) == {
        "up", "down", "left", "right", "circle_cw", "circle_ccw",
    }  # fmt: skip
    assert set(doc["other_motion"]) == {"generated-motion", "generated-negative"}
    code, out, _ = _run(capsys, *argv)
    assert code == 0
    assert out.startswith("the spotter's gravity-aligned channels")
    assert "up: count 2" in out
    code, _, err = _run(capsys, "stats")
    assert code == ExitCode.NOINPUT
    assert "nothing to summarise" in err
    code, _, err = _run(capsys, "stats", "--dataset", "grwd", "/nonexistent.npz")
    assert code == ExitCode.DATAERR
