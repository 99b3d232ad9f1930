"""A daemon + simulator + watch rig on loopback, for fault tests and benches.

:class:`Rig` starts the built-in simulator (with its control socket, for
vehicle faults) and ``wristlinkd run`` as a child process, the way systemd
runs it: a ``NOTIFY_SOCKET`` in the rig's directory tells when it is READY
and which ports it bound, ``STATE_DIRECTORY`` is the rig's, and, with
``restart=True``, the rig restarts it as ``Restart=on-failure`` /
``RestartSec=1s`` / ``RestartPreventExitStatus=78`` would
(``systemd/wristlinkd.service``). The pilot's recogniser model is trained
here on the scripted person's generated gestures (nothing recorded).

What left the daemon is read back from its flight log:
:func:`read_setpoints` parses every ``.tlog`` in the state directory and
returns each SET_POSITION_TARGET_LOCAL_NED the daemon sent, stamped with the
wall time it was written (the tlog writer flushes at least once a second).

Used by ``tests/faults``, ``wristlinkd bench faults`` and ``bench soak``;
the lead's ``bench latency`` can reuse it as is::

    async with Rig(tmp_path, RigSettings(autopilot="px4")) as rig:
        async with rig.pilot() as pilot:
            await to_teleoperation(pilot, rig.status)
            ...
        setpoints = read_setpoints(rig.tlog_directory)
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import os
import re
import signal
import socket
import struct
import sys
import time
import urllib.request
from collections import deque
from collections.abc import Awaitable, Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from wristlinkd.config import parse_config
from wristlinkd.core.recogniser import Recogniser
from wristlinkd.core.runner import Runner, RunnerSettings
from wristlinkd.daemon.root import Bound, DaemonOptions, run_daemon
from wristlinkd.learning.forearm import Person
from wristlinkd.scenario.bugs import Bugs
from wristlinkd.scenario.motion import WatchMotion, personal_model
from wristlinkd.scenario.pilot import PilotError, ScriptedPilot
from wristlinkd.scenario.processes import (
    SimulatorProcess,
    start_simulator,
    terminate,
)

__all__ = [
    "RIG_TOKEN",
    "DaemonProcess",
    "InProcessDaemon",
    "Rig",
    "RigError",
    "RigSettings",
    "SentSetpoint",
    "fly_with_a_bug",
    "free_port",
    "percentile",
    "read_setpoints",
    "render_toml",
    "to_hovering",
    "to_teleoperation",
]

log = logging.getLogger(__name__)

RIG_TOKEN = "rig-pairing-token-0123456789"
_READY = re.compile(r"ws=(\w+) udp=(\w+) http=(\w+) status=(\w+)")
#: systemd's RestartPreventExitStatus=78 (bad configuration: never restart).
_NO_RESTART = 78
_LOG_LINES = 4000

StatusFn = Callable[[], Awaitable[dict[str, Any]]]
RunnerFactory = Callable[[RunnerSettings, Recogniser], Runner]


class RigError(RuntimeError):
    """The rig could not start or the daemon did not answer (log attached)."""


def free_port(kind: int = socket.SOCK_STREAM, host: str = "127.0.0.1") -> int:
    """Return a port that was free a moment ago (for configs that need fixed ports)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind((host, 0))
        port: int = s.getsockname()[1]
        return port


def _toml_value(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"no TOML form for {value!r}")


def render_toml(sections: Mapping[str, Mapping[str, object]]) -> str:
    """Return ``{"table": {"key": value}}`` as TOML (tables in the given order)."""
    out: list[str] = []
    for table, keys in sections.items():
        out.append(f"[{table}]")
        out += [f"{k} = {_toml_value(v)}" for k, v in keys.items()]
        out.append("")
    return "\n".join(out)


# -- the daemon as a child process ---------------------------------------------


class _Notify(asyncio.DatagramProtocol):
    def __init__(self, on_message: Callable[[str], None]) -> None:
        self._on_message = on_message

    def datagram_received(self, data: bytes, addr: object) -> None:
        self._on_message(data.decode(errors="replace"))


class _Daemon:
    """What both kinds of daemon share: the ports it bound and its HTTP status."""

    ports: dict[str, int]
    log: deque[str]
    error_lines: list[str]

    def url(self, transport: str) -> str:
        """Return the watch URL for ``ws``, ``udp`` or ``http``."""
        port = self.ports[transport]
        if transport == "ws":
            return f"ws://127.0.0.1:{port}/v1/watch"
        if transport == "udp":
            return f"udp://127.0.0.1:{port}"
        return f"http://127.0.0.1:{port}/v1/watch"

    def tail(self, n: int = 40) -> str:
        """Return the last lines of the daemon's log."""
        return "\n".join(list(self.log)[-n:]) or "(no output)"

    def _get(self, path: str) -> bytes:
        url = f"http://127.0.0.1:{self.ports['status']}{path}"
        with urllib.request.urlopen(url, timeout=10) as response:
            data: bytes = response.read()
        return data

    async def status(self) -> dict[str, Any]:
        """Return ``GET /status``."""
        data: dict[str, Any] = json.loads(await asyncio.to_thread(self._get, "/status"))
        return data

    async def metrics(self) -> str:
        """Return ``GET /metrics`` (Prometheus text)."""
        return (await asyncio.to_thread(self._get, "/metrics")).decode()


@dataclass
class DaemonProcess(_Daemon):
    """``wristlinkd run --config PATH`` as a child, supervised like systemd.

    Attributes:
        config_path: the configuration file.
        state_directory: ``$STATE_DIRECTORY`` (flight logs go to ``tlogs/``).
        restart: restart on failure after ``restart_s`` (never after exit 78).
        restart_s: systemd's ``RestartSec``.
        ports: the ports of the latest READY (``ws``, ``udp``, ``http``, ``status``).
        exits: every exit code so far (negative: killed by that signal).
        readies: wall times of every READY=1 (one per start).
        log: the newest lines the daemon wrote (stderr).
        error_lines: every ERROR line (a bug in wristlinkd, STYLE section 6).
    """

    config_path: Path
    state_directory: Path
    restart: bool = False
    restart_s: float = 1.0
    env: Mapping[str, str] = field(default_factory=dict)
    ports: dict[str, int] = field(default_factory=dict)
    exits: list[int] = field(default_factory=list)
    readies: list[float] = field(default_factory=list)
    starts: list[float] = field(default_factory=list)
    notifications: deque[str] = field(default_factory=lambda: deque(maxlen=500))
    log: deque[str] = field(default_factory=lambda: deque(maxlen=_LOG_LINES))
    error_lines: list[str] = field(default_factory=list)
    process: asyncio.subprocess.Process | None = None
    _notify: asyncio.DatagramTransport | None = None
    _ready: asyncio.Event = field(default_factory=asyncio.Event)
    _supervisor: asyncio.Task[None] | None = None
    _stopping: asyncio.Event = field(default_factory=asyncio.Event)

    @property
    def pid(self) -> int | None:
        """Return the running child's pid."""
        p = self.process
        return p.pid if p is not None and p.returncode is None else None

    @property
    def running(self) -> bool:
        """Return whether a child is running now."""
        return self.pid is not None

    async def start(self, timeout_s: float = 60.0) -> None:
        """Start the child and wait for READY=1.

        Raises:
            RigError: it exited, or was not ready within ``timeout_s``.
        """
        loop = asyncio.get_running_loop()
        path = self.state_directory / "notify.sock"
        path.parent.mkdir(parents=True, exist_ok=True)
        with contextlib.suppress(FileNotFoundError):
            path.unlink()
        self._notify, _ = await loop.create_datagram_endpoint(
            lambda: _Notify(self._notified),
            local_addr=str(path),
            family=socket.AF_UNIX,
        )
        await self._spawn()
        self._supervisor = asyncio.create_task(self._supervise())
        await self.wait_ready(1, timeout_s)

    async def wait_ready(self, count: int, timeout_s: float = 60.0) -> float:
        """Wait until READY=1 has come ``count`` times; return when the last came.

        Raises:
            RigError: not in time (the log's tail attached).
        """
        try:
            async with asyncio.timeout(timeout_s):
                while len(self.readies) < count:
                    if self._supervisor is not None and self._supervisor.done():
                        raise RigError(f"the daemon exited {self.exits}")
                    self._ready.clear()
                    await self._ready.wait()
        except (TimeoutError, RigError) as e:
            raise RigError(f"daemon not ready ({e!r}):\n{self.tail()}") from None
        return self.readies[count - 1]

    async def _spawn(self) -> None:
        environ = {
            "PATH": os.environ.get("PATH", "/usr/bin:/bin"),
            "NOTIFY_SOCKET": str(self.state_directory / "notify.sock"),
            "STATE_DIRECTORY": str(self.state_directory),
            "PYTHONUNBUFFERED": "1",
            **self.env,
        }
        self.starts.append(time.time())
        self.process = await asyncio.create_subprocess_exec(
            sys.executable,
            "-m",
            "wristlinkd",
            "run",
            "--config",
            str(self.config_path),
            stdin=asyncio.subprocess.DEVNULL,
            stdout=asyncio.subprocess.DEVNULL,
            stderr=asyncio.subprocess.PIPE,
            env=environ,
        )

    async def _pump(self, process: asyncio.subprocess.Process) -> None:
        assert process.stderr is not None
        async for raw in process.stderr:
            line = raw.decode(errors="replace").rstrip("\n")
            self.log.append(line)
            if " ERROR " in line or line.startswith("Traceback"):
                self.error_lines.append(line)

    async def _supervise(self) -> None:
        while True:
            process = self.process
            assert process is not None
            await self._pump(process)
            code = await process.wait()
            self.exits.append(code)
            self._ready.set()
            if self._stopping.is_set() or not self.restart or code in (0, _NO_RESTART):
                return
            await asyncio.sleep(self.restart_s)
            if self._stopping.is_set():
                return
            await self._spawn()

    def _notified(self, message: str) -> None:
        self.notifications.append(message)
        if "READY=1" not in message.split("\n"):
            return
        match = _READY.search(message)
        if match is not None:
            for key, value in zip(
                ("ws", "udp", "http", "status"), match.groups(), strict=True
            ):
                if value.isdigit():
                    self.ports[key] = int(value)
        self.readies.append(time.time())
        self._ready.set()

    def send_signal(self, sig: signal.Signals) -> None:
        """Signal the running child (SIGKILL: a crash; SIGTERM: a stop)."""
        if self.process is not None and self.process.returncode is None:
            self.process.send_signal(sig)

    async def wait_exit(self, count: int, timeout_s: float = 30.0) -> int:
        """Wait until the child has exited ``count`` times; return the last code."""
        async with asyncio.timeout(timeout_s):
            while len(self.exits) < count:
                self._ready.clear()
                await self._ready.wait()
        return self.exits[count - 1]

    async def stop(self, timeout_s: float = 20.0) -> int | None:
        """SIGTERM (no restart), wait; SIGKILL on overrun. Return the exit code."""
        self._stopping.set()
        process = self.process
        if process is not None:
            await terminate(process, None, timeout_s)
        if self._supervisor is not None:
            with contextlib.suppress(Exception):
                await asyncio.wait_for(self._supervisor, timeout_s)
        if self._notify is not None:
            self._notify.close()
        return None if process is None else process.returncode

    def rss_kb(self) -> int | None:
        """Return the child's resident set size in KiB (Linux ``/proc``)."""
        pid = self.pid
        if pid is None:
            return None
        try:
            for line in Path(f"/proc/{pid}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
        except OSError:
            return None
        return None


class _Capture(logging.Handler):
    def __init__(self, daemon: InProcessDaemon) -> None:
        super().__init__(logging.INFO)
        self._daemon = daemon
        self.setFormatter(
            logging.Formatter("%(asctime)s %(levelname)-7s %(name)s: %(message)s")
        )

    def emit(self, record: logging.LogRecord) -> None:
        line = self.format(record)
        self._daemon.log.append(line)
        if record.levelno >= logging.ERROR:
            self._daemon.error_lines.append(line)


class InProcessDaemon(_Daemon):
    """:func:`~wristlinkd.daemon.root.run_daemon` in this event loop.

    For the one fault a child process cannot take: a bug injected into the
    control tick through ``DaemonOptions.runner_factory``. Everything else
    (sockets, the vehicle link, the flight log) is as in ``wristlinkd run``.
    """

    def __init__(
        self,
        config_text: str,
        state_directory: Path,
        runner_factory: RunnerFactory,
    ) -> None:
        self.config_text = config_text
        self.state_directory = state_directory
        self.runner_factory = runner_factory
        self.ports: dict[str, int] = {}
        self.log: deque[str] = deque(maxlen=_LOG_LINES)
        self.error_lines: list[str] = []
        self.exit_code: int | None = None
        self._stop = asyncio.Event()
        self._task: asyncio.Task[int] | None = None
        self._handler = _Capture(self)
        self._level = logging.NOTSET

    async def start(self, timeout_s: float = 60.0) -> None:
        """Run the daemon until READY.

        Raises:
            RigError: it returned before READY, or not in time.
        """
        logger = logging.getLogger("wristlinkd")
        self._level = logger.level
        logger.setLevel(logging.INFO)
        logger.addHandler(self._handler)
        ready: asyncio.Future[Bound] = asyncio.get_running_loop().create_future()
        options = DaemonOptions(
            environ={"STATE_DIRECTORY": str(self.state_directory)},
            on_ready=ready.set_result,
            stop=self._stop,
            install_signal_handlers=False,
            runner_factory=self.runner_factory,
        )
        self._task = asyncio.create_task(
            run_daemon(parse_config(self.config_text), options)
        )
        waiting: set[asyncio.Future[Any]] = {ready, self._task}
        done, _ = await asyncio.wait(
            waiting, timeout=timeout_s, return_when=asyncio.FIRST_COMPLETED
        )
        if ready not in done:
            await self.stop()
            raise RigError(f"daemon not ready (exit {self.exit_code}):\n{self.tail()}")
        b = ready.result()
        for key, port in (
            ("ws", b.websocket_port),
            ("udp", b.udp_port),
            ("http", b.http_port),
            ("status", b.status_port),
        ):
            if port is not None:
                self.ports[key] = port

    @property
    def running(self) -> bool:
        """Return whether the daemon is still running."""
        return self._task is not None and not self._task.done()

    async def stop(self, timeout_s: float = 20.0) -> int | None:
        """Stop as SIGTERM would; return the exit code."""
        self._stop.set()
        if self._task is not None:
            try:
                self.exit_code = await asyncio.wait_for(self._task, timeout_s)
            except TimeoutError:
                self._task.cancel()
        logger = logging.getLogger("wristlinkd")
        logger.removeHandler(self._handler)
        logger.setLevel(self._level)
        return self.exit_code


# -- the flight log ------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class SentSetpoint:
    """One SET_POSITION_TARGET_LOCAL_NED the daemon sent (body frame, NED).

    Attributes:
        wall_s: when it was written to the flight log (Unix seconds).
        vx_m_s, vy_m_s, vz_m_s: forward, right, down.
        yaw_rate_rad_s: clockwise positive.
    """

    wall_s: float
    vx_m_s: float
    vy_m_s: float
    vz_m_s: float
    yaw_rate_rad_s: float

    @property
    def is_zero(self) -> bool:
        """Return whether it commands no motion at all."""
        return (
            self.vx_m_s == 0.0
            and self.vy_m_s == 0.0
            and self.vz_m_s == 0.0
            and self.yaw_rate_rad_s == 0.0
        )


_STAMP = struct.Struct(">Q")
_SET_POSITION_TARGET_LOCAL_NED = 84


def _frame_length(data: bytes, at: int) -> int | None:
    """Return the length of the MAVLink frame at ``at`` (None: not one, or cut)."""
    if at >= len(data):
        return None
    if data[at] == 0xFD and at + 3 <= len(data):
        signed = data[at + 2] & 0x01
        return 12 + data[at + 1] + (13 if signed else 0)
    if data[at] == 0xFE and at + 2 <= len(data):
        return 8 + data[at + 1]
    return None


def read_setpoints(directory: Path) -> list[SentSetpoint]:
    """Return every setpoint in the ``.tlog`` files of ``directory``, oldest first.

    A file cut short (the daemon was killed) ends at its last whole record.
    """
    codec = mavlink.MAVLink(None)
    codec.robust_parsing = True
    out: list[SentSetpoint] = []
    for path in sorted(directory.glob("*.tlog")):
        data = path.read_bytes()
        at = 0
        while at + _STAMP.size < len(data):
            (stamp_us,) = _STAMP.unpack_from(data, at)
            n = _frame_length(data, at + _STAMP.size)
            if n is None or at + _STAMP.size + n > len(data):
                break
            frame = data[at + _STAMP.size : at + _STAMP.size + n]
            at += _STAMP.size + n
            msgid = (
                frame[7] | frame[8] << 8 | frame[9] << 16 if frame[0] == 0xFD else -1
            )
            if msgid != _SET_POSITION_TARGET_LOCAL_NED:
                continue
            try:
                msg = codec.decode(bytearray(frame))
            except Exception:  # a damaged record: skip it, keep reading
                continue
            out.append(
                SentSetpoint(
                    stamp_us / 1e6, msg.vx, msg.vy, msg.vz, float(msg.yaw_rate)
                )
            )
    out.sort(key=lambda s: s.wall_s)
    return out


# -- the rig ---------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class RigSettings:
    """What the rig runs.

    Attributes:
        autopilot: ``"ardupilot"`` or ``"px4"``.
        speedup: the simulator's clock rate (faults stay in wall seconds).
        seed: the simulator's and the pilot's randomness.
        sections: configuration overrides, ``{"safety": {"land_after_s": 5}}``.
        fixed_ports: bind fixed ports (a restarted daemon keeps its URLs).
        restart: restart the daemon on failure, as systemd would.
        runner_factory: run the daemon in this process with this runner
            (a bug injected into the control tick); ``None``: a child process.
        ready_delay_s: simulated seconds until the vehicle is ready to arm.
        sim_args: more ``wristlinkd sim`` options.
    """

    autopilot: str = "ardupilot"
    speedup: float = 2.0
    seed: int = 7
    sections: Mapping[str, Mapping[str, object]] = field(default_factory=dict)
    fixed_ports: bool = False
    restart: bool = False
    ready_delay_s: float = 1.0
    sim_args: tuple[str, ...] = ()
    runner_factory: RunnerFactory | None = None


class Rig:
    """Simulator + daemon (+ the pilot's model) in ``directory``; see the module."""

    def __init__(self, directory: Path, settings: RigSettings | None = None) -> None:
        self.directory = directory
        self.settings = settings or RigSettings()
        self.person = Person()
        self.sim: SimulatorProcess | None = None
        self.sim_control_address: tuple[str, int] | None = None
        self.daemon: DaemonProcess | InProcessDaemon | None = None
        self.model_path = directory / "pilot.wlm"

    @property
    def tlog_directory(self) -> Path:
        """Return where the daemon writes its flight logs."""
        return self.directory / "state" / "tlogs"

    def config(self) -> str:
        """Return the daemon's configuration text."""
        assert self.sim is not None
        s = self.settings
        ports = (
            {
                "ws": free_port(),
                "udp": free_port(socket.SOCK_DGRAM),
                "http": free_port(),
                "status": free_port(),
            }
            if s.fixed_ports
            else {"ws": 0, "udp": 0, "http": 0, "status": 0}
        )
        base: dict[str, dict[str, object]] = {
            "watch": {
                "websocket": f"127.0.0.1:{ports['ws']}",
                "udp": f"127.0.0.1:{ports['udp']}",
                "http": f"127.0.0.1:{ports['http']}",
                "token": RIG_TOKEN,
            },
            "vehicle": {
                "autopilot": s.autopilot,
                "url": self.sim.client_url,
                "connect_timeout_s": 30.0,
            },
            "status": {"listen": f"127.0.0.1:{ports['status']}"},
            "recognition": {"method": "correlation", "model": str(self.model_path)},
        }
        for table, keys in s.sections.items():
            base.setdefault(table, {}).update(keys)
        return render_toml(base)

    async def __aenter__(self) -> Rig:
        s = self.settings
        self.directory.mkdir(parents=True, exist_ok=True)
        model = await asyncio.to_thread(personal_model, self.person)
        self.model_path.write_bytes(model)
        self.sim = await start_simulator(
            s.autopilot,
            speedup=s.speedup,
            ready_delay_s=s.ready_delay_s,
            extra_args=["--control", "127.0.0.1:0", "--seed", str(s.seed), *s.sim_args],
        )
        for line in self.sim.lines:
            found = re.search(r"control=(\S+):(\d+)", line)
            if found:
                self.sim_control_address = (found.group(1).strip("[]"), int(found[2]))
        config = self.directory / "wristlinkd.toml"
        config.write_text(self.config())
        if s.runner_factory is not None:
            self.daemon = InProcessDaemon(
                config.read_text(), self.directory / "state", s.runner_factory
            )
        else:
            self.daemon = DaemonProcess(
                config, self.directory / "state", restart=s.restart
            )
        try:
            await self.daemon.start()
        except BaseException:
            await self._close()
            raise
        return self

    async def __aexit__(
        self,
        kind: type[BaseException] | None,
        value: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self._close()

    async def _close(self) -> None:
        if self.daemon is not None:
            await self.daemon.stop()
            # For the post-mortem: the newest lines the daemon wrote.
            (self.directory / "daemon.log").write_text(self.daemon.tail(_LOG_LINES))
        if self.sim is not None:
            await self.sim.stop()
            (self.directory / "sim.log").write_text("\n".join(self.sim.lines))

    # -- the parts -----------------------------------------------------------------

    @property
    def d(self) -> DaemonProcess | InProcessDaemon:
        """Return the daemon (after ``__aenter__``)."""
        assert self.daemon is not None, "use the rig as an async context manager"
        return self.daemon

    @property
    def process(self) -> DaemonProcess:
        """Return the daemon's child process (not for an in-process rig)."""
        assert isinstance(self.daemon, DaemonProcess), "the daemon is in-process"
        return self.daemon

    async def status(self) -> dict[str, Any]:
        """Return the daemon's ``/status``."""
        return await self.d.status()

    async def sim_control(self, command: str) -> str:
        """Send one simulator control command; return the reply after ``ok``.

        Raises:
            RigError: no control socket, or the simulator said ``error``.
        """
        if self.sim_control_address is None:
            raise RigError("the simulator has no control socket")
        reader, writer = await asyncio.open_connection(*self.sim_control_address)
        try:
            writer.write(command.encode() + b"\n")
            await writer.drain()
            reply = (await asyncio.wait_for(reader.readline(), 10)).decode().strip()
        finally:
            writer.close()
            with contextlib.suppress(ConnectionError):
                await writer.wait_closed()
        if not reply.startswith("ok"):
            raise RigError(f"simulator {command!r}: {reply or 'no reply'}")
        return reply[2:].strip()

    async def sim_status(self) -> dict[str, Any]:
        """Return the simulator's own view of the vehicle (ground truth)."""
        data: dict[str, Any] = json.loads(await self.sim_control("status"))
        return data

    def motion(self, seed: int | None = None, rate_hz: float = 50.0) -> WatchMotion:
        """Return the pilot's motion source (the rig's person)."""
        rng = np.random.default_rng(self.settings.seed if seed is None else seed)
        return WatchMotion(rng, self.person, rate_hz)

    def pilot(
        self,
        url: str | None = None,
        *,
        motion: WatchMotion | None = None,
        watch_id: str = "pilot",
        on_send: Callable[[int, Any], None] | None = None,
        keep_sent: int | None = None,
    ) -> ScriptedPilot:
        """Return a scripted pilot on ``url`` (default: the daemon's WebSocket)."""
        return ScriptedPilot(
            url or self.d.url("ws"),
            RIG_TOKEN,
            motion or self.motion(),
            watch_id=watch_id,
            on_send=on_send,
            keep_sent=keep_sent,
        )


async def to_teleoperation(
    pilot: ScriptedPilot, status: StatusFn, *, timeout_s: float = 90.0
) -> None:
    """Bring the vehicle to Teleoperated from wherever it is, with gestures.

    Autonomous: wait for the vehicle to be ready, Up, wait for the hover;
    Hovering: Circle; anything else (a take-off, a landing, a lost link):
    wait. The daemon's status is read again after every attempt, since the
    vehicle may change its mind meanwhile (a failsafe landing). Keeps
    streaming still samples all the while.

    Raises:
        PilotError: not Teleoperated within ``timeout_s``.
    """
    deadline = pilot.clock() + timeout_s
    why = ""
    while pilot.clock() < deadline:
        s = await status()
        state, phase, vehicle = s["state"], s["phase"], s["vehicle"]
        if state == "teleoperated":
            return
        try:
            if state == "autonomous" and phase == "idle" and vehicle.get("ready"):
                await pilot.command(
                    "up", lambda p: p.state == "hovering", "Up -> take off", attempts=2
                )
                await pilot.until(
                    lambda p: p.phase != "taking_off", 60.0, "the take-off to end"
                )
            elif state == "hovering" and phase == "idle" and vehicle.get("link_ok"):
                await pilot.command(
                    "circle_cw",
                    lambda p: p.state == "teleoperated",
                    "Circle -> teleoperation",
                    attempts=2,
                )
            else:
                why = f"{state} ({phase}), vehicle ready={vehicle.get('ready')}"
                await pilot.still(0.2)
        except PilotError as e:
            why = str(e)
    said = [m.message for m in pilot.states()[-4:]]
    raise PilotError(f"not teleoperated after {timeout_s:g} s: {why}; told {said}")


async def to_hovering(
    pilot: ScriptedPilot, status: StatusFn, *, timeout_s: float = 90.0
) -> None:
    """Bring the vehicle to Hovering (idle) with gestures, from wherever it is.

    Raises:
        PilotError: not Hovering within ``timeout_s``.
    """
    deadline = pilot.clock() + timeout_s
    why = ""
    while pilot.clock() < deadline:
        s = await status()
        if s["state"] == "hovering" and s["phase"] == "idle":
            return
        try:
            if s["state"] == "teleoperated":
                await pilot.command(
                    "circle_ccw",
                    lambda p: p.state == "hovering",
                    "Circle -> hover",
                    attempts=2,
                )
            else:
                await to_teleoperation(pilot, status, timeout_s=timeout_s)
        except PilotError as e:
            why = str(e)
    raise PilotError(f"not hovering after {timeout_s:g} s: {why}")


async def fly_with_a_bug(rig: Rig, pilot: ScriptedPilot, bug: str) -> float:
    """Teleoperate tilted forward; turn ``Bugs.<bug>`` on for 2 s, then level off.

    Returns:
        The wall time the bug went live (flight-log rows after it are the
        ones the bug could have touched).
    """
    await to_teleoperation(pilot, rig.status)
    await pilot.tilt(roll_rad=0.35, ramp_s=0.5, hold_s=0.5, back=False)
    started = time.time()
    setattr(Bugs, bug, True)
    try:
        await pilot.send(pilot.motion.hold(2.0, roll_rad=0.35))
    finally:
        setattr(Bugs, bug, False)
    await pilot.send(pilot.motion.untilt(roll_rad=0.35, ramp_s=0.5))
    await pilot.still(1.2)  # the flight log flushes once a second
    return started


def percentile(values: list[float], q: float) -> float:
    """Return the ``q``-th percentile (0..100, linear interpolation); NaN if empty."""
    if not values:
        return math.nan
    return float(np.percentile(np.asarray(values, dtype=np.float64), q))
