"""Run ``wristlinkd run`` as a subprocess in tests, the way systemd does.

The test binds a datagram socket in ``tmp_path`` and passes it as
``NOTIFY_SOCKET``: :func:`start_daemon` returns once READY=1 arrives (so
every listener is bound and the vehicle answered), and the READY status line
gives the ports actually bound (the config asks for port 0)::

    with start_sim("ardupilot") as sim, start_daemon(tmp_path, vehicle=sim) as d:
        d.ws_url          # ws://127.0.0.1:PORT/v1/watch
        d.status()        # GET /status as a dict
        d.notifications   # every sd_notify datagram so far
        d.stop()          # SIGTERM, wait, return the exit code

Leaving the ``with`` block stops the daemon (SIGTERM, then SIGKILL after the
timeout) and always reaps it.
"""

from __future__ import annotations

import json
import re
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

from tests.conftest import TICK_S, WAIT_S

__all__ = ["TOKEN", "DaemonError", "DaemonProcess", "daemon_config", "start_daemon"]

TOKEN = "test-token-0123456789"
_READY = re.compile(r"ws=(\w+) udp=(\w+) http=(\w+) status=(\w+)")


class DaemonError(RuntimeError):
    """The daemon did not become ready (its log is in the message)."""


def daemon_config(
    vehicle_url: str,
    autopilot: str,
    model: Path | None,
    extra: str = "",
    vehicle_extra: str = "",
    method: str = "correlation",
    watch_extra: str = "",
) -> str:
    """Return a test configuration: every listener on a free loopback port.

    ``vehicle_extra`` goes into the ``[vehicle]`` table, ``watch_extra`` into
    ``[watch]``; ``extra`` is appended (other tables).
    """
    model_line = f'method = "{method}"\nmodel = "{model}"' if model is not None else ""
    return f"""
[watch]
websocket = "127.0.0.1:0"
udp = "127.0.0.1:0"
http = "127.0.0.1:0"
token = "{TOKEN}"
{watch_extra}

[vehicle]
autopilot = "{autopilot}"
url = "{vehicle_url}"
connect_timeout_s = 20.0
{vehicle_extra}

[status]
listen = "127.0.0.1:0"

[recognition]
{model_line}

{extra}
"""


@dataclass
class DaemonProcess:
    """A running ``wristlinkd run`` and its notify socket."""

    proc: subprocess.Popen[str]
    sock: socket.socket
    ports: dict[str, int] = field(default_factory=dict)
    notifications: list[str] = field(default_factory=list)
    log: list[str] = field(default_factory=list)
    _lock: threading.Lock = field(default_factory=threading.Lock)

    @property
    def ws_url(self) -> str:
        """Return the watch WebSocket URL."""
        return f"ws://127.0.0.1:{self.ports['ws']}/v1/watch"

    @property
    def udp_url(self) -> str:
        """Return the watch UDP URL."""
        return f"udp://127.0.0.1:{self.ports['udp']}"

    def status(self) -> dict[str, Any]:
        """Return GET /status."""
        url = f"http://127.0.0.1:{self.ports['status']}/status"
        with urllib.request.urlopen(url, timeout=WAIT_S) as response:
            data: dict[str, Any] = json.loads(response.read())
        return data

    def wait_status(
        self, condition: Callable[[dict[str, Any]], bool], timeout_s: float = WAIT_S
    ) -> dict[str, Any]:
        """Poll /status until ``condition`` holds; raise AssertionError if not."""
        deadline = time.monotonic() + timeout_s
        last: dict[str, Any] = {}
        while time.monotonic() < deadline:
            last = self.status()
            if condition(last):
                return last
            time.sleep(TICK_S)
        raise AssertionError(f"status never matched; last: {json.dumps(last)[:2000]}")

    def wait_notification(self, prefix: str, timeout_s: float = WAIT_S) -> str:
        """Return the first notification starting with ``prefix`` (waiting)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                for n in self.notifications:
                    if n.startswith(prefix):
                        return n
            time.sleep(TICK_S)
        raise AssertionError(f"no {prefix!r} notification in {self.notifications}")

    def stop(
        self, sig: signal.Signals = signal.SIGTERM, timeout_s: float = WAIT_S
    ) -> int:
        """Send ``sig``; wait for the exit code (SIGKILL after the timeout)."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            return self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            raise

    def _read_notify(self) -> None:
        while True:
            try:
                data = self.sock.recv(4096)
            except OSError:
                return
            with self._lock:
                self.notifications.append(data.decode(errors="replace"))

    def _read_log(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            with self._lock:
                self.log.append(line.rstrip("\n"))

    def tail(self, n: int = 40) -> str:
        """Return the last lines of the daemon's log."""
        with self._lock:
            return "\n".join(self.log[-n:])

    def __enter__(self) -> DaemonProcess:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        value: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        try:
            if self.proc.poll() is None:
                self.stop()
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait()
            self.sock.close()


def start_daemon(
    tmp_path: Path,
    config: str,
    *,
    env: dict[str, str] | None = None,
    timeout_s: float = 3 * WAIT_S,
) -> DaemonProcess:
    """Start the daemon with ``config`` (TOML text) and wait for READY=1.

    Raises:
        DaemonError: it exited or did not get ready in time (log attached).
    """
    config_path = tmp_path / "wristlinkd.toml"
    config_path.write_text(config)
    notify_path = tmp_path / "notify.sock"
    notify_path.unlink(missing_ok=True)  # a restart in the same folder
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(notify_path))
    environ = {
        "PATH": "/usr/bin:/bin",
        "NOTIFY_SOCKET": str(notify_path),
        "STATE_DIRECTORY": str(tmp_path / "state"),
        "PYTHONUNBUFFERED": "1",
        **(env or {}),
    }
    proc = subprocess.Popen(
        [sys.executable, "-m", "wristlinkd", "run", "--config", str(config_path)],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env=environ,
    )
    d = DaemonProcess(proc, sock)
    threading.Thread(target=d._read_notify, daemon=True).start()
    threading.Thread(target=d._read_log, daemon=True).start()
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with d._lock:
            ready = next((n for n in d.notifications if "READY=1" in n), None)
        if ready is not None:
            match = _READY.search(ready)
            if match is None:
                d.__exit__(None, None, None)
                raise DaemonError(f"READY without ports: {ready!r}")
            for key, value in zip(
                ("ws", "udp", "http", "status"), match.groups(), strict=True
            ):
                if value.isdigit():
                    d.ports[key] = int(value)
            return d
        if proc.poll() is not None:
            break
        time.sleep(TICK_S)
    code = proc.poll()
    d.__exit__(None, None, None)
    raise DaemonError(f"daemon not ready (exit {code}):\n{d.tail()}")
