"""The quadrotor model: responses tuned to FIRMWARE-NOTES.md, limits, ground."""

from __future__ import annotations

import dataclasses
import math

import pytest
from hypothesis import given, settings, strategies as st

from wristlinkd.sim.physics import (
    ARDUCOPTER_DYNAMICS,
    GRAVITY_M_S2,
    PX4_DYNAMICS,
    Demand,
    Dynamics,
    Environment,
    LandingProfile,
    LeanDemand,
    Quadrotor,
    RollDemand,
    TakeoffProfile,
    VelocityDemand,
    wrap_pi,
)

DT = 0.005
HOVER = VelocityDemand(0.0, 0.0, 0.0, 0.0)


def airborne(
    dynamics: Dynamics, height_m: float = 5.0, environment: Environment | None = None
) -> Quadrotor:
    """Return a vehicle hovering at rest at ``height_m``."""
    q = Quadrotor(dynamics, environment=environment)
    q.place(down_m=-height_m)
    return q


def fly(q: Quadrotor, demand: Demand | None, seconds: float) -> None:
    """Step ``q`` under ``demand`` for ``seconds``."""
    for _ in range(round(seconds / DT)):
        q.step(demand, DT)


@pytest.mark.parametrize(
    ("dynamics", "low", "high"),
    [(ARDUCOPTER_DYNAMICS, 4.2, 4.3), (PX4_DYNAMICS, 3.5, 4.0)],
    ids=["ardupilot", "px4"],
)
def test_two_m_s_forward_for_three_s_covers_the_measured_distance(
    dynamics: Dynamics, low: float, high: float
) -> None:
    """2 m/s forward from a hover covers 4.2-4.3 m (ArduCopter), 3.5-4.0 m (PX4)."""
    q = airborne(dynamics)
    fly(q, VelocityDemand(2.0, 0.0, 0.0, 0.0), 3.0)
    assert low <= q.state.north_m <= high
    assert q.state.east_m == pytest.approx(0.0, abs=1e-9)


def test_px4_is_still_near_one_and_a_half_m_s_after_three_s() -> None:
    """PX4 has not reached 2 m/s after 3 s (measured: ~1.5 m/s)."""
    q = airborne(PX4_DYNAMICS)
    fly(q, VelocityDemand(2.0, 0.0, 0.0, 0.0), 3.0)
    assert 1.4 <= q.state.v_north_m_s <= 1.6


@pytest.mark.parametrize(
    ("dynamics", "low", "high"),
    [(ARDUCOPTER_DYNAMICS, 0.86, 0.87), (PX4_DYNAMICS, 0.68, 0.72)],
    ids=["ardupilot", "px4"],
)
def test_yaw_rate_for_three_s_turns_the_measured_angle(
    dynamics: Dynamics, low: float, high: float
) -> None:
    """0.3 rad/s for 3 s turns 0.86-0.87 rad (ArduCopter), 0.68-0.72 rad (PX4)."""
    q = airborne(dynamics)
    fly(q, VelocityDemand(0.0, 0.0, 0.0, 0.3), 3.0)
    assert low <= q.state.yaw_rad <= high


def test_arducopter_keeps_its_speed_for_the_dead_time_then_brakes() -> None:
    """ArduCopter flies on 0.35 s after the demand drops, under 0.2 m/s ~1 s later."""
    q = airborne(ARDUCOPTER_DYNAMICS)
    fly(q, VelocityDemand(2.0, 0.0, 0.0, 0.0), 5.0)
    fly(q, HOVER, 0.34)
    assert q.state.v_north_m_s > 1.95
    fly(q, HOVER, 0.86)
    assert 0.2 < q.state.v_north_m_s < 0.5
    fly(q, HOVER, 0.3)
    assert q.state.v_north_m_s < 0.2


def test_body_velocity_follows_the_heading_only() -> None:
    """A velocity demand is in NED: heading changes the attitude, not the track."""
    q = airborne(PX4_DYNAMICS)
    q.place(down_m=-5.0, yaw_rad=math.pi / 2)
    fly(q, VelocityDemand(0.0, 1.0, 0.0, 0.0), 5.0)
    assert q.state.east_m > 3.0
    assert abs(q.state.north_m) < 1e-9
    # Accelerating east while facing east is a nose-down pitch, no roll.
    q2 = airborne(PX4_DYNAMICS)
    q2.place(down_m=-5.0, yaw_rad=math.pi / 2)
    fly(q2, VelocityDemand(0.0, 2.0, 0.0, 0.0), 0.3)
    assert q2.state.pitch_rad < -0.05
    assert abs(q2.state.roll_rad) < 1e-6


@pytest.mark.parametrize("dynamics", [ARDUCOPTER_DYNAMICS, PX4_DYNAMICS])
def test_acceleration_never_exceeds_the_tilt_limit(dynamics: Dynamics) -> None:
    """Horizontal acceleration stays under min(max_accel, g tan(max tilt))."""
    q = airborne(dynamics)
    limit = min(dynamics.max_accel_m_s2, GRAVITY_M_S2 * math.tan(dynamics.max_tilt_rad))
    v_prev = 0.0
    for _ in range(400):
        q.step(VelocityDemand(50.0, 0.0, 0.0, 0.0), DT)
        assert (q.state.v_north_m_s - v_prev) / DT <= limit + 1e-6
        v_prev = q.state.v_north_m_s
        assert abs(q.state.pitch_rad) <= dynamics.max_tilt_rad + 1e-9
    assert q.state.v_north_m_s <= dynamics.max_speed_m_s + 1e-9


def test_stays_on_the_ground_until_the_motors_spool_up() -> None:
    """A climb demand lifts the vehicle only after spool_up_s."""
    q = Quadrotor(PX4_DYNAMICS)
    climb = VelocityDemand(0.0, 0.0, -1.0, 0.0)
    fly(q, climb, PX4_DYNAMICS.spool_up_s - 0.05)
    assert (q.state.on_ground, q.state.down_m) == (True, 0.0)
    fly(q, climb, 0.2)
    assert (q.state.on_ground, q.state.height_m > 0.0) == (False, True)


def test_motors_off_it_falls_and_stops_on_the_ground() -> None:
    """Disarmed in the air it falls freely and comes to rest at height 0."""
    q = airborne(ARDUCOPTER_DYNAMICS, height_m=2.0)
    fly(q, None, 0.2)
    assert q.state.v_down_m_s == pytest.approx(GRAVITY_M_S2 * 0.2, rel=0.01)
    fly(q, None, 1.0)
    assert q.state.on_ground
    assert q.state.down_m == 0.0
    assert q.state.v_down_m_s == 0.0


def test_climb_rate_demand_is_tracked_and_limited() -> None:
    """Vertical velocity settles on the demand, within the climb limit."""
    q = airborne(ARDUCOPTER_DYNAMICS)
    fly(q, VelocityDemand(0.0, 0.0, -1.0, 0.0), 3.0)
    assert q.state.v_down_m_s == pytest.approx(-1.0, abs=1e-3)
    fly(q, VelocityDemand(0.0, 0.0, -20.0, 0.0), 3.0)
    assert q.state.v_down_m_s == pytest.approx(
        -ARDUCOPTER_DYNAMICS.max_climb_m_s, abs=1e-3
    )


def test_lean_demand_accelerates_along_the_lean() -> None:
    """Pitching nose down accelerates forward; rolling right accelerates right."""
    q = airborne(ARDUCOPTER_DYNAMICS)
    fly(q, LeanDemand(0.0, math.radians(-10.0), 0.0), 1.0)
    assert q.state.v_north_m_s > 1.0
    q = airborne(ARDUCOPTER_DYNAMICS)
    fly(q, LeanDemand(math.radians(10.0), 0.0, 0.0), 1.0)
    assert q.state.v_east_m_s > 1.0


def test_wind_pushes_in_attitude_modes_but_not_position_modes() -> None:
    """With level sticks it drifts with the wind; a velocity controller holds."""
    wind = Environment(wind_north_m_s=3.0)
    drifting = airborne(ARDUCOPTER_DYNAMICS, environment=wind)
    fly(drifting, LeanDemand(0.0, 0.0, 0.0), 20.0)
    assert drifting.state.v_north_m_s == pytest.approx(3.0, abs=0.05)
    holding = airborne(ARDUCOPTER_DYNAMICS, environment=wind)
    fly(holding, HOVER, 20.0)
    assert holding.state.north_m == 0.0
    assert holding.state.pitch_rad > 0.0  # leaning into the wind from the north


def test_gusts_and_noise_repeat_with_the_seed() -> None:
    """The same seed gives the same gusts and sensor noise; another seed differs."""
    env = Environment(gust_m_s=1.0, position_noise_m=0.1, seed=7)

    def run(e: Environment) -> tuple[float, float]:
        q = airborne(ARDUCOPTER_DYNAMICS, environment=e)
        fly(q, LeanDemand(0.0, 0.0, 0.0), 2.0)
        return q.state.north_m, q.observe().east_m

    assert run(env) == run(env)
    assert run(env) != run(Environment(gust_m_s=1.0, position_noise_m=0.1, seed=8))
    exact = airborne(ARDUCOPTER_DYNAMICS).observe()
    assert exact.east_m == 0.0  # no noise unless asked for


def test_a_full_roll_with_little_throttle_loses_height() -> None:
    """Rolling through 360 degrees, thrust follows the roll and the vehicle falls."""
    q = airborne(ARDUCOPTER_DYNAMICS, height_m=20.0)
    turned = 0.0
    last = 0.0
    while turned < 2 * math.pi:
        q.step(RollDemand(0.1, roll_rate_rad_s=math.radians(400.0)), DT)
        turned += abs(wrap_pi(q.state.roll_rad - last))
        last = q.state.roll_rad
    assert q.state.height_m < 17.0
    q.step(RollDemand(0.5, roll_rad=0.0), DT)
    fly(q, RollDemand(0.5, roll_rad=0.0), 1.0)
    assert abs(q.state.roll_rad) < math.radians(1.0)


def test_battery_drains_faster_flying_than_idle() -> None:
    """Flying draws more current than sitting; voltage and charge fall."""
    idle = Quadrotor(ARDUCOPTER_DYNAMICS)
    fly(idle, None, 60.0)
    flying = airborne(ARDUCOPTER_DYNAMICS)
    full_v = flying.voltage_v
    fly(flying, HOVER, 60.0)
    assert flying.remaining < idle.remaining < 1.0
    assert flying.voltage_v < full_v
    assert flying.state.current_a > idle.state.current_a


def test_takeoff_and_landing_profiles() -> None:
    """Take-off slows onto its target; landing is fast high and slow low."""
    up = TakeoffProfile(climb_m_s=2.0, decel_m_s2=0.5)
    assert up.climb_rate_m_s(0.0, 10.0) == 2.0
    assert up.climb_rate_m_s(9.0, 10.0) == pytest.approx(1.0)
    assert up.climb_rate_m_s(10.5, 10.0) == 0.0
    down = LandingProfile(
        slow_m_s=0.7, fast_m_s=1.0, slow_below_m=5.0, fast_above_m=10.0
    )
    assert down.descent_rate_m_s(2.0) == 0.7
    assert down.descent_rate_m_s(7.5) == pytest.approx(0.85)
    assert down.descent_rate_m_s(20.0) == 1.0
    assert down.descent_rate_m_s(0.5) == 0.7  # no crawl unless asked for
    crawl = dataclasses.replace(down, crawl_m_s=0.3, crawl_below_m=1.0)
    assert crawl.descent_rate_m_s(1.01) == 0.7
    assert crawl.descent_rate_m_s(1.0) == 0.3
    assert crawl.descent_rate_m_s(0.2) == 0.3
    assert crawl.descent_rate_m_s(7.5) == pytest.approx(0.85)


def test_bad_parameters_and_steps_are_refused() -> None:
    """Non-finite or non-positive settings and dt raise ValueError."""
    with pytest.raises(ValueError, match="velocity_tau_s"):
        Dynamics(velocity_tau_s=0.0)
    with pytest.raises(ValueError, match="velocity_lag_s"):
        Dynamics(velocity_lag_s=math.nan)
    q = Quadrotor(ARDUCOPTER_DYNAMICS)
    for dt in (0.0, -1.0, math.inf):
        with pytest.raises(ValueError, match="dt_s"):
            q.step(HOVER, dt)


_demands = st.one_of(
    st.none(),
    st.builds(
        VelocityDemand,
        st.floats(-30, 30),
        st.floats(-30, 30),
        st.floats(-10, 10),
        st.floats(-5, 5),
    ),
    st.builds(
        LeanDemand,
        st.floats(-1.5, 1.5),
        st.floats(-1.5, 1.5),
        st.floats(-5, 5),
        st.floats(-10, 10),
        st.one_of(st.none(), st.floats(0.0, 1.0)),
    ),
    st.builds(
        RollDemand,
        st.floats(0.0, 1.0),
        st.floats(-10, 10),
        st.one_of(st.none(), st.floats(-4, 4)),
    ),
)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(_demands, st.integers(1, 200)), min_size=1, max_size=8))
def test_any_demand_sequence_keeps_the_state_finite_and_above_ground(
    plan: list[tuple[Demand | None, int]],
) -> None:
    """Whatever is demanded, the state stays finite and never below the ground."""
    q = airborne(ARDUCOPTER_DYNAMICS, height_m=10.0)
    for demand, steps in plan:
        for _ in range(steps):
            q.step(demand, DT)
            s = q.state
            values = (
                s.north_m,
                s.east_m,
                s.down_m,
                s.v_north_m_s,
                s.yaw_rad,
                s.roll_rad,
            )
            assert all(map(math.isfinite, values))
            assert s.down_m <= 0.0
            assert -math.pi <= s.yaw_rad < math.pi
            if not isinstance(demand, RollDemand):
                assert abs(s.pitch_rad) <= ARDUCOPTER_DYNAMICS.max_tilt_rad + 1e-9
