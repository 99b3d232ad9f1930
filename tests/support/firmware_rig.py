"""``wristlinkd run`` flying real firmware, with a link that can be cut and a GCS.

:class:`FirmwareRig` is the fault rig of ``tests/faults`` with the built-in
simulator replaced by real ArduCopter or PX4 SITL (``tests/support/firmware.py``):
the daemon is ``wristlinkd run`` as a child process (READY over a notify
socket, its flight log in the state directory), the watch is the scripted
pilot over a real WebSocket, and the vehicle link runs through
:class:`LinkCut`, a MAVLink relay on loopback that a test can cut both ways
(a radio out of range: nothing passes, the sockets stay open) and restore.
:class:`GroundStation` speaks to the firmware on its second telemetry port,
the observer's (``fw.observer``), as an RC pilot's ground station would:
mode switches and parameters, never through the daemon's link::

    async with FirmwareRig("px4", tmp_path) as rig:
        async with rig.pilot() as pilot:
            await to_teleoperation(pilot, rig.status, timeout_s=120)
            rig.link.set_cut(True)
            rig.gcs.set_mode(PX4_AUTO_LOITER)
            rig.fw.observer.mode  # what the firmware says it does
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import socket
import struct
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as dialect

from tests.support.firmware import Sitl, run_sitl
from wristlinkd.adapters.vehicle.base import Autopilot
from wristlinkd.learning.forearm import Person
from wristlinkd.operations.modes import FlightMode
from wristlinkd.scenario.daemons import SupervisedDaemon
from wristlinkd.scenario.motion import WatchMotion, personal_model
from wristlinkd.scenario.pilot import ScriptedPilot
from wristlinkd.scenario.rig import RIG_TOKEN, free_port, render_toml

__all__ = ["FirmwareRig", "GroundStation", "LinkCut"]

#: MAV_CMD_DO_SET_MODE.
_DO_SET_MODE = 176
_SET_POSITION_TARGET_LOCAL_NED = 84
#: MAV_PARAM_TYPE_INT32 and _REAL32.
_INT32, _REAL32 = 6, 9


class LinkCut:
    """A MAVLink relay between the daemon and the firmware that can be cut.

    ArduCopter's SERIAL0 is a TCP listener: the relay listens for the daemon
    and dials the firmware per connection. PX4's onboard link is UDP: the
    relay takes PX4's port (127.0.0.1:14540+N, where PX4 sends) and passes
    datagrams on to the daemon's ``udpin`` port and back, so PX4 keeps one
    partner. While cut, every byte either way is read and dropped. With
    ``drop_setpoints`` set, the daemon's SET_POSITION_TARGET_LOCAL_NED frames
    go nowhere while everything else passes (the stream lost on the way:
    the daemon cannot tell that from a vehicle that ignores it).

    Attributes:
        url: the daemon's ``[vehicle] url``.
        cuts: ``(start, end)`` of every cut (monotonic s; ``end`` None: still).
        dropped: bytes dropped while cut.
        setpoints_dropped: setpoint frames dropped.
    """

    def __init__(self, fw: Sitl) -> None:
        self._fw = fw
        self.cut = False
        self.drop_setpoints = False
        self.cuts: list[tuple[float, float | None]] = []
        self.dropped = 0
        self.setpoints_dropped = 0
        self._partial = b""
        self.url = ""
        self._server: asyncio.Server | None = None
        self._tasks: set[asyncio.Task[None]] = set()
        self._vehicle_side: asyncio.DatagramTransport | None = None
        self._daemon_side: asyncio.DatagramTransport | None = None
        self._px4_address: tuple[str, int] | None = None

    def set_cut(self, cut: bool) -> float:
        """Cut (or restore) the link both ways; return when (monotonic)."""
        now = time.monotonic()
        if cut and not self.cut:
            self.cuts.append((now, None))
        elif not cut and self.cut:
            self.cuts[-1] = (self.cuts[-1][0], now)
        self.cut = cut
        return now

    def _pass(self, data: bytes) -> bool:
        if self.cut:
            self.dropped += len(data)
        return not self.cut

    def _to_vehicle(self, data: bytes) -> bytes:
        """Return what of the daemon's bytes goes on (whole frames when filtering)."""
        if not self._pass(data):
            return b""
        if not self.drop_setpoints and not self._partial:
            return data
        buffer, out, at = self._partial + data, bytearray(), 0
        while at < len(buffer):
            if buffer[at] == 0xFD and at + 3 > len(buffer):
                break  # a frame's header is cut: wait for the rest
            n = _frame_length(buffer, at)
            if n is None:  # not a frame start: pass the byte on as it is
                out.append(buffer[at])
                at += 1
                continue
            if at + n > len(buffer):
                break
            frame = buffer[at : at + n]
            if self.drop_setpoints and _msgid(frame) == _SET_POSITION_TARGET_LOCAL_NED:
                self.setpoints_dropped += 1
            else:
                out += frame
            at += n
        self._partial = bytes(buffer[at:])
        return bytes(out)

    async def start(self) -> None:
        """Listen for the daemon (TCP) or take PX4's port (UDP)."""
        scheme, _, address = self._fw.url.partition("://")
        port = int(address.rpartition(":")[2])
        if scheme == "tcpout":
            self._server = await asyncio.start_server(
                lambda r, w: self._relay_tcp(r, w, port), "127.0.0.1", 0
            )
            mine = self._server.sockets[0].getsockname()[1]
            self.url = f"tcpout://127.0.0.1:{mine}"
            return
        loop = asyncio.get_running_loop()
        daemon_port = free_port(socket.SOCK_DGRAM)
        self._vehicle_side, _ = await loop.create_datagram_endpoint(
            lambda: _Datagrams(self._from_vehicle), local_addr=("127.0.0.1", port)
        )
        self._daemon_side, _ = await loop.create_datagram_endpoint(
            lambda: _Datagrams(self._from_daemon),
            remote_addr=("127.0.0.1", daemon_port),
        )
        self.url = f"udpin://127.0.0.1:{daemon_port}"

    def _from_vehicle(self, data: bytes, address: tuple[str, int]) -> None:
        self._px4_address = address
        if self._pass(data) and self._daemon_side is not None:
            self._daemon_side.sendto(data)

    def _from_daemon(self, data: bytes, _address: tuple[str, int]) -> None:
        vehicle = self._vehicle_side
        self._partial = b""  # a datagram holds whole frames
        data = self._to_vehicle(data)
        if data and vehicle is not None and self._px4_address:
            vehicle.sendto(data, self._px4_address)

    async def _relay_tcp(
        self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter, port: int
    ) -> None:
        up_reader, up_writer = await asyncio.open_connection("127.0.0.1", port)

        async def pump(
            src: asyncio.StreamReader,
            dst: asyncio.StreamWriter,
            keep: Callable[[bytes], bytes],
        ) -> None:
            with contextlib.suppress(ConnectionError):
                while data := await src.read(65536):
                    if data := keep(data):
                        dst.write(data)
                        await dst.drain()
            dst.close()

        def from_vehicle(data: bytes) -> bytes:
            return data if self._pass(data) else b""

        for src, dst, keep in (
            (reader, up_writer, self._to_vehicle),
            (up_reader, writer, from_vehicle),
        ):
            task = asyncio.create_task(pump(src, dst, keep))
            self._tasks.add(task)
            task.add_done_callback(self._tasks.discard)

    async def close(self) -> None:
        """Stop relaying; close every socket."""
        for task in list(self._tasks):
            task.cancel()
        for task in list(self._tasks):
            with contextlib.suppress(asyncio.CancelledError):
                await task
        if self._server is not None:
            self._server.close()
            await self._server.wait_closed()
        for transport in (self._vehicle_side, self._daemon_side):
            if transport is not None:
                transport.close()


def _frame_length(data: bytes, at: int) -> int | None:
    """Return the length of the MAVLink 2 frame starting at ``at`` (None: none)."""
    if data[at] != 0xFD:
        return None
    signed = data[at + 2] & 0x01
    return 12 + data[at + 1] + (13 if signed else 0)


def _msgid(frame: bytes) -> int:
    return frame[7] | frame[8] << 8 | frame[9] << 16


class _Datagrams(asyncio.DatagramProtocol):
    def __init__(self, on_datagram: Any) -> None:
        self._on_datagram = on_datagram

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self._on_datagram(data, (str(addr[0]), int(addr[1])))

    def error_received(self, exc: Exception) -> None:
        """Ignore ICMP errors (the daemon is not listening yet, or gone)."""


class GroundStation:
    """Commands to the firmware on its second port (the observer's), as a GCS.

    Nothing here waits for an answer: a test reads the effect in the
    firmware's own telemetry (``fw.observer``).
    """

    def __init__(self, fw: Sitl) -> None:
        self._fw = fw
        self._mav = dialect.MAVLink(None, srcSystem=250, srcComponent=190)

    def command(self, command: int, *params: float) -> None:
        """Send a COMMAND_LONG (unused params: NaN on PX4, 0 on ArduCopter)."""
        unused = math.nan if self._fw.autopilot is Autopilot.PX4 else 0.0
        values = (*params, *([unused] * (7 - len(params))))
        msg = self._mav.command_long_encode(self._fw.system_id, 1, command, 0, *values)
        self._fw.observer.send(msg.pack(self._mav))

    def set_mode(self, mode: FlightMode) -> None:
        """Switch the firmware's mode (MAV_CMD_DO_SET_MODE), as an RC switch would."""
        self.command(_DO_SET_MODE, *mode.params)

    def set_param(self, name: str, value: float, *, integer: bool = False) -> None:
        """Set a parameter (PARAM_SET; PX4 packs integers bytewise in the float)."""
        kind = _INT32 if integer else _REAL32
        wire = float(value)
        if integer and self._fw.autopilot is Autopilot.PX4:
            (wire,) = struct.unpack("<f", struct.pack("<i", int(value)))
        msg = self._mav.param_set_encode(
            self._fw.system_id, 1, name.encode(), wire, kind
        )
        self._fw.observer.send(msg.pack(self._mav))


class FirmwareRig:
    """Real SITL + :class:`LinkCut` + ``wristlinkd run`` + the pilot's model.

    Args:
        autopilot: ``"ardupilot"`` or ``"px4"``.
        directory: where everything is written (config, logs, flight logs).
        sections: configuration overrides, ``{"machine": {...}}``.
    """

    def __init__(
        self,
        autopilot: str,
        directory: Path,
        sections: Mapping[str, Mapping[str, object]] | None = None,
    ) -> None:
        self.autopilot = Autopilot(autopilot)
        self.directory = directory
        self.sections = sections or {}
        self.person = Person()
        self._stack = contextlib.AsyncExitStack()
        self._fw: Sitl | None = None
        self._link: LinkCut | None = None
        self._daemon: SupervisedDaemon | None = None

    @property
    def fw(self) -> Sitl:
        """Return the running firmware."""
        assert self._fw is not None, "use the rig as an async context manager"
        return self._fw

    @property
    def link(self) -> LinkCut:
        """Return the daemon's vehicle link relay."""
        assert self._link is not None, "use the rig as an async context manager"
        return self._link

    @property
    def d(self) -> SupervisedDaemon:
        """Return the daemon process."""
        assert self._daemon is not None, "use the rig as an async context manager"
        return self._daemon

    @property
    def gcs(self) -> GroundStation:
        """Return a ground station on the firmware's second port."""
        return GroundStation(self.fw)

    @property
    def tlog_directory(self) -> Path:
        """Return where the daemon writes its flight logs."""
        return self.directory / "state" / "tlogs"

    async def status(self) -> dict[str, Any]:
        """Return the daemon's ``/status``."""
        return await self.d.status()

    def pilot(self, seed: int = 7) -> ScriptedPilot:
        """Return the scripted pilot (the rig's person) on the daemon's WebSocket."""
        motion = WatchMotion(np.random.default_rng(seed), self.person, 50.0)
        return ScriptedPilot(self.d.url("ws"), RIG_TOKEN, motion, watch_id="pilot")

    async def __aenter__(self) -> FirmwareRig:
        self.directory.mkdir(parents=True, exist_ok=True)
        try:
            model = await asyncio.to_thread(personal_model, self.person)
            model_path = self.directory / "pilot.wlm"
            model_path.write_bytes(model)
            self._fw = await self._stack.enter_async_context(
                run_sitl(self.autopilot, self.directory / "firmware")
            )
            self._link = LinkCut(self._fw)
            await self._link.start()
            self._stack.push_async_callback(self._link.close)
            config = self.directory / "wristlinkd.toml"
            config.write_text(self._config(model_path))
            self._daemon = SupervisedDaemon(config, self.directory / "state")
            self._stack.push_async_callback(self._stop_daemon)
            await self._daemon.start(timeout_s=60.0)
        except BaseException:
            await self._stack.aclose()
            raise
        return self

    async def __aexit__(
        self,
        kind: type[BaseException] | None,
        value: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self._stack.aclose()

    async def _stop_daemon(self) -> None:
        daemon = self.d
        await daemon.stop()
        (self.directory / "daemon.log").write_text(daemon.tail(4000))

    def _config(self, model_path: Path) -> str:
        base: dict[str, dict[str, object]] = {
            "watch": {
                "websocket": "127.0.0.1:0",
                "udp": "127.0.0.1:0",
                "http": "127.0.0.1:0",
                "token": RIG_TOKEN,
            },
            "vehicle": {
                "autopilot": self.autopilot.value,
                "url": self.link.url,
                "connect_timeout_s": 30.0,
            },
            "status": {"listen": "127.0.0.1:0"},
            "recognition": {"method": "correlation", "model": str(model_path)},
        }
        for table, keys in self.sections.items():
            base.setdefault(table, {}).update(keys)
        return render_toml(base)
