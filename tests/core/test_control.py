"""The control law: SPEC eqs. 1-2 with worked numbers, limits, and properties."""

from __future__ import annotations

import math
from typing import Any

import pytest
from hypothesis import given, settings, strategies as st

from wristlinkd.core.control import (
    ENVELOPE_MARGIN_M,
    HARD_MAX_SPEED_M_S,
    ControlLaw,
    ControlSettings,
    EnvelopeSettings,
    Motion,
    slew,
    tilt_speed_m_s,
    vertical_speed_m_s,
    wrap_angle_rad,
    yaw_rate_rad_s,
)
from wristlinkd.core.effects import ZERO_SETPOINT
from wristlinkd.core.errors import UsageError
from wristlinkd.core.signals import Euler

NO_DEADBAND = ControlSettings(
    max_forearm_angle_rad=0.5, deadband_rad=0.0, max_speed_m_s=2.0
)


def test_eq1_worked_numbers() -> None:
    """vx = Kr * roll: K = 2 m/s / 0.5 rad = 4, so 0.25 rad -> 1.0 m/s."""
    assert NO_DEADBAND.k_tilt == pytest.approx(4.0)
    assert tilt_speed_m_s(0.25, NO_DEADBAND) == pytest.approx(1.0)
    assert tilt_speed_m_s(-0.1, NO_DEADBAND) == pytest.approx(-0.4)
    # Beyond the comfortable angle, the clamp holds at the maximum speed.
    assert tilt_speed_m_s(1.2, NO_DEADBAND) == pytest.approx(2.0)


def test_eq1_deadband_keeps_full_scale() -> None:
    """With a 0.1 rad deadband, K = 2 / (0.5 - 0.1) = 5; 0.3 rad -> 1.0 m/s."""
    s = ControlSettings(max_forearm_angle_rad=0.5, deadband_rad=0.1, max_speed_m_s=2.0)
    assert tilt_speed_m_s(0.05, s) == 0.0
    assert tilt_speed_m_s(0.3, s) == pytest.approx(1.0)
    assert tilt_speed_m_s(0.5, s) == pytest.approx(2.0)


def test_eq2_worked_numbers() -> None:
    """Yaw rate = Ky * wrap(watch - vehicle): 1.5 * (0.5 - 0.2) = 0.45 rad/s."""
    assert yaw_rate_rad_s(0.5, 0.2, 1.5) == pytest.approx(0.45)
    # The short way round: 3.0 - (-3.0) = 6.0 wraps to 6.0 - 2 pi = -0.283.
    assert yaw_rate_rad_s(3.0, -3.0, 1.0) == pytest.approx(6.0 - 2 * math.pi)


def test_wrap() -> None:
    """Angles wrap into [-pi, pi)."""
    assert wrap_angle_rad(math.pi) == pytest.approx(-math.pi)
    assert wrap_angle_rad(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_angle_rad(-0.1) == pytest.approx(-0.1)


def test_slew() -> None:
    """A slew step moves at most max_step towards the target."""
    assert slew(0.0, 1.0, 0.25) == 0.25
    assert slew(1.0, -1.0, 0.5) == 0.5
    assert slew(0.1, 0.2, 0.5) == 0.2


def law(**kwargs: Any) -> ControlLaw:
    """Return a control law with a generous slew limit."""
    return ControlLaw(
        ControlSettings(**{"max_accel_m_s2": 20.0, **kwargs}), EnvelopeSettings()
    )


def test_teleop_frame_and_signs() -> None:
    """Roll gives forward speed, pitch gives leftward speed (paper's body frame)."""
    c = law(deadband_rad=0.0, max_forearm_angle_rad=0.5)
    c.engage(0.0, 0.0)
    out = c.command(Motion.POSE, Euler(0.25, -0.125, 0.0), 5.0, 0.0, dt_s=1.0)
    assert out.forward_m_s == pytest.approx(1.0)
    assert out.left_m_s == pytest.approx(-0.5)
    assert out.up_m_s == 0.0


def test_yaw_zero_aligns_watch_with_vehicle() -> None:
    """At engagement the yaw error is zero; turning the forearm left turns left."""
    c = law(max_yaw_accel_rad_s2=20.0)
    # The watch reads 1.0 rad (ENU, CCW+); the vehicle heads 0.3 rad (NED, CW+).
    c.engage(1.0, 0.3)
    still = c.command(Motion.POSE, Euler(0.0, 0.0, 1.0), 5.0, 0.3, dt_s=1.0)
    assert still.yaw_rate_rad_s == 0.0
    # Forearm turned 0.2 rad counter-clockwise: a left (CCW) turn of Ky * 0.2.
    turned = c.command(Motion.POSE, Euler(0.0, 0.0, 1.2), 5.0, 0.3, dt_s=1.0)
    assert turned.yaw_rate_rad_s == pytest.approx(1.2 * 0.2)
    # The vehicle has turned 0.2 rad CCW (NED yaw decreased): error closed.
    caught_up = c.command(Motion.POSE, Euler(0.0, 0.0, 1.2), 5.0, 0.1, dt_s=1.0)
    assert caught_up.yaw_rate_rad_s == pytest.approx(0.0, abs=1e-12)


def test_yaw_needs_both_yaws() -> None:
    """Without a yaw zero or a vehicle yaw, no yaw rate is commanded."""
    c = law()
    c.engage(None, 0.0)
    assert c.command(Motion.POSE, Euler(0, 0, 2.0), 5.0, 0.0, 0.1).yaw_rate_rad_s == 0.0
    c.engage(0.0, 0.0)
    assert (
        c.command(Motion.POSE, Euler(0, 0, 2.0), 5.0, None, 0.1).yaw_rate_rad_s == 0.0
    )


def test_yaw_rate_is_clamped() -> None:
    """A large yaw error gives at most max_yaw_rate_rad_s."""
    c = law(max_yaw_rate_rad_s=0.5, max_yaw_accel_rad_s2=20.0)
    c.engage(0.0, 0.0)
    out = c.command(Motion.POSE, Euler(0.0, 0.0, 3.0), 5.0, 0.0, dt_s=1.0)
    assert out.yaw_rate_rad_s == pytest.approx(0.5)


def test_slew_limit_ramps_speed() -> None:
    """At 2 m/s2 and 0.05 s ticks, speed rises by 0.1 m/s per tick."""
    c = ControlLaw(
        ControlSettings(max_accel_m_s2=2.0, deadband_rad=0.0), EnvelopeSettings()
    )
    c.engage(0.0, 0.0)
    first = c.command(Motion.POSE, Euler(0.6, 0.0, 0.0), 5.0, 0.0, dt_s=0.05)
    second = c.command(Motion.POSE, Euler(0.6, 0.0, 0.0), 5.0, 0.0, dt_s=0.05)
    assert first.forward_m_s == pytest.approx(0.1)
    assert second.forward_m_s == pytest.approx(0.2)


def test_leaving_motion_is_exactly_zero_at_once() -> None:
    """A motionless state outputs exactly zero, with no ramp down."""
    c = law(deadband_rad=0.0)
    c.engage(0.0, 0.0)
    c.command(Motion.POSE, Euler(0.6, 0.6, 0.0), 5.0, 0.0, dt_s=1.0)
    assert c.command(Motion.NONE, Euler(0.6, 0.6, 0.0), 5.0, 0.0, 0.05) is ZERO_SETPOINT
    assert c.command(Motion.MANOEUVRE, None, 5.0, 0.0, 0.05).is_zero


def test_negative_dt_is_a_bug() -> None:
    """dt must be finite and non-negative."""
    with pytest.raises(UsageError):
        law().command(Motion.POSE, None, 1.0, 0.0, dt_s=-0.1)


ENV = EnvelopeSettings(min_height_m=1.0, max_height_m=5.0)
CS = ControlSettings(climb_speed_m_s=0.6, descent_speed_m_s=0.4, k_height=1.0)


def test_fly_up_and_down_worked_numbers() -> None:
    """Constant climb / descent, slowing to zero at hM / hm."""
    assert vertical_speed_m_s(Motion.CLIMB, 2.0, ENV, CS) == pytest.approx(0.6)
    # Fly up slows to a stop ENVELOPE_MARGIN_M (0.4 m) below hM...
    assert vertical_speed_m_s(Motion.CLIMB, 4.3, ENV, CS) == pytest.approx(0.3)
    assert vertical_speed_m_s(Motion.CLIMB, 4.6, ENV, CS) == 0.0
    assert vertical_speed_m_s(Motion.CLIMB, 4.8, ENV, CS) == 0.0
    assert vertical_speed_m_s(Motion.CLIMB, 5.0, ENV, CS) == 0.0
    # ...and above hM heads back in.
    assert vertical_speed_m_s(Motion.CLIMB, 5.5, ENV, CS) == pytest.approx(-0.4)
    assert vertical_speed_m_s(Motion.DESCEND, 3.0, ENV, CS) == pytest.approx(-0.4)
    assert vertical_speed_m_s(Motion.DESCEND, 1.7, ENV, CS) == pytest.approx(-0.3)
    assert vertical_speed_m_s(Motion.DESCEND, 1.2, ENV, CS) == 0.0
    assert vertical_speed_m_s(Motion.DESCEND, 0.5, ENV, CS) == pytest.approx(0.5)


def test_the_margin_is_at_most_a_quarter_of_a_narrow_envelope() -> None:
    """In a 0.8 m envelope Fly up stops 0.2 m below hM, not 0.4 m."""
    narrow = EnvelopeSettings(min_height_m=1.0, max_height_m=1.8)
    assert ENVELOPE_MARGIN_M == 0.4
    assert vertical_speed_m_s(Motion.CLIMB, 1.5, narrow, CS) == pytest.approx(0.1)
    assert vertical_speed_m_s(Motion.CLIMB, 1.6, narrow, CS) == 0.0
    assert vertical_speed_m_s(Motion.DESCEND, 1.3, narrow, CS) == pytest.approx(-0.1)
    assert vertical_speed_m_s(Motion.DESCEND, 1.2, narrow, CS) == 0.0


def test_envelope_in_teleoperation() -> None:
    """Teleoperation commands nothing vertical inside the envelope, corrects outside."""
    assert vertical_speed_m_s(Motion.POSE, 3.0, ENV, CS) == 0.0
    assert vertical_speed_m_s(Motion.POSE, 0.8, ENV, CS) == pytest.approx(0.2)
    assert vertical_speed_m_s(Motion.POSE, 6.0, ENV, CS) == pytest.approx(-0.4)
    assert vertical_speed_m_s(Motion.POSE, None, ENV, CS) == 0.0
    assert vertical_speed_m_s(Motion.NONE, 0.0, ENV, CS) == 0.0


def test_unbounded_above_climbs_on() -> None:
    """Outdoors (no hM), Fly up keeps its constant climb."""
    env = EnvelopeSettings(min_height_m=1.0, max_height_m=5.0, bounded_above=False)
    assert vertical_speed_m_s(Motion.CLIMB, 50.0, env, CS) == pytest.approx(0.6)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"max_speed_m_s": HARD_MAX_SPEED_M_S + 1},
        {"max_speed_m_s": math.nan},
        {"deadband_rad": 0.7},
        {"deadband_rad": -0.1},
        {"max_yaw_rate_rad_s": 10.0},
    ],
)
def test_settings_validated(kwargs: dict[str, Any]) -> None:
    """Limits must be finite, positive, and under the hard ceilings."""
    with pytest.raises(UsageError):
        ControlSettings(**kwargs)


@pytest.mark.parametrize("kwargs", [{"min_height_m": -1.0}, {"max_height_m": 0.5}])
def test_envelope_validated(kwargs: dict[str, float]) -> None:
    """The envelope must be finite and ordered."""
    with pytest.raises(UsageError):
        EnvelopeSettings(**kwargs)  # type: ignore[arg-type]


angles = st.floats(-4.0, 4.0, allow_nan=False)
heights = st.one_of(st.none(), st.floats(-2.0, 15.0, allow_nan=False))
motions = st.sampled_from(list(Motion))


@settings(max_examples=300, deadline=None)
@given(
    steps=st.lists(
        st.tuples(
            motions, angles, angles, angles, heights, angles, st.floats(0.0, 0.5)
        ),
        min_size=1,
        max_size=40,
    )
)
def test_outputs_always_within_limits(
    steps: list[tuple[Motion, float, float, float, float | None, float, float]],
) -> None:
    """Every output respects speed, yaw-rate and slew limits and the envelope."""
    s = ControlSettings()
    env = EnvelopeSettings(min_height_m=1.0, max_height_m=5.0)
    c = ControlLaw(s, env)
    c.engage(0.0, 0.0)
    prev = ZERO_SETPOINT
    for motion, roll, pitch, yaw, height, vyaw, dt in steps:
        out = c.command(motion, Euler(roll, pitch, yaw), height, vyaw, dt)
        assert abs(out.forward_m_s) <= s.max_speed_m_s
        assert abs(out.left_m_s) <= s.max_speed_m_s
        assert -s.descent_speed_m_s <= out.up_m_s <= s.climb_speed_m_s
        assert abs(out.yaw_rate_rad_s) <= s.max_yaw_rate_rad_s
        if motion in (Motion.NONE, Motion.MANOEUVRE):
            assert out.is_zero
        else:
            step = s.max_accel_m_s2 * dt + 1e-12
            assert abs(out.forward_m_s - prev.forward_m_s) <= step
            assert abs(out.left_m_s - prev.left_m_s) <= step
        if height is not None and height >= env.max_height_m:
            assert out.up_m_s <= 0.0
        if height is not None and height <= env.min_height_m:
            assert out.up_m_s >= 0.0
        prev = out


def test_tilt_zero_on_engage() -> None:
    """The tilt at engagement is neutral; the paper's absolute law is a switch away."""
    zeroed = law(deadband_rad=0.0, max_forearm_angle_rad=0.5)
    zeroed.engage(0.0, 0.0, (0.2, -0.1))
    still = zeroed.command(Motion.POSE, Euler(0.2, -0.1, 0.0), 5.0, 0.0, dt_s=1.0)
    assert (still.forward_m_s, still.left_m_s) == (0.0, 0.0)
    moved = zeroed.command(Motion.POSE, Euler(0.45, -0.1, 0.0), 5.0, 0.0, dt_s=1.0)
    assert moved.forward_m_s == pytest.approx(1.0)  # 0.25 rad beyond neutral
    absolute = law(
        deadband_rad=0.0, max_forearm_angle_rad=0.5, zero_tilt_on_engage=False
    )
    absolute.engage(0.0, 0.0, (0.2, -0.1))
    out = absolute.command(Motion.POSE, Euler(0.2, -0.1, 0.0), 5.0, 0.0, dt_s=1.0)
    assert out.forward_m_s == pytest.approx(0.8)
    assert out.left_m_s == pytest.approx(-0.4)


# -- non-finite and huge inputs fail closed (issue 16) --------------------------

BAD = (math.nan, math.inf, -math.inf)
#: Any float at all: NaN, both infinities, huge and tiny values included.
wild = st.one_of(
    st.floats(-4.0, 4.0),
    st.sampled_from([*BAD, 1e308, -1e308, 1e300, 5e-324]),
    st.floats(allow_nan=True, allow_infinity=True),
)
wild_or_none = st.one_of(st.none(), wild)


def finite(*values: float | None) -> bool:
    """Return whether every value given is None or finite."""
    return all(v is None or math.isfinite(v) for v in values)


@pytest.mark.parametrize("angle", BAD)
def test_tilt_speed_fails_closed(angle: float) -> None:
    """A non-finite angle commands nothing (min(pi/2, nan) is pi/2: full speed)."""
    assert tilt_speed_m_s(angle, ControlSettings()) == 0.0


@settings(max_examples=400, deadline=None)
@given(
    engage=st.tuples(wild_or_none, wild_or_none, wild, wild),
    steps=st.lists(
        st.tuples(motions, wild, wild, wild, wild_or_none, wild_or_none),
        min_size=1,
        max_size=30,
    ),
    dt=st.floats(0.0, 0.5),
)
def test_non_finite_inputs_command_exactly_zero(
    engage: tuple[float | None, float | None, float, float],
    steps: list[tuple[Motion, float, float, float, float | None, float | None]],
    dt: float,
) -> None:
    """Any input field NaN, +-inf or huge: the output is finite, within limits,
    and exactly zero whenever an input (or the engagement's) was not finite."""
    s = ControlSettings()
    c = ControlLaw(s, EnvelopeSettings(min_height_m=1.0, max_height_m=5.0))
    watch_yaw, vehicle_yaw, roll0, pitch0 = engage
    c.engage(watch_yaw, vehicle_yaw, (roll0, pitch0))
    engaged_finite = finite(*engage)
    for motion, roll, pitch, yaw, height, vyaw in steps:
        out = c.command(motion, Euler(roll, pitch, yaw), height, vyaw, dt)
        values = (out.forward_m_s, out.left_m_s, out.up_m_s, out.yaw_rate_rad_s)
        assert all(math.isfinite(v) for v in values), out
        assert abs(out.forward_m_s) <= s.max_speed_m_s
        assert abs(out.left_m_s) <= s.max_speed_m_s
        assert -s.descent_speed_m_s <= out.up_m_s <= s.climb_speed_m_s
        assert abs(out.yaw_rate_rad_s) <= s.max_yaw_rate_rad_s
        if not (engaged_finite and finite(roll, pitch, yaw, height, vyaw)):
            assert out.is_zero, (roll, pitch, yaw, height, vyaw, out)
