"""`wristlinkd enrol`: a scripted watch follows the prompts of a real enrol process.

The watch is a real ``websockets`` client on 127.0.0.1 streaming a generated
person's motion (:class:`~wristlinkd.scenario.motion.WatchMotion`) at its
real rate: still until the ``go`` cue, then the prompted gesture (or what
``perform`` says instead), then still again.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import re
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from websockets.asyncio.client import connect
from websockets.exceptions import ConnectionClosed

from tests.conftest import WAIT_S
from wristlinkd.core.methods import load_recogniser
from wristlinkd.core.protocol import Haptic, StateReport, decode_downlink_json
from wristlinkd.core.recording import parse_recording
from wristlinkd.core.signals import ImuSample
from wristlinkd.learning.forearm import Person
from wristlinkd.scenario.motion import WatchMotion

TOKEN = "a-test-pairing-token"
#: Short prompts so a whole enrolment takes seconds: a gesture of this person
#: lasts about 1.1 s and is recognised within 0.3 s of its end, before the
#: rest ends; the spotter needs about a second of still forearm between two
#: gestures (with 0.5 s it misses most), which the rest gives.
PACE = ["--lead-in-s", "0.3", "--ready-s", "0.1", "--window-s", "1.2",
        "--rest-s", "1.0"]  # fmt: skip
PERSON = Person(speed=0.75)

Perform = Callable[[str, int], str | None]


def _label(message: str) -> str:
    """Return the gesture a ``go`` message names: ``CIRCLE CW NOW`` -> circle_cw."""
    return message.removesuffix(" NOW").strip().lower().replace(" ", "_")


class ScriptedWatch:
    """A person wearing the watch who does what the prompts say.

    Args:
        perform: (prompted label, check rounds seen so far) -> the gesture
            performed, or ``None`` for nothing.
    """

    def __init__(self, url: str, perform: Perform, seed: int = 3) -> None:
        self.url = url
        self.perform = perform
        self.motion = WatchMotion(np.random.default_rng(seed), PERSON)
        self.pending: list[ImuSample] = []
        self.messages: list[object] = []
        self.checks = 0  # check rounds started
        self.performed: list[tuple[str, str | None]] = []

    def _take(self, text: str | bytes) -> None:
        msg = decode_downlink_json(text)
        self.messages.append(msg)
        if not isinstance(msg, StateReport):
            return
        if msg.message.startswith("check:"):
            self.checks += 1
        if msg.phase == "go":
            prompted = _label(msg.message)
            done = self.perform(prompted, self.checks)
            self.performed.append((prompted, done))
            if done is not None:
                self.pending += self.motion.gesture(done, 0.05)

    async def run(self) -> None:
        """Stream until the enrol process says bye."""
        loop = asyncio.get_running_loop()
        async with connect(self.url, proxy=None, compression=None) as ws:
            hello = {"type": "hello", "protocol": 1, "watch_id": "scripted",
                     "token": TOKEN, "role": "pilot", "device": "test"}  # fmt: skip
            await ws.send(json.dumps(hello))
            self._take(await ws.recv())

            async def reader() -> None:
                with contextlib.suppress(ConnectionClosed):
                    async for text in ws:
                        self._take(text)

            task = asyncio.create_task(reader())
            seq = 0
            start = loop.time()
            t0 = self.motion.t_ms
            try:
                while not task.done():
                    if not self.pending:
                        self.pending = self.motion.still(0.1)
                    s = self.pending.pop(0)
                    delay = start + (s.watch_time_ms - t0) / 1000.0 - loop.time()
                    if delay > 0:
                        await asyncio.sleep(delay)
                    seq += 1
                    sample = {"type": "imu", "seq": seq, "t_ms": s.watch_time_ms,
                              "acc": list(s.acc_m_s2), "gyro": list(s.gyro_rad_s or ()),
                              "lin": list(s.lin_m_s2 or ()),
                              "quat": list(s.quat_wxyz or ())}  # fmt: skip
                    with contextlib.suppress(ConnectionClosed):
                        await ws.send(json.dumps(sample))
            finally:
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await task

    def states(self) -> list[StateReport]:
        return [m for m in self.messages if isinstance(m, StateReport)]


async def _enrol(
    tmp_path: Path, perform: Perform, *args: str
) -> tuple[int, str, str, ScriptedWatch]:
    """Run ``wristlinkd enrol ARGS`` with a scripted watch; return its outcome."""
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "wristlinkd", "enrol", "--listen", "127.0.0.1:0",
        "--token", TOKEN, *PACE, *args,
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE,
    )  # fmt: skip
    assert proc.stdout is not None
    assert proc.stderr is not None
    err_lines: list[str] = []
    try:
        async with asyncio.timeout(WAIT_S):
            while True:
                line = (await proc.stderr.readline()).decode()
                assert line, "enrol exited before listening: " + "".join(err_lines)
                err_lines.append(line)
                found = re.search(r"listening on (ws://\S+)", line)
                if found:
                    break
        watch = ScriptedWatch(found.group(1), perform)
        async with asyncio.timeout(20 * WAIT_S):
            out, err, _ = await asyncio.gather(
                proc.stdout.read(), proc.stderr.read(), watch.run()
            )
            code = await proc.wait()
    finally:
        with contextlib.suppress(ProcessLookupError):
            proc.kill()
        await proc.wait()
    return code, out.decode(), "".join(err_lines) + err.decode(), watch


async def test_enrol_follows_the_prompts_and_recollects_a_wrong_performance(
    tmp_path: Path,
) -> None:
    """Collect, adapt, check: Down done as Up is missed, collected again, passes."""
    model, csv = tmp_path / "me.json", tmp_path / "me.csv"

    def perform(label: str, checks: int) -> str:
        return "up" if (label == "down" and checks == 1) else label

    code, out, err, watch = await _enrol(
        tmp_path, perform, "--labels", "up,down", "--repetitions", "1",
        "--out", str(model),
        "--keep-recording", str(csv), "--subject", "tester",
    )  # fmt: skip
    assert code == 0, err
    # The watch was prompted: every repetition's ready / go, the adapting
    # stage, each check result, done; with buzzes.
    states = watch.states()
    assert all(s.state == "enrolling" for s in states)
    phases = [s.phase for s in states]
    assert phases.count("go") == 2 + 2 + 1 + 2
    assert phases.count("adapting") == 2
    results = [(s.phase, s.gesture, s.accepted, s.message) for s in states
               if s.phase in ("recognised", "missed")]  # fmt: skip
    assert results == [
        ("recognised", "up", True, "recognised UP"),
        ("missed", "down", False, "missed DOWN (saw UP)"),
        ("recognised", "up", True, "recognised UP"),
        ("recognised", "down", True, "recognised DOWN"),
    ]
    assert "again: DOWN" in [s.message for s in states]
    assert states[-1].phase == "done"
    assert states[-1].message == "done: 2 of 2 recognised"
    haptics = [m for m in watch.messages if isinstance(m, Haptic)]
    assert len(haptics) >= 2 * phases.count("go")  # ready + go per repetition
    # What the person was asked: Down again after the miss.
    # collected, checked, Down again, checked
    asked = ["up", "down", "up", "down", "down", "up", "down"]
    assert [p for p, _ in watch.performed] == asked
    # The summary says what passed and how to use the model.
    assert "enrolment: 2 of 2 gestures recognised in the check (2 adaptations)" in out
    assert re.search(r"DOWN\s+missed \(saw UP\), then recognised", out)
    assert f'model = "{model.resolve()}"' in out
    assert "wristlinkd run --config config.toml" in out
    # The model is a personalised model of the default method; the recording
    # holds every prompted repetition and trains again.
    recogniser = load_recogniser("default", model.read_bytes())
    assert {"up", "down"} <= set(recogniser.labels)
    rec = parse_recording(csv.read_text())
    assert [e.label for e in rec.events] == asked
    assert rec.meta["subject"] == "tester"
    assert rec.has("roll", "pitch", "yaw", "lx", "gx", "qw")
    assert rec.t_ms[0] <= rec.events[0].start_ms < rec.events[-1].end_ms <= rec.t_ms[-1]
    from wristlinkd.cli import main

    again = tmp_path / "again.json"
    argv = ["train", str(csv), "--adapt", "starter", "--out", str(again)]
    assert main(argv) == 0
    assert again.stat().st_size > 0


async def test_what_is_still_missed_is_reported_with_exit_1(tmp_path: Path) -> None:
    """No retries and a wrong check: the model is written, exit 1, the miss named."""
    model = tmp_path / "me.json"
    code, out, err, watch = await _enrol(
        tmp_path, lambda label, checks: "down" if checks else label,
        "--labels", "up", "--repetitions", "1", "--retries", "0",
        "--out", str(model), "--json",
    )  # fmt: skip
    assert code == 1, err
    summary = json.loads(out)
    assert summary["passed"] == []
    assert summary["failed"] == ["up"]
    assert summary["checks"] == {"up": ["missed (saw DOWN)"]}
    assert summary["adaptations"] == 1
    assert model.stat().st_size > 0
    assert watch.states()[-1].message == "done: 0 of 1 recognised"


def test_bad_arguments_are_refused_before_listening(tmp_path: Path) -> None:
    """Unknown gesture or method, missing base, a bad base file: 2, 66, 65."""
    from wristlinkd.cli import main

    out = str(tmp_path / "x.json")
    assert main(["enrol", "--out", out, "--labels", "wave"]) == 2
    assert main(["enrol", "--out", out, "--base", str(tmp_path / "none.json")]) == 66
    assert main(["enrol", "--out", out, "--method", "dtw"]) == 2
    assert main(["enrol", "--out", out, "--repetitions", "0"]) == 2
    (tmp_path / "junk.json").write_text("{}")
    assert main(["enrol", "--out", out, "--base", str(tmp_path / "junk.json")]) == 65


def test_enrol_from_a_session_recording_learns_the_confirmed_gestures(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The daemon's session recording in, the confirmed gestures personalise."""
    from wristlinkd.adapters.model_files import starter_model
    from wristlinkd.cli import main
    from wristlinkd.core.fusion import WatchFusion
    from wristlinkd.core.recogniser import Detection
    from wristlinkd.daemon.recorder import SessionRecorder

    # A flight's recording as the daemon writes it: the samples with their
    # fused frames, each gesture its recogniser spots as an event. A wrong
    # Right comes 1 s after the first Up (as if the pilot had corrected it).
    recorder = SessionRecorder(tmp_path, {"subject": "pilot"})
    motion = WatchMotion(np.random.default_rng(5), PERSON)
    samples = motion.still(2.0)
    for label in ("up", "left", "up", "left"):
        samples += motion.gesture(label, 0.05) + motion.still(4.0)
    fusion = WatchFusion()
    recogniser = load_recogniser("spotter", starter_model("spotter"))
    spotted: list[str] = []
    wrong_at: float | None = None
    for s in samples:
        frame = fusion.update(s)
        d = recogniser.push(frame)
        if d is not None:
            recorder.detection(d, s.watch_time_ms / 1000.0)
            spotted.append(d.label)
            if len(spotted) == 1:
                wrong_at = d.watch_time_ms + 1000.0
        if wrong_at is not None and s.watch_time_ms >= wrong_at:
            recorder.detection(Detection("right", 0.9, s.watch_time_ms), 0.0)
            wrong_at = None
        recorder.sample(s, frame)
    recorder.close()
    assert spotted == ["up", "left", "up", "left"]
    session = str(recorder.csv_path)
    model = tmp_path / "me.json"
    argv = ["enrol", "--from", session, "--out", str(model), "--json"]
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["sessions"][session] == {
        "detections": 5,
        "confirmed": 4,
        "used": 4,
        "dropped": 1,  # the first Up, corrected at once
        "unconfirmed": 0,
    }
    assert summary["repetitions"] == {"right": 1, "left": 2, "up": 1}
    assert {"up", "left"} <= set(load_recogniser("default", model.read_bytes()).labels)
    # Only some gestures, a session with none of them, a missing file.
    assert main([*argv, "--labels", "left"]) == 0
    assert json.loads(capsys.readouterr().out)["repetitions"] == {"left": 2}
    assert main([*argv, "--labels", "down"]) == 65
    assert "no confirmed gestures of down" in capsys.readouterr().err
    missing = ["enrol", "--from", str(tmp_path / "none.csv"), "--out", str(model)]
    assert main(missing) == 66
