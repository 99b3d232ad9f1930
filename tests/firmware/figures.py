"""The figures of one recorded sequence (``flight.py``), by name.

Every figure is computed the same way for the firmware and for the built-in
simulator, from the link's own telemetry; ``None`` where it does not apply
(no flip on PX4, no mode change where the firmware keeps its mode).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

from tests.firmware.flight import Recording, TelemetrySample

__all__ = ["FIGURES", "Figure", "figures", "travelled"]

#: Slower than this for STOPPED_FOR_S counts as stopped (PX4 SIH's hover
#: wanders at up to 0.3 m/s).
STOPPED_M_S = 0.3
STOPPED_FOR_S = 1.0


@dataclass(frozen=True, slots=True)
class Figure:
    """One row of the sim-vs-firmware table.

    Attributes:
        key: the name in ``figures()`` and the JSON file.
        label: the row's text in the README.
        unit: printed after the values.
        tolerance: how far the simulator may be from the firmware
            (absolute, in ``unit``); ``None``: reported, not compared.
        digits: decimals printed.
        only: the autopilot the tolerance applies to (``None``: both); on
            the other the figure is reported, not compared.
    """

    key: str
    label: str
    unit: str
    tolerance: float | None
    digits: int = 2
    only: str | None = None

    def compared_on(self, autopilot: str) -> bool:
        """Return whether the simulator must match the firmware on ``autopilot``."""
        return self.tolerance is not None and self.only in (None, autopilot)


FIGURES = (
    Figure(
        "heartbeat_s", "first heartbeat after start (machine-dependent)", "s", 2.5, 1
    ),
    Figure("ready_s", "ready (armable) after the first heartbeat", "s", 4.0, 1),
    Figure("ground_drift_m", "height drift on the ground, ready to arming", "m", 0.6),
    Figure(
        "home_drift_m", "home altitude drift before arming (HOME_POSITION)", "m", None
    ),
    Figure("takeoff_s", "take-off 2.5 m: command to TakeoffCompleted", "s", 3.0, 1),
    Figure("takeoff_height_m", "take-off 2.5 m: height when completed", "m", 0.4),
    Figure("takeoff_climb_m_s", "take-off: fastest climb", "m/s", 0.3),
    Figure("forward_m", "2 m/s forward for 3 s: distance along the heading", "m", 0.5),
    Figure("forward_speed_m_s", "... speed after 3 s", "m/s", 0.3),
    Figure("forward_stop_s", "... zero setpoint: stopped after", "s", 0.8, 1),
    Figure("forward_stop_m", "... distance after the zero", "m", 0.6),
    Figure("left_m", "2 m/s left for 3 s: distance to the left", "m", 0.5),
    Figure("yaw_rad", "0.3 rad/s counter-clockwise for 3 s: turned", "rad", 0.1),
    Figure("climb_m", "1 m/s up for 3 s: height gained", "m", 0.5),
    Figure("climb_stop_m", "... height gained after the zero", "m", 0.25),
    Figure("stream_flies_on_s", "stream ends at 2 m/s: flies on for", "s", 0.8, 1),
    # PX4 v1.14 fails over to POSCTL, which with no RC descends blind and
    # drifts at 0.2-0.4 m/s: some runs never read "stopped" (under 0.3 m/s
    # for 1 s) before the hold. Compared on ArduCopter, reported on PX4.
    Figure("stream_stop_s", "... stopped after", "s", 1.2, 1, "ardupilot"),
    Figure(
        "stream_stop_m",
        "... distance flown after the last setpoint",
        "m",
        1.5,
        only="ardupilot",
    ),
    Figure("stream_mode_change_s", "... leaves GUIDED / OFFBOARD after", "s", 0.8, 1),
    Figure("stream_height_loss_m", "... height lost until the hold", "m", 0.6),
    Figure("hold_s", "hold: back in GUIDED / OFFBOARD after", "s", 1.5, 1),
    Figure(
        "envelope_peak_m", "Fly up at 1.2 m/s to hM, hold: peak minus hM", "m", None
    ),
    Figure("envelope_settle_m", "... height minus hM 5 s after", "m", None),
    Figure("flip_height_loss_m", "flip from GUIDED at 7.5 m: height lost", "m", 1.2),
    # PX4 SIH (MPC_LAND_SPEED 0.7, MPC_LAND_CRWL 0.3, MPC_LAND_ALT1/2/3
    # 10/5/1 m, read from the firmware): 0.48-0.65 over ten flights from
    # 7.5-9 m: 1.0-1.1 m/s above 5 m, 0.45-0.7 below, 0.2-0.35 for the last
    # metre (its height estimate reads up to 0.6 m on the ground). The
    # simulated AUTO.LAND does the same at 0.64, hence the 0.2.
    Figure("land_descent_m_s", "land: mean descent rate to touchdown", "m/s", 0.2),
    # PX4 SIH: 2.5, 4.4, 4.5, 6.6, 4.7, 4.05, 4.75 and 4.05 s (its height
    # estimate on the ground moves the touchdown; LNDMC_TRIG_TIME 1 s plus
    # the thrust winding down, then COM_DISARM_LAND 2 s); the simulator's
    # 4.8 is within 1.5 s of six of the eight: compared on ArduCopter only.
    Figure("land_disarm_s", "... touchdown to disarmed", "s", 1.5, 1, "ardupilot"),
    # Both land where they are; PX4 SIH's position estimate wanders (0.48-1.01
    # m reported on the firmware, 0.33 m on ArduCopter).
    Figure("land_offset_m", "land: touchdown from where LAND was sent", "m", 1.5),
)


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


def travelled(samples: list[TelemetrySample], yaw_rad: float) -> tuple[float, float]:
    """Return (forward, left) flown over ``samples``, from their velocities.

    Integrated velocity, not the position difference: PX4 SIH's position
    estimate wanders by half a metre a second in a hover (GPS noise), its
    velocity does not.
    """
    forward = left = 0.0
    for a, b in itertools.pairwise(samples):
        dt = b.t_s - a.t_s
        vn, ve = a.v_north_m_s, a.v_east_m_s
        forward += (vn * math.cos(yaw_rad) + ve * math.sin(yaw_rad)) * dt
        left += (vn * math.sin(yaw_rad) - ve * math.cos(yaw_rad)) * dt
    return forward, left


def _body(rec: Recording, start: str, end: str) -> tuple[float, float]:
    """Return (forward, left) flown from mark ``start`` to ``end``."""
    yaw = rec.at(rec.marks[start]).yaw_rad
    return travelled(rec.between(start, end), yaw)


def _flown_m(samples: list[TelemetrySample]) -> float:
    forward, left = travelled(samples, 0.0)
    return math.hypot(forward, left)


def _stopped_after(samples: list[TelemetrySample], t0: float) -> float | None:
    """Return how long after ``t0`` the vehicle stopped (slow for a second)."""
    since: float | None = None
    for s in samples:
        if s.speed_m_s >= STOPPED_M_S:
            since = None
        elif since is None:
            since = s.t_s
        elif s.t_s - since >= STOPPED_FOR_S:
            return since - t0
    return None


def _distance(a: TelemetrySample, b: TelemetrySample) -> float:
    return math.hypot(b.north_m - a.north_m, b.east_m - a.east_m)


def figures(rec: Recording) -> dict[str, float | None]:
    """Return every figure of ``rec`` (which must have flown to the end)."""
    m = rec.marks
    out: dict[str, float | None] = {}
    out["heartbeat_s"] = rec.heartbeat_s - rec.launched_s
    out["ready_s"] = rec.ready_wall_s - rec.heartbeat_s
    ground = [s.height_m for s in rec.between("ready", "takeoff")]
    out["ground_drift_m"] = max(ground) - min(ground) if ground else None
    # The link's HOME_POSITIONs (on the .tlog's clock) until the take-off
    # command, which arms.
    homes = [a for t, a in rec.homes_amsl_m if t < rec.unix_marks["takeoff"]]
    out["home_drift_m"] = max(homes) - min(homes) if homes else None
    out["takeoff_s"] = m["takeoff-done"] - m["takeoff"]
    out["takeoff_height_m"] = rec.at(m["takeoff-done"]).height_m
    out["takeoff_climb_m_s"] = max(
        s.v_up_m_s for s in rec.between("takeoff", "takeoff-done")
    )

    forward, _ = _body(rec, "forward", "forward-end")
    out["forward_m"] = forward
    out["forward_speed_m_s"] = rec.at(m["forward-end"]).speed_m_s
    settle = rec.between("forward-end", "left")
    out["forward_stop_s"] = _stopped_after(settle, m["forward-end"])
    out["forward_stop_m"] = _flown_m(settle)
    _, left = _body(rec, "left", "left-end")
    out["left_m"] = left
    turned = _wrap(rec.at(m["yaw-end"]).yaw_rad - rec.at(m["yaw"]).yaw_rad)
    out["yaw_rad"] = -turned  # NED yaw is clockwise positive
    top = rec.at(m["climb-end"]).height_m
    out["climb_m"] = top - rec.at(m["climb"]).height_m
    out["climb_stop_m"] = (
        max(s.height_m for s in rec.between("climb-end", "stream-end-leg")) - top
    )

    t_end = m["stream-end"]
    off = rec.between("stream-end", "hold")
    v0 = rec.at(t_end).speed_m_s
    braking = next((s.t_s for s in off if s.speed_m_s < 0.8 * v0), None)
    out["stream_flies_on_s"] = None if braking is None else braking - t_end
    out["stream_stop_s"] = _stopped_after(off, t_end)
    stop_at = t_end + (out["stream_stop_s"] or 0.0)
    out["stream_stop_m"] = (
        _flown_m([s for s in off if s.t_s <= stop_at])
        if out["stream_stop_s"] is not None
        else None
    )
    guided = rec.at(t_end).mode
    change = next((s.t_s for s in off if s.mode != guided), None)
    out["stream_mode_change_s"] = None if change is None else change - t_end
    out["stream_height_loss_m"] = rec.at(t_end).height_m - min(
        s.height_m for s in rec.between("stream-end", "hold-done")
    )
    out["hold_s"] = m["hold-done"] - m["hold"]

    top = rec.envelope_top_m
    out["envelope_peak_m"] = (
        max(s.height_m for s in rec.between("envelope", "envelope-end")) - top
    )
    out["envelope_settle_m"] = rec.at(m["envelope-end"]).height_m - top
    flip = rec.between("flip", "land")
    out["flip_height_loss_m"] = (
        rec.at(m["flip"]).height_m - min(s.height_m for s in flip)
        if rec.target.autopilot.value == "ardupilot"
        else None
    )
    landing = rec.between("land")
    # Touchdown: low and no longer descending (PX4's height estimate on the
    # ground may read up to 0.4 m).
    down = next(
        (s for s in landing if s.height_m < 0.5 and s.v_up_m_s > -0.15),
        next((s for s in landing if not s.airborne), None),
    )
    disarmed = next((s for s in landing if not s.armed), None)
    start = rec.at(m["land"])
    out["land_descent_m_s"] = (
        None
        if down is None
        else (start.height_m - down.height_m) / (down.t_s - start.t_s)
    )
    out["land_disarm_s"] = (
        None if down is None or disarmed is None else disarmed.t_s - down.t_s
    )
    # The last armed sample: once disarmed, PX4 moves its home with the
    # vehicle, and positions are relative to home.
    touchdown = [s for s in rec.between("land") if s.armed][-1]
    out["land_offset_m"] = _distance(rec.at(m["land"]), touchdown)
    return out
