"""The pilot session: safety deadlines, tick scheduling, faults, and properties."""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass

import pytest
from hypothesis import given, settings, strategies as st

from wristlinkd.core.control import (
    ControlLaw,
    ControlSettings,
    EnvelopeSettings,
    Motion,
)
from wristlinkd.core.effects import (
    Effect,
    Hold,
    Land,
    PushHaptic,
    PushState,
    ReportFault,
    ReportStatus,
    SetpointFlu,
    StreamSetpoint,
    Takeoff,
)
from wristlinkd.core.errors import UsageError
from wristlinkd.core.events import (
    CommandRejected,
    Event,
    HoldRequested,
    TakeoffCompleted,
    TelemetryUpdated,
    VehicleLinkLost,
    VehicleLinkRestored,
    WatchRecovered,
)
from wristlinkd.core.haptics import CueKind
from wristlinkd.core.machine import STATES, Machine, MachineSettings
from wristlinkd.core.machine_types import State
from wristlinkd.core.recogniser import Detection
from wristlinkd.core.runner import Runner, RunnerSettings, SafetySettings
from wristlinkd.core.signals import Euler, SignalFrame
from wristlinkd.core.telemetry import VehicleTelemetry

GROUND = VehicleTelemetry(
    height_m=0.0,
    yaw_rad=0.0,
    position_ned_m=(0.0, 0.0, 0.0),
    link_ok=True,
    ready=True,
    ready_reason="",
)
AIR = VehicleTelemetry(
    height_m=3.0,
    yaw_rad=0.0,
    position_ned_m=(0.0, 0.0, -3.0),
    link_ok=True,
    ready=True,
    armed=True,
    airborne=True,
)


def state_of(r: Runner) -> State:
    """Return the runner's state (a call, so type narrowing does not stick)."""
    return r.state


class ScriptedRecogniser:
    """A Recogniser that emits the label it is told to on the next sample."""

    labels = ("up", "down", "left", "right", "circle", "wave")
    threshold = 0.5

    def __init__(self) -> None:
        self.next_label: str | None = None
        self.pushed = 0

    def push(self, frame: SignalFrame) -> Detection | None:
        self.pushed += 1
        label, self.next_label = self.next_label, None
        return None if label is None else Detection(label, 0.9, frame.watch_time_ms)

    def scores(self) -> Mapping[str, float]:
        return {"up": 0.1}

    def reset(self) -> None:
        self.next_label = None
        self.resets = getattr(self, "resets", 0) + 1


def frame(
    t_ms: float = 0.0, roll: float = 0.0, pitch: float = 0.0, yaw: float = 0.0
) -> SignalFrame:
    """Return a signal frame with an orientation."""
    return SignalFrame(t_ms, Euler(roll, pitch, yaw), (0.0, 0.0, 9.8), (0.0, 0.0, 0.0))


def setpoints(effects: list[Effect]) -> list[SetpointFlu]:
    """Return the setpoints among effects."""
    return [e.setpoint for e in effects if isinstance(e, StreamSetpoint)]


class Pilot:
    """Drive a runner through a scripted session with literal times."""

    def __init__(
        self, settings: RunnerSettings | None = None, control: ControlLaw | None = None
    ):
        self.rec = ScriptedRecogniser()
        self.runner = Runner(settings or RunnerSettings(), self.rec, control)
        self.t_ms = 0.0

    def sample(
        self, now: float, label: str | None = None, **pose: float
    ) -> list[Effect]:
        self.rec.next_label = label
        self.t_ms += 20.0
        return self.runner.on_sample(frame(self.t_ms, **pose), now)

    def to_teleoperated(self) -> None:
        r = self.runner
        r.on_event(TelemetryUpdated(GROUND), 0.0)
        r.tick(0.0)
        self.sample(0.01, "up")
        r.on_event(TelemetryUpdated(AIR), 0.02)
        r.on_event(TakeoffCompleted(3.0), 0.03)
        self.sample(0.04, "circle")
        assert state_of(r) is State.TELEOPERATED


def test_every_tick_ends_with_one_setpoint() -> None:
    """A tick always streams exactly one setpoint, as its last effect."""
    r = Runner(RunnerSettings())
    effects = r.tick(0.0)
    assert isinstance(effects[-1], StreamSetpoint)
    assert len(setpoints(effects)) == 1
    assert effects[-1].setpoint.is_zero


def test_gesture_gets_an_ack_and_drives_the_machine() -> None:
    """A recognised gesture buzzes an ack and takes off."""
    p = Pilot()
    p.runner.on_event(TelemetryUpdated(GROUND), 0.0)
    effects = p.sample(0.1, "up")
    assert isinstance(effects[0], PushHaptic)
    assert effects[0].cue.kind is CueKind.ACK
    assert Takeoff(2.5) in effects
    assert state_of(p.runner) is State.HOVERING


def test_unmapped_label_is_reported() -> None:
    """A label the config does not map is reported, not acted on."""
    p = Pilot()
    effects = p.sample(0.1, "wave")
    assert effects == [ReportStatus("gesture 'wave' is not mapped to a command")]


def test_teleoperation_streams_pose_velocity() -> None:
    """In Teleoperated a forward roll streams forward velocity."""
    p = Pilot()
    p.to_teleoperated()
    p.sample(0.05, roll=0.6)
    for i in range(1, 40):
        p.runner.tick(0.05 * i + 0.05)
        p.sample(0.05 * i + 0.06, roll=0.6)
    out = p.runner.tick(2.1)[-1]
    assert isinstance(out, StreamSetpoint)
    assert out.setpoint.forward_m_s == pytest.approx(2.0)


def test_watch_loss_holds_at_the_deadline() -> None:
    """No sample for watch_timeout_s: the deadline tick streams zero and alarms."""
    p = Pilot()
    p.to_teleoperated()
    p.sample(1.0, roll=0.6)
    effects = p.runner.tick(1.05)
    assert not setpoints(effects)[0].is_zero
    # Tick as the daemon does, at each deadline, until the hold comes out.
    now = 1.05
    while not setpoints(effects)[0].is_zero:
        now = p.runner.next_deadline()
        effects = p.runner.tick(now)
    assert now == pytest.approx(1.3)  # exactly the last sample + watch_timeout_s
    assert Hold() in effects
    assert any(
        isinstance(e, PushHaptic) and e.cue.kind is CueKind.ALARM for e in effects
    )
    assert state_of(p.runner) is State.HOVERING
    assert p.runner.status().watch_lost


def test_watch_recovers_into_hover_then_lands_after_land_after_s() -> None:
    """A returning watch does not resume motion; a long loss lands."""
    p = Pilot(
        RunnerSettings(safety=SafetySettings(watch_timeout_s=0.3, land_after_s=2.0))
    )
    p.to_teleoperated()
    p.sample(1.0)
    p.runner.tick(1.3)
    p.sample(1.5, roll=0.6)
    assert state_of(p.runner) is State.HOVERING
    assert p.runner.tick(1.55)[-1].setpoint.is_zero  # type: ignore[union-attr]
    # Lost again, for good this time.
    p.runner.tick(1.8)
    assert p.runner.next_deadline() <= 1.8 + 2.0
    effects = p.runner.tick(3.8)
    assert Land() in effects
    assert state_of(p.runner) is State.AUTONOMOUS
    assert Land() not in p.runner.tick(5.0)


def test_vehicle_link_loss_alarms_and_holds() -> None:
    """Link loss: an alarm at once, zero setpoints, alarms repeated each period."""
    p = Pilot()
    p.to_teleoperated()
    effects = p.runner.on_event(VehicleLinkLost("no heartbeat"), 1.0)
    assert any(
        isinstance(e, PushHaptic) and e.cue.kind is CueKind.ALARM for e in effects
    )
    p.sample(1.01, roll=0.6)
    assert p.runner.tick(1.02)[-1].setpoint.is_zero  # type: ignore[union-attr]
    alarms = [
        e
        for t in (1.1, 1.5, 2.05)
        for e in p.runner.tick(t)
        if isinstance(e, PushHaptic) and e.cue.kind is CueKind.ALARM
    ]
    assert len(alarms) == 1  # one period (1 s) after the first
    p.runner.on_event(VehicleLinkRestored(), 2.1)
    assert state_of(p.runner) is State.HOVERING


def test_a_vehicle_on_the_ground_by_itself_alarms() -> None:
    """Flying, then telemetry says landed and disarmed (a reboot): an alarm."""
    p = Pilot()
    p.to_teleoperated()
    effects = p.runner.on_event(TelemetryUpdated(GROUND), 1.0)
    assert state_of(p.runner) is State.AUTONOMOUS
    assert any(
        isinstance(e, PushHaptic) and e.cue.kind is CueKind.ALARM for e in effects
    )
    # Telemetry on the ground while on the ground is no news.
    again = p.runner.on_event(TelemetryUpdated(GROUND), 2.5)
    assert not any(isinstance(e, PushHaptic) for e in again)


class BrokenLaw(ControlLaw):
    """A control law with a bug in it: it raises, or with ``nan`` returns NaN."""

    def __init__(self, nan: bool = False) -> None:
        super().__init__(ControlSettings(), EnvelopeSettings())
        self.nan = nan

    def command(
        self,
        motion: Motion,
        pose: Euler | None,
        height_m: float | None,
        vehicle_yaw_ned_rad: float | None,
        dt_s: float,
    ) -> SetpointFlu:
        if self.nan:
            return SetpointFlu(forward_m_s=math.nan)
        raise ZeroDivisionError("injected bug")


def test_a_bug_in_the_tick_holds_and_keeps_streaming() -> None:
    """An exception in the control law: fault reported, zero streamed, latched."""
    p = Pilot(control=BrokenLaw())
    p.to_teleoperated()
    p.sample(1.0, roll=0.6)
    effects = p.runner.tick(1.01)
    assert any(
        isinstance(e, ReportFault) and "injected bug" in e.detail for e in effects
    )
    assert setpoints(effects) == [SetpointFlu()]
    assert state_of(p.runner) is State.HOVERING
    assert p.runner.status().failsafe
    # Streaming goes on, zero, with no new fault while latched in a still state.
    p.sample(1.02)
    later = p.runner.tick(1.06)
    assert setpoints(later) == [SetpointFlu()]
    assert not any(isinstance(e, ReportFault) for e in later)
    # The pilot re-engages: the latch clears.
    p.sample(1.07, "circle")
    assert not p.runner.status().failsafe


class BrokenRecogniser(ScriptedRecogniser):
    """A recogniser that raises."""

    def push(self, frame: SignalFrame) -> Detection | None:
        raise ValueError("bad model")


def test_a_bug_in_the_recogniser_fails_safe() -> None:
    """An exception while recognising is reported and latches the failsafe."""
    r = Runner(RunnerSettings(), BrokenRecogniser())
    effects = r.on_sample(frame(), 0.0)
    assert any(isinstance(e, ReportFault) for e in effects)
    assert r.status().failsafe


def test_a_new_pilot_watch_restarts_the_gesture_stream() -> None:
    """Another watch taking over resets the recogniser (its clock is its own)."""
    p = Pilot()
    p.runner.on_event(TelemetryUpdated(AIR), 0.0)  # hovering: nothing to hold
    assert p.runner.watch_changed(1.0) == []
    assert p.rec.resets == 1
    assert Runner(RunnerSettings()).watch_changed(1.0) == []  # no recogniser


class UnresettableRecogniser(ScriptedRecogniser):
    """A recogniser whose reset raises."""

    def reset(self) -> None:
        raise ValueError("bad state")


def test_a_bug_while_resetting_the_stream_fails_safe() -> None:
    """An exception in the recogniser's reset is reported and latches the failsafe."""
    r = Runner(RunnerSettings(), UnresettableRecogniser())
    effects = r.watch_changed(0.0)
    assert any(isinstance(e, ReportFault) for e in effects)
    assert r.status().failsafe


def test_a_persistent_bug_is_reported_once_per_latch() -> None:
    """A recogniser failing on every sample: one traceback, alarms at their period."""
    r = Runner(RunnerSettings(), BrokenRecogniser())
    effects = [e for i in range(50) for e in r.on_sample(frame(i * 20.0), i * 0.02)]
    assert r.faults == 50
    assert sum(isinstance(e, ReportFault) for e in effects) == 1
    alarms = [e for e in effects if isinstance(e, PushHaptic)]
    assert len(alarms) == 1  # 1 s of samples: the alarm period


class UnrecoverableMachine(Machine):
    """A machine with a bug in its watch-recovery path."""

    def handle(self, event: Event, now: float) -> list[Effect]:
        if isinstance(event, WatchRecovered):
            raise RuntimeError("bug in the recovery path")
        return super().handle(event, now)


def test_a_bug_when_the_watch_comes_back_fails_safe() -> None:
    """An exception handling WatchRecovered is caught: hold, never raised."""
    p = Pilot()
    p.runner = Runner(
        RunnerSettings(), p.rec, machine=UnrecoverableMachine(MachineSettings())
    )
    p.to_teleoperated()
    p.runner.tick(1.0)  # the watch went quiet: lost at 0.04 + 0.3
    effects = p.sample(1.1)
    assert any(isinstance(e, ReportFault) for e in effects)
    assert p.runner.status().failsafe
    assert p.runner.tick(1.12)[-1] == StreamSetpoint(SetpointFlu())


def test_a_bug_while_handling_an_event_fails_safe() -> None:
    """An exception in the machine is caught and held, never raised."""
    r = Runner(RunnerSettings())
    effects = r.on_event("not an event", 0.0)  # type: ignore[arg-type]
    assert any(isinstance(e, ReportFault) for e in effects)


def test_tick_scheduling() -> None:
    """Base rate 20 Hz; a fresh sample pulls the tick forward, at most 50 Hz."""
    r = Runner(RunnerSettings())
    assert r.next_deadline() == -math.inf
    r.tick(10.0)
    assert r.next_deadline() == pytest.approx(10.05)
    r.on_sample(frame(), 10.001)
    assert r.next_deadline() == pytest.approx(10.02)  # 1 / 50 Hz after the tick
    r.tick(10.02)
    r.on_sample(frame(), 10.045)
    assert r.next_deadline() == pytest.approx(10.045)


def test_altitude_haptics_while_flying_up() -> None:
    """Fly up near hM: altitude cues at the haptic period, then a stop."""
    p = Pilot(
        RunnerSettings(envelope=EnvelopeSettings(min_height_m=1.0, max_height_m=6.0))
    )
    p.to_teleoperated()
    p.sample(1.0, "up")
    assert state_of(p.runner) is State.FLY_UP
    p.runner.on_event(
        TelemetryUpdated(
            VehicleTelemetry(
                height_m=5.5,
                yaw_rad=0.0,
                link_ok=True,
                armed=True,
                airborne=True,
                ready=True,
            )
        ),
        1.0,
    )
    cues = []
    for i in range(20):
        now = 1.2 + 0.05 * i
        p.sample(now - 0.01)
        cues += [e.cue for e in p.runner.tick(now) if isinstance(e, PushHaptic)]
    assert cues
    assert all(c.kind is CueKind.ALTITUDE for c in cues)
    assert cues[0].level == pytest.approx(0.5)  # Kv (5.5 - 6 + 1.5)
    assert 3 <= len(cues) <= 5  # every 0.25 s over 1 s
    p.sample(2.3, "down")
    p.sample(2.45)
    stop = [e.cue for e in p.runner.tick(2.5) if isinstance(e, PushHaptic)]
    assert [c.kind for c in stop] == [CueKind.STOP]


def test_shutdown_ends_with_zero() -> None:
    """Shutdown holds, lands if asked, stops the buzz, and zero is the last effect."""
    p = Pilot()
    p.to_teleoperated()
    effects = p.runner.shutdown(1.0, land=True)
    assert Hold() in effects
    assert Land() in effects
    assert effects[-1] == StreamSetpoint(SetpointFlu())


def test_shutdown_mid_flip_still_lands() -> None:
    """SIGTERM during a flip: Land goes out (the link runs it after the flip)."""
    p = Pilot(
        RunnerSettings(
            machine=MachineSettings(flips_enabled=True, flip_min_height_m=2.0)
        )
    )
    p.to_teleoperated()
    p.sample(0.05, "left")
    assert state_of(p.runner) is State.LEFT_FLIP
    effects = p.runner.shutdown(0.1, land=True)
    assert Land() in effects
    assert effects[-1] == StreamSetpoint(SetpointFlu())


def test_shutdown_can_loiter() -> None:
    """Shutdown with loiter holds without landing."""
    p = Pilot()
    p.to_teleoperated()
    effects = p.runner.shutdown(1.0, land=False)
    assert Land() not in effects
    assert effects[-1] == StreamSetpoint(SetpointFlu())


class BrokenMachine(Machine):
    """A machine whose hold path itself raises."""

    def force_hold(self, reason: str, now: float) -> list[Effect]:
        raise RuntimeError("machine broken too")


def test_the_hold_path_survives_a_broken_machine() -> None:
    """If even the machine fails, the fault path still asks for a hold."""
    r = Runner(
        RunnerSettings(), BrokenRecogniser(), machine=BrokenMachine(MachineSettings())
    )
    effects = r.on_sample(frame(), 0.0)
    assert Hold() in effects
    assert r.tick(0.01)[-1] == StreamSetpoint(SetpointFlu())


def test_descent_haptics_near_hm() -> None:
    """Fly down near hm gives the eq. 4 altitude cue."""
    p = Pilot(
        RunnerSettings(envelope=EnvelopeSettings(min_height_m=1.0, max_height_m=6.0))
    )
    p.to_teleoperated()
    p.sample(1.0, "down")
    assert state_of(p.runner) is State.FLY_DOWN
    p.runner.on_event(
        TelemetryUpdated(
            VehicleTelemetry(
                height_m=1.5,
                yaw_rad=0.0,
                link_ok=True,
                armed=True,
                airborne=True,
                ready=True,
            )
        ),
        1.0,
    )
    p.sample(1.2)
    cues = [e.cue for e in p.runner.tick(1.21) if isinstance(e, PushHaptic)]
    assert [c.kind for c in cues] == [CueKind.ALTITUDE]
    assert cues[0].level == pytest.approx(0.5)  # Kv (1 + 1.5 - 1.5)


def test_hold_request_from_the_dashboard() -> None:
    """An emergency hold request stops teleoperation."""
    p = Pilot()
    p.to_teleoperated()
    p.runner.on_event(HoldRequested("dashboard"), 1.0)
    assert state_of(p.runner) is State.HOVERING


def test_status_snapshot() -> None:
    """The status snapshot carries scores and the threshold."""
    p = Pilot()
    p.sample(0.1)
    s = p.runner.status()
    assert s.scores == {"up": 0.1}
    assert s.threshold == 0.5
    assert Runner(RunnerSettings()).status().threshold is None


@pytest.mark.parametrize(
    "kwargs",
    [
        {"setpoint_rate_hz": 60.0, "max_setpoint_rate_hz": 60.0},
        {"setpoint_rate_hz": 30.0, "max_setpoint_rate_hz": 20.0},
        {"setpoint_rate_hz": 2.0, "safety": SafetySettings(watch_timeout_s=0.3)},
    ],
)
def test_settings_validated(kwargs: dict[str, object]) -> None:
    """Rates are ordered, capped, and the watch timeout spans a tick."""
    with pytest.raises(UsageError):
        RunnerSettings(**kwargs)  # type: ignore[arg-type]


@pytest.mark.parametrize("kwargs", [{"watch_timeout_s": 0.0}, {"land_after_s": -1.0}])
def test_safety_settings_validated(kwargs: dict[str, float]) -> None:
    """Safety deadlines are validated."""
    with pytest.raises(UsageError):
        SafetySettings(**kwargs)


# -- properties over random sessions -------------------------------------------

LABELS = ["up", "down", "left", "right", "circle", None]
VEHICLE: list[Event] = [
    TelemetryUpdated(GROUND),
    TelemetryUpdated(AIR),
    TelemetryUpdated(
        VehicleTelemetry(
            height_m=9.9,
            yaw_rad=1.0,
            link_ok=True,
            armed=True,
            airborne=True,
            ready=True,
        )
    ),
    TakeoffCompleted(2.5),
    VehicleLinkLost(),
    VehicleLinkRestored(),
    HoldRequested("test"),
]


@dataclass(frozen=True)
class SampleOp:
    """A watch sample arrives dt after the previous operation."""

    dt: float
    label: str | None
    roll: float
    pitch: float
    yaw: float


@dataclass(frozen=True)
class TickOp:
    """A control tick runs dt after the previous operation."""

    dt: float


@dataclass(frozen=True)
class VehicleOp:
    """A vehicle event arrives dt after the previous operation."""

    dt: float
    event: Event


ops = st.one_of(
    st.builds(
        SampleOp,
        st.floats(0.0, 0.5),
        st.sampled_from(LABELS),
        st.floats(-2, 2),
        st.floats(-2, 2),
        st.floats(-3, 3),
    ),
    st.builds(TickOp, st.floats(0.0, 0.5)),
    st.builds(VehicleOp, st.floats(0.0, 0.2), st.sampled_from(VEHICLE)),
)


def check_setpoint(
    sp: SetpointFlu, r: Runner, now: float, last_sample: float | None
) -> None:
    """Assert the safety invariants of one streamed setpoint."""
    s, c = r.settings, r.settings.control
    assert abs(sp.forward_m_s) <= c.max_speed_m_s
    assert abs(sp.left_m_s) <= c.max_speed_m_s
    assert abs(sp.yaw_rate_rad_s) <= c.max_yaw_rate_rad_s
    assert -c.descent_speed_m_s <= sp.up_m_s <= c.climb_speed_m_s
    if STATES[r.state].motion in (Motion.NONE, Motion.MANOEUVRE):
        assert sp.is_zero
    if last_sample is not None and now - last_sample >= s.safety.watch_timeout_s:
        assert sp.is_zero, "a watch loss must hold"
    h = r.machine.telemetry.height_m
    if h is not None and h >= s.envelope.max_height_m:
        assert sp.up_m_s <= 0.0
    if h is not None and h <= s.envelope.min_height_m:
        assert sp.up_m_s >= 0.0


@settings(max_examples=250, deadline=None)
@given(script=st.lists(ops, min_size=1, max_size=80))
def test_session_invariants(script: list[SampleOp | TickOp | VehicleOp]) -> None:
    """Random sessions: Teleoperated only via Hovering; hold on watch loss; limits."""
    s = RunnerSettings(
        machine=MachineSettings(flips_enabled=True, flip_min_height_m=2.0)
    )
    rec = ScriptedRecogniser()
    r = Runner(s, rec)
    now = 0.0
    last_sample: float | None = None
    visited = [r.state]
    t_ms = 0.0
    for op in script:
        now += op.dt
        if isinstance(op, SampleOp):
            rec.next_label = op.label
            t_ms += 20.0
            r.on_sample(frame(t_ms, op.roll, op.pitch, op.yaw), now)
            last_sample = now
        elif isinstance(op, VehicleOp):
            r.on_event(op.event, now)
        else:
            out = r.tick(now)[-1]
            assert isinstance(out, StreamSetpoint)
            check_setpoint(out.setpoint, r, now, last_sample)
        if r.state is not visited[-1]:
            visited.append(r.state)
    for before, after in itertools.pairwise(visited):
        if after is State.TELEOPERATED:
            assert before in (
                State.HOVERING,
                State.FLY_UP,
                State.FLY_DOWN,
                State.LEFT_FLIP,
                State.RIGHT_FLIP,
            )
    if State.TELEOPERATED in visited:
        assert State.HOVERING in visited[: visited.index(State.TELEOPERATED)]


def test_pushstate_messages_name_the_state() -> None:
    """Every state message carries the machine's state after the change."""
    p = Pilot()
    p.runner.on_event(TelemetryUpdated(GROUND), 0.0)
    pushed = [e for e in p.sample(0.1, "up") if isinstance(e, PushState)]
    assert pushed[-1].state is State.HOVERING
    assert pushed[-1].phase == "taking_off"


# -- the safety case (issue 16): holes closed, each test written first ----------


def alarms(effects: list[Effect]) -> int:
    """Return how many alarm cues are among effects."""
    return sum(
        isinstance(e, PushHaptic) and e.cue.kind is CueKind.ALARM for e in effects
    )


def run_until(r: Runner, end: float) -> list[tuple[float, Effect]]:
    """Tick at each deadline, as the daemon does, until ``end``; return effects."""
    out: list[tuple[float, Effect]] = []
    now = r.next_deadline()
    while now <= end:
        out += [(now, e) for e in r.tick(now)]
        now = r.next_deadline()
    return out


def test_restart_in_flight_with_no_watch_lands_after_land_after_s() -> None:
    """Adopted flying with no watch ever: held, lost, then landed on time."""
    r = Runner(
        RunnerSettings(safety=SafetySettings(watch_timeout_s=0.3, land_after_s=2.0))
    )
    r.tick(0.0)
    adopted = r.on_event(TelemetryUpdated(AIR), 0.1)
    assert state_of(r) is State.HOVERING
    assert Hold() in adopted
    timeline = run_until(r, 120.0)
    lost_at = next(t for t, e in timeline if isinstance(e, PushHaptic))
    assert lost_at == pytest.approx(0.4)  # adoption + watch_timeout_s
    assert r.status().watch_lost
    landed_at = [t for t, e in timeline if isinstance(e, Land)]
    assert landed_at == [pytest.approx(2.4)]  # lost + land_after_s, once
    assert state_of(r) is State.AUTONOMOUS


def test_no_watch_on_the_ground_is_no_alarm() -> None:
    """A daemon waiting on the ground for its first watch neither alarms nor lands."""
    r = Runner(RunnerSettings())
    r.tick(0.0)
    r.on_event(TelemetryUpdated(GROUND), 0.1)
    timeline = run_until(r, 30.0)
    assert not [e for _, e in timeline if isinstance(e, PushHaptic | Land)]
    assert not r.status().watch_lost


def test_a_nan_roll_commands_nothing() -> None:
    """A NaN roll (2.0 m/s forward before) fails closed: zero, alarm, counted, held."""
    p = Pilot()
    p.to_teleoperated()
    effects = p.sample(0.05, roll=math.nan)
    effects += p.runner.tick(0.06)
    assert setpoints(effects) == [SetpointFlu()]
    assert alarms(effects) == 1
    assert any(isinstance(e, PushState) and "not finite" in e.message for e in effects)
    assert p.runner.status().non_finite_inputs == 1
    assert state_of(p.runner) is State.HOVERING
    # Finite samples again: still zero until the pilot re-engages with Circle.
    p.sample(0.07, roll=0.6)
    assert p.runner.tick(0.08)[-1] == StreamSetpoint(SetpointFlu())


def test_non_finite_telemetry_fails_closed() -> None:
    """A NaN vehicle yaw (full yaw rate before) or height: zero, alarm, counted."""
    p = Pilot()
    p.to_teleoperated()
    bad = VehicleTelemetry(
        height_m=3.0, yaw_rad=math.nan, link_ok=True, armed=True, airborne=True
    )
    effects = p.runner.on_event(TelemetryUpdated(bad), 0.05)
    p.sample(0.06, yaw=0.5)
    effects += p.runner.tick(0.07)
    assert setpoints(effects) == [SetpointFlu()]
    assert alarms(effects) == 1
    assert p.runner.status().non_finite_inputs == 1
    assert state_of(p.runner) is State.HOVERING


#: Any float at all: NaN, both infinities, huge and tiny values included.
wild = st.one_of(
    st.floats(-3.0, 3.0),
    st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324]),
    st.floats(allow_nan=True, allow_infinity=True),
)
wild3 = st.tuples(wild, wild, wild)


@dataclass(frozen=True)
class WildSampleOp:
    """A sample whose every field may be NaN, infinite or huge."""

    dt: float
    label: str | None
    frame: SignalFrame


wild_ops = st.one_of(
    ops,
    st.builds(
        WildSampleOp,
        st.floats(0.0, 0.2),
        st.sampled_from(LABELS),
        st.builds(
            SignalFrame,
            wild,
            st.builds(Euler, wild, wild, wild),
            wild3,
            wild3,
            st.one_of(st.none(), wild3),
        ),
    ),
    st.builds(
        VehicleOp,
        st.floats(0.0, 0.2),
        st.builds(
            TelemetryUpdated,
            st.builds(
                VehicleTelemetry,
                position_ned_m=st.one_of(st.none(), wild3),
                height_m=st.one_of(st.none(), wild),
                yaw_rad=st.one_of(st.none(), wild),
                velocity_ned_m_s=st.one_of(st.none(), wild3),
                armed=st.booleans(),
                airborne=st.booleans(),
                battery_fraction=st.one_of(st.none(), wild),
                link_ok=st.just(True),
                ready=st.booleans(),
            ),
        ),
    ),
)


def frame_is_finite(f: SignalFrame) -> bool:
    """Return whether every number of a signal frame is finite."""
    o = f.orientation
    numbers = [f.watch_time_ms, o.roll_rad, o.pitch_rad, o.yaw_rad]
    numbers += [*f.acc_m_s2, *f.lin_m_s2, *(f.gyro_rad_s or ())]
    return all(math.isfinite(v) for v in numbers)


def telemetry_is_finite(t: VehicleTelemetry) -> bool:
    """Return whether every number of a telemetry snapshot is finite."""
    numbers = [*(t.position_ned_m or ()), *(t.velocity_ned_m_s or ())]
    numbers += [v for v in (t.height_m, t.yaw_rad, t.battery_fraction) if v is not None]
    return all(math.isfinite(v) for v in numbers)


@settings(max_examples=300, deadline=None)
@given(script=st.lists(wild_ops, min_size=1, max_size=60))
def test_non_finite_inputs_fail_closed_in_any_session(
    script: list[SampleOp | TickOp | VehicleOp | WildSampleOp],
) -> None:
    """NaN, +-inf or huge values in any sample or telemetry field, anywhere in a
    session: every setpoint is finite and within limits; after a non-finite
    input it is exactly zero until the pilot re-engages; each one is counted
    and alarmed."""
    s = RunnerSettings(
        machine=MachineSettings(flips_enabled=True, flip_min_height_m=2.0)
    )
    pilot = Pilot(s)
    pilot.to_teleoperated()  # start flying: where a bad value does harm
    rec, r = pilot.rec, pilot.runner
    now, last_sample, t_ms = 0.04, 0.04, pilot.t_ms
    bad_inputs, poisoned, engaged = 0, False, r.machine.engagements
    for op in script:
        now += op.dt
        effects: list[Effect] = []
        bad = False
        if isinstance(op, SampleOp):
            rec.next_label = op.label
            t_ms += 20.0
            effects = r.on_sample(frame(t_ms, op.roll, op.pitch, op.yaw), now)
            last_sample = now
        elif isinstance(op, WildSampleOp):
            rec.next_label = op.label
            bad = not frame_is_finite(op.frame)
            effects = r.on_sample(op.frame, now)
            if not bad:
                last_sample = now
        elif isinstance(op, VehicleOp):
            event = op.event
            bad = isinstance(event, TelemetryUpdated) and not telemetry_is_finite(
                event.telemetry
            )
            effects = r.on_event(event, now)
        if r.machine.engagements != engaged:
            engaged, poisoned = r.machine.engagements, False
        if bad:
            bad_inputs += 1
            poisoned = True
            assert alarms(effects) <= 1
        if isinstance(op, TickOp):
            out = r.tick(now)[-1]
            assert isinstance(out, StreamSetpoint)
            sp = out.setpoint
            numbers = (sp.forward_m_s, sp.left_m_s, sp.up_m_s, sp.yaw_rate_rad_s)
            assert all(math.isfinite(v) for v in numbers), sp
            check_setpoint(sp, r, now, last_sample)
            if poisoned:
                assert sp.is_zero, "a non-finite input must hold until re-engaged"
        assert r.status().non_finite_inputs == bad_inputs


@pytest.mark.parametrize(
    "rejected",
    [
        CommandRejected("hold", "set mode GUIDED: denied"),
        CommandRejected("setpoint", "the autopilot is not following the setpoints"),
    ],
)
def test_a_refused_engage_or_ignored_setpoints_hold_and_alarm(
    rejected: CommandRejected,
) -> None:
    """Circle sent Hold (retake GUIDED) and it was refused, or the vehicle ignores
    the setpoints: not Teleoperated any more, zero setpoints, an alarm and a
    state message saying why."""
    p = Pilot()
    p.to_teleoperated()
    p.sample(0.05, roll=0.6)
    effects = p.runner.on_event(rejected, 0.06)
    assert state_of(p.runner) is State.HOVERING
    assert alarms(effects) == 1
    told = [e for e in effects if isinstance(e, PushState)]
    assert told, effects
    assert rejected.reason in told[-1].message
    p.sample(0.07, roll=0.6)
    assert p.runner.tick(0.08)[-1] == StreamSetpoint(SetpointFlu())
    # Circle tries again (Hold: retake guided control).
    assert Hold() in p.sample(0.09, "circle")
    assert state_of(p.runner) is State.TELEOPERATED


def test_a_new_pilot_watch_holds_until_it_engages() -> None:
    """Another watch (fusion reset, new yaw reference) takes over mid-flight:
    Hovering, zero setpoints and a state message; its Circle takes fresh zeros."""
    p = Pilot()
    p.to_teleoperated()
    p.sample(0.05, roll=0.3, yaw=1.0)
    effects = p.runner.watch_changed(0.06)
    assert state_of(p.runner) is State.HOVERING
    assert Hold() in effects
    assert any(isinstance(e, PushState) and "watch" in e.message for e in effects)
    p.sample(0.07, roll=0.6, yaw=-2.0)  # the new watch's own frame
    assert p.runner.tick(0.08)[-1] == StreamSetpoint(SetpointFlu())
    p.sample(0.09, "circle", roll=0.6, yaw=-2.0)
    assert state_of(p.runner) is State.TELEOPERATED
    p.sample(0.1, roll=0.6, yaw=-2.0)  # its neutral pose: no motion
    assert p.runner.tick(0.11)[-1] == StreamSetpoint(SetpointFlu())


def test_a_non_finite_output_is_a_bug_that_holds() -> None:
    """The last guard before the vehicle: a NaN setpoint is never streamed."""
    p = Pilot(control=BrokenLaw(nan=True))
    p.to_teleoperated()
    p.sample(0.05)
    effects = p.runner.tick(0.06)
    assert setpoints(effects) == [SetpointFlu()]
    assert any(isinstance(e, ReportFault) for e in effects)
    assert state_of(p.runner) is State.HOVERING


def test_a_non_finite_input_holds_even_with_a_broken_machine() -> None:
    """If the machine's hold path fails too, a bad value still asks for a hold."""
    r = Runner(RunnerSettings(), machine=BrokenMachine(MachineSettings()))
    effects = r.on_sample(frame(roll=math.inf), 0.0)
    assert Hold() in effects
    assert alarms(effects) == 1
    assert r.tick(0.01)[-1] == StreamSetpoint(SetpointFlu())
