"""``wristlinkd stats``: summary statistics of how recordings' arms move."""

from __future__ import annotations

import argparse
import json

from wristlinkd.commands._common import emit_json, fail
from wristlinkd.commands._gestures import add_data_arguments, load_data, progress_bar
from wristlinkd.core.errors import DatasetError, ExitCode

HELP = "summary statistics of the motion in recordings (to compare data sets)"
DESCRIPTION = """\
Print summary statistics of the arm motion in recordings, a data set
(--dataset NAME PATH) or generated people (--generated PEOPLE), measured on
the spotter's own input: per gesture label the main bout's duration, peak
rate, angle swept, the share of rotation about each gravity-aligned axis and
the forearm's posture at the start; per source of other motion the share of
time moving, bouts per minute, their duration and peak rate (10th, 50th,
90th percentiles). It is how the generated people were checked against
real ones without copying any recording (README "The generated gesture set").

examples:
  wristlinkd stats --dataset grwd grwd_gestures.npz --json
  wristlinkd stats --generated 24 --generated-reps 10 --seed 2024
  wristlinkd stats me.csv
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add this command's arguments."""
    add_data_arguments(parser)
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def run(args: argparse.Namespace) -> int:
    """Compute and print the statistics."""
    from wristlinkd.learning.motion_statistics import motion_statistics

    try:
        with progress_bar("reading") as progress:
            data = load_data(args, progress)
        recordings = [*data.gestures, *data.negatives]
        if not recordings:
            return fail(
                "nothing to summarise",
                "give recordings, --dataset NAME PATH or --generated PEOPLE",
                ExitCode.NOINPUT,
            )
        figures = motion_statistics(recordings)
    except (DatasetError, ValueError) as e:
        return fail(str(e), code=ExitCode.DATAERR)
    if args.json:
        emit_json(figures)
    else:
        print(_text(figures))
    return int(ExitCode.OK)


def _text(figures: dict[str, object]) -> str:
    lines = [str(figures["how"])]
    gestures = figures["gestures"]
    assert isinstance(gestures, dict)
    for label, stats in gestures.items():
        parts = ", ".join(
            f"{k} {'/'.join(f'{x:g}' for x in v)}"
            if isinstance(v, list)
            else f"{k} {v}"
            for k, v in stats.items()
        )
        lines.append(f"{label}: {parts}")
    other = figures["other_motion"]
    assert isinstance(other, dict)
    for source, stats in other.items():
        lines.append(f"{source}: {json.dumps(stats)}")
    return "\n".join(lines)
