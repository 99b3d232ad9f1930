"""A quadrotor as a point mass with first-order controller responses.

Pure and ``dt``-stepped: :meth:`Quadrotor.step` advances the state by the
``dt_s`` it is given and reads no clock. The model is what a flight stack's
controllers make the airframe do, not rotor aerodynamics:

* a :class:`VelocityDemand` (GUIDED, OFFBOARD, AUTO modes) is tracked by a
  first-order lag after an optional dead time, with an optional slow second
  stage (PX4's velocity integrator catching up), a separate braking time
  constant, and limits on acceleration (from the maximum tilt) and speed;
* a :class:`LeanDemand` (ArduCopter's ALT_HOLD, STABILIZE, LOITER sticks)
  sets lean angles; the vehicle accelerates along the lean and drifts with
  the wind; height follows a climb-rate demand or a raw throttle;
* a :class:`RollDemand` (ArduCopter's FLIP stages) commands a body roll rate
  or a roll angle with a raw throttle; thrust follows the roll, so the
  vehicle falls while inverted;
* ``None`` is motors off: the vehicle sits on the ground or falls.

Frames: local NED with the origin at home on the ground (``down_m`` is
negative in flight); yaw is the NED heading, clockwise positive; body x is
forward, body y right. :class:`TakeoffProfile` and :class:`LandingProfile`
give the vertical speeds an autopilot commands for take-off and landing.

The time constants per flight stack (:data:`ARDUCOPTER_DYNAMICS`,
:data:`PX4_DYNAMICS`) are tuned so the figures measured on the real SITLs
(``FIRMWARE-NOTES.md``) come out: 2 m/s body-forward for 3 s from a hover
covers 4.2-4.3 m (ArduCopter) and 3.5-4.0 m (PX4); 0.3 rad/s of yaw rate for
3 s turns 0.86-0.87 rad (ArduCopter) and 0.68-0.72 rad (PX4).
"""

from __future__ import annotations

import math
import random
from collections import deque
from dataclasses import dataclass

__all__ = [
    "ARDUCOPTER_DYNAMICS",
    "GRAVITY_M_S2",
    "PX4_DYNAMICS",
    "BatteryModel",
    "Demand",
    "Dynamics",
    "Environment",
    "LandingProfile",
    "LeanDemand",
    "Observation",
    "Quadrotor",
    "RollDemand",
    "TakeoffProfile",
    "VehicleState",
    "VelocityDemand",
    "wrap_pi",
]

GRAVITY_M_S2 = 9.80665


def wrap_pi(angle_rad: float) -> float:
    """Return ``angle_rad`` wrapped to [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def _approach(value: float, target: float, dt_s: float, tau_s: float) -> float:
    """Move ``value`` toward ``target`` as a first-order lag (exact for any dt)."""
    if tau_s <= 0.0:
        return target
    return target + (value - target) * math.exp(-dt_s / tau_s)


@dataclass(frozen=True, slots=True)
class Dynamics:
    """How one flight stack's controllers make the airframe respond.

    Attributes:
        velocity_lag_s: dead time before a horizontal velocity demand starts
            to act (ArduCopter's jerk-limited input shaping looks like this).
        velocity_tau_s: time constant of the horizontal velocity response.
        velocity_slow_fraction: the share of a velocity step that arrives
            only through a slow second stage (0 for none).
        velocity_slow_tau_s: time constant of that slow stage.
        brake_tau_s: time constant when the demanded speed is below the
            current one (braking, holding).
        climb_tau_s: time constant of the vertical velocity response.
        yaw_rate_tau_s: time constant of the yaw-rate response.
        roll_rate_tau_s: time constant of the body roll-rate response (flips).
        attitude_tau_s: time constant of lean angles toward their target.
        max_accel_m_s2: acceleration limit, horizontal and vertical.
        max_tilt_rad: lean-angle limit outside flips.
        max_speed_m_s: horizontal speed limit.
        max_climb_m_s: climb-rate limit.
        max_descent_m_s: descent-rate limit (velocity demands).
        max_yaw_rate_rad_s: yaw-rate limit.
        spool_up_s: motors must have run this long before the vehicle lifts.
        hover_throttle: the throttle (0..1) that balances gravity when level.
        drag_per_s: how fast velocity relaxes toward the wind when nothing
            controls it (lean modes, flips, falling).
    """

    velocity_lag_s: float = 0.0
    velocity_tau_s: float = 0.5
    velocity_slow_fraction: float = 0.0
    velocity_slow_tau_s: float = 8.0
    brake_tau_s: float = 0.45
    climb_tau_s: float = 0.4
    yaw_rate_tau_s: float = 0.12
    roll_rate_tau_s: float = 0.11
    attitude_tau_s: float = 0.08
    max_accel_m_s2: float = 5.0
    max_tilt_rad: float = math.radians(30.0)
    max_speed_m_s: float = 12.0
    max_climb_m_s: float = 2.5
    max_descent_m_s: float = 2.5
    max_yaw_rate_rad_s: float = math.radians(200.0)
    spool_up_s: float = 0.5
    hover_throttle: float = 0.35
    drag_per_s: float = 0.3

    def __post_init__(self) -> None:
        for name in (
            "velocity_lag_s",
            "velocity_slow_fraction",
            "drag_per_s",
            "spool_up_s",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {value}")
        for name in (
            "velocity_tau_s",
            "velocity_slow_tau_s",
            "brake_tau_s",
            "climb_tau_s",
            "yaw_rate_tau_s",
            "roll_rate_tau_s",
            "attitude_tau_s",
            "max_accel_m_s2",
            "max_tilt_rad",
            "max_speed_m_s",
            "max_climb_m_s",
            "max_descent_m_s",
            "max_yaw_rate_rad_s",
            "hover_throttle",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")
        if self.velocity_slow_fraction >= 1.0:
            raise ValueError("velocity_slow_fraction must be < 1")
        if self.hover_throttle >= 1.0 or self.max_tilt_rad >= math.pi / 2:
            raise ValueError("hover_throttle must be < 1 and max_tilt_rad < pi/2")


#: ArduCopter 4.7 (default copter parameters): 2 m/s for 3 s covers 4.26 m;
#: yaw rate 0.3 rad/s for 3 s turns 0.865 rad; braking after GUID_TIMEOUT
#: starts 0.35 s after the timeout and is under 0.2 m/s about 1 s later.
ARDUCOPTER_DYNAMICS = Dynamics(
    velocity_lag_s=0.35,
    velocity_tau_s=0.525,
    brake_tau_s=0.45,
    climb_tau_s=0.3,
    yaw_rate_tau_s=0.117,
    max_accel_m_s2=5.0,
    max_tilt_rad=math.radians(30.0),
    max_climb_m_s=2.5,
    max_descent_m_s=2.5,
    # NAV_TAKEOFF: the climb starts 2.4-2.6 s after arming (motors spool up).
    spool_up_s=2.4,
    # Lower than MOT_THST_HOVER's 0.35: with FLIP_THR_INC/DEC this reproduces
    # the measured flip (inverted at 0.56 s, level at 1.23 s, 3.9 m lost).
    hover_throttle=0.26,
)

#: PX4 1.14 with the SIH quadrotor: 2 m/s for 3 s covers 3.59 m and the
#: vehicle is still near 1.5 m/s after 3 s; yaw rate 0.3 rad/s for 3 s turns
#: 0.70 rad.
PX4_DYNAMICS = Dynamics(
    # After 2 m/s forward for 3 s, a zero setpoint: 1.4-2 m more, stopped
    # after 1.1-1.6 s (PX4 v1.14 SITL, tests/firmware): a delay, then braking.
    velocity_lag_s=0.2,
    velocity_tau_s=0.2,
    velocity_slow_fraction=0.36,
    velocity_slow_tau_s=8.0,
    brake_tau_s=0.7,
    # 1 m/s up for 3 s: 2.5-2.6 m, then 0.5 m more after a zero setpoint.
    climb_tau_s=0.35,
    yaw_rate_tau_s=0.674,
    max_accel_m_s2=5.0,
    max_tilt_rad=math.radians(45.0),
    max_climb_m_s=3.0,
    max_descent_m_s=1.5,
    # COM_SPOOLUP_TIME plus the land detector: take-off 1.4 s after arming.
    spool_up_s=1.4,
    hover_throttle=0.5,
)


@dataclass(frozen=True, slots=True)
class BatteryModel:
    """A LiPo pack that drains with the current the motors draw.

    Attributes:
        capacity_mah: usable capacity.
        cells: cells in series.
        full_cell_v: open-circuit volts per cell when full.
        empty_cell_v: open-circuit volts per cell when empty.
        internal_resistance_ohm: voltage sag per ampere.
        idle_current_a: the current with the motors off.
        spin_current_a: the current with the motors spinning on the ground.
        hover_current_a: the current in a hover.
    """

    capacity_mah: float = 5000.0
    cells: int = 4
    full_cell_v: float = 4.2
    empty_cell_v: float = 3.5
    internal_resistance_ohm: float = 0.02
    idle_current_a: float = 0.6
    spin_current_a: float = 3.0
    hover_current_a: float = 15.0


@dataclass(frozen=True, slots=True)
class Environment:
    """Wind and sensor noise; all zero by default (a still, exact world).

    Attributes:
        wind_north_m_s: steady wind toward the north.
        wind_east_m_s: steady wind toward the east.
        gust_m_s: standard deviation of the gusts (an Ornstein-Uhlenbeck
            process per horizontal axis).
        gust_tau_s: correlation time of the gusts.
        position_noise_m: standard deviation added to observed positions.
        velocity_noise_m_s: standard deviation added to observed velocities.
        attitude_noise_rad: standard deviation added to observed angles.
        seed: seeds the gusts and the noise, so runs repeat exactly.
    """

    wind_north_m_s: float = 0.0
    wind_east_m_s: float = 0.0
    gust_m_s: float = 0.0
    gust_tau_s: float = 2.0
    position_noise_m: float = 0.0
    velocity_noise_m_s: float = 0.0
    attitude_noise_rad: float = 0.0
    seed: int = 0


@dataclass(frozen=True, slots=True)
class VelocityDemand:
    """Fly this NED velocity and yaw rate (position-controlled modes)."""

    north_m_s: float
    east_m_s: float
    down_m_s: float
    yaw_rate_rad_s: float = 0.0


@dataclass(frozen=True, slots=True)
class LeanDemand:
    """Hold these lean angles (attitude modes with the pilot's sticks).

    ``throttle`` (0..1) drives the thrust directly when given; otherwise the
    height follows ``down_m_s`` (ALT_HOLD's climb-rate controller).
    """

    roll_rad: float
    pitch_rad: float
    yaw_rate_rad_s: float
    down_m_s: float = 0.0
    throttle: float | None = None


@dataclass(frozen=True, slots=True)
class RollDemand:
    """Roll at ``roll_rate_rad_s``, or toward ``roll_rad``, at ``throttle``.

    With ``roll_rad`` given, the rate is the one that stops at the target
    under ``max_accel_rad_s2``, limited to ``max_rate_rad_s`` (an attitude
    controller with acceleration limits); otherwise the body roll rate
    follows ``roll_rate_rad_s``. Pitch and yaw rate are held at zero.
    """

    throttle: float
    roll_rate_rad_s: float = 0.0
    roll_rad: float | None = None
    max_rate_rad_s: float = math.radians(400.0)
    max_accel_rad_s2: float = math.radians(1100.0)


Demand = VelocityDemand | LeanDemand | RollDemand


@dataclass(slots=True)
class VehicleState:
    """The true state (mutable; owned by one :class:`Quadrotor`)."""

    time_s: float = 0.0
    north_m: float = 0.0
    east_m: float = 0.0
    down_m: float = 0.0
    v_north_m_s: float = 0.0
    v_east_m_s: float = 0.0
    v_down_m_s: float = 0.0
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    yaw_rad: float = 0.0
    roll_rate_rad_s: float = 0.0
    pitch_rate_rad_s: float = 0.0
    yaw_rate_rad_s: float = 0.0
    on_ground: bool = True
    motors_s: float = 0.0
    used_mah: float = 0.0
    current_a: float = 0.0

    @property
    def height_m(self) -> float:
        """Return the height above home."""
        return -self.down_m

    @property
    def ground_speed_m_s(self) -> float:
        """Return the horizontal speed."""
        return math.hypot(self.v_north_m_s, self.v_east_m_s)


@dataclass(frozen=True, slots=True)
class Observation:
    """What the vehicle's sensors report: the true state plus noise."""

    time_s: float
    north_m: float
    east_m: float
    down_m: float
    v_north_m_s: float
    v_east_m_s: float
    v_down_m_s: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    roll_rate_rad_s: float
    pitch_rate_rad_s: float
    yaw_rate_rad_s: float
    on_ground: bool
    voltage_v: float
    current_a: float
    remaining: float

    @property
    def height_m(self) -> float:
        """Return the height above home."""
        return -self.down_m


@dataclass(frozen=True, slots=True)
class TakeoffProfile:
    """The climb an autopilot commands to reach a take-off height.

    The climb rate is limited by ``climb_m_s`` and by a deceleration of
    ``decel_m_s2`` so the vehicle stops at the target: ``min(climb_m_s,
    sqrt(2 * decel_m_s2 * remaining))``.
    """

    climb_m_s: float
    decel_m_s2: float

    def climb_rate_m_s(self, height_m: float, target_m: float) -> float:
        """Return the climb rate (up positive) at ``height_m``."""
        remaining = target_m - height_m
        if remaining <= 0.0:
            return 0.0
        return min(self.climb_m_s, math.sqrt(2.0 * self.decel_m_s2 * remaining))


@dataclass(frozen=True, slots=True)
class LandingProfile:
    """The descent an autopilot commands to land.

    ``fast_m_s`` above ``fast_above_m``, ``slow_m_s`` below ``slow_below_m``,
    interpolated linearly between (PX4's MPC_LAND_ALT1/ALT2; ArduCopter's
    LAND_ALT_LOW has both heights equal); ``crawl_m_s``, if given, below
    ``crawl_below_m`` (PX4's MPC_LAND_CRWL below MPC_LAND_ALT3, which it
    applies only with a distance to the ground measured: the simulator's
    ground is flat and its height exact).
    """

    slow_m_s: float
    fast_m_s: float
    slow_below_m: float
    fast_above_m: float
    crawl_m_s: float | None = None
    crawl_below_m: float = 0.0

    def descent_rate_m_s(self, height_m: float) -> float:
        """Return the descent rate (down positive) at ``height_m``."""
        if self.crawl_m_s is not None and height_m <= self.crawl_below_m:
            return self.crawl_m_s
        if height_m <= self.slow_below_m:
            return self.slow_m_s
        if height_m >= self.fast_above_m:
            return self.fast_m_s
        span = self.fast_above_m - self.slow_below_m
        share = (height_m - self.slow_below_m) / span
        return self.slow_m_s + share * (self.fast_m_s - self.slow_m_s)


class Quadrotor:
    """One simulated vehicle; :meth:`step` it with a demand and a ``dt``."""

    def __init__(
        self,
        dynamics: Dynamics,
        battery: BatteryModel | None = None,
        environment: Environment | None = None,
    ) -> None:
        """Put the vehicle on the ground at home, motors off, battery full."""
        self.dynamics = dynamics
        self.battery = battery or BatteryModel()
        self.environment = environment or Environment()
        self.state = VehicleState()
        self._rng = random.Random(self.environment.seed)
        # Demanded (north, east) velocities with their times: the dead time.
        self._lag_line: deque[tuple[float, float, float]] = deque()
        self._slow_n = 0.0
        self._slow_e = 0.0
        self._gust_n = 0.0
        self._gust_e = 0.0

    @property
    def remaining(self) -> float:
        """Return the battery's remaining charge, 0..1."""
        used = self.state.used_mah / self.battery.capacity_mah
        return min(1.0, max(0.0, 1.0 - used))

    @property
    def voltage_v(self) -> float:
        """Return the battery's terminal voltage under the present load."""
        b = self.battery
        cell = b.empty_cell_v + (b.full_cell_v - b.empty_cell_v) * self.remaining
        return max(
            0.0, b.cells * cell - self.state.current_a * b.internal_resistance_ohm
        )

    def place(
        self,
        north_m: float = 0.0,
        east_m: float = 0.0,
        down_m: float = 0.0,
        yaw_rad: float = 0.0,
    ) -> None:
        """Put the vehicle at rest at a position (tests start mid-air this way)."""
        s = self.state
        s.north_m, s.east_m, s.down_m = north_m, east_m, min(0.0, down_m)
        s.v_north_m_s = s.v_east_m_s = s.v_down_m_s = 0.0
        s.roll_rad = s.pitch_rad = 0.0
        s.roll_rate_rad_s = s.pitch_rate_rad_s = s.yaw_rate_rad_s = 0.0
        s.yaw_rad = wrap_pi(yaw_rad)
        s.on_ground = s.down_m >= 0.0
        if not s.on_ground:
            s.motors_s = self.dynamics.spool_up_s
        self._lag_line.clear()
        self._slow_n = self._slow_e = 0.0

    def step(self, demand: Demand | None, dt_s: float) -> None:
        """Advance the state by ``dt_s`` under ``demand`` (``None``: motors off).

        Raises:
            ValueError: ``dt_s`` is not a positive finite number.
        """
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ValueError(f"dt_s must be finite and > 0, got {dt_s}")
        s = self.state
        d = self.dynamics
        s.time_s += dt_s
        s.motors_s = s.motors_s + dt_s if demand is not None else 0.0
        self._update_gusts(dt_s)
        if not isinstance(demand, VelocityDemand):
            self._lag_line.clear()
            self._slow_n = self._slow_e = 0.0
        if isinstance(demand, VelocityDemand):
            a_down = self._velocity_mode(demand, dt_s)
        elif isinstance(demand, LeanDemand):
            a_down = self._lean_mode(demand, dt_s)
        elif isinstance(demand, RollDemand):
            a_down = self._roll_mode(demand, dt_s)
        else:
            a_down = self._motors_off(dt_s)
        self._integrate_vertical(a_down, dt_s)
        s.north_m += s.v_north_m_s * dt_s
        s.east_m += s.v_east_m_s * dt_s
        s.yaw_rad = wrap_pi(s.yaw_rad + s.yaw_rate_rad_s * dt_s)
        self._ground_contact(demand is not None and s.motors_s >= d.spool_up_s)
        self._drain(demand is not None, dt_s)

    def observe(self) -> Observation:
        """Return the sensors' view: the state plus the configured noise."""
        s = self.state
        e = self.environment
        g = self._rng.gauss

        def noisy(value: float, sigma: float) -> float:
            return value + g(0.0, sigma) if sigma > 0.0 else value

        pn, vn, an = e.position_noise_m, e.velocity_noise_m_s, e.attitude_noise_rad
        return Observation(
            time_s=s.time_s,
            north_m=noisy(s.north_m, pn),
            east_m=noisy(s.east_m, pn),
            down_m=noisy(s.down_m, pn) if not s.on_ground else s.down_m,
            v_north_m_s=noisy(s.v_north_m_s, vn),
            v_east_m_s=noisy(s.v_east_m_s, vn),
            v_down_m_s=noisy(s.v_down_m_s, vn),
            roll_rad=wrap_pi(noisy(s.roll_rad, an)),
            pitch_rad=noisy(s.pitch_rad, an),
            yaw_rad=wrap_pi(noisy(s.yaw_rad, an)),
            roll_rate_rad_s=s.roll_rate_rad_s,
            pitch_rate_rad_s=s.pitch_rate_rad_s,
            yaw_rate_rad_s=s.yaw_rate_rad_s,
            on_ground=s.on_ground,
            voltage_v=self.voltage_v,
            current_a=s.current_a,
            remaining=self.remaining,
        )

    # -- the modes ---------------------------------------------------------

    def _velocity_mode(self, demand: VelocityDemand, dt_s: float) -> float:
        s = self.state
        d = self.dynamics
        tn, te = _clamp_norm(demand.north_m_s, demand.east_m_s, d.max_speed_m_s)
        line = self._lag_line
        if not line:
            # Entering velocity control: until the dead time has passed, the
            # vehicle keeps doing what it was doing.
            line.append(
                (s.time_s - d.velocity_lag_s - dt_s, s.v_north_m_s, s.v_east_m_s)
            )
        line.append((s.time_s, tn, te))
        while len(line) >= 2 and line[1][0] <= s.time_s - d.velocity_lag_s:
            line.popleft()
        _, tn, te = line[0]
        slow = d.velocity_slow_fraction
        if slow > 0.0:
            want_n, want_e = slow * tn, slow * te
            braking = math.hypot(want_n, want_e) < math.hypot(
                self._slow_n, self._slow_e
            )
            tau = d.brake_tau_s if braking else d.velocity_slow_tau_s
            self._slow_n = _approach(self._slow_n, want_n, dt_s, tau)
            self._slow_e = _approach(self._slow_e, want_e, dt_s, tau)
        ref_n = (1.0 - slow) * tn + self._slow_n
        ref_e = (1.0 - slow) * te + self._slow_e
        speed = s.ground_speed_m_s
        tau = (
            d.brake_tau_s
            if math.hypot(ref_n, ref_e) < speed - 1e-9
            else d.velocity_tau_s
        )
        new_n = _approach(s.v_north_m_s, ref_n, dt_s, tau)
        new_e = _approach(s.v_east_m_s, ref_e, dt_s, tau)
        a_max = min(d.max_accel_m_s2, GRAVITY_M_S2 * math.tan(d.max_tilt_rad))
        an, ae = _clamp_norm(
            (new_n - s.v_north_m_s) / dt_s, (new_e - s.v_east_m_s) / dt_s, a_max
        )
        # Gusts push; the controller cancels the steady wind (its integrator).
        an += d.drag_per_s * self._gust_n
        ae += d.drag_per_s * self._gust_e
        if not s.on_ground:
            s.v_north_m_s += an * dt_s
            s.v_east_m_s += ae * dt_s
        # Lean into the acceleration and against the wind's drag.
        e = self.environment
        thrust_n = an - d.drag_per_s * (e.wind_north_m_s - s.v_north_m_s)
        thrust_e = ae - d.drag_per_s * (e.wind_east_m_s - s.v_east_m_s)
        fwd, right = _to_body(thrust_n, thrust_e, s.yaw_rad)
        self._lean_toward(
            math.atan2(right, GRAVITY_M_S2), -math.atan2(fwd, GRAVITY_M_S2), dt_s
        )
        self._yaw_rate_toward(demand.yaw_rate_rad_s, dt_s)
        return self._climb_accel(demand.down_m_s, dt_s)

    def _lean_mode(self, demand: LeanDemand, dt_s: float) -> float:
        s = self.state
        self._lean_toward(demand.roll_rad, demand.pitch_rad, dt_s)
        fwd = GRAVITY_M_S2 * math.tan(-s.pitch_rad)
        right = GRAVITY_M_S2 * math.tan(s.roll_rad)
        self._drift(*_to_ned(fwd, right, s.yaw_rad), dt_s)
        self._yaw_rate_toward(demand.yaw_rate_rad_s, dt_s)
        if demand.throttle is not None:
            return self._thrust_accel(demand.throttle)
        return self._climb_accel(demand.down_m_s, dt_s)

    def _roll_mode(self, demand: RollDemand, dt_s: float) -> float:
        s = self.state
        d = self.dynamics
        if demand.roll_rad is None:
            rate = demand.roll_rate_rad_s
        else:
            error = wrap_pi(demand.roll_rad - s.roll_rad)
            stop = math.sqrt(2.0 * demand.max_accel_rad_s2 * abs(error))
            rate = math.copysign(min(demand.max_rate_rad_s, stop), error)
        s.roll_rate_rad_s = _approach(s.roll_rate_rad_s, rate, dt_s, d.roll_rate_tau_s)
        s.roll_rad = wrap_pi(s.roll_rad + s.roll_rate_rad_s * dt_s)
        s.pitch_rad = _approach(s.pitch_rad, 0.0, dt_s, d.attitude_tau_s)
        s.pitch_rate_rad_s = 0.0
        self._yaw_rate_toward(0.0, dt_s)
        thrust = GRAVITY_M_S2 * max(0.0, demand.throttle) / d.hover_throttle
        right = thrust * math.sin(s.roll_rad)
        self._drift(*_to_ned(0.0, right, s.yaw_rad), dt_s)
        return self._thrust_accel(demand.throttle)

    def _motors_off(self, dt_s: float) -> float:
        s = self.state
        if s.on_ground:
            return 0.0
        self._drift(0.0, 0.0, dt_s)
        self._yaw_rate_toward(0.0, dt_s)
        return GRAVITY_M_S2

    # -- pieces ------------------------------------------------------------

    def _lean_toward(self, roll_rad: float, pitch_rad: float, dt_s: float) -> None:
        s = self.state
        d = self.dynamics
        tilt = d.max_tilt_rad
        roll_t = max(-tilt, min(tilt, roll_rad))
        pitch_t = max(-tilt, min(tilt, pitch_rad))
        old_roll, old_pitch = s.roll_rad, s.pitch_rad
        s.roll_rad = _approach(wrap_pi(s.roll_rad), roll_t, dt_s, d.attitude_tau_s)
        s.pitch_rad = _approach(s.pitch_rad, pitch_t, dt_s, d.attitude_tau_s)
        s.roll_rate_rad_s = wrap_pi(s.roll_rad - old_roll) / dt_s
        s.pitch_rate_rad_s = (s.pitch_rad - old_pitch) / dt_s

    def _yaw_rate_toward(self, rate_rad_s: float, dt_s: float) -> None:
        s = self.state
        d = self.dynamics
        limit = d.max_yaw_rate_rad_s
        target = max(-limit, min(limit, rate_rad_s))
        if s.on_ground:
            s.yaw_rate_rad_s = 0.0
            return
        s.yaw_rate_rad_s = _approach(s.yaw_rate_rad_s, target, dt_s, d.yaw_rate_tau_s)

    def _drift(self, a_north: float, a_east: float, dt_s: float) -> None:
        """Accelerate by thrust, with drag toward the (gusting) wind."""
        s = self.state
        if s.on_ground:
            return
        e = self.environment
        drag = self.dynamics.drag_per_s
        wind_n = e.wind_north_m_s + self._gust_n
        wind_e = e.wind_east_m_s + self._gust_e
        s.v_north_m_s += (a_north + drag * (wind_n - s.v_north_m_s)) * dt_s
        s.v_east_m_s += (a_east + drag * (wind_e - s.v_east_m_s)) * dt_s

    def _climb_accel(self, down_m_s: float, dt_s: float) -> float:
        """Return the down acceleration that tracks a climb-rate demand."""
        s = self.state
        d = self.dynamics
        target = max(-d.max_climb_m_s, min(d.max_descent_m_s, down_m_s))
        new = _approach(s.v_down_m_s, target, dt_s, d.climb_tau_s)
        a = (new - s.v_down_m_s) / dt_s
        return max(-d.max_accel_m_s2, min(d.max_accel_m_s2, a))

    def _thrust_accel(self, throttle: float) -> float:
        """Return the down acceleration of a raw throttle at the present attitude."""
        s = self.state
        ratio = max(0.0, throttle) / self.dynamics.hover_throttle
        up = GRAVITY_M_S2 * ratio * math.cos(s.roll_rad) * math.cos(s.pitch_rad)
        return GRAVITY_M_S2 - up

    def _integrate_vertical(self, a_down: float, dt_s: float) -> None:
        s = self.state
        if s.on_ground and a_down >= 0.0:
            return
        s.v_down_m_s += a_down * dt_s
        s.down_m += s.v_down_m_s * dt_s

    def _ground_contact(self, spooled: bool) -> None:
        s = self.state
        if s.down_m < 0.0 and (spooled or not s.on_ground):
            s.on_ground = False
            return
        # On (or back on) the ground: it stops there.
        s.down_m = 0.0
        s.v_north_m_s = s.v_east_m_s = s.v_down_m_s = 0.0
        s.roll_rad = s.pitch_rad = 0.0
        s.roll_rate_rad_s = s.pitch_rate_rad_s = s.yaw_rate_rad_s = 0.0
        s.on_ground = True
        self._lag_line.clear()
        self._slow_n = self._slow_e = 0.0

    def _update_gusts(self, dt_s: float) -> None:
        e = self.environment
        if e.gust_m_s <= 0.0:
            return
        decay = math.exp(-dt_s / e.gust_tau_s)
        spread = e.gust_m_s * math.sqrt(1.0 - decay * decay)
        self._gust_n = self._gust_n * decay + self._rng.gauss(0.0, spread)
        self._gust_e = self._gust_e * decay + self._rng.gauss(0.0, spread)

    def _drain(self, motors: bool, dt_s: float) -> None:
        s = self.state
        b = self.battery
        if not motors:
            s.current_a = b.idle_current_a
        elif s.on_ground:
            s.current_a = b.spin_current_a
        else:
            tilt = math.cos(s.roll_rad) * math.cos(s.pitch_rad)
            load = 1.0 / max(0.3, abs(tilt))
            s.current_a = b.hover_current_a * load**1.5
        s.used_mah += s.current_a * dt_s / 3.6


def _clamp_norm(x: float, y: float, limit: float) -> tuple[float, float]:
    norm = math.hypot(x, y)
    if norm <= limit or norm == 0.0:
        return x, y
    k = limit / norm
    return x * k, y * k


def _to_body(north: float, east: float, yaw_rad: float) -> tuple[float, float]:
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return north * c + east * s, -north * s + east * c


def _to_ned(forward: float, right: float, yaw_rad: float) -> tuple[float, float]:
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return forward * c - right * s, forward * s + right * c
