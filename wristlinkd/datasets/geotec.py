"""GeoTec smartwatch HAR npz (everyday motion) -> negative recordings.

Matey-Sanz, Casteleyn and Granell (2023), "Dataset of inertial measurements
of smartphones and smartwatches for human activity recognition", Data in
Brief 109809 (CC BY 4.0). 23 subjects sitting, standing up, walking,
turning and sitting down, about 100 Hz.

Assumptions: acceleration in m/s2 with gravity, angular rate in rad/s, in
the Android device frame (the watch frame of :mod:`wristlinkd.core.signals`);
timestamps in ms. The watch sent no orientation, so it is fused here the way
the daemon fuses a watch without a quaternion (:mod:`._fusion`). Every
execution is one recording with no events (``source = "geotec"``, person
``geotec:<subject number>``).
"""

from __future__ import annotations

from collections.abc import Collection, Iterator
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from wristlinkd.core.errors import DatasetError
from wristlinkd.core.recording import Recording
from wristlinkd.datasets._fusion import recording_from_imu

__all__ = ["read_geotec"]

_KEYS = ("acc_x", "acc_y", "acc_z", "gyro_x", "gyro_y", "gyro_z", "timestamp_ms")


def read_geotec(
    path: str | Path, subjects: Collection[int] | None = None
) -> Iterator[Recording]:
    """Yield one negative recording per execution.

    Args:
        path: ``sw_har_watch.npz`` (or any npz in its layout).
        subjects: subject numbers to read (5 means s05; default all).

    Raises:
        DatasetError: if the file is unreadable or not in that layout.
    """
    p = Path(path)
    try:
        with np.load(p, allow_pickle=False) as npz:
            missing = [k for k in (*_KEYS, "offsets", "subject") if k not in npz.files]
            if missing:
                raise DatasetError(f"{p}: not a GeoTec npz (missing {missing})")
            d: dict[str, NDArray[np.generic]] = {
                k: npz[k] for k in (*_KEYS, "offsets", "subject")
            }
    except (OSError, ValueError) as e:
        raise DatasetError(f"{p}: cannot read ({e})") from None
    off = d["offsets"]
    lengths = {len(d[k]) for k in _KEYS}
    if len(lengths) != 1 or len(off) != len(d["subject"]) + 1 or off[-1] > min(lengths):
        raise DatasetError(f"{p}: array lengths and offsets disagree")
    seen: dict[int, int] = {}
    for i in range(len(d["subject"])):
        subject = int(d["subject"][i])
        k = seen.get(subject, 0)
        seen[subject] = k + 1
        if subjects is not None and subject not in subjects:
            continue
        a, b = int(off[i]), int(off[i + 1])
        t = np.asarray(d["timestamp_ms"][a:b], dtype=np.float64)
        acc = np.stack([d[f"acc_{c}"][a:b] for c in "xyz"], axis=1).astype(np.float64)
        gyro = np.stack([d[f"gyro_{c}"][a:b] for c in "xyz"], axis=1).astype(np.float64)
        if len(t) < 2:
            continue
        yield recording_from_imu(
            t - t[0],
            acc,
            gyro,
            {
                "name": f"geotec/s{subject:02d}/{k}",
                "source": "geotec",
                "subject": f"s{subject:02d}",
                "person": f"geotec:{subject}",
                "device": "smartwatch (GeoTec HAR dataset)",
            },
        )
