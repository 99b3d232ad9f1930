"""Fixtures of the fault suite: the loopback rig (simulator + daemon process).

Every rig here is the real thing: ``wristlinkd run`` as a child process with
a notify socket, the built-in simulator as its own process, a scripted watch
over real sockets (:mod:`wristlinkd.scenario.rig`). Faults are injected by
wrapping transports (:mod:`wristlinkd.scenario.netfaults`) or through the
simulator's control socket, never by patching the daemon.
"""

from __future__ import annotations

from collections.abc import AsyncIterator

import pytest_asyncio

from tests.conftest import TICK_S, WAIT_S
from wristlinkd.scenario.pilot import ScriptedPilot
from wristlinkd.scenario.rig import Rig

#: Slack on a deadline measured across processes on a shared 2-core machine:
#: it catches a broken deadline (a hold only at land_after_s, or never), not
#: scheduling noise (the precise figures are ``wristlinkd bench faults``'s).
DEADLINE_SLACK_S = 10 * TICK_S

__all__ = ["DEADLINE_SLACK_S", "TICK_S", "WAIT_S"]


@pytest_asyncio.fixture(scope="module", loop_scope="module")
async def pilot(rig: Rig) -> AsyncIterator[ScriptedPilot]:
    """The scripted pilot on the daemon's WebSocket (the module's ``rig``)."""
    async with rig.pilot() as p:
        yield p
