"""``wristlinkd record``: record your own gestures from a live watch, guided."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import sys
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

from wristlinkd.commands._common import fail, load_config
from wristlinkd.core.errors import ConfigError, ExitCode, UsageError

if TYPE_CHECKING:
    from wristlinkd.adapters.watch_ws import WatchWebSocketServer
    from wristlinkd.core.inbox import SamplesReceived, WatchControl
    from wristlinkd.learning.prompted import Prompt, SessionPlan

HELP = "record your own gestures from a live watch, guided"
DESCRIPTION = """\
A guided session: point the watch at this command's WebSocket listener
(ws://HOST:PORT/v1/watch, the [watch] websocket address and token of
--config, as for the daemon). Each repetition is prompted on the watch (the
gesture's name in a state message, a light buzz to get ready, a strong buzz
to go) and on the terminal with a progress bar. The samples, the fused
orientation and one labelled event per repetition are written as a
recording (README "Gestures": the recording format), ready for
`wristlinkd train`.

  wristlinkd record --out me.csv                      # 5 gestures x 10
  wristlinkd record --generated --out demo.csv        # no watch: generated
  wristlinkd train me.csv --out me.json               # your own templates
  wristlinkd train me.csv --adapt starter --out me.json   # or adapt the starter
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add this command's arguments."""
    parser.add_argument(
        "--out", required=True, metavar="CSV", help="recording to write"
    )
    parser.add_argument("--config", metavar="PATH", help="listener and token from here")
    parser.add_argument(
        "--listen", metavar="HOST:PORT", help="override [watch] websocket (port 0: any)"
    )
    parser.add_argument("--token", help="override [watch] token")
    parser.add_argument(
        "--labels", default="up,down,left,right,circle", help="gestures, in order"
    )
    parser.add_argument("--repetitions", type=int, default=10, help="of each gesture")
    parser.add_argument("--subject", default="", help="who is recording (metadata)")
    parser.add_argument("--lead-in-s", type=float, default=3.0, help="still time first")
    parser.add_argument("--ready-s", type=float, default=1.2, help="get-ready time")
    parser.add_argument("--window-s", type=float, default=2.5, help="time per gesture")
    parser.add_argument("--rest-s", type=float, default=1.5, help="rest after each")
    parser.add_argument(
        "--generated",
        action="store_true",
        help="no watch: write a generated session of --labels x --repetitions "
        "(the kinematic forearm model; circle means circle_cw)",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed for --generated")
    parser.add_argument(
        "--watch-timeout-s",
        type=float,
        default=120.0,
        help="give up if the watch sends nothing for this long",
    )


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


def run(args: argparse.Namespace) -> int:
    """Run the guided session until every repetition is recorded."""
    from wristlinkd.core.endpoints import parse_host_port
    from wristlinkd.learning.prompted import SessionPlan

    try:
        config = load_config(args.config)
        listen = args.listen or config.watch.websocket or "127.0.0.1:8765"
        address = parse_host_port(listen, allow_port_zero=True)
        plan = SessionPlan(
            labels=tuple(x.strip() for x in args.labels.split(",") if x.strip()),
            repetitions=args.repetitions,
            lead_in_s=args.lead_in_s,
            ready_s=args.ready_s,
            window_s=args.window_s,
            rest_s=args.rest_s,
        )
    except ConfigError:
        raise
    except (UsageError, ValueError) as e:
        return fail(str(e), code=ExitCode.USAGE)
    if args.generated:
        return _generated(plan, args)
    token = args.token or config.watch.token
    return asyncio.run(_record(plan, address.host, address.port, token, args))


def _generated(plan: SessionPlan, args: argparse.Namespace) -> int:
    """Write a generated session (for replay, demos and trying things out)."""
    import numpy as np

    from wristlinkd.core.recording import format_recording
    from wristlinkd.learning.forearm import (
        GESTURE_LABELS,
        generate_session,
        random_person,
    )

    labels = [
        "circle_cw" if plan.label_of(i) == "circle" else plan.label_of(i)
        for i in range(plan.total)
    ]
    unknown = sorted(set(labels) - set(GESTURE_LABELS))
    if unknown:
        return fail(
            f"the generator has no gesture {unknown[0]!r}",
            f"it has {', '.join(GESTURE_LABELS)}",
            ExitCode.USAGE,
        )
    rng = np.random.default_rng(args.seed)
    rec = generate_session(
        rng,
        random_person(rng),
        labels,
        meta={
            "subject": args.subject or f"generated-{args.seed}",
            "source": "generated",
        },
    )
    try:
        Path(args.out).write_text(format_recording(rec), encoding="utf-8")
    except OSError as e:
        return fail(f"cannot write {args.out}: {e.strerror}")
    print(f"generated {len(labels)} repetitions -> {args.out}", file=sys.stderr)
    return int(ExitCode.OK)


def _haptic_for(prompt: Prompt) -> tuple[float, float] | None:
    """Return (level, duration_s) of the buzz for a prompt, if any."""
    from wristlinkd.learning.prompted import PromptKind

    if prompt.kind is PromptKind.READY:
        return 0.4, 0.08
    if prompt.kind is PromptKind.GO:
        return 1.0, 0.25
    if prompt.kind is PromptKind.DONE:
        return 0.6, 0.6
    return None


async def _record(
    plan: SessionPlan,
    host: str,
    port: int,
    token: str,
    args: argparse.Namespace,
) -> int:
    from wristlinkd.adapters.watch_ws import PATH, WatchWebSocketServer
    from wristlinkd.core.peers import PeerPolicy, PeerRegistry

    loop = asyncio.get_running_loop()
    sink = _Sink()
    server = WatchWebSocketServer(
        host,
        port,
        registry=PeerRegistry(PeerPolicy(token=token)),
        sink=sink,
        clock=loop.time,
    )
    try:
        await server.start()
    except OSError as e:
        return fail(
            f"cannot listen on {host}:{port}: {e.strerror}", code=ExitCode.UNAVAILABLE
        )
    try:
        url_host = f"[{host}]" if ":" in host else host
        print(
            f"listening on ws://{url_host}:{server.bound_port}{PATH}",
            file=sys.stderr,
            flush=True,
        )
        # A small local file, written as samples arrive: blocking writes are
        # fine here (this process does nothing else).
        with Path(args.out).open("w", encoding="utf-8") as out:  # noqa: ASYNC230
            return await _session(out, plan, server, sink, args)
    except OSError as e:
        return fail(f"cannot write {args.out}: {e.strerror}")
    finally:
        await server.close("recording done")


async def _session(
    out: TextIO,
    plan: SessionPlan,
    server: WatchWebSocketServer,
    sink: _Sink,
    args: argparse.Namespace,
) -> int:
    from wristlinkd.core.fusion import WatchFusion
    from wristlinkd.core.protocol import Haptic, StateReport
    from wristlinkd.core.recording import format_event, format_header, format_row
    from wristlinkd.learning.prompted import PromptedSession

    loop = asyncio.get_running_loop()
    meta = {
        "device": "live watch (wristlinkd record)",
        "subject": args.subject or Path(args.out).stem,
        "session": f"{plan.repetitions} x {','.join(plan.labels)}",
    }
    out.write(format_header(meta))
    session = PromptedSession(plan)
    fusion = WatchFusion()
    bar = _Bar(plan.total)

    def show(prompts: list[Prompt]) -> None:
        for p in prompts:
            server.push(
                StateReport(
                    state="recording",
                    phase=p.kind.value,
                    gesture=p.label,
                    message=p.message,
                )
            )
            buzz = _haptic_for(p)
            if buzz is not None:
                level, duration = buzz
                server.push(
                    Haptic(
                        kind="ack",
                        level=level,
                        pulse_hz=0.0,
                        duration_s=duration,
                        ttl_s=1.0,
                    )
                )
            bar.update(session.completed, p.message or p.kind.value)

    code = int(ExitCode.OK)
    try:
        show(session.start())
        last_sample = loop.time()
        while not session.done:
            wait = min(session.next_deadline() - loop.time(), 0.5)
            batch = None
            with contextlib.suppress(TimeoutError):
                batch = await asyncio.wait_for(sink.samples.get(), max(wait, 0.0))
            if batch is not None:
                last_sample = loop.time()
                for sample in batch.samples:
                    out.write(format_row(sample, fusion.update(sample)))
                    show(session.on_sample(sample.watch_time_ms, batch.now))
            elif loop.time() - last_sample > args.watch_timeout_s:
                code = fail(
                    f"no samples from the watch for {args.watch_timeout_s:g} s",
                    f"{session.completed} of {plan.total} repetitions were recorded",
                    ExitCode.UNAVAILABLE,
                )
                break
            prompts, events = session.tick(loop.time())
            for e in events:
                out.write(format_event(e))
            show(prompts)
        out.flush()
    finally:
        bar.close()
    if code == int(ExitCode.OK):
        print(
            f"recorded {session.completed} repetitions -> {args.out}", file=sys.stderr
        )
    return code


class _Bar:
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
                TextColumn("[bold]{task.description:<16}"),
                BarColumn(),
                MofNCompleteColumn(),
            )
            self._progress.start()
            self._task = self._progress.add_task("", total=total)

    def update(self, done: int, message: str) -> None:
        if self._progress is not None:
            self._progress.update(self._task, completed=done, description=message)
        elif message != self._last:
            print(f"[{done}/{self._total}] {message}", file=sys.stderr, flush=True)
        self._last = message

    def close(self) -> None:
        if self._progress is not None:
            self._progress.stop()
