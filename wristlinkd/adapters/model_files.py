"""Model files at the edge: the shipped starter models and reading model files.

The core loads models from bytes (:func:`wristlinkd.core.methods.load_recogniser`);
this module adds the file side: ``recognition.model = ""`` means the starter
model shipped in the package for the selected method
(``wristlinkd/data/starter-<method>.json``), built only from the project's
generated gesture set (``scripts/build-starter-models``).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from wristlinkd.core import methods
from wristlinkd.core.errors import ModelError
from wristlinkd.core.recogniser import Recogniser
from wristlinkd.core.templates import MAX_MODEL_BYTES

__all__ = ["load_recogniser", "read_model", "starter_model", "starter_name"]


def starter_name(method: str) -> str:
    """Return the package data file name of a method's starter model.

    Raises:
        ModelError: for an unknown method.
    """
    return f"starter-{methods.resolve(method).name}.json"


def starter_model(method: str) -> bytes:
    """Return the starter model shipped for ``method`` (``default`` resolves).

    Raises:
        ModelError: for an unknown method or one that ships no starter.
    """
    name = starter_name(method)
    try:
        return resources.files("wristlinkd").joinpath("data", name).read_bytes()
    except (FileNotFoundError, OSError):
        raise ModelError(
            f"no starter model {name!r} is shipped; train one with `wristlinkd train`"
        ) from None


def read_model(path: str | Path) -> bytes:
    """Read a model file (size-limited).

    Raises:
        ModelError: if it cannot be read or is too large.
    """
    p = Path(path)
    try:
        if p.stat().st_size > MAX_MODEL_BYTES:
            raise ModelError(f"{p}: larger than {MAX_MODEL_BYTES} bytes")
        return p.read_bytes()
    except OSError as e:
        raise ModelError(f"{p}: cannot read ({e.strerror})") from None


def load_recogniser(method: str, model: bytes | None) -> Recogniser:
    """Return a recogniser for ``method`` running ``model`` (None: the starter).

    This is what the daemon calls with ``recognition.method`` and the bytes
    of ``recognition.model`` (or ``None`` when that key is empty).

    Raises:
        ModelError: unknown method, unreadable model, or a model file made by
            another method.
    """
    return methods.load_recogniser(
        method, starter_model(method) if model is None else model
    )
