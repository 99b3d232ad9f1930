"""The interaction machine: every transition, every ignored pair, guards, phases."""

from __future__ import annotations

import itertools

import pytest

from wristlinkd.core.control import Motion
from wristlinkd.core.effects import Flip, Hold, Land, PushState, ReportStatus, Takeoff
from wristlinkd.core.errors import UsageError
from wristlinkd.core.events import (
    CommandRejected,
    FlipCompleted,
    FlipFailed,
    GestureRecognised,
    HoldRequested,
    LandingCompleted,
    LandingFailed,
    TakeoffCompleted,
    TakeoffFailed,
    TelemetryUpdated,
    VehicleLinkLost,
    VehicleLinkRestored,
    WatchLost,
    WatchRecovered,
)
from wristlinkd.core.machine import (
    STATES,
    TABLE,
    TRANSITIONS,
    Machine,
    MachineSettings,
    Phase,
    mermaid_diagram,
)
from wristlinkd.core.machine_types import FlipDirection, Gesture, State
from wristlinkd.core.telemetry import VehicleTelemetry


def state_of(m: Machine) -> State:
    """Return the machine's state (a call, so type narrowing does not stick)."""
    return m.state


def link_ok(m: Machine) -> bool:
    """Return whether the machine sees the vehicle link (a call, for mypy)."""
    return m.link_ok


READY = VehicleTelemetry(
    height_m=0.0, yaw_rad=0.0, link_ok=True, ready=True, ready_reason="", armed=False
)
FLYING = VehicleTelemetry(
    height_m=8.0, yaw_rad=0.0, link_ok=True, ready=True, armed=True, airborne=True
)


def machine_in(
    state: State, *, flips: bool = True, telemetry: VehicleTelemetry = FLYING
) -> Machine:
    """Return a machine forced into ``state`` with an idle phase."""
    m = Machine(MachineSettings(flips_enabled=flips))
    m.handle(TelemetryUpdated(telemetry), 0.0)
    m.state = state
    m.phase = Phase.IDLE
    return m


EXPECTED_ROWS = [
    (State.AUTONOMOUS, Gesture.UP, State.HOVERING, Takeoff(2.5)),
    (State.HOVERING, Gesture.DOWN, State.AUTONOMOUS, Land()),
    (State.HOVERING, Gesture.CIRCLE, State.TELEOPERATED, Hold()),
    (State.TELEOPERATED, Gesture.CIRCLE, State.HOVERING, Hold()),
    (State.TELEOPERATED, Gesture.UP, State.FLY_UP, None),
    (State.FLY_UP, Gesture.DOWN, State.TELEOPERATED, None),
    (State.TELEOPERATED, Gesture.DOWN, State.FLY_DOWN, None),
    (State.FLY_DOWN, Gesture.UP, State.TELEOPERATED, None),
    (State.TELEOPERATED, Gesture.LEFT, State.LEFT_FLIP, Flip(FlipDirection.LEFT)),
    (State.TELEOPERATED, Gesture.RIGHT, State.RIGHT_FLIP, Flip(FlipDirection.RIGHT)),
]


def test_table_is_the_papers_figure_1() -> None:
    """The table has exactly the ten rows of SPEC's state-machine table."""
    assert {(t.source, t.gesture, t.target) for t in TRANSITIONS} == {
        (s, g, t) for s, g, t, _ in EXPECTED_ROWS
    }


@pytest.mark.parametrize(("source", "gesture", "target", "command"), EXPECTED_ROWS)
def test_each_transition(
    source: State, gesture: Gesture, target: State, command: object
) -> None:
    """Each row moves to its target and asks the vehicle for its command."""
    telemetry = READY if source is State.AUTONOMOUS else FLYING
    m = machine_in(source, telemetry=telemetry)
    effects = m.handle(GestureRecognised(gesture), 1.0)
    assert state_of(m) is target
    commands = [e for e in effects if isinstance(e, Takeoff | Land | Hold | Flip)]
    assert commands == ([command] if command is not None else [])
    states = [e for e in effects if isinstance(e, PushState)]
    assert states[-1].state is target
    assert states[-1].accepted


IGNORED = [(s, g) for s, g in itertools.product(State, Gesture) if (s, g) not in TABLE]


@pytest.mark.parametrize(("state", "gesture"), IGNORED)
def test_every_other_pair_is_ignored_and_reported(
    state: State, gesture: Gesture
) -> None:
    """Pairs not in the table change nothing and tell the watch why."""
    m = machine_in(state)
    effects = m.handle(GestureRecognised(gesture), 1.0)
    assert state_of(m) is state
    pushed = [e for e in effects if isinstance(e, PushState)]
    assert len(pushed) == 1
    assert not pushed[0].accepted
    assert "does nothing" in pushed[0].message
    assert not [e for e in effects if isinstance(e, Takeoff | Land | Hold | Flip)]


def test_motion_column() -> None:
    """Only Teleoperated, Fly up and Fly down command motion; flips manoeuvre."""
    moving = {s for s, spec in STATES.items() if spec.motion is not Motion.NONE}
    assert moving == {
        State.TELEOPERATED,
        State.FLY_UP,
        State.FLY_DOWN,
        State.LEFT_FLIP,
        State.RIGHT_FLIP,
    }
    assert STATES[State.LEFT_FLIP].motion is Motion.MANOEUVRE
    assert not STATES[State.AUTONOMOUS].airborne


def test_takeoff_waits_for_a_ready_vehicle() -> None:
    """Up while the vehicle has no position estimate is refused with the reason."""
    m = machine_in(
        State.AUTONOMOUS,
        telemetry=VehicleTelemetry(
            link_ok=True, ready=False, ready_reason="waiting for position"
        ),
    )
    effects = m.handle(GestureRecognised(Gesture.UP), 1.0)
    assert state_of(m) is State.AUTONOMOUS
    assert not any(isinstance(e, Takeoff) for e in effects)
    pushed = next(e for e in effects if isinstance(e, PushState))
    assert "waiting for position" in pushed.message
    assert not pushed.accepted


def test_takeoff_phase_completes() -> None:
    """Up starts a take-off phase; gestures are refused until it completes."""
    m = machine_in(State.AUTONOMOUS, telemetry=READY)
    m.handle(GestureRecognised(Gesture.UP), 1.0)
    assert (state_of(m), m.phase) == (State.HOVERING, Phase.TAKING_OFF)
    refused = m.handle(GestureRecognised(Gesture.CIRCLE), 2.0)
    assert state_of(m) is State.HOVERING
    assert (
        "busy taking off"
        in next(e for e in refused if isinstance(e, PushState)).message
    )
    m.handle(TakeoffCompleted(2.5), 5.0)
    assert m.phase is Phase.IDLE
    assert m.next_deadline() == float("inf")
    m.handle(GestureRecognised(Gesture.CIRCLE), 6.0)
    assert state_of(m) is State.TELEOPERATED


def test_takeoff_failure_returns_to_autonomous() -> None:
    """A refused take-off is not reported as a hover."""
    m = machine_in(State.AUTONOMOUS, telemetry=READY)
    m.handle(GestureRecognised(Gesture.UP), 1.0)
    effects = m.handle(TakeoffFailed("arming refused"), 2.0)
    assert (state_of(m), m.phase) == (State.AUTONOMOUS, Phase.IDLE)
    status = next(e for e in effects if isinstance(e, ReportStatus))
    assert status.warning
    assert "arming refused" in status.text


def test_takeoff_timeout() -> None:
    """A take-off never confirmed ends at its deadline, on the ground if not flying."""
    m = machine_in(State.AUTONOMOUS, telemetry=READY)
    m.handle(GestureRecognised(Gesture.UP), 1.0)
    assert m.next_deadline() == 61.0
    assert m.tick(60.9) == []
    m.tick(61.0)
    assert (state_of(m), m.phase) == (State.AUTONOMOUS, Phase.IDLE)


def test_takeoff_timeout_while_airborne_holds() -> None:
    """A take-off that flew but never confirmed ends in Hovering with a hold."""
    m = machine_in(State.AUTONOMOUS, telemetry=READY)
    m.handle(GestureRecognised(Gesture.UP), 1.0)
    m.handle(TelemetryUpdated(FLYING), 2.0)
    effects = m.tick(100.0)
    assert state_of(m) is State.HOVERING
    assert Hold() in effects


def test_late_or_duplicate_vehicle_reports_are_ignored() -> None:
    """Completion events outside their phase change nothing."""
    m = machine_in(State.TELEOPERATED)
    for event in (
        TakeoffCompleted(2.0),
        TakeoffFailed("x"),
        LandingCompleted(),
        FlipCompleted(FlipDirection.LEFT),
    ):
        assert m.handle(event, 1.0) == []
    assert state_of(m) is State.TELEOPERATED


def test_landing_phase() -> None:
    """Down in Hovering lands; the phase ends on completion or its deadline."""
    m = machine_in(State.HOVERING)
    m.handle(GestureRecognised(Gesture.DOWN), 1.0)
    assert (state_of(m), m.phase) == (State.AUTONOMOUS, Phase.LANDING)
    m.handle(LandingCompleted(), 10.0)
    assert m.phase is Phase.IDLE
    m = machine_in(State.HOVERING)
    m.handle(GestureRecognised(Gesture.DOWN), 1.0)
    effects = m.tick(91.0)
    assert m.phase is Phase.IDLE
    assert any(isinstance(e, ReportStatus) and e.warning for e in effects)


def test_a_refused_landing_holds_so_the_pilot_can_try_again() -> None:
    """The vehicle refuses LAND while flying: Hovering (hold), Down works again."""
    m = machine_in(State.HOVERING)
    m.handle(GestureRecognised(Gesture.DOWN), 1.0)
    effects = m.handle(LandingFailed("set mode LAND: denied"), 1.5)
    assert (state_of(m), m.phase) == (State.HOVERING, Phase.IDLE)
    assert Hold() in effects
    assert any(
        isinstance(e, PushState) and "landing failed" in e.message for e in effects
    )
    assert Land() in m.handle(GestureRecognised(Gesture.DOWN), 2.0)
    # On the ground already: nothing to hold; outside a landing: ignored.
    m = machine_in(State.HOVERING, telemetry=READY)
    m.handle(GestureRecognised(Gesture.DOWN), 1.0)
    assert Hold() not in m.handle(LandingFailed("x"), 1.5)
    assert (state_of(m), m.phase) == (State.AUTONOMOUS, Phase.IDLE)
    assert machine_in(State.HOVERING).handle(LandingFailed("late"), 1.0) == []


@pytest.mark.parametrize(
    ("flips", "supported", "height", "reason"),
    [
        (False, True, 8.0, "disabled"),
        (True, False, 8.0, "no flip mode"),
        (True, True, 3.0, "too low"),
        (True, True, None, "too low"),
    ],
)
def test_flip_guards(
    flips: bool, supported: bool, height: float | None, reason: str
) -> None:
    """Flips need the switch, a flipping autopilot and the minimum height."""
    m = Machine(MachineSettings(flips_enabled=flips, flip_supported=supported))
    m.handle(
        TelemetryUpdated(
            VehicleTelemetry(
                height_m=height, link_ok=True, armed=True, airborne=True, ready=True
            )
        ),
        0.0,
    )
    m.state = State.TELEOPERATED
    effects = m.handle(GestureRecognised(Gesture.LEFT), 1.0)
    assert state_of(m) is State.TELEOPERATED
    assert not any(isinstance(e, Flip) for e in effects)
    assert reason in next(e for e in effects if isinstance(e, PushState)).message


@pytest.mark.parametrize(
    "outcome",
    [FlipCompleted(FlipDirection.RIGHT), FlipFailed(FlipDirection.RIGHT, "timeout")],
)
def test_flip_ends_back_in_teleoperated(outcome: FlipCompleted | FlipFailed) -> None:
    """A flip returns to Teleoperated by itself, and teleoperation re-engages."""
    m = machine_in(State.TELEOPERATED)
    m.handle(GestureRecognised(Gesture.RIGHT), 1.0)
    assert (state_of(m), m.phase) == (State.RIGHT_FLIP, Phase.FLIPPING)
    before = m.engagements
    m.handle(outcome, 2.5)
    assert (state_of(m), m.phase) == (State.TELEOPERATED, Phase.IDLE)
    assert m.engagements == before + 1


def test_flip_timeout_holds() -> None:
    """A flip that never reports back ends at its deadline in a hold."""
    m = machine_in(State.TELEOPERATED)
    m.handle(GestureRecognised(Gesture.LEFT), 1.0)
    effects = m.tick(7.0)
    assert state_of(m) is State.HOVERING
    assert Hold() in effects


def test_watch_lost_during_flip_holds_after_it() -> None:
    """A watch lost mid-flip lets the flip finish, then holds."""
    m = machine_in(State.TELEOPERATED)
    m.handle(GestureRecognised(Gesture.LEFT), 1.0)
    m.handle(WatchLost(), 1.2)
    assert state_of(m) is State.LEFT_FLIP
    effects = m.handle(FlipCompleted(FlipDirection.LEFT), 2.3)
    assert state_of(m) is State.HOVERING
    assert Hold() in effects


@pytest.mark.parametrize("state", [State.TELEOPERATED, State.FLY_UP, State.FLY_DOWN])
def test_force_hold_stops_moving_states(state: State) -> None:
    """Watch loss and hold requests move every moving state to Hovering."""
    for event in (WatchLost(), HoldRequested("dashboard")):
        m = machine_in(state)
        effects = m.handle(event, 1.0)
        assert state_of(m) is State.HOVERING
        assert Hold() in effects


def test_force_hold_in_still_states_only_reports() -> None:
    """Holding when nothing moves only reports."""
    m = machine_in(State.HOVERING)
    effects = m.handle(WatchLost(), 1.0)
    assert state_of(m) is State.HOVERING
    assert not any(isinstance(e, Hold) for e in effects)


def test_force_land() -> None:
    """Landing after a long watch loss lands airborne states only, once."""
    m = machine_in(State.HOVERING)
    effects = m.force_land("watch lost", 5.0)
    assert Land() in effects
    assert (state_of(m), m.phase) == (State.AUTONOMOUS, Phase.LANDING)
    assert m.force_land("again", 6.0) == []
    assert machine_in(State.AUTONOMOUS).force_land("x", 1.0) == []


def test_vehicle_link_lost_holds_and_refuses() -> None:
    """Link loss puts an airborne machine in Hovering and refuses gestures."""
    m = machine_in(State.TELEOPERATED)
    m.handle(VehicleLinkLost("no heartbeat"), 1.0)
    assert state_of(m) is State.HOVERING
    assert not link_ok(m)
    assert m.handle(VehicleLinkLost("again"), 1.5) == []
    effects = m.handle(GestureRecognised(Gesture.CIRCLE), 2.0)
    assert state_of(m) is State.HOVERING
    assert "link lost" in next(e for e in effects if isinstance(e, PushState)).message
    m.handle(VehicleLinkRestored(), 3.0)
    assert link_ok(m)
    assert m.handle(VehicleLinkRestored(), 3.1) == []
    m.handle(GestureRecognised(Gesture.CIRCLE), 4.0)
    assert state_of(m) is State.TELEOPERATED


def test_link_lost_during_flip_keeps_the_flip() -> None:
    """Link loss mid-flip keeps the flip state until the flip reports or times out."""
    m = machine_in(State.TELEOPERATED)
    m.handle(GestureRecognised(Gesture.LEFT), 1.0)
    m.handle(VehicleLinkLost(), 1.1)
    assert state_of(m) is State.LEFT_FLIP


def test_vehicle_landed_by_itself() -> None:
    """A vehicle disarmed on the ground by its own failsafe returns to Autonomous."""
    m = machine_in(State.HOVERING)
    m.handle(
        TelemetryUpdated(VehicleTelemetry(link_ok=True, armed=False, airborne=False)),
        1.0,
    )
    assert state_of(m) is State.AUTONOMOUS


def test_adopts_a_vehicle_already_flying() -> None:
    """Started while the vehicle flies (a restart), the machine holds it."""
    m = Machine(MachineSettings())
    effects = m.handle(TelemetryUpdated(FLYING), 1.0)
    assert state_of(m) is State.HOVERING
    assert Hold() in effects
    m.state = State.AUTONOMOUS
    m.handle(TelemetryUpdated(FLYING), 2.0)
    assert state_of(m) is State.AUTONOMOUS  # only once, at start


def test_command_rejected_and_watch_recovered_report() -> None:
    """Rejected commands and a recovered watch are told to the pilot, not raised."""
    m = machine_in(State.HOVERING)
    effects = m.handle(CommandRejected("hold", "denied"), 1.0)
    assert effects == [
        PushState(State.HOVERING, "idle", None, True, "vehicle refused hold: denied"),
        ReportStatus("hovering (idle): vehicle refused hold: denied", True),
    ]
    assert any(isinstance(e, PushState) for e in m.handle(WatchRecovered(), 1.0))


@pytest.mark.parametrize(
    "state", [State.TELEOPERATED, State.FLY_UP, State.FLY_DOWN], ids=str
)
@pytest.mark.parametrize("command", ["hold", "setpoint"])
def test_a_refused_hold_or_ignored_setpoints_stop_every_motion_state(
    state: State, command: str
) -> None:
    """The vehicle does not fly what the watch says: no state that claims it does.

    No Hold goes out (it is what was refused; resending would loop)."""
    m = machine_in(state)
    effects = m.handle(CommandRejected(command, "denied"), 1.0)
    assert state_of(m) is State.HOVERING
    assert Hold() not in effects
    told = [e for e in effects if isinstance(e, PushState)]
    assert told[-1].message.endswith("denied; holding")


def test_unknown_event_is_a_usage_error() -> None:
    """Feeding the machine something that is not an event is a bug."""
    with pytest.raises(UsageError):
        Machine(MachineSettings()).handle("up", 1.0)  # type: ignore[arg-type]


@pytest.mark.parametrize("field", ["takeoff_height_m", "flip_timeout_s"])
def test_settings_validated(field: str) -> None:
    """Deadlines and heights must be finite and positive."""
    with pytest.raises(UsageError):
        MachineSettings(**{field: 0.0})  # type: ignore[arg-type]


def test_diagram_lists_every_row() -> None:
    """The generated diagram has a line per table row."""
    text = mermaid_diagram()
    for t in TRANSITIONS:
        assert f"{t.source.value} --> {t.target.value}: {t.gesture.value}" in text
