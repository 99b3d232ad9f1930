"""Run real autopilot firmware (ArduCopter and PX4 SITL) in tests, side by side.

The firmware is prebuilt in ``../shared/sitl`` next to the checkout (a user's
clone has none: the tests that need it skip, or fail when
``WRISTLINKD_REQUIRE_FIRMWARE=1``, as CI sets). ``WRISTLINKD_SITL_DIR`` points
elsewhere. One SITL per ``async with``; every process is stopped by its pid::

    from tests.support.firmware import require_firmware, run_sitl

    async def test_x(tmp_path):
        require_firmware()
        async with run_sitl("px4", tmp_path) as fw:
            fw.url            # the daemon's [vehicle] url: udpin://127.0.0.1:14541
            fw.system_id      # PX4: instance + 1; ArduCopter: 1
            fw.observer       # the firmware's own telemetry, a second port
            await fw.observer.wait(lambda o: o.armed, 30.0, "armed")
            fw.observer.height_m, fw.observer.speed_m_s, fw.observer.mode

Ports and instances are allocated under a cross-process lock (``fcntl`` lock
files in the system temp dir, plus a bind test of every port the firmware
will use), so test runs of several people on one machine never collide:

* ArduCopter (``arducopter-sitl --base-port P``): TCP P (SERIAL0, which waits
  for the first client before it boots), P+2 and P+3; ``url`` is
  ``tcpout://127.0.0.1:P``. The observer is SERIAL1:
  ``--serial1 udpclient:127.0.0.1:X``, X a port the observer bound. Arming is
  refused for about 41 s after boot (FIRMWARE-NOTES.md).
* PX4 (``px4-sitl -i N``, N in 0..9): the onboard link sends to
  127.0.0.1:14540+N (``url`` is ``udpin://127.0.0.1:14540+N``) and listens
  on 14580+N; the GCS link listens on 18570+N and sends to 127.0.0.1:14550
  for every instance. A UDP link of PX4 sends to its default partner until
  the first datagram arrives, then to that sender for good
  (``mavlink_receiver.cpp``: ``set_client_source_initialized`` when the
  default partner is localhost), so the observer talks to 18570+N from its
  own port and hears only its instance. It sends no HEARTBEAT, so PX4 sees no
  ground station (no GCS failsafe is armed by the tests).

The shared PX4 build ships its ``px4-<module>`` command links flattened into
3-byte files that are not executable (content ``px4``); the startup script
then fails with "px4-param: Permission denied" and PX4 never sends a
heartbeat. :func:`px4_command_links` detects that and makes a temporary
directory of real symlinks to the ``px4`` binary, put first in ``PATH``
(the README's "Connect to SITL" tells a user the same).

Launchers are started with PR_SET_PDEATHSIG (from the main thread only: the
signal follows the thread that forked), so a test process that dies does not
leave firmware running, and at a raised priority (nice -10): the
firmware simulates in real time and goes silent when starved of CPU.
"""

from __future__ import annotations

import asyncio
import contextlib
import ctypes
import errno
import fcntl
import math
import os
import signal
import socket
import tempfile
import threading
import time
from collections.abc import AsyncIterator, Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as dialect

from wristlinkd.adapters.vehicle.base import Autopilot
from wristlinkd.operations.modes import mode_name

__all__ = [
    "ARDUCOPTER_BASE_PORTS",
    "PX4_INSTANCES",
    "REALTIME_NICE",
    "REQUIRE_ENV",
    "SITL_DIR_ENV",
    "FirmwareError",
    "Observer",
    "Sitl",
    "firmware_missing",
    "px4_command_links",
    "realtime_env",
    "realtime_preexec",
    "require_firmware",
    "run_sitl",
    "sitl_dir",
]

SITL_DIR_ENV = "WRISTLINKD_SITL_DIR"
REQUIRE_ENV = "WRISTLINKD_REQUIRE_FIRMWARE"
ROOT = Path(__file__).resolve().parents[2]

#: ArduCopter base ports tried in turn (5760, the default, is left to people).
ARDUCOPTER_BASE_PORTS = tuple(range(15760, 16160, 10))
#: PX4 instances tried in turn (0, the default, last; >9 share port 14549).
PX4_INSTANCES = (*range(1, 10), 0)
#: The UDP ports PX4 instance N binds (px4-rc.mavlink), as offsets from N.
_PX4_UDP_BASES = (14580, 18570, 14280, 13030, 19450)
_LOCK_DIR = "wristlinkd-sitl-locks"
#: How long a launcher may take to exit after SIGTERM (they SIGKILL their
#: firmware after 5 s / 8 s themselves).
_STOP_S = 12.0
_PR_SET_PDEATHSIG = 1
#: The firmware's scheduling priority (see :func:`_child_setup`).
FIRMWARE_NICE = -10


class FirmwareError(RuntimeError):
    """The firmware could not be started (the message says why and what next)."""


#: The priority of a process that flies the firmware in real time (a flight,
#: the demo, the daemon): above the machine's other work, below the firmware.
REALTIME_NICE = -5


def realtime_preexec() -> None:
    """Raise the child's priority to REALTIME_NICE (``preexec_fn``; best effort).

    On a shared machine with a dozen busy processes a flight process at the
    default priority missed its 20 Hz ticks by seconds, and the firmware's
    offboard-loss failsafe fired under a healthy daemon.
    """
    with contextlib.suppress(OSError):
        os.setpriority(os.PRIO_PROCESS, 0, REALTIME_NICE)


def realtime_env() -> dict[str, str]:
    """Return this environment for a process that flies firmware in real time.

    Without asyncio's debug mode (CI sets PYTHONASYNCIODEBUG=1): it costs
    every callback a traceback and a timing check, and on a busy machine a
    real-time flight then missed its 20 Hz ticks by seconds. The same code
    runs in debug mode in the rest of the suite.
    """
    env = dict(os.environ)
    env.pop("PYTHONASYNCIODEBUG", None)
    return env


def sitl_dir() -> Path:
    """Return where the prebuilt SITLs are (``../shared/sitl`` by default)."""
    override = os.environ.get(SITL_DIR_ENV)
    if override:
        return Path(override)
    return ROOT.parent / "shared" / "sitl"


def firmware_missing() -> str | None:
    """Return why the firmware cannot run here, or ``None`` if it can."""
    base = sitl_dir()
    for launcher in ("arducopter-sitl", "px4-sitl"):
        path = base / "bin" / launcher
        if not os.access(path, os.X_OK):
            return (
                f"no real firmware: {path} is missing (set {SITL_DIR_ENV} to a "
                "directory with bin/arducopter-sitl and bin/px4-sitl)"
            )
    return None


def require_firmware() -> None:
    """Skip the calling test when the firmware is absent (fail in CI).

    With ``WRISTLINKD_REQUIRE_FIRMWARE=1`` a missing firmware fails the test
    instead, so CI cannot pass by skipping.
    """
    reason = firmware_missing()
    if reason is None:
        return
    if os.environ.get(REQUIRE_ENV) == "1":
        pytest.fail(f"{reason}; {REQUIRE_ENV}=1 requires it")
    pytest.skip(reason)


# -- the PX4 command links -------------------------------------------------------


def _flattened(path: Path) -> bool:
    """Return whether a ``px4-*`` command is a flattened link, not a command."""
    if path.is_symlink():
        return not os.access(path, os.X_OK)
    try:
        return path.stat().st_size < 64 or not os.access(path, os.X_OK)
    except OSError:
        return True


def px4_command_links(bin_dir: Path, into: Path) -> Path | None:
    """Make real ``px4-<module>`` symlinks if the build's are flattened.

    Returns:
        ``into`` (to put first in ``PATH``), or ``None`` when the build's own
        links work.
    """
    binary = (bin_dir / "px4").resolve()
    commands = sorted(
        p for p in bin_dir.glob("px4-*") if p.name != "px4-alias.sh" and _flattened(p)
    )
    if not commands:
        return None
    into.mkdir(parents=True, exist_ok=True)
    for command in commands:
        link = into / command.name
        with contextlib.suppress(FileNotFoundError):
            link.unlink()
        link.symlink_to(binary)
    return into


# -- port allocation ---------------------------------------------------------------


def _bindable(kind: int, port: int, host: str = "0.0.0.0") -> bool:
    with socket.socket(socket.AF_INET, kind) as s:
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


@contextlib.contextmanager
def _allocate(
    name: str, candidates: Sequence[int], free: Callable[[int], bool]
) -> Iterator[int]:
    """Hold an exclusive lock on the first candidate whose ports are free."""
    lock_dir = Path(tempfile.gettempdir()) / _LOCK_DIR
    lock_dir.mkdir(mode=0o777, exist_ok=True)
    for value in candidates:
        handle: IO[bytes] = (lock_dir / f"{name}-{value}.lock").open("ab")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            handle.close()
            if e.errno in (errno.EAGAIN, errno.EACCES):
                continue
            raise
        try:
            if not free(value):
                continue
            yield value
            return
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)
            handle.close()
    raise FirmwareError(f"no free {name} slot among {list(candidates)}")


def _arducopter_free(base: int) -> bool:
    return all(_bindable(socket.SOCK_STREAM, base + k) for k in (0, 2, 3))


def _px4_free(instance: int) -> bool:
    udp = [b + instance for b in _PX4_UDP_BASES]
    return all(_bindable(socket.SOCK_DGRAM, p) for p in udp) and _bindable(
        socket.SOCK_DGRAM, 14540 + instance, "127.0.0.1"
    )


# -- the observer ------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Fix:
    """One LOCAL_POSITION_NED from the observer port, height above home."""

    t_s: float
    north_m: float
    east_m: float
    height_m: float
    v_north_m_s: float
    v_east_m_s: float
    v_up_m_s: float
    yaw_rad: float

    @property
    def speed_m_s(self) -> float:
        """Return the horizontal speed."""
        return math.hypot(self.v_north_m_s, self.v_east_m_s)


#: What the observer asks for on its port (message id -> Hz).
_OBSERVER_RATES_HZ = {
    1: 2.0,  # SYS_STATUS
    30: 20.0,  # ATTITUDE
    32: 20.0,  # LOCAL_POSITION_NED
    33: 10.0,  # GLOBAL_POSITION_INT
    193: 2.0,  # EKF_STATUS_REPORT (ArduPilot)
    242: 1.0,  # HOME_POSITION
    245: 4.0,  # EXTENDED_SYS_STATE
}
#: PX4's GCS link streams these at up to 50 Hz (px4-rc.mavlink); the observer
#: turns them off (interval -1) so that decoding them costs the test nothing.
_PX4_GCS_OFF = (24, 31, 36, 65, 74, 83, 85, 105, 106, 111, 132, 141, 230, 331)


class Observer(asyncio.DatagramProtocol):
    """The firmware's own telemetry on a second port, timestamped on arrival.

    Everything is kept (a flight of minutes is a few tens of thousands of
    fixes). Times are this process's ``time.monotonic()``.

    Attributes:
        fixes: LOCAL_POSITION_NED with the latest yaw, height above home.
        modes: ``(t, mode name, armed)`` at every change.
        landed: ``(t, MAV_LANDED_STATE)`` at every change.
        homes: ``(t, HOME_POSITION altitude AMSL m)`` at every change.
        altitudes: ``(t, GLOBAL_POSITION_INT alt AMSL, relative_alt)``.
        texts: ``(t, STATUSTEXT)``.
    """

    def __init__(self, autopilot: Autopilot, system_id: int) -> None:
        self.autopilot = autopilot
        self.system_id = system_id
        self.fixes: list[Fix] = []
        self.modes: list[tuple[float, str, bool]] = []
        self.landed: list[tuple[float, int]] = []
        self.homes: list[tuple[float, float]] = []
        self.altitudes: list[tuple[float, float, float]] = []
        self.texts: list[tuple[float, str]] = []
        self.ekf_flags: int | None = None
        self.heartbeats = 0
        self.first_heartbeat_s: float | None = None
        #: The firmware's own clock (ATTITUDE.time_boot_ms) and when it came.
        self.boot_s = 0.0
        self.boot_seen_s = 0.0
        self._yaw_rad = 0.0
        self._home_down_m: float | None = None
        self._mav = dialect.MAVLink(None, srcSystem=250, srcComponent=190)
        self._mav.robust_parsing = True
        self._transport: asyncio.DatagramTransport | None = None
        self._peer: tuple[str, int] | None = None
        self._changed = asyncio.Event()
        self._task: asyncio.Task[None] | None = None

    # -- what a test reads -------------------------------------------------------

    @property
    def port(self) -> int:
        """Return the local UDP port."""
        assert self._transport is not None
        port: int = self._transport.get_extra_info("sockname")[1]
        return port

    @property
    def last(self) -> Fix | None:
        """Return the latest fix."""
        return self.fixes[-1] if self.fixes else None

    @property
    def height_m(self) -> float:
        """Return the latest height above home (0 before the first fix)."""
        return self.fixes[-1].height_m if self.fixes else 0.0

    @property
    def speed_m_s(self) -> float:
        """Return the latest horizontal speed."""
        return self.fixes[-1].speed_m_s if self.fixes else 0.0

    @property
    def mode(self) -> str:
        """Return the latest mode name (``""`` before a heartbeat)."""
        return self.modes[-1][1] if self.modes else ""

    @property
    def armed(self) -> bool:
        """Return whether the latest heartbeat says armed."""
        return self.modes[-1][2] if self.modes else False

    @property
    def landed_state(self) -> int | None:
        """Return the latest EXTENDED_SYS_STATE landed state."""
        return self.landed[-1][1] if self.landed else None

    def since(self, t_s: float) -> list[Fix]:
        """Return the fixes from ``t_s`` on."""
        return [f for f in self.fixes if f.t_s >= t_s]

    def at(self, t_s: float) -> Fix:
        """Return the last fix at or before ``t_s`` (the first if none)."""
        before = [f for f in self.fixes if f.t_s <= t_s]
        return before[-1] if before else self.fixes[0]

    def mode_at(self, t_s: float) -> str:
        """Return the mode at ``t_s``."""
        names = [m for t, m, _ in self.modes if t <= t_s]
        return names[-1] if names else ""

    def text_times(self, fragment: str, after_s: float = 0.0) -> list[float]:
        """Return when a STATUSTEXT containing ``fragment`` arrived."""
        return [t for t, s in self.texts if fragment in s and t >= after_s]

    async def wait(
        self, condition: Callable[[Observer], bool], timeout_s: float, what: str
    ) -> float:
        """Wait until ``condition(self)`` holds; return when (monotonic).

        Raises:
            AssertionError: not within ``timeout_s`` (with the last state).
        """
        try:
            async with asyncio.timeout(timeout_s):
                while not condition(self):
                    self._changed.clear()
                    await self._changed.wait()
        except TimeoutError:
            raise AssertionError(
                f"firmware never showed {what} within {timeout_s:.0f} s: "
                f"{self.describe()}"
            ) from None
        return time.monotonic()

    def describe(self) -> str:
        """Return the latest state in words (for failure messages)."""
        fix = self.last
        where = (
            "no position"
            if fix is None
            else f"h {fix.height_m:.2f} m, speed {fix.speed_m_s:.2f} m/s, "
            f"pos ({fix.north_m:.1f}, {fix.east_m:.1f})"
        )
        texts = "; ".join(s for _, s in self.texts[-4:])
        return (
            f"{self.mode or 'no heartbeat'}, armed={self.armed}, {where}, "
            f"landed={self.landed_state}; last texts: {texts}"
        )

    def send(self, data: bytes) -> None:
        """Send MAVLink bytes to the firmware on this port (as a ground station)."""
        if self._peer is not None and self._transport is not None:
            self._transport.sendto(data, self._peer)

    # -- asyncio ---------------------------------------------------------------

    async def open(self, target: tuple[str, int] | None) -> None:
        """Bind a loopback port; with ``target``, talk to it first (PX4)."""
        loop = asyncio.get_running_loop()
        await loop.create_datagram_endpoint(lambda: self, local_addr=("127.0.0.1", 0))
        self._peer = target
        self._task = loop.create_task(self._ask())

    def close(self) -> None:
        """Stop asking and close the port."""
        if self._task is not None:
            self._task.cancel()
        if self._transport is not None:
            self._transport.close()

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        """Keep the transport."""
        self._transport = transport  # type: ignore[assignment]

    def error_received(self, exc: Exception) -> None:
        """Ignore ICMP errors (the firmware is not listening yet)."""

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        """Decode and record what the firmware sent."""
        if self._peer is None:
            self._peer = addr
        now = time.monotonic()
        try:
            messages = self._mav.parse_buffer(data) or []
        except Exception:  # a torn frame: the next one resynchronises
            self._mav.buf = bytearray()
            self._mav.buf_index = 0
            return
        for msg in messages:
            if msg.get_srcSystem() == self.system_id:
                self._record(msg, now)
        self._changed.set()

    async def _ask(self) -> None:
        """Ask for telemetry on this port, again every 2 s (cheap, idempotent).

        Repeating covers requests sent before the firmware listened and a
        firmware that reboots; both firmwares grant these intervals.
        """
        intervals = {msg_id: 1e6 / hz for msg_id, hz in _OBSERVER_RATES_HZ.items()}
        if self.autopilot is Autopilot.PX4:
            intervals.update(dict.fromkeys(_PX4_GCS_OFF, -1.0))
        while True:
            if self._peer is not None and self._transport is not None:
                for msg_id, interval_us in intervals.items():
                    msg = self._mav.command_long_encode(
                        self.system_id, 1, 511, 0, msg_id, interval_us, 0, 0, 0, 0, 0
                    )
                    self._transport.sendto(msg.pack(self._mav), self._peer)
            await asyncio.sleep(0.5 if self._peer is None or not self.fixes else 2.0)

    def _record(self, msg: Any, now: float) -> None:
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            if msg.autopilot == 8:  # MAV_AUTOPILOT_INVALID: not the autopilot
                return
            self.heartbeats += 1
            if self.first_heartbeat_s is None:
                self.first_heartbeat_s = now
            name = mode_name(self.autopilot, int(msg.custom_mode))
            armed = bool(msg.base_mode & 128)
            if not self.modes or self.modes[-1][1:] != (name, armed):
                self.modes.append((now, name, armed))
        elif kind == "ATTITUDE":
            self._yaw_rad = float(msg.yaw)
            self.boot_s = msg.time_boot_ms / 1000.0
            self.boot_seen_s = now
        elif kind == "LOCAL_POSITION_NED":
            home = self._home_down_m or 0.0
            self.fixes.append(
                Fix(
                    now,
                    float(msg.x),
                    float(msg.y),
                    home - float(msg.z),
                    float(msg.vx),
                    float(msg.vy),
                    -float(msg.vz),
                    self._yaw_rad,
                )
            )
        elif kind == "GLOBAL_POSITION_INT":
            self.altitudes.append((now, msg.alt / 1000.0, msg.relative_alt / 1000.0))
        elif kind == "HOME_POSITION":
            altitude = msg.altitude / 1000.0
            if math.isfinite(msg.z):
                self._home_down_m = float(msg.z)
            if not self.homes or self.homes[-1][1] != altitude:
                self.homes.append((now, altitude))
        elif kind == "EXTENDED_SYS_STATE":
            state = int(msg.landed_state)
            if not self.landed or self.landed[-1][1] != state:
                self.landed.append((now, state))
        elif kind == "EKF_STATUS_REPORT":
            self.ekf_flags = int(msg.flags)
        elif kind == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode()
            self.texts.append((now, text.rstrip("\x00").strip()))


# -- the firmware -------------------------------------------------------------------


@dataclass
class Sitl:
    """One running SITL launcher and its observer.

    Attributes:
        autopilot: which flight stack.
        url: the daemon's / link's ``[vehicle] url``.
        system_id: the firmware's MAVLink system id.
        slot: ArduCopter's base port or PX4's instance.
        pid: the launcher's process id (it forwards signals to the firmware).
        log_path: the firmware's console output.
        started_s: when the launcher was started (monotonic).
        observer: the second telemetry port.
    """

    autopilot: Autopilot
    url: str
    system_id: int
    slot: int
    process: asyncio.subprocess.Process
    log_path: Path
    started_s: float
    observer: Observer
    _stopped: bool = field(default=False, repr=False)

    @property
    def pid(self) -> int:
        """Return the launcher's process id."""
        return int(self.process.pid)

    @property
    def pymavlink_url(self) -> str:
        """Return ``url`` in ``mavutil.mavlink_connection``'s form."""
        scheme, _, rest = self.url.partition("://")
        return f"{'tcp' if scheme == 'tcpout' else scheme}:{rest}"

    def log_tail(self, n: int = 30) -> str:
        """Return the last lines the firmware printed."""
        try:
            lines = self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return "(no log)"
        return "\n".join(lines[-n:])

    async def stop(self) -> int:
        """SIGTERM the launcher by pid, wait, SIGKILL on overrun; reap it."""
        self.observer.close()
        process = self.process
        if process.returncode is None:
            with contextlib.suppress(ProcessLookupError):
                process.send_signal(signal.SIGTERM)
            try:
                await asyncio.wait_for(process.wait(), _STOP_S)
            except TimeoutError:
                process.kill()
                await process.wait()
        self._stopped = True
        return int(process.returncode or 0)


def _child_setup() -> Callable[[], None]:
    """Return the launcher's pre-exec: priority, and PR_SET_PDEATHSIG.

    The firmware simulates in real time (PX4 in lockstep with SIH): starved
    of CPU on a busy machine it goes silent for seconds and its timeouts
    fire late. It needs 10-25 % of a core, so it runs at FIRMWARE_NICE
    (when allowed) and cannot crowd anyone out. PR_SET_PDEATHSIG is set from
    the main thread only: the signal follows the thread that forked.
    """
    prctl: Any = None
    if threading.current_thread() is threading.main_thread():
        with contextlib.suppress(OSError):
            prctl = ctypes.CDLL("libc.so.6", use_errno=True).prctl

    def setup() -> None:
        with contextlib.suppress(OSError):
            os.setpriority(os.PRIO_PROCESS, 0, FIRMWARE_NICE)
        if prctl is not None:
            prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)

    return setup


@contextlib.asynccontextmanager
async def run_sitl(
    autopilot: str | Autopilot,
    workdir: Path,
    *,
    extra_args: Sequence[str] = (),
) -> AsyncIterator[Sitl]:
    """Start one SITL on a free slot, with its observer; stop it on exit.

    The firmware boots as its launcher does: ArduCopter when the first TCP
    client connects (connect the link to ``url``), PX4 at once.

    Raises:
        FirmwareError: no free slot, or the launcher exited at once.
    """
    require_firmware()
    ap = Autopilot(autopilot)
    if ap is Autopilot.ARDUPILOT:
        allocation = _allocate("arducopter", ARDUCOPTER_BASE_PORTS, _arducopter_free)
    else:
        allocation = _allocate("px4", PX4_INSTANCES, _px4_free)
    with allocation as slot:
        observer = Observer(ap, 1 if ap is Autopilot.ARDUPILOT else slot + 1)
        # PX4's GCS link listens on 18570+N; ArduCopter's SERIAL1 sends to us.
        await observer.open(
            None if ap is Autopilot.ARDUPILOT else ("127.0.0.1", 18570 + slot)
        )
        try:
            argv, env, url, log_path = _launch_plan(ap, slot, observer.port, workdir)
            with log_path.open("wb") as log:
                process = await asyncio.create_subprocess_exec(
                    *argv,
                    *extra_args,
                    stdin=asyncio.subprocess.DEVNULL,
                    stdout=log,
                    stderr=asyncio.subprocess.STDOUT,
                    env=env,
                    preexec_fn=_child_setup(),
                )
        except BaseException:
            observer.close()
            raise
        sitl = Sitl(
            ap,
            url,
            observer.system_id,
            slot,
            process,
            log_path,
            time.monotonic(),
            observer,
        )
        try:
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(process.wait(), 0.3)
            if process.returncode is not None:
                raise FirmwareError(
                    f"{argv[0]} exited {process.returncode}:\n{sitl.log_tail()}"
                )
            yield sitl
        finally:
            await sitl.stop()


def _launch_plan(
    ap: Autopilot, slot: int, observer_port: int, workdir: Path
) -> tuple[list[str], dict[str, str], str, Path]:
    """Return the launcher's argv and environment, the link URL and the log path."""
    workdir.mkdir(parents=True, exist_ok=True)
    bin_dir = sitl_dir() / "bin"
    # The launchers make their temporary working directory in TMPDIR.
    env = dict(os.environ, TMPDIR=str(workdir))
    if ap is Autopilot.ARDUPILOT:
        url = f"tcpout://127.0.0.1:{slot}"
        argv = [
            str(bin_dir / "arducopter-sitl"),
            "--base-port",
            str(slot),
            "--serial1",
            f"udpclient:127.0.0.1:{observer_port}",
        ]
    else:
        url = f"udpin://127.0.0.1:{14540 + slot}"
        argv = [str(bin_dir / "px4-sitl"), "-i", str(slot)]
        links = px4_command_links(bin_dir.parent / "px4" / "bin", workdir / "px4-links")
        if links is not None:
            env["PATH"] = f"{links}{os.pathsep}{env.get('PATH', '')}"
    return argv, env, url, workdir / f"{ap.value}-{slot}.log"
