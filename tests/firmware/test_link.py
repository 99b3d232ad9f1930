"""The VehicleLink contract on real firmware: ArduCopter 4.7 and PX4 v1.14 SITL.

One recorded flight per backend and firmware (``conftest.recordings``, all
flown at once); each test checks one clause of the contract against what
the link and the firmware did. The bounds are the firmware's behaviour as
FIRMWARE-NOTES.md measured it, widened for PX4 SIH's position noise (its
hover wanders by half a metre) and a shared machine.
"""

from __future__ import annotations

import pytest

from tests.firmware.conftest import FIRMWARE_TARGETS, flown
from tests.firmware.figures import figures, travelled
from tests.firmware.flight import TAKEOFF_M, Recording, Target
from wristlinkd.adapters.vehicle.base import Autopilot
from wristlinkd.core.events import (
    CommandRejected,
    FlipCompleted,
    FlipFailed,
    LandingCompleted,
    TakeoffCompleted,
    TakeoffFailed,
    VehicleLinkLost,
)

pytestmark = [pytest.mark.firmware, pytest.mark.slow, pytest.mark.timeout(420)]


@pytest.fixture(params=FIRMWARE_TARGETS, ids=lambda t: t.id)
def rec(request: pytest.FixtureRequest, recordings: dict[str, Recording]) -> Recording:
    """The recorded flight of one backend on one firmware."""
    target: Target = request.param
    return recordings[target.id]


def _px4(rec: Recording) -> bool:
    return rec.target.autopilot is Autopilot.PX4


def _guided(rec: Recording) -> str:
    return "OFFBOARD" if _px4(rec) else "GUIDED"


def test_the_whole_sequence_flies(rec: Recording) -> None:
    """Every step of the sequence happened (the other tests say how well)."""
    flown(rec)
    assert rec.status is not None
    assert rec.status.system_id == rec.system_id
    assert not rec.of(VehicleLinkLost)


def test_connects_within_seconds(rec: Recording) -> None:
    """The first heartbeat arrives within 5 s of starting the firmware."""
    flown(rec)
    assert 0.5 < figures(rec)["heartbeat_s"] < 5.0  # type: ignore[operator]


def test_readiness_waits_for_the_firmware(rec: Recording) -> None:
    """Take-off is refused while the firmware cannot arm; ready when it can.

    ArduCopter: "waiting for position" for ~41 s (its EKF); PX4: "waiting
    for pre-arm checks" for 7-9 s.
    """
    flown(rec)
    early = rec.early_takeoff
    assert isinstance(early, TakeoffFailed), early
    reason = "waiting for pre-arm checks" if _px4(rec) else "waiting for position"
    assert early.reason == f"vehicle not ready: {reason}"
    ready_s = figures(rec)["ready_s"]
    assert ready_s is not None
    assert (4.0 < ready_s < 15.0) if _px4(rec) else (35.0 < ready_s < 60.0)


def test_takeoff_is_confirmed_by_the_firmware(rec: Recording) -> None:
    """TakeoffCompleted comes once, airborne and no longer climbing, then GUIDED.

    PX4 ends its AUTO.TAKEOFF within NAV_MC_ALT_RAD of the altitude and sets
    home again when it lifts off: it hovers 0.4-1 m below the request.
    """
    flown(rec)
    done = rec.of(TakeoffCompleted)
    assert len(done) == 1
    at = rec.at(rec.marks["takeoff-done"])
    assert at.airborne
    assert abs(at.v_up_m_s) < 0.35
    low = TAKEOFF_M - 1.2 if _px4(rec) else TAKEOFF_M - 0.3
    assert low <= done[0].height_m <= TAKEOFF_M + 0.5
    modes = [s.mode for s in rec.between("takeoff", "takeoff-done")]
    if _px4(rec):
        assert "AUTO.TAKEOFF" in modes
        assert modes[-1] == "AUTO.LOITER"
    after = rec.between("takeoff-done", "forward")
    assert after[-1].mode == _guided(rec)


def _body(rec: Recording, leg: str) -> tuple[float, float]:
    start = rec.at(rec.marks[leg]).yaw_rad
    return travelled(rec.between(leg, f"{leg}-end"), start)


def test_body_frame_velocity(rec: Recording) -> None:
    """2 m/s forward / left for 3 s moves 2.5-5 m along the vehicle's own axes.

    From the vehicle's velocity (PX4 SIH's position estimate wanders). A
    frame error would put the motion 1.6 rad off the axis.
    """
    flown(rec)
    off = 0.35
    forward, side = _body(rec, "forward")
    assert 2.5 < forward < 5.5
    assert abs(side) < off * forward
    ahead, left = _body(rec, "left")
    assert 2.5 < left < 5.5
    assert abs(ahead) < off * left


def test_yaw_rate(rec: Recording) -> None:
    """0.3 rad/s counter-clockwise for 3 s turns 0.55-1.0 rad that way."""
    flown(rec)
    turned = figures(rec)["yaw_rad"]
    assert turned is not None
    assert 0.55 < turned < 1.0


def test_climb_rate(rec: Recording) -> None:
    """1 m/s up for 3 s climbs 1.5-3.5 m."""
    flown(rec)
    climbed = figures(rec)["climb_m"]
    assert climbed is not None
    assert 1.5 < climbed < 3.5


def test_zero_setpoint_stops_it(rec: Recording) -> None:
    """After every leg a zero setpoint stops the vehicle within 3 s."""
    flown(rec)
    for leg, nxt in (("forward", "left"), ("left", "yaw"), ("climb", "stream-end-leg")):
        settle = [s for s in rec.between(f"{leg}-end", nxt)]
        assert settle[-1].speed_m_s < 0.4, leg
        assert abs(settle[-1].v_up_m_s) < 0.3, leg
    assert figures(rec)["forward_stop_s"] is not None


def test_the_setpoints_are_followed(rec: Recording) -> None:
    """The silent-stop guard never fired: the firmware followed every setpoint."""
    flown(rec)
    assert not [e for e in rec.of(CommandRejected) if e.command == "setpoint"]


def test_when_the_stream_ends(rec: Recording) -> None:
    """ArduCopter flies on ~3.4 s, brakes, stays GUIDED; PX4 fails over in ~1.1 s."""
    flown(rec)
    f = figures(rec)
    if _px4(rec):
        assert f["stream_mode_change_s"] is not None
        assert 0.8 < f["stream_mode_change_s"] < 2.5
    else:
        assert f["stream_mode_change_s"] is None
        assert f["stream_flies_on_s"] is not None
        assert 2.8 < f["stream_flies_on_s"] < 4.5
        assert f["stream_stop_s"] is not None
        assert f["stream_stop_s"] < 6.0


def test_hold_takes_control_back(rec: Recording) -> None:
    """Hold switches back to GUIDED / OFFBOARD and the vehicle stays put."""
    flown(rec)
    done = rec.marks["hold-done"]
    hold = [s for s in rec.between("hold-done", "flip-climb") if s.t_s > done + 0.2]
    assert all(s.mode == _guided(rec) for s in hold)
    assert hold[-1].speed_m_s < 0.5
    assert hold[-1].height_m > 1.0


def test_flip(rec: Recording) -> None:
    """ArduCopter flips from GUIDED and comes back; PX4 refuses with the reason."""
    flown(rec)
    if _px4(rec):
        (failed,) = rec.of(FlipFailed)
        assert failed.reason == "PX4 has no flip mode"
        return
    assert len(rec.of(FlipCompleted)) == 1
    assert rec.between("flip-done", "land")[-1].mode == "GUIDED"
    lost = figures(rec)["flip_height_loss_m"]
    assert lost is not None
    assert 1.0 < lost < 7.0


def test_land_where_it_is_and_disarm(rec: Recording) -> None:
    """Land comes down where it was sent, disarms, and reports it."""
    flown(rec)
    assert len(rec.of(LandingCompleted)) == 1
    last = rec.samples[-1]
    assert not last.armed
    assert not last.airborne
    assert last.height_m < 0.5  # PX4's estimate on the ground wanders too
    offset = figures(rec)["land_offset_m"]
    assert offset is not None
    assert offset < 1.5


def test_the_envelope_holds_on_the_firmware(rec: Recording) -> None:
    """Fly up (1.2 m/s) never climbs at hM and stops below it; what is measured.

    The daemon's law aims ENVELOPE_MARGIN_M (0.4 m) below hM: a stop aimed at
    hM peaked 0.1-0.3 m above it here. On the height the autopilot reports,
    ArduCopter then stays below hM; PX4 SIH's height estimate wanders by up to
    half a metre while the vehicle holds its altitude (the law pushes back
    down once it reads above hM), so PX4 is held to hM + 0.5 m. Below: while
    the law commands zero, PX4's reported height also sank from hM + 0.17 m
    to hM - 1.17 m in 7 s at a reported climb rate of -0.05..+0.05 m/s (its
    estimate, not a descent), so PX4 is held to hM - 1.5 m there.
    """
    flown(rec)
    top = rec.envelope_top_m
    assert rec.envelope_commands
    assert all(
        up <= 0.0 for h, up in rec.envelope_commands if h is not None and h >= top
    )
    f = figures(rec)
    assert f["envelope_peak_m"] is not None
    assert f["envelope_peak_m"] <= (0.5 if _px4(rec) else 0.0)
    assert f["envelope_settle_m"] is not None
    low = -1.5 if _px4(rec) else -1.0
    assert low < f["envelope_settle_m"] <= (0.5 if _px4(rec) else 0.0)
