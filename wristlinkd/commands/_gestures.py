"""What ``train`` and ``evaluate`` share: data arguments, loading, progress bars."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from wristlinkd.core.errors import DatasetError
from wristlinkd.core.recording import Recording
from wristlinkd.learning.methods import Progress, no_progress

__all__ = [
    "DATASETS",
    "Data",
    "add_data_arguments",
    "load_data",
    "parse_options",
    "progress_bar",
]

#: ``--dataset NAME PATH`` names.
DATASETS = ("grwd", "geotec", "basicmotions")


@dataclass
class Data:
    """Gesture recordings (with events) and negatives (without)."""

    gestures: list[Recording] = field(default_factory=list)
    negatives: list[Recording] = field(default_factory=list)

    def add(self, recordings: Sequence[Recording]) -> None:
        """Sort recordings into gestures and negatives."""
        for r in recordings:
            (self.gestures if r.events else self.negatives).append(r)


def add_data_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the arguments that select recordings."""
    parser.add_argument(
        "recordings", nargs="*", metavar="RECORDING", help="recording CSV files"
    )
    parser.add_argument(
        "--dataset",
        nargs=2,
        action="append",
        default=[],
        metavar=("NAME", "PATH"),
        help=f"a dataset file: NAME is one of {', '.join(DATASETS)} (repeatable)",
    )
    parser.add_argument(
        "--subjects",
        metavar="LIST",
        help="GRWD subjects to use, e.g. 0-6,9,10-14 (default: all)",
    )
    parser.add_argument(
        "--generated",
        type=int,
        default=0,
        metavar="PEOPLE",
        help="add generated gesture recordings of this many new people "
        "(plus generated everyday motion as negatives)",
    )
    parser.add_argument(
        "--generated-reps",
        type=int,
        default=10,
        metavar="N",
        help="repetitions per gesture per generated person (default 10)",
    )
    parser.add_argument(
        "--generated-motion-s",
        type=float,
        default=60.0,
        metavar="S",
        help="seconds of each kind of generated everyday motion per person (60)",
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="seed for generated data and training"
    )


def parse_options(items: Sequence[str]) -> dict[str, float]:
    """Parse ``KEY=NUMBER`` method options.

    Raises:
        ValueError: for an item that is not ``KEY=NUMBER``.
    """
    out: dict[str, float] = {}
    for item in items:
        key, sep, value = item.partition("=")
        try:
            if not sep or not key:
                raise ValueError
            out[key.strip()] = float(value)
        except ValueError:
            raise ValueError(f"option {item!r} must be KEY=NUMBER") from None
    return out


@contextmanager
def progress_bar(what: str, enabled: bool = True) -> Iterator[Progress]:
    """Show a rich progress bar on stderr; yield the callback that moves it."""
    if not enabled or not sys.stderr.isatty():

        def quiet(done: int, total: int, step: str) -> None:
            return None

        yield quiet
        return
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress as RichProgress,
        TextColumn,
        TimeRemainingColumn,
    )

    with RichProgress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        transient=True,
    ) as bar:
        task = bar.add_task(what, total=None)

        def update(done: int, total: int, step: str) -> None:
            bar.update(task, completed=done, total=total, description=f"{what}: {step}")

        yield update


def load_data(args: argparse.Namespace, progress: Progress = no_progress) -> Data:
    """Load every recording the arguments select.

    Raises:
        DatasetError: for an unreadable file or an unknown dataset name.
        ValueError: for a malformed ``--subjects``.
    """
    from wristlinkd.datasets.basicmotions import read_basicmotions
    from wristlinkd.datasets.geotec import read_geotec
    from wristlinkd.datasets.grwd import read_grwd
    from wristlinkd.datasets.recordings import read_recording
    from wristlinkd.datasets.selection import parse_subjects

    data = Data()
    subjects = parse_subjects(args.subjects) if args.subjects else None
    steps = len(args.recordings) + len(args.dataset) + (1 if args.generated else 0)
    done = 0
    for path in args.recordings:
        data.add([read_recording(path)])
        done += 1
        progress(done, steps, "reading recordings")
    for name, path in args.dataset:
        if name == "grwd":
            data.add(list(read_grwd(path, subjects)))
        elif name == "geotec":
            data.add(list(read_geotec(path)))
        elif name == "basicmotions":
            data.add(list(read_basicmotions(path)))
        else:
            raise DatasetError(
                f"unknown dataset {name!r}; one of {', '.join(DATASETS)}"
            )
        done += 1
        progress(done, steps, f"reading {name}")
    if args.generated:
        data.add(
            generated(
                args.generated, args.generated_reps, args.seed, args.generated_motion_s
            )
        )
        progress(steps, steps, "generating")
    return data


def generated(
    people: int, reps: int, seed: int, motion_s: float = 60.0
) -> list[Recording]:
    """Return generated gestures (one recording per repetition) and negatives.

    The people are drawn from ``seed``; each also records ``motion_s`` of
    every kind of everyday motion (folded with that person: person ids are
    ``generated-seed<seed>:<k>``). The deliberate kinds (shapes, twists) have
    ``source`` ``generated-negative`` (hard negatives, like GRWD's other
    gestures), the rest ``generated-motion``.
    """
    from wristlinkd.learning.forearm import (
        DELIBERATE_KINDS,
        NEGATIVE_KINDS,
        generate_gestures,
        generate_negative,
        random_person,
    )

    rng = np.random.default_rng(seed)
    family = f"generated-seed{seed}"
    out = generate_gestures(rng, people, reps, one_per_recording=True, family=family)
    neg_rng = np.random.default_rng([seed, 1])
    for k in range(people):
        person = random_person(neg_rng)
        for kind in NEGATIVE_KINDS:
            out.append(
                generate_negative(
                    neg_rng,
                    person,
                    kind,
                    motion_s,
                    meta={
                        "name": f"generated/gen-{k}/{kind}",
                        "source": "generated-negative"
                        if kind in DELIBERATE_KINDS
                        else "generated-motion",
                        "subject": f"gen-{k}",
                        "person": f"{family}:{k}",
                    },
                )
            )
    return out
