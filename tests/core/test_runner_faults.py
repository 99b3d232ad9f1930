"""A bug in the runner's parts (law, recogniser, machine): caught, held, zero."""

from __future__ import annotations

import math

from tests.support.runner import (
    Pilot,
    ScriptedRecogniser,
    alarms,
    frame,
    setpoints,
    state_of,
)
from wristlinkd.core.control import (
    ControlLaw,
    ControlSettings,
    EnvelopeSettings,
    Motion,
)
from wristlinkd.core.effects import (
    Effect,
    Hold,
    PushHaptic,
    ReportFault,
    SetpointFlu,
    StreamSetpoint,
)
from wristlinkd.core.events import Event, WatchRecovered
from wristlinkd.core.machine import Machine, MachineSettings
from wristlinkd.core.machine_types import State
from wristlinkd.core.recogniser import Detection
from wristlinkd.core.runner import Runner, RunnerSettings
from wristlinkd.core.signals import Euler, SignalFrame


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
