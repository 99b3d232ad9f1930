"""The method registries: loaders (core) and trainers (learning) under one name."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from tests.core import gesture_data
from wristlinkd.core import methods as runtime
from wristlinkd.core.errors import DatasetError, ModelError, UsageError
from wristlinkd.core.matcher import TemplateRecogniser
from wristlinkd.core.methods import Method, load_recogniser, method_for, method_names
from wristlinkd.core.recording import Recording
from wristlinkd.core.templates import TemplateSet
from wristlinkd.learning import methods
from wristlinkd.learning.methods import (
    SPOTTER_FP_BUDGET_PER_MIN,
    SPOTTER_THRESHOLD,
    SPOTTER_THRESHOLD_GRID,
    SPOTTER_THRESHOLD_TOLERANCE,
    THETA_GRID,
    Trainer,
    TrainingData,
    adapt_model,
    choose_settings,
    false_positive_kinds,
    pick_threshold,
    resolve,
    train_model,
)
from wristlinkd.learning.scoring import Evaluation
from wristlinkd.learning.training import correlation_params


def _plain_method(monkeypatch: pytest.MonkeyPatch, name: str) -> None:
    """Register ``name``: paper's loader and paper's training, nothing else."""
    monkeypatch.setattr(runtime, "_METHODS", dict(runtime._METHODS))
    monkeypatch.setattr(runtime, "_ALIASES", dict(runtime._ALIASES))
    monkeypatch.setattr(methods, "_TRAINERS", dict(methods._TRAINERS))
    runtime.register(Method(name, "test", runtime.resolve("paper").load))
    methods.register(Trainer(name, resolve("paper").train))


def test_names_and_the_default_alias() -> None:
    """default resolves to the best measured method; unknown names are ModelErrors."""
    assert method_names()[0] == "default"
    assert {"paper", "correlation"} <= set(method_names())
    assert resolve("default").name == "spotter"
    assert resolve("paper").name == "paper"
    with pytest.raises(ModelError, match="unknown recognition method"):
        resolve("magic")


def test_registering_twice_or_a_bad_default_is_a_usage_error() -> None:
    """Names are unique; the default must be registered."""
    paper = runtime.resolve("paper")
    with pytest.raises(UsageError):
        runtime.register(paper)
    with pytest.raises(UsageError):
        runtime.register(Method("default", "", paper.load))
    with pytest.raises(UsageError):
        runtime.set_default("magic")
    with pytest.raises(UsageError, match="already has a trainer"):
        methods.register(resolve("paper"))
    with pytest.raises(UsageError, match="no method 'magic' to train"):
        methods.register(Trainer("magic", resolve("paper").train))
    with pytest.raises(UsageError, match="no method 'default' to train"):
        methods.register(Trainer("default", resolve("paper").train))


def test_a_method_that_only_runs_cannot_be_trained(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A loader without a trainer runs, and training it says it cannot."""
    monkeypatch.setattr(runtime, "_METHODS", dict(runtime._METHODS))
    runtime.register(Method("runonly", "test", runtime.resolve("paper").load))
    with pytest.raises(ModelError, match="'runonly' cannot be trained here"):
        train_model("runonly", TrainingData(()), np.random.default_rng(0))


def test_a_new_method_is_one_registration(monkeypatch: pytest.MonkeyPatch) -> None:
    """register + set_default moves the default without touching callers."""
    _plain_method(monkeypatch, "other")
    runtime.set_default("other")
    assert resolve("default").name == "other"
    assert runtime.resolve("default").name == "other"


def test_paper_trains_loads_and_reports() -> None:
    """train_model(paper) gives a paper template file and a recogniser."""
    data = TrainingData(gesture_data.gestures())
    trained = train_model("paper", data, np.random.default_rng(0))
    ts = TemplateSet.from_bytes(trained.model)
    assert ts.method == "paper"
    assert ts.n == 35
    assert ts.theta == 0.75
    assert len(ts.signals) == 9
    assert ts.sstar.all()
    assert ts.training["subjects"] == 3
    assert ts.training["sources"] == "generated"
    assert any(line.startswith("up:") for line in trained.report)
    rec = load_recogniser("paper", trained.model)
    assert isinstance(rec, TemplateRecogniser)
    assert set(rec.labels) == {"up", "down", "left", "right", "circle_cw", "circle_ccw"}


def test_a_file_of_another_method_is_refused() -> None:
    """Loading a paper file as correlation names both methods."""
    model = train_model(
        "paper", TrainingData(gesture_data.gestures()), np.random.default_rng(0)
    ).model
    with pytest.raises(ModelError, match="'paper'"):
        load_recogniser("correlation", model)
    with pytest.raises(ModelError):
        adapt_model("correlation", model, TrainingData(gesture_data.gestures()))


def test_default_runs_a_file_of_any_method() -> None:
    """ "default" with a file selects the file's method; without one, the default."""
    model = train_model(
        "paper", TrainingData(gesture_data.gestures()), np.random.default_rng(0)
    ).model
    assert method_for("default", model).name == "paper"
    assert method_for("paper", model).name == "paper"
    assert method_for("default", None).name == resolve("default").name
    assert method_for("correlation", None).name == "correlation"
    assert isinstance(load_recogniser("default", model), TemplateRecogniser)
    with pytest.raises(ModelError, match="unknown recognition method 'mine'"):
        method_for("default", model.replace(b'"paper"', b'"mine"', 1))


def test_options_are_checked() -> None:
    """Unknown options are usage errors; theta is validated."""
    data = TrainingData(gesture_data.gestures())
    with pytest.raises(UsageError):
        train_model("paper", data, np.random.default_rng(0), {"n": 50.0})
    with pytest.raises(UsageError):
        train_model("correlation", data, np.random.default_rng(0), {"theta": 3.0})


def test_correlation_with_a_given_theta() -> None:
    """correlation with n and theta given skips the cross-validation."""
    data = TrainingData(gesture_data.gestures())
    trained = train_model(
        "correlation", data, np.random.default_rng(0), {"n": 40.0, "theta": 0.6}
    )
    doc = json.loads(trained.model)
    assert doc["method"] == "correlation"
    assert doc["n"] == 40
    assert doc["theta"] == 0.6
    assert doc["training"]["settings_rule"] == "given"
    assert doc["training"]["reference"] == "medoid"
    assert len(doc["signals"]) == 12
    assert trained.report[0] == "N = 40, theta = 0.6"


def test_n_and_theta_by_cross_validation_by_subject() -> None:
    """choose_settings returns grid values and reports every step's progress."""
    data = TrainingData(gesture_data.gestures(), gesture_data.negatives())
    calls: list[tuple[int, int, str]] = []
    n, theta, utility = choose_settings(
        data,
        lambda k: correlation_params(n=k),
        (30, 40),
        np.random.default_rng(0),
        progress=lambda *a: calls.append(a),
    )
    assert n in (30, 40)
    assert theta in THETA_GRID
    assert len(utility) == 2 * len(THETA_GRID)
    assert utility[f"n={n},theta={theta:g}"] == max(utility.values())
    assert calls[-1][:2] == (6, 6)
    trained = train_model("correlation", data, np.random.default_rng(0), {"n": 40.0})
    doc = json.loads(trained.model)
    assert doc["n"] == 40
    assert "cross-validation" in doc["training"]["settings_rule"]
    fixed = train_model(
        "correlation", data, np.random.default_rng(0), {"n": 40.0, "theta": 0.55}
    )
    assert json.loads(fixed.model)["theta"] == 0.55


def test_adapt_model_personalises() -> None:
    """adapt_model keeps the method and marks the file adapted."""
    base = train_model(
        "paper", TrainingData(gesture_data.gestures()), np.random.default_rng(0)
    ).model
    me = [r for r in gesture_data.gestures() if r.meta["subject"] == "gen-0"][:4]
    tuned = adapt_model("paper", base, TrainingData(me), {"prior_weight": 1.0})
    doc = json.loads(tuned.model)
    assert doc["method"] == "paper"
    assert doc["training"]["adapted"] is True
    assert doc["training"]["adapt_prior_weight"] == 1.0


def test_a_method_without_adaptation(monkeypatch: pytest.MonkeyPatch) -> None:
    """adapt_model on a method that cannot adapt is a ModelError."""
    _plain_method(monkeypatch, "fixed")
    with pytest.raises(ModelError, match="cannot personalise"):
        adapt_model("fixed", b"{}", TrainingData(()))


def test_with_threshold_changes_only_the_threshold(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Templates get a new theta, a spotter a new threshold; all else stays."""
    from wristlinkd.core.spotter import SpotterModel

    g = gesture_data.gestures()
    paper = train_model("paper", TrainingData(g), np.random.default_rng(0)).model
    tuned = TemplateSet.from_bytes(methods.with_threshold("default", paper, 0.6))
    assert tuned.theta == 0.6
    assert tuned.with_settings(theta=0.75).to_bytes() == paper
    spot = train_model(
        "spotter", _spotter_data(), np.random.default_rng(0), TINY_SPOTTER
    ).model
    again = SpotterModel.from_bytes(methods.with_threshold("spotter", spot, 0.4))
    assert again.threshold == 0.4
    assert json.loads(again.to_bytes())["members"] == json.loads(spot)["members"]
    with pytest.raises(ModelError, match=r"threshold 1\.5"):
        methods.with_threshold("spotter", spot, 1.5)
    with pytest.raises(ModelError, match="threshold -2"):
        methods.with_threshold("paper", paper, -2.0)
    with pytest.raises(ModelError, match="made by method 'paper'"):
        methods.with_threshold("spotter", paper, 0.5)
    _plain_method(monkeypatch, "fixed")
    fixed = TemplateSet.from_bytes(paper).with_settings(method="fixed").to_bytes()
    with pytest.raises(ModelError, match="no decision threshold"):
        methods.with_threshold("fixed", fixed, 0.5)
    with pytest.raises(ModelError, match="no decision threshold"):
        methods.at_threshold("fixed", fixed, [])


def test_training_needs_events() -> None:
    """Recordings without gesture events cannot be trained on."""
    with pytest.raises(DatasetError):
        train_model(
            "paper", TrainingData(gesture_data.negatives()), np.random.default_rng(0)
        )


def test_theta_with_too_little_data_keeps_the_most_cautious() -> None:
    """One recording leaves folds empty; with nothing to score, the top theta wins."""
    data = TrainingData(gesture_data.gestures()[:1])
    n, theta, utility = choose_settings(
        data, lambda k: correlation_params(n=k), (40,), np.random.default_rng(0)
    )
    assert set(utility.values()) == {0.0}
    assert (n, theta) == (40, max(THETA_GRID))


# -- the spotter ----------------------------------------------------------------

TINY_SPOTTER: dict[str, float] = {
    "epochs": 1,
    "copies": 0,
    "negative_copies": 0,
    "hidden": 8,
}


def _spotter_data() -> TrainingData:
    from tests.core.spotter_gestures import LABELS, idle, session

    rng = np.random.default_rng(11)
    gestures = [session(rng, list(LABELS)) for _ in range(2)]
    negatives = [
        Recording({"subject": "n", "source": source}, idle(rng, 4.0).data)
        for source in ("grwd-negative", "geotec")
    ]
    return TrainingData(gestures, negatives)


def test_spotter_trains_loads_and_adapts_through_the_registry() -> None:
    """train_model / load_recogniser / adapt_model round trip for spotter."""
    from tests.core.spotter_gestures import frames, session
    from wristlinkd.core.spotter import Spotter, SpotterModel

    data = _spotter_data()
    trained = train_model("spotter", data, np.random.default_rng(0), TINY_SPOTTER)
    doc = json.loads(trained.model)
    assert doc["method"] == "spotter"
    assert doc["threshold"] == methods.SPOTTER_THRESHOLD
    assert "fewer than 3 people" in doc["training"]["threshold_choice"]["rule"]
    assert len(doc["members"]) == 3  # the ensemble by default
    # the source "...-negative" is a hard negative (trained like a gesture file)
    assert doc["training"]["gesture_recordings"] == 3
    assert doc["training"]["negative_recordings"] == 1
    assert doc["training"]["settings"]["hidden"] == [8, 8]
    assert doc["training"]["hard_negative_recordings"] == 1
    assert doc["training"]["subjects"] == 1
    rec = load_recogniser("spotter", trained.model)
    assert isinstance(rec, Spotter)
    assert rec.labels == ("down", "left", "right", "up")
    assert rec.threshold == methods.SPOTTER_THRESHOLD
    assert set(rec.scores()) == set(rec.labels)
    for f in frames(session(np.random.default_rng(3), ["up"])):
        rec.push(f)
    assert 0.0 <= max(rec.scores().values()) <= 1.0
    rec.reset()
    assert max(rec.scores().values()) == 0.0
    mine = TrainingData([session(np.random.default_rng(4), ["up", "down"])])
    adapted = adapt_model("spotter", trained.model, mine, {"adapt_epochs": 1})
    assert "adapted" in SpotterModel.from_bytes(adapted.model).training
    assert isinstance(load_recogniser("spotter", adapted.model), Spotter)


def _people(n: int, reps: int = 2) -> TrainingData:
    """Spotter gestures and everyday motion of ``n`` people with person ids."""
    from tests.core.spotter_gestures import LABELS, idle, session

    rng = np.random.default_rng(21)
    gestures, negatives = [], []
    for p in range(n):
        who = {"person": f"test:{p}", "subject": str(p), "source": "test"}
        for _ in range(reps):
            s = session(rng, list(rng.permutation(LABELS)))
            gestures.append(Recording(who, s.data, s.events))
        negatives.append(
            Recording({**who, "source": "test-motion"}, idle(rng, 6.0).data)
        )
    return TrainingData(gestures, negatives)


def test_the_spotter_threshold_is_chosen_by_cross_validation_by_person() -> None:
    """With 3+ people training chooses its threshold on held-out people and
    records the curve; the rule: the highest within tolerance of the best."""
    data = _people(3)
    seen: list[str] = []
    trained = train_model(
        "spotter", data, np.random.default_rng(0), TINY_SPOTTER,
        lambda d, t, w: seen.append(w),
    )  # fmt: skip
    doc = json.loads(trained.model)
    choice = doc["training"]["threshold_choice"]
    assert doc["threshold"] == choice["chosen"]
    assert "cross-validation by person" in choice["rule"]
    assert choice["folds"] == 3
    assert choice["held_out_gestures"] == 3 * 2 * 4  # everyone held out once
    assert choice["held_out_recordings"] == 3 * 3
    curve = {row["threshold"]: row for row in choice["curve"]}
    assert tuple(curve) == SPOTTER_THRESHOLD_GRID
    quiet = [
        row
        for row in curve.values()
        if all(
            v <= SPOTTER_FP_BUDGET_PER_MIN[k]
            for k, v in row["false_positives_per_min_by_kind"].items()
        )
    ]
    assert quiet  # everyday motion of these test people is easy
    best = max(row["accuracy"] for row in quiet)
    within = [
        row["threshold"]
        for row in quiet
        if row["accuracy"] >= best - SPOTTER_THRESHOLD_TOLERANCE
    ]
    assert choice["chosen"] == max(within)
    assert any(w.startswith("choosing the threshold, fold 3/3") for w in seen)
    assert trained.report[-1].endswith(
        "cross-validation by person on the training data"
    )
    # The same seed with the chosen threshold given: the same networks.
    given = train_model(
        "spotter", data, np.random.default_rng(0),
        {**TINY_SPOTTER, "threshold": choice["chosen"]},
    )  # fmt: skip
    again = json.loads(given.model)
    assert again["members"] == doc["members"]
    assert again["training"]["threshold_choice"]["rule"] == "given"


def _curve_point(correct: int, fp: dict[str, tuple[int, float]]) -> Evaluation:
    """An evaluation with ``correct`` of 10 up gestures and these false positives."""
    confusion = np.zeros((5, 6), dtype=np.int64)
    confusion[0, 0] = correct
    confusion[0, -1] = 10 - correct
    return Evaluation(
        classes=("up", "down", "left", "right", "circle"),
        columns=("up", "down", "left", "right", "circle", "none"),
        confusion=confusion,
        fp_count={s: n for s, (n, _) in fp.items()},
        fp_minutes={s: m for s, (_, m) in fp.items()},
    )


def test_the_threshold_keeps_the_false_positive_budget() -> None:
    """The most accurate threshold is passed over when it breaks a budget; with
    none within budget the quietest is taken."""
    loud = {"grwd-negative": (10, 10.0), "geotec": (0, 10.0)}  # 1 / min deliberate
    quiet = {"grwd-negative": (4, 10.0), "geotec": (1, 10.0)}  # 0.4 and 0.1 / min
    curve = [
        (0.5, _curve_point(10, loud)),
        (0.8, _curve_point(8, quiet)),
        (0.9, _curve_point(7, quiet)),
    ]
    assert pick_threshold(curve) == 0.8
    assert false_positive_kinds(curve[0][1]) == {"deliberate": 1.0, "everyday": 0.0}
    assert (
        pick_threshold([(0.5, _curve_point(10, loud)), (0.7, _curve_point(9, loud))])
        == 0.7
    )
    assert (
        pick_threshold([(0.6, _curve_point(9, {}))]) == 0.6
    )  # no negatives: no budget
    with pytest.raises(UsageError):
        pick_threshold([])


def test_nested_cross_validation_chooses_on_the_training_folds_only() -> None:
    """Each fold's model chose its threshold on that fold's training people."""
    from wristlinkd.learning.crossval import cross_validate

    data = _people(6, reps=1)
    cv = cross_validate(
        "spotter", data.gestures, data.negatives, 2, np.random.default_rng(0),
        TINY_SPOTTER,
    )  # fmt: skip
    for (_, people), model in zip(cv.folds, cv.models, strict=True):
        assert len(people) == 3
        choice = json.loads(model)["training"]["threshold_choice"]
        assert choice["held_out_gestures"] == 3 * 4  # the other three people's
        assert choice["held_out_recordings"] == 3 * 2


def test_spotter_options_are_checked() -> None:
    """A non-finite or out-of-range option is a usage error; a threshold is kept."""
    settings = methods.spotter_settings({"threshold": 0.9, "negative_weight": 2.0})
    assert settings.threshold == 0.9
    assert settings.negative_weight == 2.0
    # adaptation's options pass through training unused
    assert methods.spotter_settings({"seed": 3.0}).threshold == SPOTTER_THRESHOLD
    assert methods.spotter_settings({"members": 2.0}).members == 2
    with pytest.raises(UsageError, match="finite"):
        methods.spotter_settings({"epochs": math.inf})
    with pytest.raises(UsageError):
        methods.spotter_settings({"threshold": 1.5})
    data = _spotter_data()
    with pytest.raises(UsageError, match="seed"):
        adapt_model(
            "spotter",
            train_model("spotter", data, np.random.default_rng(0), TINY_SPOTTER).model,
            data,
            {"seed": math.nan},
        )
    with pytest.raises(ModelError, match="made by method 'paper'"):
        load_recogniser(
            "spotter",
            train_model(
                "paper", TrainingData(gesture_data.gestures()), np.random.default_rng(0)
            ).model,
        )
