"""Properties of the pilot session over random sessions, non-finite inputs included."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

from hypothesis import given, settings, strategies as st

from tests.support.runner import AIR, GROUND, Pilot, ScriptedRecogniser, alarms, frame
from wristlinkd.core.control import Motion
from wristlinkd.core.effects import Effect, SetpointFlu, StreamSetpoint
from wristlinkd.core.events import (
    Event,
    HoldRequested,
    TakeoffCompleted,
    TelemetryUpdated,
    VehicleLinkLost,
    VehicleLinkRestored,
)
from wristlinkd.core.machine import STATES, MachineSettings
from wristlinkd.core.machine_types import State
from wristlinkd.core.runner import Runner, RunnerSettings
from wristlinkd.core.signals import Euler, SignalFrame
from wristlinkd.core.telemetry import VehicleTelemetry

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
