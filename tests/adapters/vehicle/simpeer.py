"""The built-in simulator (``wristlinkd sim``) as a vehicle-link test peer.

Same shape as :class:`tests.adapters.vehicle.peerproc.PeerProcess`: start,
kill (a crash), start again on the same port. It wraps
:mod:`tests.support.sim`, whose calls block, so each runs in a thread.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass
from typing import Any

from tests.support.sim import SimProcess, start_sim

#: Simulated seconds per wall second: short tests; setpoints at 50 Hz wall
#: are still 6 Hz simulated (PX4 wants >= 2 Hz in OFFBOARD).
SIM_SPEEDUP = 8.0


@dataclass
class SimPeer:
    """The simulator in its own process; restartable on the same port.

    Attributes:
        autopilot: ``"ardupilot"`` or ``"px4"``.
        udp_to: PX4: the simulator sends to this UDP port (as PX4 SITL sends
            to 14540); ArduPilot: ``None``, it listens on TCP (as on 5760).
        port: the TCP port it listens on (ArduPilot).
    """

    autopilot: str
    udp_to: int | None = None
    port: int = 0
    sim: SimProcess | None = None
    _url: str | None = None

    async def start(self) -> int:
        """Start the simulator (on the same port as before); return its port."""
        if self.udp_to is not None:
            url = f"udpout://127.0.0.1:{self.udp_to}"
        else:
            url = self._url or "tcpin://127.0.0.1:0"
        self.sim = await asyncio.to_thread(
            start_sim,
            self.autopilot,
            mavlink=url,
            speedup=SIM_SPEEDUP,
            ready_delay_s=1.0,
            boot_delay_s=0.2,
        )
        self._url = self.sim.mavlink_url
        self.port = int(self.sim.mavlink_url.rpartition(":")[2])
        return self.port

    async def status(self) -> dict[str, Any]:
        """Return the simulator's state (``control status``)."""
        assert self.sim is not None
        return await asyncio.to_thread(self.sim.status)

    async def control(self, command: str) -> str:
        """Send one control command (``deny-next``, ``silent 2``...)."""
        assert self.sim is not None
        return await asyncio.to_thread(self.sim.control, command)

    async def kill(self) -> None:
        """SIGKILL the simulator (a crash), and reap it."""
        sim, self.sim = self.sim, None
        if sim is not None:
            await asyncio.to_thread(sim.kill)
