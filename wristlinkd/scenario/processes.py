"""Start the simulator and the daemon as child processes (demo and benches)."""

from __future__ import annotations

import asyncio
import contextlib
import os
import re
import signal
import socket
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

__all__ = [
    "DaemonProcess",
    "SimulatorProcess",
    "client_url_for",
    "default_endpoint",
    "simulator_argv",
    "start_daemon",
    "start_simulator",
]

_READY = re.compile(r"wristlinkd sim ready: .*?mavlink=(\S+)")
_CLIENT = {"tcpin": "tcpout", "udpin": "udpout", "udpout": "udpin", "tcpout": "tcpin"}


def client_url_for(sim_url: str) -> str:
    """Return the endpoint a client uses to talk to a simulator at ``sim_url``.

    ``tcpin://H:P`` -> ``tcpout://H:P``, ``udpin`` -> ``udpout`` and back.

    Raises:
        ValueError: not a network MAVLink URL.
    """
    scheme, sep, rest = sim_url.partition("://")
    if not sep or scheme not in _CLIENT:
        raise ValueError(f"not a network MAVLink URL: {sim_url!r}")
    return f"{_CLIENT[scheme]}://{rest}"


def default_endpoint(autopilot: str) -> str:
    """Return the simulator's endpoint on a free loopback port.

    ``tcpin`` for ArduPilot (it boots when the client connects, as SITL
    does), ``udpin`` for PX4 (it answers whoever sends first).
    """
    scheme = "tcpin" if autopilot == "ardupilot" else "udpin"
    return f"{scheme}://127.0.0.1:0"


def simulator_argv(
    autopilot: str,
    *,
    mavlink: str | None = None,
    speedup: float = 1.0,
    ready_delay_s: float = 3.0,
    boot_delay_s: float | None = 0.3,
    extra_args: Sequence[str] = (),
) -> list[str]:
    """Return the ``wristlinkd sim`` command line.

    Args:
        mavlink: the simulator's endpoint (default: :func:`default_endpoint`).
        boot_delay_s: simulated seconds before the first heartbeat (``None``:
            the firmware's own).
    """
    argv = [
        sys.executable,
        "-m",
        "wristlinkd",
        "sim",
        "--autopilot",
        autopilot,
        "--mavlink",
        mavlink or default_endpoint(autopilot),
        "--speedup",
        f"{speedup:g}",
        "--ready-delay",
        f"{ready_delay_s:g}",
    ]
    if boot_delay_s is not None:
        argv += ["--boot-delay", f"{boot_delay_s:g}"]
    return [*argv, *extra_args]


async def terminate(
    process: asyncio.subprocess.Process,
    reader: asyncio.Task[None] | None,
    timeout_s: float,
) -> None:
    """SIGTERM, wait ``timeout_s``, SIGKILL on overrun; reap; stop ``reader``."""
    if process.returncode is None:
        process.send_signal(signal.SIGTERM)
        try:
            await asyncio.wait_for(process.wait(), timeout_s)
        except TimeoutError:
            process.kill()
            await process.wait()
    if reader is not None:
        reader.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await reader


@dataclass
class SimulatorProcess:
    """A running ``wristlinkd sim``.

    Attributes:
        process: the child.
        mavlink_url: where the simulator listens / sends (ports resolved).
        client_url: the URL the daemon should use to reach it.
        lines: everything it printed so far.
    """

    process: asyncio.subprocess.Process
    mavlink_url: str
    client_url: str
    lines: list[str] = field(default_factory=list)
    _reader: asyncio.Task[None] | None = None

    async def _pump(self) -> None:
        assert self.process.stdout is not None
        async for raw in self.process.stdout:
            self.lines.append(raw.decode(errors="replace").rstrip())
            del self.lines[:-200]

    async def stop(self, timeout_s: float = 10.0) -> int:
        """SIGTERM, wait, SIGKILL on overrun; always reaps the child."""
        await terminate(self.process, self._reader, timeout_s)
        return int(self.process.returncode or 0)


async def start_simulator(
    autopilot: str,
    *,
    speedup: float = 1.0,
    ready_delay_s: float = 3.0,
    extra_args: Sequence[str] = (),
    timeout_s: float = 30.0,
) -> SimulatorProcess:
    """Start the simulator on a free loopback port; return once it listens.

    Raises:
        RuntimeError: it exited or printed no ``ready:`` line in time.
    """
    argv = simulator_argv(
        autopilot,
        speedup=speedup,
        ready_delay_s=ready_delay_s,
        extra_args=["--status-interval", "0", *extra_args],
    )
    process = await asyncio.create_subprocess_exec(
        *argv,
        stdin=asyncio.subprocess.DEVNULL,
        stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.STDOUT,
    )
    assert process.stdout is not None
    seen: list[str] = []
    try:
        async with asyncio.timeout(timeout_s):
            while True:
                raw = await process.stdout.readline()
                if not raw:
                    raise RuntimeError("the simulator exited:\n" + "\n".join(seen))
                line = raw.decode(errors="replace").rstrip()
                seen.append(line)
                match = _READY.search(line)
                if match:
                    break
    except BaseException:
        if process.returncode is None:
            process.kill()
        await process.wait()
        raise
    url = match.group(1)
    sim = SimulatorProcess(process, url, client_url_for(url), seen)
    sim._reader = asyncio.create_task(sim._pump())
    return sim


@dataclass
class DaemonProcess:
    """A running ``wristlinkd run`` child, with its notify socket.

    Attributes:
        process: the child.
        ports: what it bound (``ws``, ``udp``, ``http``, ``status``).
        notifications: every sd_notify datagram so far.
    """

    process: asyncio.subprocess.Process
    sock: socket.socket
    ports: dict[str, int] = field(default_factory=dict)
    notifications: list[str] = field(default_factory=list)
    _reader: asyncio.Task[None] | None = None

    @property
    def pid(self) -> int:
        """Return the child's process id."""
        return int(self.process.pid)

    async def get(self, path: str) -> bytes:
        """Return the body of ``GET path`` on the status listener."""
        reader, writer = await asyncio.open_connection(
            "127.0.0.1", self.ports["status"]
        )
        writer.write(
            f"GET {path} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n".encode()
        )
        raw = await reader.read()
        writer.close()
        await writer.wait_closed()
        return raw.partition(b"\r\n\r\n")[2]

    async def _pump(self) -> None:
        loop = asyncio.get_running_loop()
        while True:
            data = await loop.sock_recv(self.sock, 4096)
            self.notifications.append(data.decode(errors="replace"))

    async def stop(self, timeout_s: float = 15.0) -> int:
        """SIGTERM, wait, SIGKILL on overrun; always reaps the child."""
        await terminate(self.process, self._reader, timeout_s)
        self.sock.close()
        return int(self.process.returncode or 0)


async def start_daemon(
    config_text: str,
    workdir: Path,
    *,
    env: dict[str, str] | None = None,
    timeout_s: float = 60.0,
) -> DaemonProcess:
    """Run ``wristlinkd run`` on ``config_text``; return once READY=1 arrived.

    Raises:
        RuntimeError: it exited or did not get ready in time.
    """
    config, notify, log = await asyncio.to_thread(_prepare, workdir, config_text)
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(notify))
    sock.setblocking(False)
    environ = {
        "PATH": os.environ.get("PATH", "/usr/bin:/bin"),
        "NOTIFY_SOCKET": str(notify),
        "STATE_DIRECTORY": str(workdir / "state"),
        **(env or {}),
    }
    process = await asyncio.create_subprocess_exec(
        sys.executable,
        "-m",
        "wristlinkd",
        "run",
        "--config",
        str(config),
        stdin=asyncio.subprocess.DEVNULL,
        stdout=asyncio.subprocess.DEVNULL,
        stderr=log,
        env=environ,
    )
    log.close()  # the child has its own copy of the descriptor
    d = DaemonProcess(process, sock)
    d._reader = asyncio.create_task(d._pump())
    try:
        async with asyncio.timeout(timeout_s):
            while not any("READY=1" in n for n in d.notifications):
                if process.returncode is not None:
                    raise RuntimeError(
                        f"the daemon exited {process.returncode}; see "
                        f"{workdir / 'daemon.log'}"
                    )
                await asyncio.sleep(0.05)
    except BaseException:
        await d.stop()
        raise
    ready = next(n for n in d.notifications if "READY=1" in n)
    for key, value in _PORTS.findall(ready):
        if value.isdigit():
            d.ports[key] = int(value)
    return d


_PORTS = re.compile(r"\b(ws|udp|http|status)=(\w+)")


def _prepare(workdir: Path, config_text: str) -> tuple[Path, Path, IO[str]]:
    """Write the config, clear the notify socket path, open the log."""
    workdir.mkdir(parents=True, exist_ok=True)
    config = workdir / "wristlinkd.toml"
    config.write_text(config_text)
    notify = workdir / "notify.sock"
    notify.unlink(missing_ok=True)
    return config, notify, (workdir / "daemon.log").open("w")
