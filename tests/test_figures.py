"""The README's figures equal what their commands wrote (scripts/figures)."""

from __future__ import annotations

import importlib.machinery
import importlib.util
import json
import shlex
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
FIGURES = ROOT / "docs" / "figures"


def _load() -> ModuleType:
    loader = importlib.machinery.SourceFileLoader(
        "figures", str(ROOT / "scripts" / "figures")
    )
    spec = importlib.util.spec_from_loader("figures", loader)
    assert spec is not None
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    return module


figures = _load()


def test_the_readme_equals_its_render_from_the_json() -> None:
    """Every generated README block is its template filled from docs/figures."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    rendered = figures.render_readme(
        readme, figures.load_records(), figures.load_spec()
    )
    assert rendered == readme, "README differs from its figures: scripts/figures render"


def test_every_record_was_written_by_the_command_figures_toml_names() -> None:
    """A JSON whose command is not (or no longer) its figure's is stale."""
    spec = figures.load_spec()
    commands = {name: fig["command"] for name, fig in spec["figure"].items()}
    for name, record in figures.load_records().items():
        assert name in commands, (
            f"docs/figures/{name}.json is no figure in figures.toml"
        )
        assert record["command"] == commands[name], f"{name}.json: re-measure it"
        assert record["commit"] != "unknown"


def test_every_figure_command_is_a_valid_wristlinkd_command() -> None:
    """The commands parse with the real command line (no typo waits hours)."""
    from wristlinkd.cli import build_parser

    spec = figures.load_spec()
    variables = {**spec["variables"], "DATASETS": "d", "FIGURES": "f"}
    parser = build_parser()
    for fig in spec["figure"].values():
        args = parser.parse_args(shlex.split(figures.expand(fig["command"], variables)))
        assert args.json


RECORDS: dict[str, dict[str, Any]] = {
    "cv": {
        "command": "evaluate ...",
        "commit": "abc",
        "measured_utc": "2025-01-01T00:00:00Z",
        "seconds": 75.0,
        "output": {
            "accuracy": 0.8996,
            "gestures": 2097,
            "false_positives_per_min": {"geotec": 0.0238, "grwd-negative": 1.98},
            "folds": [{"accuracy": 0.837}, {"accuracy": 0.955}, {"accuracy": 0.9}],
            "threshold_sweep": [
                {"threshold": 0.5, "accuracy": 0.9},
                {"threshold": 0.7, "accuracy": 0.88},
            ],
            "personalisation": [
                {"reps": 3, "adapted": 0.68},
                {"reps": 9, "adapted": 0.8},
            ],
        },
    }
}


@pytest.mark.parametrize(
    ("placeholder", "text"),
    [
        ("cv.accuracy|pct:.1f", "90.0"),
        ("cv.gestures", "2097"),
        ("cv.false_positives_per_min.geotec:.3f", "0.024"),
        ("cv.false_positives_per_min.grwd-negative", "1.98"),
        ("cv.folds[*].accuracy|min|pct:.1f", "83.7"),
        ("cv.folds[*].accuracy|max|pct:.1f", "95.5"),
        ("cv.folds[*].accuracy|len", "3"),
        ("cv.folds[1].accuracy", "0.955"),
        ("cv.threshold_sweep[threshold=0.7].accuracy|pct:.1f", "88.0"),
        ("cv.personalisation[reps=9].adapted", "0.8"),
        ("cv.personalisation[reps=9&adapted=0.8].reps", "9"),
        ("cv.personalisation[*].adapted|all|yesno", "yes"),
        ("cv@seconds|minutes:.2f", "1.25"),
        ("cv@commit", "abc"),
    ],
)
def test_placeholders_resolve(placeholder: str, text: str) -> None:
    """Paths, selections, wildcards, filters and format specs."""
    assert figures.render_value(placeholder, RECORDS) == text


@pytest.mark.parametrize(
    "placeholder",
    [
        "nope.accuracy",
        "cv.missing",
        "cv.folds[*].accuracy",
        "cv.threshold_sweep[threshold=0.9].accuracy",
        "cv.accuracy|wat",
        "cv@nothing",
        "cv.accuracy:d",
        "cv.accuracy junk",
        "cv.accuracy[0]",
    ],
)
def test_bad_placeholders_say_which(placeholder: str) -> None:
    """A reference that does not resolve is a FigureError naming it."""
    with pytest.raises(figures.FigureError):
        figures.render_value(placeholder, RECORDS)


def test_blocks_render_from_their_templates(tmp_path: Path) -> None:
    """Only the text between the markers is replaced; the rest stays."""
    (tmp_path / "t.md").write_text(
        "accuracy {{cv.accuracy|pct:.1f}} %\n{{commands}}\n{{provenance}}\n"
    )
    spec = {"figure": {"cv": {"command": "evaluate --json"}}}
    readme = "intro\n<!-- figures: t.md -->\nold\n<!-- end figures -->\noutro\n"
    out = figures.render_readme(readme, RECORDS, spec, tmp_path)
    assert out == (
        "intro\n<!-- figures: t.md -->\naccuracy 90.0 %\n"
        "wristlinkd evaluate --json  # -> docs/figures/cv.json\n"
        "| figure | commit | measured (UTC) | minutes |\n|---|---|---|---|\n"
        "| `cv` | abc | 2025-01-01T00:00:00Z | 1 |\n"
        "<!-- end figures -->\noutro\n"
    )


def test_text_placeholders_render_with_the_commands_own_function() -> None:
    """{{text:...}} gives what the command prints from the kept figures."""
    from wristlinkd.bench.matcher import render

    out = {
        "method": "spotter", "gestures": 6, "window_s": 1.6, "rate_hz": 50.0,
        "hidden": [128, 128], "evaluations_per_s": 10.0,
        "recogniser_us_per_input_sample": 11.0, "streams_at_100hz_per_core": 909.1,
        "max_probability_difference": 1e-13, "probabilities_compared": 10,
    }  # fmt: skip
    records = {"b": {**RECORDS["cv"], "output": out}}
    body = "text:wristlinkd.bench.matcher.render:b"
    assert figures.render_text(body, records) == render(out)
    with pytest.raises(figures.FigureError, match="no function"):
        figures.render_text("text:wristlinkd.nothing.render:b", records)
    with pytest.raises(figures.FigureError, match="no docs/figures"):
        figures.render_text("text:wristlinkd.bench.matcher.render:c", records)


def test_variables_expand_and_unknown_ones_are_errors() -> None:
    """$ALL expands through $G; an unknown variable is a FigureError."""
    assert figures.expand("x $ALL", {"ALL": "--d $G", "G": "g.npz"}) == "x --d g.npz"
    with pytest.raises(figures.FigureError, match="NOPE"):
        figures.expand("$NOPE", {})


def test_records_are_json_with_an_output(tmp_path: Path) -> None:
    """load_records reads NAME.json; a file without 'output' is refused."""
    (tmp_path / "a.json").write_text(json.dumps(RECORDS["cv"]))
    assert figures.load_records(tmp_path)["a"]["output"]["gestures"] == 2097
    (tmp_path / "b.json").write_text("{}")
    with pytest.raises(figures.FigureError, match=r"b\.json"):
        figures.load_records(tmp_path)


def test_measure_runs_the_command_and_keeps_its_output(tmp_path: Path) -> None:
    """measure writes NAME.json (command, commit, time, output); a failing
    command leaves no file and makes the exit code 1."""
    command = (
        "evaluate --method paper --generated 1 --generated-reps $REPS "
        "--generated-motion-s 4 --json"
    )
    spec = {
        "variables": {"REPS": "1"},
        "figure": {"gen": {"command": command}, "bad": {"command": "evaluate --json"}},
    }
    assert figures.measure(["gen"], tmp_path, tmp_path, spec) == 0
    record = json.loads((tmp_path / "gen.json").read_text())
    assert record["command"] == command
    assert record["commit"]
    assert record["seconds"] > 0
    assert record["output"]["gestures"] == 6
    assert figures.render_value("gen.gestures", {"gen": record}) == "6"
    assert figures.measure(["bad"], tmp_path, tmp_path, spec) == 1
    assert not (tmp_path / "bad.json").exists()
    with pytest.raises(figures.FigureError, match="nope"):
        figures.measure(["nope"], tmp_path, tmp_path, spec)


def test_the_default_spotter_threshold_is_the_measured_nested_choice() -> None:
    """SPOTTER_THRESHOLD is what `train-spotter` chose on every person."""
    from wristlinkd.learning.methods import SPOTTER_THRESHOLD, SPOTTER_THRESHOLD_GRID

    record = json.loads((FIGURES / "train-spotter.json").read_text())
    choice = record["output"]["threshold_choice"]
    assert choice["chosen"] == SPOTTER_THRESHOLD
    assert [c["threshold"] for c in choice["curve"]] == list(SPOTTER_THRESHOLD_GRID)
