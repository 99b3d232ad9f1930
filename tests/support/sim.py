"""Run the built-in simulator (``wristlinkd sim``) as a subprocess in tests.

A real MAVLink peer in its own process, on a free port, started and reaped
by the test::

    from tests.support.sim import start_sim

    with start_sim("ardupilot", speedup=4) as sim:
        link = mavutil.mavlink_connection(sim.pymavlink_url)   # or our backend,
        ...                                                    # on sim.client_url
        sim.control("deny-next")        # scripted faults (see wristlinkd.sim.peer)
        assert sim.status()["armed"]

:func:`start_sim` returns once the process has printed its ``ready:`` line
(so its sockets are bound) or raises :class:`SimError` with the output so
far. Leaving the ``with`` block (or :meth:`SimProcess.stop`) sends SIGTERM,
waits, and kills it if it does not exit; the process is always reaped.

Endpoints: by default ArduPilot listens on ``tcpin://127.0.0.1:0`` (connect
with ``client_url``, a ``tcpout://`` URL) and boots when the client
connects, as SITL does; PX4 listens on ``udpin://127.0.0.1:0`` and answers
whoever sends first (``client_url`` is ``udpout://``). To have PX4 send
first, as the real one does, bind your own UDP port and pass
``mavlink=f"udpout://127.0.0.1:{port}"``; ``client_url`` is then the
matching ``udpin://``. For a restart on the same port, start again with
``mavlink=sim.mavlink_url``.

Everything here blocks (a reader thread drains the process's output, so it
never stalls on a full pipe). From an async test, call it off the event
loop: ``sim = await asyncio.to_thread(start_sim, "px4")`` and
``await asyncio.to_thread(sim.stop)``.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from types import TracebackType
from typing import Any

from tests.conftest import TICK_S, WAIT_S
from wristlinkd.scenario.processes import (
    client_url_for,
    default_endpoint,
    simulator_argv,
)
from wristlinkd.scenario.rig import free_port

__all__ = [
    "SimError",
    "SimProcess",
    "client_url_for",
    "free_udp_port",
    "start_sim",
]

_READY = "wristlinkd sim ready:"
_PYMAVLINK_SCHEME = {
    "tcpout": "tcp",
    "tcpin": "tcpin",
    "udpout": "udpout",
    "udpin": "udpin",
}


class SimError(RuntimeError):
    """The simulator did not start, did not answer, or refused a command."""


def free_udp_port(host: str = "127.0.0.1") -> int:
    """Return a UDP port that was free a moment ago (bind it yourself soon)."""
    return free_port(socket.SOCK_DGRAM, host)


@dataclass
class SimProcess:
    """A running ``wristlinkd sim`` and what it printed.

    Attributes:
        autopilot: ``"ardupilot"`` or ``"px4"``.
        mavlink_url: the simulator's endpoint with the port it bound
            (``tcpin://127.0.0.1:41234``).
        client_url: the endpoint a client uses (``tcpout://127.0.0.1:41234``),
            in the configuration's URL form.
        control_address: ``(host, port)`` of the control socket, if any.
        process: the subprocess.
        ready: the simulator's ``key=value`` ready fields.
    """

    autopilot: str
    mavlink_url: str
    client_url: str
    control_address: tuple[str, int] | None
    process: subprocess.Popen[str]
    ready: dict[str, str]
    _lines: list[str] = field(default_factory=list)
    _changed: threading.Condition = field(default_factory=threading.Condition)
    _reader: threading.Thread | None = None

    @property
    def pymavlink_url(self) -> str:
        """Return ``client_url`` in ``mavutil.mavlink_connection``'s form."""
        scheme, _, rest = self.client_url.partition("://")
        return f"{_PYMAVLINK_SCHEME[scheme]}:{rest}"

    @property
    def lines(self) -> list[str]:
        """Return a copy of every line the process printed so far."""
        with self._changed:
            return list(self._lines)

    def wait_for_line(
        self, match: str | Callable[[str], bool], timeout_s: float = WAIT_S
    ) -> str:
        """Return the first printed line containing ``match`` (or satisfying it).

        Raises:
            SimError: no such line within ``timeout_s``, or the process ended.
        """
        test = (lambda line: match in line) if isinstance(match, str) else match
        deadline = time.monotonic() + timeout_s
        seen = 0
        with self._changed:
            while True:
                for line in self._lines[seen:]:
                    if test(line):
                        return line
                seen = len(self._lines)
                left = deadline - time.monotonic()
                if left <= 0 or (
                    self._reader is not None and not self._reader.is_alive()
                ):
                    raise SimError(f"no line matching {match!r}:\n{self._tail()}")
                self._changed.wait(left)

    def control(self, command: str, timeout_s: float = WAIT_S) -> str:
        """Send one control command; return the reply after ``ok``.

        Raises:
            SimError: no control socket, no reply in time, or ``error ...``.
        """
        if self.control_address is None:
            raise SimError("this simulator was started without a control socket")
        with socket.create_connection(self.control_address, timeout=timeout_s) as s:
            s.sendall(command.encode() + b"\n")
            reply = b""
            while not reply.endswith(b"\n"):
                chunk = s.recv(65536)
                if not chunk:
                    break
                reply += chunk
        text = reply.decode().strip()
        if not text.startswith("ok"):
            raise SimError(f"control {command!r}: {text or 'no reply'}")
        return text[2:].strip()

    def status(self) -> dict[str, Any]:
        """Return the simulator's state (``control status``) as a dict."""
        data: dict[str, Any] = json.loads(self.control("status"))
        return data

    def wait_status(
        self, condition: Callable[[dict[str, Any]], bool], timeout_s: float = WAIT_S
    ) -> dict[str, Any]:
        """Poll ``status`` every TICK_S until ``condition`` holds; return it.

        Raises:
            SimError: it did not hold within ``timeout_s``.
        """
        deadline = time.monotonic() + timeout_s
        while True:
            state = self.status()
            if condition(state):
                return state
            if time.monotonic() > deadline:
                raise SimError(f"status never matched; last: {state}")
            time.sleep(TICK_S)

    def stop(self, timeout_s: float = WAIT_S) -> int:
        """SIGTERM, wait (SIGKILL after ``timeout_s``), reap; return the exit code."""
        return self._end(signal.SIGTERM, timeout_s)

    def interrupt(self, timeout_s: float = WAIT_S) -> int:
        """SIGINT (Ctrl-C), wait, reap; return the exit code."""
        return self._end(signal.SIGINT, timeout_s)

    def kill(self) -> int:
        """SIGKILL (a crash, for link-loss tests), reap; return the exit code."""
        return self._end(signal.SIGKILL, WAIT_S)

    def _end(self, sig: signal.Signals, timeout_s: float) -> int:
        if self.process.poll() is None:
            self.process.send_signal(sig)
            try:
                self.process.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(timeout_s)
        if self._reader is not None:
            self._reader.join(timeout_s)
        if self.process.stdout is not None:
            self.process.stdout.close()
        return self.process.returncode

    def _tail(self, n: int = 20) -> str:
        return "\n".join(self._lines[-n:]) or "(no output)"

    def _pump(self) -> None:
        stream = self.process.stdout
        assert stream is not None
        for line in iter(stream.readline, ""):
            with self._changed:
                self._lines.append(line.rstrip("\n"))
                self._changed.notify_all()
        with self._changed:
            self._changed.notify_all()

    def __enter__(self) -> SimProcess:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()


def start_sim(
    autopilot: str = "ardupilot",
    *,
    mavlink: str | None = None,
    speedup: float = 1.0,
    ready_delay_s: float = 0.5,
    boot_delay_s: float | None = 0.2,
    seed: int = 0,
    control: bool = True,
    params: dict[str, float] | None = None,
    extra_args: Sequence[str] = (),
    env: dict[str, str] | None = None,
    timeout_s: float = WAIT_S,
) -> SimProcess:
    """Start ``wristlinkd sim`` and wait until it listens.

    Args:
        autopilot: ``"ardupilot"`` or ``"px4"``.
        mavlink: the simulator's endpoint; ``None`` for a free loopback port
            (``tcpin`` for ArduPilot, ``udpin`` for PX4).
        speedup: simulated seconds per wall second.
        ready_delay_s: simulated seconds until ArduPilot's position estimate /
            PX4's pre-arm check is ready (the firmware needs about 42 s / 8 s;
            tests want little).
        boot_delay_s: simulated seconds before the first heartbeat (``None``:
            the firmware's 1.5 s / 1.35 s).
        seed: seeds wind, noise and fault coin flips.
        control: open the control socket on a free port.
        params: firmware parameters (``{"GUID_TIMEOUT": 1}``).
        extra_args: more ``wristlinkd sim`` options (``--signing-key F``...).
        env: extra environment variables for the process.
        timeout_s: how long to wait for the ``ready:`` line.

    Raises:
        SimError: the process exited or printed nothing usable in time.
    """
    if mavlink is None:
        mavlink = default_endpoint(autopilot)
    argv = simulator_argv(
        autopilot,
        mavlink=mavlink,
        speedup=speedup,
        ready_delay_s=ready_delay_s,
        boot_delay_s=boot_delay_s,
        extra_args=["--seed", str(seed)],
    )
    if control:
        argv += ["--control", "127.0.0.1:0"]
    for name, value in (params or {}).items():
        argv += ["--param", f"{name}={value:g}"]
    argv += list(extra_args)
    process = subprocess.Popen(
        argv,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        bufsize=1,
        env={**os.environ, **(env or {})},
    )
    sim = SimProcess(autopilot, mavlink, client_url_for(mavlink), None, process, {})
    sim._reader = threading.Thread(target=sim._pump, name="sim-stdout", daemon=True)
    sim._reader.start()
    try:
        line = sim.wait_for_line(_READY, timeout_s)
    except SimError:
        sim.kill()
        raise
    fields = dict(_pairs(line.split(_READY, 1)[1].split()))
    sim.ready = fields
    sim.mavlink_url = fields["mavlink"]
    if mavlink.startswith("udpout"):
        sim.client_url = client_url_for(mavlink)
    else:
        sim.client_url = client_url_for(sim.mavlink_url)
    if "control" in fields:
        host, _, port = fields["control"].rpartition(":")
        sim.control_address = (host.strip("[]"), int(port))
    return sim


def _pairs(tokens: Iterable[str]) -> Iterable[tuple[str, str]]:
    for token in tokens:
        key, eq, value = token.partition("=")
        if eq:
            yield key, value
