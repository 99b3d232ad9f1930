"""Floods and crowds: attacker processes, many connecting peers, memory.

* :class:`AttackerProcess` runs :mod:`wristlinkd.scenario.fuzz` as its own
  process (its own CPU: it cannot slow the pilot down from inside the same
  event loop) and returns its JSON report.
* :func:`crowd` opens many WebSocket connections at once, as a crowd of
  watches and strangers would: some say hello with the token (observers
  until ``max_peers``, then ``busy``), some with a wrong one, some say
  nothing and wait for the hello timeout.
* :class:`RssSampler` follows the daemon's resident memory meanwhile.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import sys
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from websockets.asyncio.client import ClientConnection, connect
from websockets.exceptions import ConnectionClosed, InvalidHandshake, InvalidStatus

from wristlinkd.core.protocol import PROTOCOL_VERSION, Hello, encode_json

__all__ = [
    "AttackerProcess",
    "CrowdReport",
    "RssSampler",
    "crowd",
    "udp_receive_buffer_drops",
]

_SNMP = "/proc/net/snmp"


def udp_receive_buffer_drops(path: str = _SNMP) -> int | None:
    """Return the host's count of UDP datagrams dropped on a full socket buffer.

    Linux's ``Udp: RcvbufErrors`` (host-wide: every socket, every process);
    ``None`` where there is no such file. A datagram the kernel drops never
    reaches the daemon, so the daemon cannot count it among its rejections.
    """
    try:
        with open(path) as f:
            rows = [line.split() for line in f if line.startswith("Udp:")]
    except OSError:
        return None
    if len(rows) < 2 or "RcvbufErrors" not in rows[0]:
        return None
    return int(rows[1][rows[0].index("RcvbufErrors")])


class AttackerProcess:
    """``python -m wristlinkd.scenario.fuzz ...`` as a child process."""

    def __init__(
        self,
        transport: str,
        port: int,
        *,
        count: int,
        token: str | None,
        seed: int = 0,
        rate_pps: float | None = None,
        nice: int = 0,
    ) -> None:
        """``nice`` lowers the attacker's CPU priority (see ``--nice``)."""
        self.argv = [
            sys.executable,
            "-m",
            "wristlinkd.scenario.fuzz",
            transport,
            "127.0.0.1",
            str(port),
            "--count",
            str(count),
            "--seed",
            str(seed),
        ]
        if token is not None:
            self.argv += ["--token", token]
        if rate_pps is not None:
            self.argv += ["--rate", f"{rate_pps:g}"]
        if nice:
            self.argv += ["--nice", str(nice)]
        self._process: asyncio.subprocess.Process | None = None
        self._result: asyncio.Task[tuple[bytes, bytes]] | None = None

    async def start(self) -> None:
        """Start attacking."""
        self._process = await asyncio.create_subprocess_exec(
            *self.argv,
            stdin=asyncio.subprocess.DEVNULL,
            stdout=asyncio.subprocess.PIPE,
            stderr=asyncio.subprocess.PIPE,
        )
        self._result = asyncio.create_task(self._process.communicate())

    @property
    def done(self) -> bool:
        """Return whether the attacker has finished."""
        return self._result is not None and self._result.done()

    async def report(self, timeout_s: float = 600.0) -> dict[str, Any]:
        """Wait for the attacker; return its report.

        Raises:
            RuntimeError: it failed (its stderr attached).
        """
        assert self._result is not None, "start() first"
        assert self._process is not None
        try:
            out, err = await asyncio.wait_for(self._result, timeout_s)
        except TimeoutError:
            self._process.kill()
            await self._process.wait()
            raise
        if self._process.returncode != 0:
            raise RuntimeError(f"the attacker failed:\n{err.decode()[-3000:]}")
        data: dict[str, Any] = json.loads(out)
        return data

    async def stop(self) -> None:
        """Kill it if it still runs."""
        if self._process is not None and self._process.returncode is None:
            self._process.kill()
            await self._process.wait()


@dataclass
class CrowdReport:
    """What a crowd of connections heard (first reply of each, or its close).

    ``answers`` also counts the connections refused before the upgrade, by
    HTTP status (``"http 503"``: too many connections waiting for a hello),
    or by exception name (a reset or a timeout: the listener did not answer).
    """

    connected: int = 0
    refused: int = 0
    answers: dict[str, int] = field(default_factory=dict)


async def crowd(
    url: str, token: str, *, peers: int = 50, hold_s: float = 5.0
) -> CrowdReport:
    """Open ``peers`` connections at once and keep them for ``hold_s``.

    A third say hello with the token (as observers), a third with a wrong
    token, a third say nothing at all.
    """
    report = CrowdReport()
    answers: Counter[str] = Counter()

    async def one(i: int) -> None:
        try:
            ws: ClientConnection = await connect(
                url, open_timeout=10, close_timeout=1, compression=None
            )
        except InvalidStatus as e:  # refused before the upgrade (503: busy)
            report.refused += 1
            answers[f"http {e.response.status_code}"] += 1
            return
        except (OSError, InvalidHandshake, TimeoutError) as e:
            report.refused += 1
            answers[type(e).__name__] += 1
            return
        report.connected += 1
        kind = i % 3
        try:
            if kind < 2:
                hello = Hello(
                    type="hello",
                    protocol=PROTOCOL_VERSION,
                    watch_id=f"crowd-{i}",
                    token=token if kind == 0 else "not-the-pairing-token",
                    role="observer",
                )
                await ws.send(encode_json(hello))
            with contextlib.suppress(TimeoutError):
                reply = json.loads(await asyncio.wait_for(ws.recv(), hold_s))
                answers[str(reply.get("code") or reply.get("type"))] += 1
            await asyncio.sleep(hold_s)
        except ConnectionClosed as e:
            answers[f"closed {e.rcvd.code if e.rcvd else 'none'}"] += 1
        finally:
            await ws.close()

    await asyncio.gather(*(one(i) for i in range(peers)))
    report.answers = dict(answers)
    return report


class RssSampler:
    """Sample a process's resident memory every ``period_s`` (KiB)."""

    def __init__(self, read: Callable[[], int | None], period_s: float = 0.2) -> None:
        self.read = read
        self.period_s = period_s
        self.samples: list[int] = []
        self._task: asyncio.Task[None] | None = None

    async def __aenter__(self) -> RssSampler:
        self._task = asyncio.create_task(self._run())
        return self

    async def __aexit__(self, *exc: object) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task

    async def _run(self) -> None:
        while True:
            rss = self.read()
            if rss is not None:
                self.samples.append(rss)
            await asyncio.sleep(self.period_s)

    @property
    def peak_kb(self) -> int:
        """Return the largest sample (0 if none)."""
        return max(self.samples, default=0)
