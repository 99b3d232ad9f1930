"""Recording files (the CSV format of :mod:`wristlinkd.core.recording`) from disk.

A file without fused orientation or linear acceleration (a watch that sent
only acc + gyro) is fused on reading: the watch's own quaternion when the
file has one, else the daemon's fusion (:mod:`._fusion`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from wristlinkd.core.errors import DatasetError
from wristlinkd.core.recording import Recording, parse_recording
from wristlinkd.core.rotation import (
    euler_from_quaternions,
    gravity_in_watch,
    matrices_from_quaternions,
)
from wristlinkd.datasets._fusion import recording_from_imu

__all__ = ["complete", "read_recording"]


def complete(rec: Recording) -> Recording:
    """Return the recording with roll/pitch/yaw and lx/ly/lz filled in.

    The watch's quaternion gives the orientation when the file has one;
    otherwise the daemon's fusion runs over acc + gyro (or acc alone: tilt
    only). A ``lin`` the file has is kept.

    Raises:
        DatasetError: if its times do not increase (fusion needs a step).
    """
    if rec.has("roll", "pitch", "yaw", "lx", "ly", "lz"):
        return rec
    data = rec.data.copy()
    if rec.has("qw", "qx", "qy", "qz"):
        quat = data[:, 10:14]
        euler = euler_from_quaternions(quat)
        lin = data[:, 1:4] - gravity_in_watch(matrices_from_quaternions(quat))
    else:
        gyro = data[:, 4:7] if rec.has("gx", "gy", "gz") else None
        fused = recording_from_imu(data[:, 0], data[:, 1:4], gyro, {})
        if len(fused.data) != len(data):
            raise DatasetError("recording times must increase to be fused")
        euler, lin = fused.data[:, 17:20], fused.data[:, 7:10]
    if not rec.has("lx", "ly", "lz"):
        data[:, 7:10] = lin
    if not rec.has("roll", "pitch", "yaw"):
        data[:, 17:20] = euler
    return Recording(meta=rec.meta, data=data, events=rec.events)


def read_recording(path: str | Path) -> Recording:
    """Read, parse and complete one recording file.

    ``meta`` gains ``name`` (the file name) and ``source`` (``recording``)
    unless the file sets them; ``subject`` defaults to the file's ``subject``
    metadata or its stem, and ``person`` (who, for cross-validation) to
    ``recording:<subject>``: files of the same subject are one person, and
    no id can collide with a dataset's.

    Raises:
        DatasetError: unreadable, malformed, or impossible to fuse.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise DatasetError(f"{p}: cannot read ({e})") from None
    try:
        rec = parse_recording(text)
    except DatasetError as e:
        raise DatasetError(f"{p}: {e}") from None
    meta = {"name": p.name, "source": "recording", "subject": p.stem, **rec.meta}
    meta.setdefault("person", f"recording:{meta['subject']}")
    rec = Recording(meta=meta, data=rec.data, events=rec.events)
    if len(rec.data) == 0:
        raise DatasetError(f"{p}: no samples")
    if not np.all(np.isfinite(rec.data[:, 1:4])):
        raise DatasetError(f"{p}: every row needs ax, ay, az")
    return complete(rec)
