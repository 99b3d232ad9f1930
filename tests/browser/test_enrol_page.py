"""The watch page served by `wristlinkd enrol`: an enrolment followed in Chromium.

The person is the test: it watches the page's prompts and, on each "go",
plays a generated gesture into the emulated sensors (or, once, nothing).
"""

from __future__ import annotations

import asyncio
import contextlib
import re
import sys
from pathlib import Path

import numpy as np

from tests.browser.cdp import Browser
from tests.browser.sensors import INSTRUMENT_VIBRATE, emulate_sensors, play, set_reading
from tests.conftest import TICK_S, WAIT_S
from wristlinkd.learning.forearm import Person
from wristlinkd.scenario.motion import WatchMotion

TOKEN = "a-test-pairing-token"

_SHOWN = """(() => ({
  phase: window.wristlinkWatch.ui.phase,
  head: document.getElementById('state').textContent,
  line: document.getElementById('phase').textContent,
  glyph: document.getElementById('gesture').textContent,
  note: document.getElementById('message').textContent,
  face: document.getElementById('face').className,
  colour: getComputedStyle(document.getElementById('state')).color,
  note_colour: getComputedStyle(document.getElementById('message')).color,
}))()"""


#: Records what the page shows at every change of it, so a state shorter
#: than the test's polling (adapting one repetition takes a moment, and the
#: test may be busy playing a gesture then) is still seen.
_RECORD = (
    """(() => {
  window.__shown = [];
  const snap = () => window.__shown.push("""
    + _SHOWN
    + """);
  const observer = new MutationObserver(snap);
  for (const id of ['state', 'phase', 'gesture', 'message', 'face']) {
    observer.observe(document.getElementById(id),
      {childList: true, characterData: true, subtree: true, attributes: true});
  }
})()"""
)


async def test_the_page_shows_prompts_adapting_and_check_results(
    browser: Browser, tmp_path: Path, artifacts: Path
) -> None:
    """Ready / go headlines, adapting, a result in green, a miss in red, done."""
    model = tmp_path / "me.json"
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "wristlinkd", "enrol", "--listen", "127.0.0.1:0",
        "--token", TOKEN, "--labels", "up", "--repetitions", "1",
        "--check-repetitions", "2", "--retries", "0", "--lead-in-s", "0.5",
        "--ready-s", "0.4", "--window-s", "1.4", "--rest-s", "1.2",
        "--out", str(model),
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE,
    )  # fmt: skip
    assert proc.stderr is not None
    try:
        async with asyncio.timeout(WAIT_S):
            while True:
                line = await proc.stderr.readline()
                assert line, "enrol exited before listening"
                if m := re.search(rb"ws://([\d.:]+)/", line):
                    break
        origin = f"http://{m.group(1).decode()}"
        motion = WatchMotion(np.random.default_rng(7), Person(speed=0.8))
        rest = motion.still(0.1)[-1]
        assert rest.gyro_rad_s is not None
        assert rest.lin_m_s2 is not None
        assert rest.quat_wxyz is not None
        page = await browser.new_page()
        await page.send(
            "Page.addScriptToEvaluateOnNewDocument", {"source": INSTRUMENT_VIBRATE}
        )
        await emulate_sensors(browser, page, origin)
        await set_reading(
            page, rest.acc_m_s2, rest.gyro_rad_s, rest.lin_m_s2, rest.quat_wxyz
        )
        await page.goto(f"{origin}/watch#token={TOKEN}")
        await page.evaluate(_RECORD)
        await page.tap("#start")
        seen: dict[str, dict[str, str]] = {}
        gos, last = 0, ""
        async with asyncio.timeout(6 * WAIT_S):
            while proc.returncode is None:
                shown = await page.evaluate(_SHOWN)
                phase = shown["phase"] or ""
                seen.setdefault(phase, shown)
                if phase == "ready" and gos == 2:
                    seen.setdefault("ready after a result", shown)
                if phase == "go" and last != "go":
                    gos += 1
                    if gos != 3:  # the third (the check's second): nothing
                        await play(page, motion.gesture("up", 0.05), 50.0)
                        await play(page, motion.still(0.1), 50.0)
                if phase == "recognised" and phase != last:
                    await page.screenshot(artifacts / "watch-enrol-recognised.png")
                last = phase
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(proc.wait(), TICK_S)
        await page.screenshot(artifacts / "watch-enrol-done.png")
        final = await page.evaluate(_SHOWN)
        after_result = False
        for shown in await page.evaluate("window.__shown"):
            phase = shown["phase"] or ""
            seen.setdefault(phase, shown)
            after_result = after_result or phase == "recognised"
            if after_result and phase == "ready":
                seen.setdefault("ready after a result", shown)
    finally:
        with contextlib.suppress(ProcessLookupError):
            proc.kill()
        await proc.wait()
    assert proc.returncode == 1  # the check's second Up was missed
    ready, go = seen["ready"], seen["go"]
    assert ready["head"] == "UP (1/1)"
    assert ready["line"] == "enrolment · get ready"
    assert ready["glyph"] == "↑"
    assert go["head"] == "UP NOW"
    assert "go" in go["face"].split()
    assert seen["adapting"]["head"] == "personalising: hold on"
    assert seen["adapting"]["line"] == "enrolment · adapting the model"
    # The check's first Up: recognised, green, through the rest after it;
    # then the small line under the next prompt.
    recognised = seen["recognised"]
    assert recognised["head"] == "recognised UP"
    assert recognised["glyph"] == "↑ ✓"
    assert recognised["line"] == "enrolment · check: recognised"
    after = seen["ready after a result"]
    assert after["head"] == "UP (2/2)"
    assert after["note"] == "recognised UP"
    # The second, not performed: missed, named under "done", in another colour.
    assert final["head"] == "done: 0 of 1 recognised"
    assert final["note"] == "missed UP"
    assert final["note_colour"] != after["note_colour"]
    assert not page.errors
