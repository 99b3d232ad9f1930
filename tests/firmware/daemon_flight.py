"""The daemon (``wristlinkd run``) on real firmware: watch loss, then SIGKILL.

One flight per firmware, measured on the firmware's own telemetry (the
harness's observer on a second port, not the daemon's view): take off with
Up, teleoperate with Circle, tilt forward; the watch falls silent for 6 s
(the daemon must hold: zero setpoints after ``watch_timeout_s``); the watch
comes back, Circle, tilt forward again, and the daemon is SIGKILLed in
flight: what the autopilot's own failsafe does is recorded for 20 s.
The daemon runs with the defaults of ``config.toml`` (watch_timeout_s 0.3).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tests.support.daemon import TOKEN, daemon_config
from tests.support.firmware import Observer, run_sitl
from wristlinkd.learning.forearm import Person
from wristlinkd.scenario.motion import WatchMotion, personal_model
from wristlinkd.scenario.pilot import ScriptedPilot
from wristlinkd.scenario.processes import start_daemon

__all__ = ["DaemonFlight", "fly_daemon"]

TILT_RAD = 0.45
SILENT_S = 6.0
AFTER_KILL_S = 20.0
#: Slower than this for STOPPED_FOR_S counts as stopped (PX4 SIH wanders).
STOPPED_M_S = 0.3
STOPPED_FOR_S = 1.0


@dataclass
class DaemonFlight:
    """What the firmware did (seconds from the event; observer telemetry).

    Attributes:
        autopilot: which firmware.
        failure: why the flight stopped early, ``""`` if it did not.
        loss_speed_m_s: ground speed when the watch fell silent.
        loss_stopped_s: from the last watch sample to stopped.
        loss_distance_m: flown from the last watch sample to stopped.
        loss_modes: the modes while the watch was silent.
        loss_height_change_m: height at the end minus at the loss.
        kill_speed_m_s: ground speed at the SIGKILL.
        kill_flies_on_s: until the speed fell below 80 % of it.
        kill_stopped_s: until stopped (``None``: not within the window).
        kill_distance_m: flown from the SIGKILL to stopped (or the window).
        kill_modes: (seconds, mode, armed) changes after the SIGKILL.
        kill_failsafe_s: until the first heartbeat in another mode than the
            one at the SIGKILL (PX4's failsafe; PX4's GCS link carries no
            STATUSTEXT to an observer that sends no heartbeat).
        kill_height_lost_m: highest minus lowest height after the SIGKILL.
        kill_disarmed_s: until disarmed (``None``: still armed).
        kill_texts: the firmware's STATUSTEXTs after the SIGKILL.
        daemon_exit: the daemon's exit code (-9 once killed).
        log_tail: the daemon's last log lines.
    """

    autopilot: str
    failure: str = ""
    loss_speed_m_s: float = 0.0
    loss_stopped_s: float | None = None
    loss_distance_m: float = 0.0
    loss_modes: list[str] = field(default_factory=list)
    loss_height_change_m: float = 0.0
    kill_speed_m_s: float = 0.0
    kill_flies_on_s: float | None = None
    kill_stopped_s: float | None = None
    kill_distance_m: float = 0.0
    kill_modes: list[tuple[float, str, bool]] = field(default_factory=list)
    kill_failsafe_s: float | None = None
    kill_height_lost_m: float = 0.0
    kill_disarmed_s: float | None = None
    kill_texts: list[tuple[float, str]] = field(default_factory=list)
    daemon_exit: int | None = None
    log_tail: str = ""


def _stopped(o: Observer, t0: float) -> tuple[float | None, float]:
    """Return (seconds to stopped, metres flown meanwhile) after ``t0``."""
    since: float | None = None
    flown = 0.0
    last = None
    for f in o.since(t0):
        if last is not None:
            flown += f.speed_m_s * (f.t_s - last.t_s)
        last = f
        if f.speed_m_s >= STOPPED_M_S:
            since = None
        elif since is None:
            since = f.t_s
        elif f.t_s - since >= STOPPED_FOR_S:
            return since - t0, flown
    return None, flown


async def _status(d: Any) -> dict[str, Any]:
    data: dict[str, Any] = json.loads(await d.get("/status"))
    return data


async def fly_daemon(autopilot: str, workdir_text: str) -> DaemonFlight:
    """Fly the scenario on ``autopilot``'s firmware (``child.in_process`` entry)."""
    workdir = Path(workdir_text)
    result = DaemonFlight(autopilot)
    async with run_sitl(autopilot, workdir / "sitl") as fw:
        model = workdir / "model.wlm"
        model.write_bytes(personal_model(Person()))
        config = daemon_config(fw.url, autopilot, model)
        d = await start_daemon(config, workdir / "daemon", timeout_s=60.0)
        try:
            await _scenario(d, fw.observer, result)
        except (AssertionError, TimeoutError, OSError) as e:
            result.failure = f"{type(e).__name__}: {e}"
        finally:
            result.daemon_exit = await d.stop()
            with contextlib.suppress(OSError):
                log = (workdir / "daemon" / "daemon.log").read_text()
                result.log_tail = "\n".join(log.splitlines()[-25:])
    return result


async def _scenario(d: Any, o: Observer, result: DaemonFlight) -> None:
    motion = WatchMotion(np.random.default_rng(7), Person())
    url = f"ws://127.0.0.1:{d.ports['ws']}/v1/watch"
    status: dict[str, Any] = {}

    async def poll() -> None:
        while True:
            with contextlib.suppress(Exception):
                status.update(await _status(d))
            await asyncio.sleep(0.2)

    poller = asyncio.create_task(poll())
    pilot = ScriptedPilot(url, TOKEN, motion)
    try:
        await pilot.__aenter__()
        await pilot.until(
            lambda p: bool(status.get("vehicle", {}).get("ready")), 120.0, "ready"
        )
        await pilot.command("up", lambda p: p.state == "hovering", "take-off")
        await pilot.until(lambda p: p.phase == "idle", 60.0, "hovering")
        await pilot.command("circle_cw", lambda p: p.state == "teleoperated", "teleop")

        # Watch loss while flying forward: the daemon holds.
        await pilot.tilt(roll_rad=TILT_RAD, ramp_s=0.8, hold_s=3.0, back=False)
        t_loss = pilot.sent[-1][0]
        at = o.last
        assert at is not None, "no telemetry from the firmware"
        result.loss_speed_m_s = at.speed_m_s
        await asyncio.sleep(SILENT_S)
        result.loss_stopped_s, result.loss_distance_m = _stopped(o, t_loss)
        result.loss_modes = sorted({m for t, m, _ in o.modes if t >= t_loss})
        result.loss_modes = result.loss_modes or [o.mode]
        result.loss_height_change_m = o.height_m - at.height_m

        # Back: the watch streams again, Circle, forward, then SIGKILL.
        await pilot.still(2.0)
        await pilot.command("circle_cw", lambda p: p.state == "teleoperated", "teleop")
        await pilot.tilt(roll_rad=TILT_RAD, ramp_s=0.8, hold_s=2.5, back=False)
        keep = asyncio.create_task(_keep_tilted(pilot, motion))
        await asyncio.sleep(0.5)
        at = o.last
        assert at is not None
        t_kill = time.monotonic()
        os.kill(d.pid, signal.SIGKILL)
        result.kill_speed_m_s = at.speed_m_s
        await asyncio.sleep(AFTER_KILL_S)
        keep.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await keep
        after = o.since(t_kill)
        slow = next((f for f in after if f.speed_m_s < 0.8 * at.speed_m_s), None)
        result.kill_flies_on_s = None if slow is None else slow.t_s - t_kill
        result.kill_stopped_s, result.kill_distance_m = _stopped(o, t_kill)
        result.kill_modes = [(t - t_kill, m, a) for t, m, a in o.modes if t >= t_kill]
        result.kill_texts = [(t - t_kill, text) for t, text in o.texts if t >= t_kill]
        was = o.mode_at(t_kill)
        changed = [t for t, m, _ in result.kill_modes if m != was]
        result.kill_failsafe_s = changed[0] if changed else None
        heights = [f.height_m for f in after]
        result.kill_height_lost_m = max(heights) - min(heights)
        disarmed = [t for t, _, armed in result.kill_modes if not armed]
        result.kill_disarmed_s = disarmed[0] if disarmed else None
    finally:
        poller.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await poller
        with contextlib.suppress(Exception):
            await pilot.__aexit__(None, None, None)


async def _keep_tilted(pilot: ScriptedPilot, motion: WatchMotion) -> None:
    """Keep the forearm tilted, as a person would, until cancelled."""
    with contextlib.suppress(Exception):
        while True:
            await pilot.send(motion.hold(0.2, roll_rad=TILT_RAD))
