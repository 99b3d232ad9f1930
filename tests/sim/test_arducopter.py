"""ArduCopter's MAVLink behaviour, against FIRMWARE-NOTES.md and its source."""

from __future__ import annotations

import math

import pytest

from tests.sim.harness import M, Rig, arducopter_hovering as hovering
from wristlinkd.sim import (
    Autopilot,
    AutopilotSettings,
    CopterMode,
    EmulatedArduCopter,
    make_autopilot,
    make_vehicle,
)
from wristlinkd.sim.arducopter import ECHO_MASK_POSITION, ECHO_MASK_VELOCITY

ACCEPTED = M.MAV_RESULT_ACCEPTED
FAILED = M.MAV_RESULT_FAILED
GUIDED, ALT_HOLD, LAND, FLIP, STABILIZE = 4, 2, 9, 14, 0
MID = 1500


def copter(**kw: float) -> Rig:
    """Return a booted ArduCopter whose EKF is ready after 1 s (by default)."""
    return Rig.make(Autopilot.ARDUPILOT, **kw)  # type: ignore[arg-type]


def test_heartbeat_carries_arducopter_identity_and_mode() -> None:
    """HEARTBEAT: quadrotor, ArduPilotMega, custom_mode = mode, base_mode flags."""
    rig = copter()
    rig.run(1.1)
    hb = rig.last("HEARTBEAT")
    assert (hb.type, hb.autopilot) == (
        M.MAV_TYPE_QUADROTOR,
        M.MAV_AUTOPILOT_ARDUPILOTMEGA,
    )
    assert hb.custom_mode == STABILIZE
    # STABILIZE_ENABLED | MANUAL_INPUT_ENABLED | CUSTOM_MODE_ENABLED
    assert hb.base_mode == 16 | 64 | 1
    assert hb.system_status == M.MAV_STATE_STANDBY
    rig.set_mode(1, GUIDED)
    rig.arm()
    rig.run(1.0)
    hb = rig.last("HEARTBEAT")
    assert hb.custom_mode == GUIDED
    assert hb.base_mode == 16 | 8 | 64 | 128 | 1


def test_silent_until_booted_then_says_hello() -> None:
    """Nothing is sent before the boot delay; then a banner and heartbeats."""
    settings = AutopilotSettings(Autopilot.ARDUPILOT)
    ap = make_autopilot(settings, make_vehicle(Autopilot.ARDUPILOT), 0.0)
    assert ap.boot_delay_s == EmulatedArduCopter.BOOT_DELAY_S
    assert ap.ready_delay_s == 42.0  # the measured 41-44 s
    ap.advance(1.4)
    assert ap.drain() == []
    ap.advance(1.6)
    kinds = [m.get_type() for m in ap.drain()]
    assert kinds[:2] == ["STATUSTEXT", "STATUSTEXT"]
    assert "HEARTBEAT" in kinds


def test_guided_and_arming_wait_for_the_position_estimate() -> None:
    """Before the EKF uses GPS: GUIDED and arming refused, flags 0xa7; then 0x33f."""
    rig = copter(ready_delay_s=5.0)
    rig.run(1.0)
    since = len(rig.out)
    assert rig.set_mode(1, GUIDED) == FAILED
    assert rig.texts(since) == ["Mode change to GUIDED failed: requires position"]
    since = len(rig.out)
    assert rig.arm() == FAILED
    assert rig.texts(since) == ["Arm: Need Position Estimate"]
    assert rig.last("EKF_STATUS_REPORT").flags == 0xA7
    assert not rig.sent("LOCAL_POSITION_NED")  # no relative position yet
    assert rig.last("GLOBAL_POSITION_INT").lat == 0
    rig.run(5.5)
    assert rig.last("EKF_STATUS_REPORT").flags == 0x33F
    assert rig.set_mode(1, GUIDED) == ACCEPTED
    assert rig.arm() == ACCEPTED


def test_prearm_bit_is_no_readiness_signal() -> None:
    """SYS_STATUS's pre-arm health flickers on while arming is still refused."""
    rig = copter(ready_delay_s=20.0)
    healthy_while_refused = []
    for _ in range(19):
        rig.run(1.0)
        bit = rig.last("SYS_STATUS").onboard_control_sensors_health & 0x10000000
        if bit:
            healthy_while_refused.append(rig.t)
    assert healthy_while_refused
    assert rig.arm() == FAILED


def test_arming_refused_in_land_flip_or_with_throttle_up() -> None:
    """Arming is refused in LAND, and in STABILIZE with the throttle up."""
    rig = copter()
    rig.run(1.0)
    assert rig.set_mode(1, LAND) == ACCEPTED
    since = len(rig.out)
    assert rig.arm() == FAILED
    assert "Arm: Mode not armable" in rig.texts(since)
    assert rig.set_mode(1, STABILIZE) == ACCEPTED
    rig.rc(MID, MID, 1400, MID)
    since = len(rig.out)
    assert rig.arm() == FAILED
    assert "Arm: Throttle too high" in rig.texts(since)
    rig.rc(MID, MID, 1000, MID)
    assert rig.arm() == ACCEPTED


def test_takeoff_only_armed_in_guided_and_reaches_height_as_measured() -> None:
    """NAV_TAKEOFF: result 4 unless armed in GUIDED; 5 m -> 4.75 m in 6.6-7.4 s."""
    rig = copter()
    rig.run(1.0)
    takeoff = M.MAV_CMD_NAV_TAKEOFF
    assert rig.command(takeoff, 0, 0, 0, 0, 0, 0, 5) == FAILED  # disarmed
    rig.rc(MID, MID, 1000, MID)
    assert rig.arm() == ACCEPTED
    assert rig.command(takeoff, 0, 0, 0, 0, 0, 0, 5) == FAILED  # STABILIZE
    assert rig.set_mode(1, GUIDED) == ACCEPTED
    assert rig.command(takeoff, 0, 0, 0, 0, 0, 0, 5) == ACCEPTED
    rig.run(0.5)
    assert rig.last("EXTENDED_SYS_STATE").landed_state in (
        M.MAV_LANDED_STATE_ON_GROUND,
        M.MAV_LANDED_STATE_TAKEOFF,
    )
    took = rig.run_until(lambda: rig.state.height_m >= 4.75) + 0.5
    assert 6.6 <= took <= 7.4
    rig.run(3.0)
    assert rig.state.height_m == pytest.approx(5.0, abs=0.05)
    assert rig.last("EXTENDED_SYS_STATE").landed_state == M.MAV_LANDED_STATE_IN_AIR
    assert rig.command(takeoff, 0, 0, 0, 0, 0, 0, 8) == FAILED  # already flying


def test_body_frame_is_rotated_by_yaw_only_and_frames_8_and_9_agree() -> None:
    """Body-frame velocity turns with the heading; frames 8 and 9 behave alike."""
    ends = []
    for frame in (M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED):
        rig = hovering()
        rig.run(5.0, rig.streaming(yaw_rate=math.pi / 10))  # turn 90 degrees
        rig.run(1.0, rig.streaming())
        east0 = rig.state.east_m
        rig.run(3.0, rig.streaming(1.0, frame=frame))
        assert rig.state.east_m - east0 > 2.0
        ends.append((round(rig.state.north_m, 6), round(rig.state.east_m, 6)))
    assert ends[0] == ends[1]


def test_local_frames_take_ned_velocity_and_positions() -> None:
    """Frame 1 velocity is NED; a frame-1 or frame-7 position is flown to."""
    rig = hovering()
    rig.run(2.0, rig.streaming(0.0, 1.0, frame=M.MAV_FRAME_LOCAL_NED))
    assert rig.state.v_east_m_s > 0.5
    rig.setpoint(frame=M.MAV_FRAME_LOCAL_NED, mask=0b110111111000, x=10, y=0, z=-5)
    rig.run(20.0)
    assert rig.state.north_m == pytest.approx(10.0, abs=0.1)
    echo = rig.last("POSITION_TARGET_LOCAL_NED")
    assert (echo.coordinate_frame, echo.type_mask) == (1, ECHO_MASK_POSITION)
    assert echo.x == pytest.approx(10.0)
    rig.setpoint(frame=M.MAV_FRAME_LOCAL_OFFSET_NED, mask=0b110111111000, x=0, y=5, z=0)
    rig.run(20.0)
    assert rig.state.east_m == pytest.approx(
        rig.last("POSITION_TARGET_LOCAL_NED").y, abs=0.1
    )


def test_echoes_accepted_velocity_in_frame_1_mask_3079() -> None:
    """POSITION_TARGET_LOCAL_NED echoes the velocity target: frame 1, mask 3079, NED."""
    rig = hovering()
    rig.run(5.0, rig.streaming(yaw_rate=math.pi / 10))  # face east
    rig.run(1.0, rig.streaming(2.0))
    echo = rig.last("POSITION_TARGET_LOCAL_NED")
    assert (echo.coordinate_frame, echo.type_mask) == (1, 3079)
    assert ECHO_MASK_VELOCITY == 3079
    assert echo.vy == pytest.approx(2.0, abs=0.01)
    assert echo.vx == pytest.approx(0.0, abs=0.01)


@pytest.mark.parametrize(
    ("frame", "mask"),
    [(M.MAV_FRAME_BODY_NED, 1511), (M.MAV_FRAME_BODY_FRD, 1479)],
    ids=["one-velocity-axis-ignored", "frame-12"],
)
def test_partial_mask_or_unsupported_frame_stops_silently(
    frame: int, mask: int
) -> None:
    """Ignoring one velocity axis, or frame 12, stops and holds with no message."""
    rig = hovering()
    rig.run(3.0, rig.streaming(2.0))
    assert rig.state.v_north_m_s > 1.5
    since = len(rig.out)
    rig.run(6.0, rig.streaming(2.0, frame=frame, mask=mask))
    assert rig.state.ground_speed_m_s < 0.05
    assert rig.copter.mode == CopterMode.GUIDED
    assert rig.texts(since) == []
    assert rig.last("POSITION_TARGET_LOCAL_NED").type_mask == ECHO_MASK_POSITION


def test_nonsense_velocity_stops_and_holds() -> None:
    """A NaN or absurd velocity is refused as ArduCopter's sanity check does: hold."""
    rig = hovering()
    rig.run(2.0, rig.streaming(2.0))
    rig.setpoint(float("nan"))
    rig.run(6.0)
    assert rig.state.ground_speed_m_s < 0.05
    rig.run(1.0, rig.streaming(5000.0))
    assert rig.state.ground_speed_m_s < 0.5


def test_setpoints_are_ignored_outside_guided() -> None:
    """In ALT_HOLD, SET_POSITION_TARGET_LOCAL_NED changes nothing."""
    rig = hovering()
    rig.rc(MID, MID, MID, MID)
    assert rig.set_mode(1, ALT_HOLD) == ACCEPTED
    rig.run(3.0, rig.streaming(2.0))
    assert rig.state.ground_speed_m_s < 0.01
    assert not rig.sent("POSITION_TARGET_LOCAL_NED", len(rig.out) - 20)


def test_guid_timeout_flies_on_then_brakes_and_stays_guided() -> None:
    """Stream stops: flies on 3.3-3.4 s (yaw too), <0.2 m/s by ~4.4 s, in GUIDED."""
    rig = hovering()
    rig.run(4.0, rig.streaming(2.0, yaw_rate=0.2))
    assert rig.state.yaw_rate_rad_s == pytest.approx(0.2, abs=0.01)
    kept = rig.run_until(lambda: rig.state.ground_speed_m_s < 1.95)
    assert 3.3 <= kept <= 3.4
    assert rig.state.yaw_rate_rad_s < 0.2  # yaw rate zeroed with the velocity
    stopped = kept + rig.run_until(lambda: rig.state.ground_speed_m_s < 0.2)
    assert 4.2 <= stopped <= 4.6
    rig.run(3.0)
    assert rig.ap.mode_name == "GUIDED"
    assert rig.state.ground_speed_m_s < 0.05


def test_guid_timeout_of_one_s_brakes_at_1_35_s() -> None:
    """With GUID_TIMEOUT = 1 it brakes 1.35 s after the last setpoint."""
    rig = hovering(params={"GUID_TIMEOUT": 1.0})
    rig.run(4.0, rig.streaming(2.0))
    kept = rig.run_until(lambda: rig.state.v_north_m_s < 1.95)
    assert 1.3 <= kept <= 1.4


def _hold_mid_sticks(rig: Rig) -> None:
    rig.rc(MID, MID, MID, MID)


def test_flip_refused_from_guided_with_a_statustext() -> None:
    """FLIP from GUIDED: result 4, "Mode change to FLIP failed: init failed"."""
    rig = hovering(height_m=10.0)
    since = len(rig.out)
    assert rig.set_mode(1, FLIP) == FAILED
    assert rig.texts(since) == ["Mode change to FLIP failed: init failed"]
    assert rig.copter.mode == CopterMode.GUIDED


def test_flip_from_alt_hold_rolls_360_and_returns_as_measured() -> None:
    """From ALT_HOLD: inverted ~0.56 s, back in ALT_HOLD ~1.23 s, ~3.9 m lost."""
    rig = hovering(height_m=15.0)
    rig.run(1.0, lambda t: _hold_mid_sticks(rig))
    assert rig.set_mode(1, ALT_HOLD) == ACCEPTED
    rig.run(1.0, lambda t: _hold_mid_sticks(rig))
    start_h = rig.state.height_m
    assert rig.set_mode(1, FLIP) == ACCEPTED
    times: dict[str, float] = {}
    low = [start_h]
    t0 = rig.t

    def watch(t: float) -> None:
        if t - t0 < 1e-9:
            return
        if "inverted" not in times and abs(rig.state.roll_rad) > math.radians(175):
            times["inverted"] = t - t0
        if "back" not in times and rig.copter.mode == CopterMode.ALT_HOLD:
            times["back"] = t - t0
        low[0] = min(low[0], rig.state.height_m)
        if round((t - t0) * 100) % 10 == 0:
            _hold_mid_sticks(rig)

    rig.run(5.0, watch)
    assert 0.50 <= times["inverted"] <= 0.62
    assert 1.15 <= times["back"] <= 1.30
    assert 3.6 <= start_h - low[0] <= 4.2
    assert rig.copter.mode == CopterMode.ALT_HOLD
    assert abs(rig.state.roll_rad) < math.radians(5)


def test_left_roll_stick_flips_left() -> None:
    """Roll stick left of centre at the start flips to the left (negative roll)."""
    rig = hovering(height_m=15.0)
    rig.rc(1400, MID, MID, MID)
    rig.set_mode(1, ALT_HOLD)
    rig.set_mode(1, FLIP)
    rig.run(0.3, lambda t: rig.rc(1400, MID, MID, MID))
    assert rig.state.roll_rad < -0.5


def test_flip_refused_on_the_ground_or_without_throttle_in_stabilize() -> None:
    """FLIP needs to be flying, and in STABILIZE/ACRO a throttle above zero."""
    rig = copter()
    rig.run(1.0)
    assert rig.set_mode(1, ALT_HOLD) == ACCEPTED
    rig.arm()
    assert rig.set_mode(1, FLIP) == FAILED  # landed
    air = hovering(height_m=10.0)
    air.rc(MID, MID, 1000, MID)
    air.set_mode(1, STABILIZE)
    assert air.set_mode(1, FLIP) == FAILED


def test_alt_hold_descends_without_a_throttle_override() -> None:
    """SITL's idle throttle (1000) descends at PILOT_SPEED_UP; mid stick holds."""
    rig = hovering(height_m=20.0)
    assert rig.set_mode(1, ALT_HOLD) == ACCEPTED
    rig.run(2.0)
    assert rig.state.v_down_m_s == pytest.approx(2.5, abs=0.05)
    rig.run(2.0, lambda t: _hold_mid_sticks(rig))
    assert abs(rig.state.v_down_m_s) < 0.01


def test_rc_override_only_from_the_gcs_and_it_expires() -> None:
    """Only SYSID_MYGCS may override; overrides lapse after RC_OVERRIDE_TIME."""
    rig = copter()
    rig.run(1.0)
    rig.rc(MID, MID, 1700, MID, source_system=42)
    assert rig.copter.radio.pwm(3) == 1000
    rig.rc(MID, MID, 1700, MID)
    assert rig.copter.radio.pwm(3) == 1700
    rig.run(2.9)
    assert rig.copter.radio.pwm(3) == 1700
    rig.run(0.2)
    assert rig.copter.radio.pwm(3) == 1000
    rig.rc(MID, MID, 1700, MID)
    rig.rc(0, 65535, 0, 65535)
    assert rig.copter.radio.pwm(3) == 1000
    assert rig.copter.radio.pwm(2) == MID


def test_land_descends_slowly_and_disarms_after_touchdown() -> None:
    """LAND: ~0.5 m/s below LAND_ALT_LOW; disarms by itself 2.6 s after touchdown.

    FIRMWARE-NOTES.md said 11-12 s; ArduCopter 4.7 SITL measured by
    tests/firmware lands, reports landed 2.1 s after touchdown and disarms
    0.5 s later (the firmware wins).
    """
    rig = hovering()
    assert rig.command(M.MAV_CMD_NAV_LAND) == ACCEPTED
    assert rig.copter.mode == CopterMode.LAND
    rig.run(3.0)
    assert rig.state.v_down_m_s == pytest.approx(0.5, abs=0.02)
    assert rig.last("EXTENDED_SYS_STATE").landed_state == M.MAV_LANDED_STATE_LANDING
    rig.run_until(lambda: rig.state.on_ground)
    assert rig.ap.armed
    after = rig.run_until(lambda: not rig.ap.armed)
    assert 2.4 <= after <= 3.0


def test_disarms_ten_s_after_arming_without_takeoff() -> None:
    """DISARM_DELAY: armed on the ground with the throttle low disarms after 10 s."""
    rig = copter()
    rig.run(1.0)
    rig.set_mode(1, GUIDED)
    rig.arm()
    assert rig.run_until(lambda: not rig.ap.armed) == pytest.approx(10.0, abs=0.02)


def test_disarm_in_flight_needs_force() -> None:
    """MAVLink disarm while flying fails unless forced (21196)."""
    rig = hovering()
    assert rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == FAILED
    assert rig.ap.armed
    assert rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196) == ACCEPTED
    rig.run(2.0)
    assert rig.state.on_ground


def test_message_intervals_set_rates_and_unknown_ids_fail() -> None:
    """SET_MESSAGE_INTERVAL changes a stream's rate; -1 stops it; unknown id fails."""
    rig = hovering()
    interval = M.MAV_CMD_SET_MESSAGE_INTERVAL
    assert rig.command(interval, M.MAVLINK_MSG_ID_ATTITUDE, 20_000) == ACCEPTED
    since = len(rig.out)
    rig.run(1.0)
    assert len(rig.sent("ATTITUDE", since)) == pytest.approx(50, abs=1)
    assert rig.command(interval, M.MAVLINK_MSG_ID_ATTITUDE, -1) == ACCEPTED
    since = len(rig.out)
    rig.run(1.0)
    assert rig.sent("ATTITUDE", since) == []
    assert rig.command(interval, M.MAVLINK_MSG_ID_ATTITUDE, 0) == ACCEPTED
    since = len(rig.out)
    rig.run(1.0)
    assert len(rig.sent("ATTITUDE", since)) == pytest.approx(4, abs=1)
    assert rig.command(interval, 12345, 100_000) == FAILED
    assert (
        rig.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)
        == ACCEPTED
    )
    assert rig.last("HOME_POSITION").latitude == round(EmulatedArduCopter.HOME[0] * 1e7)


def test_telemetry_reports_the_vehicle() -> None:
    """LOCAL_POSITION_NED, GLOBAL_POSITION_INT and ATTITUDE agree with the state."""
    rig = hovering()
    rig.run(1.0)
    lp = rig.last("LOCAL_POSITION_NED")
    assert lp.z == pytest.approx(-5.0, abs=0.02)
    gp = rig.last("GLOBAL_POSITION_INT")
    assert gp.relative_alt == pytest.approx(5000, abs=20)
    assert gp.alt == pytest.approx((EmulatedArduCopter.HOME[2] + 5.0) * 1000, abs=20)
    assert rig.last("ATTITUDE").time_boot_ms == pytest.approx(rig.t * 1000, abs=300)
    status = rig.last("SYS_STATUS")
    assert 14_000 < status.voltage_battery < 17_000
    assert 0 < status.battery_remaining <= 100


def test_params_read_and_set() -> None:
    """PARAM_SET changes a parameter and echoes PARAM_VALUE; unknown names ignored."""
    rig = copter()
    rig.send(
        M.MAVLink_param_set_message(1, 1, b"GUID_TIMEOUT", 1.5, M.MAV_PARAM_TYPE_REAL32)
    )
    value = rig.last("PARAM_VALUE")
    assert (value.param_id, value.param_value) == ("GUID_TIMEOUT", 1.5)
    assert rig.ap.param("GUID_TIMEOUT") == 1.5
    since = len(rig.out)
    rig.send(M.MAVLink_param_set_message(1, 1, b"NO_SUCH", 1.0, 9))
    assert rig.sent("PARAM_VALUE", since) == []
    rig.send(M.MAVLink_param_request_read_message(1, 1, b"SYSID_MYGCS", -1))
    assert rig.last("PARAM_VALUE").param_value == 255
    since = len(rig.out)
    rig.send(M.MAVLink_param_request_list_message(1, 1))
    assert len(rig.sent("PARAM_VALUE", since)) == len(rig.ap.params)


def test_unknown_commands_are_unsupported_and_deny_next_refuses_once() -> None:
    """Unsimulated commands are UNSUPPORTED; a scripted denial hits one command."""
    rig = copter()
    rig.run(1.0)
    assert rig.command(M.MAV_CMD_DO_SET_SERVO, 1, 1500) == M.MAV_RESULT_UNSUPPORTED
    rig.ap.deny_next_command()
    assert rig.set_mode(1, GUIDED) == FAILED
    assert rig.copter.mode == CopterMode.STABILIZE
    assert rig.set_mode(1, GUIDED) == ACCEPTED


def test_set_mode_message_is_acked_with_its_message_id() -> None:
    """SET_MODE (message 11) changes mode; ArduPilot acks it as command 11."""
    rig = copter()
    rig.run(1.0)
    rig.send(M.MAVLink_set_mode_message(1, 1, GUIDED))
    ack = rig.last("COMMAND_ACK")
    assert (ack.command, ack.result) == (11, ACCEPTED)
    assert rig.copter.mode == CopterMode.GUIDED


def test_reboot_command_is_refused_armed_and_requested_disarmed() -> None:
    """PREFLIGHT_REBOOT_SHUTDOWN(1): refused while armed, else flags a reboot."""
    rig = hovering()
    reboot = M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN
    assert rig.command(reboot, 1) == FAILED
    ground = copter()
    assert ground.command(reboot, 1) == ACCEPTED
    assert ground.ap.reboot_requested
