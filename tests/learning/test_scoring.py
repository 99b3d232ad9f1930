"""The streaming evaluation protocol: first detection, misses, false positives."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from tests.support.results import stream_result
from wristlinkd.core.errors import DatasetError
from wristlinkd.core.recogniser import Detection
from wristlinkd.core.recording import GestureEvent, Recording
from wristlinkd.learning.forearm import Person, generate_negative, generate_session
from wristlinkd.learning.scoring import (
    CLASSES,
    NONE,
    evaluate_results,
    motion_end_ms,
    stream,
)

#: A result of one recording, from grwd unless ``source=`` says otherwise.
_result = functools.partial(stream_result, source="grwd")


def test_first_detection_is_the_prediction_and_the_rest_false_positives() -> None:
    """One event, three detections: the first counts, two are extra."""
    ev = evaluate_results(
        [_result([(0, 3000, "up")], [("down", 500), ("up", 1600), ("up", 2700)])]
    )
    assert ev.confusion[CLASSES.index("up"), CLASSES.index("down")] == 1
    assert ev.correct == 0
    assert ev.accuracy == 0.0
    assert ev.extra == 2


def test_circles_both_ways_count_as_circle_and_misses_as_none() -> None:
    """circle_cw / circle_ccw map to circle; no detection is the none column."""
    results = [
        _result([(0, 2000, "circle_cw")], [("circle_ccw", 2100)]),
        _result([(0, 2000, "circle_ccw")], []),
    ]
    ev = evaluate_results(results)
    c = CLASSES.index("circle")
    assert ev.confusion[c, c] == 1
    assert ev.confusion[c, -1] == 1
    assert ev.columns[-1] == NONE
    assert ev.false_negative_rate == 0.5
    assert ev.per_class_false_negatives()["circle"] == 0.5
    assert ev.per_class_accuracy()["circle"] == 0.5
    assert ev.delays_ms == (100.0,)


def test_negatives_give_false_positives_per_minute_per_source() -> None:
    """Every detection in a negative recording is a false positive of its source."""
    results = [
        _result([], [("up", 1.0), ("left", 2.0)], source="geotec", duration_s=120.0),
        _result([], [("up", 1.0)], source="grwd-negative", duration_s=30.0),
        _result([], [], source="geotec", duration_s=60.0),
    ]
    ev = evaluate_results(results)
    assert ev.false_positives_per_min() == {
        "geotec": pytest.approx(2 / 3.0),
        "grwd-negative": pytest.approx(2.0),
    }
    assert ev.gestures == 0
    assert ev.accuracy == 0.0
    assert ev.false_negative_rate == 0.0


def test_several_events_each_take_their_own_first_detection() -> None:
    """Detections are assigned to the event whose window holds them."""
    r = _result(
        [(1000, 2000, "up"), (6000, 7000, "left")],
        [("up", 2300), ("up", 4500), ("left", 7400), ("left", 9999)],
    )
    ev = evaluate_results([r])
    assert ev.correct == 2
    assert ev.extra == 2
    assert sorted(ev.delays_ms) == [300.0, 400.0]


def test_unknown_labels_and_classes() -> None:
    """Events of unscored classes are skipped; unknown predictions are errors."""
    results = [
        _result([(0, 1000, "twist")], [("up", 500)]),
        _result([(0, 1000, "up")], [("wave", 500)]),
    ]
    ev = evaluate_results(results)
    assert ev.gestures == 1
    assert ev.other_labels == 1
    assert ev.confusion[0, -1] == 1


def test_json_and_text_report_the_figures() -> None:
    """to_json has the contract keys; render prints the matrix and figures."""
    ev = evaluate_results(
        [
            _result([(0, 3000, "up")], [("up", 3200), ("up", 5000)], duration_s=10.0),
            _result([], [("up", 1.0)], source="geotec"),
        ]
    )
    j = ev.to_json()
    for key in (
        "accuracy",
        "false_negative_rate",
        "false_positives_per_min",
        "confusion",
        "per_gesture_false_negatives",
        "detection_delay_ms",
    ):
        assert key in j
    assert j["confusion"]["rows"] == list(CLASSES)  # type: ignore[index]
    assert j["false_positives_per_min"] == {"geotec": 1.0}
    assert j["detection_delay_ms"]["median"] == 200.0  # type: ignore[index]
    text = ev.render()
    assert "accuracy 100.0 %" in text
    assert "geotec" in text
    assert "extra detections" in text
    empty = evaluate_results([])
    assert empty.delay_summary()["count"] == 0
    assert "accuracy" in empty.render()


class _Scripted:
    """A recogniser that detects 'up' on its 30th frame (for stream())."""

    labels = ("up",)
    threshold = 0.5

    def __init__(self) -> None:
        self.count = 0
        self.resets = 0

    def push(self, frame: object) -> Detection | None:
        self.count += 1
        if self.count == 30:
            return Detection("up", 0.9, 1234.0)
        return None

    def scores(self) -> dict[str, float]:
        return {"up": 0.0}

    def reset(self) -> None:
        self.resets += 1
        self.count = 0


def test_stream_pushes_every_frame_after_a_reset() -> None:
    """stream() resets the recogniser and collects what it says."""
    rec = generate_session(
        np.random.default_rng(1), Person(), ["up"], meta={"name": "n", "subject": "s"}
    )
    r = _Scripted()
    res = stream(r, rec)
    assert r.resets == 1
    assert r.count == len(rec.data)
    assert [d.label for d in res.detections] == ["up"]
    assert res.name == "n"
    assert res.subject == "s"
    assert res.source == "recording"
    assert res.duration_s == pytest.approx((rec.t_ms[-1] - rec.t_ms[0]) / 1000)
    e = rec.events[0]
    assert e.start_ms < res.motion_end_ms[0] <= e.end_ms
    neg = generate_negative(np.random.default_rng(2), Person(), "idle", 5.0)
    assert stream(_Scripted(), neg).motion_end_ms == ()


def test_motion_end_of_an_event_without_samples() -> None:
    """An event outside the samples ends where its label says."""
    rec = generate_session(np.random.default_rng(1), Person(), ["up"])
    late = GestureEvent(1e9, 1e9 + 10, "up")
    assert motion_end_ms(rec, late) == 1e9 + 10
    empty = Recording(meta={}, data=np.zeros((0, rec.data.shape[1])))
    with pytest.raises(DatasetError):
        stream(_Scripted(), empty)
