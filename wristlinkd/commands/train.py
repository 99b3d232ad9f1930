"""``wristlinkd train``: build templates / a model from recordings."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from wristlinkd.commands._common import emit_json, fail
from wristlinkd.commands._gestures import (
    add_data_arguments,
    load_data,
    parse_options,
    progress_bar,
)
from wristlinkd.core.errors import DatasetError, ExitCode, ModelError

HELP = "build templates / a model from recordings"
DESCRIPTION = """\
Train a recogniser from recordings (the CSV format of `wristlinkd record`),
a dataset (--dataset grwd PATH, with --subjects), or generated data
(--generated PEOPLE). Prints, per gesture, how many repetitions were kept.

methods: paper (SPEC's method as written), correlation (the same matcher,
better trained), spotter (a small network over a gravity-aligned sliding
window, with a null class), default (the best measured by cross-validation
by person; now spotter). Options (--option KEY=NUMBER) per method:
correlation n, theta, prior_weight; spotter threshold, epochs, copies,
negative_copies, hidden, members, negative_weight. Without threshold= the
spotter chooses its own by 3-fold cross-validation by person when the data
holds 3 or more people (three more trainings: about 3x the time; the curve
is kept in the model file), else it takes the default.

examples:
  wristlinkd train my-gestures.csv --out my.json
  wristlinkd train --dataset grwd grwd_gestures.npz --subjects 0-30 --out t.json
  wristlinkd train me.csv --adapt starter --out me.json   # personalise
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add this command's arguments."""
    add_data_arguments(parser)
    parser.add_argument(
        "--out", required=True, metavar="MODEL", help="model file to write"
    )
    parser.add_argument(
        "--method", default="default", help="recogniser method (default: default)"
    )
    parser.add_argument(
        "--adapt",
        metavar="BASE",
        help="personalise the model file BASE ('starter': the shipped one) instead",
    )
    parser.add_argument(
        "--option",
        action="append",
        default=[],
        metavar="KEY=NUMBER",
        help="a method option, e.g. n=70 or theta=0.6 (repeatable)",
    )
    parser.add_argument("--json", action="store_true", help="print a JSON summary")


def _choices(model: bytes) -> dict[str, object]:
    """Return the decision settings the model file states and how they were chosen."""
    import json

    doc = json.loads(model)
    out: dict[str, object] = {
        "model": {k: doc[k] for k in ("n", "theta", "threshold") if k in doc}
    }
    training = doc.get("training", {})
    for key in ("threshold_choice", "settings_rule"):
        if key in training:
            out[key] = training[key]
    return out


def run(args: argparse.Namespace) -> int:
    """Train (or adapt) and write the model file."""
    import numpy as np

    from wristlinkd.adapters.model_files import read_model, starter_model
    from wristlinkd.learning import methods

    try:
        options = parse_options(args.option)
        with progress_bar("training") as progress:  # on stderr, a terminal only
            data = load_data(args, progress)
            if not data.gestures:
                return fail(
                    "no gesture recordings to train on",
                    "give recordings with labelled events, --dataset grwd PATH "
                    "or --generated PEOPLE",
                    ExitCode.NOINPUT,
                )
            training = methods.TrainingData(data.gestures, data.negatives)
            if args.adapt:
                base = (
                    starter_model(args.method)
                    if args.adapt == "starter"
                    else read_model(args.adapt)
                )
                trained = methods.adapt_model(args.method, base, training, options)
            else:
                trained = methods.train_model(
                    args.method,
                    training,
                    np.random.default_rng(args.seed),
                    options,
                    progress,
                )
    except (DatasetError, ValueError) as e:
        return fail(str(e), code=ExitCode.DATAERR)
    except ModelError as e:
        return fail(str(e), code=ExitCode.DATAERR)
    out = Path(args.out)
    try:
        out.write_bytes(trained.model)
    except OSError as e:
        return fail(f"cannot write {out}: {e.strerror}")
    method = methods.resolve(args.method).name
    if args.json:
        emit_json(
            {
                "out": str(out),
                "method": method,
                "recordings": len(data.gestures),
                "negatives": len(data.negatives),
                "report": list(trained.report),
                **_choices(trained.model),
            }
        )
    else:
        print(
            f"{method}: {len(data.gestures)} gesture recordings, "
            f"{len(data.negatives)} negatives -> {out}"
        )
        for line in trained.report:
            print(f"  {line}")
    sys.stdout.flush()
    return int(ExitCode.OK)
