"""``wristlinkd sim`` as a process, flown from a plain pymavlink script.

These are the acceptance flights: the script knows nothing of wristlinkd,
only MAVLink, as it would against a real SITL. Durations are simulated
seconds from the vehicle's ``time_boot_ms``; the start of a manoeuvre is
read from what the vehicle reports (ArduCopter's POSITION_TARGET_LOCAL_NED
echo, or the first sample that moves), so ``--speedup`` and a busy machine
do not bend the figures. The pure tests check the same figures to the
centimetre; here the bounds are a little wider.
"""

from __future__ import annotations

import itertools
import math
import signal
import socket
from collections.abc import Callable
from typing import Any

import pytest

from tests.sim.mavclient import Client, M
from tests.support.sim import free_udp_port, start_sim
from wristlinkd.cli import main

pytestmark = pytest.mark.slow

GUIDED, ALT_HOLD, LAND, FLIP = 4, 2, 9, 14
OFFBOARD, POSCTL, LOITER = 393216, 196608, 50593792
MID = 1500


def every(
    client: Client, period_s: float, action: Callable[[], None]
) -> Callable[[Any], None]:
    """Return a per-message hook that runs ``action`` every ``period_s`` (simulated)."""
    last = [-math.inf]

    def hook(_msg: Any) -> None:
        if client.t_s - last[0] >= period_s:
            last[0] = client.t_s
            action()

    return hook


def started(history: list[Any], moved: Callable[[Any], bool]) -> float:
    """Return when a change began: between the last still and first moved report."""
    for before, after in itertools.pairwise(history):
        if not moved(before) and moved(after):
            return float(before.time_boot_ms + after.time_boot_ms) / 2000.0
    raise AssertionError("no change seen")


def yaw_at(client: Client, t_s: float) -> float:
    """Return the (unwrapped) yaw at ``t_s`` from the ATTITUDE history."""
    atts = client.history["ATTITUDE"]
    unwrapped = [atts[0].yaw]
    for a, b in itertools.pairwise(atts):
        unwrapped.append(unwrapped[-1] + math.remainder(b.yaw - a.yaw, 2 * math.pi))
    for i, (a, b) in enumerate(itertools.pairwise(atts)):
        ta, tb = a.time_boot_ms / 1000.0, b.time_boot_ms / 1000.0
        if ta <= t_s <= tb:
            k = (t_s - ta) / (tb - ta)
            yaw: float = unwrapped[i] + k * (unwrapped[i + 1] - unwrapped[i])
            return yaw
    raise AssertionError(f"no attitude around {t_s}")


def test_arducopter_flight_matches_the_firmware_notes() -> None:
    """GUIDED, arm, take off, forward, yaw, setpoint loss, flip, land: as measured."""
    # Slow at first: the check of the refusal must beat the readiness delay.
    with start_sim("ardupilot", speedup=2, ready_delay_s=8.0, boot_delay_s=1.5) as sim:
        c = Client(sim.pymavlink_url)
        try:
            hb = c.wait_heartbeat()
            assert (hb.type, hb.autopilot, hb.custom_mode) == (2, 3, 0)
            # The position estimate is not ready yet: GUIDED is refused.
            assert c.command(M.MAV_CMD_DO_SET_MODE, 1, GUIDED) == 4
            assert "Mode change to GUIDED failed: requires position" in c.texts
            sim.control("speedup 6")
            c.pump(
                lambda: getattr(c.last.get("EKF_STATUS_REPORT"), "flags", 0) == 0x33F
            )
            for msg_id in (32, 30, 85):  # position, attitude, target echo at 50 Hz
                assert c.set_interval(msg_id, 50) == 0
            assert c.set_interval(0, 20) == 0
            assert c.command(M.MAV_CMD_DO_SET_MODE, 1, GUIDED) == 0
            assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
            assert c.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5) == 0
            t_takeoff = c.t_s
            c.pump(lambda: bool(c.samples) and c.sample.height_m >= 4.75, 30)
            assert 6.3 <= c.t_s - t_takeoff <= 7.7
            c.run_for(3.0)

            sim.control("speedup 3")
            forward = every(c, 0.05, lambda: c.setpoint(2.0, 0.0, 0.0, 0.0))
            echo_from = len(c.history["POSITION_TARGET_LOCAL_NED"])
            c.setpoint(2.0, 0.0, 0.0, 0.0)
            c.run_for(3.3, each=forward)
            t_last_setpoint = c.t_s
            echoes = c.history["POSITION_TARGET_LOCAL_NED"][echo_from:]
            t0 = started(echoes, lambda e: e.type_mask == 3079 and e.vx > 1.9)
            assert echoes[-1].coordinate_frame == 1
            moved = c.sample_at(t0 + 3.0).north_m - c.sample_at(t0).north_m
            assert 4.1 <= moved <= 4.4, f"2 m/s for 3 s covered {moved:.2f} m"

            # Setpoint loss: the last command is flown for GUID_TIMEOUT, then it brakes.
            c.pump(lambda: c.sample.speed_m_s < 1.9)
            assert 3.15 <= c.t_s - t_last_setpoint <= 3.6
            c.pump(lambda: c.sample.speed_m_s < 0.2)
            assert 4.1 <= c.t_s - t_last_setpoint <= 4.8
            assert c.custom_mode == GUIDED
            c.run_for(1.0)

            turning = every(c, 0.05, lambda: c.setpoint(0.0, 0.0, 0.0, 0.3))
            att_from = max(0, len(c.history["ATTITUDE"]) - 2)
            c.setpoint(0.0, 0.0, 0.0, 0.3)
            c.run_for(3.3, each=turning)
            t0 = started(c.history["ATTITUDE"][att_from:], lambda a: a.yawspeed > 1e-3)
            turned = yaw_at(c, t0 + 3.0) - yaw_at(c, t0)
            assert 0.83 <= turned <= 0.89, f"0.3 rad/s for 3 s turned {turned:.3f} rad"

            # Climb for room, then FLIP: refused in GUIDED, allowed from ALT_HOLD.
            sim.control("speedup 6")
            c.run_for(4.0, each=every(c, 0.05, lambda: c.setpoint(0.0, 0.0, -2.0, 0.0)))
            c.run_for(1.0, each=every(c, 0.05, lambda: c.setpoint(0.0, 0.0, 0.0, 0.0)))
            sim.control("speedup 3")
            sticks = every(c, 0.1, lambda: c.rc_override(MID, MID, MID, MID))
            c.run_for(0.5, each=sticks)
            assert c.command(M.MAV_CMD_DO_SET_MODE, 1, FLIP) == 4
            assert "Mode change to FLIP failed: init failed" in c.texts
            assert c.command(M.MAV_CMD_DO_SET_MODE, 1, ALT_HOLD) == 0
            c.run_for(1.0, each=sticks)
            h_start = c.sample.height_m
            assert c.command(M.MAV_CMD_DO_SET_MODE, 1, FLIP) == 0
            t_flip = c.t_s
            beats = len(c.heartbeats)
            c.run_for(4.0, each=sticks)
            rolls = [
                a for a in c.history["ATTITUDE"] if a.time_boot_ms / 1000.0 > t_flip
            ]
            inverted = next(a for a in rolls if abs(a.roll) > math.radians(175))
            assert 0.45 <= inverted.time_boot_ms / 1000.0 - t_flip <= 0.7
            modes = [(t, hb.custom_mode) for t, hb in c.heartbeats[beats:]]
            assert any(mode == FLIP for _, mode in modes)
            t_back = next(t for t, mode in modes if mode == ALT_HOLD)
            assert 1.1 <= t_back - t_flip <= 1.45
            low = min(s.height_m for s in c.samples if s.t_s > t_flip)
            assert 3.4 <= h_start - low <= 4.4, f"flip lost {h_start - low:.2f} m"
            assert c.custom_mode == ALT_HOLD

            # Land: slow descent, touchdown, disarm by itself 2.6 s later
            # (measured on ArduCopter 4.7 SITL, tests/firmware).
            assert c.command(M.MAV_CMD_DO_SET_MODE, 1, GUIDED) == 0
            c.rc_override(0, 0, 0, 0)
            for msg_id, hz in ((85, -1), (30, 4), (32, 10)):
                c.command(
                    M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz if hz > 0 else -1
                )
            sim.control("speedup 10")
            assert c.command(M.MAV_CMD_NAV_LAND) == 0
            c.run_for(2.0)
            assert 0.4 <= c.sample.v_down_m_s <= 0.6
            c.pump(lambda: c.sample.height_m < 0.02 and c.sample.v_down_m_s < 0.01, 30)
            t_touchdown = c.t_s
            assert c.armed
            c.pump(lambda: not c.armed, 30)
            assert 2.0 <= c.t_s - t_touchdown <= 3.4
        finally:
            c.close()
        state = sim.status()
    assert state["errors"] == 0
    assert state["mode"] == "LAND"
    assert not state["armed"]


def test_px4_flight_matches_the_firmware_notes() -> None:
    """Offboard rules, 2 m/s forward, yaw, COM_OF_LOSS_T failsafe, take-off, land."""
    port = free_udp_port()
    mavlink = f"udpout://127.0.0.1:{port}"  # as PX4 SITL: it sends to a listener
    # NAV_MC_ALT_RAD small: the notes' take-off reached 2.5 m (by default PX4
    # ends it 0.8 m short, as tests/sim/test_px4.py checks).
    with start_sim(
        "px4",
        mavlink=mavlink,
        speedup=2,
        ready_delay_s=6.0,
        boot_delay_s=1.35,
        params={"NAV_MC_ALT_RAD": 0.05},
    ) as sim:
        assert sim.client_url == f"udpin://127.0.0.1:{port}"
        c = Client(sim.pymavlink_url)
        try:
            hb = c.wait_heartbeat()
            assert (hb.type, hb.autopilot, hb.custom_mode) == (2, 12, LOITER)
            # Pre-arm not ready yet: arming is refused.
            assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 1
            sim.control("speedup 6")
            c.pump(
                lambda: bool(
                    getattr(
                        c.last.get("SYS_STATUS"), "onboard_control_sensors_health", 0
                    )
                    & 0x10000000
                )
            )
            for msg_id in (32, 30):
                assert c.set_interval(msg_id, 50) == 0
            assert c.set_interval(0, 10) == 4  # PX4 keeps HEARTBEAT at 1 Hz
            # Offboard flight: a client late by COM_OF_LOSS_T (1 s simulated) would
            # see the failsafe, so keep the simulator slow enough for a loaded box.
            sim.control("speedup 3")
            # No stream: OFFBOARD is accepted disarmed, but arming is refused.
            assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 6) == 0
            assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 1
            hold = every(c, 0.05, lambda: c.setpoint(0.0, 0.0, 0.0, 0.0))
            c.run_for(1.5, each=hold)
            assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
            c.run_for(8.0, each=every(c, 0.05, lambda: c.setpoint(0.0, 0.0, -1.0, 0.0)))
            assert c.sample.height_m > 3.0
            c.run_for(3.0, each=hold)

            forward = every(c, 0.05, lambda: c.setpoint(2.0, 0.0, 0.0, 0.0))
            from_sample = len(c.samples) - 2
            c.setpoint(2.0, 0.0, 0.0, 0.0)
            c.run_for(3.3, each=forward)
            samples = c.history["LOCAL_POSITION_NED"][from_sample:]
            t0 = started(samples, lambda s: s.vx > 1e-3)
            moved = c.sample_at(t0 + 3.0).north_m - c.sample_at(t0).north_m
            assert 3.4 <= moved <= 4.1, f"2 m/s for 3 s covered {moved:.2f} m"
            assert 1.35 <= c.sample_at(t0 + 3.0).v_north_m_s <= 1.65
            c.run_for(5.0, each=hold)

            turning = every(c, 0.05, lambda: c.setpoint(0.0, 0.0, 0.0, 0.3))
            att_from = len(c.history["ATTITUDE"]) - 2
            c.setpoint(0.0, 0.0, 0.0, 0.3)
            c.run_for(3.3, each=turning)
            t0 = started(c.history["ATTITUDE"][att_from:], lambda a: a.yawspeed > 1e-3)
            turned = yaw_at(c, t0 + 3.0) - yaw_at(c, t0)
            assert 0.65 <= turned <= 0.75, f"0.3 rad/s for 3 s turned {turned:.3f} rad"
            c.run_for(2.0, each=hold)

            # Setpoint loss: COM_OF_LOSS_T = 1 s, then the failsafe's POSCTL descends.
            sim.control("speedup 3")
            c.setpoint(0.0, 0.0, 0.0, 0.0)
            t_last_setpoint = c.t_s
            texts = len(c.texts)
            c.pump(lambda: "Failsafe activated" in c.texts[texts:])
            assert 0.95 <= c.t_s - t_last_setpoint <= 1.3
            c.pump(lambda: c.custom_mode == POSCTL)
            c.run_for(2.0)
            assert 0.6 <= c.sample.v_down_m_s <= 0.75
            sim.control("speedup 10")
            c.pump(lambda: not c.armed, 30)
            assert c.sample.height_m < 0.05

            # NAV_TAKEOFF (NaN: MIS_TAKEOFF_ALT) and AUTO.LAND.
            sim.control("speedup 6")
            assert c.set_interval(245, 10) == 0  # EXTENDED_SYS_STATE
            nan = float("nan")
            assert c.command(M.MAV_CMD_NAV_TAKEOFF, *[nan] * 7) == 0
            assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
            c.pump(lambda: c.custom_mode == LOITER and c.sample.height_m > 2.3, 30)
            c.run_for(2.0)
            assert abs(c.sample.height_m - 2.5) < 0.1
            assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 6) == 0
            t_land = c.t_s
            c.pump(lambda: c.last["EXTENDED_SYS_STATE"].landed_state == 1, 30)
            # 1.5 m at MPC_LAND_SPEED, the last metre at MPC_LAND_CRWL, the
            # land detector's 2 s, as PX4 SIH lands in tests/firmware (one
            # flight from 2 m in FIRMWARE-NOTES.md, landed after 4.25 s, did
            # not crawl); disarmed COM_DISARM_LAND later.
            assert 6.9 <= c.t_s - t_land <= 8.3
            c.pump(lambda: not c.armed, 30)
            assert 8.9 <= c.t_s - t_land <= 10.5
        finally:
            c.close()
        assert sim.status()["errors"] == 0


def test_prints_its_ports_a_status_line_a_second_and_stops_on_sigint() -> None:
    """Ready line with the bound port; status lines each second; exit 0 on SIGINT."""
    sim = start_sim("px4")
    try:
        assert sim.mavlink_url.startswith("udpin://127.0.0.1:")
        assert not sim.mavlink_url.endswith(":0")
        c = Client(sim.pymavlink_url)
        try:
            c.send_heartbeat()  # on udpin the simulator answers whoever speaks first
            assert c.wait_heartbeat().custom_mode == LOITER
        finally:
            c.close()
        line = sim.wait_for_line(lambda s: s.startswith("t="))
        for part in ("AUTO.LOITER", "disarmed", "link=up"):
            assert part in line
    finally:
        assert sim.interrupt() == 0
    assert sim.lines[-1] == "wristlinkd sim: stopped"


def test_killed_and_restarted_on_the_same_port() -> None:
    """A simulator killed and started again on mavlink_url serves the same port."""
    first = start_sim("ardupilot")
    url = first.mavlink_url
    c = Client(first.pymavlink_url)
    c.wait_heartbeat()
    c.close()
    assert first.kill() == -signal.SIGKILL
    with start_sim("ardupilot", mavlink=url) as second:
        assert second.mavlink_url == url
        c = Client(second.pymavlink_url)
        try:
            assert c.wait_heartbeat().custom_mode == 0
        finally:
            c.close()


def test_bad_arguments_and_a_busy_port_exit_with_clear_codes(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """Bad options exit 2 with a hint; a port already in use exits 69."""
    assert main(["sim", "--param", "NO_SUCH=1"]) == 2
    assert "NO_SUCH" in capsys.readouterr().err
    assert main(["sim", "--speedup", "0"]) == 2
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        assert main(["sim", "--mavlink", f"tcpin://127.0.0.1:{port}"]) == 69
    assert "another simulator" in capsys.readouterr().err
