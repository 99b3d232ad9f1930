"""The pilot session: gestures, teleoperation, safety deadlines, haptics, shutdown.

Bugs in the runner's parts are ``test_runner_faults.py``; random sessions,
with and without non-finite inputs, ``test_runner_properties.py``.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings, strategies as st

from tests.support.runner import (
    AIR,
    GROUND,
    Pilot,
    alarms,
    flying_at,
    frame,
    setpoints,
    state_of,
)
from wristlinkd.core.control import EnvelopeSettings
from wristlinkd.core.effects import (
    Effect,
    Hold,
    Land,
    PushHaptic,
    PushState,
    ReportStatus,
    SetpointFlu,
    StreamSetpoint,
    Takeoff,
)
from wristlinkd.core.errors import UsageError
from wristlinkd.core.events import (
    CommandRejected,
    HoldRequested,
    TelemetryUpdated,
    VehicleLinkLost,
    VehicleLinkRestored,
)
from wristlinkd.core.haptics import CueKind
from wristlinkd.core.machine import MachineSettings
from wristlinkd.core.machine_types import State
from wristlinkd.core.runner import (
    TICK_SLACK_S,
    Runner,
    RunnerSettings,
    SafetySettings,
)
from wristlinkd.core.telemetry import VehicleTelemetry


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


def test_a_new_pilot_watch_restarts_the_gesture_stream() -> None:
    """Another watch taking over resets the recogniser (its clock is its own)."""
    p = Pilot()
    p.runner.on_event(TelemetryUpdated(AIR), 0.0)  # hovering: nothing to hold
    assert p.runner.watch_changed(1.0) == []
    assert p.rec.resets == 1
    assert Runner(RunnerSettings()).watch_changed(1.0) == []  # no recogniser


def test_tick_scheduling() -> None:
    """Base rate 20 Hz; a fresh sample pulls the tick forward into the next
    slot of 1 / 50 Hz, which it may take a millisecond early or late."""
    r = Runner(RunnerSettings())
    assert r.next_deadline() == -math.inf
    r.tick(10.0)
    assert r.next_deadline() == pytest.approx(10.05)
    assert not r.tick_due(10.001)
    r.on_sample(frame(), 10.001)
    assert r.next_deadline() == pytest.approx(10.021)  # the slot + the slack
    assert not r.tick_due(10.0189)
    assert r.tick_due(10.0191)  # a sample waits: early by up to the slack
    r.tick(10.0191)
    assert r.next_deadline() == pytest.approx(10.0691)  # 20 Hz from the tick
    r.on_sample(frame(), 10.025)
    assert r.next_deadline() == pytest.approx(10.041)  # slots stay on the grid
    r.tick(10.041)  # late: the timer's grace
    r.on_sample(frame(), 10.07)
    assert r.next_deadline() == pytest.approx(10.07)  # past the slot: now
    assert r.tick_due(10.07)


@settings(max_examples=200, deadline=None)
@given(
    gaps=st.lists(
        st.floats(min_value=0.0, max_value=0.06, allow_nan=False), max_size=120
    ),
    rate_hz=st.sampled_from([20.0, 30.0, 50.0]),
)
def test_ticks_keep_the_maximum_rate_and_every_sample_its_latency(
    gaps: list[float], rate_hz: float
) -> None:
    """Driven as the daemon drives it (a tick at each arrival that makes one
    due, and at each deadline before the next arrival): no more ticks over
    any span than periods plus one, none closer than the period less the
    slack, and every sample reflected within the period plus twice the slack."""
    r = Runner(
        RunnerSettings(
            setpoint_rate_hz=min(20.0, rate_hz), max_setpoint_rate_hz=rate_hz
        )
    )
    period, slack = 1.0 / rate_hz, TICK_SLACK_S
    ticks: list[float] = []
    waits: list[float] = []
    unreflected: list[float] = []

    def tick(now: float) -> None:
        r.tick(now)
        ticks.append(now)
        waits.extend(now - t for t in unreflected)
        unreflected.clear()

    now = 0.0
    tick(now)
    for gap in gaps:
        arrival = now + gap
        while (deadline := r.next_deadline()) < arrival:
            now = max(now, deadline)
            tick(now)
        now = arrival
        r.on_sample(frame(), now)
        unreflected.append(now)
        if r.tick_due(now):
            tick(now)
    while unreflected:
        now = max(now, r.next_deadline())
        tick(now)
    eps = 1e-9
    for i in range(len(ticks)):
        for j in range(i + 1, min(len(ticks), i + 6)):
            assert ticks[j] - ticks[i] >= (j - i) * period - slack - eps
    assert max(waits, default=0.0) <= period + 2 * slack + eps


def flying_near_the_envelope(gesture: str, state: State, height_m: float) -> Pilot:
    """Return a pilot whose ``gesture`` (Up, Down) made ``state``, at ``height_m``.

    The envelope is 1..6 m, so the altitude cues start within 1.5 m of it.
    """
    p = Pilot(
        RunnerSettings(envelope=EnvelopeSettings(min_height_m=1.0, max_height_m=6.0))
    )
    p.to_teleoperated()
    p.sample(1.0, gesture)
    assert state_of(p.runner) is state
    p.runner.on_event(TelemetryUpdated(flying_at(height_m)), 1.0)
    return p


def test_altitude_haptics_while_flying_up() -> None:
    """Fly up near hM: altitude cues at the haptic period, then a stop."""
    p = flying_near_the_envelope("up", State.FLY_UP, 5.5)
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


def test_descent_haptics_near_hm() -> None:
    """Fly down near hm gives the eq. 4 altitude cue."""
    p = flying_near_the_envelope("down", State.FLY_DOWN, 1.5)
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


def test_pushstate_messages_name_the_state() -> None:
    """Every state message carries the machine's state after the change."""
    p = Pilot()
    p.runner.on_event(TelemetryUpdated(GROUND), 0.0)
    pushed = [e for e in p.sample(0.1, "up") if isinstance(e, PushState)]
    assert pushed[-1].state is State.HOVERING
    assert pushed[-1].phase == "taking_off"


# -- the safety case (issue 16): holes closed, each test written first ----------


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
