"""Driving a :class:`~wristlinkd.core.runner.Runner` with literal times.

A scripted recogniser (it emits the label it is told to on the next
sample), frames with an orientation, the vehicle on the ground and in the
air, and :class:`Pilot`, which walks a runner to Teleoperated the way a
person would: for the runner's unit tests (``tests/core/test_runner*.py``)
and the bug switches' (``tests/faults/test_bugs.py``).
"""

from __future__ import annotations

from collections.abc import Mapping

from wristlinkd.core.control import ControlLaw
from wristlinkd.core.effects import Effect, PushHaptic, SetpointFlu, StreamSetpoint
from wristlinkd.core.events import TakeoffCompleted, TelemetryUpdated
from wristlinkd.core.haptics import CueKind
from wristlinkd.core.machine_types import State
from wristlinkd.core.recogniser import Detection
from wristlinkd.core.runner import Runner, RunnerSettings
from wristlinkd.core.signals import Euler, SignalFrame
from wristlinkd.core.telemetry import VehicleTelemetry

__all__ = [
    "AIR",
    "GROUND",
    "Pilot",
    "ScriptedRecogniser",
    "alarms",
    "flying_at",
    "frame",
    "setpoints",
    "state_of",
]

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


def flying_at(height_m: float) -> VehicleTelemetry:
    """Return the telemetry of the vehicle flying at ``height_m``, heading north."""
    return VehicleTelemetry(
        height_m=height_m,
        yaw_rad=0.0,
        link_ok=True,
        armed=True,
        airborne=True,
        ready=True,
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


def alarms(effects: list[Effect]) -> int:
    """Return how many alarm cues are among effects."""
    return sum(
        isinstance(e, PushHaptic) and e.cue.kind is CueKind.ALARM for e in effects
    )
