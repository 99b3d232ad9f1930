"""`wristlinkd bench matcher` reports same-run figures (no timed assertions)."""

from __future__ import annotations

import json

import pytest

from wristlinkd.cli import main


def test_bench_matcher_json_has_the_figures(capsys: pytest.CaptureFixture[str]) -> None:
    """Both baselines' costs and ratios, and both agree with the incremental."""
    argv = ["bench", "matcher", "--method", "paper", "--samples", "300",
            "--naive-samples", "60", "--json"]  # fmt: skip
    assert main(argv) == 0
    fig = json.loads(capsys.readouterr().out)
    for key in ("incremental_us_per_sample", "naive_us_per_sample", "ratio",
                "vectorised_us_per_sample", "vectorised_ratio",
                "streams_at_100hz_per_core"):  # fmt: skip
        assert fig[key] > 0
    assert fig["vectorised_ratio"] == pytest.approx(
        fig["vectorised_us_per_sample"] / fig["incremental_us_per_sample"], rel=0.02
    )
    assert fig["scores_compared"] == (300 - 35 + 1) * 6
    assert fig["max_score_difference"] < 1e-9
    assert fig["n"] == 35
    assert fig["signals"] == 9
    assert fig["rho_compared"] > 0
    assert fig["max_rho_difference"] < 1e-9


def test_bench_matcher_text(capsys: pytest.CaptureFixture[str]) -> None:
    """Without --json the suite renders its figures as text."""
    argv = ["bench", "matcher", "--method", "paper", "--samples", "200",
            "--naive-samples", "50"]  # fmt: skip
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "vectorised" in out
    assert "corrcoef per pair" in out
