"""Every operation's success, refusal, timeout and link loss, on both autopilots."""

from __future__ import annotations

import pytest

from wristlinkd.core.effects import Flip, Hold, Land, Takeoff
from wristlinkd.core.events import (
    CommandRejected,
    FlipCompleted,
    FlipFailed,
    LandingCompleted,
    LandingFailed,
    TakeoffCompleted,
    TakeoffFailed,
    VehicleLinkLost,
)
from wristlinkd.core.machine_types import FlipDirection
from wristlinkd.operations.commands import Loiter
from wristlinkd.operations.intents import RcOverride
from wristlinkd.operations.modes import (
    COPTER_ALT_HOLD,
    COPTER_GUIDED,
    PX4_AUTO_LOITER,
    PX4_OFFBOARD,
    Autopilot,
)

from .rig import Rig

BOTH = pytest.mark.parametrize("autopilot", [Autopilot.ARDUPILOT, Autopilot.PX4])


def guided(rig: Rig) -> int:
    return (PX4_OFFBOARD if rig.px4 else COPTER_GUIDED).custom_mode


def outcomes(rig: Rig) -> list[object]:
    """Return the events that end an operation (not link, guard or telemetry)."""
    ends = (
        TakeoffCompleted,
        TakeoffFailed,
        LandingCompleted,
        LandingFailed,
        FlipCompleted,
        FlipFailed,
        CommandRejected,
    )
    return [
        e
        for e in rig.events
        if isinstance(e, ends)
        and not (isinstance(e, CommandRejected) and e.command == "setpoint")
    ]


# -- take-off --------------------------------------------------------------------------


@BOTH
def test_takeoff_climbs_and_takes_control(autopilot: Autopilot) -> None:
    rig = Rig(autopilot)
    rig.streaming = True
    rig.connect()
    rig.request(Takeoff(2.5))
    rig.run_until_idle()
    [done] = outcomes(rig)
    assert isinstance(done, TakeoffCompleted)
    assert done.height_m == pytest.approx(2.5, abs=0.01)
    assert rig.mode == guided(rig)
    assert rig.armed
    if rig.px4:  # PX4: arm in Hold, AUTO.TAKEOFF to an AMSL altitude, OFFBOARD
        assert [s for s in rig.sent if "interval" not in s] == [
            "set mode AUTO.LOITER",
            "arm",
            "takeoff",
            "set mode OFFBOARD",
        ]
    else:  # ArduCopter: GUIDED first, no setpoints during the climb
        assert [s for s in rig.sent if "interval" not in s] == [
            "set mode GUIDED",
            "arm",
            "takeoff",
        ]
    assert rig.ops.last_result == "ok"
    assert not rig.ops.suppress_setpoints


@BOTH
def test_takeoff_refused_arm_reports_the_vehicle_words(autopilot: Autopilot) -> None:
    rig = Rig(autopilot, refuse={"arm": "arm: denied"})
    rig.streaming = True
    rig.connect()
    rig.request(Takeoff(2.5))
    rig.run_until_idle()
    assert outcomes(rig) == [TakeoffFailed("arm: denied (arm refused here)")]
    assert rig.ops.last_result == "arm: denied (arm refused here)"


@BOTH
def test_takeoff_refused_mode(autopilot: Autopilot) -> None:
    name = "set mode AUTO.LOITER" if autopilot is Autopilot.PX4 else "set mode GUIDED"
    rig = Rig(autopilot, refuse={name: f"{name}: denied"})
    rig.streaming = True
    rig.connect()
    rig.request(Takeoff(2.5))
    rig.run_until_idle()
    assert outcomes(rig) == [TakeoffFailed(f"{name}: denied ({name} refused here)")]


@BOTH
def test_takeoff_not_ready(autopilot: Autopilot) -> None:
    rig = Rig(autopilot)
    rig.frame(rig.heartbeat())  # no EKF / pre-arm telemetry yet
    rig.request(Takeoff(2.5))
    reason = "waiting for pre-arm checks" if rig.px4 else "waiting for position"
    assert outcomes(rig) == [TakeoffFailed(f"vehicle not ready: {reason}")]
    assert not rig.ops.busy


@BOTH
def test_takeoff_times_out_when_the_climb_stalls(autopilot: Autopilot) -> None:
    rig = Rig(autopilot, config={"takeoff_timeout_s": 5.0}, ignore={"takeoff"})
    rig.streaming = True
    rig.connect()
    rig.request(Takeoff(2.5))
    rig.run_until_idle()
    assert outcomes(rig) == [TakeoffFailed("timed out after 5.0 s climbing to 2.5 m")]


@BOTH
def test_takeoff_unacknowledged(autopilot: Autopilot) -> None:
    rig = Rig(autopilot, unanswered={"takeoff"})
    rig.streaming = True
    rig.connect()
    rig.request(Takeoff(2.5))
    rig.run_until_idle()
    assert outcomes(rig) == [TakeoffFailed("takeoff: no COMMAND_ACK after 3 attempts")]


@BOTH
def test_takeoff_fails_on_link_loss_after_the_loss_is_reported(
    autopilot: Autopilot,
) -> None:
    rig = Rig(autopilot)
    rig.streaming = True
    rig.connect()
    rig.request(Takeoff(10.0))
    rig.run(6.0)  # climbing
    assert rig.ops.busy
    rig.silent = True
    rig.run(3.0)
    lost = rig.events.index(VehicleLinkLost("nothing heard for 2.0 s"))
    failed = rig.events.index(
        TakeoffFailed("vehicle link lost while climbing to 10.0 m")
    )
    assert lost < failed
    assert not rig.ops.busy


@BOTH
def test_takeoff_on_a_lost_link_fails_at_once(autopilot: Autopilot) -> None:
    rig = Rig(autopilot)
    rig.request(Takeoff(2.5))
    assert outcomes(rig) == [TakeoffFailed("vehicle link lost")]


@BOTH
def test_takeoff_in_flight_takes_control(autopilot: Autopilot) -> None:
    rig = Rig(autopilot)
    rig.flying()
    rig.mode = (PX4_AUTO_LOITER if rig.px4 else COPTER_ALT_HOLD).custom_mode
    rig.run(0.5)
    rig.request(Takeoff(2.5))
    rig.run_until_idle()
    assert outcomes(rig) == [TakeoffCompleted(8.0)]
    assert rig.mode == guided(rig)


def test_copter_takeoff_holds_back_setpoints_until_the_climb_is_over() -> None:
    rig = Rig(Autopilot.ARDUPILOT)
    rig.streaming = True
    rig.connect()
    rig.request(Takeoff(2.5))
    rig.run(3.0)
    assert rig.ops.suppress_setpoints
    rig.run_until_idle()
    assert not rig.ops.suppress_setpoints


def test_a_mode_switch_into_guided_needs_a_setpoint_stream() -> None:
    rig = Rig(Autopilot.ARDUPILOT)
    rig.connect()  # nothing streamed
    rig.request(Takeoff(2.5))
    rig.run_until_idle()
    assert outcomes(rig) == [
        TakeoffFailed(
            "no setpoint stream: setpoints must stream for 1 s before a switch "
            "to GUIDED"
        )
    ]


# -- landing ---------------------------------------------------------------------------


@BOTH
def test_land_descends_and_disarms(autopilot: Autopilot) -> None:
    rig = Rig(autopilot)
    rig.flying(3.0)
    rig.request(Land())
    rig.run_until_idle()
    assert outcomes(rig) == [LandingCompleted()]
    assert not rig.armed
    assert rig.height_m == 0.0


@BOTH
def test_land_on_the_ground_is_done_at_once(autopilot: Autopilot) -> None:
    rig = Rig(autopilot)
    rig.connect()
    rig.request(Land())
    assert outcomes(rig) == [LandingCompleted()]


@BOTH
def test_land_refused(autopilot: Autopilot) -> None:
    name = "set mode AUTO.LAND" if autopilot is Autopilot.PX4 else "set mode LAND"
    rig = Rig(autopilot, refuse={name: f"{name}: denied"})
    rig.flying(3.0)
    rig.request(Land())
    rig.run_until_idle()
    assert outcomes(rig) == [LandingFailed(f"{name}: denied ({name} refused here)")]


@BOTH
def test_land_times_out(autopilot: Autopilot) -> None:
    rig = Rig(autopilot, config={"landing_timeout_s": 2.0})
    rig.flying(30.0)
    rig.request(Land())
    rig.run_until_idle()
    assert outcomes(rig) == [LandingFailed("timed out after 2.0 s landing")]


@BOTH
def test_land_fails_on_link_loss(autopilot: Autopilot) -> None:
    rig = Rig(autopilot)
    rig.flying(30.0)
    rig.request(Land())
    rig.run(1.0)
    rig.silent = True
    rig.run(3.0)
    assert outcomes(rig) == [LandingFailed("vehicle link lost while landing")]


def test_mavsdk_lands_with_its_action_unconfirmed() -> None:
    rig = Rig(Autopilot.PX4, config={"land_by_action": True})
    rig.flying(1.0)
    rig.request(Land())
    rig.run_until_idle()
    assert "land" in rig.sent
    assert "set mode AUTO.LAND" not in rig.sent
    assert outcomes(rig) == [LandingCompleted()]


# -- hold and loiter -------------------------------------------------------------------


def out_of_guided(rig: Rig) -> None:
    """Fly, then leave GUIDED / OFFBOARD (mode 2: ArduCopter's ALT_HOLD)."""
    rig.flying()
    rig.mode = COPTER_ALT_HOLD.custom_mode
    rig.run(0.5)


@BOTH
@pytest.mark.parametrize("command", [Hold(), Loiter()])
def test_hold_and_loiter_succeed(autopilot: Autopilot, command: object) -> None:
    rig = Rig(autopilot)
    out_of_guided(rig)
    rig.request(command)  # type: ignore[arg-type]
    rig.run_until_idle()
    assert outcomes(rig) == []
    assert rig.ops.last_result == "ok"
    if isinstance(command, Loiter) and rig.px4:
        assert rig.mode == PX4_AUTO_LOITER.custom_mode
    else:
        assert rig.mode == guided(rig)


@BOTH
def test_hold_on_the_ground_does_nothing(autopilot: Autopilot) -> None:
    rig = Rig(autopilot)
    rig.connect()
    rig.request(Hold())
    assert rig.ops.last_result == "ok"
    assert not rig.ops.busy


@BOTH
def test_loiter_refused(autopilot: Autopilot) -> None:
    name = "set mode AUTO.LOITER" if autopilot is Autopilot.PX4 else "set mode GUIDED"
    rig = Rig(autopilot, refuse={name: f"{name}: denied"})
    out_of_guided(rig)
    rig.request(Loiter())
    rig.run_until_idle()
    assert outcomes(rig) == [
        CommandRejected("loiter", f"{name}: denied ({name} refused here)")
    ]


@BOTH
def test_hold_times_out_when_the_mode_never_shows(autopilot: Autopilot) -> None:
    name = "set mode OFFBOARD" if autopilot is Autopilot.PX4 else "set mode GUIDED"
    rig = Rig(autopilot, ignore={name})
    out_of_guided(rig)
    rig.request(Hold())
    rig.run_until_idle()
    mode = "OFFBOARD" if rig.px4 else "GUIDED"
    assert outcomes(rig) == [
        CommandRejected("hold", f"timed out after 2.5 s for {mode} in the heartbeat")
    ]


@BOTH
def test_hold_fails_on_link_loss(autopilot: Autopilot) -> None:
    name = "set mode OFFBOARD" if autopilot is Autopilot.PX4 else "set mode GUIDED"
    rig = Rig(autopilot, unanswered={name})
    out_of_guided(rig)
    rig.request(Hold())
    rig.run(0.2)
    rig.silent = True
    rig.run(3.0)
    assert outcomes(rig) == [CommandRejected("hold", f"{name}: vehicle link lost")]


@BOTH
def test_a_new_command_supersedes_a_running_one(autopilot: Autopilot) -> None:
    rig = Rig(autopilot)
    rig.flying(30.0)
    rig.request(Land())
    rig.run(1.0)
    rig.request(Hold())
    assert rig.ops.last_command == "hold"
    rig.run_until_idle()
    assert outcomes(rig) == []  # the landing ends without a report
    assert rig.mode == guided(rig)


# -- the flip --------------------------------------------------------------------------


def flips(**config: object) -> Rig:
    rig = Rig(Autopilot.ARDUPILOT, config={"flips_enabled": True, **config})
    rig.flying(8.0)
    return rig


def test_flip_flies_and_returns_to_guided() -> None:
    rig = flips()
    rig.flip_ends_in = 20
    rig.request(Flip(FlipDirection.LEFT))
    rig.run_until_idle()
    assert outcomes(rig) == [FlipCompleted(FlipDirection.LEFT)]
    rolls = [i.roll_us for i in rig.out if isinstance(i, RcOverride)]
    assert rolls == [1500, 1400, 1500, None]  # mid, left at FLIP's start, release
    assert rig.mode == COPTER_GUIDED.custom_mode
    assert not rig.ops.flipping


@BOTH
def test_flip_refused(autopilot: Autopilot) -> None:
    rig = Rig(autopilot, config={"flips_enabled": autopilot is Autopilot.PX4})
    rig.flying()
    rig.request(Flip(FlipDirection.RIGHT))
    reason = (
        "PX4 has no flip mode" if rig.px4 else "flips are disabled in the configuration"
    )
    assert outcomes(rig) == [FlipFailed(FlipDirection.RIGHT, reason)]


@pytest.mark.parametrize(
    ("height_m", "mode", "reason"),
    [
        (3.0, COPTER_GUIDED.custom_mode, "too low for a flip (needs 6.0 m)"),
        (8.0, COPTER_ALT_HOLD.custom_mode, "not in GUIDED (in ALT_HOLD)"),
    ],
)
def test_flip_checks(height_m: float, mode: int, reason: str) -> None:
    rig = flips()
    rig.height_m = height_m
    rig.mode = mode
    rig.run(0.5)
    rig.request(Flip(FlipDirection.RIGHT))
    assert outcomes(rig) == [FlipFailed(FlipDirection.RIGHT, reason)]


def test_flip_on_the_ground_is_refused() -> None:
    rig = Rig(Autopilot.ARDUPILOT, config={"flips_enabled": True})
    rig.connect()
    rig.request(Flip(FlipDirection.RIGHT))
    assert outcomes(rig) == [FlipFailed(FlipDirection.RIGHT, "not flying")]


def test_flip_without_rc_overrides_is_refused() -> None:
    rig = flips(flips_by_rc=False)
    rig.request(Flip(FlipDirection.RIGHT))
    assert outcomes(rig) == [
        FlipFailed(FlipDirection.RIGHT, "this backend cannot fly ArduCopter flips")
    ]


def test_flip_times_out_and_recovers_to_guided() -> None:
    rig = flips()
    rig.flip_ends_in = None  # FLIP forever
    rig.request(Flip(FlipDirection.RIGHT))
    rig.run_until_idle()
    assert outcomes(rig) == [
        FlipFailed(
            FlipDirection.RIGHT, "timed out after 4.0 s waiting for the flip to end"
        )
    ]
    assert rig.mode == COPTER_GUIDED.custom_mode  # the best-effort recovery
    assert [i.roll_us for i in rig.out if isinstance(i, RcOverride)][-1] is None


def test_flip_ending_elsewhere_fails() -> None:
    rig = flips()
    rig.flip_ends_in = 10
    rig.flip_ends_as = 6  # RTL instead of ALT_HOLD
    rig.request(Flip(FlipDirection.RIGHT))
    rig.run_until_idle()
    assert outcomes(rig) == [
        FlipFailed(FlipDirection.RIGHT, "the flip ended in RTL, not ALT_HOLD")
    ]
    assert rig.mode == COPTER_GUIDED.custom_mode  # the best-effort recovery


def test_flip_fails_on_link_loss() -> None:
    rig = flips()
    rig.flip_ends_in = None
    rig.request(Flip(FlipDirection.RIGHT))
    rig.run(1.0)
    rig.silent = True
    rig.run(3.0)
    assert outcomes(rig) == [
        FlipFailed(
            FlipDirection.RIGHT, "vehicle link lost while waiting for the flip to end"
        )
    ]
    assert [i.roll_us for i in rig.out if isinstance(i, RcOverride)][-1] is None


def test_a_command_during_a_flip_waits_for_it() -> None:
    rig = flips()
    rig.flip_ends_in = 20
    rig.request(Flip(FlipDirection.RIGHT))
    rig.run(0.3)
    rig.request(Land())
    assert rig.ops.last_command == "flip right"
    rig.run_until_idle()
    rig.run_until_idle()
    assert outcomes(rig) == [FlipCompleted(FlipDirection.RIGHT), LandingCompleted()]
