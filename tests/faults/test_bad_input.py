"""Bad input and floods while a legitimate pilot streams: nothing crashes.

Attackers run as their own processes (:mod:`wristlinkd.scenario.fuzz`,
:mod:`wristlinkd.scenario.flood`) against the daemon process; the pilot
streams over the WebSocket all along and must never be held. The CI run
sends fewer packets than ``wristlinkd bench faults`` (100,000 per
transport) so the suite stays inside its time budget; the families and the
seeds are the same.
"""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

import pytest
import pytest_asyncio

from wristlinkd.scenario.flood import AttackerProcess, RssSampler, crowd
from wristlinkd.scenario.pilot import ScriptedPilot
from wristlinkd.scenario.rig import RIG_TOKEN, Rig, RigSettings

pytestmark = [pytest.mark.slow, pytest.mark.asyncio(loop_scope="module")]

#: The listener's bounds with the default configuration (max_pending = 4 x max_peers).
MAX_PEERS = 8
MAX_PENDING = 4 * MAX_PEERS
#: Packets per transport in CI (the bench sends 100,000 each).
FUZZ = {"ws": 6_000, "udp": 30_000, "http": 3_000}
#: The attackers' CPU priority here. On a network the attacker's own work runs
#: on its own machine; in this test three attackers, the daemon, the
#: simulator and the pilot share two cores, and attackers at the same
#: priority can starve the pilot's process for longer than the 0.3 s watch
#: timeout (seen once in CI). The daemon still decodes and refuses every
#: packet; `wristlinkd bench faults` measures with attackers at full priority.
ATTACKER_NICE = 10
#: The watch timeout in this rig. The default (0.3 s) is what `wristlinkd
#: bench faults` holds the pilot to under attack ("never held"); here the
#: attackers, a crowd of 50 peers in the test's own event loop, the daemon,
#: the simulator and the pilot share two CPU cores, and a scheduling stall
#: past 0.3 s happened in 2 of 4 CI runs without being a daemon fault. A
#: second still catches a daemon that stops serving the pilot.
WATCH_TIMEOUT_S = 1.0


@pytest_asyncio.fixture(scope="module", loop_scope="module")
async def rig(tmp_path_factory: pytest.TempPathFactory) -> AsyncIterator[Rig]:
    """A rig whose fuzzing peers are never closed for errors (the decoder is fuzzed,
    not the error limit, which the adapter tests cover)."""
    directory: Path = tmp_path_factory.mktemp("input-rig")
    settings = RigSettings(
        sections={
            "watch": {"error_limit": 1000, "error_window_s": 0.1},
            "safety": {"watch_timeout_s": WATCH_TIMEOUT_S},
        }
    )
    async with Rig(directory, settings) as r:
        yield r


async def stream_while(
    pilot: ScriptedPilot,
    attackers: list[AttackerProcess],
    also: asyncio.Task[Any] | None = None,
) -> list[dict[str, Any]]:
    """Keep the pilot streaming until every attacker (and ``also``) is done."""
    for a in attackers:
        await a.start()
    try:
        while not all(a.done for a in attackers) or (also and not also.done()):
            await pilot.still(0.2)
        return [await a.report() for a in attackers]
    finally:
        for a in attackers:
            await a.stop()


def accepted(status: dict[str, Any]) -> int:
    """Return the pilot samples the daemon accepted so far."""
    return int(status["watch"]["samples_accepted"])


async def test_fuzzed_packets_on_every_transport(
    rig: Rig, pilot: ScriptedPilot
) -> None:
    """Fuzzed WebSocket, UDP and HTTP packets at once: refused by reason, 0 crashes."""
    before = await rig.status()
    sent_before = len(pilot.sent)
    told = len(pilot.states())
    attackers = [
        AttackerProcess(
            t, rig.d.ports[t], count=n, token=RIG_TOKEN, seed=i, nice=ATTACKER_NICE
        )
        for i, (t, n) in enumerate(FUZZ.items())
    ]
    reports = await stream_while(pilot, attackers)
    await pilot.still(0.5)
    after = await rig.status()
    for r, n in zip(reports, FUZZ.values(), strict=True):
        assert r["sent"] == n, r
        assert len(r["families"]) >= 7, r
    rejected = after["watch"]["rejected"]
    for prefix in ("websocket/", "udp/", "http/"):
        codes = {k for k in rejected if k.startswith(prefix)}
        assert len(codes) >= 5, (prefix, rejected)
    # Crashes: none. The daemon runs, no ERROR line, no connection closed 1011.
    assert rig.process.running
    assert rig.d.error_lines == [], rig.d.tail()
    assert "1011" not in reports[0]["closes"], reports[0]
    # The pilot was never refused and never lost: every sample it sent counted.
    assert accepted(after) - accepted(before) == len(pilot.sent) - sent_before
    assert not [s for s in pilot.states()[told:] if "watch lost" in s.message]


async def test_a_flood_and_a_crowd(rig: Rig, pilot: ScriptedPilot) -> None:
    """50 peers connect and 10,000 unauthenticated datagrams/s arrive for 4 s:
    each peer is answered (admitted, busy, bad token or 503), memory stays
    bounded, the pilot streams on unheld."""
    before = await rig.status()
    sent_before = len(pilot.sent)
    told = len(pilot.states())
    rss0 = rig.process.rss_kb() or 0
    flood = AttackerProcess(
        "udp", rig.d.ports["udp"], count=40_000, token=None, rate_pps=10_000, seed=9,
        nice=ATTACKER_NICE,
    )  # fmt: skip
    async with RssSampler(rig.process.rss_kb) as rss:
        people = asyncio.create_task(crowd(rig.d.url("ws"), RIG_TOKEN, hold_s=4.0))
        reports = await stream_while(pilot, [flood], also=people)
        seen = people.result()
    await pilot.still(0.5)
    after = await rig.status()
    assert reports[0]["sent"] == 40_000
    # Every peer had an answer: upgraded, or refused with 503 by the cap on
    # connections still owing a hello (max_pending); never a reset or a hang.
    assert seen.connected + seen.refused == 50, seen
    assert seen.refused == seen.answers.get("http 503", 0), seen
    assert seen.connected <= MAX_PENDING + MAX_PEERS, seen
    assert seen.answers.get("busy", 0) >= 1, seen  # max_peers held
    assert seen.answers.get("bad_token", 0) >= 1, seen
    assert len(after["watch"]["peers"]) <= MAX_PEERS
    assert rss.peak_kb - rss0 < 64 * 1024, (rss0, rss.peak_kb)  # bounded
    assert rig.d.error_lines == [], rig.d.tail()
    assert accepted(after) - accepted(before) == len(pilot.sent) - sent_before
    assert not [s for s in pilot.states()[told:] if "watch lost" in s.message]
