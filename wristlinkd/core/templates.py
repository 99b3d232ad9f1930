"""Template sets and their file format (JSON, versioned, self-describing).

A template set holds one template per (gesture, signal) (SPEC "Template
building": 9 x 5 in the paper), the signal subset S*(gest) each gesture's
score averages over (SPEC eq. 10), and everything the matcher needs to run
them: grid rate, window length N, threshold theta and the latency window.

The file is UTF-8 JSON (no pickle, readable, diffable)::

    {
      "format": "wristlinkd-templates", "version": 1,
      "method": "paper",                   # the recogniser method that made it
      "rate_hz": 50.0, "n": 35, "theta": 0.75, "latency_s": 1.0,
      "signals": ["roll", "pitch", ...],   # signals with a template
      "sstar_rule": "...",                 # how S* was chosen, in words
      "training": {"alpha": 0.7, "reference": "first", ...},  # provenance
      "gestures": [
        {"label": "up", "sstar": ["roll", ...],
         "epochs": 60, "kept": {"roll": 55, ...},
         "template": {"roll": [N numbers], ...}},
        ...
      ]
    }

``kept`` counts the epochs that passed the alpha filter per signal; the
rejected count is ``epochs - kept``. Numbers are written with 9 significant
digits. The core reads and writes bytes; files are an edge concern.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Annotated, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from wristlinkd.core.errors import ModelError
from wristlinkd.core.signals import Signal

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "MAX_MODEL_BYTES",
    "TemplateSet",
    "read_model_header",
]

FORMAT = "wristlinkd-templates"
FORMAT_VERSION = 1
#: A model file larger than this is refused before parsing.
MAX_MODEL_BYTES = 16 * 1024 * 1024
_MAX_N = 1000
_MAX_GESTURES = 64

Scalar = str | float | int | bool


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class _GestureFile(_Strict):
    label: Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[^,\n]+$")]
    sstar: list[Signal]
    epochs: Annotated[int, Field(ge=0)]
    kept: dict[Signal, Annotated[int, Field(ge=0)]]
    template: dict[Signal, list[float]]


class _TemplateFile(_Strict):
    format: Literal["wristlinkd-templates"]
    version: int
    method: Annotated[str, Field(min_length=1, max_length=64)]
    rate_hz: Annotated[float, Field(ge=1, le=1000)]
    n: Annotated[int, Field(ge=2, le=_MAX_N)]
    theta: Annotated[float, Field(ge=-1, le=1)]
    latency_s: Annotated[float, Field(ge=0, le=60)]
    signals: Annotated[list[Signal], Field(min_length=1)]
    sstar_rule: str
    training: dict[str, Scalar] = Field(default_factory=dict)
    gestures: Annotated[
        list[_GestureFile], Field(min_length=1, max_length=_MAX_GESTURES)
    ]


class _Header(BaseModel):
    model_config = ConfigDict(extra="ignore")
    format: str
    version: int
    method: str


@dataclass(frozen=True)
class TemplateSet:
    """Templates for the correlation matcher, with their S* and settings.

    Attributes:
        method: the recogniser method name that built it (``"paper"``...).
        rate_hz: the grid rate the templates are sampled at.
        theta: decision threshold on a gesture's averaged correlation.
        latency_s: after a detection, no matching for this long.
        signals: the signals that have a template (columns of ``templates``).
        labels: gesture labels, in tie-break order (first wins a tie).
        templates: shape ``(G, S, N)``, float64, the averaged epochs.
        sstar: shape ``(G, S)``, bool, S*(gest): the signals each gesture's
            score averages over.
        epochs: shape ``(G,)``, int, epochs extracted per gesture.
        kept: shape ``(G, S)``, int, epochs that passed the alpha filter.
        sstar_rule: how S* was chosen, in words.
        training: provenance and parameters (alpha, reference, source...).
    """

    method: str
    rate_hz: float
    theta: float
    latency_s: float
    signals: tuple[Signal, ...]
    labels: tuple[str, ...]
    templates: NDArray[np.float64]
    sstar: NDArray[np.bool_]
    epochs: NDArray[np.int64]
    kept: NDArray[np.int64]
    sstar_rule: str = ""
    training: Mapping[str, Scalar] = field(default_factory=dict)

    def __post_init__(self) -> None:
        """Check the shapes agree.

        Raises:
            ModelError: if they do not, or values are not finite.
        """
        g, s = len(self.labels), len(self.signals)
        t = self.templates
        if t.ndim != 3 or t.shape[:2] != (g, s) or not 2 <= t.shape[2] <= _MAX_N:
            raise ModelError(f"templates must have shape ({g}, {s}, N)")
        if self.sstar.shape != (g, s) or self.kept.shape != (g, s):
            raise ModelError("sstar and kept must have shape (gestures, signals)")
        if self.epochs.shape != (g,):
            raise ModelError("epochs must have one entry per gesture")
        if not np.isfinite(t).all():
            raise ModelError("templates must be finite")
        if len(set(self.labels)) != g or len(set(self.signals)) != s:
            raise ModelError("labels and signals must be unique")
        if not (math.isfinite(self.theta) and -1.0 <= self.theta <= 1.0):
            raise ModelError("theta must be in [-1, 1]")

    @property
    def n(self) -> int:
        """Return the window length N in samples."""
        return int(self.templates.shape[2])

    def gesture(self, label: str) -> int:
        """Return the index of a label.

        Raises:
            KeyError: for an unknown label.
        """
        return self.labels.index(label)

    def with_settings(
        self, theta: float | None = None, method: str | None = None
    ) -> TemplateSet:
        """Return a copy with another threshold and/or method name."""
        return replace(
            self,
            theta=self.theta if theta is None else theta,
            method=self.method if method is None else method,
        )

    def to_bytes(self) -> bytes:
        """Return the template file (UTF-8 JSON)."""
        gestures = []
        for gi, label in enumerate(self.labels):
            gestures.append(
                {
                    "label": label,
                    "sstar": [
                        str(s)
                        for si, s in enumerate(self.signals)
                        if self.sstar[gi, si]
                    ],
                    "epochs": int(self.epochs[gi]),
                    "kept": {
                        str(s): int(self.kept[gi, si])
                        for si, s in enumerate(self.signals)
                    },
                    "template": {
                        str(s): [_num(v) for v in self.templates[gi, si]]
                        for si, s in enumerate(self.signals)
                    },
                }
            )
        doc = {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "method": self.method,
            "rate_hz": _num(self.rate_hz),
            "n": self.n,
            "theta": _num(self.theta),
            "latency_s": _num(self.latency_s),
            "signals": [str(s) for s in self.signals],
            "sstar_rule": self.sstar_rule,
            "training": dict(self.training),
            "gestures": gestures,
        }
        return (json.dumps(doc, indent=1, allow_nan=False) + "\n").encode()

    @classmethod
    def from_bytes(cls, data: bytes) -> TemplateSet:
        """Parse a template file.

        Raises:
            ModelError: if it is too large, not JSON, of another format or
                version, or inconsistent (naming what is wrong).
        """
        header = read_model_header(data)
        if header[0] != FORMAT:
            raise ModelError(f"not a template file (format {header[0]!r})")
        if header[1] != FORMAT_VERSION:
            raise ModelError(
                f"template file version {header[1]}; this reads {FORMAT_VERSION}"
            )
        try:
            doc = _TemplateFile.model_validate_json(data)
        except ValidationError as e:
            first = e.errors()[0]
            where = ".".join(str(p) for p in first["loc"])
            raise ModelError(
                f"invalid template file at {where}: {first['msg']}"
            ) from None
        signals = tuple(doc.signals)
        g, s, n = len(doc.gestures), len(signals), doc.n
        templates = np.zeros((g, s, n))
        sstar = np.zeros((g, s), dtype=bool)
        kept = np.zeros((g, s), dtype=np.int64)
        for gi, gest in enumerate(doc.gestures):
            if set(gest.template) != set(signals) or set(gest.kept) != set(signals):
                raise ModelError(
                    f"gesture {gest.label!r}: template and kept must list every signal"
                )
            if not set(gest.sstar) <= set(signals):
                raise ModelError(f"gesture {gest.label!r}: S* names unknown signals")
            for si, sig in enumerate(signals):
                values = gest.template[sig]
                if len(values) != n:
                    raise ModelError(
                        f"gesture {gest.label!r} signal {sig}: {len(values)} values, "
                        f"n is {n}"
                    )
                templates[gi, si] = values
                kept[gi, si] = gest.kept[sig]
                sstar[gi, si] = sig in gest.sstar
        return cls(
            method=doc.method,
            rate_hz=doc.rate_hz,
            theta=doc.theta,
            latency_s=doc.latency_s,
            signals=signals,
            labels=tuple(gest.label for gest in doc.gestures),
            templates=templates,
            sstar=sstar,
            epochs=np.array([gest.epochs for gest in doc.gestures], dtype=np.int64),
            kept=kept,
            sstar_rule=doc.sstar_rule,
            training=doc.training,
        )

    def summary(self) -> list[str]:
        """Return one line per gesture: S* and how many epochs were kept."""
        lines = []
        for gi, label in enumerate(self.labels):
            used = [s for si, s in enumerate(self.signals) if self.sstar[gi, si]]
            kept = self.kept[gi][self.sstar[gi]] if used else self.kept[gi]
            lines.append(
                f"{label}: {int(self.epochs[gi])} epochs, kept "
                f"{int(kept.min()) if kept.size else 0}-"
                f"{int(kept.max()) if kept.size else 0} per signal; "
                f"S* = {', '.join(str(s) for s in used) or '(none)'}"
            )
        return lines


def read_model_header(data: bytes) -> tuple[str, int, str]:
    """Return a model file's ``(format, version, method)``.

    Every wristlinkd model file is a JSON object with these three keys, so a
    loader can route a file to its method before parsing the rest.

    Raises:
        ModelError: if it is too large, not UTF-8 JSON, or lacks them.
    """
    if len(data) > MAX_MODEL_BYTES:
        raise ModelError(f"model file larger than {MAX_MODEL_BYTES} bytes")
    try:
        header = _Header.model_validate_json(data)
    except ValidationError:
        raise ModelError(
            "not a wristlinkd model file (a JSON object with format, version, method)"
        ) from None
    return header.format, header.version, header.method


def _num(value: float) -> float:
    """Return ``value`` rounded to 9 significant digits (stable, readable)."""
    return float(f"{float(value):.9g}")
