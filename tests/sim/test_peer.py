"""The peer: real sockets, the MAVLink codec, faults, signing, the control socket."""

from __future__ import annotations

import asyncio
import contextlib
import json
import time
from collections.abc import AsyncIterator, Callable
from typing import Any, cast

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from tests.conftest import TICK_S, WAIT_S
from wristlinkd.core.endpoints import HostPort, parse_endpoint
from wristlinkd.sim import Autopilot
from wristlinkd.sim.peer import Faults, SimClock, SimOptions, SimPeer

M = mavlink
KEY = bytes(range(32))


class Gcs(asyncio.DatagramProtocol):
    """A GCS on a real UDP socket with pymavlink's codec (optionally signing)."""

    def __init__(
        self, key: bytes | None = None, sysid: int = 255, compid: int = 190
    ) -> None:
        self.codec = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.codec.robust_parsing = True
        if key is not None:
            self.codec.signing.secret_key = key
            self.codec.signing.sign_outgoing = True
            self.codec.signing.link_id = 1
            self.codec.signing.timestamp = int((time.time() - 1420070400) * 1e5)
        self.messages: list[tuple[float, Any]] = []
        self.transport: asyncio.DatagramTransport | None = None
        self._changed = asyncio.Event()

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        # 3.11's selector datagram transport is not a DatagramTransport subclass.
        self.transport = cast(asyncio.DatagramTransport, transport)

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        now = time.monotonic()
        for msg in self.codec.parse_buffer(data) or []:
            self.messages.append((now, msg))
        self._changed.set()

    def send(self, msg: Any) -> None:
        assert self.transport is not None
        self.transport.sendto(msg.pack(self.codec))

    def of(self, kind: str, since: int = 0) -> list[Any]:
        return [m for _, m in self.messages[since:] if m.get_type() == kind]

    async def until(
        self, condition: Callable[[], bool], timeout_s: float = WAIT_S
    ) -> None:
        async with asyncio.timeout(timeout_s):
            while not condition():
                self._changed.clear()
                await self._changed.wait()

    async def command(self, command: int, *params: float) -> Any:
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        since = len(self.messages)
        self.send(M.MAVLink_command_long_message(1, 1, command, 0, *p))
        await self.until(
            lambda: any(a.command == command for a in self.of("COMMAND_ACK", since))
        )
        return next(a for a in self.of("COMMAND_ACK", since) if a.command == command)


class Running:
    """A SimPeer running in this event loop, and what it printed."""

    def __init__(
        self,
        peer: SimPeer,
        task: asyncio.Task[None],
        lines: list[str],
        printed: asyncio.Event,
    ):
        self.peer = peer
        self.task = task
        self.lines = lines
        self.printed = printed
        ready = next(line for line in lines if "ready:" in line)
        self.fields = dict(
            token.split("=", 1) for token in ready.split("ready:")[1].split()
        )

    async def until(self, condition: Callable[[], bool]) -> None:
        """Wait (under WAIT_S) until ``condition()`` holds after some output."""
        async with asyncio.timeout(WAIT_S):
            while not condition():
                self.printed.clear()
                await self.printed.wait()

    @property
    def port(self) -> int:
        return int(self.fields["mavlink"].rsplit(":", 1)[1])

    async def control(self, line: str) -> str:
        host, port = self.fields["control"].rsplit(":", 1)
        reader, writer = await asyncio.open_connection(host, int(port))
        try:
            writer.write(line.encode() + b"\n")
            async with asyncio.timeout(WAIT_S):
                return (await reader.readline()).decode().strip()
        finally:
            writer.close()
            await writer.wait_closed()


@contextlib.asynccontextmanager
async def running(**kw: Any) -> AsyncIterator[Running]:
    """Run a peer (PX4 on udpin, control on, booted fast) for the block."""
    options = SimOptions(
        autopilot=kw.pop("autopilot", Autopilot.PX4),
        endpoint=parse_endpoint(kw.pop("url", "udpin://127.0.0.1:0")),
        control=HostPort("127.0.0.1", 0),
        ready_delay_s=kw.pop("ready_delay_s", 0.2),
        boot_delay_s=kw.pop("boot_delay_s", 0.0),
        **kw,
    )
    lines: list[str] = []
    printed = asyncio.Event()

    def out(line: str) -> None:
        lines.append(line)
        printed.set()

    peer = SimPeer(options, out=out)
    stop = asyncio.Event()
    task = asyncio.get_running_loop().create_task(peer.run(stop))
    async with asyncio.timeout(WAIT_S):
        while not any("ready:" in line for line in lines):
            printed.clear()
            await printed.wait()
    try:
        yield Running(peer, task, lines, printed)
    finally:
        stop.set()
        async with asyncio.timeout(WAIT_S):
            await task
    assert lines[-1] == "wristlinkd sim: stopped"


@contextlib.asynccontextmanager
async def gcs_for(run: Running, key: bytes | None = None) -> AsyncIterator[Gcs]:
    """Open a UDP GCS aimed at the running peer and say hello."""
    loop = asyncio.get_running_loop()
    _, gcs = await loop.create_datagram_endpoint(
        lambda: Gcs(key), remote_addr=("127.0.0.1", run.port)
    )
    try:
        gcs.send(M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
        yield gcs
    finally:
        assert gcs.transport is not None
        gcs.transport.close()


async def test_talks_mavlink_over_udp_and_prints_the_bound_ports() -> None:
    """The ready line names the ports bound; heartbeats and ACKs flow over UDP."""
    async with running() as run, gcs_for(run) as gcs:
        assert run.fields["autopilot"] == "px4"
        assert run.port > 0
        await gcs.until(lambda: bool(gcs.of("HEARTBEAT")))
        hb = gcs.of("HEARTBEAT")[0]
        assert hb.get_srcSystem() == 1
        assert hb.autopilot == M.MAV_AUTOPILOT_PX4
        ack = await gcs.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 6)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        assert ack.target_system == 255


async def test_a_companion_computer_on_the_vehicles_system_id_is_heard() -> None:
    """Traffic from (system 1, component 191) is a companion, not an echo."""
    async with running() as run:
        loop = asyncio.get_running_loop()
        _, companion = await loop.create_datagram_endpoint(
            lambda: Gcs(sysid=1, compid=191), remote_addr=("127.0.0.1", run.port)
        )
        try:
            companion.send(M.MAVLink_heartbeat_message(18, 8, 0, 0, 0, 3))
            ack = await companion.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 6)
            assert ack.result == M.MAV_RESULT_ACCEPTED
            assert (ack.target_system, ack.target_component) == (1, 191)
            # Our own frames (system 1, component 1) looped back are ignored.
            before = run.peer.counters.get("rx", 0)
            echo = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
            assert companion.transport is not None
            companion.transport.sendto(
                M.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(
                    echo
                )
            )
            await asyncio.sleep(TICK_S)
            assert not [a for a in companion.of("COMMAND_ACK") if a.command == 400]
            assert run.peer.counters.get("rx", 0) >= before
        finally:
            assert companion.transport is not None
            companion.transport.close()


async def test_garbage_is_counted_and_never_stops_it() -> None:
    """Random bytes and truncated frames are counted as bad; commands still work."""
    async with running() as run, gcs_for(run) as gcs:
        assert gcs.transport is not None
        frame = M.MAVLink_command_long_message(1, 1, 176, 0, 1, 4, 3, 0, 0, 0, 0).pack(
            gcs.codec
        )
        for junk in (b"\xfd" * 40, bytes(range(256)), frame[:9], b"\x00" * 1000):
            gcs.transport.sendto(junk)
        ack = await gcs.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 3)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        assert run.peer.counters["rx_bad"] > 0
        assert run.peer.counters["errors"] == 0


async def test_drop_and_silence_faults_stop_the_traffic() -> None:
    """drop 1 out sends nothing; silent N sends and hears nothing for N s."""
    async with running() as run, gcs_for(run) as gcs:
        await gcs.until(lambda: bool(gcs.of("HEARTBEAT")))
        assert (await run.control("drop 1 out")).startswith("ok")
        await asyncio.sleep(2 * TICK_S)
        since = len(gcs.messages)
        await asyncio.sleep(4 * TICK_S)
        assert gcs.messages[since:] == []
        assert (await run.control("drop 0")).startswith("ok")
        await gcs.until(lambda: len(gcs.messages) > since)
        assert (await run.control("silent 0.5")).startswith("ok")
        silent_from = time.monotonic()
        await asyncio.sleep(2 * TICK_S)
        since = len(gcs.messages)
        await gcs.until(lambda: len(gcs.messages) > since)
        assert gcs.messages[since][0] - silent_from >= 0.45
        assert run.peer.counters["tx_dropped"] > 0


async def test_delay_fault_holds_messages_back() -> None:
    """delay 1 0.3 out: an ACK comes at least 0.3 s after its command."""
    async with running() as run, gcs_for(run) as gcs:
        await gcs.until(lambda: bool(gcs.of("HEARTBEAT")))
        assert (await run.control("delay 1 0.3 out")).startswith("ok")
        sent = time.monotonic()
        await gcs.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 3)
        assert time.monotonic() - sent >= 0.3
        assert run.peer.counters["tx_delayed"] > 0


async def test_deny_next_and_reboot_from_the_control_socket() -> None:
    """deny-next refuses one command; reboot restarts the state and the clock."""
    async with running() as run, gcs_for(run) as gcs:
        await gcs.until(lambda: bool(gcs.of("HEARTBEAT")))
        assert (await run.control("deny-next 4")).startswith("ok")
        assert (await gcs.command(M.MAV_CMD_DO_SET_MODE, 1, 6)).result == 4
        assert (await gcs.command(M.MAV_CMD_DO_SET_MODE, 1, 6)).result == 0
        since = len(gcs.messages)
        await gcs.until(lambda: bool(gcs.of("HEARTBEAT", since)))
        assert gcs.of("HEARTBEAT", since)[-1].custom_mode == 393216
        before = gcs.of("ATTITUDE")[-1].time_boot_ms
        assert (await run.control("reboot")).startswith("ok")
        since = len(gcs.messages)
        await gcs.until(lambda: bool(gcs.of("HEARTBEAT", since)))
        assert gcs.of("HEARTBEAT", since)[0].custom_mode == 50593792  # AUTO.LOITER
        await gcs.until(lambda: bool(gcs.of("ATTITUDE", since)))
        assert gcs.of("ATTITUDE", since)[0].time_boot_ms < before
        status = json.loads((await run.control("status"))[3:])
        assert status["reboots"] == 1


async def test_control_socket_refuses_nonsense_and_keeps_working() -> None:
    """Unknown verbs, bad numbers and endless lines get errors; status still answers."""
    async with running() as run:
        for line in ("jump", "drop 7", "delay x y", "speedup 0", "param NOPE 1", ""):
            assert (await run.control(line)).startswith("error")
        host, port = run.fields["control"].rsplit(":", 1)
        reader, writer = await asyncio.open_connection(host, int(port))
        writer.write(b"x" * 1000)
        async with asyncio.timeout(WAIT_S):
            assert (await reader.readline()).startswith(b"error")
        writer.close()
        await writer.wait_closed()
        status = json.loads((await run.control("status"))[3:])
        assert status["mode"] == "AUTO.LOITER"
        assert (await run.control("param COM_OF_LOSS_T 2")).startswith("ok")
        assert run.peer.ap is not None
        assert run.peer.ap.param("COM_OF_LOSS_T") == 2.0


async def test_signing_rejects_unsigned_input_and_signs_output() -> None:
    """With a key: unsigned commands are ignored and counted; signed ones answered."""
    async with running(signing_key=KEY) as run:
        assert run.fields["signing"] == "on"
        async with gcs_for(run) as plain:
            plain.send(
                M.MAVLink_command_long_message(1, 1, 176, 0, 1, 4, 3, 0, 0, 0, 0)
            )
            await plain.until(lambda: bool(plain.of("HEARTBEAT")))
            # Every frame from the vehicle carries a signature...
            assert all(m._header.incompat_flags & 1 for m in plain.of("HEARTBEAT"))
            assert not plain.of("COMMAND_ACK")
        # ...and it ignored the unsigned command.
        assert run.peer.counters["rx_unsigned"] >= 1
        async with gcs_for(run, key=KEY) as signed:
            ack = await signed.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 3)
            assert ack.result == M.MAV_RESULT_ACCEPTED
            assert ack.get_signed()


async def test_arducopter_on_tcpin_boots_when_the_first_client_connects() -> None:
    """ArduPilot's serial0 waits for a TCP client before booting, as SITL does."""
    async with running(autopilot=Autopilot.ARDUPILOT, url="tcpin://127.0.0.1:0") as run:
        assert not booted(run)
        assert "waiting" in run.peer.status_line()
        reader, writer = await asyncio.open_connection("127.0.0.1", run.port)
        codec = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        try:
            hb = await heartbeat(reader, codec)
            assert hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA
            assert booted(run)
            assert run.peer.status()["uptime_s"] < 2.0
            # MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: the TCP link drops and listens again.
            writer.write(
                M.MAVLink_command_long_message(1, 1, 246, 0, 1, 0, 0, 0, 0, 0, 0).pack(
                    codec
                )
            )
            async with asyncio.timeout(WAIT_S):
                while await reader.read(4096):
                    pass
        finally:
            writer.close()
        # Like any client, reconnect until the rebooted vehicle listens again.
        async with asyncio.timeout(WAIT_S):
            while True:
                try:
                    reader, writer = await asyncio.open_connection(
                        "127.0.0.1", run.port
                    )
                    break
                except ConnectionRefusedError:
                    await asyncio.sleep(TICK_S)
            assert run.peer.counters["reboots"] == 1
            assert await heartbeat(reader, codec)  # booted again for this client
        writer.close()
        await writer.wait_closed()


def booted(run: Running) -> bool:
    """Return whether the peer's autopilot is running."""
    return run.peer.ap is not None


async def heartbeat(reader: asyncio.StreamReader, codec: Any) -> Any:
    """Read a TCP stream until a HEARTBEAT arrives; return it."""
    async with asyncio.timeout(WAIT_S):
        while True:
            for msg in codec.parse_buffer(await reader.read(4096)) or []:
                if msg.get_type() == "HEARTBEAT":
                    return msg


async def test_status_line_every_interval() -> None:
    """A status line comes out every status interval with mode, height and link."""
    async with running(status_interval_s=0.05) as run:
        await run.until(lambda: sum("AUTO.LOITER" in x for x in run.lines) >= 2)
        line = next(line for line in run.lines if "AUTO.LOITER" in line)
        for part in ("disarmed", "h=", "link="):
            assert part in line


def test_sim_clock_runs_faster_and_stays_continuous() -> None:
    """The simulated clock is speedup x wall time, continuous across a change."""
    wall = [100.0]
    clock = SimClock(lambda: wall[0], speedup=4.0)
    wall[0] = 101.0
    assert clock.now() == pytest.approx(4.0)
    clock.set_speedup(1.0)
    wall[0] = 102.0
    assert clock.now() == pytest.approx(5.0)


def test_options_are_validated() -> None:
    """Out-of-range speedups, keys and system ids are refused up front."""
    ep = parse_endpoint("udpin://127.0.0.1:0")
    for bad in (
        {"speedup": 0.0},
        {"speedup": 500.0},
        {"signing_key": b"x"},
        {"system_id": 0},
    ):
        with pytest.raises(ValueError, match=r"speedup|key|system_id"):
            SimOptions(Autopilot.PX4, ep, **bad)
    faults = Faults()
    faults.set_drop(0.5, "in")
    assert (faults.drop_in, faults.drop_out) == (0.5, 0.0)
