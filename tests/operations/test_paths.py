"""The less travelled paths: skips, late answers, closing, bugs in a step."""

from __future__ import annotations

import math
from collections.abc import Iterator

import pytest

from wristlinkd.core.effects import Flip, Hold, Land, Takeoff
from wristlinkd.core.events import CommandRejected, FlipFailed, TakeoffFailed
from wristlinkd.core.machine_types import FlipDirection
from wristlinkd.operations import flows
from wristlinkd.operations.commands import Loiter
from wristlinkd.operations.flows import StepFailed, Until
from wristlinkd.operations.intents import CancelCommand, RcOverride
from wristlinkd.operations.machine import OperationsConfig, VehicleOperations
from wristlinkd.operations.messages import (
    BatteryStatus,
    CommandAck,
    HomePosition,
    LocalPosition,
    PositionTarget,
)
from wristlinkd.operations.modes import (
    COPTER_ALT_HOLD,
    COPTER_GUIDED,
    PX4_OFFBOARD,
    Autopilot,
    px4_custom_mode,
)
from wristlinkd.operations.supervision import EchoGuard, SetpointStream, Watchdog
from wristlinkd.operations.telemetry import TelemetryTracker

from .rig import Rig
from .test_operations import outcomes

BOTH = pytest.mark.parametrize("autopilot", [Autopilot.ARDUPILOT, Autopilot.PX4])


@BOTH
def test_takeoff_armed_on_the_ground_does_not_arm_again(autopilot: Autopilot) -> None:
    rig = Rig(autopilot)
    rig.armed = True
    rig.streaming = True
    rig.connect()
    rig.request(Takeoff(2.0))
    rig.run_until_idle()
    assert "arm" not in rig.sent
    assert "set mode AUTO.LOITER" not in rig.sent  # PX4: armed, no Hold first
    assert rig.ops.last_result == "ok"


@BOTH
def test_takeoff_fails_when_the_vehicle_disarms(autopilot: Autopilot) -> None:
    rig = Rig(autopilot)
    rig.streaming = True
    rig.connect()
    rig.request(Takeoff(10.0))
    rig.run(5.0)
    rig.armed = False
    rig.run_until_idle()
    assert outcomes(rig) == [TakeoffFailed("disarmed during takeoff")]


def test_px4_takeoff_must_end_in_its_hold() -> None:
    rig = Rig(Autopilot.PX4, config={"takeoff_timeout_s": 6.0})
    rig.takeoff_ends_as = px4_custom_mode(3)  # POSCTL, not AUTO.LOITER
    rig.streaming = True
    rig.connect()
    rig.request(Takeoff(2.0))
    rig.run_until_idle()
    assert outcomes(rig) == [TakeoffFailed("timed out after 6.0 s climbing to 2.0 m")]


def test_px4_takeoff_without_a_home_lets_px4_choose() -> None:
    ops = VehicleOperations(OperationsConfig(Autopilot.PX4))
    ops.now = 0.0
    climb = flows.Climb(2.0)
    steps = flows._px4_takeoff_command(ops, climb)
    wait = next(steps)
    assert isinstance(wait, Until)
    send = steps.throw(StepFailed("timed out"))  # no fresh home in time
    assert isinstance(send, flows.Send)
    assert math.isnan(send.params[6])


def test_loiter_and_hold_on_the_ground_do_nothing() -> None:
    rig = Rig(Autopilot.PX4)
    rig.connect()
    rig.request(Loiter())
    rig.request(Hold())
    assert rig.ops.last_result == "ok"
    assert [s for s in rig.sent if "interval" not in s] == []


def test_superseding_a_command_cancels_its_request() -> None:
    rig = Rig(Autopilot.ARDUPILOT)
    rig.flying(30.0)
    rig.request(Land())
    [pending] = [k for k, (c, _) in rig.pending.items() if c.name == "set mode LAND"]
    rig.request(Hold())
    assert CancelCommand(pending) in rig.out
    assert rig.ops.last_command == "hold"


def test_a_late_answer_is_ignored() -> None:
    rig = Rig(Autopilot.ARDUPILOT)
    rig.connect()
    assert rig.ops.command_done(999_999, None, rig.now) == ()


def test_closing_ends_everything_quietly() -> None:
    rig = Rig(Autopilot.ARDUPILOT, config={"flips_enabled": True})
    rig.flying(8.0)
    rig.flip_ends_in = None
    rig.request(Flip(FlipDirection.RIGHT))
    rig.run(1.0)
    rig.request(Land())  # queued behind the flip
    rig.out.clear()
    rig.take(rig.ops.close())
    assert not rig.ops.busy
    assert not any(isinstance(i, RcOverride) for i in rig.out)  # the link releases
    assert rig.events == []
    assert rig.ops.request(Hold(), rig.now) == ()


def test_a_bug_in_a_step_fails_the_operation_not_the_link(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    def broken_condition(ops: VehicleOperations) -> Iterator[object]:
        yield Until(lambda: 1 / 0 > 0, 1.0, "dividing")

    def broken_step(ops: VehicleOperations) -> Iterator[object]:
        if ops.now >= -1e300:  # always: a generator that raises
            raise ValueError("boom")
        yield None

    rig = Rig(Autopilot.ARDUPILOT)
    rig.connect()
    monkeypatch.setattr(flows, "hold", broken_condition)
    rig.request(Hold())
    monkeypatch.setattr(flows, "hold", broken_step)
    rig.request(Hold())
    assert outcomes(rig) == [
        CommandRejected("hold", "internal error: division by zero"),
        CommandRejected("hold", "internal error: boom"),
    ]
    assert rig.ops.link_ok
    assert "hold: internal error: boom" in rig.notes


def test_a_condition_that_fails_at_once(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse() -> bool:
        raise StepFailed("not today")

    def flow(ops: VehicleOperations) -> Iterator[object]:
        yield Until(refuse, 1.0, "asking")

    monkeypatch.setattr(flows, "hold", flow)
    rig = Rig(Autopilot.ARDUPILOT)
    rig.connect()
    rig.request(Hold())
    assert outcomes(rig) == [CommandRejected("hold", "not today")]


def test_a_bug_in_the_telemetry_requests_is_logged(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    def broken(ops: VehicleOperations) -> Iterator[object]:
        if ops.now >= -1e300:  # always: a generator that raises
            raise ValueError("boom")
        yield None

    monkeypatch.setattr(flows, "request_telemetry", broken)
    rig = Rig(Autopilot.PX4)
    rig.connect()
    assert any(n.startswith("telemetry requests: internal error") for n in rig.notes)


def test_a_vehicle_never_in_guided_is_not_reported() -> None:
    rig = Rig(Autopilot.ARDUPILOT)
    rig.flying(8.0)
    rig.mode = COPTER_ALT_HOLD.custom_mode
    rig.run(0.5)
    rig.mode = 6  # RTL: not from GUIDED, not taken before
    rig.ops.taken = False
    rig.run(0.5)
    reasons = [e for e in rig.events if isinstance(e, CommandRejected)]
    assert len(reasons) == 1  # only GUIDED -> ALT_HOLD


def test_flip_refused_in_a_mode_other_than_guided_names_it() -> None:
    rig = Rig(Autopilot.ARDUPILOT, config={"flips_enabled": True})
    rig.flying(8.0)
    assert rig.mode == COPTER_GUIDED.custom_mode
    rig.mode = PX4_OFFBOARD.custom_mode  # no such ArduCopter mode
    rig.run(0.5)
    rig.request(Flip(FlipDirection.LEFT))
    [failed] = outcomes(rig)
    assert isinstance(failed, FlipFailed)
    assert failed.reason == f"not in GUIDED (in MODE_{PX4_OFFBOARD.custom_mode})"


# -- the parts alone -------------------------------------------------------------------


def test_the_guard_ignores_a_masked_echo_while_moving() -> None:
    stream = SetpointStream()
    stream.sent(0.0, 2.0, 0.0, 0.0)
    guard = EchoGuard()
    masked = TelemetryTracker(Autopilot.ARDUPILOT)
    masked.update(PositionTarget(1, 8 | 16 | 32, 2.0, 0.0, 0.0), 0.0)
    assert masked.echo is not None
    assert guard.check(0.0, masked.echo, stream) is None
    assert guard.since == 0.0  # disagreeing: velocity ignored while moving


def test_the_watchdog_does_nothing_while_the_link_is_down() -> None:
    dog = Watchdog(2.0)
    dog.heartbeat(0.0)
    assert dog.expired(5.0, link_ok=False) is False
    assert dog.due_s is None


def test_the_tracker_keeps_finite_values_only() -> None:
    t = TelemetryTracker(Autopilot.PX4)
    assert t.update(BatteryStatus(42), 0.0) is False
    assert t.battery_fraction == 0.42
    t.update(BatteryStatus(-1), 0.0)
    assert t.battery_fraction == 0.42
    t.update(LocalPosition(0.0, 0.0, math.nan, 0.0, 0.0, 0.0), 0.0)
    assert t.local_ned_m is None
    t.update(HomePosition(100_000, math.nan, 0.0, 0.0), 0.0)
    assert t.home_amsl_m == 100.0
    assert t.home_local_ned_m is None
    t.update(PositionTarget(1, 0, math.inf, 0.0, 0.0), 0.0)
    assert t.echo is None
    assert t.update(CommandAck(400, 0, 0), 0.0) is False
