"""What the daemon serves besides the protocol: its pages and its TLS identity.

The dashboard's files (status listener) and the browser watch page's
(watch WebSocket listener) come from the ``wristlinkd.web`` package; the
dashboard's state diagram comes from the machine's one transition table;
the listeners' TLS context is the operator's certificate or a self-signed
one made in the state directory.
"""

from __future__ import annotations

import contextlib
import json
import re
import ssl
from collections.abc import Mapping
from importlib import resources
from typing import Any

from wristlinkd.adapters.status_http import guess_type
from wristlinkd.adapters.tls import (
    CertificateFiles,
    certificate_names,
    ensure_self_signed,
)
from wristlinkd.adapters.vehicle.tlog import default_tlog_directory
from wristlinkd.config import Config
from wristlinkd.core.machine import STATES, mermaid_diagram

__all__ = [
    "CERTIFICATE_PATH",
    "Pages",
    "machine_description",
    "status_pages",
    "tls_context",
    "watch_pages",
    "web_files",
]


#: Where a phone downloads the self-signed certificate to trust it (DER).
CERTIFICATE_PATH = "/wristlinkd.crt"


def tls_context(
    config: Config, environ: Mapping[str, str]
) -> tuple[ssl.SSLContext | None, CertificateFiles | None]:
    """Return the listeners' TLS context, and the self-signed certificate if made.

    The self-signed one lives in the state directory, beside the flight logs
    (``$STATE_DIRECTORY/tls`` under systemd).
    """
    w = config.watch
    made = None
    if w.tls_self_signed:
        host = w.websocket_address.host if w.websocket_address else "0.0.0.0"
        directory = default_tlog_directory(environ).with_name("tls")
        made = ensure_self_signed(directory, certificate_names(host))
        cert_file, key_file = str(made.cert_file), str(made.key_file)
    elif w.tls_cert_file:
        cert_file, key_file = w.tls_cert_file, w.tls_key_file
    else:
        return None, None
    context = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
    context.load_cert_chain(cert_file, key_file)
    return context, made


Pages = dict[str, tuple[bytes, str]]

#: The browser watch page's files (served by the watch WebSocket listener);
#: the shared stylesheet is served on both listeners.
_WATCH_PREFIX = "watch."
_SHARED = ("theme.css",)
_EDGE = re.compile(r"^\s*(\w+) --> (\w+): (.+)$")
_INITIAL = re.compile(r"^\s*\[\*\] --> (\w+)$", re.MULTILINE)


def web_files() -> dict[str, bytes]:
    """Return every file of the ``wristlinkd.web`` package by relative path."""
    files: dict[str, bytes] = {}

    def walk(folder: Any, prefix: str) -> None:
        for entry in folder.iterdir():
            if entry.name.startswith(("_", ".")):
                continue
            if entry.is_dir():
                walk(entry, f"{prefix}{entry.name}/")
            elif entry.is_file():
                files[prefix + entry.name] = entry.read_bytes()

    with contextlib.suppress(ModuleNotFoundError, FileNotFoundError):
        walk(resources.files("wristlinkd.web"), "")
    return files


def machine_description() -> dict[str, Any]:
    """Return the state diagram as data: states, edges and the Mermaid text.

    The edges are read from :func:`~wristlinkd.core.machine.mermaid_diagram`,
    the one generator of README's diagram, so the dashboard draws exactly
    what the transition table says.
    """
    text = mermaid_diagram()
    edges = [
        {"from": m[1], "to": m[2], "label": m[3]}
        for line in text.splitlines()
        if (m := _EDGE.match(line))
    ]
    initial = _INITIAL.search(text)
    return {
        "initial": initial.group(1) if initial else None,
        "states": [
            {
                "name": state.value,
                "motion": spec.motion.value,
                "airborne": spec.airborne,
                "what": spec.what,
            }
            for state, spec in STATES.items()
        ],
        "edges": edges,
        "mermaid": text,
    }


def status_pages(files: Mapping[str, bytes]) -> Pages:
    """Return the dashboard's files by URL path (status listener)."""
    pages = {
        "/" + name: (body, guess_type(name))
        for name, body in files.items()
        if not name.startswith(_WATCH_PREFIX)
    }
    pages["/machine.json"] = (
        json.dumps(machine_description()).encode(),
        "application/json",
    )
    return pages


def watch_pages(
    files: Mapping[str, bytes], certificate: CertificateFiles | None = None
) -> Pages:
    """Return the browser watch page by URL path (watch WebSocket listener).

    With a self-signed certificate, the certificate itself too, for a
    phone to install and trust (:data:`CERTIFICATE_PATH`).
    """
    pages = {
        ("/watch" if name == "watch.html" else "/" + name): (body, guess_type(name))
        for name, body in files.items()
        if name.startswith(_WATCH_PREFIX) or name in _SHARED
    }
    if certificate is not None:
        pages[CERTIFICATE_PATH] = (certificate.der, "application/x-x509-ca-cert")
    return pages
