"""Fuzzed watch packets, and an attacker process that sends them.

:class:`PacketFuzzer` makes bad packets of every family the issue names,
from one seeded :class:`random.Random` (a seed reproduces a run):

* random bytes; truncated and oversize frames; bit flips of valid ones;
* wrong types and shapes, unknown and missing fields, unknown ``type``;
* NaN / Infinity (JSON literals, ``1e400``, binary NaN and Inf floats);
* huge batches (thousands of samples, a binary count of 255);
* wrong versions and magic; deep nesting (a JSON recursion bomb);
* UDP only: forged tags, the wrong key, replays of captured datagrams,
  unknown sessions; valid tags over mutated bodies (an insider's fuzz).

:func:`attack` sends ``count`` of them over one transport while something
else (the legitimate pilot) flies; run it as its own process
(``python -m wristlinkd.scenario.fuzz``) so the attacker has its own CPU
and cannot slow the pilot down from inside the same event loop. It prints
one JSON line: what it sent, and how the daemon answered.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import hashlib
import hmac
import json
import math
import os
import random
import secrets
import struct
import sys
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

from websockets.asyncio.client import ClientConnection, connect
from websockets.exceptions import ConnectionClosed, InvalidHandshake

from wristlinkd.core.protocol import (
    PROTOCOL_VERSION,
    Hello,
    encode_binary_imu,
    encode_json,
    encode_udp_hello,
)
from wristlinkd.core.signals import ImuSample

__all__ = ["AttackReport", "PacketFuzzer", "attack", "main"]

Mutator = Callable[[], bytes]


def _sample(rng: random.Random, t_ms: float) -> ImuSample:
    return ImuSample(
        t_ms,
        (rng.uniform(-1, 1), rng.uniform(-1, 1), 9.8),
        (rng.uniform(-1, 1), 0.0, 0.0),
        quat_wxyz=(1.0, 0.0, 0.0, 0.0),
    )


class PacketFuzzer:
    """Bad packets for one transport (``ws``, ``udp`` or ``http``)."""

    def __init__(
        self,
        rng: random.Random,
        transport: str,
        *,
        key: bytes,
        token: str,
        session: int = 0,
    ) -> None:
        self.rng = rng
        self.transport = transport
        self.key = key
        self.token = token
        self.session = session
        self.seq = 0
        self.captured: list[bytes] = []
        self.kinds: Counter[str] = Counter()
        self._pool: list[tuple[str, bytes, bool]] = []
        self._json: list[tuple[str, Mutator]] = [
            ("random_bytes", self._random_bytes),
            ("truncated_json", self._truncated_json),
            ("oversize_json", self._oversize_json),
            ("wrong_types", self._wrong_types),
            ("unknown_fields", self._unknown_fields),
            ("unknown_type", self._unknown_type),
            ("not_finite", self._not_finite),
            ("huge_batch", self._huge_batch),
            ("wrong_version", self._wrong_version),
            ("deep_nesting", self._deep_nesting),
            ("bit_flips_json", self._bit_flips_json),
        ]
        self._binary: list[tuple[str, Mutator]] = [
            ("random_bytes", self._random_bytes),
            ("truncated_binary", self._truncated_binary),
            ("oversize_binary", self._oversize_binary),
            ("bad_magic_version", self._bad_magic_version),
            ("not_finite_binary", self._not_finite_binary),
            ("count_255", self._count_255),
            ("bit_flips_binary", self._bit_flips_binary),
        ]
        self._udp_only: list[tuple[str, Mutator]] = [
            ("forged_tag", self._forged_tag),
            ("wrong_key", self._wrong_key),
            ("replay", self._replay),
            ("unknown_session", self._unknown_session),
            ("tagged_mutation", self._tagged_mutation),
        ]

    # -- what the transports send ---------------------------------------------

    def pool(self, size: int) -> list[tuple[str, bytes, bool]]:
        """Return ``size`` fresh bad packets (make them once, send them often)."""
        return [self.fresh() for _ in range(size)]

    def packet(self) -> tuple[str, bytes, bool]:
        """Return a bad packet from the pool, often with a bit flipped on the way.

        Making a packet costs more than the daemon's rejecting it (a batch of
        2000 samples is 7 ms of JSON): the pool keeps the attacker faster
        than its target, the flips keep the packets varied.
        """
        if not self._pool:
            self._pool = self.pool(2048)
        name, data, binary = self.rng.choice(self._pool)
        if data and self.rng.random() < 0.3:
            flipped = bytearray(data)
            flipped[self.rng.randrange(len(flipped))] ^= 1 << self.rng.randrange(8)
            data = bytes(flipped)
        self.kinds[name] += 1
        return name, data, binary

    def fresh(self) -> tuple[str, bytes, bool]:
        """Return (family, bytes, is_binary) of one newly made bad packet."""
        if self.transport == "udp":
            families = self._binary + self._udp_only * 2
            binary = True
        elif self.transport == "http":
            families, binary = self._json, False
        else:
            binary = self.rng.random() < 0.4
            families = self._binary if binary else self._json
        name, make = self.rng.choice(families)
        data = make()
        if self.transport == "udp" and name in dict(self._binary):
            data = data + secrets.token_bytes(32) if self.rng.random() < 0.5 else data
        return name, data, binary

    def _next_seq(self) -> int:
        self.seq += 1
        return self.seq

    def _valid_json(self, n: int = 1) -> bytes:
        t = self.rng.uniform(0, 1e6)
        samples = [
            {"t_ms": t + i * 20.0, "acc": [0.1, 0.2, 9.8], "gyro": [0.0, 0.0, 0.1]}
            for i in range(n)
        ]
        if self.transport == "http":
            body: dict[str, object] = {
                "type": "post",
                "protocol": PROTOCOL_VERSION,
                "watch_id": f"fuzz-{self.rng.randrange(4)}",
                "token": self.token,
                "seq": self._next_seq(),
                "samples": samples,
            }
        elif n == 1:
            body = {"type": "imu", "seq": self._next_seq(), **samples[0]}
        else:
            body = {"type": "batch", "seq": self._next_seq(), "samples": samples}
        return json.dumps(body).encode()

    def _valid_binary(self, n: int = 1, key: bytes | None = None) -> bytes:
        t = self.rng.uniform(0, 1e6)
        samples = [_sample(self.rng, t + i * 20.0) for i in range(n)]
        return encode_binary_imu(
            samples, seq=self._next_seq(), session=self.session, key=key
        )

    # -- families ---------------------------------------------------------------

    def _random_bytes(self) -> bytes:
        return secrets.token_bytes(self.rng.randrange(0, 1500))

    def _truncated_json(self) -> bytes:
        data = self._valid_json(self.rng.randrange(1, 8))
        return data[: self.rng.randrange(0, len(data))]

    def _oversize_json(self) -> bytes:
        return self._valid_json(1)[:-1] + b', "pad": "' + b"x" * 70_000 + b'"}'

    def _wrong_types(self) -> bytes:
        body = json.loads(self._valid_json(2))
        samples = body.get("samples")
        if isinstance(samples, list) and self.rng.random() < 0.5:
            samples[0]["acc"] = self.rng.choice(
                [[1, 2], [1, 2, 3, 4], "abc", [None, 0, 0], [[0], 0, 0]]
            )
        else:
            key = self.rng.choice(list(body))
            body[key] = self.rng.choice(
                ["x", -1, 2**70, [], {}, None, True, [1, 2], 1.5, "9" * 400]
            )
        return json.dumps(body).encode()

    def _unknown_fields(self) -> bytes:
        body = json.loads(self._valid_json(1))
        body[self.rng.choice(["temp", "__proto__", "constructor", "x" * 300])] = 1
        if self.rng.random() < 0.5:
            body.pop("seq", None)
        return json.dumps(body).encode()

    def _unknown_type(self) -> bytes:
        body = json.loads(self._valid_json(1))
        body["type"] = self.rng.choice(
            ["welcome", "haptic", "bye", "IMU", "", "x" * 99]
        )
        return json.dumps(body).encode()

    def _not_finite(self) -> bytes:
        data = self._valid_json(self.rng.randrange(1, 4)).decode()
        bad = self.rng.choice(["NaN", "Infinity", "-Infinity", "1e400", "-1e999"])
        return data.replace("9.8", bad, 1).encode()

    def _huge_batch(self) -> bytes:
        n = self.rng.choice([65, 255, 256, 2000])
        return self._valid_json(n)

    def _wrong_version(self) -> bytes:
        hello = Hello(
            type="hello",
            protocol=PROTOCOL_VERSION,
            watch_id="fuzz",
            token=self.token,
        )
        body = json.loads(encode_json(hello))
        if self.transport == "http":
            body = json.loads(self._valid_json(1))
        body["protocol"] = self.rng.choice([0, 2, 255, -1, 10**12])
        return json.dumps(body).encode()

    def _deep_nesting(self) -> bytes:
        depth = self.rng.choice([100, 1000, 20_000])
        return (
            b'{"type":"batch","seq":1,"samples":' + b"[" * depth + b"]" * depth + b"}"
        )

    def _bit_flips_json(self) -> bytes:
        data = bytearray(self._valid_json(self.rng.randrange(1, 4)))
        for _ in range(self.rng.randrange(1, 6)):
            i = self.rng.randrange(len(data))
            data[i] ^= 1 << self.rng.randrange(8)
        return bytes(data)

    def _truncated_binary(self) -> bytes:
        data = self._valid_binary(self.rng.randrange(1, 8))
        return data[: self.rng.randrange(0, len(data))]

    def _oversize_binary(self) -> bytes:
        return self._valid_binary(1) + bytes(self.rng.choice([1500, 17_000, 70_000]))

    def _bad_magic_version(self) -> bytes:
        data = bytearray(self._valid_binary(1))
        if self.rng.random() < 0.5:
            data[0:2] = b"XX"
        else:
            data[2] = self.rng.choice([0, 2, 255])
        if self.rng.random() < 0.5:
            data[3] = self.rng.choice([0x00, 0x03, 0x81, 0xFF])
        return bytes(data)

    def _not_finite_binary(self) -> bytes:
        data = bytearray(self._valid_binary(self.rng.randrange(1, 4)))
        bad = self.rng.choice([math.nan, math.inf, -math.inf, 3e38])
        at = self.rng.randrange(26, len(data) - 4)
        data[at : at + 4] = struct.pack("<f", bad)
        return bytes(data)

    def _count_255(self) -> bytes:
        data = bytearray(self._valid_binary(2))
        data[25] = 255
        return bytes(data)

    def _bit_flips_binary(self) -> bytes:
        data = bytearray(self._valid_binary(self.rng.randrange(1, 4)))
        for _ in range(self.rng.randrange(1, 6)):
            i = self.rng.randrange(len(data))
            data[i] ^= 1 << self.rng.randrange(8)
        return bytes(data)

    def _forged_tag(self) -> bytes:
        return self._valid_binary(1) + secrets.token_bytes(32)

    def _wrong_key(self) -> bytes:
        return self._valid_binary(self.rng.randrange(1, 4), key=b"not-the-token")

    def _replay(self) -> bytes:
        if self.captured:
            return self.rng.choice(self.captured)
        return self._wrong_key()

    def _unknown_session(self) -> bytes:
        samples = [_sample(self.rng, 0.0)]
        return encode_binary_imu(
            samples,
            seq=self._next_seq(),
            session=self.rng.getrandbits(64),
            key=self.key,
        )

    def _tagged_mutation(self) -> bytes:
        """A body mutated *before* tagging: only a token holder can send it."""
        body = bytearray(self._valid_binary(self.rng.randrange(1, 4)))
        for _ in range(self.rng.randrange(1, 4)):
            i = self.rng.randrange(len(body))
            body[i] ^= 1 << self.rng.randrange(8)
        return bytes(body) + hmac.new(self.key, bytes(body), hashlib.sha256).digest()


@dataclass
class AttackReport:
    """What one attacker sent and heard."""

    transport: str
    sent: int = 0
    seconds: float = 0.0
    families: dict[str, int] = field(default_factory=dict)
    replies: dict[str, int] = field(default_factory=dict)
    connections: int = 0
    closes: dict[str, int] = field(default_factory=dict)
    refused_connections: int = 0


async def _ws_attack(
    url: str, fuzz: PacketFuzzer, count: int, report: AttackReport
) -> None:
    replies: Counter[str] = Counter()
    closes: Counter[str] = Counter()

    async def drain(ws: ClientConnection) -> None:
        with contextlib.suppress(ConnectionClosed):
            async for raw in ws:
                with contextlib.suppress(ValueError, AttributeError):
                    replies[
                        str(json.loads(raw).get("code") or json.loads(raw)["type"])
                    ] += 1

    ws: ClientConnection | None = None
    reader: asyncio.Task[None] | None = None
    while report.sent < count:
        if ws is None:
            try:
                ws = await connect(
                    url, compression=None, open_timeout=10, close_timeout=1
                )
            except (OSError, InvalidHandshake, TimeoutError):
                report.refused_connections += 1
                await asyncio.sleep(0.05)
                continue
            report.connections += 1
            if fuzz.rng.random() < 0.02:  # junk before the hello: refused, closed
                _, data, binary = fuzz.packet()
            else:
                hello = Hello(
                    type="hello",
                    protocol=PROTOCOL_VERSION,
                    watch_id=f"fuzz-{report.connections % 4}",
                    token=fuzz.token,
                    role="observer",
                )
                data, binary = encode_json(hello).encode(), False
            reader = asyncio.create_task(drain(ws))
        else:
            _, data, binary = fuzz.packet()
        try:
            if binary or not _utf8(data):
                await ws.send(data)
            else:
                await ws.send(data.decode())
            report.sent += 1
        except ConnectionClosed as e:
            closes[str(e.rcvd.code if e.rcvd else "none")] += 1
            ws = None
            if reader is not None:
                await reader
    if ws is not None:
        await ws.close()
    if reader is not None:
        reader.cancel()
    report.replies, report.closes = dict(replies), dict(closes)


def _utf8(data: bytes) -> bool:
    try:
        data.decode()
    except UnicodeDecodeError:
        return False
    return True


class _Datagrams(asyncio.DatagramProtocol):
    def __init__(self, replies: Counter[str]) -> None:
        self.replies = replies

    def datagram_received(self, data: bytes, addr: object) -> None:
        self.replies["reply"] += 1


async def _udp_attack(
    host: str,
    port: int,
    fuzz: PacketFuzzer,
    count: int,
    report: AttackReport,
    rate_pps: float | None = None,
) -> None:
    replies: Counter[str] = Counter()
    loop = asyncio.get_running_loop()
    transport, _ = await loop.create_datagram_endpoint(
        lambda: _Datagrams(replies), remote_addr=(host, port)
    )
    # Capture a few authentic datagrams to replay (an eavesdropper's haul).
    fuzz.captured = [
        encode_udp_hello("victim", nonce=secrets.token_bytes(8), key=fuzz.key),
        *(fuzz._valid_binary(1, key=fuzz.key) for _ in range(8)),
    ]
    fuzz.packet()  # build the pool now, with the replays in it
    # Paced in 10 ms bursts (a sender faster than the daemon reads only
    # fills the socket buffer: the kernel drops the rest).
    rate = rate_pps or 20_000.0
    burst = max(1, round(rate / 100))
    started = time.monotonic()
    try:
        while report.sent < count:
            for _ in range(min(burst, count - report.sent)):
                _, data, _ = fuzz.packet()
                transport.sendto(data)
                report.sent += 1
            due = started + report.sent / rate
            await asyncio.sleep(max(0.0, due - time.monotonic()))
    finally:
        transport.close()
    report.replies = dict(replies)


async def _http_attack(
    host: str, port: int, fuzz: PacketFuzzer, count: int, report: AttackReport
) -> None:
    replies: Counter[str] = Counter()
    reader: asyncio.StreamReader | None = None
    writer: asyncio.StreamWriter | None = None
    while report.sent < count:
        if writer is None:
            try:
                reader, writer = await asyncio.open_connection(host, port)
            except OSError:
                report.refused_connections += 1
                await asyncio.sleep(0.05)
                continue
            report.connections += 1
        assert reader is not None
        _, body, _ = fuzz.packet()
        head = (
            f"POST /v1/watch HTTP/1.1\r\nhost: x\r\ncontent-type: application/json\r\n"
            f"content-length: {len(body)}\r\n\r\n"
        ).encode()
        try:
            writer.write(head + body)
            await writer.drain()
            status = await _response(reader)
            report.sent += 1
            replies[str(status)] += 1
            if status in (0, 411, 413):  # the daemon closes after these
                writer.close()
                writer = None
        except (ConnectionError, asyncio.IncompleteReadError):
            writer = None
    if writer is not None:
        writer.close()
    report.replies = dict(replies)


async def _response(reader: asyncio.StreamReader) -> int:
    head = await reader.readuntil(b"\r\n\r\n")
    status = int(head.split(b" ", 2)[1])
    length = 0
    for line in head.split(b"\r\n"):
        if line.lower().startswith(b"content-length:"):
            length = int(line.split(b":", 1)[1])
    await reader.readexactly(length)
    return status


async def attack(
    transport: str,
    host: str,
    port: int,
    *,
    count: int,
    token: str | None,
    seed: int = 0,
    rate_pps: float | None = None,
) -> AttackReport:
    """Send ``count`` fuzzed packets over ``transport``; return what happened.

    Args:
        transport: ``ws``, ``udp`` or ``http``.
        host: the daemon's address.
        port: its port for that transport.
        count: how many packets.
        token: the pairing token (an insider fuzzing past authentication);
            ``None``: an outsider who does not know it.
        seed: all randomness.
        rate_pps: UDP only: packets per second (default 20,000).
    """
    secret = token if token is not None else secrets.token_hex(12)
    fuzz = PacketFuzzer(
        random.Random(seed), transport, key=secret.encode(), token=secret
    )
    report = AttackReport(transport)
    started = time.monotonic()
    if transport == "ws":
        await _ws_attack(f"ws://{host}:{port}/v1/watch", fuzz, count, report)
    elif transport == "udp":
        await _udp_attack(host, port, fuzz, count, report, rate_pps)
    elif transport == "http":
        await _http_attack(host, port, fuzz, count, report)
    else:
        raise ValueError(f"no such transport {transport!r}")
    report.seconds = time.monotonic() - started
    report.families = dict(fuzz.kinds)
    return report


def main(argv: list[str] | None = None) -> int:
    """``python -m wristlinkd.scenario.fuzz TRANSPORT HOST PORT --count N``."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("transport", choices=("ws", "udp", "http"))
    p.add_argument("host")
    p.add_argument("port", type=int)
    p.add_argument("--count", type=int, default=100_000)
    p.add_argument("--token", help="the pairing token (omit: an outsider)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--rate", type=float, help="UDP packets per second")
    p.add_argument(
        "--nice",
        type=int,
        default=0,
        help="lower this process's CPU priority by N first (an attacker that "
        "shares the daemon's machine only in a test)",
    )
    a = p.parse_args(argv)
    if a.nice > 0:
        os.nice(a.nice)
    report = asyncio.run(
        attack(
            a.transport,
            a.host,
            a.port,
            count=a.count,
            token=a.token,
            seed=a.seed,
            rate_pps=a.rate,
        )
    )
    print(json.dumps(report.__dict__), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
