"""The guided sessions' watch link, shared by ``wristlinkd record`` and ``enrol``.

A session listens for the watch as the daemon does (the ``[watch]``
websocket address, token and TLS settings of ``--config``; the browser watch
page at ``/watch`` on the same listener), fuses every sample as the daemon
does, and shows every :class:`~wristlinkd.learning.prompted.Prompt` of the
pure session it drives on the watch (a ``state`` message whose ``state``
names the session and whose ``phase`` is the prompt's kind, and a buzz,
watch-protocol.md 4.8) and on the terminal (a progress bar).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

from wristlinkd.commands._common import fail, load_config
from wristlinkd.core.errors import ExitCode

if TYPE_CHECKING:
    import ssl

    from wristlinkd.adapters.watch_ws import Pages, WatchWebSocketServer
    from wristlinkd.core.inbox import SamplesReceived, WatchControl
    from wristlinkd.core.protocol import Haptic, StateReport
    from wristlinkd.core.signals import ImuSample, SignalFrame
    from wristlinkd.learning.prompted import Prompt

__all__ = [
    "GuidedSession",
    "GuidedWatch",
    "Listener",
    "ProgressBar",
    "add_watch_arguments",
    "cues_for",
    "drive",
    "listener",
]


def add_watch_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the listener, pace and timeout arguments of a guided session."""
    parser.add_argument(
        "--config", metavar="PATH", help="listener, token and TLS from here"
    )
    parser.add_argument(
        "--listen", metavar="HOST:PORT", help="override [watch] websocket (port 0: any)"
    )
    parser.add_argument("--token", help="override [watch] token")
    parser.add_argument("--lead-in-s", type=float, default=3.0, help="still time first")
    parser.add_argument("--ready-s", type=float, default=1.2, help="get-ready time")
    parser.add_argument("--window-s", type=float, default=2.5, help="time per gesture")
    parser.add_argument("--rest-s", type=float, default=1.5, help="rest after each")
    parser.add_argument(
        "--watch-timeout-s",
        type=float,
        default=120.0,
        help="give up if the watch sends nothing for this long",
    )


@dataclass(frozen=True, slots=True)
class Listener:
    """Where and how a guided session listens for the watch."""

    host: str
    port: int
    token: str
    ssl_context: ssl.SSLContext | None
    pages: Pages


def listener(args: argparse.Namespace) -> Listener:
    """Return the listener of ``args`` (``--config``, ``--listen``, ``--token``).

    Raises:
        ConfigError: for a bad configuration file.
        UsageError: for a bad ``--listen``.
    """
    from wristlinkd.core.endpoints import parse_host_port
    from wristlinkd.daemon.web import tls_context, watch_pages, web_files

    config = load_config(args.config)
    listen = args.listen or config.watch.websocket or "127.0.0.1:8765"
    address = parse_host_port(listen, allow_port_zero=True)
    context, certificate = tls_context(config, os.environ)
    return Listener(
        address.host,
        address.port,
        args.token or config.watch.token,
        context,
        watch_pages(web_files(), certificate),
    )


def cues_for(prompt: Prompt) -> list[tuple[float, Haptic]]:
    """Return the buzzes of a prompt as (delay_s, cue), in order.

    A light tap to get ready, a strong one to go, one tap for a check
    repetition recognised and two for one missed (a pattern every watch can
    render: an ``ack`` is one tap even without amplitude control, 10), a
    long one when done.
    """
    from wristlinkd.core.protocol import Haptic
    from wristlinkd.learning.prompted import PromptKind

    def ack(level: float, duration_s: float) -> Haptic:
        return Haptic(
            kind="ack", level=level, pulse_hz=0.0, duration_s=duration_s, ttl_s=1.0
        )

    taps = {
        PromptKind.READY: [(0.0, ack(0.4, 0.08))],
        PromptKind.GO: [(0.0, ack(1.0, 0.25))],
        PromptKind.RECOGNISED: [(0.0, ack(0.8, 0.15))],
        PromptKind.MISSED: [(0.0, ack(1.0, 0.12)), (0.3, ack(1.0, 0.12))],
        PromptKind.DONE: [(0.0, ack(0.6, 0.6))],
    }
    return taps.get(prompt.kind, [])


class _Sink:
    """The watch server's sink: a queue of the pilot's sample batches."""

    def __init__(self) -> None:
        self.samples: asyncio.Queue[SamplesReceived] = asyncio.Queue(256)

    def put_samples(self, batch: SamplesReceived) -> None:
        if self.samples.full():  # newest wins, as in the daemon
            self.samples.get_nowait()
        self.samples.put_nowait(batch)

    def put_control(self, event: WatchControl) -> None:
        return None


class GuidedWatch:
    """One watch on a WebSocket listener, prompted by state messages and buzzes.

    Args:
        where: the listener.
        state: the ``state`` of every prompt's message (``recording``,
            ``enrolling``).
        gesture_of: a prompt's label -> the message's ``gesture`` (the
            protocol's five gestures: both circle directions are ``circle``).
    """

    def __init__(
        self, where: Listener, state: str, gesture_of: Callable[[str], str]
    ) -> None:
        self.where = where
        self.state = state
        self._gesture_of = gesture_of
        self.sink = _Sink()
        self._server: WatchWebSocketServer | None = None
        self._last: StateReport | None = None
        self._later: list[asyncio.TimerHandle] = []
        self.last_sample = 0.0

    async def start(self) -> int:
        """Listen; print the addresses; return 0, or the exit code of a failure."""
        from wristlinkd.adapters.watch_ws import PATH, WatchWebSocketServer
        from wristlinkd.core.peers import PeerPolicy, PeerRegistry

        loop = asyncio.get_running_loop()
        w = self.where
        self._server = WatchWebSocketServer(
            w.host,
            w.port,
            registry=PeerRegistry(PeerPolicy(token=w.token)),
            sink=self.sink,
            clock=loop.time,
            ssl_context=w.ssl_context,
            pages=w.pages,
            greeting=lambda: self._last,  # a reloaded page is never blank
        )
        try:
            await self._server.start()
        except OSError as e:
            self._server = None
            return fail(
                f"cannot listen on {w.host}:{w.port}: {e.strerror}",
                "choose a free port with --listen HOST:PORT (0: any)",
                ExitCode.UNAVAILABLE,
            )
        host = f"[{w.host}]" if ":" in w.host else w.host
        tls = w.ssl_context is not None
        port = self._server.bound_port
        print(
            f"listening on {'wss' if tls else 'ws'}://{host}:{port}{PATH}\n"
            f"  watch page: {'https' if tls else 'http'}://{host}:{port}/watch"
            "#token=TOKEN",
            file=sys.stderr,
            flush=True,
        )
        self.last_sample = loop.time()
        return int(ExitCode.OK)

    async def close(self, reason: str) -> None:
        """Say bye to every watch and stop listening."""
        for handle in self._later:
            handle.cancel()
        if self._server is not None:
            await self._server.close(reason)

    def show(self, prompt: Prompt) -> None:
        """Send one prompt to every watch (and its buzzes to the pilot)."""
        from wristlinkd.core.protocol import StateReport
        from wristlinkd.learning.prompted import PromptKind

        assert self._server is not None, "start() first"
        self._last = StateReport(
            state=self.state,
            phase=prompt.kind.value,
            gesture=None if prompt.label is None else self._gesture_of(prompt.label),
            accepted=prompt.kind is not PromptKind.MISSED,
            message=prompt.message,
        )
        self._server.push(self._last)
        loop = asyncio.get_running_loop()
        self._later = [h for h in self._later if not h.cancelled()]
        for delay_s, cue in cues_for(prompt):
            if delay_s <= 0.0:
                self._server.push(cue)
            else:
                self._later.append(loop.call_later(delay_s, self._server.push, cue))

    async def next_batch(self, deadline: float) -> SamplesReceived | None:
        """Return the next batch, or ``None`` at ``deadline`` (0.5 s at most)."""
        loop = asyncio.get_running_loop()
        wait = max(min(deadline - loop.time(), 0.5), 0.0)
        with contextlib.suppress(TimeoutError):
            batch = await asyncio.wait_for(self.sink.samples.get(), wait)
            self.last_sample = loop.time()
            return batch
        return None


class GuidedSession(Protocol):
    """What :func:`drive` runs: a pure schedule and what it does with samples."""

    @property
    def done(self) -> bool: ...

    @property
    def progress(self) -> tuple[int, int]:
        """Return (repetitions done, repetitions planned)."""
        ...

    def start(self) -> list[Prompt]: ...

    def next_deadline(self, now: float) -> float: ...

    def on_sample(
        self, sample: ImuSample, frame: SignalFrame, now: float
    ) -> list[Prompt]: ...

    def tick(self, now: float) -> list[Prompt]: ...


async def drive(
    watch: GuidedWatch, session: GuidedSession, watch_timeout_s: float
) -> int:
    """Run ``session`` on ``watch`` until it is done; return an exit code.

    Samples are fused as the daemon fuses them (:class:`WatchFusion`) and
    handed to the session with their arrival time; the session is ticked at
    its deadlines. No sample for ``watch_timeout_s``: exit 69.
    """
    from wristlinkd.core.fusion import WatchFusion

    loop = asyncio.get_running_loop()
    fusion = WatchFusion()
    bar = ProgressBar(session.progress[1])

    def show(prompts: list[Prompt]) -> None:
        for p in prompts:
            watch.show(p)
            done, total = session.progress
            bar.update(done, total, p.message or p.kind.value)

    try:
        show(session.start())
        while not session.done:
            batch = await watch.next_batch(session.next_deadline(loop.time()))
            if batch is not None:
                for sample in batch.samples:
                    frame = fusion.update(sample)
                    show(session.on_sample(sample, frame, batch.now))
            elif loop.time() - watch.last_sample > watch_timeout_s:
                done, total = session.progress
                return fail(
                    f"no samples from the watch for {watch_timeout_s:g} s",
                    f"{done} of {total} repetitions were done; is the watch "
                    "streaming to the address above, with the right token?",
                    ExitCode.UNAVAILABLE,
                )
            show(session.tick(loop.time()))
    finally:
        bar.close()
    return int(ExitCode.OK)


class ProgressBar:
    """A rich progress bar on a terminal, plain lines otherwise."""

    def __init__(self, total: int) -> None:
        self._total = total
        self._last = ""
        self._progress = None
        if sys.stderr.isatty():
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
            )

            self._progress = Progress(
                TextColumn("[bold]{task.description:<24}"),
                BarColumn(),
                MofNCompleteColumn(),
            )
            self._progress.start()
            self._task = self._progress.add_task("", total=total)

    def update(self, done: int, total: int, message: str) -> None:
        """Show ``done`` of ``total`` and the latest prompt."""
        if self._progress is not None:
            self._progress.update(
                self._task, completed=done, total=total, description=message
            )
        elif message != self._last:
            print(f"[{done}/{total}] {message}", file=sys.stderr, flush=True)
        self._last = message

    def close(self) -> None:
        """Stop drawing."""
        if self._progress is not None:
            self._progress.stop()
