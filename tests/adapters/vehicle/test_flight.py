"""The VehicleLink contract over one recorded flight per backend and autopilot.

Each flavour flies ``flight.fly`` once against the scripted peer (its own
process, a real TCP or UDP socket). The peer records every raw frame; the
tests here split them by hand (``struct``, not the codec under test) and
compare ids, frames, masks, rates and command parameters with issue 5 and
FIRMWARE-NOTES.md, then check the link's events and telemetry.
"""

from __future__ import annotations

import asyncio
import itertools
import math
import struct

import pytest

from tests.adapters.vehicle.flight import (
    MOTION,
    PAUSE_S,
    SYSTEM_ID,
    TAKEOFF_M,
    Recording,
    fly,
)
from tests.adapters.vehicle.harness import FLAVOURS, Flavour
from tests.adapters.vehicle.peerproc import (
    HEARTBEAT_WIRE,
    RC_OVERRIDE_WIRE,
    SETPOINT_WIRE,
    Command,
    Frame,
    commands,
    same_param,
)
from wristlinkd.adapters.vehicle.mavlink import TELEMETRY_RATES_HZ
from wristlinkd.core.events import (
    FlipCompleted,
    FlipFailed,
    LandingCompleted,
    TakeoffCompleted,
)
from wristlinkd.core.machine_types import FlipDirection

HEARTBEAT, SETPOINT, RC_OVERRIDE = 0, 84, 70
NAN = math.nan
HOME_AMSL_M = 488.0  # the peer's home altitude
DO_SET_MODE, ARM, TAKEOFF, SET_MESSAGE_INTERVAL = 176, 400, 22, 511


@pytest.fixture(scope="module", params=FLAVOURS, ids=lambda f: f.id)
def rec(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Recording:
    """The recorded flight of one flavour (flown once per session)."""
    flavour: Flavour = request.param
    return asyncio.run(fly(flavour, tmp_path_factory.mktemp(flavour.id)))


def f32(value: float) -> float:
    """Return ``value`` rounded to float32, as it travels."""
    rounded: float = struct.unpack("<f", struct.pack("<f", value))[0]
    return rounded


def ours(rec: Recording, msg_id: int) -> list[Frame]:
    """Return the frames of one message id from our system id, component 191."""
    return [
        f
        for f in rec.frames
        if f.msg_id == msg_id and (f.system_id, f.component_id) == (SYSTEM_ID, 191)
    ]


#: Housekeeping commands, not part of any flow: message intervals, and
#: MAVSDK's requests for AUTOPILOT_VERSION and capabilities.
HOUSEKEEPING = {SET_MESSAGE_INTERVAL, 512, 520}


def flow(rec: Recording) -> list[Command]:
    """Return the commands of the flows (take-off, modes, landing)."""
    return [c for c in commands(rec.frames) if c.command not in HOUSEKEEPING]


def assert_params(command: Command, expected: tuple[float, ...]) -> None:
    """Compare seven float32 params, NaN matching NaN."""
    assert len(expected) == 7
    pairs = zip(command.params, expected, strict=True)
    assert all(same_param(a, f32(b)) for a, b in pairs), (command.params, expected)


def test_connected_telemetry(rec: Recording) -> None:
    """After the first heartbeat: a ready, landed vehicle, its mode and battery."""
    t = rec.telemetry["connected"]
    assert (t.link_ok, t.ready, t.ready_reason) == (True, True, "")
    assert t.mode == ("AUTO.LOITER" if rec.flavour.px4 else "STABILIZE")
    assert (t.armed, t.airborne) == (False, False)
    assert t.height_m == pytest.approx(0.0)
    assert t.battery_fraction == pytest.approx(0.87)
    assert rec.status is not None
    assert rec.status.system_id == SYSTEM_ID


def test_heartbeat_identity_and_rate(rec: Recording) -> None:
    """1 Hz HEARTBEATs as the vehicle's system id, component 191, ONBOARD_CONTROLLER."""
    beats = ours(rec, HEARTBEAT)
    assert len(beats) >= 3
    for beat in beats:
        fields = HEARTBEAT_WIRE.unpack(beat.padded(HEARTBEAT_WIRE.size))
        custom, mav_type, autopilot, base, status, version = fields
        assert (custom, mav_type, autopilot, base, version) == (
            0,
            18,  # MAV_TYPE_ONBOARD_CONTROLLER
            8,  # MAV_AUTOPILOT_INVALID
            0,
            3,
        )
        # MAV_STATE_ACTIVE; MAVSDK's own heartbeat says UNINIT.
        assert status == (0 if rec.flavour.backend == "mavsdk" else 4)
    gaps = [b.time_s - a.time_s for a, b in itertools.pairwise(beats)]
    assert all(0.8 <= g <= 1.25 for g in gaps), gaps


def test_setpoint_frame_mask_and_axes(rec: Recording) -> None:
    """Frame 8, mask 1479, all velocities and yaw rate; FLU turned into FRD."""
    frames = ours(rec, SETPOINT)
    moving = []
    for f in frames:
        fields = SETPOINT_WIRE.unpack(f.padded(SETPOINT_WIRE.size))
        _, x, y, z, vx, vy, vz, ax, ay, az, yaw, yaw_rate, mask, tsys, tcomp, frame = (
            fields
        )
        assert (mask, frame, tsys, tcomp) == (1479, 8, SYSTEM_ID, 1)
        assert (x, y, z, ax, ay, az, yaw) == (0.0,) * 7
        if (vx, vy, vz, yaw_rate) != (0.0, 0.0, 0.0, 0.0):
            moving.append(f)
            # Forward-left-up with CCW yaw rate -> forward-right-down, CW.
            assert (vx, vy, vz, yaw_rate) == (
                f32(MOTION.forward_m_s),
                f32(-MOTION.left_m_s),
                f32(-MOTION.up_m_s),
                f32(-MOTION.yaw_rate_rad_s),
            )
    assert moving
    stamps = [SETPOINT_WIRE.unpack(f.padded(SETPOINT_WIRE.size))[0] for f in frames]
    assert stamps == sorted(stamps)


def test_one_message_per_stream_call_and_no_repeats(rec: Recording) -> None:
    """Every setpoint sent was asked for; none while the daemon paused."""
    frames = ours(rec, SETPOINT)
    assert rec.status is not None
    assert len(frames) == rec.status.counters.setpoints_sent
    pause, resume = rec.times["pause"], rec.times["resume"]
    assert resume - pause >= PAUSE_S
    during = [f for f in frames if pause + 0.1 < f.time_s < resume]
    assert not during
    before = [f for f in frames if f.time_s <= pause + 0.1]
    assert len(before) == rec.setpoints_sent_before_pause
    # The 20 Hz stream of the daemon, one message per call.
    motion = [f for f in frames if rec.times["motion"] < f.time_s <= pause]
    assert 18 <= len(motion) <= 25


def continuous_run_before(frames: list[Frame], t: float) -> float:
    """Return how long setpoints had streamed without a 0.5 s gap before ``t``."""
    times = [f.time_s for f in frames if f.time_s <= t]
    assert times, "no setpoints before the mode switch"
    start = times[-1]
    for earlier in reversed(times[:-1]):
        if start - earlier > 0.5:
            break
        start = earlier
    return t - start


def test_takeoff_sequence_and_parameters(rec: Recording) -> None:
    """ArduPilot: GUIDED, arm, NAV_TAKEOFF p7 above home; PX4: arm, NaNs, OFFBOARD."""
    first = flow(rec)[:3]
    assert all(c.source == (SYSTEM_ID, 191) for c in first)
    assert all(c.target == (SYSTEM_ID, 1) for c in first)
    assert all(c.confirmation == 0 for c in first)
    if rec.flavour.px4:
        assert [c.command for c in first] == [ARM, TAKEOFF, DO_SET_MODE]
        arm, takeoff, offboard = first
        if rec.flavour.backend == "mavsdk":  # Action.arm: NaN for param2 too
            assert_params(arm, (1, NAN, NAN, NAN, NAN, NAN, NAN))
        else:
            assert_params(arm, (1, 0, NAN, NAN, NAN, NAN, NAN))
        assert_params(takeoff, (NAN,) * 6 + (HOME_AMSL_M + TAKEOFF_M,))
        assert_params(offboard, (1, 6, 0, NAN, NAN, NAN, NAN))
    else:
        assert [c.command for c in first] == [DO_SET_MODE, ARM, TAKEOFF]
        guided, arm, takeoff = first
        assert_params(guided, (1, 4, 0, 0, 0, 0, 0))
        assert_params(arm, (1, 0, 0, 0, 0, 0, 0))
        assert_params(takeoff, (0, 0, 0, 0, 0, 0, TAKEOFF_M))


def test_setpoints_stream_a_second_before_every_switch_to_guided(
    rec: Recording,
) -> None:
    """Every switch into GUIDED / OFFBOARD follows >= 1 s of setpoints."""
    guided = (1, 6, 0) if rec.flavour.px4 else (1, 4, 0)
    switches = [
        c
        for c in commands(rec.frames, DO_SET_MODE)
        if all(same_param(a, b) for a, b in zip(c.params[:3], guided, strict=True))
    ]
    assert len(switches) >= 2  # after take-off / the flips, and Hold
    setpoints = ours(rec, SETPOINT)
    for switch in switches:
        assert continuous_run_before(setpoints, switch.time_s) >= 1.0


def test_setpoints_during_the_autopilots_takeoff(rec: Recording) -> None:
    """None during GUIDED's take-off (it would end it); PX4 keeps the stream up."""
    takeoff = commands(rec.frames, TAKEOFF)[0]
    done = rec.of(TakeoffCompleted)[0]
    during = [
        f for f in ours(rec, SETPOINT) if takeoff.time_s < f.time_s < rec.time_of(done)
    ]
    if rec.flavour.px4:
        assert len(during) >= 10
    else:
        assert not during


def test_takeoff_reported_only_at_height(rec: Recording) -> None:
    """TakeoffCompleted came with the vehicle at the height, in the guided mode."""
    done = rec.of(TakeoffCompleted)
    assert len(done) == 1
    assert done[0].height_m >= 0.9 * TAKEOFF_M
    assert rec.peer["takeoff"]["height"] >= 0.9 * TAKEOFF_M
    assert rec.peer["takeoff"]["armed"]
    t = rec.telemetry["takeoff"]
    assert t.mode == ("OFFBOARD" if rec.flavour.px4 else "GUIDED")
    assert (t.armed, t.airborne) == (True, True)


def test_motion_follows_the_body_frame(rec: Recording) -> None:
    """Forward goes north, left goes west, up climbs, CCW turns left (from yaw 0)."""
    state = rec.peer["motion"]["body_cmd"]
    assert state == pytest.approx(
        [
            MOTION.forward_m_s,
            -MOTION.left_m_s,
            -MOTION.up_m_s,
            -MOTION.yaw_rate_rad_s,
        ]
    )
    before, after = rec.telemetry["takeoff"], rec.telemetry["motion"]
    assert before.position_ned_m is not None
    assert after.position_ned_m is not None
    assert after.position_ned_m[0] - before.position_ned_m[0] > 0.5
    assert before.position_ned_m[1] - after.position_ned_m[1] > 0.1
    assert (after.height_m or 0.0) > (before.height_m or 0.0) + 0.1
    assert (after.yaw_rad or 0.0) < -0.05


def test_flips_or_their_refusal(rec: Recording) -> None:
    """ArduPilot flips left then right back into GUIDED; PX4 refuses, unchanged."""
    if rec.flavour.px4:
        assert rec.of(FlipFailed) == [
            FlipFailed(FlipDirection.LEFT, "PX4 has no flip mode"),
            FlipFailed(FlipDirection.RIGHT, "PX4 has no flip mode"),
        ]
        assert not rec.of(FlipCompleted)
        before, after = rec.peer["motion"], rec.peer["flips"]
        assert after["mode"] == before["mode"] == 6 << 16
        assert after["height"] == pytest.approx(before["height"], abs=0.3)
        return
    assert rec.of(FlipCompleted) == [
        FlipCompleted(FlipDirection.LEFT),
        FlipCompleted(FlipDirection.RIGHT),
    ]
    assert not rec.of(FlipFailed)
    assert rec.peer["flips"]["flips"] == ["left", "right"]
    assert rec.peer["flips"]["mode"] == 4
    modes = [int(c.params[1]) for c in commands(rec.frames, DO_SET_MODE)]
    assert modes[1:7] == [2, 14, 4, 2, 14, 4]  # after GUIDED for take-off
    for c in commands(rec.frames, DO_SET_MODE):
        assert_params(c, (1, c.params[1], 0, 0, 0, 0, 0))


def test_rc_overrides_only_during_flips(rec: Recording) -> None:
    """RC overrides: GCS id, 10 Hz, sticks mid, roll left for a left flip, released."""
    rc = [f for f in rec.frames if f.msg_id == RC_OVERRIDE]
    if rec.flavour.px4:
        assert not rc
        return
    assert {(f.system_id, f.component_id) for f in rc} == {(255, 191)}
    decoded = [
        (f, RC_OVERRIDE_WIRE.unpack(f.padded(RC_OVERRIDE_WIRE.size))) for f in rc
    ]
    active = [(f, ch) for f, ch in decoded if ch[1] != 0]
    releases = [(f, ch) for f, ch in decoded if ch[1] == 0]
    for _, ch in active:
        assert ch[1:4] == (1500, 1500, 1500)  # pitch, throttle, yaw at mid
        assert ch[4:8] == (65535,) * 4  # channels 5-8 left to the radio
        assert ch[8:10] == (SYSTEM_ID, 1)
        assert ch[10:] == (0,) * 10  # channels 9-18 ignored
        assert ch[0] in (1500, 1400)
    for _, ch in releases:
        assert ch[:8] == (0,) * 8
    modes = commands(rec.frames, DO_SET_MODE)
    alt_holds = [c for c in modes if c.params[1] == 2]
    flips = [c for c in modes if c.params[1] == 14]
    assert len(alt_holds) == len(flips) == 2
    for alt_hold in alt_holds:  # throttle at mid before ALT_HOLD
        assert any(f.time_s <= alt_hold.time_s for f, _ in active)
    left, right = flips
    # The roll stick is left of centre when the left FLIP starts (mode_flip.cpp).
    assert [ch for f, ch in active if f.time_s <= left.time_s][-1][0] == 1400
    assert [ch for f, ch in active if f.time_s <= right.time_s][-1][0] == 1500
    for a, b in itertools.pairwise(active):
        if b[0].time_s - a[0].time_s < 1.0:  # within one flip
            assert b[0].time_s - a[0].time_s < 0.25
    # Released after each flip, before the next one and before landing.
    released_at = [f.time_s for f, _ in releases]
    assert any(left.time_s < t < right.time_s for t in released_at)
    assert max(released_at) > right.time_s


def test_loiter_hands_over_and_hold_takes_back(rec: Recording) -> None:
    """Loiter: AUTO.LOITER on PX4, GUIDED kept on ArduPilot; Hold regains control."""
    assert rec.telemetry["loiter"].mode == (
        "AUTO.LOITER" if rec.flavour.px4 else "GUIDED"
    )
    assert rec.telemetry["pilot"].mode == (
        "AUTO.LOITER" if rec.flavour.px4 else "LOITER"
    )
    assert rec.telemetry["hold"].mode == ("OFFBOARD" if rec.flavour.px4 else "GUIDED")
    assert rec.times["hold_rejections"] == 0
    # The pilot's switch out of GUIDED is reported (setpoints no longer
    # followed); PX4 was in AUTO.LOITER already, which we asked for.
    assert rec.times["left_guided_reports"] == (0 if rec.flavour.px4 else 1)


def test_land_completes_disarmed_on_the_ground(rec: Recording) -> None:
    """LandingCompleted once the vehicle is down and disarmed."""
    assert rec.of(LandingCompleted) == [LandingCompleted()]
    assert rec.peer["land"]["height"] == 0.0
    assert not rec.peer["land"]["armed"]
    assert not rec.telemetry["land"].armed
    land = flow(rec)[-1]
    if rec.flavour.backend == "mavsdk":  # Action.land: MAV_CMD_NAV_LAND
        assert land.command == 21
        assert_params(land, (NAN,) * 7)
    elif rec.flavour.px4:
        assert_params(land, (1, 4, 6, NAN, NAN, NAN, NAN))  # AUTO.LAND
    else:
        assert_params(land, (1, 9, 0, 0, 0, 0, 0))  # LAND


def test_message_intervals_requested(rec: Recording) -> None:
    """SET_MESSAGE_INTERVAL once for each needed message, in microseconds."""
    expected = dict(TELEMETRY_RATES_HZ)
    if not rec.flavour.px4:
        expected[193] = 2.0  # EKF_STATUS_REPORT: ArduPilot's readiness signal
    requests = commands(rec.frames, SET_MESSAGE_INTERVAL)
    unused = NAN if rec.flavour.px4 else 0.0
    mine = []
    for msg_id, hz in expected.items():
        wanted = (msg_id, 1e6 / hz, unused, unused, unused, unused, 0.0)
        asked = [
            c
            for c in requests
            if all(same_param(a, f32(b)) for a, b in zip(c.params, wanted, strict=True))
        ]
        assert len(asked) == 1, (msg_id, requests)
        mine += asked
    if rec.flavour.backend == "mavlink":
        assert len(requests) == len(mine)  # (MAVSDK asks for 245 by itself)


def test_every_frame_is_in_a_tlog_mavlogdump_reads(rec: Recording) -> None:
    """Both directions go to a standard .tlog; pymavlink's mavlogdump reads it."""
    lines = rec.mavlogdump.splitlines()
    assert rec.tlog_path is not None
    assert rec.tlog_path.suffix == ".tlog"
    assert len(lines) == rec.tlog_records
    ours = [
        line
        for line in lines
        if line.endswith(f"srcSystem={SYSTEM_ID} srcComponent=191")
    ]
    theirs = [
        line for line in lines if line.endswith(f"srcSystem={SYSTEM_ID} srcComponent=1")
    ]
    assert any("HEARTBEAT" in line for line in ours)
    assert any("SET_POSITION_TARGET_LOCAL_NED" in line for line in ours)
    assert any("COMMAND_LONG" in line for line in ours)
    assert any("HEARTBEAT" in line for line in theirs)
    assert any("COMMAND_ACK" in line for line in theirs)
    stamp = struct.unpack(">Q", rec.tlog_path.read_bytes()[:8])[0] / 1e6
    assert stamp > 1.6e9  # microseconds since the Unix epoch, big-endian
