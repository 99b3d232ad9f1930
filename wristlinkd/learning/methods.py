"""Training the recogniser methods: a registry of trainers beside the loaders.

:mod:`wristlinkd.core.methods` says which methods the daemon can run (a
name and a loader); this module says how each is trained, personalised,
retuned and swept (:class:`Trainer`, registered under the same name), so
the daemon never imports training code.

* ``paper``: SPEC's method exactly as written.
* ``correlation``: the same incremental matcher with the measured-better
  training: medoid reference, a longer window (1-1.8 s), one lag
  per epoch, a refinement pass, the informative per-gesture S* (gyroscope
  rates allowed), and N and theta chosen by cross-validation by person on
  the training data (:func:`choose_settings`).
* ``spotter`` (:mod:`wristlinkd.learning.spotter_training`): negatives whose
  ``source`` ends in ``-negative`` (deliberate non-gestures recorded like
  gestures, e.g. GRWD's twist / p / s / v) are trained as hard negatives,
  the others (everyday motion) as weighted negatives; the threshold is
  chosen by nested cross-validation by person
  (:func:`choose_spotter_threshold`).

Adding a method is one :func:`wristlinkd.core.methods.register` (its
loader) and one :func:`register` here (its trainer).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np

from wristlinkd.core import methods as runtime
from wristlinkd.core.errors import ModelError, UsageError
from wristlinkd.core.recording import Recording
from wristlinkd.core.spotter import SpotterModel
from wristlinkd.core.templates import TemplateSet
from wristlinkd.learning.folds import PERSON, training_folds
from wristlinkd.learning.scoring import Evaluation, StreamResult, evaluate_results
from wristlinkd.learning.spotter_training import (
    SpotterSettings,
    TrainedSpotter,
    adapt_spotter,
    train_spotter,
)
from wristlinkd.learning.training import (
    PAPER,
    TrainParams,
    adapt_templates,
    build_templates,
    collect_epochs,
    correlation_params,
    epoch_params_for,
)
from wristlinkd.learning.tuning import (
    AtThreshold,
    results_at,
    score_traces,
    spotter_at_threshold,
    templates_at_threshold,
)

__all__ = [
    "Progress",
    "TrainedModel",
    "Trainer",
    "TrainingData",
    "adapt_model",
    "at_threshold",
    "choose_settings",
    "choose_spotter_threshold",
    "false_positive_kinds",
    "no_progress",
    "pick_threshold",
    "prefixed",
    "register",
    "resolve",
    "train_model",
    "trainer_of",
    "with_threshold",
]

Options = Mapping[str, float]


#: Told how far a long job has got: ``(done, total, what)`` (a progress bar).
Progress = Callable[[int, int, str], None]


def no_progress(done: int, total: int, what: str) -> None:
    """Ignore progress (the default)."""


def prefixed(progress: Progress, what: str) -> Progress:
    """Return ``progress`` with ``what`` in front of each step's description."""

    def told(done: int, total: int, step: str) -> None:
        progress(done, total, f"{what}: {step}")

    return told


@dataclass(frozen=True)
class TrainingData:
    """What a method trains on.

    Attributes:
        gestures: recordings with labelled gesture events
            (``meta["person"]`` says who, for cross-validation).
        negatives: recordings of non-gesture motion (no events), for methods
            that tune their rejection; may be empty.
    """

    gestures: Sequence[Recording]
    negatives: Sequence[Recording] = ()


@dataclass(frozen=True)
class TrainedModel:
    """A trained model file and what training says about it.

    Attributes:
        model: the model file's bytes.
        report: human-readable lines (kept repetitions per gesture...).
    """

    model: bytes
    report: tuple[str, ...]


TrainFn = Callable[[TrainingData, np.random.Generator, Options, Progress], TrainedModel]
AdaptFn = Callable[[bytes, TrainingData, Options], TrainedModel]
TraceFn = Callable[[bytes, Sequence[Recording], Progress], AtThreshold]


@dataclass(frozen=True)
class Trainer:
    """How one method (:class:`wristlinkd.core.methods.Method`) is trained.

    Attributes:
        name: the method's registry key.
        train: data, rng, options, progress -> model.
        adapt: base model bytes, one person's data, options -> model; or
            ``None`` if the method cannot personalise.
        options: the option names ``train`` understands.
        retune: model bytes, a decision threshold -> the same model with
            that threshold; or ``None``.
        trace: model bytes, recordings, progress -> threshold -> what
            streaming them would give at that threshold, computed once
            (``evaluate --thresholds``, choices inside training); or
            ``None`` (the method has no threshold to sweep).
    """

    name: str
    train: TrainFn
    adapt: AdaptFn | None = None
    options: tuple[str, ...] = ()
    retune: Callable[[bytes, float], bytes] | None = None
    trace: TraceFn | None = None


_TRAINERS: dict[str, Trainer] = {}


def register(trainer: Trainer) -> None:
    """Add the trainer of a method the runtime registry holds.

    Raises:
        UsageError: if the method is not registered to run, or already has one.
    """
    if trainer.name not in runtime.method_names() or trainer.name == runtime.DEFAULT:
        raise UsageError(f"no method {trainer.name!r} to train")
    if trainer.name in _TRAINERS:
        raise UsageError(f"method {trainer.name!r} already has a trainer")
    _TRAINERS[trainer.name] = trainer


def trainer_of(method: runtime.Method) -> Trainer:
    """Return the trainer of a method.

    Raises:
        ModelError: if the method has no trainer (it can only run).
    """
    trainer = _TRAINERS.get(method.name)
    if trainer is None:
        raise ModelError(f"method {method.name!r} cannot be trained here")
    return trainer


def resolve(name: str) -> Trainer:
    """Return the trainer of the method a name selects (``default`` resolves).

    Raises:
        ModelError: for an unknown name or a method without a trainer.
    """
    return trainer_of(runtime.resolve(name))


def _method_for(name: str, model: bytes) -> Trainer:
    return trainer_of(runtime.method_for(name, model))


def _check_options(m: Trainer, options: Options) -> None:
    unknown = set(options) - set(m.options)
    if unknown:
        raise UsageError(
            f"method {m.name!r} takes options {m.options}, not {sorted(unknown)}"
        )


def train_model(
    method: str,
    data: TrainingData,
    rng: np.random.Generator,
    options: Options | None = None,
    progress: Progress = no_progress,
) -> TrainedModel:
    """Train ``method`` on ``data``.

    Raises:
        ModelError: for an unknown method.
        UsageError: for options the method does not take.
        DatasetError: if the data holds nothing to train on.
    """
    m = resolve(method)
    opts = options or {}
    _check_options(m, opts)
    return m.train(data, rng, opts, progress)


def adapt_model(
    method: str, base: bytes, data: TrainingData, options: Options | None = None
) -> TrainedModel:
    """Personalise a base model with one person's repetitions.

    Raises:
        ModelError: for an unknown method, one that cannot adapt, or a base
            file of another method.
    """
    m = resolve(method)
    if m.adapt is None:
        raise ModelError(f"method {m.name!r} cannot personalise a model")
    runtime.check_file(runtime.resolve(m.name), base)
    return m.adapt(base, data, options or {})


def with_threshold(method: str, model: bytes, threshold: float) -> bytes:
    """Return ``model`` with another decision threshold (all else the same).

    Raises:
        ModelError: for an unknown method, one without a threshold to tune,
            a file of another method, or a threshold the file cannot hold.
    """
    m = _method_for(method, model)
    if m.retune is None:
        raise ModelError(f"method {m.name!r} has no decision threshold to sweep")
    try:
        return m.retune(model, threshold)
    except (ModelError, UsageError) as e:
        raise ModelError(f"threshold {threshold:g}: {e}") from None


def at_threshold(
    method: str,
    model: bytes,
    recordings: Sequence[Recording],
    progress: Progress = no_progress,
) -> AtThreshold:
    """Stream-equivalently trace ``model`` over recordings once; return
    threshold -> the results streaming would give with that threshold.

    Raises:
        ModelError: for an unknown method, one without a threshold to
            sweep, or a file of another method.
    """
    m = _method_for(method, model)
    if m.trace is None:
        raise ModelError(f"method {m.name!r} has no decision threshold to sweep")
    return m.trace(model, recordings, progress)


# -- the template methods ------------------------------------------------------


def _retune_templates(model: bytes, theta: float) -> bytes:
    return TemplateSet.from_bytes(model).with_settings(theta=theta).to_bytes()


def _adapt_templates(base: bytes, data: TrainingData, options: Options) -> TrainedModel:
    ts = TemplateSet.from_bytes(base)
    sets = collect_epochs(data.gestures, epoch_params_for(ts))
    weight = float(options.get("prior_weight", 1.0))
    adapted, report = adapt_templates(ts, sets, prior_weight=weight)
    return TrainedModel(adapted.to_bytes(), report.lines)


def _train_paper(
    data: TrainingData,
    rng: np.random.Generator,
    options: Options,
    progress: Progress,
) -> TrainedModel:
    sets = collect_epochs(data.gestures, PAPER)
    ts, report = build_templates(sets, PAPER, rng, _provenance(data))
    return TrainedModel(ts.to_bytes(), report.lines)


def _provenance(data: TrainingData) -> dict[str, str | float | int | bool]:
    sources = sorted({r.meta.get("source", "recording") for r in data.gestures})
    people = {r.meta.get(PERSON, "") for r in data.gestures}
    return {
        "sources": ",".join(sources),
        "subjects": len(people),
        "recordings": len(data.gestures),
    }


#: Thresholds tried by :func:`choose_settings`.
THETA_GRID: tuple[float, ...] = tuple(round(0.3 + 0.025 * i, 3) for i in range(27))
#: Window lengths (samples at 50 Hz: 1.0, 1.4 and 1.8 s) tried by ``correlation``.
N_GRID: tuple[int, ...] = (50, 70, 90)


def choose_settings(
    data: TrainingData,
    make_params: Callable[[int], TrainParams],
    n_grid: Sequence[int],
    rng: np.random.Generator,
    folds: int = 3,
    progress: Progress = no_progress,
) -> tuple[int, float, dict[str, float]]:
    """Choose the window N and theta by cross-validation by person.

    The training people are split into ``folds`` groups
    (:func:`wristlinkd.learning.folds.training_folds`: gestures and negatives
    together; one person's own recordings by position); for each group
    and each N of ``n_grid``, templates are built from the other groups and
    the group's gesture and negative recordings are scored at every theta of
    :data:`THETA_GRID` (score traces, :mod:`wristlinkd.learning.tuning`). The
    chosen pair maximises, summed over the groups, ``correct - wrong -
    false positives`` (a wrong or spurious gesture costs what a right one
    gains); ties go to the higher theta, then the shorter window.

    Returns:
        ``(n, theta, utility per "n=..,theta=..")``.
    """
    both, _ = training_folds([*data.gestures, *data.negatives], folds)
    g_fold, n_fold = both[: len(data.gestures)], both[len(data.gestures) :]
    utility = {(n, t): 0.0 for n in n_grid for t in THETA_GRID}
    steps = folds * len(n_grid)
    for f in range(folds):
        train = [r for r, k in zip(data.gestures, g_fold, strict=True) if k != f]
        test = [r for r, k in zip(data.gestures, g_fold, strict=True) if k == f]
        negs = [r for r, k in zip(data.negatives, n_fold, strict=True) if k == f]
        for i, n in enumerate(n_grid):
            progress(f * len(n_grid) + i, steps, "choosing N and theta")
            params = make_params(n)
            sets = collect_epochs(train, params)
            if not sets or not test:
                continue
            ts, _ = build_templates(sets, params, rng)
            traces = score_traces(ts, [*test, *negs])
            latency = round(params.latency_s * params.rate_hz)
            for theta in THETA_GRID:
                ev = evaluate_results(results_at(traces, ts.labels, theta, latency))
                wrong = ev.gestures - ev.correct - int(ev.confusion[:, -1].sum())
                fps = ev.extra + sum(ev.fp_count.values())
                utility[(n, theta)] += ev.correct - wrong - fps
    progress(steps, steps, "choosing N and theta")
    n, theta = max(utility, key=lambda k: (utility[k], k[1], -k[0]))
    return n, theta, {f"n={k[0]},theta={k[1]:g}": u for k, u in utility.items()}


def _train_correlation(
    data: TrainingData,
    rng: np.random.Generator,
    options: Options,
    progress: Progress,
) -> TrainedModel:
    n_opt, theta_opt = options.get("n"), options.get("theta")
    provenance = _provenance(data)
    if theta_opt is not None:
        n, theta = int(n_opt if n_opt is not None else 70), float(theta_opt)
        provenance["settings_rule"] = "given"
    else:
        grid = (int(n_opt),) if n_opt is not None else N_GRID
        n, theta, _ = choose_settings(
            data, lambda k: correlation_params(n=k), grid, rng, progress=progress
        )
        provenance["settings_rule"] = (
            "N in " + "/".join(str(k) for k in grid) + " and theta chosen by 3-fold "
            "cross-validation by person on the training data (fewer than 3 people: "
            "by position), maximising correct - wrong - false positives"
        )
    if not (math.isfinite(theta) and -1.0 <= theta <= 1.0):
        raise UsageError("theta must be in [-1, 1]")
    params = correlation_params(n=n, theta=theta)
    sets = collect_epochs(data.gestures, params)
    ts, report = build_templates(sets, params, rng, provenance)
    return TrainedModel(ts.to_bytes(), (f"N = {n}, theta = {theta:g}", *report.lines))


register(
    Trainer(
        name="paper",
        train=_train_paper,
        adapt=_adapt_templates,
        options=("prior_weight",),
        retune=_retune_templates,
        trace=templates_at_threshold,
    )
)
register(
    Trainer(
        name="correlation",
        train=_train_correlation,
        adapt=_adapt_templates,
        options=("n", "theta", "prior_weight"),
        retune=_retune_templates,
        trace=templates_at_threshold,
    )
)


# -- the spotter ---------------------------------------------------------------

#: The spotter's decision threshold (on the ensemble's mean probability)
#: when training cannot choose one (``threshold`` not given and fewer than
#: :data:`SPOTTER_THRESHOLD_FOLDS` people to choose it by cross-validation,
#: e.g. one person's own recordings): the nested choice
#: (:func:`choose_spotter_threshold`) on every person of the shared data,
#:   wristlinkd train --method spotter $ALL --out spotter.json --json
#: (figure ``train-spotter``, docs/figures/train-spotter.json; a test keeps
#: the two equal). No threshold kept every kind of negative within
#: :data:`SPOTTER_FP_BUDGET_PER_MIN` there, so the rule took the quietest.
SPOTTER_THRESHOLD = 0.99
#: The thresholds the nested choice tries.
SPOTTER_THRESHOLD_GRID: tuple[float, ...] = (
    0.5, 0.6, 0.7, 0.75, 0.8, 0.85, 0.9, 0.93, 0.95, 0.97, 0.98, 0.99,
)  # fmt: skip
#: Folds (by person) of the nested threshold choice.
SPOTTER_THRESHOLD_FOLDS = 3
#: Accuracy the chosen threshold may give up against the best one.
SPOTTER_THRESHOLD_TOLERANCE = 0.005
#: False positives per minute the chosen threshold may give on the held-out
#: training people (issue 20's goals): deliberate non-command motion
#: (negatives whose source ends in :data:`HARD_NEGATIVE_SUFFIX`) and
#: everyday motion (every other negative source).
SPOTTER_FP_BUDGET_PER_MIN: Mapping[str, float] = {"deliberate": 0.5, "everyday": 0.1}
#: Option -> how it sets :class:`SpotterSettings` (counts are rounded).
_SPOTTER_OPTIONS: dict[str, Callable[[float], dict[str, object]]] = {
    "threshold": lambda v: {"threshold": float(v)},
    "epochs": lambda v: {"epochs": round(v)},
    "copies": lambda v: {"copies": round(v)},
    "negative_copies": lambda v: {"negative_copies": round(v)},
    "hidden": lambda v: {"hidden": (round(v), round(v))},
    "members": lambda v: {"members": round(v)},
    "negative_weight": lambda v: {"negative_weight": float(v)},
}
#: A negative whose ``source`` ends so is a hard negative.
HARD_NEGATIVE_SUFFIX = "-negative"


def spotter_settings(options: Options) -> SpotterSettings:
    """Return the training settings the options select (the rest: defaults).

    Raises:
        UsageError: for a value out of range.
    """
    kw: dict[str, object] = {"threshold": SPOTTER_THRESHOLD}
    for key, value in options.items():
        if key in _SPOTTER_OPTIONS:
            if not math.isfinite(value):
                raise UsageError(f"option {key} must be finite")
            kw.update(_SPOTTER_OPTIONS[key](value))
    return SpotterSettings(**kw)  # type: ignore[arg-type]


def _is_hard(r: Recording) -> bool:
    return r.meta.get("source", "").endswith(HARD_NEGATIVE_SUFFIX)


def _fit_spotter(
    data: TrainingData,
    rng: np.random.Generator,
    settings: SpotterSettings,
    progress: Progress,
    provenance: Mapping[str, object] | None = None,
) -> TrainedSpotter:
    """Train one spotter: hard negatives like gestures, everyday ones weighted."""
    hard = [r for r in data.negatives if _is_hard(r)]
    everyday = [r for r in data.negatives if not _is_hard(r)]
    summary: dict[str, object] = {**_provenance(data), **(provenance or {})}
    summary["hard_negative_recordings"] = len(hard)
    return train_spotter(
        [*data.gestures, *hard], everyday, rng, settings, progress, summary
    )


@dataclass(frozen=True)
class ThresholdChoice:
    """A decision threshold chosen by cross-validation by person.

    Attributes:
        threshold: the chosen one.
        curve: per threshold tried, the pooled held-out evaluation.
        folds: how many folds (by person).
    """

    threshold: float
    curve: tuple[tuple[float, Evaluation], ...]
    folds: int

    def to_json(self) -> dict[str, object]:
        """Return the choice as the model file's provenance records it."""
        return {
            "chosen": self.threshold,
            "rule": f"{self.folds}-fold cross-validation by person on the "
            "training data only (each fold's spotter trained on the other "
            "folds, its probability trace streamed once over its held-out "
            "gestures and negatives, every threshold applied to the trace); "
            "among the thresholds whose pooled false positives per minute stay "
            "within "
            + ", ".join(f"{v:g} ({k})" for k, v in SPOTTER_FP_BUDGET_PER_MIN.items())
            + ", the highest whose pooled accuracy is within "
            f"{100 * SPOTTER_THRESHOLD_TOLERANCE:g} points of their best (none "
            "within: the highest tried)",
            "folds": self.folds,
            "held_out_gestures": self.curve[0][1].gestures,
            "held_out_recordings": self.curve[0][1].recordings,
            "curve": [
                {
                    "threshold": theta,
                    "accuracy": round(e.accuracy, 4),
                    "false_negative_rate": round(e.false_negative_rate, 4),
                    "false_positives_per_min": {
                        k: round(v, 3) for k, v in e.false_positives_per_min().items()
                    },
                    "false_positives_per_min_by_kind": {
                        k: round(v, 3) for k, v in false_positive_kinds(e).items()
                    },
                }
                for theta, e in self.curve
            ],
        }


def choose_spotter_threshold(
    data: TrainingData,
    settings: SpotterSettings,
    rng: np.random.Generator,
    folds: int = SPOTTER_THRESHOLD_FOLDS,
    progress: Progress = no_progress,
) -> ThresholdChoice | None:
    """Choose the spotter's threshold by cross-validation on the training data.

    The training people are dealt into ``folds`` folds
    (:func:`wristlinkd.learning.folds.training_folds`); per fold a spotter is
    trained on the others (the same settings, a child generator of ``rng``)
    and its probability trace computed once over the fold's gestures and
    negatives (:func:`wristlinkd.learning.tuning.spotter_at_threshold`); every
    threshold of :data:`SPOTTER_THRESHOLD_GRID` is applied to the traces and
    the held-out results pooled. The choice: the highest threshold whose
    accuracy is within :data:`SPOTTER_THRESHOLD_TOLERANCE` of the best.

    Returns:
        The choice, or ``None`` with fewer than ``folds`` people with
        gestures (or recordings without a person id): nobody to hold out.

    Raises:
        DatasetError: if a fold's training data holds nothing to train on.
    """
    recordings = [*data.gestures, *data.negatives]
    fold, by_person = training_folds(recordings, folds)
    if not by_person:
        return None
    seeds = rng.spawn(folds)
    pooled: dict[float, list[StreamResult]] = {t: [] for t in SPOTTER_THRESHOLD_GRID}
    g_fold, n_fold = fold[: len(data.gestures)], fold[len(data.gestures) :]
    for f in range(folds):
        train = TrainingData(
            [r for r, k in zip(data.gestures, g_fold, strict=True) if k != f],
            [r for r, k in zip(data.negatives, n_fold, strict=True) if k != f],
        )
        held = [r for r, k in zip(recordings, fold, strict=True) if k == f]
        what = f"choosing the threshold, fold {f + 1}/{folds}"
        inner = _fit_spotter(train, seeds[f], settings, prefixed(progress, what))
        at = spotter_at_threshold(inner.model, held, prefixed(progress, what))
        for theta, results in pooled.items():
            results += at(theta)
    curve = tuple((t, evaluate_results(pooled[t])) for t in SPOTTER_THRESHOLD_GRID)
    return ThresholdChoice(pick_threshold(curve), curve, folds)


def false_positive_kinds(evaluation: Evaluation) -> dict[str, float]:
    """Return pooled false positives per minute by kind of negative source.

    Kinds are those of :data:`SPOTTER_FP_BUDGET_PER_MIN`: ``deliberate`` for
    sources ending in :data:`HARD_NEGATIVE_SUFFIX`, ``everyday`` for the
    rest; a kind with no minutes streamed is left out.
    """
    counts: dict[str, float] = {}
    minutes: dict[str, float] = {}
    for source, m in evaluation.fp_minutes.items():
        kind = "deliberate" if source.endswith(HARD_NEGATIVE_SUFFIX) else "everyday"
        counts[kind] = counts.get(kind, 0.0) + evaluation.fp_count.get(source, 0)
        minutes[kind] = minutes.get(kind, 0.0) + m
    return {k: counts[k] / m for k, m in minutes.items() if m > 0}


def pick_threshold(curve: Sequence[tuple[float, Evaluation]]) -> float:
    """Return the threshold the nested choice takes from a held-out curve.

    Among the thresholds whose false positives stay within
    :data:`SPOTTER_FP_BUDGET_PER_MIN` (per kind, pooled; a kind not streamed
    is no constraint), the highest whose accuracy is within
    :data:`SPOTTER_THRESHOLD_TOLERANCE` of the best of them; when none stays
    within the budget, the highest threshold tried (the quietest).

    Raises:
        UsageError: for an empty curve.
    """
    if not curve:
        raise UsageError("an empty threshold curve")
    within = [
        (t, e)
        for t, e in curve
        if all(
            rate <= SPOTTER_FP_BUDGET_PER_MIN[kind]
            for kind, rate in false_positive_kinds(e).items()
        )
    ]
    if not within:
        return max(t for t, _ in curve)
    best = max(e.accuracy for _, e in within)
    return max(t for t, e in within if e.accuracy >= best - SPOTTER_THRESHOLD_TOLERANCE)


def _train_spotter(
    data: TrainingData,
    rng: np.random.Generator,
    options: Options,
    progress: Progress,
) -> TrainedModel:
    settings = spotter_settings(options)
    choice = None
    if "threshold" in options:
        how = "given"
    else:
        choice = choose_spotter_threshold(data, settings, rng, progress=progress)
        how = (
            f"the default SPOTTER_THRESHOLD: fewer than {SPOTTER_THRESHOLD_FOLDS} "
            "people to choose it by cross-validation"
            if choice is None
            else f"chosen by {SPOTTER_THRESHOLD_FOLDS}-fold cross-validation by "
            "person on the training data"
        )
    if choice is not None:
        settings = replace(settings, threshold=choice.threshold)
        record = choice.to_json()
    else:
        record = {"chosen": settings.threshold, "rule": how}
    out = _fit_spotter(
        data,
        rng,
        settings,
        prefixed(progress, "training"),
        {"threshold_choice": record},
    )
    return TrainedModel(
        out.model, (*out.report, f"threshold {settings.threshold:g}: {how}")
    )


def _retune_spotter(model: bytes, threshold: float) -> bytes:
    return replace(SpotterModel.from_bytes(model), threshold=threshold).to_bytes()


#: Layers of each network personalisation keeps as they are (``adapt_frozen``):
#: all but the last. Chosen while developing on two leave-people-out folds
#: of GRWD (an exploration, not a figure of this repository): tuning the
#: last two layers as well bent the cross-user model away from the person's
#: later repetitions more often and added extra detections. README "Figures"
#: measures the choice (``--adapt-reps``).
ADAPT_FROZEN_LAYERS = 2


def _adapt_spotter(base: bytes, data: TrainingData, options: Options) -> TrainedModel:
    seed = options.get("seed", 0.0)
    if not math.isfinite(seed):
        raise UsageError("option seed must be finite")
    out = adapt_spotter(
        base,
        data.gestures,
        np.random.default_rng(abs(round(seed))),
        epochs=round(options.get("adapt_epochs", 8.0)),
        frozen=round(options.get("adapt_frozen", float(ADAPT_FROZEN_LAYERS))),
    )
    return TrainedModel(out.model, out.report)


register(
    Trainer(
        name="spotter",
        train=_train_spotter,
        adapt=_adapt_spotter,
        options=(*_SPOTTER_OPTIONS, "seed", "adapt_epochs", "adapt_frozen"),
        retune=_retune_spotter,
        trace=spotter_at_threshold,
    )
)
