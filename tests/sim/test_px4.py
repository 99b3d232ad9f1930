"""PX4's MAVLink behaviour, against FIRMWARE-NOTES.md."""

from __future__ import annotations

import math
import struct

import pytest

from tests.sim.harness import M, Rig, px4_offboard_hovering as offboard_hover
from wristlinkd.sim import Autopilot, EmulatedPx4, Px4Mode

ACCEPTED = M.MAV_RESULT_ACCEPTED
REJECTED = M.MAV_RESULT_TEMPORARILY_REJECTED
LOITER = 50593792
OFFBOARD = 393216
POSCTL = 196608
TAKEOFF = 33816576
LAND = 100925440
NAN = float("nan")


def px4(**kw: float) -> Rig:
    """Return a booted PX4 whose pre-arm check passes after 1 s (by default)."""
    return Rig.make(Autopilot.PX4, **kw)  # type: ignore[arg-type]


def taken_off(**kw: float) -> Rig:
    """Return a PX4 that took off by NAV_TAKEOFF (NaN) and loiters 3 s after."""
    rig = px4(**kw)
    rig.run(1.5)
    rig.command(M.MAV_CMD_NAV_TAKEOFF, *[NAN] * 7)
    rig.arm()
    rig.run_until(lambda: rig.ap.custom_mode == LOITER, 20.0)
    rig.run(3.0)
    return rig


def test_custom_mode_values_match_the_measured_ones() -> None:
    """main << 16 | sub << 24: the values PX4 reported."""
    assert Px4Mode.AUTO_LOITER == LOITER
    assert Px4Mode.AUTO_TAKEOFF == TAKEOFF
    assert Px4Mode.AUTO_LAND == LAND
    assert Px4Mode.OFFBOARD == OFFBOARD
    assert Px4Mode.POSCTL == POSCTL
    assert Px4Mode.from_main_sub(4, 6) is Px4Mode.AUTO_LAND
    assert Px4Mode.from_main_sub(8, 0) is None


def test_heartbeat_is_px4_in_auto_loiter() -> None:
    """HEARTBEAT: type 2, autopilot 12, AUTO.LOITER, about 1.35 s after power-on."""
    rig = Rig.make(Autopilot.PX4, boot_delay_s=1.35)
    rig.run(0.1)
    hb = rig.last("HEARTBEAT")
    assert (hb.type, hb.autopilot, hb.custom_mode) == (2, 12, LOITER)
    assert hb.base_mode == 1 | 4 | 8 | 16  # CUSTOM | AUTO | GUIDED | STABILIZE
    assert EmulatedPx4.BOOT_DELAY_S == 1.35


def test_prearm_bit_only_in_health_after_the_delay() -> None:
    """The pre-arm bit appears in SYS_STATUS health (only) once checks pass."""
    rig = px4(ready_delay_s=8.0)
    rig.run(7.0)
    status = rig.last("SYS_STATUS")
    assert not status.onboard_control_sensors_health & 0x10000000
    assert rig.arm() == REJECTED
    rig.run(2.0)
    status = rig.last("SYS_STATUS")
    assert status.onboard_control_sensors_health & 0x10000000
    assert not status.onboard_control_sensors_present & 0x10000000
    assert rig.arm() == ACCEPTED


def test_offboard_accepted_disarmed_but_arming_needs_a_stream() -> None:
    """Without setpoints: DO_SET_MODE(1, 6) accepted while disarmed, ARM refused (1)."""
    rig = px4()
    rig.run(1.5)
    assert rig.set_mode(1, 6) == ACCEPTED
    assert rig.ap.custom_mode == OFFBOARD
    assert rig.arm() == REJECTED
    rig.run(1.5, rig.streaming())
    assert rig.arm() == ACCEPTED


def test_offboard_refused_armed_without_a_stream() -> None:
    """Armed in AUTO.LOITER with no setpoint stream, OFFBOARD is refused."""
    rig = px4()
    rig.run(1.5)
    assert rig.arm() == ACCEPTED
    assert rig.set_mode(1, 6) == REJECTED
    assert rig.ap.custom_mode == LOITER


def test_climb_in_offboard_takes_off_1_4_s_after_arming() -> None:
    """vz = -1: take-off 1.4 s after arming; about 2.6 m in 7 s of streaming."""
    rig = px4()
    rig.run(1.0)
    rig.run(1.5, rig.streaming())
    rig.set_mode(1, 6)
    rig.arm()
    climb = rig.streaming(vz=-1.0)
    lift = rig.run_until(
        lambda: (
            rig.last("EXTENDED_SYS_STATE").landed_state != M.MAV_LANDED_STATE_ON_GROUND
        ),
        5.0,
        climb,
    )
    assert 1.4 <= lift <= 2.0  # detected at the next 1 Hz report
    assert not rig.ap.landed
    rig.run(7.0 - 1.5 - lift, climb)
    assert 2.2 <= rig.state.height_m <= 2.9


def test_setpoint_loss_fails_safe_to_posctl_descends_lands_disarms() -> None:
    """Stream stops: "Failsafe activated" 1.05-1.11 s later, POSCTL, descends."""
    rig = offboard_hover()
    rig.setpoint()  # the last one
    since = len(rig.out)
    took = rig.run_until(lambda: "Failsafe activated" in rig.texts(since), 3.0)
    assert 1.05 <= took <= 1.11
    assert rig.ap.custom_mode == POSCTL
    rig.run(2.0)
    assert rig.last("HEARTBEAT").custom_mode == POSCTL
    assert rig.last("HEARTBEAT").system_status == M.MAV_STATE_CRITICAL
    assert 0.6 <= rig.state.v_down_m_s <= 0.75
    rig.run_until(lambda: not rig.ap.armed, 30.0)
    assert rig.state.on_ground
    rig.run(1.0, rig.streaming())
    assert rig.ap.custom_mode == POSCTL  # setpoints do not bring OFFBOARD back


def test_setpoint_loss_action_can_be_land() -> None:
    """COM_OBL_RC_ACT = 4 (Land): the failsafe switches to AUTO.LAND."""
    rig = offboard_hover(params={"COM_OBL_RC_ACT": 4})
    rig.run(1.5)
    assert rig.ap.custom_mode == LAND


def test_frames_other_than_1_and_8_are_refused_with_a_statustext() -> None:
    """Frame 7 is not a PX4 offboard frame: STATUSTEXT, and it keeps no stream alive."""
    rig = px4()
    rig.run(1.5)
    since = len(rig.out)
    rig.run(1.5, rig.streaming(frame=M.MAV_FRAME_LOCAL_OFFSET_NED))
    assert "SET_POSITION_TARGET_LOCAL_NED coordinate frame 7 unsupported" in rig.texts(
        since
    )
    assert rig.set_mode(1, 6) == ACCEPTED
    assert rig.arm() == REJECTED


def test_local_frame_velocity_is_ned_and_partial_masks_stop() -> None:
    """Frame 1 velocity is NED; a velocity with one axis ignored stops and waits."""
    rig = offboard_hover()
    rig.run(3.0, rig.streaming(0.0, 1.5, frame=M.MAV_FRAME_LOCAL_NED))
    assert rig.state.v_east_m_s > 1.0
    rig.run(4.0, rig.streaming(2.0, mask=1511))
    assert rig.state.ground_speed_m_s < 0.05
    assert rig.ap.custom_mode == OFFBOARD


def test_nav_takeoff_climbs_to_mis_takeoff_alt_then_loiters() -> None:
    """NAV_TAKEOFF (NaN): AUTO.TAKEOFF, then AUTO.LOITER within NAV_MC_ALT_RAD.

    PX4 v1.14 SITL (tests/firmware) ends the take-off 0.8 m short of the
    altitude and holds where it stops: about 2.0 m for 2.5 m.
    """
    rig = px4()
    rig.run(1.5)
    assert rig.command(M.MAV_CMD_NAV_TAKEOFF, *[NAN] * 7) == ACCEPTED
    assert rig.ap.custom_mode == TAKEOFF
    assert rig.arm() == ACCEPTED
    rig.run_until(lambda: rig.ap.custom_mode == LOITER, 20.0)
    assert rig.state.height_m == pytest.approx(2.5 - 0.8, abs=0.1)
    rig.run(3.0)
    assert 1.8 <= rig.state.height_m <= 2.3


def test_nav_takeoff_with_a_tight_acceptance_reaches_the_altitude() -> None:
    """With NAV_MC_ALT_RAD small, the take-off stops at the altitude itself."""
    rig = taken_off(params={"NAV_MC_ALT_RAD": 0.05})  # type: ignore[arg-type]
    assert rig.state.height_m == pytest.approx(2.5, abs=0.15)


def test_nav_takeoff_altitude_is_amsl_with_a_minimum() -> None:
    """param7 is AMSL; one below home + MIS_TAKEOFF_ALT is raised, with a STATUSTEXT."""
    rig = px4()
    rig.run(1.5)
    since = len(rig.out)
    rig.command(M.MAV_CMD_NAV_TAKEOFF, NAN, NAN, NAN, NAN, NAN, NAN, 5.0)
    assert any("minimum takeoff altitude" in t for t in rig.texts(since))
    rig.command(
        M.MAV_CMD_NAV_TAKEOFF, NAN, NAN, NAN, NAN, NAN, NAN, EmulatedPx4.HOME[2] + 4.0
    )
    rig.arm()
    rig.run_until(lambda: rig.ap.custom_mode == LOITER, 20.0)
    rig.run(3.0)
    assert 3.3 <= rig.state.height_m <= 3.8  # 4 m less NAV_MC_ALT_RAD, braking


def test_auto_land_crawls_the_last_metre_lands_and_disarms() -> None:
    """AUTO.LAND from 2.5 m: 0.7 m/s, MPC_LAND_CRWL below 1 m, disarmed 2 s later.

    PX4 SIH's AUTO.LAND flights in tests/firmware slow to 0.2-0.3 m/s for
    the last metre (MPC_LAND_ALT3, with its distance to the ground); one
    flight from 2.5 m in FIRMWARE-NOTES.md landed after 4.25 s, without.
    """
    rig = taken_off(params={"NAV_MC_ALT_RAD": 0.05})  # type: ignore[arg-type]
    assert rig.set_mode(1, 4, 6) == ACCEPTED
    landed = rig.run_until(lambda: rig.state.height_m < 1.5, 10.0)
    assert rig.state.v_down_m_s == pytest.approx(0.7, abs=0.05)
    landed += rig.run_until(lambda: rig.state.height_m < 0.5, 10.0)
    assert rig.state.v_down_m_s == pytest.approx(0.3, abs=0.05)
    landed += rig.run_until(lambda: rig.ap.landed, 15.0)
    assert 7.0 <= landed <= 7.8  # 1.5 m at 0.7, 1 m at 0.3, the detector 2 s
    disarmed = rig.run_until(lambda: not rig.ap.armed, 5.0)
    assert disarmed == pytest.approx(2.0, abs=0.1)  # COM_DISARM_LAND


def test_disarms_without_takeoff_after_com_disarm_prflt() -> None:
    """Armed on the ground with no take-off, PX4 disarms after 10 s."""
    rig = px4()
    rig.run(1.5)
    rig.arm()
    assert rig.run_until(lambda: not rig.ap.armed) == pytest.approx(10.0, abs=0.02)


def test_message_intervals_as_measured() -> None:
    """SET_MESSAGE_INTERVAL works for 32, 30, 245, 242, 24, 1; not for HEARTBEAT."""
    rig = px4()
    for msg_id in (32, 30, 245, 242, 24, 1):
        assert rig.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 100_000) == ACCEPTED
    assert (
        rig.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 100_000) == M.MAV_RESULT_FAILED
    )
    rig.run(0.55)
    since = len(rig.out)
    rig.run(2.0)
    assert len(rig.sent("HEARTBEAT", since)) == 2
    assert len(rig.sent("EXTENDED_SYS_STATE", since)) == pytest.approx(20, abs=1)


def test_integer_params_travel_bytewise() -> None:
    """PX4 puts INT32 parameters' bits in the float (COM_OBL_RC_ACT)."""
    rig = px4()
    wire = struct.unpack("<f", struct.pack("<i", 4))[0]
    rig.send(
        M.MAVLink_param_set_message(
            1, 1, b"COM_OBL_RC_ACT", wire, M.MAV_PARAM_TYPE_INT32
        )
    )
    assert rig.ap.param("COM_OBL_RC_ACT") == 4.0
    echoed = rig.last("PARAM_VALUE")
    assert struct.unpack("<i", struct.pack("<f", echoed.param_value))[0] == 4


def test_disarm_in_flight_refused_and_unknown_modes_unsupported() -> None:
    """PX4 will not disarm in the air; a mode it lacks (no FLIP) is UNSUPPORTED."""
    rig = offboard_hover()
    assert rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == REJECTED
    assert rig.set_mode(1, 8) == M.MAV_RESULT_UNSUPPORTED
    assert rig.ap.custom_mode == OFFBOARD
    assert math.isfinite(rig.state.height_m)
