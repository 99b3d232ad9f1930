"""``wristlinkd bench watches``: one pilot at 100 Hz, N observers and a dashboard.

For each N of ``--observers`` (default 0, 5, 20) a fresh simulator and
daemon (``[watch] max_peers`` = N + 1) run as in ``bench latency``: the
pilot teleoperates (tilts) at ``--rate`` over the watch WebSocket while N
more watches, connected after it and so admitted as observers, stream still
samples at ``--observer-rate`` (the daemon validates each and ignores it)
and receive every state push, and a dashboard reads ``/v1/live`` (the status
JSON ten times a second). Measured per N over ``--seconds``:

* ``cpu_us_per_sample``: the daemon's CPU above its own background with no
  watch, per pilot sample (so what the observers and the dashboard cost is
  in it);
* ``setpoint_latency_p99_ms``: exact, per pilot sample, arrival to the
  setpoint written (the daemon's ``GET /latency``, as ``bench latency``);
* ``rss_mb``;

each also as a ratio against the same run's N = 0 case, and
``largest_n_within_goal``: the largest N whose pilot p99 stays within the
goal (one period of the maximum setpoint rate + 2 ms).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import tempfile
import time
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from websockets.asyncio.client import connect
from websockets.exceptions import ConnectionClosed

from wristlinkd.bench.latency import (
    SETPOINT_SLACK_MS,
    TOKEN,
    daemon_config,
    fly_to_teleoperation,
    idle_cpu_ms_per_s,
    proc_usage,
)
from wristlinkd.learning.forearm import Person
from wristlinkd.scenario.latency import LatencyRecords, exact_quantile
from wristlinkd.scenario.motion import WatchMotion, personal_model
from wristlinkd.scenario.pilot import ScriptedPilot
from wristlinkd.scenario.processes import DaemonProcess, start_daemon, start_simulator

HELP = "one pilot at 100 Hz plus N observers and a dashboard: CPU, p99, RSS"


def _counts(text: str) -> list[int]:
    counts = [int(part) for part in text.split(",") if part.strip()]
    if not counts or min(counts) < 0 or max(counts) > 60:
        raise argparse.ArgumentTypeError("observer counts are 0..60, comma-separated")
    return counts


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the suite's options."""
    parser.add_argument(
        "--observers",
        type=_counts,
        default=[0, 5, 20],
        metavar="N,N,...",
        help="observer counts to run, each with a fresh daemon (default 0,5,20)",
    )
    parser.add_argument(
        "--seconds", type=float, default=20.0, help="measured teleoperation per N"
    )
    parser.add_argument("--rate", type=float, default=100.0, help="pilot rate, Hz")
    parser.add_argument(
        "--observer-rate",
        type=float,
        default=50.0,
        help="each observer's sample rate, Hz (default 50)",
    )
    parser.add_argument(
        "--max-setpoint-rate",
        type=float,
        default=50.0,
        help="[vehicle] max_setpoint_rate_hz for the run",
    )


async def _observe(pilot: ScriptedPilot, stop: asyncio.Event) -> None:
    while not stop.is_set():
        await pilot.still(0.2)


async def _dashboard(url: str, stop: asyncio.Event, counter: list[int]) -> None:
    with contextlib.suppress(ConnectionClosed, OSError):
        async with connect(url, max_size=None) as ws:
            while not stop.is_set():
                with contextlib.suppress(TimeoutError):
                    async with asyncio.timeout(0.5):
                        await ws.recv()
                        counter[0] += 1


async def _one(
    args: argparse.Namespace, n: int, model: Path, work: Path
) -> dict[str, float | int]:
    sim = await start_simulator("ardupilot", ready_delay_s=1.0)
    daemon: DaemonProcess | None = None
    try:
        config = daemon_config(
            sim.client_url, model, args.max_setpoint_rate, f"max_peers = {n + 1}"
        )
        daemon = await start_daemon(config, work)
        idle_ms_per_s, _ = await idle_cpu_ms_per_s(daemon)
        url = f"ws://127.0.0.1:{daemon.ports['ws']}/v1/watch"
        motion = WatchMotion(np.random.default_rng(3), Person(), rate_hz=args.rate)
        stop = asyncio.Event()
        async with contextlib.AsyncExitStack() as stack:
            pilot = await stack.enter_async_context(
                ScriptedPilot(url, TOKEN, motion, watch_id="pilot")
            )
            await fly_to_teleoperation(daemon, pilot)
            tasks = []
            for k in range(n):
                rng = np.random.default_rng(100 + k)
                watcher = await stack.enter_async_context(
                    ScriptedPilot(
                        url,
                        TOKEN,
                        WatchMotion(rng, Person(), rate_hz=args.observer_rate),
                        watch_id=f"observer-{k}",
                    )
                )
                tasks.append(asyncio.create_task(_observe(watcher, stop)))
            pushes = [0]
            live = f"ws://127.0.0.1:{daemon.ports['status']}/v1/live"
            tasks.append(asyncio.create_task(_dashboard(live, stop, pushes)))
            await pilot.still(1.0)  # everyone connected and streaming
            records = LatencyRecords()
            records.add(json.loads(await daemon.get(records.query())))
            records.clear()
            u0, s0, _ = proc_usage(daemon.pid)
            t0 = time.monotonic()
            i = 0
            while time.monotonic() - t0 < args.seconds:
                angle = 0.3 if i % 2 == 0 else -0.3
                await pilot.tilt(
                    roll_rad=angle, pitch_rad=angle / 2, ramp_s=0.6, hold_s=1.0
                )
                i += 1
            elapsed = time.monotonic() - t0
            u1, s1, rss_mb = proc_usage(daemon.pid)
            records.add(json.loads(await daemon.get(records.query())))
            stop.set()
            await asyncio.gather(*tasks)
            load = os.getloadavg()[0]
        latencies = records.setpoint_latencies_ms()
        samples = max(len(records.samples), 1)
        active_s = max(0.0, (u1 - u0) + (s1 - s0) - idle_ms_per_s * elapsed / 1000)
        return {
            "observers": n,
            "pilot_samples": len(records.samples),
            "dashboard_pushes": pushes[0],
            "cpu_us_per_sample": round(1e6 * active_s / samples, 1),
            "setpoint_latency_p99_ms": round(exact_quantile(latencies, 0.99), 2),
            "rss_mb": round(rss_mb, 1),
            "load_average": round(load, 2),
        }
    finally:
        if daemon is not None:
            await daemon.stop()
        await sim.stop()


async def _measure(args: argparse.Namespace, work: Path) -> dict[str, object]:
    model = work / "pilot-model.json"
    model.write_bytes(personal_model(Person()))
    runs = []
    for n in args.observers:
        runs.append(await _one(args, n, model, work / f"n{n}"))
    base = next((r for r in runs if r["observers"] == 0), runs[0])
    goal_ms = 1000.0 / args.max_setpoint_rate + SETPOINT_SLACK_MS
    for r in runs:
        for key in ("cpu_us_per_sample", "setpoint_latency_p99_ms", "rss_mb"):
            r[key + "_ratio"] = round(float(r[key]) / max(float(base[key]), 1e-9), 2)
    within = [
        int(r["observers"]) for r in runs if r["setpoint_latency_p99_ms"] <= goal_ms
    ]
    return {
        "pilot_rate_hz": args.rate,
        "observer_rate_hz": args.observer_rate,
        "seconds": args.seconds,
        "goal_p99_ms": round(goal_ms, 2),
        "runs": runs,
        "largest_n_within_goal": max(within) if within else None,
    }


def run(args: argparse.Namespace) -> Mapping[str, object]:
    """Run the rig once per observer count and return the figures."""
    with tempfile.TemporaryDirectory(prefix="wristlinkd-bench-") as tmp:
        return asyncio.run(_measure(args, Path(tmp)))


def render(figures: Mapping[str, object]) -> str:
    """Return the figures as a table."""
    f = figures
    lines = [
        f"watches: a pilot at {f['pilot_rate_hz']} Hz, N observers at "
        f"{f['observer_rate_hz']} Hz and a dashboard, {f['seconds']} s each; "
        f"pilot p99 goal {f['goal_p99_ms']} ms",
        "       N  CPU us/sample (x N=0)  setpoint p99 ms (x N=0)  RSS MB (x N=0)"
        "  load",
    ]
    runs = f["runs"]
    assert isinstance(runs, list)
    for r in runs:
        p99, p99_ratio = (
            r["setpoint_latency_p99_ms"],
            r["setpoint_latency_p99_ms_ratio"],
        )
        lines.append(
            f"  {r['observers']:>6}  {r['cpu_us_per_sample']:>8} "
            f"(x{r['cpu_us_per_sample_ratio']:<5})  {p99:>10} (x{p99_ratio:<5})"
            f"  {r['rss_mb']:>6} (x{r['rss_mb_ratio']:<4})  {r['load_average']}"
        )
    lines.append(f"  largest N within the goal: {f['largest_n_within_goal']}")
    return "\n".join(lines)
