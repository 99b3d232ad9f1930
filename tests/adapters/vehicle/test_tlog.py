"""Flight logs: the .tlog record layout, rotation, pruning, and a failing disk."""

from __future__ import annotations

import logging
import struct
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from wristlinkd.adapters.vehicle.tlog import TlogWriter, default_tlog_directory

CODEC = mav.MAVLink(None, srcSystem=1, srcComponent=191)


def frame(seq: int) -> bytes:
    """Return one HEARTBEAT frame."""
    CODEC.seq = seq % 256
    data: bytes = CODEC.heartbeat_encode(18, 8, 0, 0, 4).pack(CODEC)
    return data


class Wall:
    """A wall clock a test sets."""

    def __init__(self) -> None:
        self.now = 1_700_000_000.25

    def __call__(self) -> float:
        return self.now


def test_records_are_stamp_then_frame(tmp_path: Path) -> None:
    """Each record: 8-byte big-endian microseconds since the epoch, then the frame."""
    wall = Wall()
    writer = TlogWriter(tmp_path, wall_clock=wall)
    path = writer.open()
    assert path is not None
    writer.write(frame(1))
    writer.write(frame(2), time_s=1_700_000_001.5)
    writer.close()
    data = path.read_bytes()
    n = len(frame(1))
    assert struct.unpack(">Q", data[:8])[0] == 1_700_000_000_250_000
    assert data[8 : 8 + n] == frame(1)
    assert struct.unpack(">Q", data[8 + n : 16 + n])[0] == 1_700_000_001_500_000
    assert len(data) == 2 * (8 + n)
    log = mavutil.mavlink_connection(str(path))
    got = [log.recv_match(), log.recv_match()]
    assert [m.get_type() for m in got] == ["HEARTBEAT", "HEARTBEAT"]
    assert got[1]._timestamp == pytest.approx(1_700_000_001.5)
    log.close()


def test_rotates_by_size_and_keeps_the_newest(tmp_path: Path) -> None:
    """A full file starts the next one; only keep_files files remain."""
    wall = Wall()
    writer = TlogWriter(tmp_path, max_file_bytes=1024, keep_files=2, wall_clock=wall)
    writer.open()
    for i in range(100):  # 100 x ~29 bytes: four files of up to 1 KiB
        writer.write(frame(i))
    writer.close()
    files = sorted(tmp_path.glob("wristlinkd-*.tlog"))
    assert len(files) == 2
    assert writer.stats.files_opened == 3
    assert writer.stats.files_removed == 1
    assert all(f.stat().st_size <= 1024 for f in files)
    assert writer.path == files[-1]
    assert writer.stats.records == 100


def test_a_failing_directory_is_logged_not_raised(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """No flight log is no reason to stop flying: one warning, counted."""
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("")
    writer = TlogWriter(blocker / "tlogs")
    with caplog.at_level(logging.WARNING):
        assert writer.open() is None
        writer.write(frame(1))
    assert writer.stats.errors == 1
    assert writer.stats.records == 0
    assert "flight logging stops" in caplog.text


def test_default_directory_follows_systemd_and_xdg() -> None:
    """STATE_DIRECTORY first, then XDG_STATE_HOME, then ~/.local/state."""
    assert default_tlog_directory({"STATE_DIRECTORY": "/var/lib/w:/x"}) == Path(
        "/var/lib/w/tlogs"
    )
    assert default_tlog_directory({"XDG_STATE_HOME": "/s", "HOME": "/h"}) == Path(
        "/s/wristlinkd/tlogs"
    )
    assert default_tlog_directory({"HOME": "/h"}) == Path(
        "/h/.local/state/wristlinkd/tlogs"
    )
