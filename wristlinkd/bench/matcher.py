"""``wristlinkd bench matcher``: per-sample cost of the incremental matcher.

Measured in the same run on the same generated stream:

* ``incremental_us_per_sample``: :class:`wristlinkd.core.matcher.Matcher`
  per grid sample (ring buffer, running sums, one batched dot product);
* ``vectorised_us_per_sample``: the fair baseline, a straightforward
  vectorised recomputation of the same scores per grid sample: centre the
  last N samples, one ``einsum`` with the centred unit-norm templates, the
  same variance floor and S* weights, then the same decision;
  ``vectorised_ratio`` is vectorised / incremental, and
  ``max_score_difference`` (over ``scores_compared``) says the two give the
  same scores;
* ``naive_us_per_sample``: the per-pair baseline, ``numpy.corrcoef`` of every
  (gesture, signal) window with its template in a Python loop, averaged over
  S*, then the same decision (it mostly measures numpy's call overhead);
  ``ratio`` is naive / incremental;
* ``recogniser_us_per_input_sample``: the whole
  :class:`~wristlinkd.core.matcher.TemplateRecogniser` (frame -> resampling
  -> matcher) fed a 100 Hz watch stream, and from it
  ``streams_at_100hz_per_core``, how many such streams one core could serve.

The correlations of both are also compared (``max_rho_difference`` over
``rho_compared`` values), so the speed-up is not bought with another answer.

A ``spotter`` model (:mod:`wristlinkd.core.spotter`) has no correlation
matcher: for it the suite measures the whole
:class:`~wristlinkd.core.spotter.Spotter` (frame -> tilt -> resampling ->
bins -> one network evaluation per bin) per 100 Hz input sample, and checks
the streamed probabilities equal the batch twin's
(``max_probability_difference``).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Mapping

import numpy as np

from wristlinkd.adapters.model_files import read_model, starter_model
from wristlinkd.core.matcher import (
    STD_FLOOR,
    Matcher,
    TemplateRecogniser,
    normalise_templates,
)
from wristlinkd.core.recording import Recording
from wristlinkd.core.resample import resample, signal_matrix
from wristlinkd.core.signals import Signal
from wristlinkd.core.spotter import Spotter, SpotterModel, batch_probabilities
from wristlinkd.core.templates import TemplateSet, read_model_header
from wristlinkd.learning.forearm import GESTURE_LABELS, Person, generate_session
from wristlinkd.learning.methods import resolve

__all__ = ["HELP", "add_arguments", "render", "run"]

HELP = "per-sample cost of the incremental matcher vs same-run recomputations"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the suite's arguments."""
    parser.add_argument(
        "--method",
        default="default",
        help="whose starter model to run (default: default)",
    )
    parser.add_argument(
        "--model", metavar="PATH", help="a model file instead of the starter"
    )
    parser.add_argument(
        "--samples", type=int, default=4000, help="grid samples for the incremental run"
    )
    parser.add_argument(
        "--naive-samples", type=int, default=400, help="grid samples for the naive run"
    )


def _naive(
    x: np.ndarray, templates: np.ndarray, sstar: np.ndarray, theta: float
) -> tuple[float, np.ndarray]:
    """Return (seconds, rho per sample ``(T, G, S)``) of corrcoef per window."""
    g, s, n = templates.shape
    rho = np.full((len(x), g, s), np.nan)
    start = time.perf_counter()
    for k in range(n - 1, len(x)):
        window = x[k - n + 1 : k + 1]
        scores = np.zeros(g)
        for gi in range(g):
            total, used = 0.0, 0
            for si in range(s):
                if sstar[gi, si]:
                    r = float(np.corrcoef(window[:, si], templates[gi, si])[0, 1])
                    rho[k, gi, si] = r
                    total += r
                    used += 1
            scores[gi] = total / used if used else 0.0
        _ = scores.argmax() if scores.max() >= theta else -1
    return time.perf_counter() - start, rho


def _vectorised(
    x: np.ndarray,
    templates: np.ndarray,
    sstar: np.ndarray,
    floor: np.ndarray,
    theta: float,
) -> tuple[float, np.ndarray]:
    """Return (seconds, scores per sample ``(T, G)``) recomputed per window.

    What a good engineer writes without the incremental design: per sample,
    centre the window and take every (gesture, signal) dot product with one
    ``einsum`` against the centred unit-norm templates.
    """
    g, _, n = templates.shape
    that = normalise_templates(templates)  # (G, S, N)
    w = sstar / np.maximum(sstar.sum(axis=1, keepdims=True), 1)  # (G, S)
    var_floor = n * floor**2
    scores = np.full((len(x), g), np.nan)
    start = time.perf_counter()
    for k in range(n - 1, len(x)):
        window = x[k - n + 1 : k + 1]  # (N, S)
        centred = window - window.mean(axis=0)
        var = np.maximum(np.einsum("ns,ns->s", centred, centred), var_floor)
        rho = np.einsum("ns,gsn->gs", centred, that) / np.sqrt(var)
        scores[k] = (rho * w).sum(axis=1)
        _ = scores[k].argmax() if scores[k].max() >= theta else -1
    return time.perf_counter() - start, scores


def run(args: argparse.Namespace) -> Mapping[str, object]:
    """Measure and return the figures."""
    method = resolve(args.method).name
    model = read_model(args.model) if args.model else starter_model(method)
    rng = np.random.default_rng(0)
    person = Person(rate_hz=100.0)
    rec = generate_session(rng, person, list(GESTURE_LABELS) * 6, idle_s=(0.5, 1.5))
    if read_model_header(model)[2] == "spotter":
        return _spotter(SpotterModel.from_bytes(model), rec, args.samples)
    ts = TemplateSet.from_bytes(model)
    t_ms, x_all = signal_matrix(rec)
    columns = [tuple(Signal).index(s) for s in ts.signals]
    grid = np.concatenate([seg.x for seg in resample(t_ms, x_all, ts.rate_hz)])[
        :, columns
    ]
    reps = max(1, args.samples // len(grid) + 1)
    stream = np.tile(grid, (reps, 1))[: args.samples]
    floor = np.array([STD_FLOOR[s] for s in ts.signals])
    # theta above 1: never detect, so every sample pays the full match.
    m = Matcher(ts.templates, ts.sstar, 2.0, 0, floor)
    inc_scores = np.full((len(stream), len(ts.labels)), np.nan)
    start = time.perf_counter()
    for row in stream:
        m.push(row)
    incremental_s = time.perf_counter() - start
    # The same stream again, keeping every sample's scores to compare.
    m.reset()
    for k, row in enumerate(stream):
        m.push(row)
        if m.ready:
            inc_scores[k] = m.scores
    vec_s, vec_scores = _vectorised(stream, ts.templates, ts.sstar, floor, 2.0)
    full = slice(ts.n - 1, None)
    score_diff = float(np.abs(inc_scores[full] - vec_scores[full]).max())
    naive_x = stream[: max(args.naive_samples, ts.n + 1)]
    naive_s, naive_rho = _naive(naive_x, ts.templates, ts.sstar, 2.0)
    # Compare each correlation whose window is louder than the noise floor
    # (below it the matcher floors the variance on purpose; corrcoef does not).
    check = Matcher(ts.templates, ts.sstar, 2.0, 0, floor)
    diff, compared = 0.0, 0
    windows = np.lib.stride_tricks.sliding_window_view(naive_x, ts.n, axis=0)
    for k, row in enumerate(naive_x):
        check.push(row)
        if k < ts.n - 1:
            continue
        loud = windows[k - ts.n + 1].std(axis=1) > 2 * floor  # (S,)
        use = ts.sstar & loud[None, :]
        if use.any():
            d = np.abs(check.rho.T[use] - naive_rho[k][use])
            diff, compared = max(diff, float(d.max())), compared + int(use.sum())
    inc_us = incremental_s / len(stream) * 1e6
    vec_us = vec_s / (len(stream) - ts.n + 1) * 1e6
    naive_us = naive_s / (len(naive_x) - ts.n + 1) * 1e6
    # The whole recogniser on the 100 Hz frames (including resampling).
    frames = list(rec.frames())
    recogniser = TemplateRecogniser(ts)
    recogniser.matcher.theta = 2.0  # never detect: every sample pays the full match
    loops = max(1, args.samples // len(frames))
    start = time.perf_counter()
    for _ in range(loops):
        recogniser.reset()
        for f in frames:
            recogniser.push(f)
    rec_us = (time.perf_counter() - start) / (loops * len(frames)) * 1e6
    return {
        "method": ts.method,
        "gestures": len(ts.labels),
        "signals": len(ts.signals),
        "n": ts.n,
        "rate_hz": ts.rate_hz,
        "incremental_us_per_sample": round(inc_us, 2),
        "vectorised_us_per_sample": round(vec_us, 2),
        "vectorised_ratio": round(vec_us / inc_us, 2),
        "max_score_difference": score_diff,
        "scores_compared": int(np.isfinite(vec_scores[full]).sum()),
        "naive_us_per_sample": round(naive_us, 2),
        "ratio": round(naive_us / inc_us, 1),
        "max_rho_difference": diff,
        "rho_compared": compared,
        "recogniser_us_per_input_sample": round(rec_us, 2),
        "input_rate_hz": 100.0,
        "streams_at_100hz_per_core": round(1e6 / (100.0 * rec_us), 1),
    }


def _spotter(m: SpotterModel, rec: Recording, samples: int) -> Mapping[str, object]:
    """Time the whole spotter per 100 Hz input sample; check it against batch."""
    frames = list(rec.frames())
    spotter = Spotter(m)
    loops = max(1, samples // len(frames))
    start = time.perf_counter()
    for _ in range(loops):
        spotter.reset()
        for f in frames:
            spotter.push(f)
    us = (time.perf_counter() - start) / (loops * len(frames)) * 1e6
    # The streamed probabilities equal the batch twin's at every evaluation.
    d = rec.data
    batch = batch_probabilities(m, d[:, 0], d[:, 1:4], d[:, 7:10], d[:, 4:7])
    probs = np.concatenate([p for _, p, _ in batch])
    spotter.reset()
    diff, compared = 0.0, 0
    for f in frames:
        before = spotter.evaluations
        spotter.push(f)
        if spotter.evaluations > before and compared < len(probs):
            got = np.array(list(spotter.scores().values()))
            diff = max(diff, float(np.abs(got - probs[compared, :-1]).max()))
            compared += 1
    return {
        "method": "spotter",
        "gestures": len(m.labels),
        "signals": 9,
        "window_s": m.window_s,
        "rate_hz": m.rate_hz,
        "hidden": [w.shape[1] for w in m.members[0].weights[:-1]],
        "members": len(m.members),
        "evaluations_per_s": m.rate_hz / m.bin_samples,
        "max_probability_difference": diff,
        "probabilities_compared": compared,
        "recogniser_us_per_input_sample": round(us, 2),
        "input_rate_hz": 100.0,
        "input_samples": loops * len(frames),
        "streams_at_100hz_per_core": round(1e6 / (100.0 * us), 1),
    }


def render(figures: Mapping[str, object]) -> str:
    """Return the figures as text."""
    f = figures
    if f["method"] == "spotter":
        return "\n".join(
            [
                f"spotter ({f['gestures']} gestures, {f['window_s']:g} s window at "
                f"{f['rate_hz']:g} Hz, hidden {f['hidden']}, "
                f"{f['evaluations_per_s']:g} evaluations/s)",
                f"  recogniser   {f['recogniser_us_per_input_sample']} us per 100 Hz "
                f"input sample -> {f['streams_at_100hz_per_core']} streams at 100 Hz "
                "per core",
                f"  streamed = batch probabilities to "
                f"{f['max_probability_difference']:.1e} over "
                f"{f['probabilities_compared']} evaluations",
            ]
        )
    lines = [
        f"matcher ({f['method']}: {f['gestures']} gestures x {f['signals']} signals, "
        f"N = {f['n']} at {f['rate_hz']:g} Hz)",
        f"  incremental  {f['incremental_us_per_sample']} us per sample",
        f"  vectorised   {f['vectorised_us_per_sample']} us per sample (centre + "
        f"einsum per window): {f['vectorised_ratio']}x the incremental; scores "
        f"agree to {f['max_score_difference']:.1e} over {f['scores_compared']}",
        f"  naive        {f['naive_us_per_sample']} us per sample (corrcoef per "
        f"pair): {f['ratio']}x; correlations agree to "
        f"{f['max_rho_difference']:.1e} over {f['rho_compared']} values",
        f"  recogniser   {f['recogniser_us_per_input_sample']} us per 100 Hz input "
        f"sample -> {f['streams_at_100hz_per_core']} streams at 100 Hz per core",
    ]
    return "\n".join(lines)
