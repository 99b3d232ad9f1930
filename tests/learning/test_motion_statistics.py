"""Summary statistics of arm motion, on generated motion whose truth is known."""

from __future__ import annotations

import math

import numpy as np

from wristlinkd.core.recording import GestureEvent, Recording
from wristlinkd.learning.forearm import Person, generate_negative, generate_session
from wristlinkd.learning.motion_statistics import motion_statistics


def test_gestures_are_measured_on_the_spotters_axes() -> None:
    """Up swings about the aligned y axis, left about z; a level arm; sane sizes."""
    rng = np.random.default_rng(2)
    person = Person(amplitude_rad=math.radians(60), swipe_s=1.2)
    up = generate_session(rng, person, ["up"] * 4, meta={"source": "generated"})
    left = generate_session(rng, person, ["left"] * 4, meta={"source": "generated"})
    idle = generate_negative(rng, person, "idle", 3.0)
    still = Recording(idle.meta, idle.data, (GestureEvent(0.0, 1000.0, "up"),))
    doc = motion_statistics([up, left, still])  # no motion in `still`: not counted
    g = doc["gestures"]
    assert isinstance(g, dict)
    assert g["up"]["count"] == g["left"]["count"] == 4
    assert g["up"]["share_y"][1] > 0.8
    assert g["left"]["share_z"][1] > 0.8
    assert abs(g["up"]["posture"][1]) < 0.2
    # out and back by 60 degrees: about 2.1 rad swept, in about a second
    assert 1.5 < g["up"]["angle_rad"][1] < 2.6
    assert 0.6 < g["up"]["duration_s"][1] < 1.3
    assert all(q[0] <= q[1] <= q[2] for k, q in g["up"].items() if k != "count")


def test_other_motion_and_recordings_without_gyro() -> None:
    """Idling barely moves, sport moves; a recording without gyro is skipped."""
    rng = np.random.default_rng(3)
    idle = generate_negative(rng, Person(), "idle", 20.0, meta={"source": "a"})
    walk = generate_negative(rng, Person(), "sport", 20.0, meta={"source": "b"})
    data = walk.data.copy()
    data[:, 4:7] = np.nan
    no_gyro = Recording({"source": "c"}, data, ())
    doc = motion_statistics([idle, walk, no_gyro])
    other = doc["other_motion"]
    assert isinstance(other, dict)
    assert other["a"]["moving_share"] < 0.15 < other["b"]["moving_share"]
    assert other["b"]["bouts_per_min"] > 5
    assert 0.3 < other["a"]["minutes"] < 0.34
    assert doc["skipped_without_gyro"] == 1
    assert "c" not in other
    still = motion_statistics(
        [
            generate_negative(
                rng, Person(tremor_rad=0.0), "idle", 2.0, meta={"source": "s"}
            )
        ]
    )
    assert "bout_duration_s" not in still["other_motion"]["s"]  # type: ignore[index]
