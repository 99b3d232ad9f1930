"""The README's reliability section cites real tests; its figures are the benches'."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
CITED = re.compile(r"`(tests/[\w/]+\.py)::(\w+)(?:\[[^\]]*\])?`")
BLOCK = re.compile(r"<!-- figures: [\w./-]+ -->.*?<!-- end figures -->", re.S)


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


def test_the_figures_are_rendered_from_what_the_benches_wrote() -> None:
    """The section's figures are a generated block: every figure it names is a
    placeholder filled from docs/figures/bench-faults.json (or bench-soak.json),
    so tests/test_figures.py fails when a number differs from the bench's."""
    text = section()
    template = "docs/figures/reliability.md"
    assert f"<!-- figures: {template} -->" in text
    source = (ROOT / template).read_text()
    for figure in (
        "crashes",
        "fuzz_packets",
        "hold_after_watch_loss_ms_max",
        "stale_setpoints_after_hold",
        "pilot_latency_p99_ms_under_attack",
        "pilot_latency_p99_ms_baseline",
        "pilot_latency_factor_under_flood",
        "rss_mb_growth_under_flood",
    ):
        assert "{{bench-faults." + figure in source, figure
    for rendered in ("wristlinkd.bench.faults.render:bench-faults",
                     "wristlinkd.bench.soak.render:bench-soak"):  # fmt: skip
        assert "{{text:" + rendered + "}}" in source
    # No figure of the benches outside the generated block.
    outside = BLOCK.sub("", text)
    assert "pilot_latency_p99_ms" not in outside
