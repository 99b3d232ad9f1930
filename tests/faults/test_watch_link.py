"""Watch-link faults during teleoperation: the hold comes, and nothing stale after.

One flying rig for the module (ArduPilot simulator, daemon process); each
test flies a scenario through a fault proxy (:mod:`wristlinkd.scenario.
watchfaults`): teleoperate with the forearm tilted forward, degrade the link,
lose the watch, come back. What left the daemon is read from its .tlog.
"""

from __future__ import annotations

from collections.abc import AsyncIterator
from pathlib import Path

import pytest
import pytest_asyncio

from tests.faults.conftest import DEADLINE_SLACK_S
from wristlinkd.scenario.netfaults import LinkFaults, UdpFaultProxy, WsFaultProxy
from wristlinkd.scenario.rig import Rig, RigSettings
from wristlinkd.scenario.watchfaults import WatchFaultPlan, watch_fault

pytestmark = [pytest.mark.slow, pytest.mark.asyncio(loop_scope="module")]

WATCH_TIMEOUT_S = 0.3
SETPOINT_PERIOD_S = 1 / 20
HOLD_GOAL_S = WATCH_TIMEOUT_S + SETPOINT_PERIOD_S


@pytest_asyncio.fixture(scope="module", loop_scope="module")
async def rig(tmp_path_factory: pytest.TempPathFactory) -> AsyncIterator[Rig]:
    """A flying rig; the watch may be away 30 s before the vehicle lands."""
    directory: Path = tmp_path_factory.mktemp("watch-rig")
    settings = RigSettings(
        sections={"safety": {"watch_timeout_s": WATCH_TIMEOUT_S, "land_after_s": 30.0}}
    )
    async with Rig(directory, settings) as r:
        yield r
        assert r.d.error_lines == [], r.d.tail()


@pytest_asyncio.fixture(scope="module", loop_scope="module")
async def ws(rig: Rig) -> AsyncIterator[WsFaultProxy]:
    """A WebSocket fault proxy in front of the daemon."""
    proxy = WsFaultProxy(rig.d.url("ws"), LinkFaults())
    await proxy.start()
    yield proxy
    await proxy.close()


@pytest_asyncio.fixture(scope="module", loop_scope="module")
async def udp(rig: Rig) -> AsyncIterator[UdpFaultProxy]:
    """A UDP fault proxy in front of the daemon."""
    proxy = UdpFaultProxy(("127.0.0.1", rig.d.ports["udp"]))
    await proxy.start()
    yield proxy
    await proxy.close()


def assert_held_once(result: object, hold_s: float | None, stale: int) -> None:
    """The hold came within the deadline and nothing moved the vehicle after."""
    assert hold_s is not None, f"no zero setpoint after the watch went: {result}"
    assert hold_s <= HOLD_GOAL_S + DEADLINE_SLACK_S, result
    assert stale == 0, result


async def test_samples_stop_with_the_socket_open(rig: Rig, ws: WsFaultProxy) -> None:
    """Samples stop, the WebSocket stays open: hold at watch_timeout_s, then zero."""
    async with rig.pilot(ws.url) as pilot:
        r = await watch_fault(rig, pilot, ws, WatchFaultPlan("ws stop", loss="stop"))
    assert_held_once(r, r.hold_s, r.stale)
    # Before the loss the link is healthy (no faults): setpoints stream at the
    # configured 20 Hz (at least half of the ~38 due in the 1.9 s measured),
    # and not one of them is a hold.
    assert r.degraded_setpoints >= 0.5 * 1.9 / SETPOINT_PERIOD_S, r
    assert r.spurious_holds == 0, r
    assert r.recovered_state == "hovering"  # back, but re-engaging is the pilot's
    assert r.rejected == {}


async def test_a_dropped_connection_holds_and_the_watch_rejoins(
    rig: Rig, ws: WsFaultProxy
) -> None:
    """The connection drops: hold; the watch redials and is the pilot again."""
    async with rig.pilot(ws.url) as pilot:
        r = await watch_fault(
            rig, pilot, ws, WatchFaultPlan("ws drop", loss="disconnect")
        )
        assert pilot.link.reconnects >= 1
        status = await rig.status()
    assert_held_once(r, r.hold_s, r.stale)
    assert status["watch"]["pilot"] is not None
    assert r.recovered_state == "hovering"


async def test_a_bad_wifi_link_then_loss(rig: Rig, udp: UdpFaultProxy) -> None:
    """UDP with 20 % loss, 200 ms jitter, reordering and duplicates, then silence."""

    def bad_wifi(f: LinkFaults) -> None:
        f.loss, f.jitter_s, f.reorder, f.duplicate = 0.2, 0.2, 0.1, 0.1

    async with rig.pilot(udp.url) as pilot:
        r = await watch_fault(
            rig, pilot, udp, WatchFaultPlan("udp bad wifi", bad_wifi, degrade_s=3.0)
        )
    assert_held_once(r, r.hold_s, r.stale)
    # Duplicates are replays to the daemon: counted, never held against the
    # watch (it is not closed: no too_many_errors), and nothing else refused.
    assert set(r.rejected) <= {"udp/replay"}, r.rejected
    assert r.dropped > 0


async def test_the_watch_clock_jumps(rig: Rig, ws: WsFaultProxy) -> None:
    """The watch clock jumps an hour back, then forward: nothing refused, still flown.

    t_ms is data, not time: the hold still comes on the daemon's clock, and
    gestures are still recognised after the jump back (the pilot re-engages).
    """
    motion = rig.motion()
    motion.t_ms = 1e9  # so an hour back stays a valid t_ms
    async with rig.pilot(ws.url, motion=motion) as pilot:
        back = await watch_fault(
            rig, pilot, ws, WatchFaultPlan("clock -1 h", clock_jump_ms=-3.6e6)
        )
        ahead = await watch_fault(
            rig, pilot, ws, WatchFaultPlan("clock +1 h", clock_jump_ms=3.6e6)
        )
    for r in (back, ahead):
        assert_held_once(r, r.hold_s, r.stale)
        assert r.rejected == {}
