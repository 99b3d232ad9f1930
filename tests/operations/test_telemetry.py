"""Decoded telemetry becomes VehicleTelemetry (readiness, height, airborne)."""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from wristlinkd.adapters.vehicle.base import Autopilot
from wristlinkd.adapters.vehicle.decode import decode
from wristlinkd.operations.telemetry import TelemetryTracker

CODEC = mav.MAVLink(None, srcSystem=1, srcComponent=1)


def update(t: TelemetryTracker, msg: Any, now: float) -> bool:
    """Decode ``msg`` as the link does and apply it."""
    decoded = decode(msg)
    assert decoded is not None
    return t.update(decoded, now)


def heartbeat(custom_mode: int, armed: bool = False, autopilot: int = 3) -> Any:
    """Return a vehicle HEARTBEAT."""
    return CODEC.heartbeat_encode(
        2, autopilot, 1 | (128 if armed else 0), custom_mode, 4
    )


def test_ardupilot_ready_only_with_an_absolute_position() -> None:
    """EKF flags 0xa7 (constant position) -> waiting; 0x33f -> ready."""
    t = TelemetryTracker(Autopilot.ARDUPILOT)
    assert t.readiness() == (False, "waiting for position")
    assert update(t, CODEC.ekf_status_report_encode(0xA7, 0, 0, 0, 0, 0), 1.0) is False
    assert t.readiness() == (False, "waiting for position")
    # The SYS_STATUS pre-arm bit is not the signal on ArduCopter.
    update(
        t,
        CODEC.sys_status_encode(0, 0, 0x10000000, 0, 0, -1, -1, 0, 0, 0, 0, 0, 0),
        2.0,
    )
    assert t.readiness() == (False, "waiting for position")
    assert update(t, CODEC.ekf_status_report_encode(0x33F, 0, 0, 0, 0, 0), 3.0) is True
    assert t.readiness() == (True, "")


def test_px4_ready_with_the_prearm_health_bit() -> None:
    """PX4 is ready once SYS_STATUS health carries MAV_SYS_STATUS_PREARM_CHECK."""
    t = TelemetryTracker(Autopilot.PX4)
    assert t.readiness() == (False, "waiting for pre-arm checks")
    update(
        t,
        CODEC.sys_status_encode(
            0x10000000, 0x10000000, 0, 0, 0, -1, -1, 0, 0, 0, 0, 0, 0
        ),
        1.0,
    )
    assert t.readiness()[0] is False  # present and enabled is not healthy
    update(
        t,
        CODEC.sys_status_encode(0, 0, 0x10000000, 0, 0, -1, 55, 0, 0, 0, 0, 0, 0),
        2.0,
    )
    assert t.readiness() == (True, "")
    assert t.battery_fraction == 0.55


def test_heartbeat_gives_mode_and_arming() -> None:
    """HEARTBEAT carries the mode name and the armed flag; changes are urgent."""
    t = TelemetryTracker(Autopilot.PX4)
    assert t.mode == ""
    assert update(t, heartbeat(393216, armed=True, autopilot=12), 1.0) is True
    assert (t.mode, t.armed) == ("OFFBOARD", True)
    assert update(t, heartbeat(393216, armed=True, autopilot=12), 2.0) is False


def test_height_prefers_fresh_relative_altitude() -> None:
    """Height above home: GLOBAL_POSITION_INT while fresh, else local z vs home."""
    t = TelemetryTracker(Autopilot.ARDUPILOT)
    assert t.height_m(0.0) is None
    update(t, CODEC.local_position_ned_encode(0, 1.0, 2.0, -3.0, 0, 0, -0.5), 1.0)
    assert t.height_m(1.0) == 3.0
    update(t, CODEC.global_position_int_encode(0, 0, 0, 491500, 3500, 0, 0, 0, 0), 1.0)
    assert t.height_m(1.5) == 3.5
    assert t.home_amsl_m == 488.0
    assert t.height_m(10.0) == 3.0  # stale: back to the local position
    update(
        t,
        CODEC.home_position_encode(0, 0, 488500, 0.0, 0.0, -1.0, [1, 0, 0, 0], 0, 0, 0),
        11.0,
    )
    assert t.home_amsl_m == 488.5
    assert t.height_m(20.0) == 2.0
    snap = t.snapshot(20.0, link_ok=True, heard=True)
    assert snap.position_ned_m == (1.0, 2.0, -2.0)  # relative to home
    assert snap.velocity_ned_m_s == (0.0, 0.0, -0.5)


def test_airborne_from_landed_state_or_height() -> None:
    """EXTENDED_SYS_STATE decides when sent; else armed and above 0.3 m."""
    t = TelemetryTracker(Autopilot.PX4)
    update(t, heartbeat(0, armed=True, autopilot=12), 1.0)
    update(t, CODEC.local_position_ned_encode(0, 0, 0, -1.0, 0, 0, 0), 1.0)
    assert t.airborne(1.0)
    update(t, CODEC.extended_sys_state_encode(0, 1), 1.0)  # ON_GROUND
    assert not t.airborne(1.0)
    update(t, CODEC.extended_sys_state_encode(0, 2), 1.0)  # IN_AIR
    assert t.airborne(1.0)


def test_snapshot_reasons_follow_the_link() -> None:
    """Before a heartbeat, and while the link is lost, nothing is ready."""
    t = TelemetryTracker(Autopilot.ARDUPILOT)
    update(t, CODEC.ekf_status_report_encode(0x33F, 0, 0, 0, 0, 0), 1.0)
    assert (
        t.snapshot(1.0, link_ok=False, heard=False).ready_reason == "no heartbeat yet"
    )
    lost = t.snapshot(1.0, link_ok=False, heard=True)
    assert (lost.ready, lost.ready_reason, lost.link_ok) == (
        False,
        "vehicle link lost",
        False,
    )
    assert t.snapshot(1.0, link_ok=True, heard=True).ready


def test_echo_and_bad_values() -> None:
    """The setpoint echo is kept; non-finite attitude or position is ignored."""
    t = TelemetryTracker(Autopilot.ARDUPILOT)
    update(
        t,
        CODEC.position_target_local_ned_encode(
            0, 1, 3079, 0, 0, 0, 1.0, 0.5, 0.0, 0, 0, 0, 0, 0
        ),
        4.0,
    )
    assert t.echo is not None
    assert (t.echo.frame, t.echo.type_mask, t.echo.velocity_ned_m_s) == (
        1,
        3079,
        (1.0, 0.5, 0.0),
    )
    update(t, CODEC.attitude_encode(0, 0, 0, float("nan"), 0, 0, 0), 5.0)
    assert t.yaw_rad is None
    update(t, CODEC.sys_status_encode(0, 0, 0, 0, 0, -1, -1, 0, 0, 0, 0, 0, 0), 5.0)
    assert t.battery_fraction is None
    # A message the link does not read is not decoded at all.
    assert decode(CODEC.gps_raw_int_encode(0, 3, 0, 0, 0, 0, 0, 0, 0, 8)) is None


def test_readiness_is_forgotten_when_the_link_drops() -> None:
    """After a lost link, readiness waits for fresh EKF / health reports."""
    t = TelemetryTracker(Autopilot.ARDUPILOT)
    update(t, CODEC.ekf_status_report_encode(0x33F, 0, 0, 0, 0, 0), 1.0)
    assert t.readiness()[0]
    t.forget_readiness()
    assert t.readiness() == (False, "waiting for position")


def test_the_home_current_now_comes_with_every_global_position() -> None:
    """GLOBAL_POSITION_INT's alt - relative_alt is the home as PX4 has it now.

    PX4 moves its home while disarmed and sets it again where it arms
    (measured: 0.5 m apart), so the take-off's AMSL altitude uses this, taken
    after arming, rather than an older HOME_POSITION.
    """
    t = TelemetryTracker(Autopilot.PX4)
    assert (t.global_home_amsl_m, t.global_time_s) == (None, float("-inf"))
    update(
        t, CODEC.home_position_encode(0, 0, 32650, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0), 1.0
    )
    update(t, CODEC.global_position_int_encode(0, 0, 0, 32460, 10, 0, 0, 0, 0), 2.5)
    assert t.global_home_amsl_m == 32.45
    assert t.global_time_s == 2.5
    assert t.home_amsl_m == 32.65  # HOME_POSITION, as sent
