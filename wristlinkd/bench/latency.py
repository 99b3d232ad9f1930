"""``wristlinkd bench latency``: daemon + simulator + watch on loopback at 100 Hz.

Everything is real and separate: the simulator and the daemon are child
processes, the scripted watch streams 100 samples a second over the watch
WebSocket from this process (one JSON ``imu`` text frame per sample),
teleoperating (tilts, with a Right now and then, acked and refused since
flips are off) for ``--seconds``, then performing Rights until ``--acks``
acknowledgements have come back.

Latencies are exact: every observation is kept, and quantiles are order
statistics of them (linear between the two nearest, as ``numpy.percentile``),
never interpolated inside histogram buckets. Both ends are stamped with
``CLOCK_MONOTONIC``, which the daemon (its event loop's clock) and this
process share:

* setpoint latency, per pilot sample: its arrival (stamped by the watch
  server on receipt) to the moment the setpoint that reflects it had been
  written (``stream()`` returned, the MAVLink frame handed to the socket),
  read from the daemon's ``GET /latency`` records;
* haptic latency, per acknowledgement: the gesture-completing sample's
  arrival at the daemon to the ack arriving at the watch (this process),
  so it includes the downlink WebSocket frame; ``--acks`` (>= 100 by
  default) of them, so the p99 is a p99.

The same-run baselines are measured alongside, under the same machine load:
a MAVLink frame's trip on loopback, encoded with pymavlink, sent over UDP
and decoded on arrival in this process, once per setpoint period; and what
one wake-up costs an idle process here and now (two child processes, on the
standard asyncio loop and on uvloop, receiving one datagram per watch sample
period: their CPU per datagram), the floor under ``cpu_us_per_sample``. The goals
stay the design's: a fresh sample waits at most one period of the maximum
setpoint rate for its tick, so setpoint p99 <= that period + 2 ms, and the
haptic ack's p99 <= 5 ms.

CPU per sample is the daemon's CPU above its own background with no watch
connected (measured first, for 5 s), per pilot sample, from ``/proc/PID``,
split into user and system time; RSS likewise. The load average at the start
and the end is printed with the figures: on a shared machine latency depends
on it, and so does CPU time (a process woken 200 times a second finds its
caches cold when other work ran in between).

``--profile DIR`` also samples the daemon with py-spy (from outside, at
250 Hz, not pausing it) for the measured window, keeps the raw stacks in
``DIR/daemon.pyspy.txt`` and spreads the window's CPU per sample (user +
system, background included) over the stages of the hot path
(:mod:`wristlinkd.bench.stages`): ``stages_us_per_sample``.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import re
import shutil
import signal
import sys
import tempfile
import time
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from wristlinkd.bench import BenchUnavailable
from wristlinkd.bench.stages import breakdown
from wristlinkd.core.protocol import Haptic
from wristlinkd.learning.forearm import Person
from wristlinkd.scenario.latency import (
    LatencyRecords,
    LoopbackMavlink,
    WakeupBaseline,
    exact_quantile,
    match_acks,
)
from wristlinkd.scenario.motion import WatchMotion, personal_model
from wristlinkd.scenario.pilot import ScriptedPilot
from wristlinkd.scenario.processes import DaemonProcess, start_daemon, start_simulator

HELP = "setpoint and haptic latency, CPU per sample and RSS of the running daemon"

TOKEN = "bench-latency-token"
#: Goals (module docstring): setpoint p99 <= period + this; haptic ack p99.
SETPOINT_SLACK_MS = 2.0
HAPTIC_GOAL_MS = 5.0
#: The daemon's latency records are read this often (its rings hold minutes).
_POLL_S = 10.0
#: A setpoint written this soon after the newest sample it reflects ran on
#: that sample's arrival (a tick of its own would wait for its timer).
_ON_ARRIVAL_S = 0.001


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the suite's options."""
    parser.add_argument(
        "--seconds",
        type=float,
        default=30.0,
        help="how long to teleoperate before the acks (default 30)",
    )
    parser.add_argument(
        "--acks",
        type=int,
        default=100,
        help="haptic acknowledgements to collect, at least (default 100)",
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
    parser.add_argument(
        "--profile",
        metavar="DIR",
        type=Path,
        help="also sample the daemon with py-spy; stacks and stages into DIR",
    )


def _counter(text: str, name: str) -> float:
    match = re.search(rf"^{name}_total (\S+)$", text, re.M)
    return float(match.group(1)) if match else 0.0


def proc_usage(pid: int) -> tuple[float, float, float]:
    """Return (user cpu seconds, system cpu seconds, rss MB) of a process."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    ticks = os.sysconf("SC_CLK_TCK")
    rss_kb = next(
        int(line.split()[1])
        for line in Path(f"/proc/{pid}/status").read_text().splitlines()
        if line.startswith("VmRSS:")
    )
    return int(fields[11]) / ticks, int(fields[12]) / ticks, rss_kb / 1024.0


def daemon_config(
    sim_url: str, model: Path, max_setpoint_rate_hz: float, extra: str = ""
) -> str:
    """Return the bench daemon's configuration (every listener on loopback)."""
    return f"""
[watch]
websocket = "127.0.0.1:0"
udp = "127.0.0.1:0"
http = "127.0.0.1:0"
token = "{TOKEN}"
{extra}
[vehicle]
autopilot = "ardupilot"
url = "{sim_url}"
max_setpoint_rate_hz = {max_setpoint_rate_hz}
[status]
listen = "127.0.0.1:0"
[recognition]
method = "correlation"
model = "{model}"
"""


def proc_sleeps(pid: int) -> int:
    """Return how often a process has gone to sleep (its voluntary context
    switches, all threads): each is a wake-up later."""
    total = 0
    for task in Path(f"/proc/{pid}/task").iterdir():
        for line in (task / "status").read_text().splitlines():
            if line.startswith("voluntary_ctxt_switches:"):
                total += int(line.split()[1])
    return total


async def idle_cpu_ms_per_s(
    daemon: DaemonProcess, seconds: float = 5.0
) -> tuple[float, float]:
    """Return the daemon's CPU (ms per s) and wake-ups per s with no watch:
    its own background."""
    await asyncio.sleep(1.0)
    u0, s0, _ = proc_usage(daemon.pid)
    w0 = proc_sleeps(daemon.pid)
    await asyncio.sleep(seconds)
    u1, s1, _ = proc_usage(daemon.pid)
    w1 = proc_sleeps(daemon.pid)
    return (u1 - u0 + s1 - s0) * 1000.0 / seconds, (w1 - w0) / seconds


def on_arrival_share(samples: list[tuple[float, float]], within_s: float) -> float:
    """Return the share of setpoints written within ``within_s`` of the
    newest sample they reflect: the ticks that ran on a sample's arrival,
    not on a wake-up of their own."""
    newest: dict[float, float] = {}
    for arrived, written in samples:
        newest[written] = max(arrived, newest.get(written, -math.inf))
    if not newest:
        return math.nan
    near = sum(1 for written, arrived in newest.items() if written - arrived < within_s)
    return near / len(newest)


async def fly_to_teleoperation(daemon: DaemonProcess, pilot: ScriptedPilot) -> None:
    """Wait for the vehicle, Up, wait for the hover, Circle."""
    ready = False
    while not ready:
        await pilot.still(0.2)
        ready = b'"ready": true' in await daemon.get("/status")
    await pilot.command("up", lambda p: p.state == "hovering", "takeoff")
    await pilot.until_state("hovering", 60.0)
    await pilot.command("circle_cw", lambda p: p.state == "teleoperated", "teleop")


async def _read_latency(daemon: DaemonProcess, records: LatencyRecords) -> None:
    records.add(json.loads(await daemon.get(records.query())))


def py_spy() -> str:
    """Return the py-spy executable (next to this Python, or on PATH).

    Raises:
        BenchUnavailable: it is not installed.
    """
    here = Path(sys.executable).with_name("py-spy")
    found = str(here) if here.exists() else shutil.which("py-spy")
    if found is None:
        raise BenchUnavailable(
            "--profile needs py-spy: pip install py-spy (it attaches to the "
            "daemon with ptrace: run as the daemon's user or root)"
        )
    return found


async def start_profile(pid: int, out: Path) -> asyncio.subprocess.Process:
    """Start sampling ``pid`` with py-spy into ``out`` (stop it with SIGINT)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    return await asyncio.create_subprocess_exec(
        py_spy(),
        "record",
        "--pid",
        str(pid),
        "--rate",
        "250",
        "--nonblocking",
        "--gil",
        "--format",
        "raw",
        "--output",
        str(out),
        stdout=asyncio.subprocess.DEVNULL,
        stderr=asyncio.subprocess.DEVNULL,
    )


async def stop_profile(process: asyncio.subprocess.Process) -> None:
    """Stop py-spy; it writes its output on SIGINT."""
    if process.returncode is None:
        process.send_signal(signal.SIGINT)
    try:
        await asyncio.wait_for(process.wait(), 30.0)
    except TimeoutError:
        process.kill()
        await process.wait()


def _ms(value: float) -> float | None:
    return None if value != value else round(value, 2)  # NaN: nothing observed


async def _measure(args: argparse.Namespace, work: Path) -> dict[str, object]:
    sim = await start_simulator("ardupilot", ready_delay_s=1.0)
    daemon = None
    try:
        model = work / "pilot-model.json"
        model.write_bytes(personal_model(Person()))
        daemon = await start_daemon(
            daemon_config(sim.client_url, model, args.max_setpoint_rate), work
        )
        if args.profile is not None:
            py_spy()  # fail before the run, not after it
        idle_ms_per_s, idle_wakeups_per_s = await idle_cpu_ms_per_s(daemon)
        motion = WatchMotion(np.random.default_rng(3), Person(), rate_hz=args.rate)
        url = f"ws://127.0.0.1:{daemon.ports['ws']}/v1/watch"
        period_s = 1.0 / args.max_setpoint_rate
        async with ScriptedPilot(url, TOKEN, motion) as pilot:
            await fly_to_teleoperation(daemon, pilot)
            records = LatencyRecords()
            await _read_latency(daemon, records)
            records.clear()  # from now on
            before = (await daemon.get("/metrics")).decode()
            load_start = os.getloadavg()[0]
            profiler = None
            if args.profile is not None:
                profiler = await start_profile(
                    daemon.pid, args.profile / "daemon.pyspy.txt"
                )
            u0, s0, _ = proc_usage(daemon.pid)
            w0 = proc_sleeps(daemon.pid)
            t0 = time.monotonic()
            polled = t0
            async with (
                LoopbackMavlink(period_s) as loopback,
                WakeupBaseline(1.0 / args.rate) as wakeup,
            ):
                i = 0
                while time.monotonic() - t0 < args.seconds:
                    # Tilts stream setpoints; a Right (flips off) is acked, refused.
                    angle = 0.3 if i % 2 == 0 else -0.3
                    await pilot.tilt(
                        roll_rad=angle, pitch_rad=angle / 2, ramp_s=0.6, hold_s=1.0
                    )
                    await pilot.gesture("right")
                    await pilot.still(1.2)
                    i += 1
                attempts = 0
                while len(records.acks) < args.acks and attempts < 3 * args.acks:
                    await pilot.gesture("right")
                    await pilot.still(0.6)
                    attempts += 1
                    if attempts % 5 == 0 or time.monotonic() - polled > _POLL_S:
                        await _read_latency(daemon, records)
                        polled = time.monotonic()
                await pilot.still(0.2)  # the last ack's trip back
                elapsed = time.monotonic() - t0
                u1, s1, rss_mb = proc_usage(daemon.pid)
                w1 = proc_sleeps(daemon.pid)
                if profiler is not None:
                    await stop_profile(profiler)
                after = (await daemon.get("/metrics")).decode()
                await _read_latency(daemon, records)
                load_end = os.getloadavg()[0]
            acks_received = [
                r.at
                for r in pilot.received
                if isinstance(r.message, Haptic)
                and r.message.kind == "ack"
                and r.at >= t0
            ]
        samples = _counter(after, "wristlinkd_samples") - _counter(
            before, "wristlinkd_samples"
        )
        setpoint_ms = records.setpoint_latencies_ms()
        ack_ms = match_acks(records.acks, acks_received)
        daemon_ack_ms = [1000.0 * (h - a) for a, h in records.acks]
        cpu_s = (u1 - u0) + (s1 - s0)
        active_s = max(0.0, cpu_s - idle_ms_per_s * elapsed / 1000.0)
        per_sample = 1e6 / max(samples, 1.0)
        period_ms = 1000.0 * period_s
        setpoint_p99 = exact_quantile(setpoint_ms, 0.99)
        haptic_p99 = exact_quantile(ack_ms, 0.99)
        profile: dict[str, object] = {}
        if args.profile is not None:
            stacks = (args.profile / "daemon.pyspy.txt").read_text().splitlines()
            profile = breakdown(stacks, (cpu_s * per_sample))
        return {
            "watch_rate_hz": args.rate,
            "seconds": round(elapsed, 1),
            "samples": int(samples),
            "setpoints": int(
                _counter(after, "wristlinkd_setpoints")
                - _counter(before, "wristlinkd_setpoints")
            ),
            "setpoint_latency_samples": len(setpoint_ms),
            "setpoint_latency_p50_ms": _ms(exact_quantile(setpoint_ms, 0.5)),
            "setpoint_latency_p99_ms": _ms(setpoint_p99),
            "setpoint_latency_max_ms": _ms(exact_quantile(setpoint_ms, 1.0)),
            "haptic_acks": len(ack_ms),
            "haptic_latency_p50_ms": _ms(exact_quantile(ack_ms, 0.5)),
            "haptic_latency_p99_ms": _ms(haptic_p99),
            "haptic_daemon_p99_ms": _ms(exact_quantile(daemon_ack_ms, 0.99)),
            "latency_records_lost": records.lost,
            "baseline_loopback_frames": len(loopback.latencies_ms),
            "baseline_loopback_p50_ms": _ms(exact_quantile(loopback.latencies_ms, 0.5)),
            "baseline_loopback_p99_ms": _ms(
                exact_quantile(loopback.latencies_ms, 0.99)
            ),
            "max_rate_period_ms": round(period_ms, 2),
            "setpoint_p99_over_goal": _ms(
                setpoint_p99 / (period_ms + SETPOINT_SLACK_MS)
            ),
            "haptic_p99_over_goal": _ms(haptic_p99 / HAPTIC_GOAL_MS),
            # CPU above the daemon's watch-less background, per pilot sample.
            "cpu_us_per_sample": round(active_s * per_sample, 1),
            "cpu_user_us_per_sample": round((u1 - u0) * per_sample, 1),
            "cpu_system_us_per_sample": round((s1 - s0) * per_sample, 1),
            "cpu_idle_ms_per_s": round(idle_ms_per_s, 1),
            # What one wake-up of an idle process costs here and now, per loop.
            "baseline_wakeup_us_asyncio": round(
                wakeup.us_per_wakeup.get("asyncio", 0.0), 1
            ),
            "baseline_wakeup_us_uvloop": round(
                wakeup.us_per_wakeup.get("uvloop", 0.0), 1
            ),
            # Wake-ups (sleeps) per pilot sample, and the background's per s.
            "wakeups_per_sample": round((w1 - w0) / max(samples, 1.0), 2),
            "wakeups_idle_per_s": round(idle_wakeups_per_s, 1),
            "setpoints_on_arrival_share": _ms(
                on_arrival_share(records.samples, _ON_ARRIVAL_S)
            ),
            "rss_mb": round(rss_mb, 1),
            "load_average_start": round(load_start, 2),
            "load_average_end": round(load_end, 2),
            **profile,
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
        f"{f['seconds']} s ({f['samples']} samples, {f['setpoints']} setpoints; "
        f"load average {f['load_average_start']} -> {f['load_average_end']})"
    )
    rows = [
        (
            "setpoint",
            "setpoint_latency",
            f["setpoint_latency_samples"],
            f"{f['max_rate_period_ms']} + {SETPOINT_SLACK_MS:g} ms",
            "setpoint_p99_over_goal",
        ),
        (
            "haptic ack",
            "haptic_latency",
            f["haptic_acks"],
            f"{HAPTIC_GOAL_MS:g} ms",
            "haptic_p99_over_goal",
        ),
    ]
    lines = [head]
    for label, key, n, goal, ratio in rows:
        p50, p99 = f[key + "_p50_ms"], f[key + "_p99_ms"]
        lines.append(
            f"  {label:<10} p50 {p50!s:>7} ms  p99 {p99!s:>7} ms  (n = {n})"
            f"  goal p99 <= {goal} (ratio {f[ratio]})"
        )
    lines.append(
        f"  baseline   loopback MAVLink frame p50 {f['baseline_loopback_p50_ms']} ms"
        f"  p99 {f['baseline_loopback_p99_ms']} ms"
        f"  (n = {f['baseline_loopback_frames']})"
    )
    lines.append(
        f"  baseline   an idle process's wake-up at {f['watch_rate_hz']} Hz costs "
        f"{f['baseline_wakeup_us_asyncio']} us (asyncio), "
        f"{f['baseline_wakeup_us_uvloop']} us (uvloop)"
    )
    lines.append(
        f"  daemon CPU {f['cpu_us_per_sample']} us per sample above "
        f"{f['cpu_idle_ms_per_s']} ms/s without a watch (user "
        f"{f['cpu_user_us_per_sample']}, system {f['cpu_system_us_per_sample']} "
        f"us per sample, background included), RSS {f['rss_mb']} MB"
    )
    lines.append(
        f"  wake-ups   {f.get('wakeups_per_sample')} per sample (background "
        f"{f.get('wakeups_idle_per_s')} per s); setpoints on a sample's arrival: "
        f"{f.get('setpoints_on_arrival_share')} of them"
    )
    stages = f.get("stages_us_per_sample")
    if isinstance(stages, Mapping):
        lines.append(
            f"  by stage (us per sample, py-spy, {f['profile_samples']} stacks, "
            f"{f['epoll_share']} of them in epoll_wait left out):"
        )
        lines += [f"    {name:<50} {us:>8}" for name, us in stages.items()]
    return "\n".join(lines)
