"""A tiny generated forearm for the spotter tests (no recorded data).

A left-wrist watch on a forearm of length ``radius_m`` pivoting at the
elbow; at rest the forearm points forward, level (watch x forward, y left,
z up). A gesture is an out-and-back minimum-jerk swing: ``up``/``down``
raise/lower the hand, ``left``/``right`` swing it about the vertical. The
sensors are the exact kinematics plus noise: ``gyro`` the body rate,
``acc`` the wrist's acceleration plus the gravity reaction in the watch
frame, ``lin`` the same without gravity.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from wristlinkd.core.recording import COLUMNS, GestureEvent, Recording
from wristlinkd.core.signals import GRAVITY_M_S2, Euler, SignalFrame

F64 = NDArray[np.float64]
LABELS = ("down", "left", "right", "up")
_H = 1e-3


def _min_jerk(u: F64) -> F64:
    u = np.clip(u, 0.0, 1.0)
    out: F64 = 10 * u**3 - 15 * u**4 + 6 * u**5
    return out


def _rot_y(a: F64) -> F64:
    c, s = np.cos(a), np.sin(a)
    r = np.zeros((len(a), 3, 3))
    r[:, 0, 0], r[:, 0, 2], r[:, 1, 1], r[:, 2, 0], r[:, 2, 2] = c, s, 1, -s, c
    return r


def _rot_z(a: F64) -> F64:
    c, s = np.cos(a), np.sin(a)
    r = np.zeros((len(a), 3, 3))
    r[:, 0, 0], r[:, 0, 1], r[:, 1, 0], r[:, 1, 1], r[:, 2, 2] = c, -s, s, c, 1
    return r


def _pose(t: F64, events: list[tuple[float, float, str, float]]) -> tuple[F64, F64]:
    """Return (yaw, lift) of the forearm at times t (s)."""
    yaw = np.zeros_like(t)
    lift = np.zeros_like(t)
    for start, dur, label, amp in events:
        u = (t - start) / dur
        # out in the first half, back in the second
        s = np.where(u < 0.5, _min_jerk(2 * u), 1.0 - _min_jerk(2 * u - 1.0))
        s = np.where((u < 0) | (u > 1), 0.0, s)
        sign = 1.0 if label in ("up", "left") else -1.0
        if label in ("up", "down"):
            lift += sign * amp * s
        else:
            yaw += sign * amp * s
    return yaw, lift


def _orientation(t: F64, events: list[tuple[float, float, str, float]]) -> F64:
    yaw, lift = _pose(t, events)
    return _rot_z(yaw) @ _rot_y(-lift)


def session(
    rng: np.random.Generator,
    labels: list[str],
    rate_hz: float = 50.0,
    gap_s: float = 1.5,
    noise: float = 1.0,
) -> Recording:
    """Return a recording of ``labels`` performed one after another.

    Durations (1.0-1.6 s), amplitudes (35-60 deg) and the pause between
    gestures vary with ``rng``; timestamps jitter around ``rate_hz``.
    """
    events: list[tuple[float, float, str, float]] = []
    t = gap_s * rng.uniform(0.6, 1.0)
    for label in labels:
        dur = float(rng.uniform(1.0, 1.6))
        events.append((t, dur, label, math.radians(float(rng.uniform(35, 60)))))
        t += dur + gap_s * float(rng.uniform(0.8, 1.2))
    n = int(t * rate_hz)
    ts = np.arange(n) / rate_hz + rng.uniform(-0.2, 0.2, n) / rate_hz
    ts = np.sort(ts)
    radius_m = 0.3
    r = _orientation(ts, events)
    r_p, r_m = _orientation(ts + _H, events), _orientation(ts - _H, events)
    rdot = (r_p - r_m) / (2 * _H)
    w = np.einsum("nji,njk->nik", r, rdot)  # R^T dR/dt, skew
    gyro = np.stack([w[:, 2, 1], w[:, 0, 2], w[:, 1, 0]], axis=1)
    x_hand = np.array([1.0, 0.0, 0.0])
    p = radius_m * (r @ x_hand)
    pp = radius_m * (r_p @ x_hand)
    pm = radius_m * (r_m @ x_hand)
    acc_earth = (pp - 2 * p + pm) / (_H * _H)
    up_earth = np.array([0.0, 0.0, GRAVITY_M_S2])
    lin = np.einsum("nji,nj->ni", r, acc_earth)
    grav = np.einsum("nji,j->ni", r, up_earth)
    lin += rng.normal(0.0, 0.05 * noise, lin.shape)
    gyro += rng.normal(0.0, 0.01 * noise, gyro.shape)
    acc = lin + grav
    data = np.full((n, len(COLUMNS)), np.nan)
    data[:, 0] = ts * 1000.0
    data[:, 1:4] = acc
    data[:, 4:7] = gyro
    data[:, 7:10] = lin
    data[:, 17:20] = 0.0
    evs = tuple(
        GestureEvent(1000.0 * (s - 0.3), 1000.0 * (s + d + 0.3), label)
        for s, d, label, _ in events
    )
    return Recording({"subject": "generated"}, data, evs)


def idle(rng: np.random.Generator, seconds: float, rate_hz: float = 50.0) -> Recording:
    """Return a recording of a still arm: sensor noise and a slow sway."""
    rec = session(rng, [], rate_hz=rate_hz, gap_s=seconds)
    d = rec.data.copy()
    n = len(d)
    sway = 0.05 * np.sin(np.arange(n) / rate_hz * 2 * math.pi * 0.3)
    d[:, 4] += sway
    return Recording({"subject": "generated"}, d, ())


def frames(rec: Recording) -> list[SignalFrame]:
    """Return the recording's rows as signal frames."""
    d = rec.data
    return [
        SignalFrame(
            watch_time_ms=float(row[0]),
            orientation=Euler(0.0, 0.0, 0.0),
            acc_m_s2=(float(row[1]), float(row[2]), float(row[3])),
            lin_m_s2=(float(row[7]), float(row[8]), float(row[9])),
            gyro_rad_s=(float(row[4]), float(row[5]), float(row[6])),
        )
        for row in d
    ]
