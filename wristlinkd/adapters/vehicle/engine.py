"""The half of a vehicle link both backends share: link state, telemetry, flows.

:class:`LinkEngine` owns the byte transport, decodes what the vehicle sends
with pymavlink (for the telemetry, the heartbeat watchdog and the .tlog),
and runs every flow - take-off, landing, hold, loiter, the flip's checks -
as a coroutine awaiting COMMAND_ACKs and telemetry conditions under
deadlines. A backend supplies how things are *sent*: setpoints, commands,
heartbeats (:class:`~wristlinkd.adapters.vehicle.mavlink.MavlinkLink` with
its own codec, :class:`~wristlinkd.adapters.vehicle.mavsdk.MavsdkLink`
through MAVSDK).

What the autopilots need (FIRMWARE-NOTES.md, issue 5), enforced here:

* at least 1 s of setpoints before any switch into GUIDED / OFFBOARD;
* a take-off is reported only once the firmware says it is over: in the air
  (EXTENDED_SYS_STATE), no longer climbing, at the height (ArduCopter), or
  after PX4's own AUTO.TAKEOFF -> AUTO.LOITER, with a height tolerance that
  survives PX4's estimator (measured on PX4 v1.14 SIH: it hovers 0.4-1 m
  below the request). PX4's take-off altitude is AMSL: it is computed from
  the home PX4 sets when it arms. ArduCopter takes off without our
  setpoints (a velocity setpoint ends GUIDED's take-off sub-mode,
  ``mode_guided.cpp``);
* the POSITION_TARGET_LOCAL_NED echo is checked against what was sent
  (ArduCopter silently holds on a setpoint it cannot use), and leaving
  GUIDED / OFFBOARD by someone else's hand (RC, a ground station, a
  failsafe) is reported the same way: the setpoints are no longer followed;
* a setpoint with a NaN or infinity goes out as all zeros (never its finite
  rest);
* link loss when nothing at all comes from the vehicle for
  ``heartbeat_timeout_s`` (any frame is a sign of life; only a heartbeat
  restores the link); telemetry is asked for again (SET_MESSAGE_INTERVAL)
  every time the link comes up.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections import deque
from collections.abc import AsyncIterator, Callable, Coroutine, Sequence
from dataclasses import dataclass, replace
from typing import Any

from wristlinkd.adapters.vehicle.base import (
    MIN_STREAM_BEFORE_MODE_S,
    Autopilot,
    EventChannel,
    LinkCommand,
    LinkCounters,
    Loiter,
    VehicleLinkSettings,
    VehicleLinkStatus,
    VehicleUnavailable,
    command_name,
    failure_event,
    flu_to_body_ned,
)
from wristlinkd.adapters.vehicle.tlog import TlogWriter
from wristlinkd.adapters.vehicle.tracking import (
    MAV_LANDED_STATE_IN_AIR,
    TelemetryTracker,
)
from wristlinkd.adapters.vehicle.transport import ByteTransport, open_transport
from wristlinkd.core.clock import Clock
from wristlinkd.core.effects import Flip, Hold, Land, SetpointFlu, Takeoff
from wristlinkd.core.endpoints import Scheme
from wristlinkd.core.events import (
    CommandRejected,
    FlipCompleted,
    LandingCompleted,
    TakeoffCompleted,
    VehicleEvent,
    VehicleLinkLost,
    VehicleLinkRestored,
)
from wristlinkd.core.machine_types import FlipDirection
from wristlinkd.core.telemetry import VehicleTelemetry
from wristlinkd.operations.modes import (
    COPTER_LAND,
    PX4_AUTO_LAND,
    PX4_AUTO_LOITER,
    PX4_AUTO_TAKEOFF,
    FlightMode,
    guided_mode,
    mode_name,
)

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
#: The telemetry asked for with MAV_CMD_SET_MESSAGE_INTERVAL, by message id.
TELEMETRY_RATES_HZ: dict[int, float] = {
    1: 2.0,  # SYS_STATUS: battery, PX4's pre-arm bit
    30: 20.0,  # ATTITUDE: yaw for SPEC eq. 2
    32: 10.0,  # LOCAL_POSITION_NED
    33: 5.0,  # GLOBAL_POSITION_INT: height above home
    85: 4.0,  # POSITION_TARGET_LOCAL_NED: the silent-stop guard
    242: 0.5,  # HOME_POSITION
    245: 2.0,  # EXTENDED_SYS_STATE: landed state
}
#: ArduPilot only: EKF_STATUS_REPORT, the readiness signal.
ARDUPILOT_RATES_HZ = {193: 2.0}

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_INVALID = 8
MAV_AUTOPILOT_PX4 = 12
MAVLINK_IFLAG_SIGNED = 1
CMD_NAV_TAKEOFF = 22
CMD_DO_SET_MODE = 176
CMD_ARM_DISARM = 400
CMD_SET_MESSAGE_INTERVAL = 511
RESULT_ACCEPTED = 0
RESULT_IN_PROGRESS = 5
RESULTS = {
    1: "temporarily rejected",
    2: "denied",
    3: "unsupported",
    4: "failed",
    6: "cancelled",
}
#: Setpoints this old no longer count as a stream (a gap restarts the count).
_STREAM_GAP_S = 0.5
#: Stream this much longer than MIN_STREAM_BEFORE_MODE_S (link jitter).
_STREAM_MARGIN_S = 0.1
#: The echo must disagree this long before the guard reports it.
_GUARD_PERSIST_S = 1.0
#: How far the echo may be from a recent setpoint: fixed + proportional.
_GUARD_TOLERANCE_M_S = 0.25
_GUARD_TOLERANCE_RATIO = 0.15
#: A take-off is complete within this of the requested height (the larger of
#: the two; ArduCopter's take-off to 5 m ends at 4.75 m, FIRMWARE-NOTES.md)...
_TAKEOFF_MARGIN_M = 0.25
_TAKEOFF_MARGIN_RATIO = 0.1
#: ...once it climbs slower than this.
_TAKEOFF_SETTLED_M_S = 0.3
#: Once PX4 has flown AUTO.TAKEOFF -> AUTO.LOITER by itself, its height may
#: be this far below the request: it ends the take-off within
#: NAV_MC_ALT_RAD (0.8 m) and holds there, it sets its home again where it
#: detects the take-off (0.2 m up), and its estimate drifts by tenths of a
#: metre (measured on PX4 v1.14 SIH: 1.5-2.1 m for 2.5 m). The firmware's word
#: ends the take-off; the height only has to be at least the larger of
#: ``target - _TAKEOFF_DRIFT_M`` and half the target.
_TAKEOFF_DRIFT_M = 1.5
#: How long to wait after arming for telemetry carrying the new home.
_FRESH_HOME_WAIT_S = 1.0


class StepFailed(Exception):
    """A flow step failed; the text becomes the event's reason."""


@dataclass(slots=True)
class _Waiter:
    predicate: Callable[[], bool]
    future: asyncio.Future[None]


class LinkEngine:
    """Link state, telemetry and flows; subclasses say how to send.

    Args:
        settings: the link's parameters.
        decoder: a pymavlink dialect ``MAVLink`` object that parses what the
            vehicle sends (set up for signing by the backend if needed).
        clock: monotonic seconds (defaults to the running loop's clock).
        wall_clock: Unix seconds, for .tlog stamps and signing timestamps.
        tlog: where to log every frame sent and received, or ``None``.
    """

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
        self._px4 = settings.autopilot is Autopilot.PX4
        self._guided = guided_mode(settings.autopilot)
        self._transport: ByteTransport | None = None
        self._tracker = TelemetryTracker(settings.autopilot)
        self._events: EventChannel | None = None
        self._target: tuple[int, int] | None = None
        self._heard = False
        self._link_ok = False
        self._first_heartbeat: asyncio.Event | None = None
        self._hb_timer: asyncio.TimerHandle | None = None
        self._heard_at = -math.inf  # the vehicle's last frame (loop time)
        self._heartbeats = 0
        self._problem = ""
        self._tasks: set[asyncio.Task[None]] = set()
        self._command_task: asyncio.Task[None] | None = None
        self._command_is_flip = False
        self._intervals_task: asyncio.Task[None] | None = None
        self._waiters: list[_Waiter] = []
        self._stream_first_s = -math.inf
        self._stream_last_s = -math.inf
        self._recent_setpoints: deque[tuple[float, float, float]] = deque(maxlen=16)
        self._suppress_setpoints = False
        self._flipping = False
        self._statustexts: deque[tuple[float, str]] = deque(maxlen=16)
        self._guard_since: float | None = None
        #: Someone else took the vehicle out of GUIDED / OFFBOARD (reported).
        self._taken = False
        self._counters = LinkCounters()
        self._vehicle_signs = False
        self._bad_signatures = 0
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

    async def _ardupilot_flip(self, direction: FlipDirection) -> None:
        """Fly an ArduCopter flip from GUIDED and back (checks done)."""
        raise StepFailed("this backend cannot fly ArduCopter flips")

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
            self._snapshot_cache = self._tracker.snapshot(
                self._now(), self._link_ok, self._heard
            )
        return self._snapshot_cache

    @property
    def status(self) -> VehicleLinkStatus:
        """Return link health counters and the last command result."""
        t = self._transport
        return VehicleLinkStatus(
            connected=bool(t and t.connected),
            local_port=t.local_port if t else None,
            system_id=self._target[0] if self._target else None,
            signing=self._signing_state(),
            tlog_path=str(self._tlog.path) if self._tlog and self._tlog.path else "",
            counters=replace(self._counters),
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
        if not self._heard:
            raise VehicleUnavailable(self._why_silent(timeout_s))

    def stream(self, setpoint: SetpointFlu) -> None:
        """Send one body-frame velocity + yaw-rate setpoint now.

        Never blocks, never raises, never repeats. Dropped (and counted) while
        no vehicle has been heard, and while ArduCopter takes off: a velocity
        setpoint would end GUIDED's take-off sub-mode (mode_guided.cpp).
        """
        c = self._counters
        if self._target is None or self._suppress_setpoints or self._closed:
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
        if not self._send_setpoint(boot_ms, self._target, (vx, vy, vz), yaw_rate):
            c.setpoints_dropped += 1
            return
        c.setpoints_sent += 1
        if now - self._stream_last_s > _STREAM_GAP_S:
            self._stream_first_s = now
        self._stream_last_s = now
        self._recent_setpoints.append((now, math.hypot(vx, vy), vz))
        log.debug("setpoint frd vx=%.2f vy=%.2f vz=%.2f r=%.2f", vx, vy, vz, yaw_rate)

    def command(self, command: LinkCommand) -> None:
        """Start ``command`` as a supervised task; its outcome is an event.

        A new command cancels a running one, except a flip, which finishes
        (its recovery steps must run) before the new command starts.
        """
        if self._closed:
            return
        previous = self._command_task
        wait_for: asyncio.Task[None] | None = None
        if previous is not None and not previous.done():
            if self._command_is_flip:
                wait_for = previous
            else:
                previous.cancel()
        self._command_is_flip = isinstance(command, Flip)
        self._command_task = self._spawn(
            self._run_command(command, wait_for), command_name(command)
        )

    def events(self) -> AsyncIterator[VehicleEvent]:
        """Yield vehicle events until :meth:`close`."""
        assert self._events is not None, "start() first"
        return self._events.__aiter__()

    async def close(self) -> None:
        """Stop every task, let the backend clean up, close transport and log."""
        if self._closed:
            return
        self._closed = True
        if self._hb_timer is not None:
            self._hb_timer.cancel()
        tasks = list(self._tasks)
        for task in tasks:
            task.cancel()
        for task in tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await task
        for waiter in self._waiters:
            if not waiter.future.done():
                waiter.future.cancel()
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
        if self._waiters:
            self._check_waiters()

    # -- receiving -------------------------------------------------------------

    def _on_message(self, msg: Any, now: float, wall: float) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self._counters.bad_frames += 1
            if "signature" in str(getattr(msg, "reason", "")).lower():
                self._bad_signatures += 1
                if self._bad_signatures == 1:
                    log.warning(
                        "vehicle frames fail the signature check: "
                        "vehicle.signing_key_file does not match the autopilot's key"
                    )
            return
        if self._tlog is not None:
            self._tlog.write(bytes(msg.get_msgbuf()), wall)
        self._counters.messages_in += 1
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "HEARTBEAT":
            self._on_heartbeat(msg, src, now)
        if src != self._target:
            return
        self._heard_at = asyncio.get_running_loop().time()
        if msg.get_header().incompat_flags & MAVLINK_IFLAG_SIGNED:
            self._note_vehicle_signs()
        if kind == "COMMAND_ACK":
            self._on_command_ack(msg)
            return
        if kind == "STATUSTEXT":
            self._on_statustext(msg, now)
            return
        if kind == "POSITION_TARGET_LOCAL_NED":
            self._tracker.update(msg, now)
            self._check_echo(now)
            return
        mode_before = self._tracker.custom_mode
        urgent = self._tracker.update(msg, now)
        if kind == "HEARTBEAT" and mode_before != self._tracker.custom_mode:
            self._check_mode(mode_before, now)
        self._telemetry_changed(urgent)

    def _on_command_ack(self, msg: Any) -> None:
        """Hand a COMMAND_ACK to the backend's pending command, if any."""

    def _on_heartbeat(self, msg: Any, src: tuple[int, int], now: float) -> None:
        if msg.autopilot == MAV_AUTOPILOT_INVALID:
            return  # a GCS, a companion, a camera... not a flight controller
        if self._target is None:
            reported = {
                MAV_AUTOPILOT_ARDUPILOTMEGA: Autopilot.ARDUPILOT,
                MAV_AUTOPILOT_PX4: Autopilot.PX4,
            }.get(msg.autopilot)
            if reported is not None and reported is not self.settings.autopilot:
                if not self._problem:
                    self._problem = (
                        f"vehicle.autopilot is {self.settings.autopilot.value!r} "
                        f"but system {src[0]} reports {reported.value} "
                        f"(MAV_AUTOPILOT {msg.autopilot}); fix vehicle.autopilot"
                    )
                    log.error("%s", self._problem)
                    assert self._first_heartbeat is not None
                    self._first_heartbeat.set()  # wait_heartbeat fails now
                return
            self._target = src
            log.info(
                "vehicle: system %d component %d (%s, MAV_TYPE %d)",
                src[0],
                src[1],
                self._autopilot,
                msg.type,
            )
            self._identified(src[0])
            if msg.get_header().incompat_flags & MAVLINK_IFLAG_SIGNED:
                self._note_vehicle_signs()
        elif src != self._target:
            return
        self._heartbeats += 1
        loop = asyncio.get_running_loop()
        self._heard_at = loop.time()
        if self._hb_timer is None:
            self._hb_timer = loop.call_later(
                self.settings.heartbeat_timeout_s, self._on_heartbeat_timeout
            )
        if self._link_ok:
            return
        first = not self._heard
        self._heard = True
        self._link_ok = True
        if first:
            assert self._first_heartbeat is not None
            self._first_heartbeat.set()
        else:
            log.warning("vehicle link restored")
            self._put(VehicleLinkRestored())
        if self._intervals_task is not None:
            self._intervals_task.cancel()
        self._intervals_task = self._spawn(
            self._request_telemetry(), "message intervals"
        )
        self._telemetry_changed(True)

    def _on_heartbeat_timeout(self) -> None:
        """The link is lost when nothing at all came for ``heartbeat_timeout_s``.

        Any frame from the vehicle counts as a sign of life, not only its 1 Hz
        heartbeat: on real PX4 SITL under load the heartbeat came 1.3-2.2 s
        apart while ATTITUDE streamed at 20 Hz, and on a lossy radio one lost
        heartbeat makes a 2 s gap; either was a spurious "link lost" that
        threw the pilot out of Teleoperated. Only a heartbeat restores it.
        """
        self._hb_timer = None
        if not self._link_ok:
            return
        timeout = self.settings.heartbeat_timeout_s
        loop = asyncio.get_running_loop()
        quiet = loop.time() - self._heard_at
        if quiet < timeout:  # heard from since: wait for the rest
            self._hb_timer = loop.call_later(
                timeout - quiet, self._on_heartbeat_timeout
            )
            return
        self._link_ok = False
        self._tracker.forget_readiness()
        log.warning("vehicle link lost: nothing heard for %.1f s", timeout)
        self._put(VehicleLinkLost(f"nothing heard for {timeout:.1f} s"))
        self._telemetry_changed(True)
        self._check_waiters()
        self._link_lost()

    def _link_lost(self) -> None:
        """Fail what waits for the vehicle (the backend's pending commands)."""

    def _on_connection(self, up: bool) -> None:
        log.info("vehicle transport %s", "connected" if up else "disconnected")

    def _on_statustext(self, msg: Any, now: float) -> None:
        text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode()
        text = text.rstrip("\x00").strip()
        self._statustexts.append((now, text))
        level = logging.WARNING if msg.severity <= 4 else logging.INFO
        log.log(level, "vehicle says: %s", text)

    def _said_since(self, since: float) -> str:
        """Return the vehicle's last STATUSTEXT since ``since``, in brackets."""
        texts = [t for when, t in self._statustexts if when >= since - 0.5]
        return f" ({texts[-1]})" if texts else ""

    def _telemetry_changed(self, urgent: bool) -> None:
        self._snapshot_cache = None
        if self._events is not None:
            self._events.publish_telemetry(lambda: self.telemetry, urgent)

    def _note_vehicle_signs(self) -> None:
        if self._vehicle_signs:
            return
        self._vehicle_signs = True
        if self.settings.signing_key is None:
            log.warning(
                "the vehicle signs its MAVLink traffic; it ignores unsigned "
                "commands on its telemetry ports: set vehicle.signing_key_file"
            )

    # -- the silent-stop guard -----------------------------------------------

    def _check_echo(self, now: float) -> None:
        """Compare POSITION_TARGET_LOCAL_NED with what we sent recently."""
        echo = self._tracker.echo
        t = self._tracker
        if (
            echo is None
            or not self._link_ok
            or self._suppress_setpoints
            or self._flipping
            or not t.armed
            or not t.airborne(now)
            or t.custom_mode != self._guided.custom_mode
            or now - self._stream_last_s > _STREAM_GAP_S
        ):
            self._guard_since = None
            return
        evx, evy, evz = echo.velocity_ned_m_s
        ignores_velocity = bool(echo.type_mask & (8 | 16 | 32))
        horizontal = math.hypot(evx, evy)
        ok = False
        for sent_s, h, vz in self._recent_setpoints:
            if now - sent_s > 2 * _GUARD_PERSIST_S:
                continue
            tol_h = _GUARD_TOLERANCE_M_S + _GUARD_TOLERANCE_RATIO * h
            tol_v = _GUARD_TOLERANCE_M_S + _GUARD_TOLERANCE_RATIO * abs(vz)
            moving = h > tol_h or abs(vz) > tol_v
            if ignores_velocity and moving:
                continue
            if abs(horizontal - h) <= tol_h and abs(evz - vz) <= tol_v:
                ok = True
                break
        c = self._counters
        if ok:
            self._guard_since = None
            if c.setpoint_ignored:
                c.setpoint_ignored = False
                log.warning("the autopilot follows the setpoints again")
            return
        if self._guard_since is None:
            self._guard_since = now
        elif now - self._guard_since >= _GUARD_PERSIST_S and not c.setpoint_ignored:
            c.setpoint_ignored = True
            _, h, vz = self._recent_setpoints[-1]
            reason = (
                f"the autopilot is not following the velocity setpoints: its "
                f"POSITION_TARGET_LOCAL_NED says {horizontal:.2f} m/s horizontal, "
                f"{evz:.2f} m/s down (mask {echo.type_mask}) for {h:.2f} / "
                f"{vz:.2f} sent"
            )
            log.warning("%s", reason)
            self._put(CommandRejected("setpoint", reason))

    def _check_mode(self, before: int | None, now: float) -> None:
        """Report leaving GUIDED / OFFBOARD that none of our flows asked for.

        An RC mode switch, a ground station or the autopilot's own failsafe
        (battery, EKF, geofence) took the vehicle: our setpoints are ignored
        from now on, which is what the machine must know. Each further change
        while it is out of our hands is reported too: PX4's failsafes hold
        (AUTO.LOITER) for COM_FAIL_ACT_T before they land, and the pilot must
        feel the landing begin, not only the hold.
        """
        t = self._tracker
        if t.custom_mode == self._guided.custom_mode or not t.armed:
            self._taken = False  # back under guided control, or on the ground
            return
        task = self._command_task
        if (
            not self._link_ok
            or (task is not None and not task.done())
            or self._flipping
            or now - self._stream_last_s > _STREAM_GAP_S
        ):
            return
        who = "an RC switch, a ground station or its own failsafe"
        if before == self._guided.custom_mode:
            reason = (
                f"the vehicle left {self._guided.name} for {t.mode} ({who}): "
                "it no longer follows the setpoints"
            )
        elif self._taken and before is not None:
            was = mode_name(self.settings.autopilot, before)
            reason = (
                f"the vehicle switched from {was} to {t.mode} ({who}): it still "
                "does not follow the setpoints"
            )
        else:
            return
        self._taken = True
        log.warning("%s", reason)
        self._put(CommandRejected("setpoint", reason))

    # -- commands ---------------------------------------------------------------

    def _params(self, *used: float) -> tuple[float, ...]:
        """Return seven COMMAND_LONG params: ``used`` then NaN (PX4) or 0."""
        unused = math.nan if self._px4 else 0.0
        return (*used, *([unused] * (7 - len(used))))

    async def _set_mode(self, mode: FlightMode, *, confirm: bool = True) -> None:
        """Switch mode (DO_SET_MODE); with ``confirm``, wait for a heartbeat."""
        t = self._tracker
        if t.custom_mode == mode.custom_mode:
            return
        if mode.custom_mode == self._guided.custom_mode:
            await self._wait_stream()
        seen = self._heartbeats
        await self._command(
            f"set mode {mode.name}", CMD_DO_SET_MODE, self._params(*mode.params)
        )
        if confirm:
            await self._confirm_mode(mode, seen)

    async def _confirm_mode(self, mode: FlightMode, seen: int) -> None:
        t = self._tracker
        await self._until(
            lambda: self._heartbeats > seen and t.custom_mode == mode.custom_mode,
            self._confirm_s,
            f"for {mode.name} in the heartbeat",
        )

    async def _arm(self) -> None:
        t = self._tracker
        if t.armed:
            return
        seen = self._heartbeats
        await self._command("arm", CMD_ARM_DISARM, self._params(1.0, 0.0))
        await self._confirm_armed(seen)

    async def _confirm_armed(self, seen: int) -> None:
        t = self._tracker
        await self._until(
            lambda: self._heartbeats > seen and t.armed,
            self._confirm_s,
            "for the heartbeat to show armed",
        )

    async def _land_mode(self) -> None:
        await self._set_mode(PX4_AUTO_LAND if self._px4 else COPTER_LAND)

    async def _loiter_mode(self) -> None:
        await self._set_mode(PX4_AUTO_LOITER if self._px4 else self._guided)

    async def _takeoff_command(
        self, height_m: float, *, armed_s: float | None = None
    ) -> None:
        if self._px4:
            # PX4's NAV_TAKEOFF altitude is AMSL (NaN: MIS_TAKEOFF_ALT). PX4
            # moves its home while disarmed and sets it again where it arms
            # (half a metre apart on SIH): take the home current now, from a
            # GLOBAL_POSITION_INT that came after the arming.
            t = self._tracker
            if armed_s is not None:
                with contextlib.suppress(StepFailed):
                    await self._until(
                        lambda: t.global_time_s > armed_s,
                        _FRESH_HOME_WAIT_S,
                        "for the home set at arming",
                    )
            home = (
                t.global_home_amsl_m
                if t.global_home_amsl_m is not None
                else (t.home_amsl_m)
            )
            amsl = math.nan if home is None else home + height_m
            params = self._params(*([math.nan] * 6), amsl)
        else:
            params = self._params(*([0.0] * 6), height_m)  # metres above home
        await self._command("takeoff", CMD_NAV_TAKEOFF, params)

    @property
    def _confirm_s(self) -> float:
        """Return how long an accepted change may take to show in a heartbeat."""
        return self.settings.heartbeat_timeout_s + 0.5

    async def _request_telemetry(self) -> None:
        rates = dict(TELEMETRY_RATES_HZ)
        if not self._px4:
            rates.update(ARDUPILOT_RATES_HZ)
        refused = []
        for msg_id, hz in rates.items():
            # param7 = 0: the response goes to the flight stack's default.
            params = (*self._params(float(msg_id), 1e6 / hz)[:6], 0.0)
            try:
                await self._command(
                    f"message interval {msg_id}", CMD_SET_MESSAGE_INTERVAL, params
                )
            except StepFailed as e:
                refused.append(str(e))
        if refused:
            log.info("telemetry requests not granted: %s", "; ".join(refused))

    # -- waiting ---------------------------------------------------------------

    async def _until(
        self, predicate: Callable[[], bool], timeout_s: float, what: str
    ) -> None:
        """Wait for ``predicate``; raise :class:`StepFailed` on timeout or loss."""

        def check() -> bool:
            if not self._link_ok:
                raise StepFailed(f"vehicle link lost while {what}")
            return predicate()

        if check():
            return
        future: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        waiter = _Waiter(check, future)
        self._waiters.append(waiter)
        try:
            async with asyncio.timeout(timeout_s):
                await future
        except TimeoutError:
            raise StepFailed(f"timed out after {timeout_s:.1f} s {what}") from None
        finally:
            if waiter in self._waiters:
                self._waiters.remove(waiter)

    def _check_waiters(self) -> None:
        for waiter in list(self._waiters):
            if waiter.future.done():
                continue
            try:
                if waiter.predicate():
                    waiter.future.set_result(None)
            except StepFailed as e:
                waiter.future.set_exception(e)

    async def _wait_stream(self) -> None:
        """Wait until setpoints have streamed for MIN_STREAM_BEFORE_MODE_S.

        A margin covers the link's jitter, so the vehicle too has seen the
        full second.
        """
        needed = MIN_STREAM_BEFORE_MODE_S + _STREAM_MARGIN_S
        try:
            async with asyncio.timeout(needed + 2.0):
                while True:
                    now = self._now()
                    streaming = now - self._stream_last_s <= _STREAM_GAP_S
                    since = now - self._stream_first_s
                    if streaming and since >= needed:
                        return
                    wait = needed - since if streaming else 0.05
                    await asyncio.sleep(max(wait, 0.01))
        except TimeoutError:
            raise StepFailed(
                "no setpoint stream: setpoints must stream for "
                f"{MIN_STREAM_BEFORE_MODE_S:.0f} s before a switch to "
                f"{self._guided.name}"
            ) from None

    # -- flows -----------------------------------------------------------------

    async def _run_command(
        self, command: LinkCommand, after: asyncio.Task[None] | None
    ) -> None:
        if after is not None:
            with contextlib.suppress(asyncio.CancelledError):
                await asyncio.shield(after)
        name = command_name(command)
        c = self._counters
        c.last_command = name
        c.last_result = "running"
        log.info("vehicle command: %s", name)
        try:
            event = await self._flow(command)
        except StepFailed as e:
            reason = str(e)
            c.last_result = reason
            log.warning("%s failed: %s", name, reason)
            self._put(failure_event(command, reason))
            return
        except asyncio.CancelledError:
            c.last_result = "superseded"
            raise
        except Exception as e:
            log.exception("%s: internal error", name)
            c.last_result = f"internal error: {e}"
            self._put(failure_event(command, f"internal error: {e}"))
            return
        c.last_result = "ok"
        if event is not None:
            self._put(event)

    async def _flow(self, command: LinkCommand) -> VehicleEvent | None:
        match command:
            case Takeoff(height_m=height):
                return await self._takeoff(height)
            case Land():
                return await self._land()
            case Hold():
                if self._tracker.armed:
                    await self._set_mode(self._guided)
                return None
            case Loiter():
                if self._tracker.armed:
                    await self._loiter_mode()
                return None
            case Flip(direction=direction):
                return await self._flip(direction)

    async def _takeoff(self, height_m: float) -> VehicleEvent:
        t = self._tracker
        now = self._now()
        if not self._link_ok:
            raise StepFailed("vehicle link lost")
        height = t.height_m(now)
        if t.armed and t.airborne(now) and height is not None and height > 0.5:
            # Already up (the daemon restarted in flight): take control.
            await self._set_mode(self._guided)
            return TakeoffCompleted(height)
        ready, reason = t.readiness()
        if not ready:
            raise StepFailed(f"vehicle not ready: {reason}")
        target = max(0.5, height_m) if math.isfinite(height_m) else 0.5
        reached = target - max(_TAKEOFF_MARGIN_M, _TAKEOFF_MARGIN_RATIO * target)
        # What the firmware says ends the take-off: PX4 leaves AUTO.TAKEOFF for
        # AUTO.LOITER by itself, in the air and no longer climbing; then a
        # looser height check is enough (see _TAKEOFF_DRIFT_M).
        drifted = max(target - _TAKEOFF_DRIFT_M, 0.5 * target)
        seen_takeoff_mode = False

        def climbed() -> bool:
            # At height and no longer climbing: the autopilot's own take-off
            # is over (PX4 also leaves AUTO.TAKEOFF), so nothing cuts it short.
            nonlocal seen_takeoff_mode
            h = t.height_m(self._now())
            if not t.armed:
                raise StepFailed("disarmed during takeoff")
            if self._px4 and t.mode == PX4_AUTO_TAKEOFF.name:
                seen_takeoff_mode = True
                return False
            v = t.velocity_ned_m_s
            settled = v is None or abs(v[2]) < _TAKEOFF_SETTLED_M_S
            in_air = (
                t.landed_state == MAV_LANDED_STATE_IN_AIR
                if t.landed_state is not None
                else t.airborne(self._now())
            )
            if h is None or not (settled and in_air):
                return False
            if not self._px4:
                return h >= reached
            if t.mode != PX4_AUTO_LOITER.name:
                return False
            return h >= (drifted if seen_takeoff_mode else reached)

        timeout = self.settings.takeoff_timeout_s
        what = f"climbing to {target:.1f} m"
        if self._px4:
            if not t.armed:
                # After a failsafe PX4 sits in POSCTL, where arming without
                # stick input is refused ("No manual control input", PX4
                # PR 20695): arm in Hold (AUTO.LOITER) instead.
                await self._loiter_mode()
            await self._arm()
            await self._takeoff_command(target, armed_s=self._now())
            await self._until(climbed, timeout, what)
            await self._set_mode(self._guided)
        else:
            await self._set_mode(self._guided)
            await self._arm()
            self._suppress_setpoints = True
            try:
                await self._takeoff_command(target)
                await self._until(climbed, timeout, what)
            finally:
                self._suppress_setpoints = False
        final = t.height_m(self._now())
        return TakeoffCompleted(final if final is not None else target)

    async def _land(self) -> VehicleEvent:
        t = self._tracker
        if not t.armed and not t.airborne(self._now()):
            return LandingCompleted()
        await self._land_mode()
        await self._until(
            lambda: not t.armed, self.settings.landing_timeout_s, "landing"
        )
        return LandingCompleted()

    async def _flip(self, direction: FlipDirection) -> VehicleEvent:
        s = self.settings
        t = self._tracker
        if self._px4:
            raise StepFailed("PX4 has no flip mode")
        if not s.flips_enabled:
            raise StepFailed("flips are disabled in the configuration")
        now = self._now()
        height = t.height_m(now)
        if not (t.armed and t.airborne(now)):
            raise StepFailed("not flying")
        if height is None or height < s.flip_min_height_m:
            raise StepFailed(f"too low for a flip (needs {s.flip_min_height_m:.1f} m)")
        if t.custom_mode != self._guided.custom_mode:
            raise StepFailed(f"not in GUIDED (in {t.mode})")
        self._flipping = True
        try:
            await self._ardupilot_flip(direction)
        finally:
            self._flipping = False
        return FlipCompleted(direction)

    # -- plumbing --------------------------------------------------------------

    def _now(self) -> float:
        clock = self._clock_fn
        return clock() if clock is not None else asyncio.get_running_loop().time()

    @property
    def _autopilot(self) -> str:
        return "PX4" if self._px4 else "ArduPilot"

    def _put(self, event: VehicleEvent) -> None:
        if self._events is not None:
            self._events.put(event)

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
        if self._problem:
            return f"{base}: {self._problem}"
        if self._bad_signatures:
            return (
                f"{base}: {self._bad_signatures} frames failed the MAVLink "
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
