"""``wristlinkd bench vehicle``: the cost of a setpoint out and of telemetry in.

* send: one ``stream(setpoint)`` call of each backend - convert the frame,
  encode SET_POSITION_TARGET_LOCAL_NED, hand it to a real UDP socket
  (loopback) - against two baselines of the same run: the bare transport
  send of pre-encoded bytes, and pymavlink's encode + pack alone;
* receive: the backend's decode path per telemetry message (pymavlink
  decode, the telemetry tracker, the heartbeat watchdog, the event channel)
  against pymavlink's ``parse_buffer`` alone on the same bytes;
* both with and without the .tlog writer.

Figures are microseconds per message (best of five rounds: a shared machine
adds noise, never speed) and same-run ratios, never a fixed time.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import socket
import tempfile
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as dialect

from wristlinkd.adapters.vehicle.backends import create_link
from wristlinkd.adapters.vehicle.base import Autopilot, VehicleLink, VehicleLinkSettings
from wristlinkd.adapters.vehicle.engine import LinkEngine
from wristlinkd.adapters.vehicle.tlog import TlogWriter
from wristlinkd.adapters.vehicle.transport import open_transport
from wristlinkd.core.effects import SetpointFlu
from wristlinkd.core.endpoints import parse_endpoint

HELP = "encode+send one setpoint; receive-path cost per telemetry message"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add this suite's arguments."""
    parser.add_argument(
        "--messages", type=int, default=10000, help="messages per case (default 10000)"
    )
    parser.add_argument(
        "--no-mavsdk", action="store_true", help="skip the MAVSDK backend"
    )


def _best_us(fn: Callable[[], object], calls: int) -> float:
    """Return microseconds per call of the fastest of five rounds."""
    rounds = 5
    per_round = max(1, calls // rounds)
    best = math.inf
    for _ in range(rounds):
        start = time.perf_counter()
        for _ in range(per_round):
            fn()
        best = min(best, time.perf_counter() - start)
    return best / per_round * 1e6


def _vehicle_codec() -> Any:
    codec = dialect.MAVLink(None, srcSystem=1, srcComponent=1)
    return codec


def _frames(codec: Any, n: int) -> list[bytes]:
    """Return ``n`` telemetry frames as an autopilot streams them."""
    makers: list[Callable[[int], Any]] = [
        lambda i: codec.attitude_encode(i, 0.01, -0.02, 0.3, 0.0, 0.0, 0.1),
        lambda i: codec.local_position_ned_encode(i, 1.0, 2.0, -3.0, 0.5, 0.0, 0.0),
        lambda i: codec.global_position_int_encode(
            i, 473977420, 85455940, 491000, 3000, 50, 0, 0, 1800
        ),
        lambda i: codec.attitude_encode(i, 0.01, -0.02, 0.31, 0.0, 0.0, 0.1),
        lambda i: codec.sys_status_encode(0, 0, 0, 0, 12000, -1, 80, 0, 0, 0, 0, 0, 0),
        lambda i: codec.position_target_local_ned_encode(
            i, 1, 3079, 0, 0, 0, 0.5, 0.0, 0.0, 0, 0, 0, 0, 0
        ),
        lambda i: codec.heartbeat_encode(2, 3, 129, 4, 4),
        lambda i: codec.extended_sys_state_encode(0, 2),
    ]
    out = []
    for i in range(n):
        out.append(bytes(makers[i % len(makers)](i).pack(codec)))
        codec.seq = (codec.seq + 1) % 256
    return out


async def _measure(args: argparse.Namespace, tlog_dir: Path) -> dict[str, float]:
    n = max(1000, args.messages)
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 16)
    port = sink.getsockname()[1]
    endpoint = parse_endpoint(f"udpout://127.0.0.1:{port}")
    vehicle = _vehicle_codec()
    heartbeat = bytes(vehicle.heartbeat_encode(2, 3, 129, 4, 4).pack(vehicle))
    telemetry = _frames(vehicle, 4000)
    figures: dict[str, float] = {}
    setpoint = SetpointFlu(1.2, -0.4, 0.3, 0.25)

    # Baselines: the bare transport, and the codec alone.
    transport = await open_transport(endpoint, lambda _: None)
    codec = dialect.MAVLink(None, srcSystem=1, srcComponent=191)
    packed = bytes(
        codec.set_position_target_local_ned_encode(
            0, 1, 1, 8, 1479, 0, 0, 0, 1.2, 0.4, -0.3, 0, 0, 0, 0, -0.25
        ).pack(codec)
    )
    figures["transport_send_us"] = _best_us(lambda: transport.send(packed), n)
    figures["pymavlink_encode_pack_us"] = _best_us(
        lambda: codec.set_position_target_local_ned_encode(
            0, 1, 1, 8, 1479, 0, 0, 0, 1.2, 0.4, -0.3, 0, 0, 0, 0, -0.25
        ).pack(codec),
        n,
    )
    await transport.close()
    chunks = iter(telemetry * (n // len(telemetry) + 2))
    parser = dialect.MAVLink(None)
    parser.robust_parsing = True
    figures["pymavlink_parse_us"] = _best_us(
        lambda: parser.parse_buffer(next(chunks)), n
    )

    settings = VehicleLinkSettings(Autopilot.ARDUPILOT, endpoint)
    for backend in ("mavlink", "mavsdk"):
        if backend == "mavsdk" and args.no_mavsdk:
            continue
        for with_tlog in (False, True):
            tlog = TlogWriter(tlog_dir / backend) if with_tlog else None
            link = await _connected(backend, settings, tlog, heartbeat)
            if link is None:
                break
            suffix = "_tlog" if with_tlog else ""
            try:
                figures[f"{backend}_stream{suffix}_us"] = _stream_us(link, setpoint, n)
                figures[f"{backend}_receive{suffix}_us"] = _receive_us(
                    link, telemetry, n
                )
            finally:
                await link.close()
    sink.close()
    return figures


def _stream_us(link: LinkEngine, setpoint: SetpointFlu, n: int) -> float:
    return _best_us(lambda: link.stream(setpoint), n)


def _receive_us(link: LinkEngine, telemetry: list[bytes], n: int) -> float:
    frames = iter(telemetry * (n // len(telemetry) + 2))
    return _best_us(lambda: link.receive(next(frames)), n)


async def _connected(
    backend: str,
    settings: VehicleLinkSettings,
    tlog: TlogWriter | None,
    heartbeat: bytes,
) -> LinkEngine | None:
    """Return a started link that has heard the vehicle (None: no mavsdk)."""
    if backend == "mavsdk":
        try:
            link = create_link(
                "mavsdk",
                VehicleLinkSettings(Autopilot.PX4, settings.endpoint),
                tlog=tlog,
            )
        except ModuleNotFoundError:
            return None
        px4 = _vehicle_codec()
        heartbeat = bytes(px4.heartbeat_encode(2, 12, 129, 393216, 4).pack(px4))
    else:
        link = create_link("mavlink", settings, tlog=tlog)
    assert isinstance(link, LinkEngine)
    await link.start()
    for _ in range(200):  # MAVSDK discovers the autopilot from its heartbeats
        link.receive(heartbeat)
        if link.status.system_id is not None and _can_send(link):
            return link
        await asyncio.sleep(0.02)
    await link.close()
    raise RuntimeError(f"the {backend} backend never got ready to send")


def _can_send(link: VehicleLink) -> bool:
    before = link.status.counters.setpoints_sent
    link.stream(SetpointFlu())
    return link.status.counters.setpoints_sent > before


def run(args: argparse.Namespace) -> Mapping[str, object]:
    """Measure; return the figures (microseconds per message and ratios)."""
    with tempfile.TemporaryDirectory(prefix="wristlinkd-bench-") as tmp:
        us = asyncio.run(_measure(args, Path(tmp)))
    figures: dict[str, object] = {k: round(v, 3) for k, v in us.items()}
    send = us["transport_send_us"]
    pack = us["pymavlink_encode_pack_us"]
    parse = us["pymavlink_parse_us"]
    for key, value in us.items():
        if key.endswith("_stream_us") or key.endswith("_stream_tlog_us"):
            figures[key.replace("_us", "_vs_transport")] = round(value / send, 2)
            figures[key.replace("_us", "_vs_pack")] = round(value / pack, 2)
        if key.endswith("_receive_us") or key.endswith("_receive_tlog_us"):
            figures[key.replace("_us", "_vs_parse")] = round(value / parse, 2)
    return figures


def render(figures: Mapping[str, object]) -> str:
    """Return the figures as a small table."""
    lines = ["vehicle link (microseconds per message; ratios in this run)"]
    width = max(len(k) for k in figures)
    for key, value in figures.items():
        lines.append(f"  {key:<{width}}  {value}")
    return "\n".join(lines)
