"""The README's reliability section cites real tests and every bench figure.

Its hazard analysis too: a row per hazard, each with a test and a figure.
"""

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


#: The hazards issue 16 lists, each a row of the hazard table (by its words).
HAZARDS = (
    "watch silent or gone",
    "garbage, NaN",
    "another device becomes the pilot",
    "daemon dies in flight",
    "restart in flight",
    "daemon is stopped",
    "vehicle link is lost",
    "refuses a command",
    "ignores the setpoints",
    "changes the vehicle's mode",
    "EKF or GPS loss",
    "low battery",
    "envelope",
    "emergency hold",
    "bad or partial configuration",
    "clock jumps",
    "control loop starves",
)


def table(text: str, heading: str) -> list[list[str]]:
    """Return the rows (cells) of the first table after ``heading``."""
    body = text.split(heading, 1)[1]
    lines = body.split("\n\n| ", 1)[1].splitlines()
    rows = []
    for line in ["| " + lines[0], *lines[1:]]:
        if not line.startswith("|"):
            break
        rows.append([c.strip() for c in line.strip().strip("|").split("|")])
    return rows[2:]  # past the header and its rule


def test_every_hazard_has_a_row_with_its_tests_and_a_figure() -> None:
    """One row per hazard of the issue; each cites tests and quotes a figure."""
    rows = table(section(), "### Hazard analysis")
    assert len(rows) >= len(HAZARDS)
    for row in rows:
        assert len(row) == 9, row
        assert CITED.findall(row[7]), f"{row[0]} cites no test"
        assert row[8], f"{row[0]} has no measured figure"
    names = " / ".join(row[1] for row in rows)
    for hazard in HAZARDS:
        assert hazard in names, hazard


def test_hazard_figures_are_the_benchs() -> None:
    """A bench figure the hazard table quotes equals the Figures table's."""
    text = section()
    figures = {
        key: row[1]
        for row in table(text, "### Figures")
        for key in re.findall(r"`(\w+)`", row[0])
    }
    quoted = 0
    for row in table(text, "### Hazard analysis"):
        for key, number in re.findall(r"`(\w+)` x?([\d.,]+)", row[8]):
            assert key in figures, key
            assert number in figures[key], (key, number, figures[key])
            quoted += 1
    assert quoted >= 5
