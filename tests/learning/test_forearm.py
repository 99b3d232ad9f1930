"""The generated gesture set: conventions, consistency, reproducibility."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wristlinkd.core.errors import UsageError
from wristlinkd.core.recording import COLUMNS, format_recording, parse_recording
from wristlinkd.core.rotation import euler_from_quaternions
from wristlinkd.core.signals import GRAVITY_M_S2
from wristlinkd.learning.forearm import (
    GESTURE_LABELS,
    NEGATIVE_KINDS,
    Person,
    generate_gestures,
    generate_negative,
    generate_session,
    min_jerk,
    random_person,
)

COL = {c: i for i, c in enumerate(COLUMNS)}


def _cols(data: np.ndarray, *names: str) -> np.ndarray:
    return data[:, [COL[n] for n in names]]


def test_min_jerk_profile() -> None:
    """0 at 0, 1/2 at 1/2, 1 at 1, clipped outside."""
    np.testing.assert_allclose(
        min_jerk(np.array([-1.0, 0.0, 0.5, 1.0, 2.0])), [0, 0, 0.5, 1, 1]
    )


def test_same_seed_same_session() -> None:
    """A seed reproduces a session exactly."""
    a = generate_session(np.random.default_rng(4), Person(), ["up", "circle_cw"])
    b = generate_session(np.random.default_rng(4), Person(), ["up", "circle_cw"])
    np.testing.assert_array_equal(a.data, b.data)
    assert a.events == b.events
    assert len(a.events) == 2


def test_at_rest_the_watch_reads_gravity_and_no_linear_acceleration() -> None:
    """Before the first gesture: |acc| ~ g, lin ~ 0, face up."""
    rec = generate_session(np.random.default_rng(1), Person(), ["up"])
    rest = rec.data[rec.t_ms < rec.events[0].start_ms - 100]
    acc = _cols(rest, "ax", "ay", "az")
    assert np.median(np.linalg.norm(acc, axis=1)) == pytest.approx(
        GRAVITY_M_S2, abs=0.1
    )
    assert np.median(acc[:, 2]) > 9.5
    assert np.abs(_cols(rest, "lx", "ly", "lz")).max() < 0.5


def _first_lobe(label: str) -> np.ndarray:
    rec = generate_session(np.random.default_rng(2), Person(), [label])
    e = rec.events[0]
    sel = (rec.t_ms >= e.start_ms) & (rec.t_ms <= e.end_ms)
    g = _cols(rec.data[sel], "gx", "gy", "gz")
    k = int(np.argmax(np.abs(g).max(axis=1) > 0.5 * np.abs(g).max()))
    lobe: np.ndarray = g[k]
    return lobe


@pytest.mark.parametrize(
    ("label", "axis", "sign"),
    [("up", 1, -1), ("down", 1, 1), ("left", 2, 1), ("right", 2, -1)],
)
def test_swipes_rotate_about_the_left_wrist_watch_axes(
    label: str, axis: int, sign: int
) -> None:
    """Hand up turns about -y (left-wrist watch), a swing left about +z."""
    lobe = _first_lobe(label)
    assert int(np.argmax(np.abs(lobe))) == axis
    assert np.sign(lobe[axis]) == sign


def test_columns_are_consistent_with_each_other() -> None:
    """roll/pitch/yaw are the quaternion's; lin = acc - gravity in that pose."""
    rec = generate_session(
        np.random.default_rng(3),
        random_person(np.random.default_rng(3)),
        ["circle_ccw"],
    )
    quat = _cols(rec.data, "qw", "qx", "qy", "qz")
    np.testing.assert_allclose(
        euler_from_quaternions(quat),
        _cols(rec.data, "roll", "pitch", "yaw"),
        atol=1e-12,
    )
    acc, lin = _cols(rec.data, "ax", "ay", "az"), _cols(rec.data, "lx", "ly", "lz")
    assert np.linalg.norm(acc - lin, axis=1) == pytest.approx(GRAVITY_M_S2, abs=1e-9)


def test_gyro_integrates_to_the_reported_orientation() -> None:
    """Integrating the rate over a swipe turns the watch as much as its pose says."""
    person = Person(
        gyro_noise_rad_s=0.0, yaw_drift_rad_s=0.0, gyro_bias_rad_s=(0.0, 0.0, 0.0)
    )
    rec = generate_session(np.random.default_rng(5), person, ["left"])
    e = rec.events[0]
    t = rec.t_ms / 1000.0
    sel = (rec.t_ms >= e.start_ms) & (rec.t_ms <= (e.start_ms + e.end_ms) / 2)
    gz = _cols(rec.data, "gz")[:, 0]
    yaw = np.unwrap(_cols(rec.data, "yaw")[:, 0])
    turned = np.trapezoid(gz[sel], t[sel])
    assert turned == pytest.approx(yaw[sel][-1] - yaw[sel][0], abs=0.05)
    assert turned > 0.3


@pytest.mark.parametrize("kind", NEGATIVE_KINDS)
def test_everyday_motion_has_no_events_and_moves(kind: str) -> None:
    """Each kind of non-gesture motion is a recording without events."""
    rec = generate_negative(
        np.random.default_rng(6), Person(), kind, 12.0, meta={"source": "x"}
    )
    assert rec.events == ()
    assert rec.meta["motion"] == kind
    assert rec.meta["source"] == "x"
    assert rec.t_ms[-1] > 11_000
    assert np.isfinite(rec.data[:, :14]).all()


def test_walking_arm_hangs() -> None:
    """While walking the forearm points down: the watch's x reads about -g."""
    rec = generate_negative(np.random.default_rng(7), Person(), "walk", 10.0)
    assert np.median(_cols(rec.data, "ax")) < -7.0


def test_gesture_set_layout_and_round_trip() -> None:
    """People x labels recordings, one per repetition if asked; CSV round trip."""
    recs = generate_gestures(
        np.random.default_rng(8), 2, 2, labels=("up", "left"), one_per_recording=True
    )
    assert len(recs) == 8
    assert {r.meta["subject"] for r in recs} == {"gen-0", "gen-1"}
    assert recs[1].meta["repetition"] == "1"
    assert recs[1].meta["name"] == "generated/gen-0/up/1"
    grouped = generate_gestures(np.random.default_rng(8), 1, 3, labels=("down",))
    assert len(grouped) == 1
    assert len(grouped[0].events) == 3
    back = parse_recording(format_recording(grouped[0]))
    np.testing.assert_allclose(back.data, grouped[0].data, equal_nan=True)
    assert back.events == grouped[0].events


def test_unknown_gestures_and_kinds_are_refused() -> None:
    """Labels and motion kinds the model lacks are usage errors."""
    rng = np.random.default_rng(0)
    with pytest.raises(UsageError):
        generate_session(rng, Person(), ["twist"])
    with pytest.raises(UsageError):
        generate_negative(rng, Person(), "dance")
    with pytest.raises(UsageError):
        generate_negative(rng, Person(), "idle", 1.0)


def test_people_differ() -> None:
    """random_person varies speed, amplitude and wrist angle within bounds."""
    rng = np.random.default_rng(9)
    people = [random_person(rng) for _ in range(30)]
    assert len({p.speed for p in people}) == 30
    assert all(math.radians(50) <= p.amplitude_rad <= math.radians(110) for p in people)
    assert all(abs(p.wrist_roll_rad) <= math.radians(100) for p in people)
    sideways = [p for p in people if abs(p.wrist_roll_rad) > math.radians(45)]
    assert 0 < len(sideways) < 15  # one person in four wears the face to the side
    assert len({p.circle_start_rad for p in people}) == 30
    assert set(GESTURE_LABELS) == {
        "up",
        "down",
        "left",
        "right",
        "circle_cw",
        "circle_ccw",
    }
