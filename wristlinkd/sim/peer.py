"""The simulator as a real MAVLink peer: codec, clock, faults, control socket.

:class:`SimPeer` owns one :class:`~wristlinkd.sim.emulator.EmulatedAutopilot`, puts
pymavlink's MAVLink 2 codec over a byte transport from
:mod:`wristlinkd.adapters.vehicle.transport`, and runs the simulated clock
(real time, or ``speedup`` times faster). It prints one ``ready:`` line once
it listens (with the ports actually bound, so callers can ask for port 0),
then one status line per second.

ArduPilot on ``tcpin`` boots only when the first client connects, as SITL's
serial0 does; every other combination boots at once. Simulated time drives
everything the autopilot does (boot and readiness delays, GUID_TIMEOUT,
COM_OF_LOSS_T, telemetry rates); faults are in wall-clock seconds.

Control socket (``--control HOST:PORT``): a TCP line protocol, one command
per line, one reply line (``ok ...`` or ``error ...``)::

    status                        ok {json: mode, armed, position, counters}
    drop FRACTION [in|out|both]   drop that share of messages (seeded)
    delay FRACTION SECONDS [in|out|both]   delay that share by SECONDS
    silent SECONDS                send nothing, ignore everything, for a while
    deny-next [RESULT]            refuse the next command with RESULT
    reboot                        power-cycle (tcp links drop and re-listen)
    param NAME VALUE              set a parameter as PARAM_SET would
    speedup FACTOR                change the simulated clock rate
    help                          list these
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import random
import signal
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from wristlinkd.adapters.vehicle.transport import ByteTransport, open_transport
from wristlinkd.core.clock import Clock
from wristlinkd.core.endpoints import Endpoint, HostPort, Scheme
from wristlinkd.sim import make_autopilot, make_vehicle
from wristlinkd.sim.emulator import Autopilot, AutopilotSettings, EmulatedAutopilot
from wristlinkd.sim.physics import Environment

__all__ = [
    "DEFAULT_ENDPOINTS",
    "Direction",
    "Faults",
    "SimClock",
    "SimOptions",
    "SimPeer",
    "run_peer",
]

log = logging.getLogger(__name__)

#: Where the real SITLs talk by default (FIRMWARE-NOTES.md, "Ports").
DEFAULT_ENDPOINTS = {
    Autopilot.ARDUPILOT: "tcpin://127.0.0.1:5760",
    Autopilot.PX4: "udpout://127.0.0.1:14540",
}

#: MAVLink 2 signing timestamps count 10 us since 2015-01-01 UTC.
_SIGNING_EPOCH_S = 1420070400
_MAX_SPEEDUP = 50.0
_MAX_LINE = 256


class Direction:
    """Which way a fault applies."""

    IN = "in"
    OUT = "out"
    BOTH = "both"
    ALL = (IN, OUT, BOTH)


class SimClock:
    """Simulated seconds from a wall clock, ``speedup`` times faster."""

    def __init__(self, wall: Clock, speedup: float = 1.0) -> None:
        """Start at simulated 0 now."""
        self._wall = wall
        self._wall0 = wall()
        self._sim0 = 0.0
        self.speedup = speedup

    def now(self) -> float:
        """Return the simulated time."""
        return self._sim0 + (self._wall() - self._wall0) * self.speedup

    def set_speedup(self, speedup: float) -> None:
        """Change the rate from now on (simulated time stays continuous)."""
        self._sim0 = self.now()
        self._wall0 = self._wall()
        self.speedup = speedup


@dataclass(slots=True)
class Faults:
    """What the link does wrong on purpose (wall-clock seconds).

    Attributes:
        drop_in: share of received messages discarded.
        drop_out: share of sent messages discarded.
        delay_in: share of received messages held back by ``delay_s``.
        delay_out: share of sent messages held back by ``delay_s``.
        delay_s: how long delayed messages wait.
        silent_until: wall time until which nothing is sent or handled.
    """

    drop_in: float = 0.0
    drop_out: float = 0.0
    delay_in: float = 0.0
    delay_out: float = 0.0
    delay_s: float = 0.0
    silent_until: float = -math.inf

    def set_drop(self, fraction: float, direction: str) -> None:
        """Drop ``fraction`` of the messages going ``direction``."""
        if direction in (Direction.IN, Direction.BOTH):
            self.drop_in = fraction
        if direction in (Direction.OUT, Direction.BOTH):
            self.drop_out = fraction

    def set_delay(self, fraction: float, delay_s: float, direction: str) -> None:
        """Delay ``fraction`` of the messages going ``direction`` by ``delay_s``."""
        self.delay_s = delay_s
        if direction in (Direction.IN, Direction.BOTH):
            self.delay_in = fraction
        if direction in (Direction.OUT, Direction.BOTH):
            self.delay_out = fraction


@dataclass(frozen=True, slots=True)
class SimOptions:
    """Everything ``wristlinkd sim`` can be told.

    Attributes:
        autopilot: the flavour to impersonate.
        endpoint: where to talk MAVLink.
        speedup: simulated seconds per wall second.
        seed: seeds wind, noise and the faults' coin flips.
        ready_delay_s: position estimate (ArduPilot) / pre-arm (PX4) delay;
            ``None`` for the firmware's measured value.
        boot_delay_s: silence before the first heartbeat; ``None``: measured.
        system_id: the vehicle's MAVLink system id.
        home: latitude, longitude (degrees), altitude AMSL (m); ``None``:
            the SITL's default.
        params: parameter overrides (``GUID_TIMEOUT``, ``COM_OF_LOSS_T``...).
        environment: wind and sensor noise.
        control: where to listen for the control protocol, if anywhere.
        signing_key: sign outgoing MAVLink 2 and reject unsigned input.
        faults: faults active from the start.
        status_interval_s: wall seconds between status lines (0: none).
        tick_s: wall seconds between simulation ticks.
    """

    autopilot: Autopilot
    endpoint: Endpoint
    speedup: float = 1.0
    seed: int = 0
    ready_delay_s: float | None = None
    boot_delay_s: float | None = None
    system_id: int = 1
    home: tuple[float, float, float] | None = None
    params: Mapping[str, float] = field(default_factory=dict)
    environment: Environment = field(default_factory=Environment)
    control: HostPort | None = None
    signing_key: bytes | None = field(default=None, repr=False)
    faults: Faults = field(default_factory=Faults)
    status_interval_s: float = 1.0
    tick_s: float = 0.005

    def __post_init__(self) -> None:
        if not (math.isfinite(self.speedup) and 0.0 < self.speedup <= _MAX_SPEEDUP):
            raise ValueError(f"speedup must be in (0, {_MAX_SPEEDUP:g}]")
        if self.signing_key is not None and len(self.signing_key) != 32:
            raise ValueError("a MAVLink signing key has 32 bytes")
        if not 1 <= self.system_id <= 255:
            raise ValueError("system_id must be in 1..255")


class SimPeer:
    """One simulated vehicle on one MAVLink endpoint."""

    def __init__(
        self,
        options: SimOptions,
        *,
        out: Callable[[str], None] = print,
        wall: Clock | None = None,
    ) -> None:
        """Prepare (nothing is opened until :meth:`run`)."""
        self.options = options
        self._out = out
        self._wall = wall or time.monotonic
        self.clock = SimClock(self._wall, options.speedup)
        self.faults = replace(options.faults)
        self._endpoint = options.endpoint
        self._rng = random.Random(options.seed + 1)
        self.ap: EmulatedAutopilot | None = None
        self._transport: ByteTransport | None = None
        self._control: ByteTransport | None = None
        self._control_buf = bytearray()
        self._encoder = self._codec()
        self._decoder = self._codec()
        self._pending: set[asyncio.TimerHandle] = set()
        self._restart: asyncio.Task[None] | None = None
        self._boot_on_connect = (
            options.autopilot is Autopilot.ARDUPILOT
            and options.endpoint.scheme is Scheme.TCPIN
        )
        self.counters = {
            "rx_messages": 0,
            "tx_messages": 0,
            "rx_bad": 0,
            "rx_unsigned": 0,
            "rx_dropped": 0,
            "tx_dropped": 0,
            "rx_delayed": 0,
            "tx_delayed": 0,
            "reboots": 0,
            "errors": 0,
        }

    # -- lifecycle ---------------------------------------------------------

    async def run(self, stop: asyncio.Event) -> None:
        """Open the endpoints, print ``ready:``, simulate until ``stop`` is set.

        Raises:
            TransportUnavailable: the MAVLink or control endpoint cannot open.
        """
        await self._open_link()
        if self.options.control is not None:
            address = self.options.control
            self._control = await open_transport(
                Endpoint(Scheme.TCPIN, address=address),
                self._on_control_data,
                self._on_control_connection,
            )
        self._out(self._ready_line())
        if not self._boot_on_connect:
            self._boot()
        next_status = self._wall() + self.options.status_interval_s
        try:
            while not stop.is_set():
                with contextlib.suppress(TimeoutError):
                    async with asyncio.timeout(self.options.tick_s):
                        await stop.wait()
                self.tick()
                interval = self.options.status_interval_s
                if interval > 0 and self._wall() >= next_status:
                    next_status = self._wall() + interval
                    self._out(self.status_line())
        finally:
            await self.close()
            self._out("wristlinkd sim: stopped")

    async def close(self) -> None:
        """Cancel pending deliveries and close the endpoints."""
        for handle in self._pending:
            handle.cancel()
        self._pending.clear()
        if self._restart is not None:
            self._restart.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._restart
        if self._transport is not None:
            await self._transport.close()
        if self._control is not None:
            await self._control.close()

    def tick(self) -> None:
        """Advance the simulation to now and send what it queued."""
        ap = self.ap
        if ap is None:
            return
        ap.advance(self.clock.now())
        self._flush()
        if ap.reboot_requested:
            self.reboot()

    def reboot(self) -> None:
        """Power-cycle: state lost; a tcp link drops and listens again."""
        self.counters["reboots"] += 1
        self.ap = None
        if self.options.endpoint.scheme in (Scheme.TCPIN, Scheme.TCPOUT):
            self._restart = asyncio.get_running_loop().create_task(self._reopen())
        else:
            self._boot()

    async def _reopen(self) -> None:
        if self._transport is not None:
            await self._transport.close()
        self._transport = None
        await self._open_link()
        if not self._boot_on_connect:
            self._boot()

    async def _open_link(self) -> None:
        self._transport = await open_transport(
            self._endpoint, self._on_data, self._on_connection
        )
        address = self._endpoint.address
        bound = self._transport.local_port
        if address is not None and address.port == 0 and bound:
            # Re-listen on the same port after a reboot.
            self._endpoint = Endpoint(
                self._endpoint.scheme, address=HostPort(address.host, bound)
            )

    def _boot(self) -> None:
        o = self.options
        vehicle = make_vehicle(o.autopilot, environment=o.environment)
        settings = AutopilotSettings(
            o.autopilot,
            system_id=o.system_id,
            boot_delay_s=o.boot_delay_s,
            ready_delay_s=o.ready_delay_s,
            home=o.home,
            params=o.params,
        )
        self.ap = make_autopilot(settings, vehicle, self.clock.now())
        log.info("booted %s", o.autopilot)

    # -- MAVLink in and out ------------------------------------------------

    def _codec(self) -> Any:
        codec = mavlink.MAVLink(None, srcSystem=self.options.system_id, srcComponent=1)
        codec.robust_parsing = True
        key = self.options.signing_key
        if key is not None:
            codec.signing.secret_key = key
            codec.signing.link_id = 0
            codec.signing.sign_outgoing = True
            codec.signing.timestamp = int((time.time() - _SIGNING_EPOCH_S) * 100_000)
        return codec

    def _silent(self) -> bool:
        return self._wall() < self.faults.silent_until

    def _on_connection(self, up: bool) -> None:
        log.info("MAVLink peer %s", "connected" if up else "gone")
        if up:
            # A new stream starts with a fresh parser (no half frame carried over).
            self._decoder = self._codec()
            if self._boot_on_connect and self.ap is None:
                self._boot()

    def _on_data(self, data: bytes) -> None:
        if self._silent():
            self.counters["rx_dropped"] += 1
            return
        try:
            messages = self._decoder.parse_buffer(data) or []
        except Exception:  # pymavlink raises more than it documents
            log.debug("undecodable bytes", exc_info=True)
            self.counters["rx_bad"] += 1
            return
        for msg in messages:
            if msg.get_type() == "BAD_DATA":
                self.counters["rx_bad"] += 1
                if "signature" in str(getattr(msg, "reason", "")).lower():
                    self.counters["rx_unsigned"] += 1
                continue
            if (msg.get_srcSystem(), msg.get_srcComponent()) == (
                self.options.system_id,
                1,
            ):
                # Our own echo on a looped link. A companion computer shares
                # the vehicle's system id (component 191): that is traffic.
                continue
            if self._rng.random() < self.faults.drop_in:
                self.counters["rx_dropped"] += 1
                continue
            if self.faults.delay_s > 0 and self._rng.random() < self.faults.delay_in:
                self.counters["rx_delayed"] += 1
                self._later(self.faults.delay_s, self._handle, msg)
                continue
            self._handle(msg)

    def _handle(self, msg: Any) -> None:
        ap = self.ap
        if ap is None:
            return
        self.counters["rx_messages"] += 1
        try:
            ap.receive(msg, self.clock.now())
        except Exception:
            # A bug in the simulator, not the peer's fault: keep running.
            self.counters["errors"] += 1
            log.exception("simulator error handling %s", msg.get_type())
        self._flush()

    def _flush(self) -> None:
        ap = self.ap
        if ap is None:
            return
        messages = ap.drain()
        transport = self._transport
        if transport is None or self._silent():
            self.counters["tx_dropped"] += len(messages)
            return
        for msg in messages:
            if self._rng.random() < self.faults.drop_out:
                self.counters["tx_dropped"] += 1
                continue
            data = msg.pack(self._encoder)
            self.counters["tx_messages"] += 1
            if self.faults.delay_s > 0 and self._rng.random() < self.faults.delay_out:
                self.counters["tx_delayed"] += 1
                self._later(self.faults.delay_s, self._send_bytes, data)
            else:
                transport.send(data)

    def _send_bytes(self, data: bytes) -> None:
        if self._transport is not None and not self._silent():
            self._transport.send(data)

    def _later(self, delay_s: float, fn: Callable[[Any], None], arg: Any) -> None:
        loop = asyncio.get_running_loop()

        def fire() -> None:
            self._pending.discard(handle)
            fn(arg)

        handle = loop.call_later(delay_s, fire)
        self._pending.add(handle)

    # -- reporting ---------------------------------------------------------

    def _ready_line(self) -> str:
        o = self.options
        t = self._transport
        assert t is not None
        ep = o.endpoint
        parts = [f"autopilot={o.autopilot}"]
        if ep.scheme in (Scheme.TCPIN, Scheme.UDPIN) and ep.address is not None:
            bound = HostPort(ep.address.host, t.local_port or ep.address.port)
            parts.append(f"mavlink={ep.scheme}://{bound}")
        else:
            parts.append(f"mavlink={ep}")
            if t.local_port is not None:
                parts.append(f"local_port={t.local_port}")
        if self._control is not None and o.control is not None:
            bound = HostPort(o.control.host, self._control.local_port or 0)
            parts.append(f"control={bound}")
        parts.append(f"speedup={o.speedup:g}")
        parts.append(f"signing={'on' if o.signing_key else 'off'}")
        return "wristlinkd sim ready: " + " ".join(parts)

    def status(self) -> dict[str, Any]:
        """Return the vehicle's snapshot plus the link's counters."""
        t = self._transport
        base: dict[str, Any] = (
            self.ap.snapshot() if self.ap is not None else {"booted": False}
        )
        base.update(self.counters)
        base["connected"] = bool(t is not None and t.connected)
        base["sim_time_s"] = round(self.clock.now(), 3)
        base["speedup"] = self.clock.speedup
        return base

    def status_line(self) -> str:
        """Return the one-line summary printed every second."""
        ap = self.ap
        t = self._transport
        link = "up" if t is not None and t.connected else "down"
        if ap is None:
            return f"sim: waiting for a MAVLink client before booting link={link}"
        s = ap.vehicle.state
        return (
            f"t={ap.uptime_s:7.1f}s {ap.mode_name:<12} "
            f"{'ARMED' if ap.armed else 'disarmed':<8} "
            f"h={s.height_m:6.2f}m n={s.north_m:7.2f} e={s.east_m:7.2f} "
            f"v={s.ground_speed_m_s:5.2f}m/s yaw={s.yaw_rad:+.2f}rad "
            f"batt={ap.vehicle.remaining * 100:3.0f}% link={link} "
            f"rx={self.counters['rx_messages']} tx={self.counters['tx_messages']}"
        )

    # -- the control protocol ----------------------------------------------

    def _on_control_connection(self, up: bool) -> None:
        self._control_buf.clear()

    def _on_control_data(self, data: bytes) -> None:
        self._control_buf += data
        while b"\n" in self._control_buf:
            line, _, rest = bytes(self._control_buf).partition(b"\n")
            self._control_buf = bytearray(rest)
            reply = self.control_command(line.decode("utf-8", errors="replace"))
            if self._control is not None:
                self._control.send(reply.encode() + b"\n")
        if len(self._control_buf) > _MAX_LINE:
            self._control_buf.clear()
            if self._control is not None:
                self._control.send(b"error line too long\n")

    def control_command(self, line: str) -> str:
        """Execute one control command; return the reply line."""
        words = line.strip().split()
        if not words:
            return "error empty command"
        verb, args = words[0].lower(), words[1:]
        try:
            return self._control_verb(verb, args)
        except (ValueError, KeyError, IndexError) as e:
            return f"error {verb}: {e}"

    def _control_verb(self, verb: str, args: list[str]) -> str:
        if verb == "status":
            return "ok " + json.dumps(self.status(), sort_keys=True)
        if verb == "help":
            return "ok " + " ".join(_VERBS)
        if verb == "drop":
            fraction = _fraction(args[0])
            direction = _direction(args[1:])
            self.faults.set_drop(fraction, direction)
            return f"ok drop {fraction:g} {direction}"
        if verb == "delay":
            fraction = _fraction(args[0])
            delay_s = _positive(args[1])
            direction = _direction(args[2:])
            self.faults.set_delay(fraction, delay_s, direction)
            return f"ok delay {fraction:g} {delay_s:g} {direction}"
        if verb == "silent":
            seconds = _positive(args[0])
            self.faults.silent_until = self._wall() + seconds
            return f"ok silent {seconds:g}"
        if verb == "deny-next":
            if self.ap is None:
                return "error deny-next: no autopilot running"
            result = int(args[0]) if args else None
            if result is not None and not 1 <= result <= 255:
                raise ValueError("RESULT must be a MAV_RESULT in 1..255")
            self.ap.deny_next_command(result)
            return "ok deny-next"
        if verb == "reboot":
            self.reboot()
            return "ok reboot"
        if verb == "param":
            if self.ap is None:
                return "error param: no autopilot running"
            name, value = args[0].upper(), float(args[1])
            self.ap.set_param(name, value)
            return f"ok param {name} {value:g}"
        if verb == "speedup":
            factor = float(args[0])
            if not (math.isfinite(factor) and 0.0 < factor <= _MAX_SPEEDUP):
                raise ValueError(f"FACTOR must be in (0, {_MAX_SPEEDUP:g}]")
            self.clock.set_speedup(factor)
            return f"ok speedup {factor:g}"
        return f"error unknown command {verb!r}; try help"


_VERBS = (
    "status",
    "drop",
    "delay",
    "silent",
    "deny-next",
    "reboot",
    "param",
    "speedup",
    "help",
)


def _fraction(text: str) -> float:
    value = float(text)
    if not 0.0 <= value <= 1.0:
        raise ValueError("FRACTION must be in 0..1")
    return value


def _positive(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value >= 0.0):
        raise ValueError("SECONDS must be >= 0")
    return value


def _direction(args: list[str]) -> str:
    if not args:
        return Direction.BOTH
    if args[0] not in Direction.ALL:
        raise ValueError("direction must be in, out or both")
    return args[0]


async def run_peer(options: SimOptions, out: Callable[[str], None] = print) -> None:
    """Run a :class:`SimPeer` until SIGINT or SIGTERM (the command's body).

    Raises:
        TransportUnavailable: an endpoint cannot be opened.
    """
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    try:
        await SimPeer(options, out=out).run(stop)
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(sig)
