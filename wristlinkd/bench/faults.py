"""``wristlinkd bench faults``: fault injection, fuzzing and floods, with figures.

Every figure comes from this run, on loopback: the simulator and the daemon
are processes of their own, the attackers too (:mod:`wristlinkd.scenario`).
Times are measured from outside the daemon (the fault proxy's last delivered
sample, the simulator's ground truth, the watch's own clock) to what left
the daemon (its MAVLink flight log) or reached the watch.

Sections (``--only``, comma-separated): ``watch``, ``vehicle``, ``input``
(fuzzing, then the flood and the crowd), ``process`` (SIGKILL with restart,
SIGTERM mid-flip, bugs in the control tick). All of them take several
minutes; nothing here runs in CI (``tests/faults`` does, with fewer
packets).
"""

from __future__ import annotations

import argparse
import asyncio
import itertools
import json
import math
import tempfile
import time
from collections.abc import Awaitable, Callable, Mapping
from pathlib import Path
from typing import Any

from wristlinkd.config import VehicleConfig
from wristlinkd.scenario.bugs import Bug, Bugs
from wristlinkd.scenario.flightlog import read_setpoints
from wristlinkd.scenario.flights import (
    fly_until_the_control_task_dies,
    fly_with_a_bug,
)
from wristlinkd.scenario.flood import (
    AttackerProcess,
    RssSampler,
    crowd,
    udp_receive_buffer_drops,
)
from wristlinkd.scenario.latency import (
    LatencyRun,
    histogram_quantile_s,
    metrics_histogram,
    step_latencies,
)
from wristlinkd.scenario.netfaults import LinkFaults, UdpFaultProxy, WsFaultProxy
from wristlinkd.scenario.pilot import PilotError, ScriptedPilot
from wristlinkd.scenario.processfaults import (
    FLIP_SECTIONS,
    kill_in_flight,
    stop_mid_flip,
)
from wristlinkd.scenario.rig import RIG_TOKEN, Rig, RigSettings
from wristlinkd.scenario.vehiclefaults import Fault, vehicle_fault
from wristlinkd.scenario.watchfaults import WatchFaultPlan, watch_fault

HELP = "fault injection, fuzzing and floods: crashes, hold times, latency (minutes)"

SECTIONS = ("watch", "vehicle", "input", "process")
WATCH_TIMEOUT_S = 0.3
SETPOINT_RATE_HZ = 20.0
_LATENCY = "wristlinkd_setpoint_latency_seconds"
#: Goals the figures are held against (the issue's, or this suite's own).
HEARTBEAT_TIMEOUT_S = VehicleConfig().heartbeat_timeout_s
RSS_GROWTH_GOAL_MB = 64.0  # tests/faults/test_bad_input.py holds the same bound
FLOOD_FACTOR_GOAL = 2.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add this suite's arguments."""
    parser.add_argument(
        "--only", default=",".join(SECTIONS), help=f"sections: {', '.join(SECTIONS)}"
    )
    parser.add_argument(
        "--fuzz-packets", type=int, default=100_000, help="per transport"
    )
    parser.add_argument("--steps", type=int, default=200, help="latency steps")
    parser.add_argument("--flood-s", type=float, default=10.0, help="flood length")
    parser.add_argument("--flood-pps", type=float, default=10_000.0)
    parser.add_argument("--peers", type=int, default=50, help="connecting peers")
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument(
        "--dir", type=Path, help="keep the rigs' files here, and figures.json"
    )


def run(args: argparse.Namespace) -> Mapping[str, object]:
    """Run the chosen sections; return the figures."""
    wanted = [s.strip() for s in str(args.only).split(",") if s.strip()]
    unknown = set(wanted) - set(SECTIONS)
    if unknown:
        raise SystemExit(f"unknown section(s): {', '.join(sorted(unknown))}")
    if args.dir is not None:
        args.dir.mkdir(parents=True, exist_ok=True)
        figures = asyncio.run(_run(args, wanted, args.dir))
        # The table on stdout and the JSON here come from the same run.
        (args.dir / "figures.json").write_text(json.dumps(figures, indent=2) + "\n")
        return figures
    with tempfile.TemporaryDirectory(prefix="wristlinkd-faults-") as d:
        return asyncio.run(_run(args, wanted, Path(d)))


async def _run(
    args: argparse.Namespace, wanted: list[str], root: Path
) -> dict[str, object]:
    started = time.monotonic()
    figures: dict[str, object] = {"sections": wanted}
    steps: dict[str, Callable[[], Awaitable[dict[str, object]]]] = {
        "watch": lambda: _watch(root / "watch", args),
        "vehicle": lambda: _vehicle(root / "vehicle", args),
        "input": lambda: _input(root / "input", args),
        "process": lambda: _process(root / "process", args),
    }
    for name in wanted:
        figures.update(await steps[name]())
    crashes = [v for k, v in figures.items() if k.endswith("_crashes")]
    figures["crashes"] = int(sum(int(str(c)) for c in crashes))
    figures["elapsed_s"] = round(time.monotonic() - started, 1)
    return figures


def _ms(seconds: float | None) -> float | None:
    return None if seconds is None or math.isnan(seconds) else round(seconds * 1000, 1)


def _crashed(rig: Rig) -> int:
    """Return 1 if the daemon died or logged a bug (an ERROR line), else 0."""
    alive = rig.process.running if hasattr(rig.d, "pid") else True
    return int(not alive or bool(rig.d.error_lines))


# -- 1. the watch link ---------------------------------------------------------


def _loss(p: float) -> Callable[[LinkFaults], None]:
    def f(x: LinkFaults) -> None:
        x.loss = p

    return f


def _set(**values: float) -> Callable[[LinkFaults], None]:
    def f(x: LinkFaults) -> None:
        for k, v in values.items():
            setattr(x, k, v)

    return f


async def _watch(directory: Path, args: argparse.Namespace) -> dict[str, object]:
    settings = RigSettings(
        seed=args.seed,
        sections={"safety": {"watch_timeout_s": WATCH_TIMEOUT_S, "land_after_s": 60.0}},
    )
    ws_plans = [
        WatchFaultPlan("ws: samples stop, socket open"),
        WatchFaultPlan("ws: connection drops", loss="disconnect"),
        WatchFaultPlan("ws: jitter to 200 ms", _set(jitter_s=0.2), degrade_s=3.0),
        WatchFaultPlan("ws: clock jumps -1 h", clock_jump_ms=-3.6e6),
        WatchFaultPlan("ws: clock jumps +1 h", clock_jump_ms=3.6e6),
    ]
    udp_plans = [
        WatchFaultPlan("udp: 5 % loss", _loss(0.05), degrade_s=3.0),
        WatchFaultPlan("udp: 20 % loss", _loss(0.2), degrade_s=3.0),
        WatchFaultPlan("udp: 50 % loss", _loss(0.5), degrade_s=3.0),
        WatchFaultPlan("udp: jitter to 200 ms", _set(jitter_s=0.2), degrade_s=3.0),
        WatchFaultPlan("udp: 20 % reordered", _set(reorder=0.2), degrade_s=3.0),
        WatchFaultPlan("udp: 20 % duplicated", _set(duplicate=0.2), degrade_s=3.0),
        WatchFaultPlan(
            "udp: all at once",
            _set(loss=0.2, jitter_s=0.2, reorder=0.1, duplicate=0.1),
            degrade_s=3.0,
        ),
    ]
    rows: list[dict[str, object]] = []
    async with Rig(directory, settings) as rig:
        ws = WsFaultProxy(rig.d.url("ws"))
        udp = UdpFaultProxy(("127.0.0.1", rig.d.ports["udp"]))
        await ws.start()
        await udp.start()
        try:
            for proxy, plans in ((ws, ws_plans), (udp, udp_plans)):
                motion = rig.motion()
                motion.t_ms = 1e9  # an hour back is still a valid t_ms
                async with rig.pilot(proxy.url, motion=motion) as pilot:
                    for plan in plans:
                        try:
                            r = await watch_fault(rig, pilot, proxy, plan)
                        except PilotError as e:
                            rows.append({"scenario": plan.name, "error": str(e)})
                            continue
                        rows.append(
                            {
                                "scenario": r.name,
                                "hold_ms": _ms(r.hold_s),
                                "stale": r.stale,
                                "spurious_zero_setpoints": r.spurious_holds,
                                "degraded_setpoints": r.degraded_setpoints,
                                "rejected": r.rejected,
                            }
                        )
        finally:
            await ws.close()
            await udp.close()
        crashes = _crashed(rig)
    holds = [float(str(r["hold_ms"])) for r in rows if r.get("hold_ms") is not None]
    return {
        "watch_faults": rows,
        "hold_goal_ms": _ms(WATCH_TIMEOUT_S + 1 / SETPOINT_RATE_HZ),
        "hold_after_watch_loss_ms_max": max(holds, default=None),
        "holds_missing": sum(1 for r in rows if r.get("hold_ms") is None),
        "stale_setpoints_after_hold": sum(int(str(r.get("stale", 0))) for r in rows),
        "watch_crashes": crashes,
    }


# -- 2. the vehicle link -------------------------------------------------------


async def _vehicle(directory: Path, args: argparse.Namespace) -> dict[str, object]:
    rows: list[dict[str, object]] = []
    crashes = 0
    for autopilot in ("ardupilot", "px4"):
        settings = RigSettings(
            autopilot=autopilot,
            speedup=1.0,  # heartbeats at their real 1 Hz: real detection times
            seed=args.seed,
            sections={"safety": {"land_after_s": 60.0}},
        )
        async with Rig(directory / autopilot, settings) as rig, rig.pilot() as pilot:
            faults: tuple[Fault, ...] = ("silent", "deny_land", "drop", "reboot")
            for fault in faults:
                try:
                    r = await vehicle_fault(rig, pilot, fault)
                except PilotError as e:  # the scenario could not even start
                    rows.append(
                        {"autopilot": autopilot, "fault": fault, "error": str(e)}
                    )
                    continue
                rows.append(
                    {
                        "autopilot": autopilot,
                        "fault": {
                            "silent": "silent 3 s",
                            "deny_land": "LAND denied",
                            "drop": "20 % dropped, 3 s",
                            "reboot": "reboot in flight",
                        }[fault],
                        "detected_s": _round(r.detected_s),
                        "alarm_s": _round(r.alarm_s),
                        "restored_s": _round(r.restored_s),
                        "recovered_s": _round(r.recovered_s),
                        "end_state": r.end_state,
                        "moving_while_lost": r.moving_while_lost,
                        "recoverable": r.error == "",
                    }
                )
            crashes += _crashed(rig)
    return {
        "vehicle_faults": rows,
        # Lost heartbeat_timeout_s after the vehicle's last frame, which came
        # just before the silence began; the goal allows one setpoint tick.
        "vehicle_detect_goal_s": round(HEARTBEAT_TIMEOUT_S + 1 / SETPOINT_RATE_HZ, 2),
        "vehicle_crashes": crashes,
    }


def _round(x: float | None, digits: int = 2) -> float | None:
    return None if x is None else round(x, digits)


# -- 3. bad input, floods and crowds ------------------------------------------


async def _latency(
    rig: Rig, pilot: ScriptedPilot, **kw: Any
) -> tuple[LatencyRun, float, float]:
    """Return the step run and the daemon's own p50 / p99 meanwhile (seconds)."""
    m0 = metrics_histogram(await rig.d.metrics(), _LATENCY)
    run = await step_latencies(rig, pilot, **kw)
    m1 = metrics_histogram(await rig.d.metrics(), _LATENCY)
    return run, histogram_quantile_s(m0, m1, 0.5), histogram_quantile_s(m0, m1, 0.99)


def _p(run: LatencyRun, q: float) -> float | None:
    return _ms(run.quantile_s(q))


async def _input(directory: Path, args: argparse.Namespace) -> dict[str, object]:
    settings = RigSettings(
        seed=args.seed,
        # The decoder is fuzzed, not the error limit (the adapter tests do it).
        sections={
            "watch": {"error_limit": 1000, "error_window_s": 0.1},
            "safety": {"land_after_s": 120.0},
        },
    )
    out: dict[str, object] = {}
    async with Rig(directory, settings) as rig, rig.pilot(keep_sent=100_000) as pilot:
        base, _, base99 = await _latency(rig, pilot, steps=args.steps)
        before = await rig.status()
        n = args.fuzz_packets
        attackers = [
            AttackerProcess(t, rig.d.ports[t], count=n, token=RIG_TOKEN, seed=i)
            for i, t in enumerate(("ws", "udp", "http"))
        ]
        kernel0 = udp_receive_buffer_drops()
        for a in attackers:
            await a.start()
        try:
            attacked, _, att99 = await _latency(
                rig, pilot, until=lambda _n: all(a.done for a in attackers)
            )
            reports = [await a.report() for a in attackers]
        finally:
            for a in attackers:
                await a.stop()
        kernel1 = udp_receive_buffer_drops()
        after = await rig.status()
        rejected = _delta(before["watch"]["rejected"], after["watch"]["rejected"])
        out.update(
            {
                "fuzz_packets": min(int(r["sent"]) for r in reports),
                "fuzz_packets_by_transport": {
                    r["transport"]: int(r["sent"]) for r in reports
                },
                "fuzz_seconds_by_transport": {
                    r["transport"]: round(float(r["seconds"]), 1) for r in reports
                },
                "fuzz_families": sorted({f for r in reports for f in r["families"]}),
                "rejections_by_reason": rejected,
                "rejections_by_transport": _by_transport(rejected),
                "udp_dropped_by_kernel_under_attack": _minus(kernel1, kernel0),
                "pilot_latency_p50_ms_baseline": _p(base, 0.5),
                "pilot_latency_p99_ms_baseline": _p(base, 0.99),
                "pilot_latency_p50_ms_under_attack": _p(attacked, 0.5),
                "pilot_latency_p99_ms_under_attack": _p(attacked, 0.99),
                "pilot_steps_baseline": len(base.latencies_s),
                "pilot_steps_under_attack": len(attacked.latencies_s),
                "pilot_steps_unmatched": base.unmatched + attacked.unmatched,
                "daemon_latency_p99_ms_baseline": _ms(base99),
                "daemon_latency_p99_ms_under_attack": _ms(att99),
                "pilot_held_under_attack": _held(pilot, attacked),
                "ws_closed_1011": int(reports[0]["closes"].get("1011", 0)),
            }
        )
        # Floods and crowds.
        rss0 = rig.process.rss_kb() or 0
        kernel0 = udp_receive_buffer_drops()
        count = int(args.flood_pps * args.flood_s)
        flood = AttackerProcess(
            "udp",
            rig.d.ports["udp"],
            count=count,
            token=None,
            rate_pps=args.flood_pps,
            seed=99,
        )
        async with RssSampler(rig.process.rss_kb) as rss:
            await flood.start()
            people = asyncio.create_task(
                crowd(rig.d.url("ws"), RIG_TOKEN, peers=args.peers, hold_s=args.flood_s)
            )
            try:
                flooded, _, flood99 = await _latency(
                    rig,
                    pilot,
                    until=lambda _n: flood.done and people.done(),
                )
                flood_report = await flood.report()
                seen = people.result()
            finally:
                await flood.stop()
        kernel1 = udp_receive_buffer_drops()
        await pilot.still(2.0)
        rss_after = rig.process.rss_kb() or 0
        base_p99 = base.quantile_s(0.99)
        flood_p99 = flooded.quantile_s(0.99)
        out.update(
            {
                "flood_pps": args.flood_pps,
                "flood_datagrams": int(flood_report["sent"]),
                "flood_seconds": round(float(flood_report["seconds"]), 1),
                "peers_connecting": args.peers,
                "peers_answers": seen.answers,
                "peers_upgraded": seen.connected,
                "peers_refused_before_upgrade": seen.refused,
                "udp_dropped_by_kernel_under_flood": _minus(kernel1, kernel0),
                "rss_mb_before": round(rss0 / 1024, 1),
                "rss_mb_peak": round(rss.peak_kb / 1024, 1),
                "rss_mb_after": round(rss_after / 1024, 1),
                "rss_mb_growth_under_flood": round(
                    max(0, rss.peak_kb - rss0) / 1024, 1
                ),
                "rss_mb_growth_goal": RSS_GROWTH_GOAL_MB,
                "pilot_latency_p99_ms_under_flood": _ms(flood_p99),
                "daemon_latency_p99_ms_under_flood": _ms(flood99),
                "pilot_latency_factor_under_flood": round(flood_p99 / base_p99, 2)
                if base_p99
                else None,
                "pilot_latency_factor_under_attack": round(
                    attacked.quantile_s(0.99) / base_p99, 2
                )
                if base_p99
                else None,
                "pilot_latency_factor_goal_under_flood": FLOOD_FACTOR_GOAL,
                "pilot_held_under_flood": _held(pilot, flooded),
                "input_crashes": _crashed(rig) + int(out["ws_closed_1011"] != 0),
            }
        )
    return out


def _held(pilot: ScriptedPilot, run: LatencyRun) -> bool:
    """Return whether the daemon left Teleoperated while the steps flew."""
    return any(s != "teleoperated" for s in run.states)


def _minus(after: int | None, before: int | None) -> int | None:
    return None if after is None or before is None else after - before


def _by_transport(rejected: Mapping[str, int]) -> dict[str, int]:
    out: dict[str, int] = {}
    for key, n in rejected.items():
        transport = key.split("/", 1)[0]
        out[transport] = out.get(transport, 0) + n
    return out


def _delta(before: Mapping[str, int], after: Mapping[str, int]) -> dict[str, int]:
    return {
        k: int(n) - int(before.get(k, 0))
        for k, n in sorted(after.items())
        if int(n) > int(before.get(k, 0))
    }


# -- 4. process faults --------------------------------------------------------


async def _process(directory: Path, args: argparse.Namespace) -> dict[str, object]:
    out: dict[str, object] = {}
    kills: list[dict[str, object]] = []
    crashes = 0
    for autopilot in ("ardupilot", "px4"):
        settings = RigSettings(
            autopilot=autopilot,
            speedup=1.0,  # the firmware's own timeouts in real seconds
            restart=True,
            fixed_ports=True,
            seed=args.seed,
            sections={"safety": {"land_after_s": 60.0}},
        )
        async with Rig(directory / f"kill-{autopilot}", settings) as rig:
            async with rig.pilot() as pilot:
                k = await kill_in_flight(rig, pilot)
            kills.append(
                {
                    "autopilot": autopilot,
                    "speed_at_kill_m_s": round(k.speed_at_kill_m_s, 2),
                    "vehicle_modes": k.modes,
                    "braked_s": _round(k.braked_s),
                    "lowest_m": round(min(s.height_m for s in k.track), 2),
                    "ready_again_s": _round(k.ready_s),
                    "first_setpoint_s": _round(k.first_setpoint_s),
                    "drift_m": round(k.drift_m, 2),
                    "state_after": k.state_after,
                    "told": k.told,
                    "teleoperated_again_s": _round(k.recovered_s),
                }
            )
            crashes += int(bool(rig.d.error_lines))
    out["sigkill_in_flight"] = kills
    flip_settings = RigSettings(seed=args.seed, sections=FLIP_SECTIONS)
    async with Rig(directory / "flip", flip_settings) as rig, rig.pilot() as pilot:
        f = await stop_mid_flip(rig, pilot)
        crashes += int(bool(rig.d.error_lines))
    out["sigterm_mid_flip"] = {
        "mode_at_sigterm": f.mode_at_signal,
        "exit_code": f.exit_code,
        "stopped_s": _round(f.stopped_s),
        "vehicle_modes": f.modes,
        "landed": f.landed,
    }
    out.update(await _bugs(directory / "bugs", args))
    out["process_crashes"] = crashes
    return out


async def _bugs(directory: Path, args: argparse.Namespace) -> dict[str, object]:
    bugs = Bugs()
    settings = RigSettings(
        runner_factory=bugs.runner_factory(),
        seed=args.seed,
        sections={"safety": {"land_after_s": 60.0}},
    )
    rows: list[dict[str, object]] = []
    async with Rig(directory, settings) as rig, rig.pilot() as pilot:
        for bug in (Bug.LAW, Bug.RECOGNISER):
            errors = len(rig.d.error_lines)
            faults = (await rig.status())["counters"]["faults"]
            since = await fly_with_a_bug(rig, pilot, bugs, bug)
            after = [s for s in read_setpoints(rig.tlog_directory) if s.wall_s > since]
            s = await rig.status()
            rows.append(
                {
                    "bug": "raises in the "
                    + ("control law" if bug is Bug.LAW else "recogniser"),
                    "first_zero_ms": _ms(
                        next((x.wall_s - since for x in after if x.is_zero), None)
                    ),
                    "setpoints_after": len(after),
                    "longest_gap_ms": _ms(
                        max(
                            (b.wall_s - a.wall_s for a, b in itertools.pairwise(after)),
                            default=None,
                        )
                    ),
                    "moving_after": sum(
                        1 for x in after if x.wall_s > since + 0.1 and not x.is_zero
                    ),
                    "faults": int(s["counters"]["faults"]) - int(faults),
                    "error_lines": len(rig.d.error_lines) - errors,
                    "state": s["state"],
                }
            )
        await fly_until_the_control_task_dies(rig, pilot, bugs)
        code = await rig.d.stop()
        mode = (await rig.sim_status())["mode"]
    rows.append(
        {
            "bug": "escapes the runner (the control task dies)",
            "exit_code": code,
            "vehicle_mode_after": mode,
        }
    )
    return {"control_tick_bugs": rows}


# -- the table ----------------------------------------------------------------


def render(figures: Mapping[str, object]) -> str:
    """Return the figures as tables (units in the labels, goals in brackets)."""
    f = figures
    out = [f"fault injection ({_arrow(f.get('sections', []), ', ')})"]
    if "watch_faults" in f:
        out += [
            "\n  1. watch link: last good sample -> first zero setpoint "
            f"[goal <= {f['hold_goal_ms']} ms: watch_timeout_s + one tick]",
            f"  {'scenario':<32} {'hold ms':>8} {'stale':>6}  "
            "zero / all setpoints while degraded; refused",
        ]
        for r in _rows(f["watch_faults"]):
            if "error" in r:
                out.append(f"  {r['scenario']!s:<32} could not run: {r['error']}")
                continue
            out.append(
                f"  {r['scenario']!s:<32} {_cell(r['hold_ms']):>8} {r['stale']!s:>6}"
                f"  {r['spurious_zero_setpoints']} / {r['degraded_setpoints']}"
                f"  {_rejected(r['rejected'])}"
            )
        out.append(
            f"  hold_after_watch_loss_ms_max {f['hold_after_watch_loss_ms_max']} ms "
            f"[<= {f['hold_goal_ms']}]; holds missing {f['holds_missing']} [0]; "
            f"stale_setpoints_after_hold {f['stale_setpoints_after_hold']} [0]"
        )
    if "vehicle_faults" in f:
        out += [
            "\n  2. vehicle link (s; detected and alarm from the fault, restored "
            "and flying again from its end) [silent: detected <= "
            f"{f['vehicle_detect_goal_s']} s, heartbeat_timeout_s after the last "
            "frame + one tick; every end state recoverable]",
            f"  {'autopilot':<10} {'fault':<20} {'detected':>8} {'alarm':>6} "
            f"{'restored':>8} {'flying again':>12}  end state",
        ]
        for r in _rows(f["vehicle_faults"]):
            if "error" in r:
                out.append(
                    f"  {r['autopilot']!s:<10} {r['fault']!s:<20} "
                    f"could not run: {r['error']}"
                )
                continue
            flag = "" if r["recoverable"] else " (NOT recovered)"
            out.append(
                f"  {r['autopilot']!s:<10} {r['fault']!s:<20} "
                f"{_cell(r['detected_s']):>8} {_cell(r['alarm_s']):>6} "
                f"{_cell(r['restored_s']):>8} {_cell(r['recovered_s']):>12}"
                f"  {r['end_state']}{flag}"
            )
        out.append("  (- : nothing to detect or restore: the flight went on)")
    if "fuzz_packets" in f:
        out += [
            "\n  3. bad input: fuzzed packets on every transport at once, "
            "while the pilot streams",
            f"  fuzz_packets {f['fuzz_packets']} per transport [>= 100000]; "
            f"sent {f['fuzz_packets_by_transport']} in "
            f"{f['fuzz_seconds_by_transport']} s; "
            f"{len(_list(f['fuzz_families']))} families",
            f"  refused by the daemon, by transport: "
            f"{_rejected(f['rejections_by_transport'])}; UDP datagrams the "
            f"kernel dropped (full socket buffer, host-wide): "
            f"{_cell(f['udp_dropped_by_kernel_under_attack'])}",
            f"  rejections by reason: {_rejected(f['rejections_by_reason'])}",
            f"  pilot step latency p99: pilot_latency_p99_ms_baseline "
            f"{f['pilot_latency_p99_ms_baseline']} ms, "
            f"pilot_latency_p99_ms_under_attack "
            f"{f['pilot_latency_p99_ms_under_attack']} ms "
            f"(x{f['pilot_latency_factor_under_attack']}; p50 "
            f"{f['pilot_latency_p50_ms_baseline']} / "
            f"{f['pilot_latency_p50_ms_under_attack']} ms); the daemon's own "
            f"p99 {f['daemon_latency_p99_ms_baseline']} / "
            f"{f['daemon_latency_p99_ms_under_attack']} ms; pilot held: "
            f"{f['pilot_held_under_attack']} [False]",
            f"\n  4. flood and crowd: {f['flood_datagrams']} unauthenticated "
            f"datagrams at {f['flood_pps']:g}/s for {f['flood_seconds']} s and "
            f"{f['peers_connecting']} connecting peers",
            f"  pilot p99 {f['pilot_latency_p99_ms_under_flood']} ms, "
            f"x{f['pilot_latency_factor_under_flood']} the baseline "
            f"[<= x{f['pilot_latency_factor_goal_under_flood']}]; pilot held: "
            f"{f['pilot_held_under_flood']} [False]; daemon p99 "
            f"{f['daemon_latency_p99_ms_under_flood']} ms",
            f"  RSS {f['rss_mb_before']} -> peak {f['rss_mb_peak']} -> "
            f"{f['rss_mb_after']} MB: growth {f['rss_mb_growth_under_flood']} MB "
            f"[< {f['rss_mb_growth_goal']:g}]",
            f"  peers: {f['peers_upgraded']} upgraded, "
            f"{f['peers_refused_before_upgrade']} refused before the upgrade; "
            f"answers {_rejected(f['peers_answers'])}; UDP kernel drops "
            f"{_cell(f['udp_dropped_by_kernel_under_flood'])}",
        ]
    if "sigkill_in_flight" in f:
        out.append(
            "\n  5. SIGKILL in flight, restarted as systemd would "
            "(RestartSec=1s; s from the kill)"
        )
        for r in _rows(f["sigkill_in_flight"]):
            out.append(
                f"  {r['autopilot']!s:<10} at {r['speed_at_kill_m_s']} m/s; vehicle "
                f"{_arrow(r['vehicle_modes'])}, braked at {r['braked_s']} s, lowest "
                f"{r['lowest_m']} m; daemon ready {r['ready_again_s']} s, first "
                f"setpoint {r['first_setpoint_s']} s, drift {r['drift_m']} m; "
                f"{r['state_after']} ({r['told'] or 'landed meanwhile'}); "
                f"flying again at {r['teleoperated_again_s']} s"
            )
        m = f["sigterm_mid_flip"]
        if isinstance(m, Mapping):
            out.append(
                f"  SIGTERM mid-flip (in {m['mode_at_sigterm']}): exit "
                f"{m['exit_code']} after {m['stopped_s']} s; vehicle "
                f"{_arrow(m['vehicle_modes'])}; landed {m['landed']}"
            )
        for r in _rows(f["control_tick_bugs"]):
            detail = ", ".join(f"{k} {v}" for k, v in r.items() if k != "bug")
            out.append(f"  bug {r['bug']}: {detail}")
    out.append(f"\n  crashes {f['crashes']} [0]; {f['elapsed_s']} s")
    return "\n".join(line.rstrip() for line in out)


def _list(value: object) -> list[object]:
    return list(value) if isinstance(value, list) else []


def _arrow(items: object, sep: str = " -> ") -> str:
    return sep.join(map(str, items)) if isinstance(items, list) else str(items)


def _rows(value: object) -> list[Mapping[str, object]]:
    return (
        [r for r in value if isinstance(r, Mapping)] if isinstance(value, list) else []
    )


def _cell(value: object) -> str:
    return "-" if value is None else str(value)


def _rejected(value: object) -> str:
    if not isinstance(value, Mapping) or not value:
        return ""
    return ", ".join(f"{k} {v}" for k, v in value.items())
