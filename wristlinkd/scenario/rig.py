"""A daemon + simulator + watch rig on loopback, for fault tests and benches.

:class:`Rig` starts the built-in simulator (with its control socket, for
vehicle faults) and the daemon (:mod:`wristlinkd.scenario.daemons`): as a
child process supervised the way systemd would, or, given a
``runner_factory``, in this event loop. The pilot's recogniser model is
trained here on the scripted person's generated gestures (nothing recorded).
What left the daemon is read back from its flight log
(:mod:`wristlinkd.scenario.flightlog`); the scripted flights that bring the
vehicle where a test wants it are :mod:`wristlinkd.scenario.flights`.

Used by ``tests/faults``, ``wristlinkd bench faults``, ``bench soak`` and
``bench latency``::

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
import re
import socket
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from wristlinkd.learning.forearm import Person
from wristlinkd.scenario.daemons import (
    InProcessDaemon,
    RigError,
    RunnerFactory,
    SupervisedDaemon,
)
from wristlinkd.scenario.motion import WatchMotion, personal_model
from wristlinkd.scenario.pilot import ScriptedPilot
from wristlinkd.scenario.processes import SimulatorProcess, start_simulator

__all__ = [
    "RIG_TOKEN",
    "Rig",
    "RigSettings",
    "free_port",
    "render_toml",
]

RIG_TOKEN = "rig-pairing-token-0123456789"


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
        self.daemon: SupervisedDaemon | InProcessDaemon | None = None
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
            self.daemon = SupervisedDaemon(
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
            (self.directory / "daemon.log").write_text(
                self.daemon.tail(len(self.daemon.log))
            )
        if self.sim is not None:
            await self.sim.stop()
            (self.directory / "sim.log").write_text("\n".join(self.sim.lines))

    # -- the parts -----------------------------------------------------------------

    @property
    def d(self) -> SupervisedDaemon | InProcessDaemon:
        """Return the daemon (after ``__aenter__``)."""
        assert self.daemon is not None, "use the rig as an async context manager"
        return self.daemon

    @property
    def process(self) -> SupervisedDaemon:
        """Return the daemon's child process (not for an in-process rig)."""
        assert isinstance(self.daemon, SupervisedDaemon), "the daemon is in-process"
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
