"""Switchable bugs for the control tick (``DaemonOptions.runner_factory``).

A :class:`Bugs` instance says which bug is live; :meth:`Bugs.runner_factory`
returns the factory that builds the daemon's runner with the real control
law, recogniser and machine, each wrapped so that it reads that instance
(and no other): the law raises, the recogniser raises on every sample, the
machine's deadline raises where the runner does not guard (the control task
dies; the daemon must still stop the vehicle), or fusion hands the runner
NaN angles (it must fail closed). The test or bench that flies with a bug
holds the instance and switches it (:meth:`Bugs.live`); nothing in the
product classes knows about bugs, and two rigs never share a switch::

    bugs = Bugs()
    async with Rig(tmp_path, RigSettings(runner_factory=bugs.runner_factory())):
        with bugs.live(Bug.LAW):
            ...
"""

from __future__ import annotations

import contextlib
import enum
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field, replace

from wristlinkd.core.control import (
    ControlLaw,
    ControlSettings,
    EnvelopeSettings,
    Motion,
)
from wristlinkd.core.effects import Effect, SetpointFlu
from wristlinkd.core.machine import Machine, MachineSettings
from wristlinkd.core.recogniser import Detection, Recogniser
from wristlinkd.core.runner import Runner, RunnerSettings
from wristlinkd.core.signals import Euler, SignalFrame
from wristlinkd.scenario.daemons import RunnerFactory

__all__ = [
    "Bug",
    "BuggyLaw",
    "BuggyMachine",
    "BuggyRecogniser",
    "BuggyRunner",
    "Bugs",
]


class Bug(enum.Enum):
    """One injectable bug."""

    #: the control law raises (caught: the runner holds).
    LAW = "law"
    #: the recogniser raises on every sample (caught, counted, one traceback).
    RECOGNISER = "recogniser"
    #: the machine's deadline raises outside the runner's guard (the task dies).
    DEADLINE = "deadline"
    #: fusion hands the runner NaN angles (it must fail closed).
    NAN = "nan"


@dataclass(slots=True)
class Bugs:
    """Which injected bugs are live, for the runners built by one factory.

    Attributes:
        switched_on: the live bugs (none at first).
    """

    switched_on: set[Bug] = field(default_factory=set)

    def __contains__(self, bug: Bug) -> bool:
        return bug in self.switched_on

    @contextlib.contextmanager
    def live(self, bug: Bug) -> Iterator[None]:
        """Switch ``bug`` on for the ``with`` block (off again however it ends)."""
        self.switched_on.add(bug)
        try:
            yield
        finally:
            self.switched_on.discard(bug)

    def runner_factory(self) -> RunnerFactory:
        """Return a ``DaemonOptions.runner_factory`` whose runners read these bugs."""

        def make(settings: RunnerSettings, recogniser: Recogniser) -> Runner:
            return BuggyRunner(self, settings, recogniser)

        return make


class BuggyLaw(ControlLaw):
    """The real control law, raising while :attr:`Bug.LAW` is live."""

    def __init__(
        self, bugs: Bugs, settings: ControlSettings, envelope: EnvelopeSettings
    ) -> None:
        super().__init__(settings, envelope)
        self.bugs = bugs

    def command(
        self,
        motion: Motion,
        pose: Euler | None,
        height_m: float | None,
        vehicle_yaw_rad: float | None,
        dt: float,
    ) -> SetpointFlu:
        if Bug.LAW in self.bugs:
            raise ZeroDivisionError("injected: a bug in the control law")
        return super().command(motion, pose, height_m, vehicle_yaw_rad, dt)


class BuggyRecogniser:
    """The real recogniser, raising on every sample while :attr:`Bug.RECOGNISER`."""

    def __init__(self, bugs: Bugs, inner: Recogniser) -> None:
        self.bugs = bugs
        self.inner = inner

    @property
    def labels(self) -> tuple[str, ...]:
        return self.inner.labels

    @property
    def threshold(self) -> float:
        return self.inner.threshold

    def push(self, frame: SignalFrame) -> Detection | None:
        if Bug.RECOGNISER in self.bugs:
            raise ZeroDivisionError("injected: a bug in the recogniser")
        return self.inner.push(frame)

    def scores(self) -> Mapping[str, float]:
        return self.inner.scores()

    def reset(self) -> None:
        self.inner.reset()


class BuggyMachine(Machine):
    """The real machine; its deadline (read outside the tick's guard) can raise."""

    def __init__(self, bugs: Bugs, settings: MachineSettings) -> None:
        super().__init__(settings)
        self.bugs = bugs

    def next_deadline(self) -> float:
        if Bug.DEADLINE in self.bugs:
            raise ZeroDivisionError("injected: a bug the runner does not catch")
        return super().next_deadline()


class BuggyRunner(Runner):
    """The real runner with the buggy parts, fed NaN angles while :attr:`Bug.NAN`.

    (NaN angles: fusion gone wrong.)
    """

    def __init__(
        self, bugs: Bugs, settings: RunnerSettings, recogniser: Recogniser
    ) -> None:
        super().__init__(
            settings,
            BuggyRecogniser(bugs, recogniser),
            control=BuggyLaw(bugs, settings.control, settings.envelope),
            machine=BuggyMachine(bugs, settings.machine),
        )
        self.bugs = bugs

    def on_sample(self, frame: SignalFrame, now: float) -> list[Effect]:
        if Bug.NAN in self.bugs:
            frame = replace(frame, orientation=Euler(math.nan, math.nan, math.nan))
        return super().on_sample(frame, now)
