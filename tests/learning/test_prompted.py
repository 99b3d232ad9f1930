"""The guided recording session: schedule, prompts and labels in watch time."""

from __future__ import annotations

import math

import pytest

from wristlinkd.core.errors import UsageError
from wristlinkd.learning.prompted import PromptedSession, PromptKind, SessionPlan

PLAN = SessionPlan(
    labels=("up", "down"),
    repetitions=2,
    lead_in_s=2.0,
    ready_s=1.0,
    window_s=2.0,
    rest_s=1.0,
)


def test_waits_for_the_watch_then_settles() -> None:
    """Nothing is scheduled before the first sample; then a lead-in rest."""
    s = PromptedSession(PLAN)
    assert [p.kind for p in s.start()] == [PromptKind.WAITING]
    assert s.next_deadline() == math.inf
    assert s.tick(100.0) == ([], [])
    prompts = s.on_sample(watch_time_ms=5000.0, now=10.0)
    assert [p.message for p in prompts] == ["hold still"]
    assert s.next_deadline() == 12.0
    assert s.on_sample(5020.0, 10.02) == []


def test_full_schedule_labels_each_go_window_in_watch_time() -> None:
    """Interleaved prompts; each event spans its go window, in watch time."""
    s = PromptedSession(PLAN)
    s.on_sample(watch_time_ms=5000.0, now=10.0)  # watch time = now * 1000 - 5000
    seen = []
    now = 10.0
    while not s.done:
        now = s.next_deadline()
        prompts, _ = s.tick(now)
        seen += [(p.kind.value, p.label, p.message) for p in prompts]
    assert seen[:4] == [
        ("ready", "up", "UP (1/4)"),
        ("go", "up", "UP NOW"),
        ("rest", None, "rest"),
        ("ready", "down", "DOWN (2/4)"),
    ]
    assert seen[-1] == ("done", None, "done")
    assert [e.label for e in s.events] == ["up", "down", "up", "down"]
    first = s.events[0]
    # Lead-in ends at 12 s, ready until 13 s, go 13-15 s; watch = now*1000 - 5000.
    assert (first.start_ms, first.end_ms) == (8000.0, 10000.0)
    assert s.completed == 4
    assert now == pytest.approx(10.0 + PLAN.duration_s)
    assert s.next_deadline() == math.inf


def test_a_late_tick_catches_up_in_one_call() -> None:
    """A tick long after its deadline returns every missed step."""
    s = PromptedSession(PLAN)
    s.on_sample(0.0, 0.0)
    prompts, events = s.tick(1000.0)
    assert [e.label for e in events] == ["up", "down", "up", "down"]
    assert prompts[-1].kind is PromptKind.DONE
    assert s.done


def test_watch_time_needs_a_sample() -> None:
    """Before any sample the watch clock is unknown."""
    with pytest.raises(UsageError):
        PromptedSession(PLAN).watch_time_ms(1.0)


@pytest.mark.parametrize(
    "kwargs",
    [{"labels": ()}, {"labels": ("a,b",)}, {"repetitions": 0}, {"window_s": 0.0},
     {"rest_s": -1.0}, {"ready_s": math.nan}],
)  # fmt: skip
def test_bad_plans_are_usage_errors(kwargs: dict[str, object]) -> None:
    """Empty or malformed labels and nonsense timings are refused."""
    with pytest.raises(UsageError):
        SessionPlan(**kwargs)  # type: ignore[arg-type]


def test_plan_arithmetic() -> None:
    """total, label order and duration."""
    plan = SessionPlan(labels=("a", "b", "c"), repetitions=3)
    assert plan.total == 9
    assert [plan.label_of(i) for i in range(4)] == ["a", "b", "c", "a"]
    assert plan.duration_s == pytest.approx(3.0 + 9 * (1.2 + 2.5 + 1.5))
