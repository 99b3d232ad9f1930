"""README's CPU and latency figures are the ones the bench commands wrote.

``docs/figures/bench-latency-{1,2,3}.json`` are three runs of ``wristlinkd
bench latency --json``, ``bench-latency-profile.json`` one of ``wristlinkd
bench latency --profile DIR --json`` and ``bench-watches.json`` one of
``wristlinkd bench watches --json``; the README section "CPU per sample and
latency" quotes them, row by row. They are figure records of
``scripts/figures`` (``docs/figures/figures.toml`` names their commands).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
FIGURES = ROOT / "docs" / "figures"

#: The per-stage budget the README states (us of daemon CPU per pilot sample).
BUDGET_US = {
    "websocket frames": 15,
    "decode and validate": 10,
    "peer policy": 2,
    "inbox": 2,
    "fusion": 6,
    "recognition": 25,
    "interaction and control law": 6,
    "control loop": 6,
    "setpoint out (MAVLink encode, send, flight log)": 8,
    "vehicle in (MAVLink parse, telemetry)": 8,
    "metrics, traces, latency records": 2,
    "downlink to watches": 2,
    "status and dashboard": 2,
    "event loop (asyncio)": 6,
}


def section() -> str:
    """Return the README's "CPU per sample and latency" section."""
    text = (ROOT / "README.md").read_text()
    return text.split("### CPU per sample and latency", 1)[1].split("\n## ", 1)[0]


def load(name: str) -> Any:
    """Return what the bench printed, from its figure record (scripts/figures)."""
    return json.loads((FIGURES / name).read_text())["output"]


def latency_row(run: int, f: dict[str, Any]) -> str:
    """Return the README's table row for one bench latency run."""
    return (
        f"| {run} | {f['load_average_start']} | {f['cpu_us_per_sample']} | "
        f"{f['baseline_wakeup_us_uvloop']} / {f['baseline_wakeup_us_asyncio']} | "
        f"{f['setpoint_latency_p50_ms']} / {f['setpoint_latency_p99_ms']} "
        f"({f['setpoint_latency_samples']}) | "
        f"{f['haptic_latency_p50_ms']} / {f['haptic_latency_p99_ms']} "
        f"({f['haptic_acks']}) | {f['baseline_loopback_p99_ms']} | "
        f"{f['wakeups_per_sample']} | {f['setpoints_on_arrival_share']} | "
        f"{f['rss_mb']} |"
    )


def test_the_three_latency_runs_are_quoted_with_their_spread() -> None:
    """Each run's row, and the CPU spread over the three, are the files' numbers."""
    text = section()
    assert "wristlinkd bench latency --json" in text
    runs = [load(f"bench-latency-{k}.json") for k in (1, 2, 3)]
    for k, figures in enumerate(runs, 1):
        assert latency_row(k, figures) in text, latency_row(k, figures)
    cpu = sorted(float(f["cpu_us_per_sample"]) for f in runs)
    assert f"{cpu[0]}-{cpu[2]} us per sample" in text
    wake = sorted(float(f["baseline_wakeup_us_uvloop"]) for f in runs)
    assert f"{wake[0]}-{wake[2]} us of CPU per wake-up" in " ".join(text.split())


def test_the_stage_breakdown_is_the_profile_run() -> None:
    """Every stage the profile measured is a row: its budget, then its figure."""
    text = section()
    assert "wristlinkd bench latency --profile DIR --json" in text
    profile = load("bench-latency-profile.json")
    stages = profile["stages_us_per_sample"]
    assert stages, "the profile run measured no stage"
    for stage, us in stages.items():
        row = f"| {stage} | {BUDGET_US.get(stage, 0)} | {us} |"
        assert row in text, row
    assert sum(BUDGET_US.values()) == 100
    user, system = (
        profile["cpu_user_us_per_sample"],
        profile["cpu_system_us_per_sample"],
    )
    assert f"{user} + {system} us" in text
    assert f"| total (py-spy spread) | 100 | {round(sum(stages.values()), 1)} |" in text


def test_the_watches_table_is_the_bench_watches_run() -> None:
    """One row per observer count, ratios to N = 0, and the largest N kept."""
    text = section()
    assert "wristlinkd bench watches --json" in text
    figures = load("bench-watches.json")
    for r in figures["runs"]:
        row = (
            f"| {r['observers']} | {r['cpu_us_per_sample']} "
            f"(x{r['cpu_us_per_sample_ratio']}) | {r['setpoint_latency_p99_ms']} "
            f"(x{r['setpoint_latency_p99_ms_ratio']}) | {r['rss_mb']} "
            f"(x{r['rss_mb_ratio']}) | {r['load_average']} |"
        )
        assert row in text, row
    assert f"largest N within the goal: {figures['largest_n_within_goal']}" in text


def test_the_cold_costs_are_the_bench_watch_run() -> None:
    """The warm and cold decode and fusion costs quoted are bench watch's."""
    w = load("bench-watch.json")
    text = " ".join(section().split())
    assert "wristlinkd bench watch --json" in text
    for quoted in (
        f"decoder at {w['decode_json_fast_us']:.2f} us warm and "
        f"{w['cold_decode_json_fast_us']:.1f} us cold",
        f"`decode_packet` {w['cold_decode_json_us']:.1f} us cold",
        f"fusion at {w['fusion_imufusion_us']:.2f} us warm and "
        f"{w['cold_fusion_imufusion_us']:.1f} us cold",
    ):
        assert quoted in text, quoted
