"""``wristlinkd bench latency``: daemon + simulator + watch on loopback at 100 Hz.

Everything is real and separate: the simulator and the daemon are child
processes, the scripted watch streams 100 samples a second over the watch
WebSocket from this process, teleoperating (tilts) and performing gestures.
The daemon measures, in its Prometheus histograms:

* setpoint latency: a watch sample's arrival (stamped by the watch server on
  receipt) to the setpoint that reflects it leaving (the synchronous
  ``stream()`` that writes the MAVLink frame to the socket);
* haptic latency: the gesture-completing sample's arrival to the ack cue
  being handed to the watch server.

Quantiles come from the histogram buckets (0.5 ms wide up to 30 ms) by
linear interpolation, as Prometheus' ``histogram_quantile`` does. CPU per
sample (above the daemon's CPU with no watch connected, measured first) and RSS
come from ``/proc/PID`` of the daemon. The same-run baseline is
the period of the maximum setpoint rate (a fresh sample waits at most one
period for its tick by design): the goals are p99 <= that period + 2 ms for
setpoints and p99 <= 5 ms for the haptic ack.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import re
import tempfile
import time
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from wristlinkd.core.forearm import Person
from wristlinkd.scenario.latency import histogram_quantile_s, metrics_histogram
from wristlinkd.scenario.motion import WatchMotion, personal_model
from wristlinkd.scenario.pilot import ScriptedPilot
from wristlinkd.scenario.processes import start_daemon, start_simulator

HELP = "setpoint and haptic latency, CPU per sample and RSS of the running daemon"

TOKEN = "bench-latency-token"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the suite's options."""
    parser.add_argument(
        "--seconds",
        type=float,
        default=30.0,
        help="how long to measure in teleoperation (default 30)",
    )
    parser.add_argument(
        "--rate", type=float, default=100.0, help="watch sample rate, Hz"
    )
    parser.add_argument(
        "--max-setpoint-rate",
        type=float,
        default=50.0,
        help="[vehicle] max_setpoint_rate_hz for the run",
    )


def _count(
    scrapes: tuple[list[tuple[float, float]], list[tuple[float, float]]],
) -> float:
    """Return how many observations a histogram gained between two scrapes."""
    before, after = scrapes
    return (after[-1][1] if after else 0.0) - (before[-1][1] if before else 0.0)


def _counter(text: str, name: str) -> float:
    match = re.search(rf"^{name}_total (\S+)$", text, re.M)
    return float(match.group(1)) if match else 0.0


def _proc(pid: int) -> tuple[float, float]:
    """Return (cpu seconds, rss MB) of a process."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    ticks = os.sysconf("SC_CLK_TCK")
    cpu_s = (int(fields[11]) + int(fields[12])) / ticks
    rss_kb = next(
        int(line.split()[1])
        for line in Path(f"/proc/{pid}/status").read_text().splitlines()
        if line.startswith("VmRSS:")
    )
    return cpu_s, rss_kb / 1024.0


async def _measure(args: argparse.Namespace, work: Path) -> dict[str, object]:
    sim = await start_simulator("ardupilot", ready_delay_s=1.0)
    daemon = None
    try:
        model = work / "pilot-model.json"
        model.write_bytes(personal_model(Person()))
        config = f"""
[watch]
websocket = "127.0.0.1:0"
udp = "127.0.0.1:0"
http = "127.0.0.1:0"
token = "{TOKEN}"
[vehicle]
autopilot = "ardupilot"
url = "{sim.client_url}"
max_setpoint_rate_hz = {args.max_setpoint_rate}
[status]
listen = "127.0.0.1:0"
[recognition]
method = "correlation"
model = "{model}"
"""
        daemon = await start_daemon(config, work)
        # The daemon's own background (vehicle telemetry, 20 Hz ticks), no watch.
        await asyncio.sleep(1.0)
        idle0, _ = _proc(daemon.pid)
        await asyncio.sleep(5.0)
        idle_ms_per_s = (_proc(daemon.pid)[0] - idle0) * 1000.0 / 5.0
        motion = WatchMotion(np.random.default_rng(3), Person(), rate_hz=args.rate)
        url = f"ws://127.0.0.1:{daemon.ports['ws']}/v1/watch"
        async with ScriptedPilot(url, TOKEN, motion) as pilot:
            ready = False
            while not ready:
                await pilot.still(0.2)
                ready = b'"ready": true' in await daemon.get("/status")
            await pilot.command("up", lambda p: p.state == "hovering", "takeoff")
            await pilot.until_state("hovering", 60.0)
            await pilot.command(
                "circle_cw", lambda p: p.state == "teleoperated", "teleop"
            )
            before = (await daemon.get("/metrics")).decode()
            cpu0, _ = _proc(daemon.pid)
            t0 = time.monotonic()
            i = 0
            while time.monotonic() - t0 < args.seconds:
                # Tilts stream setpoints; a Right (flips are off) is acked and refused.
                angle = 0.3 if i % 2 == 0 else -0.3
                await pilot.tilt(
                    roll_rad=angle, pitch_rad=angle / 2, ramp_s=0.6, hold_s=1.0
                )
                await pilot.gesture("right")
                await pilot.still(1.2)
                i += 1
            elapsed = time.monotonic() - t0
            after = (await daemon.get("/metrics")).decode()
            cpu1, rss_mb = _proc(daemon.pid)
        samples = _counter(after, "wristlinkd_samples") - _counter(
            before, "wristlinkd_samples"
        )
        sp_name = "wristlinkd_setpoint_latency_seconds"
        hp_name = "wristlinkd_haptic_ack_latency_seconds"
        sp = (metrics_histogram(before, sp_name), metrics_histogram(after, sp_name))
        hp = (metrics_histogram(before, hp_name), metrics_histogram(after, hp_name))
        period_ms = 1000.0 / args.max_setpoint_rate
        setpoint_p99 = 1000.0 * histogram_quantile_s(*sp, 0.99)
        haptic_p99 = 1000.0 * histogram_quantile_s(*hp, 0.99)
        setpoint_p50 = 1000.0 * histogram_quantile_s(*sp, 0.5)
        haptic_p50 = 1000.0 * histogram_quantile_s(*hp, 0.5)
        return {
            "watch_rate_hz": args.rate,
            "seconds": round(elapsed, 1),
            "samples": int(samples),
            "setpoints": int(
                _counter(after, "wristlinkd_setpoints")
                - _counter(before, "wristlinkd_setpoints")
            ),
            "setpoint_latency_p50_ms": round(setpoint_p50, 2),
            "setpoint_latency_p99_ms": round(setpoint_p99, 2),
            "haptic_acks": int(_count(hp)),
            "haptic_latency_p50_ms": round(haptic_p50, 2),
            "haptic_latency_p99_ms": round(haptic_p99, 2),
            # CPU above the daemon's watch-less background, per watch sample.
            "cpu_us_per_sample": round(
                1e6
                * max(0.0, (cpu1 - cpu0) - idle_ms_per_s * elapsed / 1000.0)
                / max(samples, 1),
                1,
            ),
            "cpu_idle_ms_per_s": round(idle_ms_per_s, 1),
            "rss_mb": round(rss_mb, 1),
            "baseline_max_rate_period_ms": round(period_ms, 2),
            "setpoint_p99_over_goal": round(setpoint_p99 / (period_ms + 2.0), 2),
            "haptic_p99_over_goal": round(haptic_p99 / 5.0, 2),
        }
    finally:
        if daemon is not None:
            await daemon.stop()
        await sim.stop()


def run(args: argparse.Namespace) -> Mapping[str, object]:
    """Run the rig and return the figures."""
    with tempfile.TemporaryDirectory(prefix="wristlinkd-bench-") as tmp:
        return asyncio.run(_measure(args, Path(tmp)))


def render(figures: Mapping[str, object]) -> str:
    """Return the figures as a table."""
    f = figures
    head = (
        f"latency: daemon + simulator + watch at {f['watch_rate_hz']} Hz for "
        f"{f['seconds']} s ({f['samples']} samples, {f['setpoints']} setpoints, "
        f"{f['haptic_acks']} acks)"
    )
    rows = [
        (
            "setpoint",
            "setpoint_latency",
            f"{f['baseline_max_rate_period_ms']} + 2 ms",
            "setpoint_p99_over_goal",
        ),
        ("haptic ack", "haptic_latency", "5 ms", "haptic_p99_over_goal"),
    ]
    lines = [head]
    for label, key, goal, ratio in rows:
        p50, p99 = f[key + "_p50_ms"], f[key + "_p99_ms"]
        lines.append(
            f"  {label:<10} p50 {p50:>7} ms  p99 {p99:>7} ms"
            f"  goal p99 <= {goal} (ratio {f[ratio]})"
        )
    lines.append(
        f"  daemon CPU {f['cpu_us_per_sample']} us per sample "
        f"({f['cpu_idle_ms_per_s']} ms/s without a watch), RSS {f['rss_mb']} MB"
    )
    return "\n".join(lines)
