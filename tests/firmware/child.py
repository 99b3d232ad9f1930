"""Run one real-time scenario in a Python process of its own; get its result.

``await in_process("tests.firmware.flight:fly", [args...], workdir)`` starts
``python -m tests.firmware.child MODULE:FUNC OUT ARGS...``: the child calls
``await FUNC(*ARGS)`` (strings, parsed by the function), pickles what it
returns to OUT, and the parent loads it. One process per scenario: MAVSDK's
C++ threads contend for the interpreter's GIL, and in one shared process
they stalled the other flights' links for seconds; separate processes also
use both cores. The child runs at REALTIME_NICE without asyncio's debug
mode (``tests/support/firmware.py``). Trusted data only: the child is ours.
"""

from __future__ import annotations

import asyncio
import importlib
import pickle
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from tests.support.firmware import realtime_env, realtime_preexec

__all__ = ["ChildFailed", "in_process"]

_ROOT = Path(__file__).resolve().parents[2]


class ChildFailed(RuntimeError):
    """The child exited without a result."""


async def in_process(function: str, args: Sequence[str], workdir: Path) -> Any:
    """Return ``await function(*args)`` computed in a child process.

    Raises:
        ChildFailed: the child exited non-zero or wrote no result.
    """
    out = _prepare(workdir)
    process = await asyncio.create_subprocess_exec(
        sys.executable,
        "-m",
        "tests.firmware.child",
        function,
        str(out),
        *args,
        cwd=str(_ROOT),
        stdin=asyncio.subprocess.DEVNULL,
        env=realtime_env(),
        preexec_fn=realtime_preexec,
    )
    try:
        code = await process.wait()
    finally:
        if process.returncode is None:
            process.kill()
            await process.wait()
    return _load(out, function, code)


def _prepare(workdir: Path) -> Path:
    workdir.mkdir(parents=True, exist_ok=True)
    out = workdir / "result.pickle"
    out.unlink(missing_ok=True)
    return out


def _load(out: Path, function: str, code: int) -> Any:
    if code != 0 or not out.exists():
        raise ChildFailed(f"{function} exited {code} without a result")
    return pickle.loads(out.read_bytes())


def main(argv: list[str]) -> int:
    """Run one scenario and pickle its result (``in_process``'s child)."""
    function, out, *args = argv
    module, _, name = function.partition(":")
    result = asyncio.run(getattr(importlib.import_module(module), name)(*args))
    Path(out).write_bytes(pickle.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
