"""``wristlinkd demo --vehicle URL`` against real ArduCopter and PX4, side by side.

The acceptance of issue 15: the demo's whole story exits 0 on each firmware
(ArduCopter flips; PX4 refuses the flip with its reason). Both fly at the
same time, each against its own SITL from the harness.
"""

from __future__ import annotations

import asyncio
import json
import sys
from pathlib import Path
from typing import Any

import pytest

from tests.support.firmware import (
    realtime_env,
    realtime_preexec,
    require_firmware,
    run_sitl,
)

pytestmark = [pytest.mark.firmware, pytest.mark.slow, pytest.mark.timeout(420)]


async def _demo(autopilot: str, workdir: Path) -> tuple[int, dict[str, Any], str]:
    """Fly the demo on a fresh SITL; return its exit code, JSON and output."""
    async with run_sitl(autopilot, workdir / "sitl") as fw:
        process = await asyncio.create_subprocess_exec(
            sys.executable,
            "-m",
            "wristlinkd",
            "demo",
            "--vehicle",
            fw.url,
            "--autopilot",
            autopilot,
            "--out",
            str(workdir / "demo"),
            "--json",
            stdin=asyncio.subprocess.DEVNULL,
            stdout=asyncio.subprocess.PIPE,
            stderr=asyncio.subprocess.PIPE,
            env=realtime_env(),
            preexec_fn=realtime_preexec,
        )
        try:
            async with asyncio.timeout(360):
                out, err = await process.communicate()
        finally:
            if process.returncode is None:
                process.kill()
                await process.wait()
        code = process.returncode
        text = err.decode(errors="replace")
        try:
            result: dict[str, Any] = json.loads(out.decode().strip().splitlines()[-1])
        except (IndexError, json.JSONDecodeError):
            result = {}
        log = fw.log_tail(15)
    return code if code is not None else -1, result, f"{text}\n--- firmware ---\n{log}"


@pytest.fixture(scope="module")
def demos(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """Both demos, flown at the same time."""
    require_firmware()
    base = tmp_path_factory.mktemp("demos")

    async def both() -> list[tuple[int, dict[str, Any], str]]:
        return await asyncio.gather(
            *(_demo(ap, base / ap) for ap in ("ardupilot", "px4"))
        )

    return dict(zip(("ardupilot", "px4"), asyncio.run(both()), strict=True))


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_the_demo_flies_the_whole_story(
    demos: dict[str, tuple[int, dict[str, Any], str]], autopilot: str
) -> None:
    """`wristlinkd demo --vehicle URL --autopilot X` exits 0: every step happened."""
    code, result, output = demos[autopilot]
    assert code == 0, output
    assert result["ok"] is True
    names = [s["name"] for s in result["steps"]]
    assert names[0] == "vehicle ready"
    assert names[-1] == "Down -> land"
    assert all(s["ok"] for s in result["steps"])


def test_px4_refuses_the_flip_with_its_reason(
    demos: dict[str, tuple[int, dict[str, Any], str]],
) -> None:
    """On PX4 the Left gesture is refused, saying PX4 has no flip mode."""
    _, result, output = demos["px4"]
    step = next(s for s in result["steps"] if s["name"].startswith("Left"))
    assert step["name"] == "Left -> flip refused", output
    assert "no flip mode" in step["detail"]


def test_arducopter_flips_and_says_what_it_cost(
    demos: dict[str, tuple[int, dict[str, Any], str]],
) -> None:
    """On ArduCopter the flip happens and comes back to teleoperation."""
    _, result, output = demos["ardupilot"]
    step = next(s for s in result["steps"] if s["name"].startswith("Left"))
    assert step["name"] == "Left -> flip, then back", output
    assert step["ok"]
