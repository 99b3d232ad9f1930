"""Dataset readers on files written in each dataset's layout from generated data."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.datasets.files import (
    COL,
    cols as _cols,
    grwd_arrays,
    save_npz,
    write_geotec,
)
from wristlinkd.core.errors import DatasetError
from wristlinkd.core.recording import (
    GestureEvent,
    Recording,
    format_recording,
)
from wristlinkd.core.signals import GRAVITY_M_S2
from wristlinkd.datasets.basicmotions import parse_ts, read_basicmotions
from wristlinkd.datasets.geotec import read_geotec
from wristlinkd.datasets.grwd import read_grwd
from wristlinkd.datasets.recordings import complete, read_recording
from wristlinkd.datasets.selection import parse_subjects
from wristlinkd.learning.forearm import Person, generate_negative, generate_session


@pytest.fixture(scope="module")
def grwd_file(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[Recording]]:
    """A two-subject GRWD-layout npz made from generated recordings."""
    recs = [
        generate_session(np.random.default_rng(1), Person(), ["up"]),
        generate_session(np.random.default_rng(2), Person(), ["left"]),
        generate_negative(np.random.default_rng(3), Person(), "idle", 4.0),
    ]
    arrays = grwd_arrays(recs, [3, 12, 12], [0, 2, 6])
    arrays["row_flag"][3] = 2  # corrupted angles: dropped
    first_end = len(recs[0].data)
    arrays["row_flag"][first_end - 5 : first_end] = 4  # not the main segment
    return save_npz(tmp_path_factory.mktemp("grwd") / "grwd.npz", arrays), recs


def test_grwd_round_trip_units_axes_and_labels(
    grwd_file: tuple[Path, list[Recording]],
) -> None:
    """Counts, deg/s and millidegrees come back as the generated SI watch signals."""
    path, recs = grwd_file
    out = list(read_grwd(path))
    assert [r.meta["source"] for r in out] == ["grwd", "grwd", "grwd-negative"]
    assert [r.meta["subject"] for r in out] == ["3", "12", "12"]
    assert [r.meta["person"] for r in out] == ["grwd:3", "grwd:12", "grwd:12"]
    assert out[0].events[0].label == "up"
    assert out[1].events[0].label == "left"
    assert out[2].events == ()
    assert len(out[0].data) == len(recs[0].data) - 6
    assert out[0].events[0].start_ms == out[0].t_ms[0]
    assert out[0].events[0].end_ms == out[0].t_ms[-1]
    src, got = recs[1].data, out[1].data
    np.testing.assert_allclose(
        _cols(got, "ax", "ay", "az"), _cols(src, "ax", "ay", "az"), atol=0.01
    )
    np.testing.assert_allclose(
        _cols(got, "gx", "gy", "gz"), _cols(src, "gx", "gy", "gz"), atol=0.002
    )
    # Angles are whole degrees in GRWD: roll/pitch within a degree, lin small.
    assert np.abs(
        _cols(got, "roll", "pitch") - _cols(src, "roll", "pitch")
    ).max() < np.radians(1.5)
    assert (
        np.abs(_cols(got, "lx", "ly", "lz") - _cols(src, "lx", "ly", "lz")).max() < 0.4
    )


def test_grwd_selection_by_subject_and_gesture(
    grwd_file: tuple[Path, list[Recording]],
) -> None:
    """--subjects and gesture filters pick recordings; unknown names are errors."""
    path, _ = grwd_file
    assert [r.meta["name"] for r in read_grwd(path, subjects={12})] == [
        "grwd/s12/swipe_left/0",
        "grwd/s12/twist_right/0",
    ]
    assert len(list(read_grwd(path, gestures={"swipe_up"}))) == 1
    with pytest.raises(DatasetError):
        list(read_grwd(path, gestures={"wave"}))


def test_grwd_bad_files(tmp_path: Path) -> None:
    """A missing file or an npz of another layout is a DatasetError."""
    with pytest.raises(DatasetError):
        list(read_grwd(tmp_path / "missing.npz"))
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(DatasetError, match="not a GRWD"):
        list(read_grwd(tmp_path / "other.npz"))


def test_grwd_recording_without_enough_rows_is_skipped(tmp_path: Path) -> None:
    """A recording whose rows are all flagged yields nothing."""
    rec = generate_session(np.random.default_rng(1), Person(), ["up"])
    arrays = grwd_arrays([rec], [1], [0])
    arrays["row_flag"][:] = 1
    save_npz(tmp_path / "g.npz", arrays)
    assert list(read_grwd(tmp_path / "g.npz")) == []


def test_geotec_executions_are_fused_negatives(tmp_path: Path) -> None:
    """acc + gyro only: the fused tilt follows the true one, lin near zero."""
    rec = generate_negative(np.random.default_rng(4), Person(), "idle", 6.0)
    write_geotec(tmp_path / "sw.npz", [rec, rec], [5, 16])
    out = list(read_geotec(tmp_path / "sw.npz"))
    assert [r.meta["subject"] for r in out] == ["s05", "s16"]
    assert [r.meta["person"] for r in out] == ["geotec:5", "geotec:16"]
    assert out[0].events == ()
    assert out[0].meta["source"] == "geotec"
    assert out[0].t_ms[0] == 0.0
    tilt = _cols(out[0].data, "roll", "pitch") - _cols(rec.data, "roll", "pitch")
    assert np.abs(tilt).max() < 0.05  # the AHRS tracks the generated tilt
    assert np.median(np.abs(_cols(out[0].data, "lx", "ly", "lz"))) < 0.3
    assert [
        r.meta["name"] for r in read_geotec(tmp_path / "sw.npz", subjects={16})
    ] == ["geotec/s16/0"]
    np.savez(tmp_path / "bad.npz", x=np.zeros(1))
    with pytest.raises(DatasetError):
        list(read_geotec(tmp_path / "bad.npz"))
    with pytest.raises(DatasetError):
        list(read_geotec(tmp_path / "none.npz"))


TS = """#a comment
@problemName Test
@dimensions 6
@data
{case1}:Standing
{case2}:Running
"""


def test_basicmotions_cases_become_negatives(tmp_path: Path) -> None:
    """Each .ts case is a 10 Hz negative with gravity added back."""
    still = ":".join(",".join(["0.0"] * 20) for _ in range(6))
    spin = (
        ":".join(",".join(["0.0"] * 20) for _ in range(5))
        + ":"
        + ",".join(["1.0"] * 20)
    )
    (tmp_path / "b.ts").write_text(TS.format(case1=still, case2=spin))
    out = list(read_basicmotions(tmp_path / "b.ts"))
    assert [r.meta["activity"] for r in out] == ["Standing", "Running"]
    assert {r.meta["person"] for r in out} == {"basicmotions:all"}  # one group
    assert out[0].t_ms[1] == 100.0
    np.testing.assert_allclose(_cols(out[0].data, "az"), GRAVITY_M_S2)
    yaw = np.unwrap(_cols(out[1].data, "yaw")[:, 0])
    assert yaw[-1] - yaw[0] == pytest.approx(
        1.9, abs=1e-6
    )  # 19 steps of 0.1 s at 1 rad/s


@pytest.mark.parametrize(
    "text",
    [
        "@data\n1,2,3\n",
        "@data\n1,x:label\n",
        "@data\n1,2:3:label\n",
        "@data\nnan:nan:l\n",
    ],
)
def test_bad_ts_files(tmp_path: Path, text: str) -> None:
    """Malformed cases are DatasetErrors naming the line."""
    (tmp_path / "b.ts").write_text(text)
    with pytest.raises(DatasetError):
        list(read_basicmotions(tmp_path / "b.ts"))


def test_ts_parser_and_unreadable_file(tmp_path: Path) -> None:
    """parse_ts skips the header; a missing file is a DatasetError."""
    assert len(parse_ts("@data\n1,2:3,4:x\n")) == 1
    with pytest.raises(DatasetError):
        list(read_basicmotions(tmp_path / "missing.ts"))


def _csv(tmp_path: Path, rec: Recording, drop: tuple[str, ...]) -> Path:
    data = rec.data.copy()
    for name in drop:
        data[:, COL[name]] = np.nan
    path = tmp_path / "r.csv"
    path.write_text(
        format_recording(
            Recording(meta={"subject": "me"}, data=data, events=rec.events)
        )
    )
    return path


def test_recording_files_are_completed(tmp_path: Path) -> None:
    """A file with only acc + gyro (or a quaternion) gets orientation and lin."""
    rec = generate_session(np.random.default_rng(5), Person(), ["down"])
    fused = read_recording(
        _csv(
            tmp_path,
            rec,
            ("roll", "pitch", "yaw", "lx", "ly", "lz", "qw", "qx", "qy", "qz"),
        )
    )
    assert fused.has("roll", "pitch", "yaw", "lx", "ly", "lz")
    assert fused.meta["subject"] == "me"
    assert fused.meta["person"] == "recording:me"
    assert fused.meta["source"] == "recording"
    assert fused.events == rec.events
    quat = read_recording(
        _csv(tmp_path, rec, ("roll", "pitch", "yaw", "lx", "ly", "lz"))
    )
    np.testing.assert_allclose(
        _cols(quat.data, "roll", "pitch", "yaw"),
        _cols(rec.data, "roll", "pitch", "yaw"),
        atol=1e-9,
    )
    whole = read_recording(_csv(tmp_path, rec, ()))
    np.testing.assert_allclose(whole.data, rec.data, equal_nan=True)


def test_recording_files_that_cannot_be_used(tmp_path: Path) -> None:
    """Acc alone gives tilt; no samples, missing acc, unreadable: DatasetError."""
    rec = generate_session(np.random.default_rng(5), Person(), ["down"])
    acc_only = (
        "roll",
        "pitch",
        "yaw",
        "lx",
        "ly",
        "lz",
        "qw",
        "qx",
        "qy",
        "qz",
        "gx",
        "gy",
        "gz",
    )
    tilt = read_recording(_csv(tmp_path, rec, acc_only))  # accelerometer tilt
    assert tilt.has("roll", "pitch", "lx")
    assert np.all(tilt.column("yaw") == 0.0)
    (tmp_path / "e.csv").write_text("t_ms,ax,ay,az\n")
    with pytest.raises(DatasetError, match="no samples"):
        read_recording(tmp_path / "e.csv")
    (tmp_path / "a.csv").write_text("t_ms,ax,ay,az\n0,1,,3\n")
    with pytest.raises(DatasetError, match="ax, ay, az"):
        read_recording(tmp_path / "a.csv")
    (tmp_path / "bad.csv").write_text("t_ms,ax,ay,az\n0,x,2,3\n")
    with pytest.raises(DatasetError, match=r"bad\.csv"):
        read_recording(tmp_path / "bad.csv")
    with pytest.raises(DatasetError):
        read_recording(tmp_path / "missing.csv")


def test_unsorted_times_cannot_be_fused() -> None:
    """Fusing needs increasing times."""
    rec = generate_session(np.random.default_rng(5), Person(), ["down"])
    data = rec.data.copy()
    data[:, COL["roll"]] = np.nan
    data[:, 10:14] = np.nan
    data[5, 0] = data[4, 0]
    with pytest.raises(DatasetError, match="increase"):
        complete(Recording(meta={}, data=data, events=(GestureEvent(0, 1, "up"),)))


def test_subject_selections() -> None:
    """Lists and ranges parse; nonsense is a ValueError."""
    assert parse_subjects("0-2, 9,10-11") == {0, 1, 2, 9, 10, 11}
    for bad in ("", "a", "3-1", "-2"):
        with pytest.raises(ValueError, match="subject"):
            parse_subjects(bad)


def test_layout_with_inconsistent_lengths_is_refused(
    grwd_file: tuple[Path, list[Recording]], tmp_path: Path
) -> None:
    """Offsets pointing past the rows are a DatasetError, not an IndexError."""
    path, _ = grwd_file
    with np.load(path) as npz:
        arrays = {k: npz[k] for k in npz.files}
    arrays["offsets"] = arrays["offsets"] + 10
    save_npz(tmp_path / "g.npz", arrays)
    with pytest.raises(DatasetError, match="disagree"):
        list(read_grwd(tmp_path / "g.npz"))
    geo: dict[str, np.ndarray] = {
        k: np.zeros(4, np.float32)
        for k in ("acc_x", "acc_y", "acc_z", "gyro_x", "gyro_y", "gyro_z")
    }
    geo.update(
        timestamp_ms=np.arange(4), offsets=np.array([0, 9]), subject=np.array([1])
    )
    save_npz(tmp_path / "s.npz", geo)
    with pytest.raises(DatasetError, match="disagree"):
        list(read_geotec(tmp_path / "s.npz"))
