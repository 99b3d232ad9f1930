"""The default vehicle backend: pymavlink's dialect as a codec over asyncio.

Bytes move through :mod:`wristlinkd.adapters.vehicle.transport` (UDP, TCP,
serial); pymavlink's generated ``ardupilotmega`` dialect object frames,
checks, signs and encodes them (``parse_buffer`` / ``pack``). There is no
``recv_match`` loop and no thread: received bytes are decoded in the
transport's callback (:class:`~wristlinkd.adapters.vehicle.engine.LinkEngine`)
and commands are coroutines awaiting their COMMAND_ACK.

On the wire (issue 5, FIRMWARE-NOTES.md):

* identity: the vehicle's system id, component 191 (MAV_COMP_ID_ONBOARD_COMPUTER),
  HEARTBEAT type MAV_TYPE_ONBOARD_CONTROLLER at 1 Hz, so the GCS failsafe
  (which watches the GCS's system id) is not masked; until the vehicle is
  heard we speak as system 1, so a link that waits for us still starts;
* setpoints: SET_POSITION_TARGET_LOCAL_NED, MAV_FRAME_BODY_NED (8), type_mask
  1479, sent only when the daemon calls ``stream``;
* commands: COMMAND_LONG, resent with the confirmation counted up until a
  COMMAND_ACK arrives (IN_PROGRESS extends the wait); NaN for unused
  parameters on PX4, 0 on ArduPilot;
* flips (ArduCopter): RC_CHANNELS_OVERRIDE from the GCS's system id (ArduPilot
  takes overrides only from ``SYSID_MYGCS``) at 10 Hz, GUIDED -> ALT_HOLD ->
  FLIP -> (ALT_HOLD by itself) -> GUIDED, overrides released with zeros;
* MAVLink 2 signing with a key from a file: we sign everything; the vehicle's
  unsigned frames are accepted only until it has signed once.
"""

from __future__ import annotations

import asyncio
import logging
import operator
import struct
import time
from collections.abc import Callable, Sequence
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as dialect

from wristlinkd.adapters.vehicle.base import VehicleLinkSettings
from wristlinkd.adapters.vehicle.engine import (
    COMPONENT_ID,
    RESULT_ACCEPTED,
    RESULT_IN_PROGRESS,
    RESULTS,
    SETPOINT_FRAME,
    SETPOINT_TYPE_MASK,
    TELEMETRY_RATES_HZ,
    LinkEngine,
    StepFailed,
)
from wristlinkd.adapters.vehicle.tlog import TlogWriter
from wristlinkd.core.clock import Clock
from wristlinkd.operations.flows import RC_MID_US
from wristlinkd.operations.machine import MAV_AUTOPILOT_INVALID

__all__ = [
    "COMPONENT_ID",
    "SETPOINT_FRAME",
    "SETPOINT_TYPE_MASK",
    "TELEMETRY_RATES_HZ",
    "MavlinkLink",
    "setpoint_fields",
    "setpoint_frame",
]

log = logging.getLogger(__name__)

_MAV_TYPE_ONBOARD_CONTROLLER = 18
_MAV_STATE_ACTIVE = 4
_RADIO_STATUS = 109
#: Seconds from the Unix epoch to MAVLink signing's epoch (2015-01-01).
_SIGNING_EPOCH_S = 1420070400
#: RC_CHANNELS_OVERRIDE: 65535 leaves a channel to the radio, 0 releases it
#: (channels 1-8); for channels 9-18 0 means "ignore".
_RC_IGNORE = 65535
_RC_RELEASE = 0
_RC_PERIOD_S = 0.1

# SET_POSITION_TARGET_LOCAL_NED as pymavlink's dialect packs it (MAVLink 2,
# unsigned): its wire order, its CRC_EXTRA (143), message id 84.
_SETPOINT = dialect.MAVLink_set_position_target_local_ned_message
_SETPOINT_BODY = struct.Struct(_SETPOINT.native_format.decode())
_SETPOINT_CRC_EXTRA = bytes((_SETPOINT.crc_extra,))
_V2_HEADER = struct.Struct("<BBBBBBBHB")  # magic, len, flags x2, seq, sys, comp, id
#: pymavlink's field order -> the wire order (largest types first).
_TO_WIRE_ORDER = operator.itemgetter(
    *(_SETPOINT.fieldnames.index(name) for name in _SETPOINT.ordered_fieldnames)
)


def setpoint_fields(
    time_boot_ms: int,
    target: tuple[int, int],
    velocity: tuple[float, float, float],
    yaw_rate: float,
) -> tuple[float, ...]:
    """Return SET_POSITION_TARGET_LOCAL_NED's fields, in pymavlink's order.

    Velocities and yaw rate in MAV_FRAME_BODY_NED; position, acceleration
    and yaw ignored (``SETPOINT_TYPE_MASK``).
    """
    vx, vy, vz = velocity
    return (
        time_boot_ms,
        target[0],
        target[1],
        SETPOINT_FRAME,
        SETPOINT_TYPE_MASK,
        0.0,
        0.0,
        0.0,
        vx,
        vy,
        vz,
        0.0,
        0.0,
        0.0,
        0.0,
        yaw_rate,
    )


def setpoint_frame(
    seq: int,
    source: tuple[int, int],
    time_boot_ms: int,
    target: tuple[int, int],
    velocity: tuple[float, float, float],
    yaw_rate: float,
) -> bytes:
    """Return the unsigned MAVLink 2 SET_POSITION_TARGET_LOCAL_NED frame.

    Byte for byte what ``set_position_target_local_ned_encode(...).pack(mav)``
    gives for an unsigned ``mav`` with this ``seq`` and source (a property
    test checks it), without building a message object per setpoint: payload
    in wire order, trailing zero bytes cut (MAVLink 2 truncation, at least
    one byte kept), CRC-16/MCRF4XX over header, payload and CRC_EXTRA.
    """
    body = _SETPOINT_BODY.pack(
        *_TO_WIRE_ORDER(setpoint_fields(time_boot_ms, target, velocity, yaw_rate))
    )
    payload = body.rstrip(b"\0") or body[:1]
    msg_id = _SETPOINT.id
    head = _V2_HEADER.pack(
        0xFD,
        len(payload),
        0,
        0,
        seq,
        source[0],
        source[1],
        msg_id & 0xFFFF,
        msg_id >> 16,
    )
    crc: int = dialect.x25crc(head[1:] + payload + _SETPOINT_CRC_EXTRA).crc
    return head + payload + crc.to_bytes(2, "little")


class MavlinkLink(LinkEngine):
    """A :class:`~wristlinkd.adapters.vehicle.base.VehicleLink` on pymavlink.

    Args:
        settings: the link's parameters.
        clock: monotonic seconds (defaults to the running loop's clock).
        wall_clock: Unix seconds, for .tlog stamps and signing timestamps.
        tlog: where to log every frame sent and received, or ``None``.
    """

    FLIPS_BY_RC = True

    def __init__(
        self,
        settings: VehicleLinkSettings,
        *,
        clock: Clock | None = None,
        wall_clock: Callable[[], float] = time.time,
        tlog: TlogWriter | None = None,
    ) -> None:
        self._badsig_seen = 0
        self._wall = wall_clock
        mav = self._codec(settings, 1, COMPONENT_ID)
        super().__init__(settings, mav, clock=clock, wall_clock=wall_clock, tlog=tlog)
        self._mav = mav
        self._gcs_mav = self._codec(settings, settings.gcs_system_id, COMPONENT_ID)
        self._pending: dict[int, asyncio.Future[Any]] = {}
        self._command_locks: dict[int, asyncio.Lock] = {}
        self._rc_task: asyncio.Task[None] | None = None
        self._rc_roll = RC_MID_US
        self._rc_active = False

    # -- LinkEngine hooks --------------------------------------------------------

    async def _started(self) -> None:
        self._spawn(self._heartbeat_loop(), "heartbeat")

    async def _closing(self) -> None:
        if self._rc_active:
            self._send_rc_release()

    def _identified(self, system_id: int) -> None:
        self._mav.srcSystem = system_id

    def _send_setpoint(
        self,
        time_boot_ms: int,
        target: tuple[int, int],
        velocity: tuple[float, float, float],
        yaw_rate: float,
    ) -> bool:
        mav = self._mav
        if not mav.signing.sign_outgoing:  # the hot path: no message object
            self._write(
                setpoint_frame(
                    mav.seq,
                    (mav.srcSystem, mav.srcComponent),
                    time_boot_ms,
                    target,
                    velocity,
                    yaw_rate,
                )
            )
            mav.seq = (mav.seq + 1) % 256
            return True
        self._send(
            mav.set_position_target_local_ned_encode(
                *setpoint_fields(time_boot_ms, target, velocity, yaw_rate)
            )
        )
        return True

    async def _command(self, name: str, command: int, params: Sequence[float]) -> None:
        if self._target is None or not self._link_ok:
            raise StepFailed(f"{name}: vehicle link lost")
        lock = self._command_locks.setdefault(command, asyncio.Lock())
        async with lock:
            loop = asyncio.get_running_loop()
            since = self._now()
            attempts = self.settings.command_attempts
            for attempt in range(attempts):
                if not self._link_ok:
                    raise StepFailed(f"{name}: vehicle link lost")
                future: asyncio.Future[Any] = loop.create_future()
                self._pending[command] = future
                sysid, compid = self._target
                self._send(
                    self._mav.command_long_encode(
                        sysid, compid, command, attempt, *params
                    )
                )
                try:
                    async with asyncio.timeout(self.settings.command_timeout_s):
                        ack = await asyncio.shield(future)
                except TimeoutError:
                    log.debug("%s: no COMMAND_ACK (attempt %d)", name, attempt + 1)
                    continue
                finally:
                    self._pending.pop(command, None)
                log.debug("%s: result %d (attempt %d)", name, ack.result, attempt + 1)
                if ack.result == RESULT_ACCEPTED:
                    return
                result = RESULTS.get(ack.result, f"result {ack.result}")
                raise StepFailed(f"{name}: {result}{self._said_since(since)}")
        raise StepFailed(
            f"{name}: no COMMAND_ACK after {attempts} attempts{self._no_ack_hint()}"
        )

    def _on_command_ack(self, msg: Any) -> None:
        future = self._pending.get(msg.command)
        if future is not None and not future.done():
            if msg.result == RESULT_IN_PROGRESS:
                log.debug("command %d in progress (%s %%)", msg.command, msg.progress)
                return
            future.set_result(msg)

    def _no_ack_hint(self) -> str:
        return self._ops.signing.no_ack_hint()

    def _signing_state(self) -> str:
        return self._ops.signing.state(self._ops.heard)

    # -- RC overrides (ArduCopter flips) ---------------------------------------

    def _rc_override(self, roll_us: int | None) -> None:
        if roll_us is None:
            self._stop_rc()
            return
        self._rc_roll = roll_us
        if not self._rc_active:
            self._rc_active = True
            self._rc_task = self._spawn(self._rc_override_loop(), "rc override")
        self._send_rc()

    def _send_rc(self) -> None:
        self._send_rc_channels(
            (self._rc_roll, RC_MID_US, RC_MID_US, RC_MID_US), _RC_IGNORE
        )

    def _send_rc_release(self) -> None:
        for _ in range(3):
            self._send_rc_channels((_RC_RELEASE,) * 4, _RC_RELEASE)

    def _send_rc_channels(self, sticks: tuple[int, ...], aux: int) -> None:
        if self._target is None:
            return
        sysid, compid = self._target
        self._send(
            self._gcs_mav.rc_channels_override_encode(
                sysid, compid, *sticks, aux, aux, aux, aux, *([0] * 10)
            ),
            self._gcs_mav,
        )

    async def _rc_override_loop(self) -> None:
        """Stream RC overrides: ArduPilot drops them after RC_OVERRIDE_TIME."""
        while True:
            self._send_rc()
            await asyncio.sleep(_RC_PERIOD_S)

    def _stop_rc(self) -> None:
        if self._rc_task is not None:
            self._rc_task.cancel()
            self._rc_task = None
        if self._rc_active:
            self._rc_active = False
            self._send_rc_release()

    # -- the codec -----------------------------------------------------------------

    def _codec(
        self, settings: VehicleLinkSettings, system_id: int, component_id: int
    ) -> Any:
        mav = dialect.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        mav.robust_parsing = True
        key = settings.signing_key
        if key is not None:
            mav.signing.secret_key = key
            mav.signing.sign_outgoing = True
            mav.signing.link_id = 1
            mav.signing.timestamp = self._signing_timestamp()
            mav.signing.allow_unsigned_callback = self._allow_unsigned
        return mav

    def _allow_unsigned(self, mav: Any, msg_id: int) -> bool:
        # pymavlink asks this for unsigned frames and for frames whose
        # signature failed; the latter just bumped badsig_count. Those are
        # never accepted (someone else's key, or tampering). Unsigned frames
        # are accepted until the vehicle has signed once (an autopilot with no
        # key does not sign), then only RADIO_STATUS, as ArduPilot does.
        bad = mav.signing.badsig_count != self._badsig_seen
        self._badsig_seen = mav.signing.badsig_count
        if bad:
            return False
        return not self._ops.signing.vehicle_signs or msg_id == _RADIO_STATUS

    def _signing_timestamp(self) -> int:
        """Return now in signing's units: 10 us since 2015-01-01."""
        return max(0, int((self._wall() - _SIGNING_EPOCH_S) * 100_000))

    def _send(self, msg: Any, mav: Any | None = None) -> None:
        mav = self._mav if mav is None else mav
        if mav.signing.sign_outgoing:
            mav.signing.timestamp = max(
                mav.signing.timestamp, self._signing_timestamp()
            )
        buf = msg.pack(mav)
        mav.seq = (mav.seq + 1) % 256
        self._write(buf)

    def _write(self, buf: bytes) -> None:
        if self._transport is not None:
            self._transport.send(buf)
        if self._tlog is not None:
            self._tlog.write(buf)

    async def _heartbeat_loop(self) -> None:
        while True:
            self._send(
                self._mav.heartbeat_encode(
                    _MAV_TYPE_ONBOARD_CONTROLLER,
                    MAV_AUTOPILOT_INVALID,
                    0,
                    0,
                    _MAV_STATE_ACTIVE,
                )
            )
            await asyncio.sleep(1.0)
