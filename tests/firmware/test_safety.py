"""Hazards where the firmware is part of the response, on real ArduCopter and PX4.

The README's hazard rows H10-H15 measured on the real firmware: one flight
per firmware (``safety_flight.py``: the daemon, the scripted pilot, a relay
that cuts or thins the daemon's MAVLink link, a ground station on the
firmware's second port), both flown at once in processes of their own;
each test checks one clause on the recording, the firmware's side read
from its own telemetry. ``-s`` prints every figure (also written to
``safety-figures.json`` beside the flights).

The SIGKILL-in-flight row (H6) and the envelope (H16) on firmware are the
firmware suite's own tests.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
from collections.abc import Iterator

import pytest

from tests.firmware.safety_flight import (
    CUT_S,
    GUIDED,
    HEARTBEAT_TIMEOUT_S,
    Figure,
    Flight,
    figures,
    fly_in_process,
)
from tests.support.firmware import require_firmware
from wristlinkd.adapters.vehicle.base import Autopilot

pytestmark = [pytest.mark.firmware, pytest.mark.slow, pytest.mark.timeout(600)]

ARDUPILOT, PX4 = Autopilot.ARDUPILOT, Autopilot.PX4
#: A step whose firmware ran slower than this (its clock against the wall)
#: measured a starved machine, not the firmware.
MIN_REALTIME = 0.9
#: The daemon's bound on a command's answer: command_timeout_s x command_attempts.
COMMAND_BOUND_S = 3.0


@pytest.fixture(scope="module")
def flights(tmp_path_factory: pytest.TempPathFactory) -> dict[Autopilot, Flight]:
    """Both firmwares' flights, flown at once; their figures printed and saved."""
    require_firmware()
    base = tmp_path_factory.mktemp("safety")

    async def both() -> list[Flight]:
        return list(
            await asyncio.gather(
                *(fly_in_process(ap, base / ap.value) for ap in (ARDUPILOT, PX4))
            )
        )

    done = {f.autopilot: f for f in asyncio.run(both())}
    table = {ap.value: figures(f) for ap, f in done.items() if not f.failure}
    (base / "safety-figures.json").write_text(json.dumps(table, indent=2))
    for name, values in table.items():
        print(f"\n{name}:", "; ".join(f"{k} {v}" for k, v in values.items()))
    return done


@pytest.fixture(params=(ARDUPILOT, PX4), ids=lambda ap: ap.value)
def flight(request: pytest.FixtureRequest, flights: dict[Autopilot, Flight]) -> Flight:
    """One firmware's flight."""
    return flights[request.param]


@contextlib.contextmanager
def story(f: Flight, *steps: str) -> Iterator[dict[str, Figure]]:
    """Yield the flight's figures; on a failed assertion, tell its story.

    Fails first if the flight stopped before ``steps`` or the firmware did
    not keep real time through them.
    """
    try:
        missing = [s for s in steps if s not in f.marks]
        assert not missing, f"the flight never got to {missing}: {f.failure}"
        start = min((f.marks[s] for s in steps), default=0.0)
        end = max((f.marks[s] for s in steps), default=0.0) + 5.0
        rate = f.realtime_factor(start, end)
        assert not rate < MIN_REALTIME, (
            f"the firmware ran at {rate:.2f} x real time (machine overloaded)"
        )
        yield figures(f)
    except AssertionError as e:
        t0 = f.marks.get("start", 0.0)
        said = "\n".join(
            f"{t - t0:7.2f} {m.state}/{m.phase}: {m.message}" for t, m in f.states(0.0)
        )
        modes = ", ".join(
            f"{t - t0:.2f} {m}{'' if a else ' (disarmed)'}" for t, m, a in f.modes
        )
        marks = ", ".join(f"{k} {v - t0:.2f}" for k, v in f.marks.items())
        raise AssertionError(
            f"{e}\n--- failure: {f.failure}\n--- marks: {marks}\n--- firmware "
            f"modes: {modes}\n--- told the watch:\n{said}\n--- daemon:\n"
            f"{f.daemon_log}\n--- firmware:\n{f.firmware_log}"
        ) from None


def _num(value: Figure) -> float:
    assert isinstance(value, int | float), value
    return float(value)


def test_the_whole_flight(flight: Flight) -> None:
    """Every step flew, and the daemon logged no ERROR."""
    with story(flight):
        assert not flight.failure
        assert flight.error_lines == []


def test_h10_a_cut_link_is_lost_within_the_timeout_held_and_alarmed(
    flight: Flight,
) -> None:
    """Cut both ways in flight: "link lost" heartbeat_timeout_s after the last
    frame, Hovering, an alarm, and nothing but zero setpoints until restored."""
    with story(flight, "cut", "restore") as fig:
        lost = _num(fig["cut_lost_s"])
        assert HEARTBEAT_TIMEOUT_S - 0.2 < lost < HEARTBEAT_TIMEOUT_S + 1.0
        assert abs(_num(fig["cut_alarm_s"]) - lost) < 0.3
        assert fig["cut_state"] == "hovering"
        assert fig["cut_moving_setpoints"] == 0


def test_h10_what_the_firmware_does_while_cut(flight: Flight) -> None:
    """ArduCopter flies the last setpoint for GUID_TIMEOUT (3 s), brakes, stays
    GUIDED; PX4 leaves OFFBOARD after COM_OF_LOSS_T (1 s) and sinks in POSCTL,
    then takes OFFBOARD back by itself as the daemon's (zero) setpoints return."""
    with story(flight, "cut", "restore") as fig:
        if flight.autopilot is ARDUPILOT:
            assert fig["cut_modes"] == "GUIDED"
            assert 2.8 < _num(fig["cut_braked_s"]) < CUT_S[ARDUPILOT]
        else:
            assert fig["cut_modes"] == "OFFBOARD > POSCTL"
            assert 0.9 < _num(fig["cut_failsafe_s"]) < 2.5
            assert 0.3 < _num(fig["cut_height_lost_m"]) < 3.5
            assert 0.0 < _num(fig["cut_guided_again_s"]) < 1.5


def test_h10_restored_then_circle_flies_again(flight: Flight) -> None:
    """The first heartbeat after the cut restores the link; Circle teleoperates
    and the firmware follows the forearm again."""
    with story(flight, "restore", "cut-recovered", "after-cut-end") as fig:
        assert _num(fig["cut_restored_s"]) < 2.5
        leg = flight.window(flight.marks["after-cut"], flight.marks["after-cut-end"])
        assert max(x.speed_m_s for x in leg) > 0.5
        assert flight.mode_at(flight.marks["after-cut-end"]) == GUIDED[flight.autopilot]


def test_h12_setpoints_lost_on_the_way(flight: Flight) -> None:
    """The setpoints stop reaching the firmware (everything else passes):
    ArduCopter brakes after GUID_TIMEOUT and holds in GUIDED, which its echo
    shows (the silent-stop guard); PX4 leaves OFFBOARD and refuses it back
    (H11); either way Hovering with the reason, and Circle flies again later."""
    with story(flight, "drop", "drop-recovered", "after-drop-end") as fig:
        told = _num(fig["drop_told_s"])
        if flight.autopilot is ARDUPILOT:
            assert "not following the velocity setpoints" in str(fig["drop_told"])
            assert 3.0 < told < 7.0
            assert fig["drop_modes"] == "GUIDED"
            assert _num(fig["drop_braked_s"]) < told
        else:
            assert "left OFFBOARD for POSCTL" in str(fig["drop_told"])
            assert 0.9 < told < 3.5
            assert "vehicle refused hold: set mode OFFBOARD" in str(fig["drop_refused"])
            assert _num(fig["drop_refused_s"]) < COMMAND_BOUND_S
        leg = flight.window(flight.marks["after-drop"], flight.marks["after-drop-end"])
        assert max(x.speed_m_s for x in leg) > 0.5


def test_h13_a_ground_station_switches_the_mode(flight: Flight) -> None:
    """A GCS switches ArduCopter to BRAKE / PX4 to AUTO.LOITER mid-flight: the
    watch is told on the daemon's next heartbeat, with an alarm; Hovering, zero
    setpoints; the firmware stops; Circle takes guided control back."""
    with story(flight, "gcs", "gcs-recovered", "after-gcs-end") as fig:
        mode = "BRAKE" if flight.autopilot is ARDUPILOT else "AUTO.LOITER"
        assert f"left {GUIDED[flight.autopilot]} for {mode}" in str(fig["gcs_told"])
        assert _num(fig["gcs_told_s"]) < 1.5
        assert abs(_num(fig["gcs_alarm_s"]) - _num(fig["gcs_told_s"])) < 0.3
        assert fig["gcs_moving_setpoints"] == 0
        assert _num(fig["gcs_stopped_s"]) < 4.0
        assert fig["gcs_guided_again"] is True


def test_h15_the_battery_failsafe(flight: Flight) -> None:
    """Low battery: ArduCopter lands at once (BATT_FS_LOW_ACT); PX4 holds for
    COM_FAIL_ACT_T (5 s), then lands. Each switch is told with an alarm; with
    the battery restored, Circle takes guided control back."""
    with story(flight, "battery", "battery-recovered", "after-battery-end") as fig:
        if flight.autopilot is ARDUPILOT:
            assert fig["battery_modes"] == "GUIDED > LAND"
            assert _num(fig["battery_failsafe_s"]) < 4.0
        else:
            assert fig["battery_modes"] == "OFFBOARD > AUTO.LOITER > AUTO.LAND"
            assert _num(fig["battery_failsafe_s"]) < 8.0
            hold = _num(fig["battery_landing_s"]) - _num(fig["battery_failsafe_s"])
            assert 4.0 < hold < 7.0
        assert _num(fig["battery_told_s"]) < 1.5
        assert _num(fig["battery_landing_told_s"]) < 1.5
        assert fig["battery_guided_again"] is True


def test_h14_h11_gps_loss_lands_and_guided_control_is_refused(flight: Flight) -> None:
    """GPS lost in flight: the firmware's position failsafe (ArduCopter's EKF
    failsafe: LAND; PX4: ALTCTL, a blind descent) is told; Circle asks for
    GUIDED / OFFBOARD, refused with an alarm; it lands and disarms: Autonomous,
    and Up is refused while the firmware has no position."""
    with story(flight, "gps", "gps-circle", "gps-up") as fig:
        refused = str(fig["gps_refused"])
        if flight.autopilot is ARDUPILOT:
            assert fig["gps_failsafe_mode"] == "LAND"
            assert "requires position" in refused
            assert "waiting for position" in str(fig["gps_up_refused"])
        else:
            assert fig["gps_failsafe_mode"] == "ALTCTL"
            assert "set mode OFFBOARD: temporarily rejected" in refused
            assert "not ready" in str(fig["gps_up_refused"])
        assert 3.0 < _num(fig["gps_failsafe_s"]) < 30.0
        assert _num(fig["gps_told_s"]) < 1.5
        assert refused.startswith("vehicle refused hold")
        # From Circle taken to the refusal: within command_timeout_s x attempts.
        assert _num(fig["gps_refused_s"]) < COMMAND_BOUND_S
        assert abs(_num(fig["gps_alarm_s"])) < 0.3
        assert _num(fig["gps_ground_told_s"]) < 2.5
