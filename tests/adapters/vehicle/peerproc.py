"""Start, control, kill and restart the scripted MAVLink peer (``peer.py``)."""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import struct
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from tests.conftest import WAIT_S

ROOT = Path(__file__).resolve().parents[3]


@dataclass(frozen=True, slots=True)
class Frame:
    """One raw frame the peer received, split into header and payload."""

    time_s: float
    raw: bytes
    msg_id: int
    system_id: int
    component_id: int
    signed: bool
    payload: bytes

    def padded(self, length: int) -> bytes:
        """Return the payload with MAVLink 2's trailing-zero truncation undone."""
        return self.payload.ljust(length, b"\0")


def parse_frame(time_s: float, raw: bytes) -> Frame:
    """Split a MAVLink 2 frame by hand (no pymavlink decoding)."""
    assert raw[0] == 0xFD, "MAVLink 2 expected"
    length, incompat = raw[1], raw[2]
    sysid, compid = raw[5], raw[6]
    msg_id = raw[7] | raw[8] << 8 | raw[9] << 16
    return Frame(
        time_s, raw, msg_id, sysid, compid, bool(incompat & 1), raw[10 : 10 + length]
    )


#: SET_POSITION_TARGET_LOCAL_NED on the wire (fields sorted by size).
SETPOINT_WIRE = struct.Struct("<I11fHBBB")
#: COMMAND_LONG on the wire.
COMMAND_LONG_WIRE = struct.Struct("<7fHBBB")
#: HEARTBEAT on the wire.
HEARTBEAT_WIRE = struct.Struct("<IBBBBB")
#: RC_CHANNELS_OVERRIDE on the wire, with MAVLink 2's channels 9-18.
RC_OVERRIDE_WIRE = struct.Struct("<8HBB10H")


@dataclass(frozen=True, slots=True)
class Command:
    """A COMMAND_LONG as the peer received it."""

    time_s: float
    command: int
    confirmation: int
    params: tuple[float, ...]
    target: tuple[int, int]
    source: tuple[int, int]


def commands(frames: list[Frame], command: int | None = None) -> list[Command]:
    """Return the COMMAND_LONGs among ``frames`` (of one id, if given)."""
    out = []
    for f in frames:
        if f.msg_id != 76:
            continue
        *params, cmd, tsys, tcomp, conf = COMMAND_LONG_WIRE.unpack(
            f.padded(COMMAND_LONG_WIRE.size)
        )
        if command is None or cmd == command:
            out.append(
                Command(
                    f.time_s,
                    cmd,
                    conf,
                    tuple(params),
                    (tsys, tcomp),
                    (f.system_id, f.component_id),
                )
            )
    return out


def same_param(a: float, b: float) -> bool:
    """Return whether two float32 params are equal, NaN matching NaN."""
    return (math.isnan(a) and math.isnan(b)) or a == b


@dataclass
class PeerProcess:
    """The peer in its own process; restartable on the same port.

    Attributes:
        autopilot: ``"ardupilot"`` or ``"px4"``.
        options: extra peer arguments (``--speed``, ``--sign-key``...).
        udp_to: send datagrams to this port (PX4 style); else listen on TCP
            (ArduPilot SITL style).
        port: the TCP port it listens on, or its UDP port.
    """

    autopilot: str
    options: list[str] = field(default_factory=list)
    udp_to: int | None = None
    port: int = 0
    proc: asyncio.subprocess.Process | None = None
    _lock: asyncio.Lock = field(default_factory=asyncio.Lock)

    async def start(self) -> int:
        """Start the peer (on the same TCP port as before); return its port."""
        where = (
            ["--udp-to", str(self.udp_to)]
            if self.udp_to is not None
            else ["--tcp-listen", str(self.port)]
        )
        self.proc = await asyncio.create_subprocess_exec(
            sys.executable,
            "-m",
            "tests.adapters.vehicle.peer",
            "--autopilot",
            self.autopilot,
            *where,
            *self.options,
            stdin=asyncio.subprocess.PIPE,
            stdout=asyncio.subprocess.PIPE,
            cwd=ROOT,
        )
        assert self.proc.stdout is not None
        async with asyncio.timeout(WAIT_S):
            line = await self.proc.stdout.readline()
        self.port = int(json.loads(line)["port"])
        return self.port

    async def request(self, **req: Any) -> dict[str, Any]:
        """Send one control request; return the reply."""
        proc = self.proc
        assert proc is not None
        assert proc.stdin is not None
        assert proc.stdout is not None
        async with self._lock:
            proc.stdin.write((json.dumps(req) + "\n").encode())
            await proc.stdin.drain()
            async with asyncio.timeout(WAIT_S):
                line = await proc.stdout.readline()
        reply: dict[str, Any] = json.loads(line)
        return reply

    async def frames(self) -> list[Frame]:
        """Return every frame the peer has received."""
        reply = await self.request(op="dump")
        return [parse_frame(t, bytes.fromhex(h)) for t, h in reply["frames"]]

    async def state(self) -> dict[str, Any]:
        """Return the simulated vehicle's state."""
        return await self.request(op="state")

    async def kill(self) -> None:
        """Kill the process (no goodbye: a crashed autopilot or a cut link)."""
        proc, self.proc = self.proc, None
        if proc is None:
            return
        with contextlib.suppress(ProcessLookupError):
            proc.kill()
        await proc.wait()
        if proc.stdin is not None:
            proc.stdin.close()


def decode(frame: Frame) -> Any:
    """Decode a frame with pymavlink (for fields not checked by hand)."""
    codec = mav.MAVLink(None)
    codec.robust_parsing = True
    return codec.decode(bytearray(frame.raw))
