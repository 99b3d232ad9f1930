"""The daemon on real firmware: the watch falls silent, then the daemon is killed.

``daemon_flight.py`` flies ``wristlinkd run`` (config.toml's defaults) on
each firmware, both at once in processes of their own, and measures on the
firmware's own telemetry (a second port): what the hold after a watch loss
does, and what each autopilot's failsafe does after a SIGKILL in flight.
"""

from __future__ import annotations

import asyncio
import os
from typing import Any

import pytest

from tests.firmware import table
from tests.firmware.child import in_process
from tests.firmware.daemon_flight import DaemonFlight
from tests.support.firmware import require_firmware

pytestmark = [pytest.mark.firmware, pytest.mark.slow, pytest.mark.timeout(420)]

AUTOPILOTS = ("ardupilot", "px4")
#: config.toml's safety.watch_timeout_s.
WATCH_TIMEOUT_S = 0.3


@pytest.fixture(scope="module")
def flights(tmp_path_factory: pytest.TempPathFactory) -> dict[str, DaemonFlight]:
    """Both firmwares' flights, flown at the same time."""
    require_firmware()
    base = tmp_path_factory.mktemp("daemon")

    async def both() -> list[DaemonFlight]:
        flights: list[DaemonFlight] = await asyncio.gather(
            *(
                in_process(
                    "tests.firmware.daemon_flight:fly_daemon",
                    [ap, str(base / ap)],
                    base / ap,
                )
                for ap in AUTOPILOTS
            )
        )
        return flights

    return dict(zip(AUTOPILOTS, asyncio.run(both()), strict=True))


def _flown(f: DaemonFlight) -> DaemonFlight:
    assert not f.failure, f"{f.autopilot}: {f.failure}\n--- daemon ---\n{f.log_tail}"
    return f


@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_watch_loss_holds_the_vehicle_on_the_firmware(
    flights: dict[str, DaemonFlight], autopilot: str
) -> None:
    """A silent watch in flight: the firmware stops the vehicle and holds it.

    The daemon sends zero after watch_timeout_s (0.3 s); the autopilot then
    brakes (ArduCopter ~1.4 s, PX4 ~1.3 s from 2 m/s) and stays in its
    guided mode, at its height.
    """
    f = _flown(flights[autopilot])
    assert f.loss_speed_m_s > 1.0  # it was flying forward
    assert f.loss_stopped_s is not None
    assert f.loss_stopped_s < WATCH_TIMEOUT_S + 3.0
    assert f.loss_modes == ["OFFBOARD" if autopilot == "px4" else "GUIDED"]
    assert abs(f.loss_height_change_m) < 0.6


def test_sigkill_in_flight_on_arducopter(flights: dict[str, DaemonFlight]) -> None:
    """ArduCopter flies the last setpoint ~3.4 s (GUID_TIMEOUT), brakes, holds."""
    f = _flown(flights["ardupilot"])
    assert f.kill_speed_m_s > 1.0
    assert f.kill_flies_on_s is not None
    assert 2.8 < f.kill_flies_on_s < 4.5
    assert f.kill_stopped_s is not None
    assert f.kill_stopped_s < 6.5
    assert all(m == "GUIDED" and armed for _, m, armed in f.kill_modes)
    assert f.kill_height_lost_m < 0.6
    assert f.daemon_exit == -9


def test_sigkill_in_flight_on_px4(flights: dict[str, DaemonFlight]) -> None:
    """PX4 fails safe ~1.1 s after the last setpoint, to POSCTL, and comes down.

    Its heartbeat (1 Hz) shows POSCTL 1.1-2.1 s after the last setpoint; with
    no RC it cannot hold POSCTL: it descends, lands and disarms.
    """
    f = _flown(flights["px4"])
    assert f.kill_speed_m_s > 1.0
    assert f.kill_failsafe_s is not None, f.kill_texts
    assert 0.8 < f.kill_failsafe_s < 2.8
    modes = [m for _, m, _ in f.kill_modes]
    assert "POSCTL" in modes
    assert f.kill_height_lost_m > 1.5
    assert f.kill_disarmed_s is not None
    assert f.daemon_exit == -9


def test_record_the_readme_figures(flights: dict[str, DaemonFlight]) -> None:
    """Write these flights' figures and the README's table when asked to."""
    if os.environ.get(table.RECORD_ENV) != "1":
        pytest.skip(f"set {table.RECORD_ENV}=1 to record the README's figures")
    values: dict[str, dict[str, Any]] = {}
    for ap, f in flights.items():
        _flown(f)
        row = {key: getattr(f, key) for key, *_ in table.DAEMON_ROWS}
        names: list[str] = []
        for _, mode, armed in f.kill_modes:
            name = mode if armed else f"{mode} (disarmed)"
            if not names or names[-1] != name:
                names.append(name)
        row["kill_mode_names"] = names or [f.loss_modes[-1]]
        values[ap] = row
    table.record("daemon", values)
    text = table.README.read_text()
    assert table.readme_block(text, "firmware-daemon") == table.render_daemon(
        table.load()
    )
