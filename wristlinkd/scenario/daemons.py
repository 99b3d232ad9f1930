"""The daemon under test: ``wristlinkd run`` as a child, or in this event loop.

:class:`SupervisedDaemon` runs ``wristlinkd run`` as a child process, the way
systemd runs it: a ``NOTIFY_SOCKET`` in its state directory tells when it is
READY and which ports it bound, ``STATE_DIRECTORY`` is its own, and, with
``restart=True``, it is restarted as ``Restart=on-failure`` /
``RestartSec=1s`` / ``RestartPreventExitStatus=78`` would
(``systemd/wristlinkd.service``). :class:`InProcessDaemon` runs
:func:`~wristlinkd.daemon.root.run_daemon` here, for the one fault a child
cannot take: a bug injected into the control tick
(:mod:`wristlinkd.scenario.bugs`). Both answer the same questions: the URLs
of the ports bound, ``/status``, ``/metrics``, the log's tail and its ERROR
lines. :class:`~wristlinkd.scenario.rig.Rig` starts one of them.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import os
import re
import signal
import socket
import sys
import time
import urllib.request
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from wristlinkd.config import parse_config
from wristlinkd.core.recogniser import Recogniser
from wristlinkd.core.runner import Runner, RunnerSettings
from wristlinkd.daemon.root import Bound, DaemonOptions, run_daemon
from wristlinkd.scenario.processes import terminate

__all__ = [
    "InProcessDaemon",
    "RigError",
    "RunnerFactory",
    "SupervisedDaemon",
]

_READY = re.compile(r"ws=(\w+) udp=(\w+) http=(\w+) status=(\w+)")
#: systemd's RestartPreventExitStatus=78 (bad configuration: never restart).
_NO_RESTART = 78
_LOG_LINES = 4000

#: What ``DaemonOptions.runner_factory`` takes.
RunnerFactory = Callable[[RunnerSettings, Recogniser], Runner]


class RigError(RuntimeError):
    """The rig could not start or the daemon did not answer (log attached)."""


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
class SupervisedDaemon(_Daemon):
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
