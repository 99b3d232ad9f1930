"""What `wristlinkd record` and `enrol` share: the watch link of a guided session."""

from __future__ import annotations

import asyncio
import contextlib
import sys
from pathlib import Path

import pytest

from tests.conftest import WAIT_S

TOKEN = "a-test-pairing-token"


async def _exit_of(*args: str) -> tuple[int, str]:
    """Run ``wristlinkd ARGS`` to its end; return its exit code and stderr."""
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "wristlinkd", *args, stderr=asyncio.subprocess.PIPE
    )
    try:
        async with asyncio.timeout(WAIT_S):
            code = await proc.wait()
        assert proc.stderr is not None
        return code, (await proc.stderr.read()).decode()
    finally:
        with contextlib.suppress(ProcessLookupError):
            proc.kill()
        await proc.wait()


@pytest.mark.parametrize(
    ("command", "out", "done"),
    [
        ("record", "x.csv", "0 of 50 repetitions"),  # 5 gestures x 10
        ("enrol", "x.json", "0 of 24 repetitions"),  # the starter's 6: 3 + 1 each
    ],
)
async def test_no_watch_gives_up(
    tmp_path: Path, command: str, out: str, done: str
) -> None:
    """Without samples a session stops after the watch timeout (exit 69), saying so."""
    code, err = await _exit_of(
        command, "--out", str(tmp_path / out), "--listen", "127.0.0.1:0",
        "--token", TOKEN, "--watch-timeout-s", "0.5",
    )  # fmt: skip
    assert code == 69
    assert "listening on ws://127.0.0.1:" in err
    assert "/watch#token=TOKEN" in err  # the page is served there too
    assert "no samples from the watch for 0.5 s" in err
    assert done in err
    if command == "enrol":
        assert not (tmp_path / out).exists()


async def test_a_taken_port_is_unavailable(tmp_path: Path) -> None:
    """Listening on a port in use: exit 69 and what to do."""
    server = await asyncio.start_server(lambda r, w: None, "127.0.0.1", 0)
    port = server.sockets[0].getsockname()[1]
    try:
        code, err = await _exit_of(
            "enrol", "--out", str(tmp_path / "x.json"), "--listen",
            f"127.0.0.1:{port}",
        )  # fmt: skip
    finally:
        server.close()
        await server.wait_closed()
    assert code == 69
    assert f"cannot listen on 127.0.0.1:{port}" in err
    assert "--listen" in err
