"""The ``VehicleLink`` interface the daemon drives, and what every backend shares.

A backend turns the core's requests into autopilot traffic and the
autopilot's traffic into core events:

* :meth:`VehicleLink.stream` sends one body-frame velocity + yaw-rate setpoint
  *now*; the daemon calls it every control tick. A backend never repeats a
  setpoint by itself (STYLE.md section 5.1): if the daemon stalls, the
  autopilot's own offboard / guided timeout must notice.
* :meth:`VehicleLink.command` starts a supervised task for Takeoff, Land,
  Hold, Flip or :class:`Loiter`; its outcome arrives as core events
  (:class:`~wristlinkd.core.events.TakeoffCompleted`, ``CommandRejected``...),
  never as an exception.
* :meth:`VehicleLink.events` yields those events, link loss and restoration,
  and :class:`~wristlinkd.core.events.TelemetryUpdated` at a bounded rate.

Lifecycle::

    link = MavlinkLink(settings, tlog=writer)
    await link.start()                     # TransportUnavailable -> exit 69
    await link.wait_heartbeat(settings.connect_timeout_s)  # VehicleUnavailable
    async for event in link.events(): ...  # until close()
    link.stream(setpoint)                  # every control tick
    link.command(Takeoff(2.5))
    await link.close()
"""

from __future__ import annotations

import asyncio
import math
import string
from collections import deque
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

from wristlinkd.core.clock import Clock
from wristlinkd.core.effects import (
    SetpointFlu,
)
from wristlinkd.core.endpoints import Endpoint
from wristlinkd.core.errors import WristlinkError
from wristlinkd.core.events import (
    TelemetryUpdated,
    VehicleEvent,
)
from wristlinkd.core.telemetry import VehicleTelemetry
from wristlinkd.operations.commands import (
    LinkCommand,
    Loiter,
    command_name,
    failure_event,
)
from wristlinkd.operations.flows import MIN_STREAM_BEFORE_MODE_S
from wristlinkd.operations.modes import Autopilot

__all__ = [
    "MIN_STREAM_BEFORE_MODE_S",
    "Autopilot",
    "EventChannel",
    "LinkCommand",
    "LinkCounters",
    "Loiter",
    "SigningKeyError",
    "VehicleLink",
    "VehicleLinkSettings",
    "VehicleLinkStatus",
    "VehicleUnavailable",
    "command_name",
    "failure_event",
    "flu_to_body_ned",
    "read_signing_key",
]


class VehicleUnavailable(WristlinkError):
    """No usable vehicle answered in time (the daemon exits 69)."""


class SigningKeyError(WristlinkError):
    """The MAVLink signing key file is missing or malformed."""


@dataclass(frozen=True, slots=True)
class VehicleLinkSettings:
    """Everything a backend needs, as plain values (the daemon maps config).

    Attributes:
        autopilot: the flight stack the configuration names.
        endpoint: where the vehicle is.
        setpoint_rate_hz: the daemon's minimum stream rate (for the
            stream-continuity check before mode switches).
        heartbeat_timeout_s: nothing (no heartbeat, no telemetry) from the
            vehicle this long -> ``VehicleLinkLost``.
        command_timeout_s: wait this long for each COMMAND_ACK...
        command_attempts: ...and send a command at most this many times.
        telemetry_rate_hz: ``TelemetryUpdated`` at most this often (state
            changes such as arming or a mode change go out at once).
        flips_enabled: whether Flip may run at all.
        flip_min_height_m: refuse a flip below this height above home.
        flip_step_timeout_s: each flip step (mode switch, the roll, the
            return to ALT_HOLD) must finish within this.
        takeoff_timeout_s: the climb must reach the height within this.
        landing_timeout_s: touchdown and disarm must happen within this.
        gcs_system_id: the system id ArduPilot takes RC overrides from
            (its ``SYSID_MYGCS`` / ``MAV_GCS_SYSID``); used only during flips.
        signing_key: the MAVLink 2 signing key (32 bytes), or ``None``.
    """

    autopilot: Autopilot
    endpoint: Endpoint
    setpoint_rate_hz: float = 20.0
    heartbeat_timeout_s: float = 2.0
    command_timeout_s: float = 1.0
    command_attempts: int = 3
    telemetry_rate_hz: float = 10.0
    flips_enabled: bool = False
    flip_min_height_m: float = 6.0
    flip_step_timeout_s: float = 4.0
    takeoff_timeout_s: float = 60.0
    landing_timeout_s: float = 90.0
    gcs_system_id: int = 255
    signing_key: bytes | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        for name in (
            "setpoint_rate_hz",
            "heartbeat_timeout_s",
            "command_timeout_s",
            "telemetry_rate_hz",
            "flip_step_timeout_s",
            "takeoff_timeout_s",
            "landing_timeout_s",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and positive, got {value}")
        if self.command_attempts < 1:
            raise ValueError("command_attempts must be at least 1")
        if not 1 <= self.gcs_system_id <= 255:
            raise ValueError("gcs_system_id must be in 1..255")
        if self.signing_key is not None and len(self.signing_key) != 32:
            raise ValueError("a MAVLink signing key is 32 bytes")


@dataclass(slots=True)
class LinkCounters:
    """What a link counts and its last command (a copy in :class:`VehicleLinkStatus`).

    Attributes:
        last_command: the last command the backend ran, e.g. ``"takeoff"``.
        last_result: its outcome in words (``"ok"``, ``"arm: denied"``...).
        setpoints_sent: SET_POSITION_TARGET_LOCAL_NED messages sent.
        setpoints_dropped: setpoints not sent (no vehicle heard yet, or an
            ArduCopter take-off in progress).
        invalid_setpoints: setpoints with a non-finite value (sent as zeros).
        messages_in: MAVLink messages received and decoded.
        bad_frames: undecodable or badly signed frames received.
        setpoint_ignored: the autopilot's POSITION_TARGET_LOCAL_NED echo
            disagrees with what we send (the silent-stop guard).
    """

    last_command: str = ""
    last_result: str = ""
    setpoints_sent: int = 0
    setpoints_dropped: int = 0
    invalid_setpoints: int = 0
    messages_in: int = 0
    bad_frames: int = 0
    setpoint_ignored: bool = False


@dataclass(frozen=True, slots=True)
class VehicleLinkStatus:
    """Link health for the status endpoint and the log (not a core input).

    Attributes:
        connected: whether the transport has a peer.
        local_port: the local UDP / TCP port (listening schemes and UDP).
        system_id: the vehicle's MAVLink system id, once heard.
        signing: ``"off"``, ``"on"``, or a warning such as
            ``"vehicle signs, we do not"``.
        tlog_path: the flight log being written, if any.
        counters: a copy of the link's counters.
    """

    connected: bool = False
    local_port: int | None = None
    system_id: int | None = None
    signing: str = "off"
    tlog_path: str = ""
    counters: LinkCounters = field(default_factory=LinkCounters)


class VehicleLink(Protocol):
    """What the daemon drives; every backend implements it."""

    @property
    def telemetry(self) -> VehicleTelemetry:
        """Return the latest telemetry snapshot."""
        ...

    @property
    def status(self) -> VehicleLinkStatus:
        """Return link health counters and the last command result."""
        ...

    async def start(self) -> None:
        """Open the transport and start heartbeats and the link watchdog.

        Raises:
            TransportUnavailable: the endpoint cannot be opened.
        """
        ...

    async def wait_heartbeat(self, timeout_s: float) -> None:
        """Return once the vehicle's first heartbeat has arrived.

        Raises:
            VehicleUnavailable: none within ``timeout_s`` (with the likely
                cause: nothing connected, bad signatures, wrong autopilot).
        """
        ...

    def stream(self, setpoint: SetpointFlu) -> None:
        """Send one setpoint now; never blocks, never raises, never repeats."""
        ...

    def command(self, command: LinkCommand) -> None:
        """Start ``command`` as a supervised task; its outcome is an event."""
        ...

    def events(self) -> AsyncIterator[VehicleEvent]:
        """Yield vehicle events until :meth:`close`."""
        ...

    async def close(self) -> None:
        """Stop every task, release RC overrides, close the transport."""
        ...


def flu_to_body_ned(setpoint: SetpointFlu) -> tuple[float, float, float, float]:
    """Return ``(vx, vy, vz, yaw_rate)`` in MAVLink's MAV_FRAME_BODY_NED.

    The core's frame is forward-left-up with yaw rate counter-clockwise
    positive (SPEC "Teleoperation control law"); MAVLink's body frame is
    forward-right-down with yaw rate clockwise positive (seen from above).
    A NaN or infinity in any component fails closed: all four become 0 (the
    finite rest of a broken setpoint is no safer than the broken part; the
    caller counts it).
    """
    sp = setpoint
    values = (sp.forward_m_s, sp.left_m_s, sp.up_m_s, sp.yaw_rate_rad_s)
    if not all(math.isfinite(v) for v in values):
        return (0.0, 0.0, 0.0, 0.0)
    return (sp.forward_m_s, -sp.left_m_s, -sp.up_m_s, -sp.yaw_rate_rad_s)


def read_signing_key(path: str | Path) -> bytes:
    """Read a MAVLink 2 signing key: 32 raw bytes, or 64 hex digits.

    Raises:
        SigningKeyError: the file is unreadable or holds something else.
    """
    try:
        data = Path(path).read_bytes()
    except OSError as e:
        raise SigningKeyError(
            f"cannot read signing key {path}: {e.strerror or e}"
        ) from None
    text = data.strip()
    if len(text) == 64 and all(chr(c) in string.hexdigits for c in text):
        return bytes.fromhex(text.decode())
    if len(data) == 32:
        return data
    raise SigningKeyError(
        f"signing key {path} must hold 32 raw bytes or 64 hex digits "
        f"(it has {len(data)} bytes)"
    )


class EventChannel:
    """Vehicle events for one consumer: never dropped, telemetry coalesced.

    Command outcomes and link changes queue in order; telemetry keeps only
    the newest snapshot, published at most every ``1 / rate_hz`` seconds
    unless :meth:`publish_telemetry` is called with ``urgent=True``.
    """

    def __init__(self, rate_hz: float, clock: Clock) -> None:
        self._period_s = 1.0 / rate_hz
        self._clock = clock
        self._queue: deque[VehicleEvent] = deque()
        self._pending: Callable[[], VehicleTelemetry] | None = None
        self._last_published = -math.inf
        self._wake = asyncio.Event()
        self._timer: asyncio.TimerHandle | None = None
        self._closed = False

    def put(self, event: VehicleEvent) -> None:
        """Queue an event (a pending telemetry snapshot goes out first)."""
        if self._closed:
            return
        self._flush_pending()
        self._queue.append(event)
        self._wake.set()

    def publish_telemetry(
        self, build: Callable[[], VehicleTelemetry], urgent: bool
    ) -> None:
        """Offer a snapshot; it is built and goes out now, or when the rate allows.

        Args:
            build: returns the snapshot; called only when it is sent.
            urgent: a state flag changed (armed, mode, ready...): send now.
        """
        if self._closed:
            return
        self._pending = build
        now = self._clock()
        due = self._last_published + self._period_s
        if urgent or now >= due:
            self._flush_pending()
        elif self._timer is None:
            loop = asyncio.get_running_loop()
            self._timer = loop.call_later(due - now, self._on_timer)

    def _on_timer(self) -> None:
        self._timer = None
        self._flush_pending()

    def _flush_pending(self) -> None:
        if self._pending is None:
            return
        build, self._pending = self._pending, None
        self._queue.append(TelemetryUpdated(build()))
        self._last_published = self._clock()
        self._wake.set()

    def close(self) -> None:
        """End the iteration once the queued events are consumed."""
        self._closed = True
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
        self._wake.set()

    def get_nowait(self) -> VehicleEvent | None:
        """Return the next queued event, or ``None``."""
        return self._queue.popleft() if self._queue else None

    async def __aiter__(self) -> AsyncIterator[VehicleEvent]:
        while True:
            while self._queue:
                yield self._queue.popleft()
            if self._closed:
                return
            self._wake.clear()
            await self._wake.wait()
