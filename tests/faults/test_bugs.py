"""The bug switches: a bug is live only in the runners of its own :class:`Bugs`.

No sockets here: the runners are driven with literal times
(:mod:`tests.support.runner`); ``test_control_bugs.py`` flies the same bugs
through a daemon.
"""

from __future__ import annotations

import math

import pytest

from tests.support.runner import Pilot, setpoints
from wristlinkd.core.effects import ReportFault, SetpointFlu
from wristlinkd.core.runner import Runner, RunnerSettings
from wristlinkd.scenario.bugs import Bug, Bugs


def flying(bugs: Bugs) -> tuple[Pilot, Runner]:
    """Return a pilot whose runner the factory of ``bugs`` built, Teleoperated."""
    p = Pilot()
    p.runner = bugs.runner_factory()(RunnerSettings(), p.rec)
    p.to_teleoperated()
    return p, p.runner


def test_a_live_bug_touches_its_own_runner_only() -> None:
    """Two factories, one switch: the law raises in one runner, not the other."""
    mine, theirs = Bugs(), Bugs()
    p, buggy = flying(mine)
    q, healthy = flying(theirs)
    with mine.live(Bug.LAW):
        p.sample(1.0, roll=0.6)
        q.sample(1.0, roll=0.6)
        broken = buggy.tick(1.01)
        fine = healthy.tick(1.01)
    assert any(isinstance(e, ReportFault) for e in broken)
    assert setpoints(broken) == [SetpointFlu()]
    assert not any(isinstance(e, ReportFault) for e in fine)
    assert setpoints(fine)[0].forward_m_s > 0.0
    assert not mine.switched_on


def fails_with(bugs: Bugs, bug: Bug) -> None:
    """Raise KeyError from inside ``bugs.live(bug)``, checking it is live there."""
    with bugs.live(bug):
        assert bug in bugs
        raise KeyError(bug)


def test_every_bug_is_off_again_after_its_block() -> None:
    """Each switch is off after ``live``, however the block ends."""
    bugs = Bugs()
    _, runner = flying(bugs)
    for bug in Bug:
        with pytest.raises(KeyError):
            fails_with(bugs, bug)
        assert bug not in bugs
    assert math.isfinite(runner.next_deadline())


def test_the_deadline_bug_escapes_the_runner() -> None:
    """While DEADLINE is live, next_deadline raises (the daemon's task dies)."""
    bugs = Bugs()
    _, runner = flying(bugs)
    with bugs.live(Bug.DEADLINE), pytest.raises(ZeroDivisionError, match="injected"):
        runner.next_deadline()


def test_the_nan_bug_fails_closed() -> None:
    """While NAN is live, the runner sees NaN angles: zero, counted."""
    bugs = Bugs()
    p, runner = flying(bugs)
    with bugs.live(Bug.NAN):
        p.sample(1.0, roll=0.6)
    assert setpoints(runner.tick(1.01)) == [SetpointFlu()]
    assert runner.status().non_finite_inputs == 1


def test_the_recogniser_bug_is_caught_on_every_sample() -> None:
    """While RECOGNISER is live, each sample is a caught fault."""
    bugs = Bugs()
    p, runner = flying(bugs)
    with bugs.live(Bug.RECOGNISER):
        for i in range(5):
            p.sample(1.0 + 0.02 * i)
    assert runner.faults == 5
