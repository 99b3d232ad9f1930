"""The pilot's latency, end to end: a forearm step to the setpoint that shows it.

In Teleoperated the forearm alternates between two forward tilts every
``period_s`` (a small step, far from any gesture); the wall time the first
sample of each step left the watch is kept. The latency of that step is
the time until the first setpoint in the daemon's flight log whose forward
speed moved off its value before the step: watch send -> decode -> control
tick -> MAVLink frame written, everything the pilot waits for. The slew
limit caps how far one tick moves, never whether it moves.

Also read from the daemon's ``/metrics``: its own histogram of sample
arrival -> setpoint (:mod:`wristlinkd.daemon.metrics`), which cannot see time
a packet spent queued before the daemon read it; and, for exact quantiles,
its ``GET /latency`` records (:class:`LatencyRecords`), with a loopback
MAVLink trip measured alongside as the same run's baseline
(:class:`LoopbackMavlink`).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import socket
import sys
import time
from collections.abc import Awaitable, Callable, Mapping, Sequence
from dataclasses import dataclass, field
from types import TracebackType
from typing import Any

import numpy as np
from prometheus_client.parser import text_string_to_metric_families
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from wristlinkd.core.signals import ImuSample
from wristlinkd.scenario.flightlog import SentSetpoint, read_setpoints
from wristlinkd.scenario.flights import to_teleoperation
from wristlinkd.scenario.pilot import ScriptedPilot
from wristlinkd.scenario.processes import terminate
from wristlinkd.scenario.rig import Rig

__all__ = [
    "LatencyRecords",
    "LatencyRun",
    "LoopbackMavlink",
    "WakeupBaseline",
    "exact_quantile",
    "histogram_quantile_s",
    "match_acks",
    "metrics_histogram",
    "read_setpoints_streaming",
    "step_latencies",
]

#: A change in forward speed this small is noise, not a step reflected.
_MOVED_M_S = 1e-4


@dataclass
class LatencyRun:
    """Step latencies of one run (seconds), and what could not be matched.

    Attributes:
        latencies_s: one per step whose reflection was found.
        steps: steps flown.
        unmatched: steps with no reflecting setpoint (a hold, a lost sample).
        states: states the daemon reported meanwhile (Teleoperated only, or
            a gesture or a hold broke the measurement).
    """

    latencies_s: list[float] = field(default_factory=list)
    steps: int = 0
    unmatched: int = 0
    states: list[str] = field(default_factory=list)

    def quantile_s(self, q: float) -> float:
        """Return the ``q`` quantile (0..1) of the step latencies; NaN if none."""
        return exact_quantile(self.latencies_s, q)


async def step_latencies(
    rig: Rig,
    pilot: ScriptedPilot,
    *,
    until: Callable[[int], bool] | None = None,
    steps: int = 100,
    period_s: float = 0.3,
    low_rad: float = 0.25,
    high_rad: float = 0.32,
    during: Callable[[], Awaitable[None]] | None = None,
) -> LatencyRun:
    """Fly forearm steps; return their latencies (see the module).

    Args:
        rig: the rig (its flight log is read at the end).
        pilot: the scripted pilot.
        until: stop when ``until(steps_done)`` says so (default: ``steps``).
        steps: how many steps when ``until`` is not given.
        period_s: time between steps.
        low_rad: one forward tilt.
        high_rad: the other.
        during: awaited between steps (e.g. to poll an attacker).
    """
    await to_teleoperation(pilot, rig.status)
    await pilot.tilt(roll_rad=low_rad, ramp_s=0.5, hold_s=0.0, back=False)
    await pilot.send(pilot.motion.hold(0.5, roll_rad=low_rad))
    marks: list[float] = []
    first: list[float] = []

    def sent(_seq: int, _sample: ImuSample) -> None:
        if not first:
            first.append(time.time())

    done = until or (lambda n: n >= steps)
    run = LatencyRun()
    previous = pilot.on_send
    pilot.on_send = sent
    try:
        while not done(run.steps):
            target = high_rad if run.steps % 2 == 0 else low_rad
            first.clear()
            await pilot.send(pilot.motion.hold(period_s, roll_rad=target))
            marks.append(first[0])
            run.steps += 1
            run.states.append(pilot.state)
            if during is not None:
                await during()
    finally:
        pilot.on_send = previous
    last = high_rad if run.steps % 2 == 1 else low_rad
    await pilot.send(pilot.motion.untilt(roll_rad=last, ramp_s=0.5))
    await pilot.still(1.2)  # the flight log flushes once a second
    setpoints = await read_setpoints_streaming(rig, pilot)
    i = 0
    for at in marks:
        while i < len(setpoints) and setpoints[i].wall_s < at:
            i += 1
        if i == 0 or i >= len(setpoints):
            run.unmatched += 1
            continue
        before = setpoints[i - 1].vx_m_s
        hit = next(
            (
                s
                for s in setpoints[i : i + 40]
                if abs(s.vx_m_s - before) > _MOVED_M_S and not s.is_zero
            ),
            None,
        )
        if hit is None:
            run.unmatched += 1
        else:
            run.latencies_s.append(hit.wall_s - at)
    return run


async def read_setpoints_streaming(
    rig: Rig, pilot: ScriptedPilot
) -> list[SentSetpoint]:
    """Read the flight log in a thread while the pilot keeps streaming, still.

    A long flight's log takes seconds to parse; a pilot that stopped sending
    meanwhile would be a lost watch to the daemon (a hold, and a soak whose
    gestures then start from the wrong state).
    """
    reading = asyncio.ensure_future(
        asyncio.to_thread(read_setpoints, rig.tlog_directory)
    )
    while not reading.done():
        await pilot.still(0.05)
    return await reading


def metrics_histogram(text: str, name: str) -> list[tuple[float, float]]:
    """Return a Prometheus histogram's cumulative buckets ``(le, count)``."""
    return sorted(
        (float(s.labels["le"]), s.value)  # float("+Inf") is inf
        for family in text_string_to_metric_families(text)
        if family.name == name
        for s in family.samples
        if s.name == f"{name}_bucket" and s.labels.keys() == {"le"}
    )


def histogram_quantile_s(
    before: list[tuple[float, float]], after: list[tuple[float, float]], q: float
) -> float:
    """Return the ``q`` quantile (0..1) of what was observed between two scrapes.

    Linear within the bucket, as Prometheus's ``histogram_quantile`` does;
    NaN if nothing was observed.
    """
    counts = dict(before)
    delta = [(le, n - counts.get(le, 0.0)) for le, n in after]
    total = delta[-1][1] if delta else 0.0
    if total <= 0:
        return float("nan")
    rank = q * total
    lo_le, lo_n = 0.0, 0.0
    for le, n in delta:
        if n >= rank:
            if le == float("inf"):
                return lo_le
            span = n - lo_n
            return lo_le + (le - lo_le) * ((rank - lo_n) / span if span else 1.0)
        lo_le, lo_n = le, n
    return lo_le


# -- exact latencies -------------------------------------------------------------


def exact_quantile(values: Sequence[float], q: float) -> float:
    """Return the ``q`` quantile (0..1) of the observations, in their unit; NaN if none.

    An order statistic (linear between the two nearest, as
    ``numpy.percentile``), not an interpolation inside histogram buckets.
    """
    if not values:
        return math.nan
    return float(np.quantile(np.asarray(values, dtype=np.float64), q))


@dataclass
class LatencyRecords:
    """What the daemon's ``GET /latency`` returned, read on from two cursors.

    Attributes:
        samples: ``(arrived_at, written_at)`` per pilot sample (monotonic s).
        acks: ``(sample_arrived_at, handed_at)`` per haptic acknowledgement.
        lost: records overwritten in the daemon's rings before they were read.
    """

    samples: list[tuple[float, float]] = field(default_factory=list)
    acks: list[tuple[float, float]] = field(default_factory=list)
    lost: int = 0
    _cursors: dict[str, int] = field(default_factory=lambda: {"samples": 0, "acks": 0})

    def query(self) -> str:
        """Return the path that reads on from the cursors."""
        c = self._cursors
        return f"/latency?samples={c['samples']}&acks={c['acks']}"

    def add(self, body: Mapping[str, Any]) -> None:
        """Take one ``GET /latency`` answer."""
        for name, out in (("samples", self.samples), ("acks", self.acks)):
            part = body[name]
            out.extend(zip(part["start_s"], part["end_s"], strict=True))
            self.lost += int(part["lost"])
            self._cursors[name] = int(part["next"])

    def clear(self) -> None:
        """Forget what was read so far (the cursors stay)."""
        self.samples.clear()
        self.acks.clear()
        self.lost = 0

    def setpoint_latencies_ms(self) -> list[float]:
        """Return each sample's arrival -> reflecting setpoint written, in ms."""
        return [1000.0 * (written - arrived) for arrived, written in self.samples]


def match_acks(
    acks: Sequence[tuple[float, float]], received_at: Sequence[float]
) -> list[float]:
    """Return, per daemon ack, its sample's arrival -> the ack at the watch, in ms.

    Each ``(sample_arrived_at, handed_at)`` takes the first ack the watch
    received at or after ``handed_at`` that no earlier ack took (both ends on
    the one ``CLOCK_MONOTONIC`` of this machine). An ack the watch never got
    is left out (the daemon's count says so).
    """
    received = sorted(received_at)
    out: list[float] = []
    j = 0
    for arrived, handed in sorted(acks, key=lambda a: a[1]):
        while j < len(received) and received[j] < handed:
            j += 1
        if j == len(received):
            break
        out.append(1000.0 * (received[j] - arrived))
        j += 1
    return out


class _Receiver(asyncio.DatagramProtocol):
    def __init__(self, on_data: Callable[[bytes], None]) -> None:
        self._on_data = on_data

    def datagram_received(self, data: bytes, addr: object) -> None:
        self._on_data(data)


class LoopbackMavlink:
    """The same run's baseline: one MAVLink frame's trip on loopback, measured.

    Once per ``period_s`` a SET_POSITION_TARGET_LOCAL_NED is encoded with
    pymavlink and sent over UDP on 127.0.0.1 to a socket of this process,
    which decodes it on arrival: send -> arrival, under whatever load the
    machine has meanwhile (``latencies_ms``).
    """

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self.latencies_ms: list[float] = []
        self._sent: dict[int, float] = {}
        self._out = mavlink.MAVLink(None, srcSystem=255, srcComponent=191)
        self._in = mavlink.MAVLink(None)
        self._task: asyncio.Task[None] | None = None
        self._transports: list[asyncio.DatagramTransport] = []

    async def __aenter__(self) -> LoopbackMavlink:
        loop = asyncio.get_running_loop()
        rx, _ = await loop.create_datagram_endpoint(
            lambda: _Receiver(self._arrived), local_addr=("127.0.0.1", 0)
        )
        tx, _ = await loop.create_datagram_endpoint(
            asyncio.DatagramProtocol, remote_addr=rx.get_extra_info("sockname")
        )
        self._transports = [rx, tx]
        self._task = asyncio.create_task(self._send(tx))
        return self

    async def __aexit__(
        self,
        kind: type[BaseException] | None,
        value: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        for transport in self._transports:
            transport.close()

    async def _send(self, tx: asyncio.DatagramTransport) -> None:
        while True:
            seq = self._out.seq
            self._sent[seq] = time.monotonic()
            frame = self._out.set_position_target_local_ned_encode(
                0, 1, 1, 8, 1479, 0, 0, 0, 0.5, 0.0, 0.0, 0, 0, 0, 0, 0.0
            )
            tx.sendto(frame.pack(self._out))
            self._out.seq = (seq + 1) % 256
            await asyncio.sleep(self.period_s)

    def _arrived(self, data: bytes) -> None:
        for msg in self._in.parse_buffer(data) or ():
            sent = self._sent.pop(msg.get_seq(), None)
            if sent is not None:
                self.latencies_ms.append(1000.0 * (time.monotonic() - sent))


# -- the cost of a wake-up on this machine, now ------------------------------------

_WAKEUP_CHILD = r"""
import asyncio, sys, time
class Count(asyncio.DatagramProtocol):
    n = 0
    def datagram_received(self, data, addr):
        if Count.n == 0:
            Count.t0 = time.process_time()
        Count.n += 1
async def main():
    loop = asyncio.get_running_loop()
    transport, _ = await loop.create_datagram_endpoint(
        Count, local_addr=("127.0.0.1", 0)
    )
    print(transport.get_extra_info("sockname")[1], flush=True)
    await loop.run_in_executor(None, sys.stdin.read)
    cpu = time.process_time() - Count.t0 if Count.n else 0.0
    print(Count.n, cpu, flush=True)
if sys.argv[1] == "uvloop":
    import uvloop
    uvloop.run(main())
else:
    asyncio.run(main())
"""


class WakeupBaseline:
    """The same run's CPU baseline: what one wake-up of an idle process costs.

    Child processes that do nothing but receive one 90-byte datagram each
    ``period_s`` on loopback, on the standard asyncio loop and on uvloop,
    report their CPU per datagram: the floor under any per-sample figure of
    an event-loop daemon woken at that rate on this machine under its
    current load (caches and branch predictors cold after other work ran).
    """

    def __init__(self, period_s: float = 0.01) -> None:
        self.period_s = period_s
        self.us_per_wakeup: dict[str, float] = {}
        self._children: dict[str, asyncio.subprocess.Process] = {}
        self._ports: dict[str, int] = {}
        self._task: asyncio.Task[None] | None = None

    async def __aenter__(self) -> WakeupBaseline:
        for kind in ("asyncio", "uvloop"):
            child = await asyncio.create_subprocess_exec(
                sys.executable,
                "-c",
                _WAKEUP_CHILD,
                kind,
                stdin=asyncio.subprocess.PIPE,
                stdout=asyncio.subprocess.PIPE,
            )
            assert child.stdout is not None
            self._children[kind] = child
            self._ports[kind] = int(await child.stdout.readline())
        self._task = asyncio.create_task(self._send())
        return self

    async def _send(self) -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.setblocking(False)
            payload = bytes(90)
            next_at = time.monotonic()
            while True:
                for port in self._ports.values():
                    sock.sendto(payload, ("127.0.0.1", port))
                next_at += self.period_s
                await asyncio.sleep(max(0.0, next_at - time.monotonic()))
        finally:
            sock.close()

    async def __aexit__(self, *exc: object) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        for kind, child in self._children.items():
            assert child.stdin is not None
            assert child.stdout is not None
            child.stdin.close()
            line = await asyncio.wait_for(child.stdout.readline(), 30.0)
            n, cpu_s = line.split()
            if int(n):
                self.us_per_wakeup[kind] = 1e6 * float(cpu_s) / int(n)
            await terminate(child, None, 10.0)
