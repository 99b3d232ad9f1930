"""Nothing in the repository points outside it: no machine paths, no outside files.

What a reader of a clone cannot follow: an absolute path of one machine
(a home or work directory, a temporary file), a path that climbs out of the
checkout into the development machine's shared folder (tests alone may read
the data sets there, and skip without them), or a note that only exists on
the development machine (the research folder's scratch notes and report, the
helpers' brief). Installation targets a user chooses (``/opt/wristlinkd``,
``/usr/local/bin``) and per-user defaults (``~/.local/state``) are
documentation, not pointers, and are allowed. This file spells the
patterns' samples, so it skips itself.
"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: What is checked: the package, its tests and docs, and the top-level files.
TREES = ("wristlinkd", "tests", "docs", "scripts", "systemd")
FILES = ("README.md", "config.toml", "watch-protocol.md", "pyproject.toml")
_SKIP_DIRS = {"__pycache__", ".mypy_cache", ".pytest_cache", ".ruff_cache"}

#: An absolute path of one machine (not preceded by a URL or another path).
MACHINE_PATH = re.compile(
    r"(?<![\w.~:/\-])/(?:"
    + "|".join(("work", "root", "home", "Users", "tmp"))
    + r")(?:/|\b)"
)
#: Climbing out of the checkout into the shared folder beside it.
SHARED = re.compile(r"\.\." + "/" + "shared")
#: Notes that exist only on the development machine.
OUTSIDE_NOTES = re.compile(
    "|".join((r"research[-_ ]scratch", "REPORT" + r"\.md", "HELPERS" + r"\.md"))
)


def _texts() -> list[tuple[Path, str]]:
    paths = [ROOT / f for f in FILES]
    for tree in TREES:
        paths += [
            p
            for p in sorted((ROOT / tree).rglob("*"))
            if p.is_file() and not _SKIP_DIRS & set(p.relative_to(ROOT).parts)
        ]
    out = []
    for p in paths:
        if p == Path(__file__).resolve():
            continue
        try:
            out.append((p, p.read_text(encoding="utf-8")))
        except UnicodeDecodeError:
            continue  # images and other binary files
    return out


def _hits(pattern: re.Pattern[str], texts: list[tuple[Path, str]]) -> list[str]:
    return [
        f"{p.relative_to(ROOT)}:{text.count(chr(10), 0, m.start()) + 1}: {m.group(0)}"
        for p, text in texts
        for m in pattern.finditer(text)
    ]


def test_no_absolute_path_of_a_machine() -> None:
    """No work, root, home, Users or tmp directory of a machine, anywhere."""
    assert _hits(MACHINE_PATH, _texts()) == []


def test_only_tests_climb_to_the_shared_folder() -> None:
    """Only tests may read ../shared (and they skip when it is absent)."""
    texts = [(p, t) for p, t in _texts() if p.relative_to(ROOT).parts[0] != "tests"]
    assert _hits(SHARED, texts) == []


def test_no_note_that_only_exists_on_the_development_machine() -> None:
    """No research scratch folder, its report or the helpers' brief is cited."""
    assert _hits(OUTSIDE_NOTES, _texts()) == []


def test_the_patterns_catch_what_they_should() -> None:
    """The checks are not vacuous: each flags a sample, and spares the allowed."""
    flagged = (
        "see /" + "work/shared/x.md", "/" + "root/.cache", "(/" + "home/me/x)",
        "/" + "tmp/run-1/out.json", "C: /" + "Users/a",
    )  # fmt: skip
    for text in flagged:
        assert MACHINE_PATH.search(text), text
    for text in ("/opt/wristlinkd/bin", "~/.local/state", "https://x.org/home/a",
                 "wristlinkd/core/x.py", "tmp_path / 'x'"):  # fmt: skip
        assert not MACHINE_PATH.search(text), text
    assert SHARED.search("in .." + "/shared/datasets/")
    assert OUTSIDE_NOTES.search("research-" + "scratch/REPORT" + ".md")
