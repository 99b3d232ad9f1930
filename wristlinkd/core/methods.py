"""Recogniser methods the daemon can run: a registry of model loaders.

A method is a name with a loader (model bytes ->
:class:`~wristlinkd.core.recogniser.Recogniser`). Model files of every
method are JSON objects starting with ``format``, ``version`` and ``method``
(:func:`wristlinkd.core.templates.read_model_header`), so a file says which
method it belongs to and a mismatch is a clear error. How a method is
*trained* (and personalised, retuned, swept) is learning's business:
:mod:`wristlinkd.learning.methods` registers a trainer under the same name.
The daemon needs only this module.

Registered here:

* ``paper``: SPEC's method exactly as written (N = 35, alpha = 0.7, theta =
  0.75, the first epoch as reference, the nine signals, 1 s latency).
* ``correlation``: the same incremental matcher with the measured-better
  training (:mod:`wristlinkd.learning.methods`).
* ``spotter``: a small neural network over a gravity-aligned 2.4 s sliding
  window with a null class (:mod:`wristlinkd.core.spotter`).

``default`` is an alias: the best method measured by leave-people-out
cross-validation (see README "Gestures"). Moving the default is one
:func:`set_default`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from wristlinkd.core.errors import ModelError, UsageError
from wristlinkd.core.matcher import TemplateRecogniser
from wristlinkd.core.recogniser import Recogniser
from wristlinkd.core.spotter import Spotter, SpotterModel
from wristlinkd.core.templates import TemplateSet, read_model_header

__all__ = [
    "DEFAULT",
    "LoadFn",
    "Method",
    "check_file",
    "load_recogniser",
    "method_for",
    "method_names",
    "register",
    "resolve",
    "set_default",
]

DEFAULT = "default"

LoadFn = Callable[[bytes], Recogniser]


@dataclass(frozen=True)
class Method:
    """One recogniser method, as the daemon sees it.

    Attributes:
        name: registry key (config ``recognition.method``).
        summary: one line for ``--help`` and reports.
        load: model bytes -> a fresh recogniser (raises ``ModelError``).
    """

    name: str
    summary: str
    load: LoadFn


_METHODS: dict[str, Method] = {}
_ALIASES: dict[str, str] = {}


def register(method: Method) -> None:
    """Add a method to the registry.

    Raises:
        UsageError: if the name is taken or is ``default``.
    """
    if method.name in _METHODS or method.name == DEFAULT:
        raise UsageError(f"method {method.name!r} is already registered")
    _METHODS[method.name] = method


def set_default(name: str) -> None:
    """Make ``default`` resolve to a registered method.

    Raises:
        UsageError: if it is not registered.
    """
    if name not in _METHODS:
        raise UsageError(f"no method {name!r}")
    _ALIASES[DEFAULT] = name


def method_names() -> tuple[str, ...]:
    """Return the selectable names: ``default`` first, then the methods."""
    return (DEFAULT, *sorted(_METHODS))


def resolve(name: str) -> Method:
    """Return the method a name selects (``default`` follows the alias).

    Raises:
        ModelError: for an unknown name (it is the operator's input).
    """
    method = _METHODS.get(_ALIASES.get(name, name))
    if method is None:
        raise ModelError(
            f"unknown recognition method {name!r}; choose one of "
            f"{', '.join(method_names())}"
        )
    return method


def check_file(method: Method, model: bytes) -> None:
    """Check that ``model`` was made by ``method``.

    Raises:
        ModelError: for an unreadable file or one of another method.
    """
    _, _, file_method = read_model_header(model)
    if file_method != method.name:
        raise ModelError(
            f"the model file was made by method {file_method!r}, but the method "
            f"selected is {method.name!r}"
        )


def method_for(name: str, model: bytes | None) -> Method:
    """Return the method that runs ``model`` when ``name`` was selected.

    ``default`` with a model file selects the method that made the file (a
    file says which it is); without a file, the default method. Any other
    name selects that method, and a file must have been made by it.

    Raises:
        ModelError: for an unknown name, an unreadable file, or a file made
            by another method than the one named.
    """
    if name == DEFAULT and model is not None:
        return resolve(read_model_header(model)[2])
    method = resolve(name)
    if model is not None:
        check_file(method, model)
    return method


def load_recogniser(method: str, model: bytes) -> Recogniser:
    """Return a fresh recogniser of ``method`` running ``model``.

    ``default`` runs a file of any registered method (:func:`method_for`).

    Raises:
        ModelError: for an unknown method, an unreadable file, or a file
            made by another method than the one named.
    """
    return method_for(method, model).load(model)


def _load_templates(model: bytes) -> Recogniser:
    return TemplateRecogniser(TemplateSet.from_bytes(model))


def _load_spotter(model: bytes) -> Recogniser:
    return Spotter(SpotterModel.from_bytes(model))


register(
    Method(
        "paper",
        "SPEC's method as written: N = 35, alpha = 0.7, theta = 0.75, 9 signals",
        _load_templates,
    )
)
register(
    Method(
        "correlation",
        "the paper's matcher, better trained: medoid, longer window, "
        "per-gesture S*, N and theta by CV",
        _load_templates,
    )
)
register(
    Method(
        "spotter",
        "a small neural network over a gravity-aligned 2.4 s sliding "
        "window, with a null class",
        _load_spotter,
    )
)
set_default("spotter")
