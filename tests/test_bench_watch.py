"""`wristlinkd bench watch` runs and reports every figure (no timing asserted)."""

from __future__ import annotations

import json

import pytest

from wristlinkd.cli import main


def test_bench_watch_reports_figures(capsys: pytest.CaptureFixture[str]) -> None:
    """The suite prints one JSON object with positive per-sample costs."""
    argv = ["--samples", "300", "--batch", "8", "--cold-calls", "20", "--json"]
    assert main(["bench", "watch", *argv]) == 0
    figures = json.loads(capsys.readouterr().out)
    for key in (
        "decode_json_us",
        "decode_binary_us",
        "decode_json_batch_us",
        "decode_binary_batch_us",
        "decode_udp_batch_us",
        "fusion_imufusion_us",
        "fusion_quaternion_us",
        "fusion_tilt_us",
        "decode_json_fast_us",
        "cold_decode_json_fast_us",
        "cold_decode_json_us",
        "cold_fusion_imufusion_us",
    ):
        assert figures[key] > 0.0, key
    assert figures["binary_bytes_per_sample"] < figures["json_bytes_per_sample"]
