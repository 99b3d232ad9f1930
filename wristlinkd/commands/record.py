"""``wristlinkd record``: record your own gestures from a live watch, guided."""

from __future__ import annotations

import argparse
import asyncio
import sys
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

from wristlinkd.commands._common import fail
from wristlinkd.commands._guided import (
    GuidedWatch,
    Listener,
    add_watch_arguments,
    drive,
    listener,
)
from wristlinkd.core.errors import ConfigError, ExitCode, UsageError

if TYPE_CHECKING:
    from wristlinkd.core.signals import ImuSample, SignalFrame
    from wristlinkd.learning.prompted import Prompt, SessionPlan

HELP = "record your own gestures from a live watch, guided"
DESCRIPTION = """\
A guided session: point the watch at this command's WebSocket listener
(ws://HOST:PORT/v1/watch, the [watch] websocket address, token and TLS of
--config, as for the daemon; a phone's browser opens the watch page at
http(s)://HOST:PORT/watch#token=TOKEN). Each repetition is prompted on the watch (the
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
    parser.add_argument(
        "--labels", default="up,down,left,right,circle", help="gestures, in order"
    )
    parser.add_argument("--repetitions", type=int, default=10, help="of each gesture")
    parser.add_argument("--subject", default="", help="who is recording (metadata)")
    add_watch_arguments(parser)
    parser.add_argument(
        "--generated",
        action="store_true",
        help="no watch: write a generated session of --labels x --repetitions "
        "(the kinematic forearm model; circle means circle_cw)",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed for --generated")


def run(args: argparse.Namespace) -> int:
    """Run the guided session until every repetition is recorded."""
    from wristlinkd.learning.prompted import SessionPlan

    try:
        plan = SessionPlan(
            labels=tuple(x.strip() for x in args.labels.split(",") if x.strip()),
            repetitions=args.repetitions,
            lead_in_s=args.lead_in_s,
            ready_s=args.ready_s,
            window_s=args.window_s,
            rest_s=args.rest_s,
        )
        if args.generated:
            return _generated(plan, args)
        where = listener(args)
    except ConfigError:
        raise
    except (UsageError, ValueError) as e:
        return fail(str(e), code=ExitCode.USAGE)
    return asyncio.run(_record(plan, where, args))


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


class _Recorder:
    """A guided recording: every sample a row, every repetition an event."""

    def __init__(self, out: TextIO, plan: SessionPlan) -> None:
        from wristlinkd.learning.prompted import PromptedSession

        self._out = out
        self._plan = plan
        self._session = PromptedSession(plan)

    @property
    def done(self) -> bool:
        return self._session.done

    @property
    def progress(self) -> tuple[int, int]:
        return self._session.completed, self._plan.total

    def start(self) -> list[Prompt]:
        return self._session.start()

    def next_deadline(self, now: float) -> float:
        return self._session.next_deadline()

    def on_sample(
        self, sample: ImuSample, frame: SignalFrame, now: float
    ) -> list[Prompt]:
        from wristlinkd.core.recording import format_row

        self._out.write(format_row(sample, frame))
        return self._session.on_sample(sample.watch_time_ms, now)

    def tick(self, now: float) -> list[Prompt]:
        from wristlinkd.core.recording import format_event

        prompts, events = self._session.tick(now)
        for e in events:
            self._out.write(format_event(e))
        return prompts


async def _record(plan: SessionPlan, where: Listener, args: argparse.Namespace) -> int:
    from wristlinkd.core.recording import format_header

    watch = GuidedWatch(where, "recording", lambda label: label)
    code = await watch.start()
    if code:
        return code
    try:
        # A small local file, written as samples arrive: blocking writes are
        # fine here (this process does nothing else).
        with Path(args.out).open("w", encoding="utf-8") as out:  # noqa: ASYNC230
            out.write(
                format_header(
                    {
                        "device": "live watch (wristlinkd record)",
                        "subject": args.subject or Path(args.out).stem,
                        "session": f"{plan.repetitions} x {','.join(plan.labels)}",
                    }
                )
            )
            recorder = _Recorder(out, plan)
            code = await drive(watch, recorder, args.watch_timeout_s)
    except OSError as e:
        return fail(f"cannot write {args.out}: {e.strerror}")
    finally:
        await watch.close("recording done")
    if code == int(ExitCode.OK):
        done, _ = recorder.progress
        print(f"recorded {done} repetitions -> {args.out}", file=sys.stderr)
    return code
