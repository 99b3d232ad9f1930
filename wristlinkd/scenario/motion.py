"""A watch's continuous motion for scripted pilots: still, gestures, tilts.

Gestures come from the project's forearm model (:mod:`wristlinkd.learning.forearm`,
generated data only); still periods and teleoperation tilts are synthesised
here around the same person's rest pose, so the stream is continuous: the
watch never jumps between segments. All randomness comes from the generator
passed in; a seed reproduces the whole stream.

Orientation follows :mod:`wristlinkd.core.signals`: a tilt changes the
watch's Z-Y-X Euler angles by exactly the asked ``(roll, pitch, yaw)``
deltas (minimum-jerk there and back), so the daemon's control law sees
what the script means.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from wristlinkd.core.rotation import (
    gravity_in_watch,
    matrices_from_euler,
    quaternions_from_matrices,
)
from wristlinkd.core.signals import ImuSample
from wristlinkd.learning.forearm import (
    GESTURE_LABELS,
    Person,
    generate_session,
    min_jerk,
    random_person,
)
from wristlinkd.learning.methods import TrainingData, train_model

__all__ = ["WatchMotion", "personal_model"]

Array = NDArray[np.float64]


class WatchMotion:
    """Produce a continuous stream of watch samples, segment by segment.

    Args:
        rng: all randomness (noise, the person, the gestures).
        person: who wears the watch; drawn from ``rng`` when not given.
        rate_hz: the watch's sample rate.
    """

    def __init__(
        self,
        rng: np.random.Generator,
        person: Person | None = None,
        rate_hz: float = 50.0,
    ) -> None:
        self.rng = rng
        self.rate_hz = rate_hz
        self.person = person or random_person(rng, rate_hz)
        p = self.person
        self.rest = (p.wrist_roll_rad, -p.elevation_rad, p.heading_rad)
        self.t_ms = 0.0

    def _times(self, duration_s: float) -> Array:
        n = max(1, round(duration_s * self.rate_hz))
        return np.arange(1, n + 1, dtype=np.float64) / self.rate_hz

    def _emit(self, euler: Array, dt_s: float) -> list[ImuSample]:
        """Turn ``(n, 3)`` Euler angles sampled every ``dt_s`` into samples."""
        r = matrices_from_euler(euler[:, 0], euler[:, 1], euler[:, 2])
        q = quaternions_from_matrices(r)
        acc = gravity_in_watch(r)
        # Body rates from consecutive orientations: R_k^T R_k+1 ~ I + [w]x dt.
        prev = np.concatenate([r[:1], r[:-1]])
        delta = np.einsum("nji,njk->nik", prev, r)
        gyro = np.stack(
            [
                delta[:, 2, 1] - delta[:, 1, 2],
                delta[:, 0, 2] - delta[:, 2, 0],
                delta[:, 1, 0] - delta[:, 0, 1],
            ],
            axis=1,
        ) / (2.0 * dt_s)
        p = self.person
        acc = acc + self.rng.normal(0.0, p.acc_noise_m_s2, acc.shape)
        gyro = gyro + self.rng.normal(0.0, p.gyro_noise_rad_s, gyro.shape)
        out = []
        for i in range(len(euler)):
            self.t_ms += dt_s * 1000.0
            lin = acc[i] - gravity_in_watch(r[i : i + 1])[0]
            out.append(
                ImuSample(
                    watch_time_ms=round(self.t_ms, 3),
                    acc_m_s2=(float(acc[i, 0]), float(acc[i, 1]), float(acc[i, 2])),
                    gyro_rad_s=(
                        float(gyro[i, 0]),
                        float(gyro[i, 1]),
                        float(gyro[i, 2]),
                    ),
                    lin_m_s2=(float(lin[0]), float(lin[1]), float(lin[2])),
                    quat_wxyz=(
                        float(q[i, 0]),
                        float(q[i, 1]),
                        float(q[i, 2]),
                        float(q[i, 3]),
                    ),
                )
            )
        return out

    def still(self, duration_s: float) -> list[ImuSample]:
        """Hold the rest pose (with sensor noise and a faint tremor)."""
        t = self._times(duration_s)
        tremor = 0.002 * np.sin(2 * math.pi * 9.0 * t)
        euler = np.tile(np.array(self.rest), (len(t), 1))
        euler[:, 1] += tremor
        return self._emit(euler, 1.0 / self.rate_hz)

    def hold(
        self,
        duration_s: float,
        roll_rad: float = 0.0,
        pitch_rad: float = 0.0,
        yaw_rad: float = 0.0,
    ) -> list[ImuSample]:
        """Keep the forearm tilted by these deltas (after ``tilt(back=False)``)."""
        t = self._times(duration_s)
        tremor = 0.002 * np.sin(2 * math.pi * 9.0 * t)
        pose = np.array(self.rest) + np.array((roll_rad, pitch_rad, yaw_rad))
        euler = np.tile(pose, (len(t), 1))
        euler[:, 1] += tremor
        return self._emit(euler, 1.0 / self.rate_hz)

    def tilt(
        self,
        roll_rad: float = 0.0,
        pitch_rad: float = 0.0,
        yaw_rad: float = 0.0,
        ramp_s: float = 0.8,
        hold_s: float = 2.0,
        back: bool = True,
    ) -> list[ImuSample]:
        """Tilt by the given Euler deltas, hold, and (by default) come back."""
        d = np.array((roll_rad, pitch_rad, yaw_rad))
        rest = np.array(self.rest)
        ramp = self._times(ramp_s)
        s = min_jerk(ramp / ramp_s)[:, None]
        parts: list[Array] = [
            rest + s * d,
            np.tile(rest + d, (len(self._times(hold_s)), 1)),
        ]
        if back:
            parts.append(rest + (1.0 - s) * d)
        return self._emit(np.concatenate(parts), 1.0 / self.rate_hz)

    def untilt(
        self,
        roll_rad: float = 0.0,
        pitch_rad: float = 0.0,
        yaw_rad: float = 0.0,
        ramp_s: float = 0.8,
    ) -> list[ImuSample]:
        """Come back to rest from these Euler deltas (ends ``tilt(back=False)``)."""
        d = np.array((roll_rad, pitch_rad, yaw_rad))
        s = min_jerk(self._times(ramp_s) / ramp_s)[:, None]
        return self._emit(np.array(self.rest) + (1.0 - s) * d, 1.0 / self.rate_hz)

    def gesture(self, label: str, idle_s: float = 0.3) -> list[ImuSample]:
        """Perform one gesture of the forearm model, retimed to follow on."""
        rec = generate_session(self.rng, self.person, [label], idle_s=(idle_s, idle_s))
        t0 = self.t_ms + 1000.0 / self.rate_hz
        out = []
        for sample in rec.samples():
            out.append(
                ImuSample(
                    watch_time_ms=round(t0 + sample.watch_time_ms, 3),
                    acc_m_s2=sample.acc_m_s2,
                    gyro_rad_s=sample.gyro_rad_s,
                    lin_m_s2=sample.lin_m_s2,
                    quat_wxyz=sample.quat_wxyz,
                )
            )
        if out:
            self.t_ms = out[-1].watch_time_ms
        return out

    def sequence(self, labels: Sequence[str], gap_s: float = 1.5) -> list[ImuSample]:
        """Perform several gestures with still gaps between them."""
        out: list[ImuSample] = []
        for label in labels:
            out += self.gesture(label)
            out += self.still(gap_s)
        return out


def personal_model(person: Person, seed: int = 1, sessions: int = 4) -> bytes:
    """Return correlation templates trained on ``person``'s own repetitions.

    This is what ``wristlinkd record`` then ``wristlinkd train`` give a real
    user (the README's way to the best accuracy), done with the forearm model
    for a scripted pilot: each session performs every gesture three times.
    Returns the model file's bytes.
    """
    rng = np.random.default_rng(seed)
    recordings = [
        generate_session(rng, person, list(GESTURE_LABELS) * 3) for _ in range(sessions)
    ]
    trained = train_model(
        "correlation",
        TrainingData(recordings),
        np.random.default_rng(seed + 1),
        {"n": 70, "theta": 0.7},
    )
    return trained.model
