"""UEA BasicMotions (.ts) -> negative recordings (coarse, 10 Hz).

Four students standing, walking, running and playing badminton with a
smartwatch; 6 channels, 100 samples at 10 Hz per case (Bagnall et al., the
UEA multivariate time series classification archive, 2018).

Assumptions (the file states none): channels 1-3 are acceleration in m/s2
with gravity already removed (no channel carries a 1 g offset), channels
4-6 angular rate in rad/s, in the watch frame. Orientation is the gyroscope
integrated from a face-up start, and the raw acceleration is rebuilt as the
given (linear) acceleration plus the gravity reaction in that orientation.
Every case is one recording with no events (``source = "basicmotions"``).
The files carry no subject ids (four students, unnamed; it is not stated
whether the TRAIN / TEST split separates them), so no case can be told
apart by person: the whole source, both files, is one person-group
(``person = "basicmotions:all"``) and cross-validation never splits it
between training and test.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from wristlinkd.core.errors import DatasetError
from wristlinkd.core.recording import COLUMNS, Recording
from wristlinkd.core.rotation import (
    euler_from_quaternions,
    gravity_in_watch,
    matrices_from_quaternions,
)

__all__ = ["parse_ts", "read_basicmotions"]

_RATE_HZ = 10.0
#: The one person-group of the whole source (module docstring).
PERSON = "basicmotions:all"


def parse_ts(text: str) -> list[tuple[NDArray[np.float64], str]]:
    """Parse a UEA ``.ts`` file: ``(dims, length)`` arrays and class labels.

    Raises:
        DatasetError: naming the line that is not a data case.
    """
    cases: list[tuple[NDArray[np.float64], str]] = []
    in_data = False
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        if line.lower().startswith("@data"):
            in_data = True
            continue
        if line.startswith("@") or not in_data:
            continue
        parts = line.split(":")
        if len(parts) < 2:
            raise DatasetError(f"line {lineno}: expected dimensions and a label")
        try:
            dims = [[float(v) for v in p.split(",")] for p in parts[:-1]]
            arr = np.array(dims, dtype=np.float64)
        except ValueError:
            raise DatasetError(f"line {lineno}: not numbers of equal length") from None
        if arr.ndim != 2 or not np.isfinite(arr).all():
            raise DatasetError(
                f"line {lineno}: dimensions must be finite, equal length"
            )
        cases.append((arr, parts[-1].strip()))
    return cases


def _integrate(gyro_rad_s: NDArray[np.float64], dt_s: float) -> NDArray[np.float64]:
    """Return quaternions from integrating body rates from the identity."""
    q = np.zeros((len(gyro_rad_s), 4))
    cur = np.array([1.0, 0.0, 0.0, 0.0])
    for i, w in enumerate(gyro_rad_s):
        q[i] = cur
        angle = float(np.linalg.norm(w)) * dt_s
        if angle > 0.0:
            axis = w / np.linalg.norm(w)
            h = 0.5 * angle
            dq = np.array([np.cos(h), *(np.sin(h) * axis)])
            a0, a1, a2, a3 = cur
            b0, b1, b2, b3 = dq
            cur = np.array(
                [
                    a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
                    a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
                    a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
                    a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0,
                ]
            )
            cur /= np.linalg.norm(cur)
    return q


def read_basicmotions(path: str | Path) -> Iterator[Recording]:
    """Yield one negative recording per case of a BasicMotions ``.ts`` file.

    Raises:
        DatasetError: if the file is unreadable or a case is not 6 x n.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise DatasetError(f"{p}: cannot read ({e.strerror})") from None
    for k, (arr, label) in enumerate(parse_ts(text)):
        if arr.shape[0] != 6:
            raise DatasetError(f"{p}: case {k} has {arr.shape[0]} dimensions, not 6")
        n = arr.shape[1]
        lin = arr[:3].T
        gyro = arr[3:].T
        quat = _integrate(gyro, 1.0 / _RATE_HZ)
        rows = np.full((n, len(COLUMNS)), np.nan)
        rows[:, 0] = np.arange(n) * (1000.0 / _RATE_HZ)
        rows[:, 1:4] = lin + gravity_in_watch(matrices_from_quaternions(quat))
        rows[:, 4:7] = gyro
        rows[:, 7:10] = lin
        rows[:, 10:14] = quat
        rows[:, 17:20] = euler_from_quaternions(quat)
        yield Recording(
            meta={
                "name": f"basicmotions/{p.stem}/{k}/{label}",
                "source": "basicmotions",
                "subject": "",
                "person": PERSON,
                "activity": label,
                "device": "smartwatch (UEA BasicMotions), 10 Hz",
            },
            data=rows,
            events=(),
        )
