"""``wristlinkd evaluate``: stream recordings through the recogniser and score it."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING

from wristlinkd.commands._common import emit_json, fail
from wristlinkd.commands._gestures import (
    Data,
    add_data_arguments,
    load_data,
    parse_options,
    progress_bar,
)
from wristlinkd.core.errors import DatasetError, ExitCode, ModelError

if TYPE_CHECKING:
    from wristlinkd.core.recording import Recording
    from wristlinkd.learning.methods import Progress
    from wristlinkd.learning.scoring import Evaluation, StreamResult

HELP = "stream recordings through the online recogniser and score it"
DESCRIPTION = """\
Evaluate a recogniser by streaming whole recordings through the same online
recogniser the daemon runs (resampled on their timestamps; nothing pre-cut).
In a gesture recording the first detection is the prediction (none = a miss)
and any further one a false positive; in a negative recording every
detection is a false positive, reported per minute per source.

Without --templates the starter model shipped for --method is evaluated;
a --templates file runs with the method that made it (a --method other
than default must match it).
--cv-subjects K trains --method on the other folds' people instead
(leave-people-out; folds deterministic by person id, gestures and
negatives of one person always in one fold; a recording without a person
id is refused). --method
dtw-baseline runs 1-NN DTW (dtw-python) on pre-cut epochs with the same
folds. --adapt-reps R measures personalisation: each person's first R
repetitions of each gesture adapt the base model, the rest are scored with
both. --thresholds T,T... streams the same held-out recordings again with
only the decision threshold changed (the same fold models; no retraining)
and reports accuracy and false positives per minute at each: the trade-off
to choose a threshold from (--plot-thresholds draws it).

Unintended state changes per minute, per state: every false detection (a
negative recording's, a gesture recording's extra or wrong-class one) is
handed to the real interaction machine resting in each state (Autonomous,
Hovering, Teleoperated, Fly up, Fly down); a gesture the machine refuses
costs nothing, one it accepts is counted. Given with the default machine
settings (flips disabled) and with flips enabled (--json:
unintended_state_changes).

examples:
  wristlinkd evaluate --templates me.json my-test.csv
  wristlinkd evaluate --method paper --cv-subjects 5 \\
      --dataset grwd grwd_gestures.npz --dataset geotec sw_har_watch.npz --json
  wristlinkd evaluate --method dtw-baseline --cv-subjects 5 --dataset grwd grwd.npz
  wristlinkd evaluate --model me.json --thresholds 0.5,0.6,0.7,0.8,0.9 \\
      my-test.csv --dataset geotec sw_har_watch.npz --plot-thresholds t.png
"""

DTW = "dtw-baseline"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add this command's arguments."""
    add_data_arguments(parser)
    parser.add_argument("--templates", "--model", metavar="MODEL", help="model file")
    parser.add_argument(
        "--method",
        default="default",
        help=f"recogniser method, or {DTW} (default: default)",
    )
    parser.add_argument(
        "--cv-subjects",
        type=int,
        default=0,
        metavar="K",
        help="leave-people-out cross-validation with K folds (by person id)",
    )
    parser.add_argument(
        "--adapt-reps",
        default="",
        metavar="R[,R...]",
        help="measure personalisation with R repetitions per gesture, e.g. 3,9",
    )
    parser.add_argument(
        "--option",
        action="append",
        default=[],
        metavar="KEY=NUMBER",
        help="a method option for training (repeatable)",
    )
    parser.add_argument(
        "--json", action="store_true", help="print the figures as one JSON object"
    )
    parser.add_argument("--plot", metavar="PNG", help="draw the confusion matrix")
    parser.add_argument(
        "--thresholds",
        default="",
        metavar="T[,T...]",
        help="also score these decision thresholds (spotter: probability; "
        "paper, correlation: theta)",
    )
    parser.add_argument(
        "--plot-thresholds",
        metavar="PNG",
        help="draw accuracy and false positives against --thresholds",
    )


_PlotArgs = tuple[list[list[int]], Sequence[str], Sequence[str], str]


def _plot(
    path: str,
    counts: Sequence[Sequence[int]],
    rows: Sequence[str],
    columns: Sequence[str],
    title: str,
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    m = np.asarray(counts, dtype=float)
    share = m / np.maximum(m.sum(axis=1, keepdims=True), 1.0)
    fig, ax = plt.subplots(figsize=(1.1 * len(columns) + 1.5, 0.8 * len(rows) + 1.5))
    ax.imshow(share, cmap="Blues", vmin=0.0, vmax=1.0)
    ax.set_xticks(range(len(columns)), labels=list(columns))
    ax.set_yticks(
        range(len(rows)),
        labels=[f"{r} ({int(m[i].sum())})" for i, r in enumerate(rows)],
    )
    ax.set_xlabel("recognised")
    ax.set_ylabel("actual")
    for i in range(len(rows)):
        for j in range(len(columns)):
            ax.text(
                j,
                i,
                f"{100 * share[i, j]:.0f}%",
                ha="center",
                va="center",
                color="white" if share[i, j] > 0.6 else "black",
                fontsize=9,
            )
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _settings(model: bytes) -> dict[str, object]:
    """Return the window, threshold and rate a model file states, if it does."""
    import json

    doc = json.loads(model)
    return {k: doc[k] for k in ("n", "theta", "threshold", "rate_hz") if k in doc}


def _reps(text: str) -> list[int]:
    out = []
    for part in text.split(","):
        if part.strip():
            value = int(part)
            if value < 1:
                raise ValueError("--adapt-reps values must be >= 1")
            out.append(value)
    return out


def _thresholds(text: str) -> list[float]:
    out = []
    for part in text.split(","):
        if part.strip():
            value = float(part)
            if not math.isfinite(value):
                raise ValueError("--thresholds values must be finite numbers")
            out.append(value)
    return sorted(set(out))


_Sweep = Sequence[tuple[float, "Evaluation"]]


def _sweep_rows(sweep: _Sweep) -> list[dict[str, object]]:
    return [
        {
            "threshold": theta,
            "accuracy": round(e.accuracy, 4),
            "false_negative_rate": round(e.false_negative_rate, 4),
            "false_positives_per_min": {
                k: round(v, 3) for k, v in e.false_positives_per_min().items()
            },
        }
        for theta, e in sweep
    ]


def _sweep_text(sweep: _Sweep) -> str:
    lines = ["threshold  accuracy  missed  false positives / min"]
    for theta, e in sweep:
        fp = ", ".join(f"{k} {v:.3g}" for k, v in e.false_positives_per_min().items())
        lines.append(
            f"{theta:<9g}  {100 * e.accuracy:6.1f} %  "
            f"{100 * e.false_negative_rate:4.1f} %  {fp}"
        )
    return "\n".join(lines)


def _plot_sweep(path: str, sweep: _Sweep, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = [theta for theta, _ in sweep]
    fig, acc_ax = plt.subplots(figsize=(7.0, 4.2))
    acc_ax.plot(
        x, [100 * e.accuracy for _, e in sweep], "o-", color="tab:blue",
        label="accuracy",
    )  # fmt: skip
    acc_ax.set_xlabel("decision threshold")
    acc_ax.set_ylabel("accuracy, % of gestures", color="tab:blue")
    fp_ax = acc_ax.twinx()
    fps = [e.false_positives_per_min() for _, e in sweep]
    colours = ("tab:red", "tab:orange", "tab:green", "tab:purple", "tab:brown")
    for i, source in enumerate(sorted({k for fp in fps for k in fp})):
        fp_ax.plot(
            x, [fp.get(source, 0.0) for fp in fps], "s--",
            color=colours[i % len(colours)], label=f"false positives, {source}",
        )  # fmt: skip
    fp_ax.set_ylabel("false positives per minute (symlog)")
    fp_ax.set_yscale("symlog", linthresh=0.1)
    handles, labels = acc_ax.get_legend_handles_labels()
    more_h, more_l = fp_ax.get_legend_handles_labels()
    acc_ax.legend(handles + more_h, labels + more_l, fontsize=8, loc="best")
    acc_ax.set_title(title, fontsize=10)
    acc_ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _title(method: str, args: argparse.Namespace, accuracy: float) -> str:
    how = f"{args.cv_subjects}-fold leave-people-out" if args.cv_subjects else "model"
    return f"{method} ({how}): accuracy {100 * accuracy:.1f} %"


def run(args: argparse.Namespace) -> int:
    """Evaluate and print the figures."""
    try:
        options = parse_options(args.option)
        reps = _reps(args.adapt_reps)
        thresholds = _thresholds(args.thresholds)
        if args.plot_thresholds and not thresholds:
            return fail(
                "--plot-thresholds needs --thresholds",
                "give the thresholds to score, e.g. --thresholds 0.5,0.7,0.9",
                ExitCode.USAGE,
            )
        with progress_bar("evaluating") as progress:  # on stderr, a terminal only
            data = load_data(args, progress)
            if not data.gestures and not data.negatives:
                return fail(
                    "nothing to evaluate",
                    "give recordings, --dataset NAME PATH or --generated PEOPLE",
                    ExitCode.NOINPUT,
                )
            if args.method == DTW:
                if thresholds:
                    return fail(f"{DTW} has no threshold", code=ExitCode.USAGE)
                return _dtw(args, data, progress)
            figures, text, plot, sweep = _stream(
                args, data, options, reps, thresholds, progress
            )
    except (DatasetError, ValueError) as e:
        return fail(str(e), code=ExitCode.DATAERR)
    except ModelError as e:
        return fail(str(e), code=ExitCode.DATAERR)
    if args.plot:
        _plot(args.plot, *plot)
    if args.plot_thresholds:
        _plot_sweep(args.plot_thresholds, sweep, plot[3])
    if args.json:
        emit_json(figures)
    else:
        print(text)
    return int(ExitCode.OK)


def _dtw(args: argparse.Namespace, data: Data, progress: Progress) -> int:
    from wristlinkd.learning.dtw_baseline import cross_validate_dtw

    if args.cv_subjects < 2:
        return fail(
            f"{DTW} needs --cv-subjects K (it trains on the other folds)",
            code=ExitCode.USAGE,
        )
    result = cross_validate_dtw(data.gestures, args.cv_subjects, progress=progress)
    figures = result.to_json()
    figures["cv_subjects"] = args.cv_subjects
    if args.plot:
        _plot(
            args.plot,
            result.confusion.tolist(),
            result.classes,
            result.classes,
            _title(DTW, args, result.accuracy),
        )
    if args.json:
        emit_json(figures)
    else:
        print(result.render())
    return int(ExitCode.OK)


def _same_model(model: bytes) -> Callable[[str], bytes]:
    """Return a base-model lookup that gives everyone ``model``."""

    def base_for(person: str) -> bytes:
        return model

    return base_for


def _stream(
    args: argparse.Namespace,
    data: Data,
    options: Mapping[str, float],
    reps: list[int],
    thresholds: list[float],
    prog: Progress,
) -> tuple[dict[str, object], str, _PlotArgs, _Sweep]:
    import numpy as np

    from wristlinkd.adapters.model_files import read_model, starter_model
    from wristlinkd.core import methods
    from wristlinkd.learning import crossval
    from wristlinkd.learning.false_commands import unintended_state_changes
    from wristlinkd.learning.scoring import evaluate_results, stream

    method = methods.resolve(args.method).name
    rng = np.random.default_rng(args.seed)
    figures: dict[str, object]
    base_for: Callable[[str], bytes]
    runs: list[tuple[bytes, Sequence[Recording]]]
    if args.cv_subjects:
        if args.templates:
            raise ValueError("--cv-subjects trains its own models; drop --templates")
        cv = crossval.cross_validate(
            method,
            data.gestures,
            data.negatives,
            args.cv_subjects,
            rng,
            dict(options),
            prog,
        )
        ev = cv.evaluation
        streamed: Sequence[StreamResult] = cv.results
        figures = ev.to_json()
        figures["folds"] = [
            {
                "people": list(people),
                "model": _settings(model),
                "accuracy": round(f.accuracy, 4),
                "false_negative_rate": round(f.false_negative_rate, 4),
                "false_positives_per_min": {
                    k: round(v, 3) for k, v in f.false_positives_per_min().items()
                },
            }
            for (f, people), model in zip(cv.folds, cv.models, strict=True)
        ]
        figures["cv_subjects"] = args.cv_subjects
        runs = list(
            zip(
                cv.models,
                crossval.fold_tests(data.gestures, data.negatives, args.cv_subjects),
                strict=True,
            )
        )
        base_for = cv.model_for
    else:
        if args.templates:
            model = read_model(args.templates)
            method = methods.method_for(args.method, model).name
        else:
            model = starter_model(method)
        recogniser = methods.load_recogniser(method, model)
        results = []
        total = len(data.gestures) + len(data.negatives)
        for i, rec in enumerate([*data.gestures, *data.negatives]):
            results.append(stream(recogniser, rec))
            prog(i + 1, total, "streaming")
        ev = evaluate_results(results)
        streamed = results
        figures = ev.to_json()
        figures["model"] = args.templates or "(starter)"
        figures["model_settings"] = _settings(model)
        base_for = _same_model(model)
        runs = [(model, [*data.gestures, *data.negatives])]
    figures["method"] = method
    changes = unintended_state_changes(streamed)
    figures["unintended_state_changes"] = changes.to_json()
    text = ev.render() + "\n\n" + changes.render()
    sweep: _Sweep = ()
    if thresholds:
        sweep = crossval.sweep_thresholds(method, runs, thresholds, prog)
        figures["threshold_sweep"] = _sweep_rows(sweep)
        text += "\n\n" + _sweep_text(sweep)
    if reps:
        rows = []
        for r in reps:
            p = crossval.personalise(
                method, base_for, data.gestures, r, dict(options), prog
            )
            rows.append(
                {
                    "reps": r,
                    "people": p.people,
                    "base_accuracy": round(p.base.accuracy, 4),
                    "adapted_accuracy": round(p.adapted.accuracy, 4),
                    "base_false_negative_rate": round(p.base.false_negative_rate, 4),
                    "adapted_false_negative_rate": round(
                        p.adapted.false_negative_rate, 4
                    ),
                    "gestures": p.adapted.gestures,
                }
            )
            text += (
                f"\npersonalised with {r} repetitions per gesture ({p.people} people, "
                f"{p.adapted.gestures} held-out gestures): accuracy "
                f"{100 * p.base.accuracy:.1f} % -> {100 * p.adapted.accuracy:.1f} %"
            )
        figures["personalisation"] = rows
    plot = (
        ev.confusion.tolist(),
        ev.classes,
        ev.columns,
        _title(method, args, ev.accuracy),
    )
    return figures, text, plot, sweep
