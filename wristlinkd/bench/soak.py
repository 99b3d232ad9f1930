"""``wristlinkd bench soak``: a long flight at 100 Hz; RSS and latency drift.

The daemon (a child process) flies the simulator for ``--minutes`` while a
scripted watch streams at ``--rate-hz`` with periodic gestures (Circle to
hover, Circle to fly again, every window). In each window of
``--window-s`` the pilot flies forearm steps (the end-to-end latency of
:mod:`wristlinkd.scenario.latency`) and the daemon's resident memory and
its own latency histogram are read. Drift is the slope of a least-squares
line through the windows, per hour. Not in CI: 30 minutes by default.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import tempfile
import time
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from wristlinkd.scenario.flights import to_teleoperation
from wristlinkd.scenario.latency import (
    histogram_quantile_s,
    metrics_histogram,
    step_latencies,
)
from wristlinkd.scenario.pilot import PilotError, ScriptedPilot
from wristlinkd.scenario.rig import Rig, RigSettings

HELP = "a long flight at 100 Hz with gestures: RSS and latency drift (not in CI)"

_LATENCY = "wristlinkd_setpoint_latency_seconds"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add this suite's arguments."""
    parser.add_argument("--minutes", type=float, default=30.0)
    parser.add_argument("--rate-hz", type=float, default=100.0, help="watch rate")
    parser.add_argument("--window-s", type=float, default=60.0)
    parser.add_argument("--steps", type=int, default=60, help="steps per window")
    parser.add_argument("--autopilot", default="ardupilot")
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument(
        "--dir", type=Path, help="keep the rig's files here, and figures.json"
    )


def run(args: argparse.Namespace) -> Mapping[str, object]:
    """Fly the soak; return the figures."""
    if args.dir is not None:
        args.dir.mkdir(parents=True, exist_ok=True)
        figures = asyncio.run(_soak(args, args.dir))
        (args.dir / "figures.json").write_text(json.dumps(figures, indent=2) + "\n")
        return figures
    with tempfile.TemporaryDirectory(prefix="wristlinkd-soak-") as d:
        return asyncio.run(_soak(args, Path(d)))


def _slope_per_hour(t_s: list[float], y: list[float]) -> float | None:
    """Return the Theil-Sen slope (the median of the pairwise slopes), per hour.

    Robust to a few windows the host disturbed (a least-squares line through
    one 300 ms p99 among 21 ms ones is a drift of the host, not the daemon).
    """
    t, v = np.asarray(t_s, dtype=float), np.asarray(y, dtype=float)
    i, j = np.triu_indices(len(t), k=1)
    dt = t[j] - t[i]
    keep = dt > 0
    if not keep.any():
        return None
    slope = float(np.median((v[j] - v[i])[keep] / dt[keep]))
    return round(slope * 3600.0, 3)


async def _gesture(pilot: ScriptedPilot, label: str, state: str) -> bool:
    """Perform one gesture; return whether the daemon took it (one try)."""
    try:
        await pilot.command(label, lambda p: p.state == state, state, attempts=1)
    except PilotError:
        return False
    return True


async def _soak(args: argparse.Namespace, directory: Path) -> dict[str, object]:
    settings = RigSettings(
        autopilot=args.autopilot,
        speedup=1.0,
        seed=args.seed,
        sections={"safety": {"land_after_s": 60.0}},
    )
    windows: list[dict[str, float]] = []
    gestures_tried = gestures_taken = unmatched = 0
    started = time.monotonic()
    end = started + args.minutes * 60.0
    async with Rig(directory, settings) as rig:
        d = rig.process
        motion = rig.motion(rate_hz=args.rate_hz)
        async with rig.pilot(motion=motion, keep_sent=10_000) as pilot:
            await to_teleoperation(pilot, rig.status)
            while time.monotonic() < end:
                t = time.monotonic() - started
                m0 = metrics_histogram(await d.metrics(), _LATENCY)
                steps = await step_latencies(rig, pilot, steps=args.steps)
                m1 = metrics_histogram(await d.metrics(), _LATENCY)
                unmatched += steps.unmatched
                for label, state in (
                    ("circle_ccw", "hovering"),
                    ("circle_cw", "teleoperated"),
                ):
                    gestures_tried += 1
                    if await _gesture(pilot, label, state):
                        gestures_taken += 1
                    else:
                        await to_teleoperation(pilot, rig.status)
                rest = args.window_s - (time.monotonic() - started - t)
                if rest > 0:
                    await pilot.still(rest)
                windows.append(
                    {
                        "t_s": round(t, 1),
                        "rss_mb": round((d.rss_kb() or 0) / 1024, 2),
                        "p50_ms": round(steps.quantile_s(0.5) * 1000, 2),
                        "p99_ms": round(steps.quantile_s(0.99) * 1000, 2),
                        "daemon_p99_ms": round(
                            histogram_quantile_s(m0, m1, 0.99) * 1000, 2
                        ),
                    }
                )
            status = await rig.status()
        crashes = int(not d.running) + int(bool(d.error_lines))
    t_s = [w["t_s"] for w in windows]
    return {
        "minutes": round((time.monotonic() - started) / 60.0, 1),
        "rate_hz": args.rate_hz,
        "windows": windows,
        "samples_accepted": status["watch"]["samples_accepted"],
        "samples_dropped": status["counters"]["samples_dropped"],
        "gestures_tried": gestures_tried,
        "gestures_taken": gestures_taken,
        "steps_unmatched": unmatched,
        "rss_mb_first": windows[0]["rss_mb"] if windows else None,
        "rss_mb_last": windows[-1]["rss_mb"] if windows else None,
        "rss_mb_max": max((w["rss_mb"] for w in windows), default=None),
        "rss_drift_mb_per_hour": _slope_per_hour(t_s, [w["rss_mb"] for w in windows]),
        "latency_p99_ms_median": _median([w["p99_ms"] for w in windows]),
        "latency_p99_ms_max": max((w["p99_ms"] for w in windows), default=None),
        "latency_p50_ms_median": _median([w["p50_ms"] for w in windows]),
        "latency_p50_drift_ms_per_hour": _slope_per_hour(
            t_s, [w["p50_ms"] for w in windows]
        ),
        "latency_p99_ms_first": windows[0]["p99_ms"] if windows else None,
        "latency_p99_ms_last": windows[-1]["p99_ms"] if windows else None,
        "latency_p99_drift_ms_per_hour": _slope_per_hour(
            t_s, [w["p99_ms"] for w in windows]
        ),
        "crashes": crashes,
    }


def _median(values: list[float]) -> float | None:
    return round(float(np.median(values)), 2) if values else None


def render(figures: Mapping[str, object]) -> str:
    """Return the figures as a table."""
    f = figures
    lines = [
        f"soak: {f['minutes']} min at {f['rate_hz']} Hz; gestures "
        f"{f['gestures_taken']}/{f['gestures_tried']} taken; crashes {f['crashes']}",
        f"  {'t s':>7} {'RSS MB':>8} {'p50 ms':>7} {'p99 ms':>7} {'daemon p99':>10}",
    ]
    windows = f["windows"]
    if isinstance(windows, list):
        for w in windows:
            lines.append(
                f"  {w['t_s']:>7} {w['rss_mb']:>8} {w['p50_ms']:>7} {w['p99_ms']:>7}"
                f" {w['daemon_p99_ms']:>10}"
            )
    lines.append(
        f"  RSS {f['rss_mb_first']} -> {f['rss_mb_last']} MB (max {f['rss_mb_max']}, "
        f"drift {f['rss_drift_mb_per_hour']} MB/h); step latency p99 "
        f"{f['latency_p99_ms_first']} -> {f['latency_p99_ms_last']} ms, median "
        f"{f['latency_p99_ms_median']}, max {f['latency_p99_ms_max']} (drift "
        f"{f['latency_p99_drift_ms_per_hour']} ms/h); p50 median "
        f"{f['latency_p50_ms_median']} ms (drift "
        f"{f['latency_p50_drift_ms_per_hour']} ms/h); drifts are Theil-Sen slopes"
    )
    lines.append(
        f"  samples accepted {f['samples_accepted']}, dropped "
        f"{f['samples_dropped']}; latency steps unmatched {f['steps_unmatched']}"
    )
    return "\n".join(lines)
