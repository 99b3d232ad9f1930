"""An optional vehicle backend on MAVSDK 4.x (in-process C++ core), PX4 only.

``pip install 'wristlinkd[mavsdk]'``; ``[vehicle] backend = "mavsdk"``.

MAVSDK 4 runs its C++ core in this process through ctypes (no gRPC
server). It gets its bytes through a ``raw://`` connection fed from our own
transport (:mod:`wristlinkd.adapters.vehicle.transport`), so the URL forms,
reconnects and the .tlog are the same as with the default backend, and the
engine (:mod:`wristlinkd.adapters.vehicle.engine`) decodes the same traffic
for telemetry, readiness and the heartbeat watchdog - MAVSDK's own
connection timeout (3 s) is longer than ``heartbeat_timeout_s``.

MAVSDK does: the heartbeat (MAV_TYPE_ONBOARD_CONTROLLER, component 191, the
vehicle's system id, 1 Hz), command retransmission and COMMAND_ACK handling,
arming (``Action.arm``), landing (``Action.land``: MAV_CMD_NAV_LAND) and
AUTO.LOITER (``Action.hold``). Take-off to a given height, OFFBOARD and
message intervals go as COMMAND_LONGs through ``MavlinkDirect`` (NaN params
as JSON ``null``, which libmav reads as NaN): ``Action.takeoff`` climbs to
PX4's MIS_TAKEOFF_ALT, and setting that goes through MAVSDK's parameter
client, which with MAVSDK 4.1 over a raw connection held up the processing
of incoming messages (heartbeats timed out) until its retries ran out.

Setpoints: MAVSDK's Offboard plugin re-sends the last setpoint at 20 Hz by
itself; a stalled daemon would keep flying it and PX4's offboard-loss
failsafe would never see the loss. This backend never uses that plugin:
every :meth:`stream` call sends exactly one SET_POSITION_TARGET_LOCAL_NED
through ``MavlinkDirect.send_message``, and nothing is repeated, so the core's
hold (zero) wins and PX4's COM_OF_LOSS_T still guards a dead daemon.

Pick it when you want MAVSDK's command and arming semantics on a PX4
vehicle, or run other MAVSDK tooling; stay with ``"mavlink"`` (the default)
for ArduPilot, flips, MAVLink signing (MAVSDK 4 has no signing API) and the
lowest cost per setpoint.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import mavsdk
from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.action import Action as MavsdkAction, ActionResult
from mavsdk.plugins.mavlink_direct import (
    MavlinkDirect,
    MavlinkDirectError,
    MavlinkDirectResult,
    MavlinkMessage,
)
from pymavlink.dialects.v20 import ardupilotmega as dialect

from wristlinkd.adapters.vehicle.base import Autopilot, VehicleLinkSettings
from wristlinkd.adapters.vehicle.engine import (
    COMPONENT_ID,
    RESULT_ACCEPTED,
    RESULTS,
    SETPOINT_FRAME,
    SETPOINT_TYPE_MASK,
    LinkEngine,
    StepFailed,
)
from wristlinkd.adapters.vehicle.tlog import TlogWriter
from wristlinkd.core.clock import Clock
from wristlinkd.operations.intents import Action, SendCommand

__all__ = ["MavsdkLink"]

log = logging.getLogger(__name__)
_core_log = logging.getLogger(__name__ + ".core")

#: How long MAVSDK may take to discover the autopilot once it is heard.
_DISCOVERY_S = 5.0
_ACTION_WORDS = {
    ActionResult.NO_SYSTEM: "no system",
    ActionResult.CONNECTION_ERROR: "connection error",
    ActionResult.BUSY: "busy",
    ActionResult.COMMAND_DENIED: "denied",
    ActionResult.COMMAND_DENIED_LANDED_STATE_UNKNOWN: "denied (landed state unknown)",
    ActionResult.COMMAND_DENIED_NOT_LANDED: "denied (not landed)",
    ActionResult.TIMEOUT: "no COMMAND_ACK (timed out)",
    ActionResult.UNSUPPORTED: "unsupported",
    ActionResult.FAILED: "failed",
}
_ACTION_CALLS = {
    Action.ARM: "arm_async",
    Action.LAND: "land_async",
    Action.HOLD: "hold_async",
}
_logging_routed = False


def _route_mavsdk_logging() -> None:
    """Send MAVSDK's own log lines to Python logging instead of stdout."""
    global _logging_routed
    if _logging_routed:
        return
    levels = {
        mavsdk.LogLevel.DEBUG: logging.DEBUG,
        mavsdk.LogLevel.INFO: logging.DEBUG,
        mavsdk.LogLevel.WARN: logging.INFO,
        mavsdk.LogLevel.ERROR: logging.WARNING,
    }

    def forward(level: Any, message: str, file: str | None, line: int) -> bool:
        _core_log.log(levels.get(level, logging.INFO), "%s", message)
        return True  # do not print it as well

    mavsdk.log_subscribe(forward)
    _logging_routed = True


class MavsdkLink(LinkEngine):
    """A :class:`~wristlinkd.adapters.vehicle.base.VehicleLink` on MAVSDK 4.

    Args:
        settings: the link's parameters (PX4, no signing key).
        clock: monotonic seconds (defaults to the running loop's clock).
        wall_clock: Unix seconds, for .tlog stamps.
        tlog: where to log every frame sent and received, or ``None``.

    Raises:
        ValueError: for ArduPilot, or with a signing key.
    """

    LANDS_BY_ACTION = True

    def __init__(
        self,
        settings: VehicleLinkSettings,
        *,
        clock: Clock | None = None,
        wall_clock: Callable[[], float] = time.time,
        tlog: TlogWriter | None = None,
    ) -> None:
        if settings.autopilot is not Autopilot.PX4:
            raise ValueError(
                'the mavsdk backend drives PX4 only; use backend = "mavlink"'
            )
        if settings.signing_key is not None:
            raise ValueError(
                'MAVSDK 4 cannot sign MAVLink; use backend = "mavlink" for signing'
            )
        decoder = dialect.MAVLink(None)
        decoder.robust_parsing = True
        super().__init__(
            settings, decoder, clock=clock, wall_clock=wall_clock, tlog=tlog
        )
        self._outgoing = dialect.MAVLink(None)  # frames MAVSDK's bytes for the tlog
        self._outgoing.robust_parsing = True
        self._loop: asyncio.AbstractEventLoop | None = None
        self._sdk: Any = None
        self._system: Any = None
        self._action: Any = None
        self._direct: Any = None
        self._discovered: asyncio.Event | None = None
        self._pending: set[asyncio.Future[Any]] = set()
        # MAVSDK requests whose final callback has not come yet. MAVSDK keeps
        # retransmitting a command even after we stop waiting for it, so a new
        # command waits for these first: a late "hold" must not follow "land".
        self._inflight: set[asyncio.Future[Any]] = set()

    # -- LinkEngine hooks --------------------------------------------------------

    async def _started(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._discovered = asyncio.Event()
        _route_mavsdk_logging()

    def _identified(self, system_id: int) -> None:
        # MAVSDK's heartbeat carries the system id it is created with: wait
        # until the vehicle's is known, then create it.
        config = Configuration.create_with_component_type(
            ComponentType.COMPANION_COMPUTER
        )
        config.system_id = system_id
        config.component_id = COMPONENT_ID
        sdk = Mavsdk(config)
        sdk.add_any_connection_with_handle("raw://")
        sdk.subscribe_raw_bytes_to_be_sent(self._from_mavsdk)
        self._sdk = sdk
        self._spawn(self._discover(), "mavsdk discovery")

    def receive(self, data: bytes) -> None:
        """Decode bytes from the vehicle, then hand them to MAVSDK."""
        super().receive(data)
        if self._sdk is not None and not self._closed:
            self._sdk.pass_received_raw_bytes(data)

    async def _closing(self) -> None:
        for future in self._pending | self._inflight:
            if not future.done():
                future.cancel()
        sdk, self._sdk = self._sdk, None
        self._direct = self._action = self._system = None
        if sdk is not None:
            sdk.destroy()

    def _send_setpoint(
        self,
        time_boot_ms: int,
        target: tuple[int, int],
        velocity: tuple[float, float, float],
        yaw_rate: float,
    ) -> bool:
        direct = self._direct
        if direct is None:
            return False
        vx, vy, vz = velocity
        fields = {
            "time_boot_ms": time_boot_ms,
            "target_system": target[0],
            "target_component": target[1],
            "coordinate_frame": SETPOINT_FRAME,
            "type_mask": SETPOINT_TYPE_MASK,
            "x": 0.0,
            "y": 0.0,
            "z": 0.0,
            "vx": vx,
            "vy": vy,
            "vz": vz,
            "afx": 0.0,
            "afy": 0.0,
            "afz": 0.0,
            "yaw": 0.0,
            "yaw_rate": yaw_rate,
        }
        try:
            direct.send_message(self._message("SET_POSITION_TARGET_LOCAL_NED", fields))
        except MavlinkDirectError as e:
            log.warning("MAVSDK did not send the setpoint: %s", e)
            return False
        return True

    async def _command(self, name: str, command: int, params: Sequence[float]) -> None:
        direct = await self._ready(name)
        assert self._target is not None
        since = self._now()
        fields: dict[str, Any] = {
            "target_system": self._target[0],
            "target_component": self._target[1],
            "command": command,
            "confirmation": 0,
        }
        for i, value in enumerate(params, start=1):
            # libmav reads JSON null as NaN (JSON has no NaN).
            fields[f"param{i}"] = None if math.isnan(value) else value
        # As in _action_call: ask again when MAVSDK's own retries time out
        # (mode switches, take-off and message intervals are idempotent).
        for _ in range(self.settings.command_attempts):
            await self._quiet()
            future = self._future()
            direct.send_command_async(
                self._message("COMMAND_LONG", fields), self._resolver(future)
            )
            result, ack = await self._outcome(name, future)
            if result != MavlinkDirectResult.TIMEOUT:
                break
        if result != MavlinkDirectResult.SUCCESS:
            raise StepFailed(f"{name}: no COMMAND_ACK ({result.name.lower()})")
        code = int(json.loads(ack.fields_json).get("result", -1))
        if code != RESULT_ACCEPTED:
            words = RESULTS.get(code, f"result {code}")
            raise StepFailed(f"{name}: {words}{self._said_since(since)}")

    async def _send_command(self, intent: SendCommand) -> None:
        # Arm, land and hold go through MAVSDK's Action plugin, the rest as
        # COMMAND_LONGs through MavlinkDirect.
        if intent.action is None:
            await self._command(intent.name, intent.command, intent.params)
            return
        name = intent.action.value
        await self._action_call(name, _ACTION_CALLS[intent.action])

    # -- MAVSDK plumbing ---------------------------------------------------------

    async def _discover(self) -> None:
        """Wait for MAVSDK to discover the autopilot we heard (retrying)."""
        sdk = self._sdk
        loop = asyncio.get_running_loop()
        while not self._closed and self._sdk is sdk:
            future: asyncio.Future[Any] = loop.create_future()
            handle = sdk.first_autopilot_async(_DISCOVERY_S, self._resolver(future))
            try:
                (system,) = await future
            finally:
                if self._sdk is sdk:
                    sdk.cancel_first_autopilot(handle)
            if system is not None:
                break
            log.warning("MAVSDK has not discovered the autopilot yet; waiting")
        else:
            return
        self._system = system
        self._action = MavsdkAction(system)
        self._direct = MavlinkDirect(system)
        assert self._discovered is not None
        self._discovered.set()
        log.info("MAVSDK %s drives system %d", sdk.version(), system.get_system_id())

    async def _ready(self, name: str) -> Any:
        """Return the MavlinkDirect plugin once MAVSDK knows the vehicle."""
        if self._target is None or not self._link_ok:
            raise StepFailed(f"{name}: vehicle link lost")
        assert self._discovered is not None
        try:
            async with asyncio.timeout(_DISCOVERY_S):
                await self._discovered.wait()
        except TimeoutError:
            raise StepFailed(f"{name}: MAVSDK has not discovered the vehicle") from None
        return self._direct

    async def _action_call(self, name: str, method: str) -> None:
        await self._ready(name)
        since = self._now()
        # MAVSDK gives up on a command after its own 0.5 s x 3 (not
        # configurable in MAVSDK 4); a slow link or a busy PX4 SITL answers
        # later. Arm, land and hold are idempotent: ask again, up to
        # command_attempts times.
        for _ in range(self.settings.command_attempts):
            await self._quiet()
            future = self._future()
            getattr(self._action, method)(self._resolver(future))
            result, _ = await self._outcome(name, future)
            if result != ActionResult.TIMEOUT:
                break
        if result != ActionResult.SUCCESS:
            words = _ACTION_WORDS.get(result, str(result.name).lower())
            raise StepFailed(f"{name}: {words}{self._said_since(since)}")

    def _future(self) -> asyncio.Future[Any]:
        assert self._loop is not None
        future: asyncio.Future[Any] = self._loop.create_future()
        self._pending.add(future)
        return future

    async def _quiet(self) -> None:
        """Wait until MAVSDK has finished every request it is still sending."""
        inflight = set(self._inflight)
        if inflight:
            s = self.settings
            bound = s.command_timeout_s * (s.command_attempts + 1) + 2.0
            await asyncio.wait(inflight, timeout=bound)

    def _resolver(self, future: asyncio.Future[Any]) -> Callable[..., None]:
        """Return a MAVSDK callback (any thread) that resolves ``future``."""
        loop = self._loop
        assert loop is not None
        done: asyncio.Future[None] = loop.create_future()
        self._inflight.add(done)

        def settle(args: tuple[Any, ...]) -> None:
            self._inflight.discard(done)
            if not done.done():
                done.set_result(None)
            if not future.done():
                future.set_result(args)

        def callback(*args: Any) -> None:
            # After close the loop may be gone: nobody is waiting then.
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(settle, args)

        return callback

    async def _outcome(self, name: str, future: asyncio.Future[Any]) -> tuple[Any, Any]:
        """Wait for a MAVSDK result: (result, payload)."""
        s = self.settings
        deadline = s.command_timeout_s * (s.command_attempts + 1) + 2.0
        try:
            async with asyncio.timeout(deadline):
                args = await asyncio.shield(future)
        except TimeoutError:
            raise StepFailed(
                f"{name}: MAVSDK gave no result in {deadline:.1f} s"
            ) from None
        finally:
            self._pending.discard(future)
        return args[0], args[1] if len(args) > 2 else None

    def _message(self, name: str, fields: dict[str, Any]) -> Any:
        assert self._target is not None
        return MavlinkMessage(
            message_name=name,
            system_id=self._target[0],
            component_id=COMPONENT_ID,
            target_system_id=self._target[0],
            target_component_id=self._target[1],
            fields_json=json.dumps(fields),
        )

    def _from_mavsdk(self, data: bytes) -> None:
        """MAVSDK's outgoing bytes (on its thread): to the loop, then the wire."""
        loop = self._loop
        if loop is None:
            return
        with contextlib.suppress(RuntimeError):  # the loop has closed
            loop.call_soon_threadsafe(self._send_raw, data)

    def _send_raw(self, data: bytes) -> None:
        if self._closed or self._transport is None:
            return
        self._transport.send(data)
        if self._tlog is not None:
            wall = self._wall()
            for msg in self._outgoing.parse_buffer(data) or ():
                if msg.get_type() != "BAD_DATA":
                    self._tlog.write(bytes(msg.get_msgbuf()), wall)
