"""Fixtures of the real-firmware suite: every flight flown once, side by side.

The scripted sequence (``flight.py``) flies on every target at the same
time, each in a process of its own: real ArduCopter with the default
backend, real PX4 with both backends, and the built-in simulator playing
each autopilot at real time. ArduCopter's ~41 s EKF wait dominates, so
the whole set costs about as long as one ArduCopter flight (2 minutes).
"""

from __future__ import annotations

import asyncio

import pytest

from tests.firmware.flight import Recording, Target, fly_in_process
from tests.support.firmware import require_firmware
from wristlinkd.adapters.vehicle.base import Autopilot

ARDUPILOT, PX4 = Autopilot.ARDUPILOT, Autopilot.PX4
#: What the contract tests check: every backend on every firmware it drives.
FIRMWARE_TARGETS = (
    Target("mavlink", ARDUPILOT, firmware=True),
    Target("mavlink", PX4, firmware=True),
    Target("mavsdk", PX4, firmware=True),
)
#: The built-in simulator, compared with the firmware.
SIM_TARGETS = (
    Target("mavlink", ARDUPILOT, firmware=False),
    Target("mavlink", PX4, firmware=False),
)
#: When each starts (s), and PX4 one after the other: two PX4 lockstep
#: simulations on a busy 2-core machine ran at a fraction of real time
#: (heartbeats 5-18 s apart, 90 % of the telemetry missing). The simulators
#: import for seconds at full CPU: after the firmware has booted.
START_DELAY_S = {
    "mavlink-ardupilot-firmware": 0.0,
    "mavlink-px4-firmware": 0.0,
    "mavlink-ardupilot-sim": 6.0,
    "mavlink-px4-sim": 12.0,
    "mavsdk-px4-firmware": 0.0,
}
#: Flown after the first one of the pair has finished.
AFTER = {"mavsdk-px4-firmware": "mavlink-px4-firmware"}


@pytest.fixture(scope="session")
def recordings(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Recording]:
    """Every target's flight, flown once per session, side by side."""
    require_firmware()
    targets = {t.id: t for t in FIRMWARE_TARGETS + SIM_TARGETS}
    base = tmp_path_factory.mktemp("flights")

    async def one(target: Target) -> list[Recording]:
        rec = await fly_in_process(target, base / target.id, START_DELAY_S[target.id])
        then = [targets[t] for t, first in AFTER.items() if first == target.id]
        return [rec] + [r for t in then for r in await one(t)]

    async def all_of_them() -> list[list[Recording]]:
        firsts = [t for t in targets.values() if t.id not in AFTER]
        return await asyncio.gather(*(one(t) for t in firsts))

    return {r.target.id: r for group in asyncio.run(all_of_them()) for r in group}


def flown(rec: Recording) -> Recording:
    """Return ``rec`` if it flew the whole sequence; fail with why not."""
    assert not rec.failure, (
        f"{rec.target.id} stopped: {rec.failure}\n--- firmware ---\n{rec.firmware_log}"
    )
    # A flight process starved of CPU streams late and measures nothing true.
    assert rec.max_tick_gap_s < 1.0, (
        f"{rec.target.id}: the flight process stalled {rec.max_tick_gap_s:.1f} s "
        "between two 50 ms ticks (machine overloaded)"
    )
    return rec


__all__ = ["FIRMWARE_TARGETS", "SIM_TARGETS", "flown"]
