"""Traces replay exactly what streaming detects, at every threshold."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from tests.core import gesture_data
from wristlinkd.core.matcher import TemplateRecogniser
from wristlinkd.core.recording import Recording
from wristlinkd.core.spotter import Spotter, SpotterModel
from wristlinkd.core.templates import TemplateSet
from wristlinkd.learning.methods import TrainingData, train_model
from wristlinkd.learning.scoring import StreamResult, result_of, stream
from wristlinkd.learning.spotter_training import SpotterSettings, train_spotter
from wristlinkd.learning.tuning import (
    score_traces,
    spotter_at_threshold,
    templates_at_threshold,
)


def _same(replay: list[StreamResult], streamed: list[StreamResult]) -> int:
    """Assert two result lists detect the same; return how many detections."""
    for a, b in zip(replay, streamed, strict=True):
        assert [d.label for d in a.detections] == [d.label for d in b.detections]
        np.testing.assert_allclose(
            [d.watch_time_ms for d in a.detections],
            [d.watch_time_ms for d in b.detections],
        )
        np.testing.assert_allclose(
            [d.score for d in a.detections], [d.score for d in b.detections]
        )
        assert (a.duration_s, a.events, a.name) == (b.duration_s, b.events, b.name)
    return sum(len(r.detections) for r in replay)


def test_results_at_theta_equal_streaming() -> None:
    """For several thetas, replayed traces give the streamed detections."""
    g = gesture_data.gestures()
    model = train_model("paper", TrainingData(g[:18]), np.random.default_rng(0)).model
    ts = TemplateSet.from_bytes(model)
    tests = [*g[18:30], *gesture_data.negatives()[:3]]
    seen: list[int] = []
    at = templates_at_threshold(model, tests, lambda d, t, w: seen.append(d))
    assert seen == list(range(1, len(tests) + 1))
    counts = []
    for theta in (0.4, 0.6, 0.75):
        rec = TemplateRecogniser(ts.with_settings(theta=theta))
        counts.append(_same(at(theta), [stream(rec, r) for r in tests]))
    assert counts[0] > 0  # (the paper's 0.7 s window misses most generated swings)


def test_spotter_probability_traces_equal_streaming_at_every_threshold() -> None:
    """One probability trace per recording gives what streaming the retuned
    spotter gives, gaps, rejected rows and a watch without gyroscope included."""
    from tests.core.spotter_gestures import LABELS, idle, session

    rng = np.random.default_rng(3)
    gestures = [session(rng, list(rng.permutation(LABELS))) for _ in range(16)]
    st = SpotterSettings(hidden=(48,), epochs=12, copies=2, negative_copies=1)
    model = train_spotter(gestures, [idle(rng, 20.0)], rng, st).model
    tests = [session(rng, list(LABELS) * 2) for _ in range(3)]
    data = tests[0].data.copy()
    data[len(data) // 2 :, 0] += 2000.0  # a gap: the stream restarts
    data[5, 1] = np.nan  # a row the spotter rejects
    data[9, 0] = data[8, 0]  # a time that does not advance
    no_gyro = tests[1].data.copy()
    no_gyro[:, 4:7] = np.nan
    tests += [
        Recording(tests[0].meta, data, tests[0].events),
        Recording(tests[1].meta, no_gyro, tests[1].events),
        idle(rng, 15.0),
    ]
    at = spotter_at_threshold(model, tests)
    spotter = SpotterModel.from_bytes(model)
    found = []
    for threshold in (0.3, 0.5, 0.8, 0.95):
        sp = Spotter(replace(spotter, threshold=threshold))
        found.append(_same(at(threshold), [stream(sp, r) for r in tests]))
    assert found[0] > found[-1] > 0, found
    assert at(0.3)[-2].detections == ()  # no gyroscope: nothing, as streamed


def test_a_result_of_an_empty_recording_lasts_nothing() -> None:
    """result_of on a recording without rows: zero duration, no events."""
    empty = Recording(meta={"name": "e"}, data=np.zeros((0, 20)))
    assert result_of(empty, ()).duration_s == 0.0


def test_traces_without_gyroscope_and_empty_recordings() -> None:
    """A recording without gyroscope drops those signals; an empty one has no trace."""
    g = gesture_data.gestures()
    ts = TemplateSet.from_bytes(
        train_model(
            "correlation",
            TrainingData(g),
            np.random.default_rng(0),
            {"n": 40.0, "theta": 0.5},
        ).model
    )
    data = g[0].data.copy()
    data[:, 4:7] = np.nan
    no_gyro = Recording(meta=g[0].meta, data=data, events=g[0].events)
    empty = Recording(meta={}, data=np.zeros((0, data.shape[1])))
    traces = score_traces(ts, [no_gyro, empty])
    assert np.isfinite(traces[0].segments[0][1][-1]).all()
    assert traces[1].segments == ()
    assert traces[1].result.duration_s == 0.0
