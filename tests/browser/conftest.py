"""Fixtures for the browser tests: headless Chromium, the daemon, artifacts.

The tests skip when Chromium is not installed, unless
``WRISTLINKD_REQUIRE_BROWSER=1`` (``.ci/run`` sets it when it installed
Chromium): then a missing browser fails them. One simulator and one daemon
(on loopback) serve the whole directory; each test launches its own browser
with a fresh profile. The daemon runs the pilot's own model, trained from
generated recordings of the same person the tests move (as ``wristlinkd
record`` and ``train`` would make one), so a gesture played into the
emulated sensors is recognised the first time.

Screenshots go to ``artifacts/browser/`` (or ``$WRISTLINKD_ARTIFACTS``); with
``WRISTLINKD_DOCS_SCREENSHOTS=1`` the README's screenshots in ``docs/`` are
rewritten from the same run.
"""

from __future__ import annotations

import os
from collections.abc import AsyncIterator, Iterator
from pathlib import Path

import pytest

from tests.browser.cdp import Browser, chromium, launch
from tests.support.daemon import DaemonProcess, daemon_config, start_daemon
from tests.support.sim import start_sim
from wristlinkd.learning.forearm import Person
from wristlinkd.scenario.motion import personal_model

ROOT = Path(__file__).resolve().parents[2]


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Mark every test here ``browser``; skip (or fail) them without Chromium."""
    here = Path(__file__).parent
    missing = chromium() is None
    required = os.environ.get("WRISTLINKD_REQUIRE_BROWSER") == "1"
    for item in items:
        if here not in Path(item.path).parents:
            continue
        item.add_marker(pytest.mark.browser)
        if missing and not required:
            item.add_marker(
                pytest.mark.skip(
                    reason="chromium is not installed (apt-get install chromium)"
                )
            )


@pytest.fixture(scope="session")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[DaemonProcess]:
    """A simulator and a daemon for every browser test (loopback, free ports)."""
    folder = tmp_path_factory.mktemp("daemon")
    model = folder / "pilot.wlm"
    model.write_bytes(personal_model(Person()))
    with start_sim("ardupilot", ready_delay_s=0.5, speedup=4) as sim:
        config = daemon_config(sim.client_url, "ardupilot", model)
        with start_daemon(folder, config) as daemon:
            yield daemon


@pytest.fixture
async def browser(tmp_path: Path) -> AsyncIterator[Browser]:
    """A fresh headless Chromium (fails when required and missing)."""
    if chromium() is None:
        pytest.fail("chromium is required (WRISTLINKD_REQUIRE_BROWSER=1) but missing")
    async with launch(tmp_path / "profile") as b:
        yield b


@pytest.fixture(scope="session")
def artifacts() -> Path:
    """Where screenshots are saved."""
    path = Path(os.environ.get("WRISTLINKD_ARTIFACTS", ROOT / "artifacts")) / "browser"
    path.mkdir(parents=True, exist_ok=True)
    return path


def docs_screenshot(source: Path, name: str) -> None:
    """Copy a screenshot into docs/ when asked to refresh the README's."""
    if os.environ.get("WRISTLINKD_DOCS_SCREENSHOTS") == "1":
        target = ROOT / "docs" / name
        target.parent.mkdir(exist_ok=True)
        target.write_bytes(source.read_bytes())
