"""The watchdog, the echo guard, someone else's mode switch, signing, identity."""

from __future__ import annotations

import pytest

from wristlinkd.core.events import (
    CommandRejected,
    TelemetryUpdated,
    VehicleLinkLost,
    VehicleLinkRestored,
)
from wristlinkd.operations.intents import (
    Identified,
    LinkUp,
    SendCommand,
    TelemetryChanged,
    WrongAutopilot,
)
from wristlinkd.operations.machine import OperationsConfig, VehicleOperations
from wristlinkd.operations.messages import (
    Attitude,
    CommandAck,
    Heartbeat,
    StatusText,
)
from wristlinkd.operations.modes import (
    COPTER_ALT_HOLD,
    COPTER_GUIDED,
    COPTER_LAND,
    PX4_AUTO_LAND,
    PX4_AUTO_LOITER,
    Autopilot,
)
from wristlinkd.operations.supervision import SigningWatch

from .rig import Rig

BOTH = pytest.mark.parametrize("autopilot", [Autopilot.ARDUPILOT, Autopilot.PX4])


def up(ops: VehicleOperations) -> bool:
    """Return whether the link is up (a call: mypy does not narrow it)."""
    return ops.link_ok


def ignored(ops: VehicleOperations) -> bool:
    """Return whether the guard reports the setpoints ignored."""
    return ops.guard.ignored


def rejections(rig: Rig) -> list[str]:
    return [
        e.reason
        for e in rig.events
        if isinstance(e, CommandRejected) and e.command == "setpoint"
    ]


# -- the watchdog ----------------------------------------------------------------------


@BOTH
def test_the_first_heartbeat_brings_the_link_up(autopilot: Autopilot) -> None:
    rig = Rig(autopilot)
    rig.frame(rig.heartbeat())
    assert up(rig.ops)
    assert rig.ops.heard
    assert rig.ops.target == (1, 1)
    assert Identified(1, 1) in rig.out
    assert LinkUp(True) in rig.out
    rig.run(2.0)  # one after the other, each once accepted
    intervals = [i for i in rig.out if isinstance(i, SendCommand)]
    ids = {int(i.params[0]) for i in intervals}
    assert len(intervals) == len(ids)
    assert ids == ({1, 30, 32, 33, 85, 242, 245} | (set() if rig.px4 else {193}))
    assert all(i.command == 511 and i.params[6] == 0.0 for i in intervals)


@BOTH
def test_link_lost_after_silence_and_restored_only_by_a_heartbeat(
    autopilot: Autopilot,
) -> None:
    rig = Rig(autopilot)
    rig.connect()
    rig.silent = True
    rig.run(1.9)
    assert up(rig.ops)
    rig.run(0.6)
    assert not up(rig.ops)
    assert rig.events.count(VehicleLinkLost("nothing heard for 2.0 s")) == 1
    assert rig.ops.tracker.readiness()[0] is False  # forgotten
    rig.frame(Attitude(0.1))  # a sign of life, but not a heartbeat
    assert not up(rig.ops)
    rig.frame(rig.heartbeat())
    assert up(rig.ops)
    assert VehicleLinkRestored() in rig.events
    assert rig.notes.count("vehicle link restored") == 1


def test_any_frame_keeps_the_link_up() -> None:
    rig = Rig(Autopilot.PX4)
    rig.connect()
    rig.silent = True
    for _ in range(10):  # 5 s without a heartbeat, attitude at 2 Hz
        rig.run(0.5)
        rig.frame(Attitude(0.0))
    assert up(rig.ops)
    assert not any(isinstance(e, VehicleLinkLost) for e in rig.events)


def test_the_watchdog_waits_for_the_rest_of_the_timeout() -> None:
    ops = VehicleOperations(OperationsConfig(Autopilot.ARDUPILOT))
    ops.receive((1, 1), Heartbeat(3, 2, 0, False, 4), False, 10.0)
    assert ops.next_deadline() == 12.0
    ops.receive((1, 1), Attitude(0.0), False, 11.5)
    ops.tick(12.0)
    assert up(ops)
    assert ops.next_deadline() == 13.5
    lost = ops.tick(13.5)
    assert not up(ops)
    assert ops.next_deadline() is None
    assert TelemetryChanged(True) in lost
    ops.tick(20.0)  # nothing further while down
    assert ops.next_deadline() is None


# -- identity --------------------------------------------------------------------------


def test_a_wrong_autopilot_is_named_and_not_taken() -> None:
    rig = Rig(Autopilot.ARDUPILOT)
    rig.frame(Heartbeat(12, 2, 0, False, 4))
    rig.frame(Heartbeat(12, 2, 0, False, 4))
    problem = (
        "vehicle.autopilot is 'ardupilot' but system 1 reports px4 "
        "(MAV_AUTOPILOT 12); fix vehicle.autopilot"
    )
    assert rig.ops.problem == problem
    assert rig.ops.target is None
    assert [i for i in rig.out if isinstance(i, WrongAutopilot)] == [
        WrongAutopilot(problem)
    ]


def test_other_systems_are_ignored() -> None:
    rig = Rig(Autopilot.ARDUPILOT)
    rig.frame(Heartbeat(8, 6, 0, False, 4), source=(255, 190))  # a GCS
    assert rig.ops.target is None
    rig.frame(rig.heartbeat())
    rig.frame(Heartbeat(3, 2, 5, True, 4), source=(2, 1))  # another vehicle
    rig.frame(Attitude(1.0), source=(2, 1))
    assert rig.ops.heartbeats == 1
    assert rig.ops.tracker.yaw_rad is None


def test_statustexts_are_logged_and_quoted() -> None:
    rig = Rig(Autopilot.PX4)
    rig.connect()
    rig.frame(StatusText(6, "Takeoff detected"))
    rig.frame(CommandAck(400, 0, 0))  # the backend's: no telemetry change
    assert "vehicle says: Takeoff detected" in rig.notes
    assert rig.ops.said_since(rig.now) == " (Takeoff detected)"
    assert rig.ops.said_since(rig.now + 1.0) == ""


# -- the echo guard --------------------------------------------------------------------


@BOTH
def test_the_guard_reports_an_ignored_setpoint_once_and_its_end(
    autopilot: Autopilot,
) -> None:
    rig = Rig(autopilot)
    rig.flying()
    rig.follows_setpoints = False
    rig.run(0.9)
    assert rejections(rig) == []  # not yet a second
    rig.run(2.0)
    [reason] = rejections(rig)
    assert reason.startswith(
        "the autopilot is not following the velocity setpoints: its "
        "POSITION_TARGET_LOCAL_NED says 2.00 m/s horizontal"
    )
    assert ignored(rig.ops)
    rig.follows_setpoints = True
    rig.run(0.5)
    assert not ignored(rig.ops)
    assert "the autopilot follows the setpoints again" in rig.notes
    assert len(rejections(rig)) == 1


def test_the_guard_does_not_apply_on_the_ground_or_without_a_stream() -> None:
    rig = Rig(Autopilot.ARDUPILOT)
    rig.streaming = True
    rig.follows_setpoints = False
    rig.connect()  # on the ground, disarmed
    rig.run(3.0)
    assert rejections(rig) == []
    assert rig.ops.guard.since is None


# -- someone else's mode switch --------------------------------------------------------


@BOTH
def test_leaving_guided_by_someone_else_is_reported_and_each_change_after(
    autopilot: Autopilot,
) -> None:
    rig = Rig(autopilot)
    rig.flying()
    hold = PX4_AUTO_LOITER if rig.px4 else COPTER_ALT_HOLD
    land = PX4_AUTO_LAND if rig.px4 else COPTER_LAND
    rig.mode = hold.custom_mode
    rig.run(0.3)
    rig.mode = land.custom_mode
    rig.run(0.3)
    guided = "OFFBOARD" if rig.px4 else "GUIDED"
    who = "an RC switch, a ground station or its own failsafe"
    assert rejections(rig) == [
        f"the vehicle left {guided} for {hold.name} ({who}): it no longer "
        "follows the setpoints",
        f"the vehicle switched from {hold.name} to {land.name} ({who}): it still "
        "does not follow the setpoints",
    ]
    assert rig.ops.taken


def test_our_own_mode_changes_are_not_reported() -> None:
    rig = Rig(Autopilot.ARDUPILOT)
    rig.flying()
    rig.streaming = False
    rig.run(0.6)
    rig.mode = COPTER_ALT_HOLD.custom_mode
    rig.run(1.0)  # no stream: not ours to report
    assert rejections(rig) == []
    rig.streaming = True
    rig.mode = COPTER_GUIDED.custom_mode
    rig.run(0.5)
    assert not rig.ops.taken


def test_a_mode_change_while_an_operation_runs_is_its_business() -> None:
    rig = Rig(Autopilot.ARDUPILOT)
    rig.flying(30.0)
    from wristlinkd.core.effects import Land

    rig.request(Land())
    rig.run(2.0)
    assert rig.mode == COPTER_LAND.custom_mode
    assert rejections(rig) == []


# -- signing ---------------------------------------------------------------------------


def test_signing_words() -> None:
    plain = SigningWatch(have_key=False)
    assert plain.state(heard=True) == "off"
    assert plain.no_ack_hint() == ""
    assert plain.signed_frame() is not None
    assert plain.signed_frame() is None
    assert plain.state(heard=True) == "vehicle signs, we do not"
    assert "ignores unsigned commands" in plain.no_ack_hint()
    keyed = SigningWatch(have_key=True)
    assert keyed.state(heard=False) == "on"
    assert keyed.state(heard=True) == "on (vehicle unsigned)"
    assert keyed.bad_signature() is not None
    assert keyed.bad_signature() is None
    assert keyed.bad_signatures == 2
    assert keyed.state(heard=True) == "bad signatures from the vehicle: wrong key?"
    assert keyed.no_ack_hint() == "; the vehicle's signatures fail: wrong signing key?"
    assert keyed.signed_frame() is None  # we sign too: nothing to warn about
    assert keyed.state(heard=True) == "on"


def test_a_signing_vehicle_is_noticed_in_its_first_heartbeat() -> None:
    ops = VehicleOperations(OperationsConfig(Autopilot.ARDUPILOT))
    ops.receive((1, 1), Heartbeat(3, 2, 0, False, 4), True, 0.0)
    assert ops.signing.vehicle_signs
    ops.receive((1, 1), Attitude(0.0), True, 0.1)
    assert ops.bad_signature() != ()
    assert ops.bad_signature() == ()


def test_telemetry_changes_are_urgent_only_for_state_flags() -> None:
    rig = Rig(Autopilot.PX4)
    rig.connect()
    rig.out.clear()
    rig.frame(Attitude(0.5))
    rig.frame(None)  # a message the link does not read
    assert [i for i in rig.out if isinstance(i, TelemetryChanged)] == [
        TelemetryChanged(False),
        TelemetryChanged(False),
    ]
    assert not any(isinstance(e, TelemetryUpdated) for e in rig.events)
