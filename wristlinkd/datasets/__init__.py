"""Readers that turn recorded datasets and recording files into :class:`Recording`.

Every reader returns :class:`wristlinkd.core.recording.Recording` objects in
SI units and the watch frame of :mod:`wristlinkd.core.signals`, with fused
orientation and linear acceleration filled in, and ``meta`` keys ``name``,
``source``, ``subject`` (the source's own id) and ``person`` (an id unique
across sources, ``<family>:<id>``: what cross-validation folds by; see
:mod:`wristlinkd.learning.folds`). Nothing read here may be committed to the
repository (the datasets' licences forbid it); the shipped starter models
and the tests use generated data only.
"""

from __future__ import annotations

__all__: list[str] = []
