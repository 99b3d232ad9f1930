"""The service lifecycle: sd_notify, SIGTERM mid-teleoperation, startup failures."""

from __future__ import annotations

import asyncio
import json
import signal
import socket
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink import mavutil

from tests.conftest import WAIT_S
from tests.support.daemon import TOKEN, DaemonError, daemon_config, start_daemon
from tests.support.sim import start_sim
from wristlinkd.core.recording import parse_recording
from wristlinkd.learning.forearm import Person
from wristlinkd.scenario.motion import WatchMotion
from wristlinkd.scenario.pilot import ScriptedPilot


def setpoints_sent(state_dir: Path) -> list[tuple[float, float, float, float]]:
    """Return every SET_POSITION_TARGET_LOCAL_NED the daemon sent, from its .tlog."""
    out = []
    for path in sorted((state_dir / "tlogs").glob("*.tlog")):
        log = mavutil.mavlink_connection(str(path))
        while (msg := log.recv_match(type="SET_POSITION_TARGET_LOCAL_NED")) is not None:
            if msg.get_srcComponent() == 191:
                out.append((msg.vx, msg.vy, msg.vz, msg.yaw_rate))
        log.close()
    return out


def check_session_recording(state_dir: Path) -> None:
    """The session was recorded next to its .tlog: samples + gestures, events."""
    (csv,) = (state_dir / "tlogs").glob("session-*.csv")
    recording = parse_recording(csv.read_text())
    assert len(recording.data) > 200
    assert recording.has("qw", "roll", "pitch", "yaw")
    labels = [e.label for e in recording.events]
    assert "up" in labels
    assert any(label.startswith("circle") for label in labels)
    (jsonl,) = (state_dir / "tlogs").glob("session-*.jsonl")
    kinds = {json.loads(line)["kind"] for line in jsonl.read_text().splitlines()}
    assert {"gesture", "state", "haptic", "setpoint"} <= kinds


def check_latency_records(records: dict[str, Any]) -> None:
    """Every pilot sample has its record; each ack's cause is one of those samples."""
    samples, acks = records["samples"], records["acks"]
    assert samples["lost"] == 0
    assert samples["next"] == len(samples["start_s"]) > 200
    pairs = list(zip(samples["start_s"], samples["end_s"], strict=True))
    assert all(0.0 < end - start < 1.0 for start, end in pairs)
    assert [s for s, _ in pairs] == sorted(s for s, _ in pairs)
    assert len(acks["start_s"]) >= 2  # Up and Circle were acknowledged
    arrivals = set(samples["start_s"])
    assert all(start in arrivals for start in acks["start_s"])


@pytest.mark.slow
@pytest.mark.timeout(240)
async def test_sigterm_mid_teleoperation(tmp_path: Path, model_path: Path) -> None:
    """READY, WATCHDOG, STATUS; SIGTERM: STOPPING, zero setpoint last, land, exit 0."""
    sim = await asyncio.to_thread(start_sim, "ardupilot", ready_delay_s=1.0)
    try:
        config = daemon_config(
            sim.client_url, "ardupilot", model_path, "[recording]\nenabled = true\n"
        )
        daemon = await asyncio.to_thread(
            start_daemon, tmp_path, config, env={"WATCHDOG_USEC": "2000000"}
        )
        with daemon:
            assert daemon.notifications[0].startswith("READY=1\nSTATUS=ready: ws=")
            await asyncio.to_thread(daemon.wait_notification, "WATCHDOG=1")
            motion = WatchMotion(np.random.default_rng(7), Person())
            async with ScriptedPilot(daemon.ws_url, TOKEN, motion) as pilot:
                await pilot.until(
                    lambda _p: bool(daemon.status()["vehicle"]["ready"]),
                    WAIT_S,
                    "vehicle ready",
                )
                await pilot.command("up", lambda p: p.state == "hovering", "takeoff")
                await pilot.until_state("hovering", 60.0)
                await pilot.command(
                    "circle_cw", lambda p: p.state == "teleoperated", "teleop"
                )
                status = await asyncio.to_thread(
                    daemon.wait_notification, "STATUS=teleoperated"
                )
                assert "watch pose" in status
                # Tilt forward and, while the vehicle is moving, stop the daemon.
                await pilot.send(
                    motion.tilt(roll_rad=0.5, ramp_s=0.5, hold_s=1.5, back=False)
                )
                moving = daemon.status()["setpoint"]["forward_m_s"]
                assert moving > 0.5
                check_latency_records(daemon.get_json("/latency"))
                code = await asyncio.to_thread(daemon.stop, signal.SIGTERM)
            assert code == 0, daemon.tail()
            assert any(n.startswith("STOPPING=1") for n in daemon.notifications)
        check_session_recording(tmp_path / "state")
        sent = setpoints_sent(tmp_path / "state")
        assert any(abs(vx) > 0.5 for vx, *_ in sent), "it flew forward before the stop"
        assert sent[-1] == (0.0, 0.0, 0.0, 0.0), "the last setpoint sent is zero"
        # on_shutdown = "land": the autopilot lands by itself after we exit.
        landing = await asyncio.to_thread(
            sim.wait_status, lambda s: s.get("mode") == "LAND", WAIT_S
        )
        assert landing["mode"] == "LAND"
    finally:
        await asyncio.to_thread(sim.stop)


def run_to_exit(
    tmp_path: Path, config: str, timeout_s: float = 60.0
) -> tuple[int, str]:
    """Run `wristlinkd run` and return its exit code and log (no READY expected)."""
    path = tmp_path / "c.toml"
    path.write_text(config)
    done = subprocess.run(
        [sys.executable, "-m", "wristlinkd", "run", "--config", str(path)],
        capture_output=True,
        text=True,
        timeout=timeout_s,
        env={"PATH": "/usr/bin:/bin", "STATE_DIRECTORY": str(tmp_path)},
    )
    return done.returncode, done.stderr


def test_bad_config_exits_78_naming_the_field(tmp_path: Path) -> None:
    """A bad configuration exits 78 before anything starts, naming the field."""
    code, log = run_to_exit(tmp_path, "[control]\nmax_speed_m_s = 99.0\n")
    assert code == 78
    assert "control.max_speed_m_s" in log


def test_no_vehicle_exits_69(tmp_path: Path, model_path: Path) -> None:
    """No heartbeat within connect_timeout_s: exit 69 (EX_UNAVAILABLE), never READY."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    config = daemon_config(
        f"tcpout://127.0.0.1:{port}", "ardupilot", model_path
    ).replace("connect_timeout_s = 20.0", "connect_timeout_s = 1.0")
    code, log = run_to_exit(tmp_path, config)
    assert code == 69
    assert "vehicle unavailable" in log


def test_port_in_use_exits_69(tmp_path: Path, model_path: Path) -> None:
    """A watch port already taken: exit 69, before READY."""
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        config = daemon_config("tcpout://127.0.0.1:9", "ardupilot", model_path).replace(
            'websocket = "127.0.0.1:0"', f'websocket = "127.0.0.1:{port}"'
        )
        with pytest.raises(DaemonError, match="exit 69"):
            start_daemon(tmp_path, config, timeout_s=30)


def test_missing_model_exits_78(tmp_path: Path) -> None:
    """A model file that does not exist is a configuration error (78)."""
    config = daemon_config("tcpout://127.0.0.1:9", "ardupilot", tmp_path / "nope.wlm")
    code, log = run_to_exit(tmp_path, config)
    assert code == 78
    assert "recognition.model" in log  # the field, and the file:
    assert str(tmp_path / "nope.wlm") in log
