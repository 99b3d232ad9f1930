"""``wristlinkd enrol``: the first run, personalise the recogniser on the watch."""

from __future__ import annotations

import argparse
import asyncio
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from wristlinkd.commands._common import emit_json, fail
from wristlinkd.commands._gestures import parse_options
from wristlinkd.commands._guided import (
    GuidedWatch,
    Listener,
    add_watch_arguments,
    drive,
    listener,
)
from wristlinkd.core.errors import (
    ConfigError,
    DatasetError,
    ExitCode,
    ModelError,
    UsageError,
)

if TYPE_CHECKING:
    from wristlinkd.core.recording import Recording
    from wristlinkd.core.signals import ImuSample, SignalFrame
    from wristlinkd.learning.enrolment import Enrolment
    from wristlinkd.learning.prompted import Prompt

HELP = "first run: personalise the recogniser from a few repetitions, on the watch"
DESCRIPTION = """\
The first-run flow: three of each gesture, a check, done. Point the watch at
this command's WebSocket listener as for `wristlinkd record` (ws://HOST:PORT
/v1/watch, the [watch] websocket address, token and TLS of --config; a
phone's browser opens the watch page at http(s)://HOST:PORT/watch#token=TOKEN).

1. Collect: every repetition is prompted on the watch (the gesture's name, a
   light buzz to get ready, a strong buzz to go: perform it then) and on the
   terminal with a progress bar.
2. Adapt: the base model (--base: the shipped starter, or a model file) is
   personalised with the repetitions (the method's adapt path, as `wristlinkd
   train --adapt`); the watch shows "adapting" meanwhile.
3. Check: each gesture once more, streamed through the personalised
   recogniser as it comes; each result goes to the watch at once
   (recognised: one tap; missed: two taps and the gesture marked).
   A missed gesture is collected again and the model adapted once more, up
   to --retries times.
4. Done: the model file is written (--out), with what passed and what did
   not, and the configuration line that makes the daemon use it.

Online adaptation, offline: with --from SESSION.csv (repeatable; the daemon's
session recordings, [recording] enabled = true) there is no watch: every
gesture the pilot confirmed by continuing (no other gesture within
--confirm-s; a wrong command is usually corrected at once) becomes a
repetition, and the base (typically your enrolled model) is personalised
with them.

Exit status: 0 every gesture passed the check; 1 some still missed (the
model is written all the same); 2 usage; 65 a bad base model or unusable
repetitions; 66 no --base file; 69 no watch (or the port is taken); 78 bad
--config.

examples:
  wristlinkd enrol --out me.json                        # the starter, 3 of each
  wristlinkd enrol --out me.json --keep-recording me.csv
  wristlinkd enrol --base me.json --labels circle_ccw --out me2.json
  wristlinkd train me.csv --adapt starter --out me.json  # again later, offline
  wristlinkd enrol --from session-20260101-120000.csv --base me.json --out me.json
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add this command's arguments."""
    parser.add_argument(
        "--out", required=True, metavar="MODEL", help="personalised model to write"
    )
    parser.add_argument(
        "--base",
        default="starter",
        metavar="MODEL",
        help="model to personalise: 'starter' (the shipped one, default) or a file",
    )
    parser.add_argument(
        "--method",
        default="default",
        help="recogniser method (default: the base file's, or the default method)",
    )
    parser.add_argument(
        "--labels",
        help="gestures to enrol, in prompt order (default: every label of the base)",
    )
    parser.add_argument(
        "--repetitions", type=int, default=3, help="of each gesture (default: 3)"
    )
    parser.add_argument(
        "--check-repetitions",
        type=int,
        default=1,
        help="of each gesture in the check (default: 1)",
    )
    parser.add_argument(
        "--retries",
        type=int,
        default=1,
        help="how often a gesture the check misses is collected again (default: 1)",
    )
    parser.add_argument(
        "--keep-recording",
        metavar="CSV",
        help="also write every repetition as a recording, to train on again later",
    )
    parser.add_argument(
        "--subject", default="me", help="who is enrolling (recording metadata)"
    )
    parser.add_argument(
        "--option",
        action="append",
        default=[],
        metavar="KEY=NUMBER",
        help="an adaptation option of the method, e.g. adapt_epochs=8 (repeatable)",
    )
    parser.add_argument(
        "--from",
        dest="sessions",
        action="append",
        default=[],
        metavar="SESSION_CSV",
        help="no watch: learn from the gestures confirmed in these daemon "
        "session recordings (repeatable)",
    )
    parser.add_argument(
        "--confirm-s",
        type=float,
        default=3.0,
        help="with --from: a gesture is confirmed when no other follows within "
        "this long (default: 3)",
    )
    parser.add_argument("--json", action="store_true", help="print a JSON summary")
    add_watch_arguments(parser)


#: The order gestures are prompted in when --labels is not given.
_ORDER = ("up", "down", "left", "right", "circle", "circle_cw", "circle_ccw")


def run(args: argparse.Namespace) -> int:
    """Enrol: collect, adapt, check (again where missed), write the model."""
    from wristlinkd.adapters.model_files import read_model, starter_model
    from wristlinkd.core.methods import load_recogniser, method_for, method_names
    from wristlinkd.learning import methods
    from wristlinkd.learning.enrolment import Enrolment, EnrolmentPlan
    from wristlinkd.learning.prompted import SessionPlan

    try:
        options = parse_options(args.option)
        pace = SessionPlan(
            lead_in_s=args.lead_in_s,
            ready_s=args.ready_s,
            window_s=args.window_s,
            rest_s=args.rest_s,
        )
    except (UsageError, ValueError) as e:
        return fail(str(e), code=ExitCode.USAGE)
    if args.method not in method_names():
        return fail(
            f"no method {args.method!r}",
            f"choose one of {', '.join(method_names())}",
            ExitCode.USAGE,
        )
    try:
        if args.base == "starter":
            base = starter_model(args.method)
        elif not Path(args.base).is_file():
            return fail(
                f"no base model {args.base}",
                "give a model file (`wristlinkd train --out`) or --base starter",
                ExitCode.NOINPUT,
            )
        else:
            base = read_model(args.base)
        method = method_for(args.method, base).name
        if methods.resolve(method).adapt is None:
            return fail(
                f"method {method!r} cannot personalise a model",
                "use --method spotter or correlation (or a base model of them)",
                ExitCode.USAGE,
            )
        known = load_recogniser(method, base).labels
    except ModelError as e:
        return fail(str(e), "check --base and --method", ExitCode.DATAERR)
    if args.labels:
        labels = tuple(x.strip() for x in args.labels.split(",") if x.strip())
        unknown = [x for x in labels if x not in known]
        if unknown:
            return fail(
                f"the base model has no gesture {unknown[0]!r}",
                f"it has {', '.join(known)}",
                ExitCode.USAGE,
            )
    else:
        labels = tuple(sorted(known, key=lambda x: (_rank(x), x)))
    if args.sessions:
        return _from_sessions(args, method, base, labels, options)
    try:
        plan = EnrolmentPlan(
            labels=labels,
            repetitions=args.repetitions,
            check_repetitions=args.check_repetitions,
            retries=args.retries,
            pace=pace,
            person=f"recording:{args.subject}",
        )
        where = listener(args)
    except ConfigError:
        raise
    except (UsageError, ValueError) as e:
        return fail(str(e), code=ExitCode.USAGE)
    flow = _Flow(Enrolment(plan), method, base, options, args.subject)
    code = asyncio.run(_enrol(flow, where, args))
    if code != int(ExitCode.OK):
        return code
    return _finish(flow, args)


def _rank(label: str) -> int:
    return _ORDER.index(label) if label in _ORDER else len(_ORDER)


class _Flow:
    """An :class:`Enrolment` driven on the watch, adapting in a thread."""

    def __init__(
        self,
        enrolment: Enrolment,
        method: str,
        base: bytes,
        options: dict[str, float],
        subject: str,
    ) -> None:
        self.enrolment = enrolment
        self.method = method
        self.base = base
        self.options = options
        self.subject = subject
        self.model: bytes | None = None
        self.report: tuple[str, ...] = ()
        self.rows: list[str] = []  # the samples the enrolment took, as CSV rows
        self._adapting: asyncio.Task[tuple[bytes, tuple[str, ...]]] | None = None

    @property
    def done(self) -> bool:
        from wristlinkd.learning.enrolment import Stage

        return self.enrolment.stage is Stage.DONE

    @property
    def progress(self) -> tuple[int, int]:
        return self.enrolment.progress

    def start(self) -> list[Prompt]:
        return self.enrolment.start()

    def next_deadline(self, now: float) -> float:
        if self._adapting is not None:
            return now + 0.1  # look at the adaptation again soon
        return self.enrolment.next_deadline()

    def on_sample(
        self, sample: ImuSample, frame: SignalFrame, now: float
    ) -> list[Prompt]:
        from wristlinkd.core.recording import format_row
        from wristlinkd.learning.enrolment import Stage

        if self.enrolment.stage in (Stage.COLLECTING, Stage.CHECKING):
            self.rows.append(format_row(sample, frame))
        return self.enrolment.on_frame(frame, now)

    def tick(self, now: float) -> list[Prompt]:
        """Advance the enrolment; start the adaptation, or take its result.

        Raises:
            DatasetError: the repetitions hold no usable gesture.
            ModelError: the base cannot be personalised.
        """
        from wristlinkd.core.methods import load_recogniser
        from wristlinkd.learning.enrolment import Stage

        prompts = self.enrolment.tick(now)
        if self.enrolment.stage is Stage.ADAPTING and self._adapting is None:
            data = self.enrolment.training_data()
            # Seconds of numpy: off the event loop, so the watch stays served.
            self._adapting = asyncio.ensure_future(asyncio.to_thread(self._adapt, data))
        if self._adapting is not None and self._adapting.done():
            task, self._adapting = self._adapting, None
            self.model, self.report = task.result()
            recogniser = load_recogniser(self.method, self.model)
            prompts += self.enrolment.adapted(recogniser)
        return prompts

    def _adapt(self, data: tuple[Recording, ...]) -> tuple[bytes, tuple[str, ...]]:
        from wristlinkd.learning.enrolment import personalise

        trained = personalise(self.method, self.base, data, self.options)
        return trained.model, trained.report

    async def stop(self) -> None:
        """Wait for an adaptation still running (a thread cannot be cancelled)."""
        if self._adapting is not None:
            await asyncio.gather(self._adapting, return_exceptions=True)


async def _enrol(flow: _Flow, where: Listener, args: argparse.Namespace) -> int:
    from wristlinkd.learning.scoring import CLASS_OF

    watch = GuidedWatch(where, "enrolling", lambda label: CLASS_OF.get(label, label))
    code = await watch.start()
    if code:
        return code
    try:
        return await drive(watch, flow, args.watch_timeout_s)
    except DatasetError as e:
        return fail(
            f"cannot personalise with these repetitions: {e}",
            "perform each gesture after the strong buzz, within the window "
            "(--window-s), and run again",
            ExitCode.DATAERR,
        )
    except ModelError as e:
        return fail(f"cannot personalise the base model: {e}", code=ExitCode.DATAERR)
    finally:
        await flow.stop()
        await watch.close("enrolment done")


def _finish(flow: _Flow, args: argparse.Namespace) -> int:
    """Write the model (and the recording); print what passed and how to use it."""
    from wristlinkd.core.recording import format_header
    from wristlinkd.learning.prompted import shown

    e = flow.enrolment
    assert flow.model is not None, "an enrolment is done only after a check"
    out = Path(args.out)
    try:
        out.write_bytes(flow.model)
    except OSError as err:
        return fail(f"cannot write {out}: {err.strerror}")
    if args.keep_recording:
        events = [ev for r in e.rounds() for ev in r.events]
        meta = {
            "device": "live watch (wristlinkd enrol)",
            "subject": flow.subject,
            "session": f"enrolment: {e.plan.repetitions} x {','.join(e.plan.labels)}, "
            f"{e.attempts} check(s)",
        }
        try:
            with Path(args.keep_recording).open("w", encoding="utf-8") as f:
                f.write(format_header(meta, events))
                f.writelines(flow.rows)
        except OSError as err:
            return fail(f"cannot write {args.keep_recording}: {err.strerror}")
    failed = e.failed
    history: dict[str, list[str]] = {label: [] for label in e.plan.labels}
    for c in e.checks:
        history[c.label].append(
            "recognised"
            if c.passed
            else f"missed (saw {shown(c.recognised)})"
            if c.recognised
            else "missed"
        )
    passed = [label for label in e.plan.labels if label not in failed]
    config_line = f'model = "{out.resolve()}"'
    if args.json:
        emit_json(
            {
                "out": str(out),
                "method": flow.method,
                "passed": passed,
                "failed": list(failed),
                "checks": {k: v for k, v in history.items()},
                "adaptations": e.attempts,
                "repetitions": sum(len(r.events) for r in e.training_data()),
                "recording": args.keep_recording,
                "config": f"[recognition] {config_line}",
            }
        )
    else:
        total = len(e.plan.labels)
        print(
            f"enrolment: {len(passed)} of {total} gestures recognised in the check "
            f"({e.attempts} adaptation{'s' if e.attempts != 1 else ''})"
        )
        for label, results in history.items():
            print(f"  {shown(label):<12} {', then '.join(results)}")
        for line in flow.report:
            print(f"  {line}")
        print(f"model: {out} ({flow.method}, personalised)")
        if args.keep_recording:
            print(
                f"recording: {args.keep_recording} (train again later: wristlinkd "
                f"train {args.keep_recording} --adapt {args.base} --out {out})"
            )
        print("use it: in your config.toml, under [recognition]:")
        print(f"  {config_line}")
        print("then: wristlinkd run --config config.toml")
        if failed:
            print(
                "still missed: "
                + ", ".join(shown(x) for x in failed)
                + f"; enrol them again: wristlinkd enrol --base {out} --labels "
                + ",".join(failed)
                + f" --out {out}"
            )
    sys.stdout.flush()
    return int(ExitCode.FAILURE) if failed else int(ExitCode.OK)


def _from_sessions(
    args: argparse.Namespace,
    method: str,
    base: bytes,
    labels: tuple[str, ...],
    options: dict[str, float],
) -> int:
    """Personalise ``base`` with the confirmed gestures of session recordings."""
    from wristlinkd.commands._gestures import progress_bar
    from wristlinkd.core.recording import parse_recording
    from wristlinkd.learning.enrolment import confirmed_in_session, personalise

    if args.keep_recording:
        return fail(
            "--keep-recording is for a live enrolment",
            "the session recordings are the data already",
            ExitCode.USAGE,
        )
    reps: list[Recording] = []
    per_file: dict[str, dict[str, int]] = {}
    with progress_bar("adapting") as progress:
        steps = len(args.sessions) + 1
        for i, name in enumerate(args.sessions):
            progress(i, steps, name)
            try:
                text = Path(name).read_text(encoding="utf-8")
            except OSError as e:
                return fail(
                    f"cannot read {name}: {e.strerror}",
                    "give session recordings ([recording] enabled = true)",
                    ExitCode.NOINPUT,
                )
            try:
                got = confirmed_in_session(
                    parse_recording(text), confirm_s=args.confirm_s
                )
            except DatasetError as e:
                return fail(f"{name}: {e}", code=ExitCode.DATAERR)
            except UsageError as e:
                return fail(str(e), code=ExitCode.USAGE)
            kept = [r for r in got.repetitions if r.events[0].label in labels]
            reps += kept
            per_file[name] = {
                "detections": got.detections,
                "confirmed": len(got.repetitions),
                "used": len(kept),
                "dropped": got.dropped,
                "unconfirmed": got.unconfirmed,
            }
        if not reps:
            return fail(
                "no confirmed gestures of "
                + ", ".join(labels)
                + " in "
                + ", ".join(args.sessions),
                "fly with [recording] enabled = true; a gesture counts when no "
                "other follows within --confirm-s",
                ExitCode.DATAERR,
            )
        progress(steps - 1, steps, "personalising")
        try:
            trained = personalise(method, base, reps, options)
        except (DatasetError, ModelError) as e:
            return fail(f"cannot personalise: {e}", code=ExitCode.DATAERR)
    out = Path(args.out)
    try:
        out.write_bytes(trained.model)
    except OSError as e:
        return fail(f"cannot write {out}: {e.strerror}")
    counts: dict[str, int] = {}
    for r in reps:
        counts[r.events[0].label] = counts.get(r.events[0].label, 0) + 1
    config_line = f'model = "{out.resolve()}"'
    if args.json:
        emit_json(
            {
                "out": str(out),
                "method": method,
                "sessions": per_file,
                "repetitions": counts,
                "config": f"[recognition] {config_line}",
            }
        )
    else:
        for name, c in per_file.items():
            print(
                f"{name}: {c['detections']} gestures, {c['confirmed']} confirmed "
                f"({c['used']} used), {c['dropped']} corrected, "
                f"{c['unconfirmed']} too near the end"
            )
        print(
            "personalised with "
            + ", ".join(f"{n} {label}" for label, n in counts.items())
        )
        for line in trained.report:
            print(f"  {line}")
        print(f"model: {out} ({method}, personalised)")
        print("use it: in your config.toml, under [recognition]:")
        print(f"  {config_line}")
    sys.stdout.flush()
    return int(ExitCode.OK)
