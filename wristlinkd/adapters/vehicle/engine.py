"""The half of a vehicle link both backends share: bytes in, intents out.

:class:`LinkEngine` owns the byte transport, decodes what the vehicle sends
with pymavlink (:mod:`~wristlinkd.adapters.vehicle.decode`), logs every
frame to the .tlog, and feeds the decoded messages, the setpoints sent and
the daemon's commands, with the loop's time, into
:class:`~wristlinkd.operations.machine.VehicleOperations`: the operations
(take-off, land, hold, loiter, flip), the heartbeat watchdog, the echo guard
and the signing state live there, without I/O. The engine carries out what
comes back (:mod:`~wristlinkd.operations.intents`): events onto the daemon's
channel, log lines, a timer for the next deadline, and commands, which a
backend sends: :class:`~wristlinkd.adapters.vehicle.mavlink.MavlinkLink`
with its own codec, :class:`~wristlinkd.adapters.vehicle.mavsdk.MavsdkLink`
through MAVSDK.

A setpoint with a NaN or infinity goes out as all zeros (never its finite
rest).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections.abc import AsyncIterator, Callable, Coroutine, Sequence
from dataclasses import replace
from typing import Any, ClassVar

from wristlinkd.adapters.vehicle.base import (
    Autopilot,
    EventChannel,
    LinkCommand,
    LinkCounters,
    VehicleLinkSettings,
    VehicleLinkStatus,
    VehicleUnavailable,
    flu_to_body_ned,
)
from wristlinkd.adapters.vehicle.decode import decode
from wristlinkd.adapters.vehicle.tlog import TlogWriter
from wristlinkd.adapters.vehicle.transport import ByteTransport, open_transport
from wristlinkd.core.clock import Clock
from wristlinkd.core.effects import SetpointFlu
from wristlinkd.core.endpoints import Scheme
from wristlinkd.core.events import VehicleEvent
from wristlinkd.core.telemetry import VehicleTelemetry
from wristlinkd.operations.flows import TELEMETRY_RATES_HZ, StepFailed
from wristlinkd.operations.intents import (
    CancelCommand,
    Identified,
    Intent,
    LinkUp,
    Note,
    RcOverride,
    Report,
    SendCommand,
    TelemetryChanged,
    WrongAutopilot,
)
from wristlinkd.operations.machine import OperationsConfig, VehicleOperations

__all__ = [
    "COMPONENT_ID",
    "SETPOINT_FRAME",
    "SETPOINT_TYPE_MASK",
    "TELEMETRY_RATES_HZ",
    "LinkEngine",
    "StepFailed",
]

log = logging.getLogger(__name__)

#: MAV_COMP_ID_ONBOARD_COMPUTER: a companion computer on the vehicle.
COMPONENT_ID = 191
#: MAV_FRAME_BODY_NED: x forward, y right, z down, rotated by yaw only.
SETPOINT_FRAME = 8
#: Ignore position (1|2|4), acceleration (64|128|256) and yaw (1024): use
#: vx, vy, vz and yaw_rate. ArduCopter holds silently if one velocity is
#: ignored (1511) or the frame is unsupported (FIRMWARE-NOTES.md).
SETPOINT_TYPE_MASK = 1479

MAVLINK_IFLAG_SIGNED = 1
RESULT_ACCEPTED = 0
RESULT_IN_PROGRESS = 5
RESULTS = {
    1: "temporarily rejected",
    2: "denied",
    3: "unsupported",
    4: "failed",
    6: "cancelled",
}


class LinkEngine:
    """Transport, decoding and the operations' intents; subclasses say how to send.

    Args:
        settings: the link's parameters.
        decoder: a pymavlink dialect ``MAVLink`` object that parses what the
            vehicle sends (set up for signing by the backend if needed).
        clock: monotonic seconds (defaults to the running loop's clock).
        wall_clock: Unix seconds, for .tlog stamps and signing timestamps.
        tlog: where to log every frame sent and received, or ``None``.
    """

    #: The backend lands with its own call (no DO_SET_MODE, no confirmation).
    LANDS_BY_ACTION: ClassVar[bool] = False
    #: The backend can stream RC overrides (ArduCopter flips).
    FLIPS_BY_RC: ClassVar[bool] = False

    def __init__(
        self,
        settings: VehicleLinkSettings,
        decoder: Any,
        *,
        clock: Clock | None = None,
        wall_clock: Callable[[], float] = time.time,
        tlog: TlogWriter | None = None,
    ) -> None:
        self.settings = settings
        self._decoder = decoder
        self._clock_fn = clock
        self._wall = wall_clock
        self._tlog = tlog
        self._ops = VehicleOperations(
            OperationsConfig(
                autopilot=settings.autopilot,
                heartbeat_timeout_s=settings.heartbeat_timeout_s,
                takeoff_timeout_s=settings.takeoff_timeout_s,
                landing_timeout_s=settings.landing_timeout_s,
                flips_enabled=settings.flips_enabled,
                flip_min_height_m=settings.flip_min_height_m,
                flip_step_timeout_s=settings.flip_step_timeout_s,
                have_signing_key=settings.signing_key is not None,
                land_by_action=self.LANDS_BY_ACTION,
                flips_by_rc=self.FLIPS_BY_RC,
            )
        )
        self._transport: ByteTransport | None = None
        self._events: EventChannel | None = None
        self._first_heartbeat: asyncio.Event | None = None
        self._timer: asyncio.TimerHandle | None = None
        self._timer_due: float | None = None
        self._tasks: set[asyncio.Task[None]] = set()
        self._commands: dict[int, asyncio.Task[None]] = {}
        self._counters = LinkCounters()
        self._boot_s = 0.0
        self._snapshot_cache: VehicleTelemetry | None = None
        self._closed = False

    # -- what a backend provides ---------------------------------------------

    async def _started(self) -> None:
        """Run once the transport is open (start heartbeats...)."""

    async def _closing(self) -> None:
        """Run before the transport closes (release overrides...)."""

    def _identified(self, system_id: int) -> None:
        """Learn the vehicle's system id (our heartbeats use it from now on)."""

    def _send_setpoint(
        self,
        time_boot_ms: int,
        target: tuple[int, int],
        velocity: tuple[float, float, float],
        yaw_rate: float,
    ) -> bool:
        """Send one SET_POSITION_TARGET_LOCAL_NED; return whether it went out."""
        raise NotImplementedError

    async def _command(self, name: str, command: int, params: Sequence[float]) -> None:
        """Send a COMMAND_LONG until acknowledged.

        Raises:
            StepFailed: refused, never acknowledged, or the link was lost.
        """
        raise NotImplementedError

    async def _send_command(self, intent: SendCommand) -> None:
        """Carry out a :class:`SendCommand` (MAVSDK: its Action calls)."""
        await self._command(intent.name, intent.command, intent.params)

    def _rc_override(self, roll_us: int | None) -> None:
        """Stream RC overrides with this roll, or release them (``None``)."""

    def _on_command_ack(self, msg: Any) -> None:
        """Hand a COMMAND_ACK to the backend's pending command, if any."""

    def _signing_state(self) -> str:
        """Return the signing state for :class:`VehicleLinkStatus`."""
        return "off"

    def _no_ack_hint(self) -> str:
        """Return why commands may go unacknowledged, or ``""``."""
        return ""

    # -- the VehicleLink interface -------------------------------------------

    @property
    def telemetry(self) -> VehicleTelemetry:
        """Return the latest telemetry snapshot."""
        if self._snapshot_cache is None:
            ops = self._ops
            self._snapshot_cache = ops.tracker.snapshot(
                self._now(), ops.link_ok, ops.heard
            )
        return self._snapshot_cache

    @property
    def status(self) -> VehicleLinkStatus:
        """Return link health counters and the last command result."""
        t = self._transport
        ops = self._ops
        return VehicleLinkStatus(
            connected=bool(t and t.connected),
            local_port=t.local_port if t else None,
            system_id=ops.target[0] if ops.target else None,
            signing=self._signing_state(),
            tlog_path=str(self._tlog.path) if self._tlog and self._tlog.path else "",
            counters=replace(
                self._counters,
                last_command=ops.last_command,
                last_result=ops.last_result,
                setpoint_ignored=ops.guard.ignored,
            ),
        )

    async def start(self) -> None:
        """Open the transport and the flight log; start the backend's heartbeat.

        Raises:
            TransportUnavailable: the endpoint cannot be opened.
        """
        loop = asyncio.get_running_loop()
        if self._clock_fn is None:
            self._clock_fn = loop.time
        self._boot_s = self._now()
        self._events = EventChannel(self.settings.telemetry_rate_hz, self._now)
        self._first_heartbeat = asyncio.Event()
        self._transport = await open_transport(
            self.settings.endpoint, self.receive, self._on_connection
        )
        if self._tlog is not None:
            self._tlog.open()
        await self._started()
        log.info("vehicle link on %s (%s)", self.settings.endpoint, self._autopilot)

    async def wait_heartbeat(self, timeout_s: float) -> None:
        """Return once the vehicle's first heartbeat has arrived.

        Raises:
            VehicleUnavailable: none within ``timeout_s``, with the likely cause.
        """
        assert self._first_heartbeat is not None, "start() first"
        try:
            async with asyncio.timeout(timeout_s):
                await self._first_heartbeat.wait()
        except TimeoutError:
            raise VehicleUnavailable(self._why_silent(timeout_s)) from None
        if not self._ops.heard:
            raise VehicleUnavailable(self._why_silent(timeout_s))

    def stream(self, setpoint: SetpointFlu) -> None:
        """Send one body-frame velocity + yaw-rate setpoint now.

        Never blocks, never raises, never repeats. Dropped (and counted) while
        no vehicle has been heard, and while ArduCopter takes off: a velocity
        setpoint would end GUIDED's take-off sub-mode (mode_guided.cpp).
        """
        c = self._counters
        ops = self._ops
        target = ops.target
        if target is None or ops.suppress_setpoints or self._closed:
            c.setpoints_dropped += 1
            return
        if not (
            math.isfinite(setpoint.forward_m_s)
            and math.isfinite(setpoint.left_m_s)
            and math.isfinite(setpoint.up_m_s)
            and math.isfinite(setpoint.yaw_rate_rad_s)
        ):
            # The core never streams one (this is the last line, and a bug):
            # flu_to_body_ned fails closed, every component zero.
            c.invalid_setpoints += 1
            log.error("non-finite setpoint %s: sent all zeros instead", setpoint)
        vx, vy, vz, yaw_rate = flu_to_body_ned(setpoint)
        now = self._now()
        boot_ms = int((now - self._boot_s) * 1000) & 0xFFFFFFFF
        if not self._send_setpoint(boot_ms, target, (vx, vy, vz), yaw_rate):
            c.setpoints_dropped += 1
            return
        c.setpoints_sent += 1
        intents = ops.setpoint_sent(now, vx, vy, vz)
        if intents:
            self._carry_out(intents)
        log.debug("setpoint frd vx=%.2f vy=%.2f vz=%.2f r=%.2f", vx, vy, vz, yaw_rate)

    def command(self, command: LinkCommand) -> None:
        """Start ``command``; its outcome is an event.

        A new command cancels a running one, except a flip, which finishes
        (its recovery steps must run) before the new command starts.
        """
        if self._closed:
            return
        self._carry_out(self._ops.request(command, self._now()))

    def events(self) -> AsyncIterator[VehicleEvent]:
        """Yield vehicle events until :meth:`close`."""
        assert self._events is not None, "start() first"
        return self._events.__aiter__()

    async def close(self) -> None:
        """Stop every task, let the backend clean up, close transport and log."""
        if self._closed:
            return
        self._closed = True
        self._carry_out(self._ops.close())
        if self._timer is not None:
            self._timer.cancel()
        tasks = list(self._tasks)
        for task in tasks:
            task.cancel()
        for task in tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await task
        await self._closing()
        if self._events is not None:
            self._events.close()
        if self._transport is not None:
            await self._transport.close()
        if self._tlog is not None:
            self._tlog.close()

    def receive(self, data: bytes) -> None:
        """Decode bytes from the vehicle (the transport's callback)."""
        now = self._now()
        wall = self._wall()
        try:
            messages = self._decoder.parse_buffer(data)
        except Exception:  # the codec must never take the link down
            log.exception("MAVLink parser failed; resetting it")
            self._counters.bad_frames += 1
            self._decoder.buf = bytearray()
            self._decoder.buf_index = 0
            return
        if messages:
            for msg in messages:
                try:
                    self._on_message(msg, now, wall)
                except Exception:  # a bug or a value we did not foresee
                    self._counters.bad_frames += 1
                    log.exception("error handling %s; ignored", msg.get_type())
            self._carry_out(self._ops.settle(now))

    # -- receiving -------------------------------------------------------------

    def _on_message(self, msg: Any, now: float, wall: float) -> None:
        if msg.get_type() == "BAD_DATA":
            self._counters.bad_frames += 1
            if "signature" in str(getattr(msg, "reason", "")).lower():
                self._carry_out(self._ops.bad_signature())
            return
        if self._tlog is not None:
            self._tlog.write(bytes(msg.get_msgbuf()), wall)
        self._counters.messages_in += 1
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        signed = bool(msg.get_header().incompat_flags & MAVLINK_IFLAG_SIGNED)
        decoded = decode(msg)
        self._carry_out(self._ops.receive(src, decoded, signed, now))
        if msg.get_type() == "COMMAND_ACK" and src == self._ops.target:
            self._on_command_ack(msg)

    def _on_connection(self, up: bool) -> None:
        log.info("vehicle transport %s", "connected" if up else "disconnected")

    # -- carrying out the operations' intents ----------------------------------

    def _carry_out(self, intents: Sequence[Intent]) -> None:
        for intent in intents:
            match intent:
                case TelemetryChanged(urgent=urgent):
                    self._snapshot_cache = None
                    if self._events is not None:
                        self._events.publish_telemetry(lambda: self.telemetry, urgent)
                case Report(event=event):
                    if self._events is not None:
                        self._events.put(event)
                case SendCommand():
                    self._commands[intent.key] = self._spawn(
                        self._run_command(intent), intent.name
                    )
                case CancelCommand(key=key):
                    task = self._commands.pop(key, None)
                    if task is not None:
                        task.cancel()
                case Note(level=level, text=text):
                    log.log(level, "%s", text)
                case Identified(system_id=system_id):
                    self._identified(system_id)
                case LinkUp(first=first):
                    if first:
                        assert self._first_heartbeat is not None
                        self._first_heartbeat.set()
                case WrongAutopilot():
                    assert self._first_heartbeat is not None
                    self._first_heartbeat.set()  # wait_heartbeat fails now
                case RcOverride(roll_us=roll):
                    self._rc_override(roll)
        self._schedule()

    async def _run_command(self, intent: SendCommand) -> None:
        try:
            await self._send_command(intent)
        except StepFailed as e:
            error: str | None = str(e)
        except Exception as e:  # a bug: the operation fails, the link lives on
            log.exception("%s: internal error", intent.name)
            error = f"internal error: {e}"
        else:
            error = None
        if self._commands.get(intent.key) is not asyncio.current_task():
            return  # cancelled meanwhile: nobody waits for it
        del self._commands[intent.key]
        self._carry_out(self._ops.command_done(intent.key, error, self._now()))

    def _schedule(self) -> None:
        """Keep one timer at the operations' next deadline."""
        due = self._ops.next_deadline()
        if due == self._timer_due or self._closed:
            return
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
        self._timer_due = due
        if due is not None:
            delay = max(0.0, due - self._now())
            self._timer = asyncio.get_running_loop().call_later(delay, self._tick)

    def _tick(self) -> None:
        self._timer = None
        self._timer_due = None
        self._carry_out(self._ops.tick(self._now()))

    # -- plumbing --------------------------------------------------------------

    @property
    def _target(self) -> tuple[int, int] | None:
        return self._ops.target

    @property
    def _link_ok(self) -> bool:
        return self._ops.link_ok

    def _said_since(self, since: float) -> str:
        return self._ops.said_since(since)

    def _now(self) -> float:
        clock = self._clock_fn
        return clock() if clock is not None else asyncio.get_running_loop().time()

    @property
    def _autopilot(self) -> str:
        return "PX4" if self.settings.autopilot is Autopilot.PX4 else "ArduPilot"

    def _spawn(self, coro: Coroutine[Any, Any, None], name: str) -> asyncio.Task[None]:
        task = asyncio.get_running_loop().create_task(coro, name=f"vehicle {name}")
        self._tasks.add(task)
        task.add_done_callback(self._task_done)
        return task

    def _task_done(self, task: asyncio.Task[None]) -> None:
        self._tasks.discard(task)
        if task.cancelled():
            return
        exc = task.exception()
        if exc is not None:
            log.error("%s crashed", task.get_name(), exc_info=exc)

    def _why_silent(self, timeout_s: float) -> str:
        where = str(self.settings.endpoint)
        base = f"no heartbeat from {where} within {timeout_s:.1f} s"
        t = self._transport
        bad_signatures = self._ops.signing.bad_signatures
        if self._ops.problem:
            return f"{base}: {self._ops.problem}"
        if bad_signatures:
            return (
                f"{base}: {bad_signatures} frames failed the MAVLink "
                "signature check; vehicle.signing_key_file does not match the "
                "autopilot's key"
            )
        if t is None or t.stats.bytes_in == 0:
            scheme = self.settings.endpoint.scheme
            if scheme is Scheme.TCPOUT and t is not None and t.stats.connects == 0:
                return f"{base}: could not connect (is the autopilot or SITL running?)"
            return f"{base}: nothing received (is the autopilot sending here?)"
        if self._counters.messages_in == 0:
            return (
                f"{base}: {t.stats.bytes_in} bytes but no valid MAVLink frame "
                "(wrong baud rate, or not MAVLink?)"
            )
        return f"{base}: MAVLink traffic, but no autopilot heartbeat in it"
