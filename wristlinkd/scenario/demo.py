"""``wristlinkd demo``: simulator + daemon + scripted watch fly the paper's story.

The simulator runs as its own process (a real MAVLink peer); the daemon runs
in this process exactly as ``wristlinkd run`` would (same composition root,
real sockets on 127.0.0.1); the scripted watch is a WebSocket client that
performs generated gestures and tilts (:mod:`wristlinkd.scenario.motion`,
nothing recorded from people). The timeline is printed as it happens; a PNG
of the flight and the MAVLink flight log are left in the output directory.
"""

from __future__ import annotations

import asyncio
import json
import logging
import time
import urllib.request
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console

from wristlinkd.config import Config, parse_config
from wristlinkd.core.errors import ExitCode
from wristlinkd.daemon.root import Bound, DaemonOptions, run_daemon
from wristlinkd.learning.forearm import Person
from wristlinkd.scenario.motion import WatchMotion, personal_model
from wristlinkd.scenario.pilot import PilotError, ScriptedPilot
from wristlinkd.scenario.plot import plot_flight
from wristlinkd.scenario.processes import SimulatorProcess, start_simulator
from wristlinkd.scenario.story import Sample, StepResult, Story, StoryResult

__all__ = ["DemoOptions", "run_demo"]

DEMO_TOKEN = "wristlinkd-demo-token"
MIN_HEIGHT_M = 1.0
MAX_HEIGHT_M = 9.0
TAKEOFF_HEIGHT_M = 2.5


@dataclass(frozen=True, slots=True)
class DemoOptions:
    """What the command line asked for."""

    autopilot: str = "ardupilot"
    vehicle_url: str | None = None
    speedup: float = 1.0
    out_dir: Path = Path("wristlinkd-demo")
    plot: Path | None = None
    seed: int = 7
    json: bool = False


def _config(vehicle_url: str, autopilot: str, flips: bool, model: Path) -> Config:
    return parse_config(f"""
[watch]
websocket = "127.0.0.1:0"
udp = "127.0.0.1:0"
http = "127.0.0.1:0"
token = "{DEMO_TOKEN}"
[vehicle]
autopilot = "{autopilot}"
url = "{vehicle_url}"
connect_timeout_s = 60.0
takeoff_height_m = {TAKEOFF_HEIGHT_M}
flips_enabled = {"true" if flips else "false"}
flip_min_height_m = 6.0
[status]
listen = "127.0.0.1:0"
[envelope]
min_height_m = {MIN_HEIGHT_M}
max_height_m = {MAX_HEIGHT_M}
[control]
climb_speed_m_s = 1.2
descent_speed_m_s = 1.0
[recognition]
method = "correlation"
model = "{model}"
""")


#: What the demo sets differently from config.toml, and why (printed first).
CHANGES = (
    f"hM {MAX_HEIGHT_M:g} m (config.toml: 10 m), so Fly up reaches the altitude "
    "cue in seconds",
    "Fly up 1.2 m/s and Fly down 1.0 m/s (config.toml: 0.6), a shorter story",
    "flips on (config.toml: off) on ArduPilot, so the story shows one; PX4 refuses it",
    "the correlation method with the scripted pilot's own templates (config.toml: "
    "the spotter's starter model), trained first as a user would",
)
#: The timeline's columns (north and east: metres from home, as the plot).
HEADER = (
    "  time  step  gesture corr state          north   east  height haptic  "
    "what happened"
)


def _line(console: Console, step: StepResult, sample: Sample | None) -> None:
    mark = "[green]ok [/green]" if step.ok else "[red]BAD[/red]"
    where = (
        " " * 30
        if sample is None
        else (
            f"{sample.north_m:+6.1f} {sample.east_m:+6.1f}  {sample.height_m:5.2f}"
            f"   {sample.haptic_level:4.2f}"
        )
    )
    gesture = f"{step.gesture:>6}" if step.gesture else "      "
    score = f"{step.score:4.2f}" if step.score is not None else "    "
    console.print(
        f"{step.t_s:6.1f}s {mark}  {gesture} {score} {step.state:<13}  {where}  "
        f"{step.name}: {step.detail}",
        highlight=False,
    )


async def run_demo(options: DemoOptions) -> int:
    """Fly the story; return 0 only if every step happened as scripted."""
    # soft_wrap: a line is never broken, also when piped (rich wraps at 80
    # columns when it cannot see a terminal).
    console = Console(stderr=options.json, soft_wrap=True)
    out = options.out_dir
    out.mkdir(parents=True, exist_ok=True)
    handler = logging.FileHandler(out / "daemon.log", mode="w")
    handler.setFormatter(
        logging.Formatter("%(asctime)s %(levelname)-7s %(name)s: %(message)s")
    )
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(logging.INFO)
    # The daemon's log is about the flight: websockets logs two INFO lines
    # per HTTP request (the story polls /status ten times a second), as
    # `wristlinkd run` also keeps it at WARNING.
    for noisy in ("websockets", "asyncio"):
        logging.getLogger(noisy).setLevel(logging.WARNING)

    started = time.monotonic()
    sim: SimulatorProcess | None = None
    if options.vehicle_url is None:
        with console.status(f"starting the simulator ({options.autopilot})..."):
            sim = await start_simulator(options.autopilot, speedup=options.speedup)
        url = sim.client_url
        console.print(f"simulator: {options.autopilot} at {sim.mavlink_url}")
    else:
        url = options.vehicle_url
        console.print(f"vehicle: {options.autopilot} at {url}")
    console.print("the demo's settings, not config.toml's:")
    for change in CHANGES:
        console.print(f"  - {change}", highlight=False)
    flips = options.autopilot == "ardupilot"
    model = out / "pilot-model.json"
    with console.status("training the scripted pilot's own templates (generated)..."):
        model.write_bytes(personal_model(Person()))
    config = _config(url, options.autopilot, flips, model.resolve())
    ready: asyncio.Future[Bound] = asyncio.get_running_loop().create_future()
    stop = asyncio.Event()
    daemon = asyncio.create_task(
        run_daemon(
            config,
            DaemonOptions(
                environ={"STATE_DIRECTORY": str(out.resolve())},
                on_ready=ready.set_result,
                stop=stop,
                install_signal_handlers=False,
            ),
        )
    )
    result = StoryResult()
    code = int(ExitCode.FAILURE)
    try:
        with console.status("waiting for the daemon (vehicle heartbeat)..."):
            waiting: set[asyncio.Future[Any]] = {ready, daemon}
            done, _ = await asyncio.wait(
                waiting, return_when=asyncio.FIRST_COMPLETED, timeout=90
            )
        if ready not in done:
            console.print(
                f"[red]the daemon did not start; see {out / 'daemon.log'}[/red]"
            )
            return int(ExitCode.UNAVAILABLE)
        bound = ready.result()
        console.print(
            f"daemon: watch at ws://127.0.0.1:{bound.websocket_port}/v1/watch, "
            f"status at http://127.0.0.1:{bound.status_port}/status"
        )
        status_url = f"http://127.0.0.1:{bound.status_port}/status"

        async def status() -> dict[str, Any]:
            return await asyncio.to_thread(_get_json, status_url)

        motion = WatchMotion(np.random.default_rng(options.seed), Person())
        console.print("\n" + HEADER, highlight=False)
        try:
            async with ScriptedPilot(
                f"ws://127.0.0.1:{bound.websocket_port}/v1/watch", DEMO_TOKEN, motion
            ) as pilot:
                story = Story(
                    pilot,
                    status,
                    autopilot=options.autopilot,
                    takeoff_height_m=TAKEOFF_HEIGHT_M,
                    max_height_m=MAX_HEIGHT_M,
                    min_height_m=MIN_HEIGHT_M,
                    flips=flips,
                    on_step=lambda s, x: _line(console, s, x),
                    ready_timeout_s=120.0 if sim is None else 30.0,
                    envelope_allowance_m=0.15 * max(0.0, options.speedup - 1.0),
                )
                result = await story.run()
        except (OSError, PilotError) as e:
            console.print(f"[red]the scripted watch failed: {e}[/red]")
        code = int(ExitCode.OK) if result.ok else int(ExitCode.FAILURE)
    finally:
        stop.set()
        with_timeout = await asyncio.wait({daemon}, timeout=30)
        if daemon not in with_timeout[0]:
            daemon.cancel()
        if sim is not None:
            await sim.stop()
    plot = options.plot or out / "flight.png"
    if result.track:
        plot_flight(result, plot, f"wristlinkd demo ({options.autopilot})")
    elapsed = time.monotonic() - started
    verdict = (
        "[green]every step happened as scripted[/green]"
        if result.ok
        else "[red]a step did not happen as scripted[/red]"
    )
    console.print(
        f"\n{verdict} in {elapsed:.0f} s; plot: {plot}; flight log and daemon "
        f"log in {out}/"
    )
    if options.json:
        print(
            json.dumps(
                {
                    "ok": result.ok,
                    "elapsed_s": round(elapsed, 1),
                    "autopilot": options.autopilot,
                    "steps": [
                        {
                            "t_s": round(s.t_s, 2),
                            "name": s.name,
                            "ok": s.ok,
                            "detail": s.detail,
                        }
                        for s in result.steps
                    ],
                    "plot": str(plot),
                }
            )
        )
    return code


def _get_json(url: str) -> dict[str, Any]:
    with urllib.request.urlopen(url, timeout=5) as response:
        data: dict[str, Any] = json.loads(response.read())
    return data
