"""The README's reliability section cites real tests and every bench figure."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
CITED = re.compile(r"`(tests/[\w/]+\.py)::(\w+)(?:\[[^\]]*\])?`")


def section() -> str:
    """Return the README's "Reliability and security" section."""
    text = (ROOT / "README.md").read_text()
    return text.split("## Reliability and security", 1)[1].split("\n## ", 1)[0]


def test_every_cited_test_exists() -> None:
    """Each `tests/...::test_x` the section cites is a test function in that file."""
    cited = CITED.findall(section())
    assert len(cited) >= 15
    for path, name in cited:
        source = (ROOT / path).read_text()
        assert re.search(rf"^(async )?def {name}\(", source, re.M), f"{path}::{name}"


def test_the_figures_say_how_they_were_made() -> None:
    """The section quotes the bench's figures with the command that produced them."""
    text = section()
    assert "wristlinkd bench faults" in text
    for figure in (
        "crashes",
        "fuzz_packets",
        "hold_after_watch_loss_ms_max",
        "stale_setpoints_after_hold",
        "pilot_latency_p99_ms_under_attack",
        "pilot_latency_p99_ms_baseline",
    ):
        assert figure in text, figure
