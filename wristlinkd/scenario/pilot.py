"""A scripted pilot: a watch on a WebSocket or UDP that reacts to what the daemon says.

Unlike ``wristlinkd replay`` (a fixed recording), the scripted pilot decides
its next move from the downlink, as a person would: perform Up, keep the arm
still until the watch says "hovering", then perform Circle, and so on. It
streams samples at the watch's real rate the whole time (still samples while
it waits), so the daemon never sees a lost watch unless the script says so.

Everything it receives is kept with the daemon-side arrival time, for the
demo's timeline and the tests' assertions. The transport is the URL's
(``ws://`` JSON or ``udp://`` tagged binary, :mod:`wristlinkd.scenario.links`);
both reconnect as a watch app would, so the pilot survives a daemon restart.
"""

from __future__ import annotations

import asyncio
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from wristlinkd.core.protocol import Haptic, StateReport
from wristlinkd.core.signals import ImuSample
from wristlinkd.scenario.links import LinkError, WatchLink, open_link
from wristlinkd.scenario.motion import WatchMotion

__all__ = ["PilotError", "Received", "ScriptedPilot"]


class PilotError(RuntimeError):
    """The daemon did not answer as the script expected."""


@dataclass(frozen=True, slots=True)
class Received:
    """One downlink message and when it arrived (monotonic seconds)."""

    at: float
    message: object


@dataclass
class _State:
    state: str = "autonomous"
    phase: str = "idle"
    received: list[Received] = field(default_factory=list)
    changed: asyncio.Event = field(default_factory=asyncio.Event)


class ScriptedPilot:
    """Fly the daemon from a script, over ``ws://HOST:PORT/v1/watch`` or ``udp://``."""

    def __init__(
        self,
        url: str,
        token: str,
        motion: WatchMotion,
        *,
        watch_id: str = "scripted",
        clock: Callable[[], float] = time.monotonic,
        on_send: Callable[[int, ImuSample], None] | None = None,
        keep_sent: int | None = None,
    ) -> None:
        self.url = url
        self.token = token
        self.motion = motion
        self.watch_id = watch_id
        self.clock = clock
        self.on_send = on_send
        self._link: WatchLink | None = None
        self._seq = 0
        self._s = _State()
        self._next_send: float | None = None
        #: (send time, sample), the newest ``keep_sent`` (all by default).
        self.sent: deque[tuple[float, ImuSample]] = deque(maxlen=keep_sent)

    # -- connection ------------------------------------------------------------

    async def __aenter__(self) -> ScriptedPilot:
        link = open_link(
            self.url, self.token, self.watch_id, self.motion.rate_hz, self._got
        )
        try:
            await link.open()
        except LinkError as e:
            raise PilotError(str(e)) from e
        self._link = link
        return self

    async def __aexit__(self, *exc: object) -> None:
        if self._link is not None:
            await self._link.close()

    @property
    def link(self) -> WatchLink:
        """Return the transport (for its counters and, in fault tests, its socket)."""
        assert self._link is not None, "use the pilot as an async context manager"
        return self._link

    def _got(self, message: object) -> None:
        self._s.received.append(Received(self.clock(), message))
        if isinstance(message, StateReport):
            self._s.state, self._s.phase = message.state, message.phase
        self._s.changed.set()

    # -- what came back ----------------------------------------------------------

    @property
    def state(self) -> str:
        """Return the last state the daemon reported."""
        return self._s.state

    @property
    def phase(self) -> str:
        """Return the last phase the daemon reported."""
        return self._s.phase

    @property
    def received(self) -> list[Received]:
        """Return every downlink message so far."""
        return self._s.received

    def states(self) -> list[StateReport]:
        """Return the state messages so far."""
        return [
            r.message for r in self._s.received if isinstance(r.message, StateReport)
        ]

    def haptics(self) -> list[tuple[float, Haptic]]:
        """Return the haptic messages so far, with arrival times."""
        return [
            (r.at, r.message) for r in self._s.received if isinstance(r.message, Haptic)
        ]

    # -- moving ------------------------------------------------------------------

    async def send(self, samples: Sequence[ImuSample]) -> None:
        """Send samples paced at the watch's rate (one message per sample)."""
        link = self.link
        period = 1.0 / self.motion.rate_hz
        for sample in samples:
            now = self.clock()
            if self._next_send is None or self._next_send < now - 0.5:
                self._next_send = now
            delay = self._next_send - now
            if delay > 0:
                await asyncio.sleep(delay)
            self._seq += 1
            await link.send(self._seq, sample)
            self.sent.append((self.clock(), sample))
            if self.on_send is not None:
                self.on_send(self._seq, sample)
            self._next_send += period

    async def still(self, duration_s: float) -> None:
        """Keep the arm still for a while."""
        await self.send(self.motion.still(duration_s))

    async def gesture(self, label: str) -> None:
        """Perform one gesture."""
        await self.send(self.motion.gesture(label))

    async def tilt(
        self,
        roll_rad: float = 0.0,
        pitch_rad: float = 0.0,
        yaw_rad: float = 0.0,
        ramp_s: float = 0.8,
        hold_s: float = 2.0,
        back: bool = True,
    ) -> None:
        """Tilt the forearm (see :meth:`WatchMotion.tilt`)."""
        await self.send(
            self.motion.tilt(roll_rad, pitch_rad, yaw_rad, ramp_s, hold_s, back)
        )

    async def until(
        self, condition: Callable[[ScriptedPilot], bool], timeout_s: float, what: str
    ) -> None:
        """Keep still, streaming, until ``condition`` holds.

        Raises:
            PilotError: naming ``what`` and the last state, on timeout.
        """
        deadline = self.clock() + timeout_s
        while not condition(self):
            if self.clock() > deadline:
                raise PilotError(
                    f"timed out after {timeout_s:g} s waiting for {what}; the watch "
                    f"says "
                    f"{self.state} ({self.phase})"
                )
            await self.still(0.1)

    async def command(
        self,
        label: str,
        done: Callable[[ScriptedPilot], bool],
        what: str,
        *,
        attempts: int = 4,
        settle_s: float = 2.0,
    ) -> int:
        """Perform a gesture until ``done`` holds, as a person repeats one not taken.

        Returns:
            How many attempts it took.

        Raises:
            PilotError: if it never took.
        """
        for attempt in range(1, attempts + 1):
            await self.gesture(label)
            deadline = self.clock() + settle_s
            while self.clock() < deadline:
                if done(self):
                    return attempt
                await self.still(0.1)
        raise PilotError(
            f"{label!r} never led to {what}; the watch says {self.state} ({self.phase})"
        )

    async def until_state(
        self, state: str, timeout_s: float, phase: str = "idle"
    ) -> None:
        """Keep still until the daemon reports ``state`` in ``phase``."""
        await self.until(
            lambda p: p.state == state and p.phase == phase,
            timeout_s,
            f"{state} ({phase})",
        )
