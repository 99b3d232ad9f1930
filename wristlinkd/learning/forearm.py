"""A kinematic forearm model: generated watch data for the gesture set.

Generated data is what the project may ship (the starter templates), what
the demo's scripted watch replays, and what the tests use; nothing here
comes from a recorded dataset. Pure numpy; all randomness comes from the
``numpy.random.Generator`` passed in, so a seed reproduces a session.
One module of about 800 lines on purpose: the gestures and the everyday
motion are one generative model (the same person, body sway, wrist path and
sensor synthesis), and splitting it would export its private kinematics.

The model
---------
A watch on the **left wrist** (the usual watch wrist), in the conventions of
:mod:`wristlinkd.core.signals`: with the forearm pointing forward, level,
palm down, the watch frame is x towards the hand, y to the left, z up (out
of the face). The forearm is a rigid segment of length ``radius_m`` (elbow
or shoulder to wrist, per person) rotating about a pivot; its orientation is

    R(t) = Rz(heading + yaw(t)) . Ry(-(elevation + lift(t))) . Rx(wrist_roll + twist(t))

(earth ENU <- watch), i.e. a swing left is a positive rotation about the
vertical, a swing up raises the hand, and the wrist angle turns the watch
about the forearm. Gestures are out-and-back minimum-jerk profiles
(Flash and Hogan 1985: ``s(u) = 10u^3 - 15u^4 + 6u^5``):

* ``up`` / ``down``: lift +-A and back; ``left`` / ``right``: yaw +-A and back;
* ``circle_ccw`` / ``circle_cw`` (as the person sees it): the hand draws one
  turn of an ellipse of angular radius A (sideways ``circle_aspect`` A) in
  the vertical plane in front, starting and ending at the person's own
  point ``theta0`` of it: yaw = -+aA (sin(theta) - sin(theta0)), lift =
  A (cos(theta0) - cos(theta)), theta = theta0 + 2 pi s(u), the wrist
  turning with it (``circle_twist``);

with a pause at the apex, a return slower or faster than the outward
stroke, and cross-axis coupling (an "up" that also drifts sideways and
twists a little), all varying from person to person and repetition to
repetition. Between gestures the arm holds still with a slow sway and a
physiological tremor (8-12 Hz).

Sensors: the wrist's acceleration ``p''(t)`` (``p = pivot + radius R(t) x``)
plus the gravity reaction, rotated into the watch frame, is ``acc``; the body
rate ``vee(R^T dR/dt)`` plus a per-person bias is ``gyro``; the watch's own
fusion reports ``quat`` with a slow yaw drift and a little noise; ``lin`` is
``acc`` minus the gravity reaction *as the reported quaternion sees it*, and
``roll/pitch/yaw`` are that quaternion's Euler angles, so the columns are
consistent with each other the way a watch's are. Timestamps jitter around
the nominal rate and samples are occasionally dropped.

Non-gesture motion (for false-positive tests and for training the null
class): ``idle`` (still, sway and small adjustments), ``walk`` (the arm
hanging and swinging with the steps, body bounce), ``turn`` (walking through
a 90-180 degree turn), ``run`` (the elbow bent, a faster, bigger swing),
``look`` (raising the wrist to read the watch and lowering it again),
``reach`` (one-way moves to random poses, held), ``talk`` (talking hands:
bursts of small quick moves and beats), ``sport`` (racket or throwing
strokes: wind-up, a fast 60-140 degree swing, a slow return), and the
deliberate kinds (:data:`DELIBERATE_KINDS`): ``shape`` (letters, zig-zags, an
s, the hook and loop of a p drawn in the air) and ``twist`` (the forearm
turned about its own axis and back).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from wristlinkd.core.errors import UsageError
from wristlinkd.core.recording import COLUMNS, GestureEvent, Recording
from wristlinkd.core.rotation import (
    euler_from_quaternions,
    gravity_in_watch,
    matrices_from_quaternions,
    quaternions_from_matrices,
    rot_x,
    rot_y,
    rot_z,
)

__all__ = [
    "DELIBERATE_KINDS",
    "GESTURE_LABELS",
    "NEGATIVE_KINDS",
    "Person",
    "generate_gestures",
    "generate_negative",
    "generate_session",
    "min_jerk",
    "random_person",
]

#: The labels the generator can perform (circle both ways, as in GRWD).
GESTURE_LABELS: tuple[str, ...] = (
    "up", "down", "left", "right", "circle_cw", "circle_ccw",
)  # fmt: skip
#: Kinds of non-gesture motion.
NEGATIVE_KINDS: tuple[str, ...] = (
    "idle", "walk", "turn", "look", "reach", "run", "sport", "talk", "shape", "twist",
)  # fmt: skip
#: The kinds that are deliberate arm motion a person might make on purpose
#: (shapes drawn in the air, forearm twists): like GRWD's twist / p / s / v,
#: hard negatives for training
#: (:data:`wristlinkd.learning.methods.HARD_NEGATIVE_SUFFIX`).
DELIBERATE_KINDS: tuple[str, ...] = ("shape", "twist")

_DEG = math.pi / 180.0
_H_S = 1e-3  # finite-difference step for rates and accelerations

Array = NDArray[np.float64]
#: A pose trajectory: times (s) -> (yaw, lift, twist) deviations (rad), each (T,).
Pose = Callable[[Array], tuple[Array, Array, Array]]


@dataclass(frozen=True, slots=True)
class Person:
    """How one (generated) person moves and what their watch is like.

    Attributes:
        speed: multiplies every gesture's duration (>1 is slower).
        amplitude_rad: swing amplitude of up/down/left/right.
        circle_rad: angular radius of a circle.
        circle_s: duration of a circle at ``speed`` 1.
        swipe_s: duration of an out-and-back swipe at ``speed`` 1.
        return_ratio: return stroke duration / outward stroke duration.
        hold_s: pause at a swipe's apex (negative: the return stroke begins
            that long before the outward one ends, a swing without a stop).
        wrist_roll_rad: the watch's rotation about the forearm at rest.
        elevation_rad: the forearm's rest elevation above level.
        heading_rad: the direction the person faces (from east, CCW).
        radius_m: pivot-to-wrist distance.
        coupling: cross-axis leakage of a swing (fractions, three axes).
        tremor_rad: physiological tremor amplitude.
        gyro_bias_rad_s: constant gyroscope bias.
        acc_noise_m_s2: accelerometer noise (std).
        gyro_noise_rad_s: gyroscope noise (std).
        yaw_drift_rad_s: drift of the watch's fused yaw.
        rate_hz: the watch's nominal sample rate.
        circle_start_rad: where on the circle the hand starts and ends
            (0 = the bottom, pi / 2 = the side the circle first swings to).
        circle_aspect: the circle's sideways radius / its vertical radius.
        circle_twist: forearm twist per unit of the circle's deviation
            (the wrist turns as the hand goes round; (sideways, vertical)).
    """

    speed: float = 1.0
    amplitude_rad: float = 45 * _DEG
    circle_rad: float = 25 * _DEG
    circle_s: float = 1.6
    swipe_s: float = 1.3
    return_ratio: float = 1.0
    hold_s: float = 0.05
    wrist_roll_rad: float = 0.0
    elevation_rad: float = 0.0
    heading_rad: float = 0.0
    radius_m: float = 0.45
    coupling: tuple[float, float, float] = (0.0, 0.0, 0.0)
    tremor_rad: float = 0.003 * _DEG
    gyro_bias_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    acc_noise_m_s2: float = 0.03
    gyro_noise_rad_s: float = 0.008
    yaw_drift_rad_s: float = 0.002
    rate_hz: float = 50.0
    circle_start_rad: float = 0.0
    circle_aspect: float = 1.0
    circle_twist: tuple[float, float] = (0.0, 0.0)


def random_person(rng: np.random.Generator, rate_hz: float = 50.0) -> Person:
    """Draw a person: speed, amplitude, wrist angle, posture and sensor vary.

    The ranges are wide on purpose (a model trained on these people has to
    meet real ones): swings of 40-100 degrees each way in 0.9-1.7 s, the
    forearm 25 degrees below to 35 above level, the watch face up, tilted, or
    (one person in four) turned to the side, circles of 20-45 degrees that
    start anywhere on the circle, are wider or taller than round and turn the
    wrist as they go. README "The generated gesture set" says which of these
    ranges were widened after comparing summary statistics with GRWD's.
    """
    bias = rng.normal(0, 0.01, 3)
    if rng.random() < 0.25:  # the watch face to the side (a "handshake" forearm)
        roll = float(rng.choice([-1.0, 1.0]) * rng.uniform(50, 100))
    else:
        roll = float(np.clip(rng.normal(0, 20), -45, 45))
    return Person(
        speed=float(rng.uniform(0.8, 1.25)),
        amplitude_rad=float(rng.uniform(50, 110)) * _DEG,
        circle_rad=float(rng.uniform(15, 35)) * _DEG,
        circle_s=float(rng.uniform(1.4, 2.4)),
        swipe_s=float(rng.uniform(1.0, 1.8)),
        return_ratio=float(rng.uniform(0.8, 1.3)),
        hold_s=float(rng.uniform(-0.3, 0.1)),
        wrist_roll_rad=roll * _DEG,
        elevation_rad=float(rng.uniform(-25, 35)) * _DEG,
        heading_rad=float(rng.uniform(-math.pi, math.pi)),
        radius_m=float(rng.uniform(0.3, 0.6)),
        coupling=(
            float(rng.normal(0, 0.15)),
            float(rng.normal(0, 0.15)),
            float(rng.normal(0, 0.2)),
        ),
        tremor_rad=float(rng.uniform(0.001, 0.005)) * _DEG,
        gyro_bias_rad_s=(float(bias[0]), float(bias[1]), float(bias[2])),
        acc_noise_m_s2=float(rng.uniform(0.02, 0.06)),
        gyro_noise_rad_s=float(rng.uniform(0.004, 0.015)),
        yaw_drift_rad_s=float(rng.normal(0, 0.003)),
        rate_hz=rate_hz,
        circle_start_rad=float(rng.uniform(-math.pi, math.pi)),
        circle_aspect=float(math.exp(rng.uniform(-0.4, 0.4))),
        circle_twist=(float(rng.normal(0, 0.35)), float(rng.normal(0, 0.35))),
    )


def min_jerk(u: Array) -> Array:
    """Return the minimum-jerk position profile ``10u^3 - 15u^4 + 6u^5`` on [0, 1].

    ``u`` outside [0, 1] is clipped (the profile holds its end values).
    """
    c = np.clip(u, 0.0, 1.0)
    return np.asarray(c**3 * (10.0 - 15.0 * c + 6.0 * c * c), dtype=np.float64)


def _out_and_back(t: Array, t_out: float, hold: float, t_back: float) -> Array:
    """Return 0 -> 1 -> 0: min-jerk out over ``t_out``, hold, min-jerk back."""
    out = min_jerk(t / t_out)
    back = min_jerk((t - t_out - hold) / t_back)
    return np.asarray(out - back, dtype=np.float64)


# -- the body ------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class _Motion:
    """Everything that moves: forearm pose and the body carrying the pivot.

    ``pose(t)`` gives (yaw, lift, twist) deviations; ``heading(t)`` the body
    heading; ``base_elevation`` / ``base_roll`` the rest posture;
    ``pivot(t)`` the pivot position (T, 3) in metres, ENU.
    """

    pose: Pose
    heading: Callable[[Array], Array]
    pivot: Callable[[Array], Array]
    base_elevation: float
    base_roll: float


def _orientation(m: _Motion, t: Array) -> Array:
    yaw, lift, twist = m.pose(t)
    return np.asarray(
        rot_z(m.heading(t) + yaw)
        @ rot_y(-(m.base_elevation + lift))
        @ rot_x(m.base_roll + twist),
        dtype=np.float64,
    )


def _wrist(m: _Motion, t: Array, radius_m: float) -> Array:
    r = _orientation(m, t)
    return np.asarray(m.pivot(t) + radius_m * r[:, :, 0], dtype=np.float64)


def _sensors(
    m: _Motion,
    t: Array,
    person: Person,
    rng: np.random.Generator,
) -> Array:
    """Return recording rows (``COLUMNS`` order) for sample times ``t`` (s)."""
    h = _H_S
    r = _orientation(m, t)
    r_prev, r_next = _orientation(m, t - h), _orientation(m, t + h)
    # Body rate: vee of the skew part of R(t-h)^T R(t+h), over 2h.
    d = np.einsum("tji,tjk->tik", r_prev, r_next)
    omega = (
        0.5
        * np.stack(
            [d[:, 2, 1] - d[:, 1, 2], d[:, 0, 2] - d[:, 2, 0], d[:, 1, 0] - d[:, 0, 1]],
            axis=1,
        )
        / (2.0 * h)
    )
    p = _wrist(m, t, person.radius_m)
    acc_e = (
        _wrist(m, t + 2 * h, person.radius_m)
        - 2.0 * p
        + _wrist(m, t - 2 * h, person.radius_m)
    ) / (4.0 * h * h)
    acc = np.einsum("tji,tj->ti", r, acc_e) + gravity_in_watch(r)
    n = len(t)
    acc += rng.normal(0.0, person.acc_noise_m_s2, (n, 3))
    gyro = (
        omega
        + np.asarray(person.gyro_bias_rad_s)
        + rng.normal(0.0, person.gyro_noise_rad_s, (n, 3))
    )
    # The watch's own fusion: true orientation with a slow yaw drift and
    # a little tilt noise.
    drift = person.yaw_drift_rad_s * (t - t[0])
    tilt = rng.normal(0.0, 0.002, (n, 2))
    r_rep = rot_z(drift) @ r @ rot_x(tilt[:, 0]) @ rot_y(tilt[:, 1])
    quat = quaternions_from_matrices(r_rep)
    lin = acc - gravity_in_watch(matrices_from_quaternions(quat))
    euler = euler_from_quaternions(quat)
    rows = np.full((n, len(COLUMNS)), np.nan)
    rows[:, 0] = t * 1000.0
    rows[:, 1:4] = acc
    rows[:, 4:7] = gyro
    rows[:, 7:10] = lin
    rows[:, 10:14] = quat
    rows[:, 17:20] = euler
    return rows


def _sample_times(
    rng: np.random.Generator, duration_s: float, rate_hz: float, t0_s: float = 0.0
) -> Array:
    """Return jittered sample times: +-20 % period jitter, 1 % dropped."""
    period = 1.0 / rate_hz
    count = max(2, int(duration_s * rate_hz))
    steps = period * (1.0 + rng.uniform(-0.2, 0.2, count))
    t = t0_s + np.concatenate(([0.0], np.cumsum(steps[1:])))
    keep = rng.random(count) > 0.01
    keep[0] = keep[-1] = True
    return np.asarray(t[keep], dtype=np.float64)


def _sway(rng: np.random.Generator, person: Person, duration_s: float) -> Pose:
    """Return a slow random sway plus tremor (smooth: sums of sinusoids)."""
    slow_f = rng.uniform(0.05, 0.4, (3, 3))
    slow_a = rng.uniform(0.1, 0.5, (3, 3)) * _DEG
    slow_ph = rng.uniform(0, 2 * math.pi, (3, 3))
    f = rng.uniform(8.0, 12.0, 3)
    ph = rng.uniform(0, 2 * math.pi, 3)
    amp = person.tremor_rad

    def pose(t: Array) -> tuple[Array, Array, Array]:
        out = []
        for i in range(3):
            v = amp * np.sin(2 * math.pi * f[i] * t + ph[i])
            for j in range(3):
                v = v + slow_a[i, j] * np.sin(
                    2 * math.pi * slow_f[i, j] * t + slow_ph[i, j]
                )
            out.append(v)
        return out[0], out[1], out[2]

    return pose


def _gesture_pose(
    label: str, rng: np.random.Generator, person: Person
) -> tuple[Pose, float]:
    """Return one repetition's pose (starting at t = 0) and its duration."""
    jit = float(rng.uniform(0.9, 1.1))
    if label.startswith("circle"):
        dur = person.circle_s * person.speed * jit
        a = person.circle_rad * float(rng.uniform(0.85, 1.15))
        sign = 1.0 if label == "circle_cw" else -1.0
        start = person.circle_start_rad + float(rng.normal(0.0, 0.3))
        side = a * person.circle_aspect
        tw_side, tw_lift = person.circle_twist

        def circle(t: Array) -> tuple[Array, Array, Array]:
            # One turn from `start` back to it: the deviation is zero at both
            # ends, so the hand rests where it began.
            th = start + 2.0 * math.pi * min_jerk(t / dur)
            yaw = sign * side * (np.sin(th) - math.sin(start))
            lift = a * (math.cos(start) - np.cos(th))
            return yaw, lift, tw_side * yaw + tw_lift * lift

        return circle, dur
    if label not in ("up", "down", "left", "right"):
        raise UsageError(f"the generator has no gesture {label!r}")
    total = person.swipe_s * person.speed * jit
    hold = person.hold_s * float(rng.uniform(0.5, 1.5))
    t_out = (total - hold) / (1.0 + person.return_ratio)
    t_back = t_out * person.return_ratio
    a = person.amplitude_rad * float(rng.uniform(0.85, 1.15))
    sign = 1.0 if label in ("up", "left") else -1.0
    c0, c1, c2 = person.coupling
    vertical = label in ("up", "down")

    def swipe(t: Array) -> tuple[Array, Array, Array]:
        b = sign * a * _out_and_back(t, t_out, hold, t_back)
        if vertical:
            return c0 * b, b, c2 * b
        return b, c1 * b, c2 * b

    return swipe, total


def _still_body(
    person: Person,
) -> tuple[Callable[[Array], Array], Callable[[Array], Array]]:
    def heading(t: Array) -> Array:
        return np.full_like(t, person.heading_rad)

    def pivot(t: Array) -> Array:
        return np.zeros((len(t), 3))

    return heading, pivot


def generate_session(
    rng: np.random.Generator,
    person: Person,
    labels: Sequence[str],
    idle_s: tuple[float, float] = (1.0, 2.5),
    meta: dict[str, str] | None = None,
) -> Recording:
    """Generate one recording: the gestures in ``labels`` with idle between.

    Each gesture is a labelled event spanning its motion exactly.

    Args:
        rng: the randomness (a seed reproduces the recording).
        person: who performs them (:func:`random_person`).
        labels: gestures in order (from :data:`GESTURE_LABELS`).
        idle_s: range of the still time before each gesture and at the end.
        meta: extra metadata for the recording.

    Raises:
        UsageError: for a label the generator does not know.
    """
    segments: list[tuple[float, float, Pose]] = []
    events: list[GestureEvent] = []
    t = float(rng.uniform(*idle_s))
    for label in labels:
        pose, dur = _gesture_pose(label, rng, person)
        segments.append((t, dur, pose))
        events.append(GestureEvent(t * 1000.0, (t + dur) * 1000.0, label))
        t += dur + float(rng.uniform(*idle_s))
    duration = t
    sway = _sway(rng, person, duration)

    def session_pose(tt: Array) -> tuple[Array, Array, Array]:
        yaw, lift, twist = sway(tt)
        for start, dur, p in segments:
            sel = (tt >= start - 0.01) & (tt <= start + dur + 0.01)
            dy, dl, dt = p(tt[sel] - start)
            yaw[sel] += dy
            lift[sel] += dl
            twist[sel] += dt
        return yaw, lift, twist

    heading, pivot = _still_body(person)
    motion = _Motion(
        session_pose, heading, pivot, person.elevation_rad, person.wrist_roll_rad
    )
    times = _sample_times(rng, duration, person.rate_hz)
    rows = _sensors(motion, times, person, rng)
    info = {
        "device": "generated (wristlinkd.learning.forearm)",
        "rate_hz": f"{person.rate_hz:g}",
    }
    info.update(meta or {})
    return Recording(meta=info, data=rows, events=tuple(events))


def generate_gestures(
    rng: np.random.Generator,
    people: int,
    repetitions: int,
    labels: Sequence[str] = GESTURE_LABELS,
    rate_hz: float = 50.0,
    one_per_recording: bool = False,
    family: str = "generated",
) -> list[Recording]:
    """Generate a gesture set: per person and label, ``repetitions`` gestures.

    Args:
        rng: the randomness.
        people: how many people (each drawn with :func:`random_person`).
        repetitions: repetitions of each label per person.
        labels: which gestures.
        rate_hz: the watch's nominal rate.
        one_per_recording: one recording per repetition (``meta``
            ``repetition`` numbers them, as in GRWD) instead of one recording
            of all repetitions per label.
        family: the person ids' prefix: person ``k`` is ``<family>:<k>``
            (give each generated population its own, e.g. by seed, so its
            people cannot be taken for another's).

    Returns:
        Recordings with ``meta`` ``subject`` (``gen-<k>``), ``person``
        (``<family>:<k>``), ``source`` (``generated``) and ``name``.
    """
    out = []
    for k in range(people):
        person = random_person(rng, rate_hz)
        for label in labels:
            runs = (
                [[label]] * repetitions
                if one_per_recording
                else [[label] * repetitions]
            )
            for rep, plan in enumerate(runs):
                suffix = f"/{rep}" if one_per_recording else ""
                out.append(
                    generate_session(
                        rng,
                        person,
                        plan,
                        meta={
                            "subject": f"gen-{k}",
                            "person": f"{family}:{k}",
                            "source": "generated",
                            "name": f"generated/gen-{k}/{label}{suffix}",
                            "repetition": str(rep),
                        },
                    )
                )
    return out


#: A stroke of a pose trajectory: ``(start_s, duration_s, (yaw, lift, twist) rad)``.
_Stroke = tuple[float, float, Array]


def _strokes_pose(sway: Pose, strokes: Sequence[_Stroke]) -> Pose:
    """Return the sway plus a sum of min-jerk strokes (each adds its delta).

    Strokes may overlap in time: the path then flows through its way points
    instead of stopping at each.
    """

    def pose(t: Array) -> tuple[Array, Array, Array]:
        y, lift, tw = sway(t)
        level = np.zeros((len(t), 3))
        for start, dur, delta in strokes:
            level += min_jerk((t - start) / dur)[:, None] * delta
        return y + level[:, 0], lift + level[:, 1], tw + level[:, 2]

    return pose


def _to_targets(moves: Sequence[tuple[float, float, Array]]) -> list[_Stroke]:
    """Return strokes that move to each absolute target in turn."""
    out = []
    prev = np.zeros(3)
    for start, dur, target in moves:
        out.append((start, dur, target - prev))
        prev = target
    return out


def _episodes(
    rng: np.random.Generator,
    duration_s: float,
    gap_s: tuple[float, float],
    make: Callable[[float], tuple[list[_Stroke], float]],
) -> list[_Stroke]:
    """Return the strokes of episodes ``make(t) -> (strokes, length)`` with gaps."""
    out: list[_Stroke] = []
    t = float(rng.uniform(0.3, 1.5))
    while True:
        strokes, length = make(t)
        if t + length > duration_s - 0.5:
            return out
        out += strokes
        t += length + float(rng.uniform(*gap_s))


def _talk(rng: np.random.Generator, person: Person, duration_s: float) -> list[_Stroke]:
    """Talking hands: bursts of small quick moves and beats, then rest."""

    def burst(t0: float) -> tuple[list[_Stroke], float]:
        strokes: list[_Stroke] = []
        t = t0
        here = np.zeros(3)
        for _ in range(int(rng.integers(2, 9))):
            dur = float(rng.uniform(0.15, 0.5)) * person.speed
            target = rng.normal(0.0, [14.0, 12.0, 15.0]) * _DEG
            if rng.random() < 0.3:  # a beat: out and straight back
                strokes.append((t, dur, target - here))
                strokes.append((t + dur, dur, here - target))
                t += 2 * dur * float(rng.uniform(0.6, 1.0))
            else:
                strokes.append((t, dur, target - here))
                here = target
                t += dur * float(rng.uniform(0.5, 1.2))
        back = float(rng.uniform(0.3, 0.7))
        strokes.append((t, back, -here))
        return strokes, t + back - t0

    return _episodes(rng, duration_s, (0.3, 3.0), burst)


def _sport(
    rng: np.random.Generator, person: Person, duration_s: float
) -> list[_Stroke]:
    """Racket or throwing strokes: a wind-up, a fast swing, a slow return."""

    def stroke(t0: float) -> tuple[list[_Stroke], float]:
        direction = rng.normal(0.0, [1.0, 1.0, 0.4])
        direction /= np.linalg.norm(direction)
        size = float(rng.uniform(60, 140)) * _DEG
        wind = float(rng.uniform(0.3, 0.7))
        swing = float(rng.uniform(0.25, 0.5))
        back = float(rng.uniform(0.5, 1.2))
        strokes: list[_Stroke] = [
            (t0, wind, -0.3 * size * direction),
            (t0 + wind, swing, 1.0 * size * direction),
            (t0 + wind + swing + 0.05, back, -0.7 * size * direction),
        ]
        return strokes, wind + swing + 0.05 + back

    return _episodes(rng, duration_s, (0.5, 3.0), stroke)


def _shape(
    rng: np.random.Generator, person: Person, duration_s: float
) -> list[_Stroke]:
    """Shapes drawn in the air (letters, zig-zags, hooks and loops of a p)."""

    def shape(t0: float) -> tuple[list[_Stroke], float]:
        size = float(rng.uniform(20, 50)) * _DEG
        kind = int(rng.integers(0, 3))
        if kind == 0:  # a polyline: v, z, w, a check mark
            n = int(rng.integers(2, 5))
            points = [rng.normal(0.0, 1.0, 2) for _ in range(n)]
        elif kind == 1:  # an s: two opposite half-loops
            ph = np.linspace(0, math.pi, 5)[1:]
            points = [np.array([np.cos(p) - 1, np.sin(p)]) for p in ph]
            points += [np.array([-2 - np.cos(p) + 1, -np.sin(p)]) for p in ph]
        else:  # a p / hook: a stem, then a half or three-quarter loop
            stem = rng.uniform(1.0, 2.0)
            arc = float(rng.uniform(0.5, 0.8)) * 2 * math.pi
            ph = np.linspace(0, arc, 6)[1:]
            points = [np.array([0.0, stem])]
            points += [np.array([np.sin(p), stem - 0.5 + 0.5 * np.cos(p)]) for p in ph]
        turn = _rotation_2d(float(rng.uniform(-math.pi, math.pi)))
        strokes: list[_Stroke] = []
        here = np.zeros(3)
        t = t0
        step = float(rng.uniform(0.25, 0.5)) * person.speed
        for q in points:
            target = np.array([*(turn @ q) * size, 0.0])
            target[2] = 0.2 * float(rng.normal()) * size
            strokes.append((t, step * 1.6, target - here))
            here = target
            t += step  # overlapping strokes: a flowing path
        back = float(rng.uniform(0.4, 0.9))
        strokes.append((t + step, back, -here))
        return strokes, t + step + back - t0

    return _episodes(rng, duration_s, (0.8, 3.0), shape)


def _rotation_2d(angle_rad: float) -> Array:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s], [s, c]])


def _twist(
    rng: np.random.Generator, person: Person, duration_s: float
) -> list[_Stroke]:
    """Turns of the forearm about its own axis, out and back (a door handle)."""

    def twist(t0: float) -> tuple[list[_Stroke], float]:
        size = float(rng.choice([-1.0, 1.0]) * rng.uniform(40, 120)) * _DEG
        out = float(rng.uniform(0.35, 0.8)) * person.speed
        hold = float(rng.uniform(0.0, 0.4))
        back = out * float(rng.uniform(0.8, 1.4))
        lean = rng.normal(0.0, 8.0, 2) * _DEG
        delta = np.array([lean[0], lean[1], size])
        return [(t0, out, delta), (t0 + out + hold, back, -delta)], out + hold + back

    return _episodes(rng, duration_s, (0.5, 3.0), twist)


def _gait(
    rng: np.random.Generator,
    person: Person,
    sway: Pose,
    duration_s: float,
    turning: bool,
    running: bool,
) -> tuple[float, float, Pose, Callable[[Array], Array], Callable[[Array], Array]]:
    """Return (elevation, roll, pose, heading, pivot) of walking or running."""
    if running:  # the elbow bent, the forearm forward, a faster, bigger swing
        elevation = float(rng.uniform(-35, 5)) * _DEG
        swing = float(rng.uniform(20, 45)) * _DEG
        f_step = float(rng.uniform(1.3, 1.6))
        speed_m_s = float(rng.uniform(2.5, 3.5))
        bounce_m = 0.05
    else:  # the arm hangs
        elevation = float(rng.uniform(-85, -65)) * _DEG
        swing = float(rng.uniform(10, 30)) * _DEG
        f_step = float(rng.uniform(0.8, 1.0))  # arm-swing cycles per second
        speed_m_s = float(rng.uniform(1.0, 1.5))
        bounce_m = 0.02
    roll = float(rng.uniform(60, 100)) * _DEG  # watch face to the side
    ph = float(rng.uniform(0, 2 * math.pi))
    turn_at = float(rng.uniform(0.3, 0.6)) * duration_s
    turn_s = float(rng.uniform(1.5, 3.0))
    turn = float(rng.choice([-1.0, 1.0]) * rng.uniform(90, 180)) * _DEG

    def walk_pose(t: Array) -> tuple[Array, Array, Array]:
        y, lift, tw = sway(t)
        return y, lift + swing * np.sin(2 * math.pi * f_step * t + ph), tw

    def walk_heading(t: Array) -> Array:
        base = np.full_like(t, person.heading_rad)
        if turning:
            base = base + turn * min_jerk((t - turn_at) / turn_s)
        return np.asarray(base, dtype=np.float64)

    def walk_pivot(t: Array) -> Array:
        hd = walk_heading(t)
        # Integrate the heading for the path (fine grid, then interp).
        fine = np.linspace(t.min() - 1.0, t.max() + 1.0, 4000)
        fh = walk_heading(fine)
        dt = fine[1] - fine[0]
        px = np.cumsum(speed_m_s * np.cos(fh)) * dt
        py = np.cumsum(speed_m_s * np.sin(fh)) * dt
        bounce = bounce_m * np.sin(2 * math.pi * 2 * f_step * t + 2 * ph)
        sway_lat = 0.015 * np.sin(2 * math.pi * f_step * t + ph)
        return np.stack(
            [
                np.interp(t, fine, px) - sway_lat * np.sin(hd),
                np.interp(t, fine, py) + sway_lat * np.cos(hd),
                bounce,
            ],
            axis=1,
        )

    return elevation, roll, walk_pose, walk_heading, walk_pivot


#: Everyday motion kinds made of strokes, and how each draws its strokes.
_STROKE_KINDS: dict[
    str, Callable[[np.random.Generator, Person, float], list[_Stroke]]
] = {"talk": _talk, "sport": _sport, "shape": _shape, "twist": _twist}


def generate_negative(
    rng: np.random.Generator,
    person: Person,
    kind: str,
    duration_s: float = 30.0,
    meta: dict[str, str] | None = None,
) -> Recording:
    """Generate non-gesture motion of one kind (no events).

    Args:
        rng: the randomness.
        person: who moves.
        kind: one of :data:`NEGATIVE_KINDS`.
        duration_s: length of the recording.
        meta: extra metadata.

    Raises:
        UsageError: for an unknown kind or a duration under 2 s.
    """
    if kind not in NEGATIVE_KINDS:
        raise UsageError(f"unknown motion kind {kind!r}; one of {NEGATIVE_KINDS}")
    if not (math.isfinite(duration_s) and duration_s >= 2.0):
        raise UsageError("duration_s must be at least 2 s")
    sway = _sway(rng, person, duration_s)
    heading, pivot = _still_body(person)
    elevation, roll = person.elevation_rad, person.wrist_roll_rad
    pose: Pose = sway
    if kind in ("walk", "turn", "run"):
        elevation, roll, pose, heading, pivot = _gait(
            rng, person, sway, duration_s, kind == "turn", kind == "run"
        )
    elif kind == "look":
        elevation = float(rng.uniform(-85, -70)) * _DEG
        raise_s = float(rng.uniform(0.6, 1.0)) * person.speed
        read_s = float(rng.uniform(1.5, 3.0))
        start = float(
            rng.uniform(0.5, max(0.6, duration_s - raise_s * 2 - read_s - 0.5))
        )
        lift_a = float(rng.uniform(70, 90)) * _DEG
        twist_a = float(rng.uniform(-30, 10)) * _DEG

        def look_pose(t: Array) -> tuple[Array, Array, Array]:
            y, lift, tw = sway(t)
            b = _out_and_back(t - start, raise_s, read_s, raise_s)
            return y + 0.3 * b, lift + lift_a * b, tw + twist_a * b

        pose = look_pose
    elif kind in _STROKE_KINDS:
        if kind == "talk":  # the forearm forward, elbow bent
            elevation = float(rng.uniform(-20, 25)) * _DEG
        pose = _strokes_pose(sway, _STROKE_KINDS[kind](rng, person, duration_s))
    else:  # idle, reach
        moves = []
        t = float(rng.uniform(0.5, 2.0))
        scale = 8.0 if kind == "idle" else 40.0
        while t < duration_s - 1.5:
            dur = float(rng.uniform(0.5, 1.2)) * person.speed
            target = rng.normal(0.0, scale, 3) * _DEG
            moves.append((t, dur, target))
            t += dur + float(rng.uniform(1.0, 4.0))
        pose = _strokes_pose(sway, _to_targets(moves))
    motion = _Motion(pose, heading, pivot, elevation, roll)
    times = _sample_times(rng, duration_s, person.rate_hz)
    rows = _sensors(motion, times, person, rng)
    info = {
        "device": "generated (wristlinkd.learning.forearm)",
        "rate_hz": f"{person.rate_hz:g}",
        "motion": kind,
    }
    info.update(meta or {})
    return Recording(meta=info, data=rows, events=())
