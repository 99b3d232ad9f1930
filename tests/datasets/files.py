"""Files in each dataset's own layout, written from generated recordings.

The readers are tested on these (nothing from the real datasets is in the
repository): :func:`grwd_arrays` as the GRWD band records, :func:`write_geotec`
as the GeoTec npz, :func:`ts_case` as a UEA ``.ts`` line.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any, cast

import numpy as np

from wristlinkd.core.recording import COLUMNS, Recording
from wristlinkd.core.rotation import euler_from_matrices, matrices_from_quaternions
from wristlinkd.core.signals import GRAVITY_M_S2

COL = {c: i for i, c in enumerate(COLUMNS)}
M = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # watch = M band
NAMES = [
    "swipe_up", "swipe_down", "swipe_left", "swipe_right", "circle_clk",
    "circle_cclk", "twist_right", "p_shape", "s_shape", "v_shape",
]  # fmt: skip


def cols(data: np.ndarray, *names: str) -> np.ndarray:
    """Return the named columns of a recording's data."""
    return data[:, [COL[n] for n in names]]


def _to_grwd(rec: Recording) -> dict[str, np.ndarray]:
    """Write a generated (watch-frame) recording the way the GRWD band would."""
    acc = cols(rec.data, "ax", "ay", "az") @ M  # band = M^T watch
    gyro = cols(rec.data, "gx", "gy", "gz") @ M
    r_band = matrices_from_quaternions(cols(rec.data, "qw", "qx", "qy", "qz")) @ M
    ang = np.degrees(euler_from_matrices(r_band))
    ang[:, 2] %= 360.0
    t = np.round(rec.t_ms).astype(np.int64)
    return {
        "Ax": np.round(acc[:, 0] / GRAVITY_M_S2 * 16384).astype(np.int16),
        "Ay": np.round(acc[:, 1] / GRAVITY_M_S2 * 16384).astype(np.int16),
        "Az": np.round(acc[:, 2] / GRAVITY_M_S2 * 16384).astype(np.int16),
        "Gx": np.round(np.degrees(gyro[:, 0]) * 131).astype(np.int16),
        "Gy": np.round(np.degrees(gyro[:, 1]) * 131).astype(np.int16),
        "Gz": np.round(np.degrees(gyro[:, 2]) * 131).astype(np.int16),
        "Roll": (np.round(ang[:, 0]) * 1000).astype(np.int32),
        "Pitch": (np.round(ang[:, 1]) * 1000).astype(np.int32),
        "Yaw": (np.round(ang[:, 2]) * 1000).astype(np.int32),
        "dt": np.diff(t, prepend=t[0]).astype(np.int32),
        "t0": np.array([t[0]]),
    }


def grwd_arrays(
    recs: Sequence[Recording], subjects: Sequence[int], gesture_ids: Sequence[int]
) -> dict[str, np.ndarray]:
    """Return the arrays of a GRWD-layout npz holding ``recs`` (all rows clean)."""
    parts = [_to_grwd(r) for r in recs]
    arrays = {k: np.concatenate([p[k] for p in parts]) for k in parts[0] if k != "t0"}
    arrays["row_flag"] = np.zeros(len(arrays["Ax"]), np.uint8)
    arrays["offsets"] = np.cumsum([0] + [len(p["Ax"]) for p in parts]).astype(np.int64)
    arrays["t0"] = np.concatenate([p["t0"] - p["dt"][0] for p in parts])
    arrays["subject"] = np.array(subjects, np.int16)
    arrays["gesture_id"] = np.array(gesture_ids, np.int8)
    arrays["gesture_names"] = np.array(NAMES)
    return arrays


def save_npz(path: Path, arrays: dict[str, np.ndarray]) -> Path:
    """Write ``arrays`` as an npz; return the path."""
    np.savez(path, **cast("dict[str, Any]", arrays))
    return path


def write_geotec(
    path: Path, recs: Sequence[Recording], subjects: Sequence[int]
) -> Path:
    """Write recordings (acc + gyro only) as a GeoTec-layout npz; return the path."""
    acc = np.concatenate([cols(r.data, "ax", "ay", "az") for r in recs]).astype(
        np.float32
    )
    gyro = np.concatenate([cols(r.data, "gx", "gy", "gz") for r in recs]).astype(
        np.float32
    )
    t = np.concatenate([(1.6e12 + r.t_ms).astype(np.int64) for r in recs])
    return save_npz(
        path,
        {
            "acc_x": acc[:, 0], "acc_y": acc[:, 1], "acc_z": acc[:, 2],
            "gyro_x": gyro[:, 0], "gyro_y": gyro[:, 1], "gyro_z": gyro[:, 2],
            "timestamp_ms": t, "label": np.zeros(len(t), np.int8),
            "offsets": np.cumsum([0] + [len(r.data) for r in recs]).astype(np.int64),
            "subject": np.array(subjects, np.int16),
        },
    )  # fmt: skip


def ts_case(rec: Recording, label: str) -> str:
    """Return one UEA ``.ts`` data line: lin acc then rates, 10 Hz samples."""
    data = rec.data[:: max(1, round(len(rec.data) / 100))]
    dims = cols(data, "lx", "ly", "lz", "gx", "gy", "gz").T
    return ":".join(",".join(f"{v:.4f}" for v in d) for d in dims) + f":{label}"


def write_ts(path: Path, lines: Sequence[str]) -> Path:
    """Write a UEA ``.ts`` file of data lines; return the path."""
    path.write_text("@problemName T\n@dimensions 6\n@data\n" + "\n".join(lines) + "\n")
    return path
