"""What `run` reads before it opens a socket, checked without opening one.

The schema (:mod:`wristlinkd.config`) sees values; this module sees what the
values point at: the recogniser's method and model file, the TLS certificate
and key (readable, and a pair), the MAVLink signing key, the MAVSDK extra, the
recording directory. `check-config` lists these with the schema's issues, and
`run` refuses to start on any of them with exit 78 (EX_CONFIG), the code
systemd's ``RestartPreventExitStatus=`` stops on: a file that is missing
today is missing at the next restart too. Every issue names its file.

Nothing here writes, creates or binds anything.
"""

from __future__ import annotations

import importlib.util
import os
import ssl
from collections.abc import Callable
from pathlib import Path

from wristlinkd.adapters.model_files import load_recogniser, read_model
from wristlinkd.adapters.vehicle.base import SigningKeyError, read_signing_key
from wristlinkd.config import Config
from wristlinkd.core.errors import ConfigIssue, ModelError

__all__ = ["resource_issues"]


#: Each check with the fields it reads (skipped when one was refused).
_CHECKS: tuple[tuple[tuple[str, ...], Callable[[Config], list[ConfigIssue]]], ...]


def resource_issues(
    config: Config, usable: Callable[..., bool] = lambda *fields: True
) -> list[ConfigIssue]:
    """Return every problem with the files and modules ``config`` needs.

    Args:
        config: the validated configuration (refused fields at defaults).
        usable: whether the named fields hold the operator's valid values
            (:meth:`wristlinkd.config.Validation.usable`); a check that reads
            a refused one is skipped. Default: all are.
    """
    issues: list[ConfigIssue] = []
    for fields, check in _CHECKS:
        if usable(*fields):
            issues += check(config)
    return issues


def _recognition(config: Config) -> list[ConfigIssue]:
    r = config.recognition
    field = "recognition.model" if r.model else "recognition.method"
    try:
        load_recogniser(r.method, read_model(r.model) if r.model else None)
    except ModelError as e:
        return [ConfigIssue(field, str(e))]
    return []


def _readable(field: str, path: str) -> list[ConfigIssue]:
    try:
        with open(path, "rb"):
            pass
    except OSError as e:
        return [ConfigIssue(field, f"cannot read {path}: {e.strerror or e}")]
    return []


def _tls(config: Config) -> list[ConfigIssue]:
    w = config.watch
    if not w.tls_cert_file:
        return []
    issues = _readable("watch.tls_cert_file", w.tls_cert_file)
    issues += _readable("watch.tls_key_file", w.tls_key_file)
    if issues:
        return issues
    try:
        ssl.create_default_context(ssl.Purpose.CLIENT_AUTH).load_cert_chain(
            w.tls_cert_file, w.tls_key_file
        )
    except (ssl.SSLError, OSError) as e:
        reason = getattr(e, "reason", None) or str(e)
        return [
            ConfigIssue(
                "watch.tls_key_file",
                f"{w.tls_cert_file} and {w.tls_key_file} are not a certificate "
                f"and its private key (PEM): {reason}",
            )
        ]
    return []


def _vehicle(config: Config) -> list[ConfigIssue]:
    v = config.vehicle
    issues: list[ConfigIssue] = []
    if v.signing_key_file:
        try:
            read_signing_key(v.signing_key_file)
        except SigningKeyError as e:
            issues.append(ConfigIssue("vehicle.signing_key_file", str(e)))
    if v.backend == "mavsdk" and importlib.util.find_spec("mavsdk") is None:
        issues.append(
            ConfigIssue(
                "vehicle.backend",
                "the mavsdk backend needs pip install 'wristlinkd[mavsdk]'",
            )
        )
    return issues


def _recording(config: Config) -> list[ConfigIssue]:
    r = config.recording
    directory = r.directory or config.vehicle.tlog_directory
    if not (r.enabled and directory):
        return []  # the state directory, which systemd makes
    field = "recording.directory" if r.directory else "vehicle.tlog_directory"
    path = Path(directory)
    existing = next(p for p in (path, *path.parents) if p.exists())
    if not existing.is_dir():
        return [ConfigIssue(field, f"{existing} is not a directory ({directory})")]
    if not os.access(existing, os.W_OK | os.X_OK):
        return [ConfigIssue(field, f"cannot write in {existing} ({directory})")]
    return []


_CHECKS = (
    (("recognition",), _recognition),
    (("watch.tls_cert_file", "watch.tls_key_file"), _tls),
    (("vehicle.signing_key_file", "vehicle.backend"), _vehicle),
    (("recording", "vehicle.tlog_directory"), _recording),
)
