"""The README's firmware figures: measured, kept as JSON, rendered as tables.

``docs/firmware-figures.json`` holds one run's figures: ``sequence`` (the
scripted sequence on every target, ``test_sim_vs_firmware.py``) and
``daemon`` (the daemon's watch loss and SIGKILL on each firmware,
``test_daemon.py``). The tests write their part when
``WRISTLINKD_RECORD_FIRMWARE=1``; :func:`render_sequence` and
:func:`render_daemon` make the Markdown between the README's markers, and
``test_readme.py`` keeps the README equal to the JSON. Re-run::

    WRISTLINKD_RECORD_FIRMWARE=1 .venv/bin/python -m pytest tests/firmware

or, to re-render the tables from the JSON without flying (after a change to
the rendering), ``.venv/bin/python -m tests.firmware.table``.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from tests.firmware.figures import FIGURES

__all__ = [
    "BLOCKS",
    "COLUMNS",
    "JSON_PATH",
    "README",
    "RECORD_ENV",
    "load",
    "main",
    "readme_block",
    "record",
    "render_daemon",
    "render_readme",
    "render_sequence",
]

ROOT = Path(__file__).resolve().parents[2]
JSON_PATH = ROOT / "docs" / "firmware-figures.json"
README = ROOT / "README.md"
RECORD_ENV = "WRISTLINKD_RECORD_FIRMWARE"
#: (target id, column heading) of the sequence table, in order.
COLUMNS = (
    ("mavlink-ardupilot-sim", "sim (ArduCopter)"),
    ("mavlink-ardupilot-firmware", "ArduCopter 4.7 SITL"),
    ("mavlink-px4-sim", "sim (PX4)"),
    ("mavlink-px4-firmware", "PX4 v1.14 SITL"),
    ("mavsdk-px4-firmware", "PX4, mavsdk backend"),
)
NAMES = {"ardupilot": "ArduCopter", "px4": "PX4"}
#: (key, label, unit, digits) of the daemon table's rows.
DAEMON_ROWS = (
    ("loss_speed_m_s", "watch falls silent flying forward at", "m/s", 2),
    ("loss_stopped_s", "... stopped after the last sample", "s", 2),
    ("loss_distance_m", "... flown meanwhile", "m", 2),
    ("loss_height_change_m", "... height change", "m", 2),
    ("kill_speed_m_s", "daemon SIGKILLed flying forward at", "m/s", 2),
    ("kill_flies_on_s", "... flies on (above 80 % of that speed) for", "s", 2),
    ("kill_stopped_s", "... stopped after", "s", 2),
    ("kill_distance_m", "... flown until stopped (or in 20 s)", "m", 2),
    ("kill_failsafe_s", "... first heartbeat in another mode after", "s", 2),
    ("kill_height_lost_m", "... height lost in the 20 s", "m", 2),
    ("kill_disarmed_s", "... disarmed after", "s", 1),
)


def _cell(value: float | None, digits: int) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def render_sequence(data: dict[str, Any]) -> str:
    """Return the sim-vs-firmware table for the JSON's ``sequence`` part."""
    figures: dict[str, dict[str, float | None]] = data["sequence"]
    head = ["figure", *(title for _, title in COLUMNS), "tolerance"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for f in FIGURES:
        cells = [_cell(figures[target].get(f.key), f.digits) for target, _ in COLUMNS]
        tolerance = "reported" if f.tolerance is None else f"±{f.tolerance:g}"
        if f.tolerance is not None and f.only is not None:
            tolerance += f" ({NAMES[f.only]}; else reported)"
        row = [f"{f.label} ({f.unit})", *cells, tolerance]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def render_daemon(data: dict[str, Any]) -> str:
    """Return the watch-loss and SIGKILL table for the JSON's ``daemon`` part."""
    flights: dict[str, dict[str, Any]] = data["daemon"]
    lines = [
        "| | ArduCopter 4.7 SITL | PX4 v1.14 SITL |",
        "|---|---|---|",
    ]
    for key, label, unit, digits in DAEMON_ROWS:
        cells = [_cell(flights[ap].get(key), digits) for ap in ("ardupilot", "px4")]
        lines.append(f"| {label} ({unit}) | " + " | ".join(cells) + " |")
    modes = [", ".join(flights[ap]["kill_mode_names"]) for ap in ("ardupilot", "px4")]
    lines.append("| ... modes after the SIGKILL | " + " | ".join(modes) + " |")
    return "\n".join(lines)


#: README marker name -> (JSON part, renderer).
BLOCKS: dict[str, tuple[str, Callable[[dict[str, Any]], str]]] = {
    "sim-vs-firmware": ("sequence", render_sequence),
    "firmware-daemon": ("daemon", render_daemon),
}


def _markers(name: str) -> tuple[str, str]:
    return f"<!-- {name}: docs/firmware-figures.json -->", f"<!-- end {name} -->"


def readme_block(text: str, name: str) -> str:
    """Return what the README has between the ``name`` block's markers."""
    begin, end = _markers(name)
    start = text.index(begin) + len(begin)
    return text[start : text.index(end, start)].strip("\n")


def load() -> dict[str, Any]:
    """Return the recorded figures."""
    data: dict[str, Any] = json.loads(JSON_PATH.read_text())
    return data


def record(part: str, values: dict[str, Any]) -> None:
    """Record one part of the figures and re-render the README's blocks."""
    data = load() if JSON_PATH.exists() else {}
    data[part] = values
    data[f"{part}_measured"] = (
        f"{datetime.date.today().isoformat()}, {platform.machine()}, "
        f"{os.cpu_count()} cores"
    )
    JSON_PATH.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
    render_readme(data)


def render_readme(data: dict[str, Any]) -> None:
    """Write the README's blocks for the parts ``data`` has."""
    text = README.read_text()
    for name, (key, render) in BLOCKS.items():
        if key not in data:
            continue
        begin, end = _markers(name)
        start = text.index(begin) + len(begin)
        text = (
            text[:start] + "\n" + render(data) + "\n" + text[text.index(end, start) :]
        )
    README.write_text(text)


def main() -> int:
    """Re-render the README's blocks from the JSON (no flight, e.g. a new format)."""
    render_readme(load())
    print(
        f"rendered {', '.join(sorted(BLOCKS))} in {README.name} from {JSON_PATH.name}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
