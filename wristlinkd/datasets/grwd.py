"""GRWD (Gyronics forearm band, MPU-6050) npz -> recordings in SI, watch frame.

What the reader assumes (GRWD documents none of its units or axes; the
notes that come with the data set say what was observed), checked against the data:

* **Rows kept**: ``row_flag`` bits 1 (off the main timestamp run), 2
  (non-whole-degree angles: corrupted line) and 8 (all-zero init row) are
  dropped, and only the recording's main gap-free segment (bit 4 clear) is
  kept. Timestamps are ``t0 + cumsum(dt)`` in milliseconds.
* **Units**: acceleration in raw counts at 16384 counts/g (the MPU-6050's
  +-2 g range; at rest |a| is about 16,000-16,800 counts for every subject),
  gyroscope at 131 counts per deg/s (+-250 deg/s), both converted to SI;
  angles in millidegrees, converted to radians. The gyroscope's bias (a few
  deg/s, uncalibrated) is left in: correlation is shift-invariant.
* **Angles**: GRWD's roll, pitch, yaw are intrinsic Z-Y-X Euler angles of
  the band (at rest the accelerometer matches
  ``g (-sin p, sin r cos p, cos r cos p)``; yaw grows with +Gz).
* **Axes**: the band's y axis runs along the forearm towards the hand
  (twist_right is dominated by Gy, and the accelerometer's y grows as the
  hand rises in swipe_up), x across the forearm, z out of the band. We read
  it as a **left-wrist watch**: watch ``(x, y, z) = (y_band, -x_band,
  z_band)`` for acceleration and rate, and the orientation rotated to match
  (``R_watch = R_band M^T``). With that, an Up swipe starts with a negative
  watch gy, as a left-wrist watch's does. Subjects who wore the band
  differently keep their own sign conventions; nothing corrects them.
* **Linear acceleration** is the acceleration minus the gravity reaction as
  the (converted) GRWD angles place it.

Labels: swipe_up/down/left/right -> ``up``/``down``/``left``/``right``,
circle_clk / circle_cclk -> ``circle_cw`` / ``circle_ccw``; each becomes
one event spanning its recording's main segment (the gesture is somewhere
inside, with idle time around it). twist_right, p_shape, s_shape and v_shape
have no event: negatives with ``source = "grwd-negative"``. Every recording's
person id is ``grwd:<subject>``, gestures and negatives alike.
"""

from __future__ import annotations

from collections.abc import Collection, Iterator
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from wristlinkd.core.errors import DatasetError
from wristlinkd.core.recording import COLUMNS, GestureEvent, Recording
from wristlinkd.core.rotation import (
    euler_from_matrices,
    gravity_in_watch,
    matrices_from_euler,
    quaternions_from_matrices,
)
from wristlinkd.core.signals import GRAVITY_M_S2

__all__ = ["GESTURE_LABELS", "NEGATIVE_GESTURES", "read_grwd"]

#: GRWD gesture name -> wristlinkd label (None: a negative).
GESTURE_LABELS: dict[str, str | None] = {
    "swipe_up": "up",
    "swipe_down": "down",
    "swipe_left": "left",
    "swipe_right": "right",
    "circle_clk": "circle_cw",
    "circle_cclk": "circle_ccw",
    "twist_right": None,
    "p_shape": None,
    "s_shape": None,
    "v_shape": None,
}
NEGATIVE_GESTURES = tuple(k for k, v in GESTURE_LABELS.items() if v is None)
_DROP = 1 | 2 | 8
_NOT_MAIN = 4
_ACC_COUNTS_PER_G = 16384.0
_GYRO_COUNTS_PER_DEG_S = 131.0
# watch = M @ band
_M = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
_KEYS = ("Ax", "Ay", "Az", "Gx", "Gy", "Gz", "Roll", "Pitch", "Yaw", "dt", "row_flag")


def _load(path: Path) -> dict[str, NDArray[np.generic]]:
    try:
        with np.load(path, allow_pickle=False) as npz:
            needed = (*_KEYS, "offsets", "t0", "subject", "gesture_id", "gesture_names")
            missing = [k for k in needed if k not in npz.files]
            if missing:
                raise DatasetError(f"{path}: not a GRWD npz (missing {missing})")
            return {k: npz[k] for k in needed}
    except (OSError, ValueError) as e:
        raise DatasetError(f"{path}: cannot read ({e})") from None


def _convert(
    d: dict[str, NDArray[np.generic]], i: int
) -> tuple[NDArray[np.float64], int] | None:
    off = d["offsets"]
    a, b = int(off[i]), int(off[i + 1])
    flags = np.asarray(d["row_flag"][a:b], dtype=np.int64)
    t = int(d["t0"][i]) + np.cumsum(d["dt"][a:b].astype(np.int64))
    keep = (flags & (_DROP | _NOT_MAIN)) == 0
    if keep.sum() < 2:
        return None
    t_ms = t[keep].astype(np.float64)

    def col(name: str) -> NDArray[np.float64]:
        return np.asarray(d[name][a:b][keep], dtype=np.float64)

    acc_band = np.stack([col("Ax"), col("Ay"), col("Az")], axis=1)
    gyro_band = np.stack([col("Gx"), col("Gy"), col("Gz")], axis=1)
    acc = (acc_band @ _M.T) * (GRAVITY_M_S2 / _ACC_COUNTS_PER_G)
    gyro = np.radians((gyro_band @ _M.T) / _GYRO_COUNTS_PER_DEG_S)
    roll, pitch, yaw = (np.radians(col(n) / 1000.0) for n in ("Roll", "Pitch", "Yaw"))
    r_watch = matrices_from_euler(roll, pitch, yaw) @ _M.T
    lin = acc - gravity_in_watch(r_watch)
    rows = np.full((len(t_ms), len(COLUMNS)), np.nan)
    rows[:, 0] = t_ms
    rows[:, 1:4] = acc
    rows[:, 4:7] = gyro
    rows[:, 7:10] = lin
    rows[:, 10:14] = quaternions_from_matrices(r_watch)
    rows[:, 17:20] = euler_from_matrices(r_watch)
    order = np.argsort(rows[:, 0], kind="stable")
    return rows[order], int(keep.sum())


def read_grwd(
    path: str | Path,
    subjects: Collection[int] | None = None,
    gestures: Collection[str] | None = None,
) -> Iterator[Recording]:
    """Yield GRWD recordings, converted (see the module docstring).

    Args:
        path: the npz file (any npz in the GRWD layout).
        subjects: subject ids to read (default all).
        gestures: GRWD gesture names to read (default all ten).

    Raises:
        DatasetError: if the file is unreadable or not in the GRWD layout.
    """
    p = Path(path)
    d = _load(p)
    lengths = {len(d[k]) for k in _KEYS}
    off = d["offsets"]
    n_rec = len(d["t0"])
    if (
        len(lengths) != 1
        or len(off) != n_rec + 1
        or len(d["subject"]) != n_rec
        or len(d["gesture_id"]) != n_rec
        or off[-1] > min(lengths)
    ):
        raise DatasetError(f"{p}: array lengths and offsets disagree")
    names = [str(n) for n in d["gesture_names"]]
    unknown = set(gestures or ()) - set(GESTURE_LABELS)
    if unknown:
        raise DatasetError(f"unknown GRWD gestures {sorted(unknown)}")
    counter: dict[tuple[int, int], int] = {}
    for i in range(len(d["t0"])):
        subject = int(d["subject"][i])
        gid = int(d["gesture_id"][i])
        k = counter.get((subject, gid), 0)
        counter[(subject, gid)] = k + 1
        name = names[gid] if 0 <= gid < len(names) else f"gesture_{gid}"
        if subjects is not None and subject not in subjects:
            continue
        if gestures is not None and name not in gestures:
            continue
        converted = _convert(d, i)
        if converted is None:
            continue
        rows, _ = converted
        label = GESTURE_LABELS.get(name)
        events = (
            (GestureEvent(float(rows[0, 0]), float(rows[-1, 0]), label),)
            if label is not None
            else ()
        )
        yield Recording(
            meta={
                "name": f"grwd/s{subject}/{name}/{k}",
                "source": "grwd" if label is not None else "grwd-negative",
                "subject": str(subject),
                "person": f"grwd:{subject}",
                "device": "GRWD forearm band (MPU-6050), read as a left-wrist watch",
                "repetition": str(k),
                "gesture": name,
            },
            data=rows,
            events=events,
        )
