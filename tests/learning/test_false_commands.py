"""Unintended state changes: false commands judged by the real machine per state."""

from __future__ import annotations

import functools

import pytest

from tests.support.results import stream_result
from wristlinkd.core.errors import UsageError
from wristlinkd.core.machine import Phase
from wristlinkd.core.machine_types import Gesture, State
from wristlinkd.learning.false_commands import (
    IN_GESTURE_RECORDINGS,
    RESTING_STATES,
    SETTINGS,
    false_commands,
    machine_in,
    unintended_state_changes,
)

#: A result of one recording, from geotec unless ``source=`` says otherwise.
_result = functools.partial(stream_result, source="geotec")


@pytest.mark.parametrize("state", RESTING_STATES)
def test_machine_is_driven_into_each_resting_state(state: State) -> None:
    """The path through the table ends in the state, idle, with a flying vehicle."""
    m = machine_in(state, SETTINGS["default"])
    assert m.state is state
    assert m.phase is Phase.IDLE
    assert m.telemetry.airborne is (state is not State.AUTONOMOUS)


def test_a_flip_state_is_not_a_resting_state() -> None:
    """Flip states refuse every gesture while the flip runs: no path to them."""
    with pytest.raises(UsageError, match="not a resting state"):
        machine_in(State.LEFT_FLIP, SETTINGS["default"])


def test_false_commands_of_negative_and_gesture_recordings() -> None:
    """Negatives: every detection; gestures: all but the correct predictions."""
    neg = _result([], [("up", 100.0), ("down", 900.0)])
    assert [d.label for d in false_commands(neg)] == ["up", "down"]
    right = _result([(0, 3000, "circle_cw")], [("circle_ccw", 500), ("up", 2500)])
    assert [d.label for d in false_commands(right)] == ["up"]
    wrong = _result([(0, 3000, "up")], [("down", 500), ("up", 2500)])
    assert [d.label for d in false_commands(wrong)] == ["down", "up"]


def test_each_state_counts_only_what_the_machine_accepts() -> None:
    """Down, Circle, Left in a minute of everyday motion, judged in every state."""
    neg = _result([], [("down", 1000.0), ("circle_cw", 5000.0), ("left", 9000.0)])
    changes = unintended_state_changes([neg])
    rates = changes.per_min()["geotec"]
    assert rates == {
        State.AUTONOMOUS: 0.0,  # only Up takes off
        State.HOVERING: 2.0,  # Down lands, Circle engages; Left does nothing
        State.TELEOPERATED: 2.0,  # Down descends, Circle holds; flips disabled
        State.FLY_UP: 1.0,  # Down
        State.FLY_DOWN: 0.0,
    }
    assert changes.per_min("flips_enabled")["geotec"][State.TELEOPERATED] == 3.0
    counts = changes.counts["flips_enabled"]["geotec"][State.TELEOPERATED]
    assert counts[Gesture.LEFT] == 1
    assert changes.commands == {"geotec": 3}


def test_gesture_recordings_and_unmapped_labels() -> None:
    """Gesture recordings pool under their own name; an unmapped label is no command."""
    rec = _result(
        [(0, 3000, "up")],
        [("up", 500), ("wave", 2000), ("up", 4000)],
        source="grwd",
        duration_s=30.0,
    )
    changes = unintended_state_changes([rec])
    assert changes.commands == {IN_GESTURE_RECORDINGS: 2}
    assert changes.per_min()[IN_GESTURE_RECORDINGS][State.AUTONOMOUS] == 2.0
    assert changes.per_min()[IN_GESTURE_RECORDINGS][State.FLY_DOWN] == 2.0
    assert changes.per_min()[IN_GESTURE_RECORDINGS][State.HOVERING] == 0.0


def test_json_and_text() -> None:
    """The JSON names the definition, the rates per setting and the counts."""
    changes = unintended_state_changes([_result([], [("down", 1000.0)])])
    doc = changes.to_json()
    assert doc["per_min_default"] == {
        "geotec": {
            "autonomous": 0.0,
            "hovering": 1.0,
            "teleoperated": 1.0,
            "fly_up": 1.0,
            "fly_down": 0.0,
        }
    }
    assert doc["counts_flips_enabled"] == {
        "geotec": {
            "autonomous": {},
            "hovering": {"down": 1},
            "teleoperated": {"down": 1},
            "fly_up": {"down": 1},
            "fly_down": {},
        }
    }
    assert doc["false_commands"] == {"geotec": 1}
    assert doc["minutes"] == {"geotec": 1.0}
    text = changes.render()
    assert "hovering" in text.splitlines()[0]
    assert "geotec (flips enabled)" in text
    zero = unintended_state_changes([_result([], [], duration_s=0.0)])
    assert zero.per_min()["geotec"][State.HOVERING] == 0.0
