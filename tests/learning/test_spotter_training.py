"""Spotter training: inputs, gesture extents, augmentation, reproducibility."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from tests.core.spotter_gestures import LABELS, idle, session
from wristlinkd.core.errors import DatasetError, ModelError, UsageError
from wristlinkd.core.recording import GestureEvent, Recording
from wristlinkd.core.signals import GRAVITY_M_S2
from wristlinkd.core.spotter import SpotterModel
from wristlinkd.learning.spotter_training import (
    SpotterSettings,
    _augment,
    _Stream,
    adapt_spotter,
    gesture_extent,
    recording_arrays,
    train_spotter,
)

TINY = SpotterSettings(hidden=(8,), epochs=2, copies=1, negative_copies=1)


@pytest.mark.parametrize(
    "kw",
    [
        {"rate_hz": 0.0},
        {"l2": -1.0},
        {"bins": 0},
        {"copies": -1},
        {"negative_copies": -1},
        {"hidden": (0,)},
        {"members": 0},
        {"flip_probability": 1.5},
        {"threshold": 0.0},
        {"warp_min": 1.3, "warp_max": 1.2},
    ],
)
def test_bad_settings_are_usage_errors(kw: dict[str, object]) -> None:
    """Settings out of range are refused when built."""
    with pytest.raises(UsageError):
        SpotterSettings(**kw)  # type: ignore[arg-type]


def test_recording_arrays_need_gyro_and_linear_or_quaternion() -> None:
    """Gyro is required; linear acceleration falls back to the quaternion."""
    rng = np.random.default_rng(0)
    rec = session(rng, ["up"])
    no_gyro = rec.data.copy()
    no_gyro[:, 4:7] = np.nan
    with pytest.raises(DatasetError, match="gyroscope"):
        recording_arrays(Recording({}, no_gyro))
    d = rec.data.copy()
    d[:, 7:10] = np.nan
    with pytest.raises(DatasetError, match="quaternion"):
        recording_arrays(Recording({}, d))
    # A watch tilted 90 deg about x: gravity reaction along +y.
    half = np.sqrt(0.5)
    d[:, 10:14] = [half, half, 0.0, 0.0]
    _, acc, lin, _ = recording_arrays(Recording({}, d))
    np.testing.assert_allclose(
        acc - lin, [[0.0, GRAVITY_M_S2, 0.0]] * len(d), atol=1e-9
    )


def test_gesture_extent_finds_the_motion_inside_a_loose_event() -> None:
    """The bout of motion is found inside a bracket; stillness gives None."""
    st = SpotterSettings()
    gyro = np.zeros((300, 3))
    gyro[100:160, 2] = 2.0  # the gesture
    gyro[200:205, 0] = 3.0  # a twitch: shorter, less energy
    # the 0.1 s moving average crosses 0.6 rad/s one sample inside each edge
    assert gesture_extent(gyro, 50, 250, st) == (99, 160)
    assert gesture_extent(gyro, 0, 60, st) is None
    assert gesture_extent(gyro, 400, 500, st) is None


def test_training_is_reproducible_and_reports() -> None:
    """The same data and seed give the same model file; progress is told."""
    rng = np.random.default_rng(1)
    gestures = [session(rng, list(LABELS)) for _ in range(2)]
    negatives = [idle(rng, 5.0)]
    told: list[str] = []
    a = train_spotter(
        gestures, negatives, np.random.default_rng(5), TINY,
        lambda done, total, what: told.append(what),
    )  # fmt: skip
    b = train_spotter(gestures, negatives, np.random.default_rng(5), TINY)
    assert a.model == b.model
    assert any("epoch 2" in w for w in told)
    m = SpotterModel.from_bytes(a.model)
    assert m.labels == LABELS
    summary = json.loads(a.model)["training"]
    assert summary["negative_recordings"] == 1
    assert summary["windows_per_class"]["up"] > 0
    assert "4 labels" in a.report[0]


def test_events_without_motion_are_skipped_and_nothing_left_is_an_error() -> None:
    """A still event is skipped (and counted); only still events: DatasetError."""
    rng = np.random.default_rng(2)
    still = idle(rng, 6.0)
    rec = Recording(still.meta, still.data, (GestureEvent(1000.0, 3000.0, "up"),))
    with pytest.raises(DatasetError, match="no gesture windows"):
        train_spotter([rec], [], rng, TINY)
    with pytest.raises(DatasetError, match="no labelled gesture"):
        train_spotter([still], [], rng, TINY)
    moving = session(rng, ["left"])
    late = GestureEvent(1e7, 1e7 + 1000.0, "left")  # after the recording: ignored
    mixed = Recording(moving.meta, moving.data, (*moving.events, late))
    out = train_spotter([mixed, rec], [], rng, TINY)
    assert json.loads(out.model)["training"]["events_skipped_no_motion"] == 1


def test_a_gap_splits_a_recording_into_streams() -> None:
    """Gestures on both sides of a long gap are both used."""
    rng = np.random.default_rng(3)
    a, b = session(rng, ["up"]), session(rng, ["down"])
    shift = a.data[-1, 0] + 5000.0
    d = np.concatenate([a.data, b.data + np.eye(1, a.data.shape[1]) * shift])
    events = (
        *a.events,
        *(
            dataclasses.replace(e, start_ms=e.start_ms + shift, end_ms=e.end_ms + shift)
            for e in b.events
        ),
    )
    out = train_spotter([Recording({}, d, events)], [], rng, TINY)
    counts = json.loads(out.model)["training"]["windows_per_class"]
    assert counts["up"] > 0
    assert counts["down"] > 0


def test_flip_turns_the_watch_half_about_z() -> None:
    """A flipped copy (no warp, gain or rotation) negates x and y, keeps z."""
    rng = np.random.default_rng(4)
    st = SpotterSettings(
        flip_probability=1.0, rotation_deg=0.0, roll_deg=0.0, warp_min=1.0,
        warp_max=1.0, gain_min=1.0, gain_max=1.0,
    )  # fmt: skip
    up = np.tile([0.0, 0.0, GRAVITY_M_S2], (50, 1))
    lin = rng.normal(size=(50, 3))
    gyro = rng.normal(size=(50, 3))
    s = _augment(_Stream(up + lin, lin, gyro, ((10, 40, 0),)), rng, st)
    flip = np.array([-1.0, -1.0, 1.0])
    np.testing.assert_allclose(s.gyro, gyro * flip, atol=1e-12)
    np.testing.assert_allclose(s.lin, lin * flip, atol=1e-12)
    np.testing.assert_allclose(s.acc - s.lin, up, atol=1e-12)
    assert s.bouts == ((10, 40, 0),)
    assert s.channels is None


def test_roll_turns_the_watch_about_the_forearm_only() -> None:
    """A rolled copy keeps the forearm (x) component and turns y, z by one angle."""
    rng = np.random.default_rng(8)
    st = SpotterSettings(
        flip_probability=0.0, rotation_deg=0.0, roll_deg=90.0, warp_min=1.0,
        warp_max=1.0, gain_min=1.0, gain_max=1.0,
    )  # fmt: skip
    up = np.tile([0.0, 0.0, GRAVITY_M_S2], (50, 1))
    lin = rng.normal(size=(50, 3))
    gyro = rng.normal(size=(50, 3))
    angles = []
    for _ in range(20):
        s = _augment(_Stream(up + lin, lin, gyro, ()), rng, st)
        np.testing.assert_allclose(s.gyro[:, 0], gyro[:, 0], atol=1e-12)
        np.testing.assert_allclose(
            np.linalg.norm(s.gyro[:, 1:], axis=1), np.linalg.norm(gyro[:, 1:], axis=1)
        )
        g = (s.acc - s.lin)[0] / GRAVITY_M_S2
        angles.append(np.degrees(np.arctan2(g[1], g[2])))
    assert max(np.abs(angles)) <= 90.0
    assert max(angles) > 30.0
    assert min(angles) < -30.0


def test_adapting_fine_tunes_the_later_layers_towards_one_person() -> None:
    """adapt_spotter keeps the first layer, changes the rest, reports, reproduces."""
    rng = np.random.default_rng(6)
    base = train_spotter(
        [session(rng, list(LABELS)) for _ in range(2)], [idle(rng, 5.0)],
        np.random.default_rng(0), SpotterSettings(hidden=(8, 8), epochs=2, copies=0),
    )  # fmt: skip
    mine = session(rng, ["up", "left", "up"])
    other = Recording(mine.meta, mine.data, (*mine.events[:2], GestureEvent(
        mine.events[2].start_ms, mine.events[2].end_ms, "wave")))  # fmt: skip
    told: list[str] = []
    a = adapt_spotter(
        base.model, [other], np.random.default_rng(1), epochs=2, copies=1,
        progress=lambda done, total, what: told.append(what),
    )  # fmt: skip
    b = adapt_spotter(base.model, [other], np.random.default_rng(1), epochs=2, copies=1)
    assert a.model == b.model
    assert len(told) == 6  # 3 members x 2 epochs
    assert told[0] == "member 1/3 epoch 1: loss " + told[0].split()[-1]
    assert told[5].startswith("member 3/3 epoch 2: loss ")
    m0, m1 = SpotterModel.from_bytes(base.model), SpotterModel.from_bytes(a.model)
    assert m1.labels == m0.labels
    assert m1.threshold == m0.threshold
    assert len(m1.members) == len(m0.members) == 3
    for n0, n1 in zip(m0.members, m1.members, strict=True):
        np.testing.assert_array_equal(n1.weights[0], n0.weights[0])
        assert not np.array_equal(n1.weights[-1], n0.weights[-1])
    adapted = json.loads(a.model)["training"]["adapted"]
    assert adapted["events_unknown_label"] == 1
    assert adapted["windows_per_class"]["up"] > 0
    assert adapted["windows_per_class"]["down"] == 0
    assert adapted["frozen_layers"] == 1
    assert "1 recordings" in a.report[0]
    # frozen=2: only the last layer moves; more than there are: still the last.
    for frozen in (2, 5):
        c = adapt_spotter(base.model, [other], rng, epochs=1, copies=0, frozen=frozen)
        for n0, n2 in zip(
            m0.members, SpotterModel.from_bytes(c.model).members, strict=True
        ):
            np.testing.assert_array_equal(n2.weights[1], n0.weights[1])
            assert not np.array_equal(n2.weights[-1], n0.weights[-1])


def test_adapting_a_single_layer_network_tunes_that_layer() -> None:
    """With no hidden layer the one layer is fine-tuned."""
    rng = np.random.default_rng(7)
    base = train_spotter(
        [session(rng, list(LABELS))], [], np.random.default_rng(0),
        SpotterSettings(hidden=(), epochs=1, copies=0),
    )  # fmt: skip
    out = adapt_spotter(base.model, [session(rng, ["down"])], rng, epochs=1, copies=0)
    m0, m1 = SpotterModel.from_bytes(base.model), SpotterModel.from_bytes(out.model)
    for n0, n1 in zip(m0.members, m1.members, strict=True):
        assert len(n1.weights) == 1
        assert not np.array_equal(n1.weights[0], n0.weights[0])


def test_adapting_needs_gesture_windows_and_a_spotter_base() -> None:
    """Only still or unknown repetitions: DatasetError; bad settings: UsageError."""
    rng = np.random.default_rng(8)
    base = train_spotter([session(rng, ["up"])], [], rng, TINY).model
    still = idle(rng, 6.0)
    rec = Recording(still.meta, still.data, (GestureEvent(1000.0, 3000.0, "up"),))
    with pytest.raises(DatasetError, match="no gesture windows"):
        adapt_spotter(base, [rec], rng)
    with pytest.raises(UsageError):
        adapt_spotter(base, [session(rng, ["up"])], rng, epochs=0)
    with pytest.raises(UsageError, match="frozen"):
        adapt_spotter(base, [session(rng, ["up"])], rng, frozen=-1)
    with pytest.raises(ModelError):
        adapt_spotter(b'{"format": "wristlinkd-model"}', [rec], rng)
