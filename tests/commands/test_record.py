"""`wristlinkd record`: a real watch client streams to a real record process."""

from __future__ import annotations

import asyncio
import contextlib
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import WAIT_S
from wristlinkd.adapters.watch_client import stream
from wristlinkd.core.protocol import Haptic, StateReport
from wristlinkd.core.recording import parse_recording
from wristlinkd.learning.forearm import Person, generate_negative

TOKEN = "a-test-pairing-token"


async def _listening_url(proc: asyncio.subprocess.Process) -> str:
    assert proc.stderr is not None
    async with asyncio.timeout(WAIT_S):
        while True:
            line = (await proc.stderr.readline()).decode()
            found = re.search(r"listening on (ws://\S+)", line)
            if found:
                return found.group(1)
            assert line, "record exited before listening"


async def test_guided_session_writes_a_labelled_recording(tmp_path: Path) -> None:
    """Prompts reach the watch; the file has samples, fused signals and events."""
    out = tmp_path / "me.csv"
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "wristlinkd", "record", "--out", str(out),
        "--listen", "127.0.0.1:0", "--token", TOKEN, "--labels", "up,left",
        "--repetitions", "1", "--lead-in-s", "0.2", "--ready-s", "0.2",
        "--window-s", "0.4", "--rest-s", "0.1", "--subject", "tester",
        stderr=asyncio.subprocess.PIPE,
    )  # fmt: skip
    try:
        url = await _listening_url(proc)
        rec = generate_negative(np.random.default_rng(1), Person(), "idle", 4.0)
        messages: list[object] = []
        await stream(
            list(rec.samples()), url, TOKEN, speed=1.0, on_message=messages.append
        )
        async with asyncio.timeout(WAIT_S):
            code = await proc.wait()
    finally:
        with contextlib.suppress(ProcessLookupError):
            proc.kill()
        await proc.wait()
    assert code == 0
    states = [m for m in messages if isinstance(m, StateReport)]
    assert any(m.message == "UP (1/2)" and m.gesture == "up" for m in states)
    assert any(m.phase == "go" for m in states)
    assert any(isinstance(m, Haptic) for m in messages)
    saved = parse_recording(out.read_text())
    assert [e.label for e in saved.events] == ["up", "left"]
    assert saved.meta["subject"] == "tester"
    assert saved.has("roll", "pitch", "yaw", "lx", "ly", "lz")
    first = saved.events[0]
    assert first.end_ms - first.start_ms == pytest.approx(400.0)
    assert saved.t_ms[0] <= first.start_ms <= saved.t_ms[-1]


def test_a_bad_plan_is_a_usage_error(tmp_path: Path) -> None:
    """Nonsense repetitions are refused before anything listens."""
    from wristlinkd.cli import main

    assert main(["record", "--out", str(tmp_path / "x.csv"), "--repetitions", "0"]) == 2


def test_generated_session_needs_no_watch(tmp_path: Path) -> None:
    """--generated writes a labelled generated recording; unknown labels refused."""
    from wristlinkd.cli import main

    out = tmp_path / "demo.csv"
    argv = ["record", "--generated", "--out", str(out), "--labels", "up,circle",
            "--repetitions", "2", "--seed", "4"]  # fmt: skip
    assert main(argv) == 0
    rec = parse_recording(out.read_text())
    assert [e.label for e in rec.events] == ["up", "circle_cw", "up", "circle_cw"]
    assert rec.has("qw", "roll", "lx", "gx")
    assert rec.meta["subject"] == "generated-4"
    bad = ["record", "--generated", "--out", str(out), "--labels", "wave"]
    assert main(bad) == 2
