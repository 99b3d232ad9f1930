"""Switchable bugs for the control tick (``DaemonOptions.runner_factory``).

:func:`buggy_runner` builds the daemon's runner with the real control law,
recogniser and machine, each wrapped so that a bug can be switched on from
the test or bench (:class:`Bugs`): the law raises, the recogniser raises on
every sample, the machine's deadline raises where the runner does not
guard (the control task dies; the daemon must still stop the vehicle), or
fusion hands the runner NaN angles (it must fail closed).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import replace

from wristlinkd.core.control import ControlLaw, Motion
from wristlinkd.core.effects import Effect, SetpointFlu
from wristlinkd.core.machine import Machine
from wristlinkd.core.recogniser import Detection, Recogniser
from wristlinkd.core.runner import Runner, RunnerSettings
from wristlinkd.core.signals import Euler, SignalFrame

__all__ = [
    "BuggyLaw",
    "BuggyMachine",
    "BuggyRecogniser",
    "BuggyRunner",
    "Bugs",
    "buggy_runner",
]


class Bugs:
    """Which injected bug is live."""

    law = False
    recogniser = False
    deadline = False
    nan = False


class BuggyLaw(ControlLaw):
    """The real control law, raising while ``Bugs.law``."""

    def command(
        self,
        motion: Motion,
        pose: Euler | None,
        height_m: float | None,
        vehicle_yaw_rad: float | None,
        dt: float,
    ) -> SetpointFlu:
        if Bugs.law:
            raise ZeroDivisionError("injected: a bug in the control law")
        return super().command(motion, pose, height_m, vehicle_yaw_rad, dt)


class BuggyRecogniser:
    """The real recogniser, raising on every sample while ``Bugs.recogniser``."""

    def __init__(self, inner: Recogniser) -> None:
        self.inner = inner

    @property
    def labels(self) -> tuple[str, ...]:
        return self.inner.labels

    @property
    def threshold(self) -> float:
        return self.inner.threshold

    def push(self, frame: SignalFrame) -> Detection | None:
        if Bugs.recogniser:
            raise ZeroDivisionError("injected: a bug in the recogniser")
        return self.inner.push(frame)

    def scores(self) -> Mapping[str, float]:
        return self.inner.scores()

    def reset(self) -> None:
        self.inner.reset()


class BuggyMachine(Machine):
    """The real machine; its deadline (read outside the tick's guard) can raise."""

    def next_deadline(self) -> float:
        if Bugs.deadline:
            raise ZeroDivisionError("injected: a bug the runner does not catch")
        return super().next_deadline()


class BuggyRunner(Runner):
    """The real runner, fed NaN angles while ``Bugs.nan`` (fusion gone wrong)."""

    def on_sample(self, frame: SignalFrame, now: float) -> list[Effect]:
        if Bugs.nan:
            frame = replace(frame, orientation=Euler(math.nan, math.nan, math.nan))
        return super().on_sample(frame, now)


def buggy_runner(settings: RunnerSettings, recogniser: Recogniser) -> Runner:
    """The daemon's runner, with the four switchable bugs."""
    return BuggyRunner(
        settings,
        BuggyRecogniser(recogniser),
        control=BuggyLaw(settings.control, settings.envelope),
        machine=BuggyMachine(settings.machine),
    )
