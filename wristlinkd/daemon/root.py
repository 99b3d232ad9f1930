"""The composition root: the one place that knows every concrete class.

:func:`run_daemon` follows STYLE.md section 10:

1. build the core from the validated config, then the adapters;
2. bind the listeners and connect the vehicle under a timeout (exit 69 on
   failure, before READY);
3. READY=1, then run the TaskGroup: control loop, vehicle event pump, watch
   servers, status server, watchdog;
4. on SIGTERM / SIGINT: STOPPING=1, the safe stop (zero, hold, then land or
   loiter per ``[safety] on_shutdown``, a farewell cue), watch peers closed
   with 1001, drain within ``shutdown_timeout_s``, vehicle link closed, exit
   0. Overrun: cancel, exit 70. A second signal skips the draining, never the
   zero setpoint.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import signal
import ssl
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from wristlinkd.adapters.apps.sensagram import SensaGramServer
from wristlinkd.adapters.apps.sensorlogger import (
    ROUTE as SENSORLOGGER_ROUTE,
    SensorLoggerDecoder,
)
from wristlinkd.adapters.apps.sensorserver import SensorServerClient
from wristlinkd.adapters.model_files import load_recogniser, read_model
from wristlinkd.adapters.status_http import StatusServer
from wristlinkd.adapters.systemd import (
    Notifier,
    Watchdog,
    notifier_from_environment,
    watchdog_loop,
)
from wristlinkd.adapters.vehicle.backends import create_link
from wristlinkd.adapters.vehicle.base import (
    Autopilot,
    Loiter,
    SigningKeyError,
    VehicleLink,
    VehicleLinkSettings,
    VehicleUnavailable,
    read_signing_key,
)
from wristlinkd.adapters.vehicle.tlog import TlogWriter, default_tlog_directory
from wristlinkd.adapters.vehicle.transport import TransportUnavailable
from wristlinkd.adapters.watch_http import WatchHttpServer
from wristlinkd.adapters.watch_udp import WatchUdpServer
from wristlinkd.adapters.watch_ws import WatchWebSocketServer
from wristlinkd.config import Config
from wristlinkd.core.clock import Clock
from wristlinkd.core.effects import (
    ZERO_SETPOINT,
    Effect,
    Land,
    PushHaptic,
    PushState,
    SetpointFlu,
    Takeoff,
)
from wristlinkd.core.errors import ExitCode, ModelError
from wristlinkd.core.events import HoldRequested
from wristlinkd.core.fusion import FusionSettings, WatchFusion
from wristlinkd.core.haptics import CueKind, HapticCue
from wristlinkd.core.inbox import (
    Inbox,
    PeerJoined,
    PeerLeft,
    SamplesReceived,
    WatchControl,
    WatchServer,
)
from wristlinkd.core.peers import PeerRegistry
from wristlinkd.core.protocol import StateReport, haptic_message, state_message
from wristlinkd.core.recogniser import Recogniser
from wristlinkd.core.runner import Runner, RunnerSettings
from wristlinkd.core.signals import ImuSample, SignalFrame
from wristlinkd.core.spotter import Spotter
from wristlinkd.core.streams import StreamMonitor, StreamSettings
from wristlinkd.daemon.latency import LatencyTrace
from wristlinkd.daemon.loop import ControlLoop
from wristlinkd.daemon.metrics import Metrics
from wristlinkd.daemon.recorder import SessionRecorder
from wristlinkd.daemon.status import answer_json, finite_json, watch_status
from wristlinkd.daemon.trace import SignalTrace
from wristlinkd.daemon.web import (
    CERTIFICATE_PATH,
    status_pages,
    tls_context,
    watch_pages,
    web_files,
)

__all__ = ["Bound", "DaemonOptions", "run_daemon"]

log = logging.getLogger("wristlinkd")


@dataclass(frozen=True, slots=True)
class Bound:
    """What the daemon bound, once READY (ports resolved when 0 was asked)."""

    websocket_port: int | None
    udp_port: int | None
    http_port: int | None
    status_port: int | None


@dataclass(slots=True)
class DaemonOptions:
    """Run-time knobs that are not configuration (tests and the demo set them).

    Attributes:
        environ: the process environment (NOTIFY_SOCKET, STATE_DIRECTORY...).
        on_ready: called once with the bound ports after READY=1.
        stop: set it to stop the daemon as SIGTERM would (tests, the demo).
        install_signal_handlers: whether SIGTERM / SIGINT stop the daemon.
        clock: monotonic seconds; defaults to the running loop's clock.
        runner_factory: builds the pilot session from the validated settings
            and the loaded recogniser (default :class:`Runner`); fault tests
            pass one whose control law, recogniser or machine has a bug in it.
    """

    environ: Mapping[str, str] = field(default_factory=dict)
    on_ready: Callable[[Bound], None] | None = None
    stop: asyncio.Event | None = None
    install_signal_handlers: bool = True
    clock: Clock | None = None
    runner_factory: Callable[[RunnerSettings, Recogniser], Runner] | None = None


class _Sink:
    """The watch servers' sink: feeds the control task's inbox.

    Every admitted peer's stream is also checked (:class:`StreamMonitor`):
    what it finds of a stream's rate and sensors is logged here, at INFO or
    WARNING, and kept with the adapters' notices for the status page.
    """

    def __init__(self, inbox: Inbox, metrics: Metrics, streams: StreamMonitor) -> None:
        self._inbox = inbox
        self._metrics = metrics
        self._streams = streams

    def put_samples(self, batch: SamplesReceived) -> None:
        for sample in batch.samples:
            self._inbox.put_sample(batch.peer, sample, batch.now)
        for n in self._streams.samples(batch):
            level = logging.WARNING if n.warning else logging.INFO
            log.log(level, "%s: %s", n.peer, n.text)

    def put_control(self, event: WatchControl) -> None:
        if isinstance(event, PeerJoined | PeerLeft):
            self._metrics.peer_event(event)
        # An adapter logs its own notices, where it has their context.
        self._streams.control(event)


class _Downlink:
    """The control loop's watch port: builds wire messages, pushes to servers.

    Each server sends haptics to its pilot only, and state to every peer.
    """

    def __init__(self, servers: list[WatchServer]) -> None:
        self._servers = servers

    def send_haptic(self, cue: HapticCue) -> None:
        message = haptic_message(cue)
        for server in self._servers:
            server.push(message)

    def send_state(self, state: PushState) -> None:
        message = state_message(state)
        for server in self._servers:
            server.push(message)


class _Observer:
    """Metrics, the session recording and STATUS= lines from the loop."""

    def __init__(
        self,
        metrics: Metrics,
        runner: Runner,
        notifier: Notifier,
        recorder: SessionRecorder | None,
        trace: SignalTrace,
        latency: LatencyTrace,
    ) -> None:
        self._metrics = metrics
        self._latency = latency
        self._runner = runner
        self._notifier = notifier
        self._recorder = recorder
        self._trace = trace
        self._last_detection: object = None
        self._last_state = runner.state
        self.last_answer: PushState | None = None

    def on_setpoint(
        self,
        setpoint: SetpointFlu,
        now: float,
        written_at: float,
        arrivals: Sequence[float],
    ) -> None:
        # The histogram keeps its meaning: the oldest sample a setpoint reflects.
        self._metrics.setpoint(setpoint, written_at - arrivals[0] if arrivals else None)
        self._latency.setpoint_written(written_at, arrivals)
        if self._recorder is not None:
            self._recorder.setpoint(setpoint, now)

    def on_effect(
        self, effect: Effect, now: float, caused_by_sample_at: float | None
    ) -> None:
        if isinstance(effect, PushHaptic):
            self._metrics.haptic(effect.cue.kind, now, caused_by_sample_at)
            if effect.cue.kind is CueKind.ACK and caused_by_sample_at is not None:
                self._latency.ack(caused_by_sample_at, now)
        if isinstance(effect, PushState) and effect.gesture is not None:
            self.last_answer = effect  # what the machine said of the last gesture
        if isinstance(effect, PushState) and effect.state is not self._last_state:
            self._last_state = effect.state
            self._metrics.state(effect.state)
            self._notifier.status(f"{effect.state.value}: {effect.message}")
        if isinstance(effect, Takeoff):
            log.info("takeoff to %.1f m", effect.height_m)
        if self._recorder is not None:
            self._recorder.effect(effect, now)

    def on_sample(
        self, peer: str, sample: ImuSample, frame: SignalFrame, now: float
    ) -> None:
        self._metrics.sample()
        self._trace.push(peer, sample, frame)
        detection = self._runner.last_detection
        if detection is not None and detection is not self._last_detection:
            self._last_detection = detection
            self._metrics.gesture(detection.label)
            if self._recorder is not None:
                self._recorder.detection(detection, now)
        if self._recorder is not None:
            self._recorder.sample(sample, frame)


def _load_recogniser(config: Config) -> Recogniser:
    """Load the configured recogniser (the shipped starter model by default)."""
    r = config.recognition
    return load_recogniser(r.method, read_model(r.model) if r.model else None)


def _recording_directory(config: Config, environ: Mapping[str, str]) -> Path:
    """Return where session recordings go: next to the flight logs by default."""
    if config.recording.directory:
        return Path(config.recording.directory)
    if config.vehicle.tlog_directory:
        return Path(config.vehicle.tlog_directory)
    return default_tlog_directory(environ)


def _vehicle(config: Config, environ: Mapping[str, str]) -> VehicleLink:
    v = config.vehicle
    key = read_signing_key(v.signing_key_file) if v.signing_key_file else None
    settings = VehicleLinkSettings(
        autopilot=Autopilot(v.autopilot),
        endpoint=v.endpoint,
        setpoint_rate_hz=v.setpoint_rate_hz,
        heartbeat_timeout_s=v.heartbeat_timeout_s,
        command_timeout_s=v.command_timeout_s,
        command_attempts=v.command_attempts,
        telemetry_rate_hz=v.telemetry_rate_hz,
        flips_enabled=v.flips_enabled,
        flip_min_height_m=v.flip_min_height_m,
        flip_step_timeout_s=v.flip_step_timeout_s,
        takeoff_timeout_s=config.safety.takeoff_timeout_s,
        landing_timeout_s=config.safety.landing_timeout_s,
        gcs_system_id=v.gcs_system_id,
        signing_key=key,
    )
    tlog = None
    if v.tlog_enabled:
        directory = (
            Path(v.tlog_directory)
            if v.tlog_directory
            else default_tlog_directory(environ)
        )
        tlog = TlogWriter(
            directory,
            max_file_bytes=int(v.tlog_max_file_mb * 1024 * 1024),
            keep_files=v.tlog_keep_files,
        )
    return create_link(v.backend, settings, tlog=tlog)


async def run_daemon(config: Config, options: DaemonOptions | None = None) -> int:
    """Run the daemon until stopped; return the process exit code.

    Startup failures return before READY: 78 when a file the configuration
    names cannot be used (``wristlinkd.daemon.preflight`` lists them first),
    69 when a port or the vehicle is unavailable, 70 for an internal error.
    A clean stop returns 0; a stop that overruns ``shutdown_timeout_s``
    returns 70.
    """
    opts = options or DaemonOptions()
    loop = asyncio.get_running_loop()
    clock: Clock = opts.clock or loop.time
    notifier = notifier_from_environment(opts.environ)
    try:
        return await _Daemon(config, opts, clock, notifier).run()
    finally:
        notifier.close()


class _Daemon:
    def __init__(
        self, config: Config, opts: DaemonOptions, clock: Clock, notifier: Notifier
    ) -> None:
        self.config = config
        self.opts = opts
        self.clock = clock
        self.notifier = notifier
        self.stop = opts.stop or asyncio.Event()
        self.hurry = False
        self.metrics = Metrics()
        self.latency = LatencyTrace()

    # -- build ---------------------------------------------------------------

    def _build(self) -> None:
        c = self.config
        make_runner = self.opts.runner_factory or Runner
        recogniser = _load_recogniser(c)
        self.runner = make_runner(c.runner_settings(), recogniser)
        self.inbox = Inbox()
        self.registry = PeerRegistry(c.watch.peer_policy())
        limits = c.watch.decode_limits()
        self.streams = StreamMonitor(
            StreamSettings(
                max_gap_s=c.safety.watch_timeout_s / 2,
                needs_gyro=isinstance(recogniser, Spotter),
            )
        )
        sink = _Sink(self.inbox, self.metrics, self.streams)
        context, self.certificate = tls_context(c, self.opts.environ)
        files = web_files()
        self.trace = SignalTrace()
        common: dict[str, Any] = {
            "registry": self.registry,
            "sink": sink,
            "clock": self.clock,
        }
        self.servers: list[WatchServer] = []
        self.ws: WatchWebSocketServer | None = None
        self.udp: WatchUdpServer | None = None
        self.http: WatchHttpServer | None = None
        if (a := c.watch.websocket_address) is not None:
            self.ws = WatchWebSocketServer(
                a.host,
                a.port,
                ssl_context=context,
                limits=limits,
                pages=watch_pages(files, self.certificate),
                greeting=self._greeting,
                **common,
            )
            self.servers.append(self.ws)
        if (a := c.watch.udp_address) is not None:
            self.udp = WatchUdpServer(a.host, a.port, limits=limits, **common)
            self.servers.append(self.udp)
        if (a := c.watch.http_address) is not None:
            self.http = WatchHttpServer(
                a.host,
                a.port,
                routes={SENSORLOGGER_ROUTE: SensorLoggerDecoder()},
                ssl_context=context,
                limits=limits,
                **common,
            )
            self.servers.append(self.http)
        if (a := c.watch.sensagram_address) is not None:
            self.servers.append(
                SensaGramServer(
                    a.host, a.port, allowed_hosts=c.watch.sensagram_peers, **common
                )
            )
        if c.watch.sensorserver_url:
            self.servers.append(SensorServerClient(c.watch.sensorserver_url, **common))
        self.vehicle = _vehicle(c, self.opts.environ)
        self.watchdog = Watchdog(period_s=0.5, max_tick_age_s=1.0)
        recorder = None
        if c.recording.enabled:
            recorder = SessionRecorder(
                _recording_directory(c, self.opts.environ),
                {"device": "live session", "source": "wristlinkd run"},
            )
        self.recorder = recorder
        self.observer = _Observer(
            self.metrics,
            self.runner,
            self.notifier,
            recorder,
            self.trace,
            self.latency,
        )
        self.control = ControlLoop(
            self.runner,
            WatchFusion(FusionSettings()),
            self.inbox,
            self.vehicle,
            _Downlink(self.servers),
            self.clock,
            observer=self.observer,
            on_tick=self.watchdog.ticked,
        )
        self.status: StatusServer | None = None
        if (a := c.status.address) is not None:
            self.status = StatusServer(
                a.host,
                a.port,
                snapshot=self.snapshot,
                metrics=self.metrics.render,
                healthy=lambda: self.watchdog.healthy(self.clock()),
                token=c.watch.token,
                on_hold=lambda why: self.inbox.put_event(HoldRequested(why)),
                pages=status_pages(files),
                latency=self.latency.since,
            )

    def _greeting(self) -> StateReport:
        """Return the current state for a watch that just joined (read only)."""
        m = self.runner.machine
        return state_message(PushState(m.state, m.phase.value))

    def _watch_page(self) -> dict[str, Any] | None:
        """Return where the browser watch page is served (no token in it)."""
        a = self.config.watch.websocket_address
        if self.ws is None or a is None:
            return None
        cert = self.certificate
        return {
            "scheme": "https" if self.config.watch.tls else "http",
            "host": a.host,
            "port": self.ws.bound_port,
            "path": "/watch",
            # The LAN addresses the certificate names (the dashboard's QR
            # defaults to the first), and where a phone gets it to trust it.
            "addresses": list(cert.lan_addresses) if cert else [],
            "certificate": CERTIFICATE_PATH if cert else None,
            "fingerprint_sha256": cert.fingerprint_sha256 if cert else None,
        }

    def snapshot(self) -> dict[str, Any]:
        """Return the status JSON (non-finite numbers become null)."""
        finite: dict[str, Any] = finite_json(self._snapshot())
        return finite

    def _snapshot(self) -> dict[str, Any]:
        s = self.runner.status()
        t = self.vehicle.telemetry
        return {
            "state": s.state.value,
            "phase": s.phase,
            "last_gesture": s.last_gesture.value if s.last_gesture else None,
            "last_answer": answer_json(self.observer.last_answer),
            "last_detection": None
            if s.last_detection is None
            else {"label": s.last_detection.label, "score": s.last_detection.score},
            "scores": dict(s.scores),
            "threshold": s.threshold,
            "pose_rad": None
            if s.pose is None
            else {
                "roll": s.pose.roll_rad,
                "pitch": s.pose.pitch_rad,
                "yaw": s.pose.yaw_rad,
            },
            "setpoint": {
                "forward_m_s": s.setpoint.forward_m_s,
                "left_m_s": s.setpoint.left_m_s,
                "up_m_s": s.setpoint.up_m_s,
                "yaw_rate_rad_s": s.setpoint.yaw_rate_rad_s,
            },
            "watch_lost": s.watch_lost,
            "failsafe": s.failsafe,
            "haptic": {"level": s.haptic_level, "kind": s.haptic_kind},
            "vehicle": {
                "position_ned_m": t.position_ned_m,
                "height_m": t.height_m,
                "yaw_rad": t.yaw_rad,
                "armed": t.armed,
                "airborne": t.airborne,
                "mode": t.mode,
                "battery_fraction": t.battery_fraction,
                "link_ok": t.link_ok,
                "ready": t.ready,
                "ready_reason": t.ready_reason,
            },
            "envelope": {
                "min_height_m": self.config.envelope.min_height_m,
                "max_height_m": self.config.envelope.max_height_m,
            },
            "watch": watch_status(self.registry.status(), self.streams),
            "watch_page": self._watch_page(),
            "last_sample": self.trace.sample(),
            "signals": self.trace.signals(),
            "counters": {
                "ticks": self.control.ticks,
                "samples_in": self.inbox.samples_in,
                "samples_dropped": self.inbox.dropped_samples,
                "faults": self.runner.faults,
                "non_finite_inputs": self.runner.non_finite_inputs,
            },
        }

    # -- run -----------------------------------------------------------------

    async def run(self) -> int:
        try:
            self._build()
        except ModelError as e:
            log.error(
                "cannot load the recogniser: %s (check [recognition] method and model)",
                e,
            )
            return int(ExitCode.CONFIG)
        except ModuleNotFoundError as e:
            log.error(
                "%s: the mavsdk backend needs pip install 'wristlinkd[mavsdk]'", e
            )
            return int(ExitCode.CONFIG)
        except ValueError as e:  # a setting the backend cannot use (MAVSDK + ArduPilot)
            log.error("cannot start: %s", e)
            return int(ExitCode.CONFIG)
        except (OSError, ssl.SSLError, SigningKeyError) as e:
            # Building opens only what the configuration names (TLS files, the
            # signing key, the recording directory): a configuration problem,
            # which a restart cannot fix. `run` checks these first (preflight).
            log.error("cannot start: %s (run `wristlinkd check-config`)", e)
            return int(ExitCode.CONFIG)
        code = await self._open()
        if code is not None:
            await self._close_all()
            return code
        bound = Bound(
            self.ws.bound_port if self.ws else None,
            self.udp.bound_port if self.udp else None,
            self.http.bound_port if self.http else None,
            self.status.port if self.status else None,
        )
        ready = (
            f"ready: ws={bound.websocket_port} udp={bound.udp_port} "
            f"http={bound.http_port} status={bound.status_port} "
            f"vehicle={self.config.vehicle.autopilot}@{self.config.vehicle.url}"
        )
        log.info("%s", ready)
        self.notifier.ready(ready)
        if self.opts.on_ready is not None:
            self.opts.on_ready(bound)
        if self.opts.install_signal_handlers:
            self._signals()
        code = int(ExitCode.SOFTWARE)
        try:
            async with asyncio.TaskGroup() as tg:
                control = tg.create_task(self.control.run(self.stop), name="control")
                tg.create_task(self._pump_vehicle(), name="vehicle events")
                tg.create_task(self._watchdog(), name="watchdog")
                await self.stop.wait()
                await control
                code = await self._shutdown()
        except* Exception as group:
            log.error("internal error; stopping", exc_info=group)
            await self._emergency_stop()
            await self._close_all()
        return code

    async def _emergency_stop(self) -> None:
        """Zero, then land or loiter, without the runner (it may be what failed).

        A task of the daemon died (a bug the runner did not catch): the
        vehicle must not keep flying the last setpoint while systemd
        restarts us (ArduCopter would, for GUID_TIMEOUT).
        """
        land = self.config.safety.on_shutdown == "land"
        with contextlib.suppress(Exception):
            self.vehicle.stream(ZERO_SETPOINT)
            self.vehicle.command(Land() if land else Loiter())
            async with asyncio.timeout(self.config.safety.shutdown_timeout_s):
                await self._until_vehicle_settled(land)

    async def _open(self) -> int | None:
        """Bind listeners and connect the vehicle; return an exit code on failure."""
        try:
            for server in self.servers:
                await server.start()
            if self.status is not None:
                await self.status.start()
        except OSError as e:
            log.error("cannot listen: %s (is another wristlinkd running?)", e)
            return int(ExitCode.UNAVAILABLE)
        try:
            await self.vehicle.start()
            await self.vehicle.wait_heartbeat(self.config.vehicle.connect_timeout_s)
        except (TransportUnavailable, VehicleUnavailable, TimeoutError) as e:
            log.error("vehicle unavailable at %s: %s", self.config.vehicle.url, e)
            return int(ExitCode.UNAVAILABLE)
        return None

    def _signals(self) -> None:
        loop = asyncio.get_running_loop()

        def on_signal(name: str) -> None:
            if self.stop.is_set():
                log.warning("%s again: skipping the drain", name)
                self.hurry = True
            else:
                log.info("%s: stopping", name)
                self.stop.set()

        for sig in (signal.SIGTERM, signal.SIGINT):
            loop.add_signal_handler(sig, on_signal, sig.name)

    async def _pump_vehicle(self) -> None:
        async for event in self.vehicle.events():
            self.inbox.put_event(event)
            if self.stop.is_set():
                return

    async def _watchdog(self) -> None:
        usec = self.notifier.watchdog_usec
        if usec is None:
            return
        # Ping at half of WatchdogSec; a tick older than that is a stall.
        self.watchdog.period_s = usec / 1e6 / 2
        self.watchdog.max_tick_age_s = usec / 1e6 / 2
        await watchdog_loop(self.notifier, self.watchdog, self.clock, self.stop)

    async def _shutdown(self) -> int:
        c = self.config
        self.notifier.stopping()
        land = c.safety.on_shutdown == "land"
        # Zero and hold first, always (a second signal skips only the drain).
        self.control.shutdown(land=land)
        if not land:
            self.vehicle.command(Loiter())
        code = int(ExitCode.OK)
        try:
            async with asyncio.timeout(c.safety.shutdown_timeout_s):
                if not self.hurry:
                    await self._until_vehicle_settled(land)
                await self._close_all()
        except TimeoutError:
            log.error("shutdown overran %.1f s", c.safety.shutdown_timeout_s)
            code = int(ExitCode.SOFTWARE)
        return code

    async def _until_vehicle_settled(self, land: bool) -> None:
        """Wait until the autopilot shows the landing / loiter took (or idle).

        Zero setpoints keep streaming meanwhile (STYLE section 5.1): an
        operation still running, such as a flip's return to GUIDED, needs
        the stream, and the control loop has stopped.
        """
        wanted = ("LAND", "AUTO.LAND") if land else ("AUTO.LOITER", "GUIDED", "LOITER")
        period_s = 1.0 / self.config.vehicle.setpoint_rate_hz
        while not self.hurry:
            t = self.vehicle.telemetry
            if not t.link_ok or not t.armed or t.mode in wanted:
                return
            self.vehicle.stream(ZERO_SETPOINT)
            await asyncio.sleep(period_s)

    async def _close_all(self) -> None:
        for server in self.servers:
            with contextlib.suppress(Exception):
                await server.close("daemon shutting down")
        if self.status is not None:
            with contextlib.suppress(Exception):
                await self.status.close()
        with contextlib.suppress(Exception):
            await self.vehicle.close()
        if self.recorder is not None:
            self.recorder.close()
