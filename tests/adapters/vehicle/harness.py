"""A vehicle link, its peer in another process, and the daemon's side of the loop.

:func:`open_rig` starts the peer, connects a backend to it over a real
socket, drains the link's events into an :class:`EventLog` and streams
setpoints at 20 Hz as the daemon would (:class:`Streamer`).
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, TypeVar

from tests.adapters.vehicle.peerproc import PeerProcess
from tests.adapters.vehicle.simpeer import SimPeer
from tests.conftest import TICK_S, WAIT_S
from wristlinkd.adapters.vehicle.backends import create_link
from wristlinkd.adapters.vehicle.base import (
    Autopilot,
    VehicleLink,
    VehicleLinkSettings,
)
from wristlinkd.adapters.vehicle.tlog import TlogWriter
from wristlinkd.core.effects import SetpointFlu
from wristlinkd.core.endpoints import parse_endpoint
from wristlinkd.core.events import VehicleEvent

E = TypeVar("E")

#: The peer's kinematics run this much faster than real time (short tests).
PEER_SPEED = "8"
#: The peer's heartbeat rate, so link loss can be detected quickly.
PEER_HEARTBEAT_HZ = "10"


@dataclass(frozen=True, slots=True)
class Flavour:
    """One backend against one kind of autopilot, played by one kind of peer.

    Attributes:
        backend: ``"mavlink"`` or ``"mavsdk"``.
        autopilot: ``"ardupilot"`` or ``"px4"``.
        peer: ``"script"`` (``peer.py``, which records every frame) or
            ``"sim"`` (the built-in simulator, ``wristlinkd sim``).
    """

    backend: str
    autopilot: str
    peer: str = "script"

    @property
    def id(self) -> str:
        """Return the pytest id."""
        suffix = "-sim" if self.peer == "sim" else ""
        return f"{self.backend}-{self.autopilot}{suffix}"

    @property
    def px4(self) -> bool:
        """Return whether the peer behaves as PX4."""
        return self.autopilot == "px4"


#: Every backend with every autopilot it supports, against the scripted peer...
FLAVOURS = [
    Flavour("mavlink", "ardupilot"),
    Flavour("mavlink", "px4"),
    Flavour("mavsdk", "px4"),
]
#: ...and against the built-in simulator.
SIM_FLAVOURS = [Flavour(f.backend, f.autopilot, "sim") for f in FLAVOURS]


class EventLog:
    """Everything a link emitted, with arrival times and awaitable conditions."""

    def __init__(self) -> None:
        self.items: list[tuple[float, VehicleEvent]] = []
        self._changed = asyncio.Event()

    async def drain(self, link: VehicleLink) -> None:
        """Collect the link's events until it closes."""
        async for event in link.events():
            self.items.append((time.monotonic(), event))
            self._changed.set()

    def mark(self) -> int:
        """Return a position; later waits can look only past it."""
        return len(self.items)

    def of(self, kind: type[E], after: int = 0) -> list[E]:
        """Return the events of one type, in order."""
        return [e for _, e in self.items[after:] if isinstance(e, kind)]

    def time_of(self, event: object) -> float:
        """Return when ``event`` arrived."""
        return next(t for t, e in self.items if e is event)

    async def wait_for(self, *kinds: type[Any], after: int = 0) -> Any:
        """Return the first event of one of ``kinds`` past ``after``."""
        async with asyncio.timeout(WAIT_S):
            while True:
                for _, event in self.items[after:]:
                    if isinstance(event, kinds):
                        return event
                self._changed.clear()
                await self._changed.wait()

    async def until(self, condition: Callable[[], bool]) -> None:
        """Wait until ``condition`` holds (re-checked on every event)."""
        async with asyncio.timeout(WAIT_S):
            while not condition():
                self._changed.clear()
                await self._changed.wait()


class Streamer:
    """Call ``link.stream`` at a fixed rate, as the daemon's control tick does."""

    def __init__(self, link: VehicleLink, rate_hz: float = 20.0) -> None:
        self.link = link
        self.setpoint = SetpointFlu()
        self.running = True
        self._period_s = 1.0 / rate_hz
        self._task: asyncio.Task[None] | None = None

    def start(self) -> None:
        """Start streaming."""
        self._task = asyncio.get_running_loop().create_task(self._run())

    async def _run(self) -> None:
        while True:
            if self.running:
                self.link.stream(self.setpoint)
            await asyncio.sleep(self._period_s)

    async def stop(self) -> None:
        """Stop the task."""
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task


class Peer(Protocol):
    """What a rig needs of its peer process (scripted peer or simulator)."""

    udp_to: int | None
    port: int

    async def start(self) -> int:
        """Start it (on the same port as before); return its port."""
        ...

    async def kill(self) -> None:
        """Kill it (a crash)."""
        ...


@dataclass
class Rig:
    """A connected link, its peer, its events and its setpoint stream."""

    flavour: Flavour
    link: VehicleLink
    peer: Any
    events: EventLog
    streamer: Streamer
    settings: VehicleLinkSettings
    tasks: list[asyncio.Task[None]] = field(default_factory=list)

    async def idle(self, seconds: float) -> None:
        """Let real time pass (only where the behaviour is about time)."""
        await asyncio.sleep(seconds)


async def eventually(check: Callable[[], Awaitable[bool]]) -> None:
    """Poll ``check`` every tick until it holds (for state only a peer knows)."""
    async with asyncio.timeout(WAIT_S):
        # The peer's state lives in another process: there is nothing to await.
        while not await check():  # noqa: ASYNC110
            await asyncio.sleep(TICK_S)


def make_link(
    backend: str, settings: VehicleLinkSettings, tlog: TlogWriter | None
) -> VehicleLink:
    """Build a backend by name."""
    if backend == "mavsdk":
        return create_link("mavsdk", settings, tlog=tlog)
    assert backend == "mavlink", backend
    return create_link("mavlink", settings, tlog=tlog)


@contextlib.asynccontextmanager
async def open_rig(
    flavour: Flavour,
    *,
    peer_options: tuple[str, ...] = (),
    tlog: TlogWriter | None = None,
    connect: bool = True,
    stream: bool = True,
    link_autopilot: str | None = None,
    **settings: Any,
) -> AsyncIterator[Rig]:
    """Run a peer and a link connected to it for the duration of the block.

    Args:
        flavour: the backend, and the autopilot the peer plays.
        peer_options: extra peer arguments.
        tlog: a flight-log writer for the link.
        connect: wait for the first heartbeat before the block.
        stream: stream zero setpoints at 20 Hz from the start.
        link_autopilot: configure the link for another autopilot than the
            peer plays (default: the same).
        settings: overrides of :class:`VehicleLinkSettings` fields.
    """
    peer: Peer
    defaults: dict[str, Any] = {
        # Ten of the peer's heartbeats: a loaded CI box can stall a process
        # for half a second (five were once missed by the signed link).
        "heartbeat_timeout_s": 1.0,
        "command_timeout_s": 0.4,
        "flip_min_height_m": 5.0,
    }
    stream_hz = 20.0
    if flavour.peer == "sim":
        assert not peer_options, "the simulator takes no scripted-peer options"
        peer = SimPeer(flavour.autopilot)
        # 1 Hz simulated heartbeats are 8 Hz here; the daemon's top rate keeps
        # the setpoints above PX4's 2 Hz (simulated).
        stream_hz = 50.0
    else:
        peer = PeerProcess(
            flavour.autopilot,
            ["--speed", PEER_SPEED, "--hb-hz", PEER_HEARTBEAT_HZ, *peer_options],
        )
    defaults.update(settings)
    link: VehicleLink | None = None
    log = EventLog()
    streamer: Streamer | None = None
    tasks: list[asyncio.Task[None]] = []
    try:
        if flavour.px4:
            url = "udpin://127.0.0.1:0"
        else:
            await peer.start()
            url = f"tcpout://127.0.0.1:{peer.port}"
        link_settings = VehicleLinkSettings(
            autopilot=Autopilot(link_autopilot or flavour.autopilot),
            endpoint=parse_endpoint(url),
            **defaults,
        )
        link = make_link(flavour.backend, link_settings, tlog)
        await link.start()
        if flavour.px4:
            peer.udp_to = _local_port(link)
            await peer.start()
        tasks.append(asyncio.get_running_loop().create_task(log.drain(link)))
        if connect:
            await link.wait_heartbeat(WAIT_S)
        streamer = Streamer(link, stream_hz)
        if stream:
            streamer.start()
        yield Rig(flavour, link, peer, log, streamer, link_settings, tasks)
    finally:
        if streamer is not None:
            await streamer.stop()
        if link is not None:
            await link.close()
        for task in tasks:
            async with asyncio.timeout(WAIT_S):
                await task
        await peer.kill()


def _local_port(link: VehicleLink) -> int:
    port = link.status.local_port
    assert port, "the link must listen on a UDP port"
    return port


__all__ = [
    "FLAVOURS",
    "SIM_FLAVOURS",
    "TICK_S",
    "EventLog",
    "Flavour",
    "Rig",
    "Streamer",
    "eventually",
    "make_link",
    "open_rig",
]
